"""Force sensor files: a lab's own flexure, bridge and ADC in the simulator (``--sensor-file``)."""

import json

import h5py
import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.control.force import P_KENV
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.contact import embryo
from cellpuncture.plant.sensor_file import SENSOR_FIELDS, _KEYS, force_sensor_to_toml, load_force_sensor
from cellpuncture.plant.sensors import ForceSensorParams, sensor_figures
from cellpuncture.puncture.campaign import CampaignSpec, prepare_puncture, run_campaign
from cellpuncture.puncture.stroke import stroke_budget
from cellpuncture.puncture.supervisor import P_GATE, P_RANGE


def _run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def _file(tmp_path, name="sensor.toml", **changes):
    """The built-in sensor's file with ``key=value`` lines changed."""
    text = force_sensor_to_toml()
    for key, value in changes.items():
        lines = [ln for ln in text.splitlines() if ln.startswith(key + " ")]
        assert len(lines) == 1, key
        text = text.replace(lines[0], f"{key} = {value}")
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_every_field_has_one_key_and_the_template_reads_back_exactly(tmp_path):
    fields = [k[0] for keys in _KEYS.values() for k in keys.values()]
    assert sorted(fields) == sorted(SENSOR_FIELDS)
    assert load_force_sensor(_file(tmp_path)) == ForceSensorParams()
    s = load_force_sensor(_file(tmp_path, stiffness_n_per_mm=5.0, needle_mass_g=3.5, rate_hz=640.0,
                                noise_uV=8.0, range_mN=150.0, bits=20, imbalance_mV=-0.5))
    assert (s.stiffness_n_per_m, s.needle_mass_kg, s.adc_rate_hz, s.noise_v, s.range_n, s.adc_bits,
            s.imbalance_v) == pytest.approx((5e3, 3.5e-3, 640.0, 8e-6, 0.15, 20, -5e-4), rel=1e-15)
    part = tmp_path / "part.toml"
    part.write_text("[flexure]\nstiffness_n_per_mm = 20.0\n")  # the rest: the built-in sensor's
    assert load_force_sensor(part) == ForceSensorParams(stiffness_n_per_m=2e4)


@pytest.mark.parametrize("text, needle", [
    ("[adc]\nbits = 40\n", "[adc] bits = 40 is out of range (valid: 8 <= value <= 32 bit)"),
    ("[adc]\nbits = 24.5\n", "[adc] bits = 24.5 must be an integer"),
    ("[flexure]\nstiffness_n_per_mm = 0.0\n", "[flexure] stiffness_n_per_mm = 0.0 is out of range (valid: 0 < value"),
    ("[flexure]\nstiffnes_n_per_mm = 1.0\n", "unknown key 'stiffnes_n_per_mm' in [flexure]"),
    ("[flex]\nx = 1\n", "unknown table [flex] (valid: [flexure], [bridge], [adc], [rated])"),
    ("[rated]\nrange_mN = 'big'\n", "[rated] range_mN = 'big' has the wrong type"),
    ("[rated\n", "invalid TOML"),
])
def test_a_bad_sensor_file_is_refused_in_one_line(capsys, tmp_path, text, needle):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_force_sensor(p)
    assert needle in str(exc.value) and str(p) in str(exc.value)
    for argv in (("sensor", "--sensor-file", str(p)), ("puncture", "--embryos", "1", "--sensor-file", str(p)),
                 ("embryos", "--sensor-file", str(p))):
        rc, out, err = _run(capsys, *argv)
        assert rc == 2 and needle in err and out == "" and err.count("\n") == 1, err
    rc, out, err = _run(capsys, "sensor", "--sensor-file", str(tmp_path / "none.toml"))
    assert rc == 2 and "does not exist" in err and err.count("\n") == 1


def test_the_sensor_command_against_the_issue_s_specification(capsys, tmp_path):
    """The built-in sensor meets every item (10 um at 100 mN, it rings, 200 mN, 0.05 mN noise); a
    5 N/mm flexure deflects 20 um there, and a range past the ADC's full scale clips before it."""
    rc, out, _ = _run(capsys, "sensor", "--json")
    d = json.loads(out)
    assert rc == 0 and all(d["meets"].values()) and d["deflection_at_100mN_um"] == pytest.approx(10.0)
    p = ForceSensorParams()
    assert d["ring_hz"] == pytest.approx(np.sqrt(1e4 / 2e-3) / (2 * np.pi))
    assert d["resolution_mN"] == pytest.approx(p.noise_v / p.volts_per_n * 1e3)
    assert d["conversion_ms"] == pytest.approx(1e3 / 1280)
    rc, out, _ = _run(capsys, "sensor", "--json", "--sensor-file", _file(tmp_path, stiffness_n_per_mm=5.0))
    d = json.loads(out)
    assert rc == 0 and d["deflection_at_100mN_um"] == pytest.approx(20.0) and not d["meets"]["deflection"]
    f = sensor_figures(ForceSensorParams(adc_gain=256.0))  # half the input range, less the imbalance: 123 mN
    assert f["adc_full_scale_mN"] == pytest.approx((0.5 * 5.0 / 256 - 2e-4) / p.volts_per_n * 1e3)
    assert not f["meets"]["adc_holds_range"]
    rc, out, _ = _run(capsys, "sensor", "--template")
    assert rc == 0 and out == force_sensor_to_toml()
    rc, out, _ = _run(capsys, "sensor")
    assert rc == 0 and "deflection_at_100mN_um" in out and " no " not in out


def test_the_built_in_sensor_s_file_is_the_campaign_without_one_to_the_last_bit(tmp_path):
    a = run_campaign(CampaignSpec(embryos=3, stage="mixed", seed=4, conditions="hil"), workers=1)
    b = run_campaign(CampaignSpec(embryos=3, stage="mixed", seed=4, conditions="hil", sensor_file=_file(tmp_path)),
                     workers=1)
    assert b["summary"]["sensor_file"] == _file(tmp_path) and a["summary"]["sensor_file"] is None
    assert {k: v for k, v in a["summary"].items() if k != "sensor_file"} == \
        {k: v for k, v in b["summary"].items() if k != "sensor_file"}
    for ra, rb in zip(a["results"], b["results"]):
        assert np.array_equal(ra.run.log, rb.run.log) and ra.events == rb.events


def test_a_lab_s_sensor_reaches_the_plant_the_laws_the_gate_and_the_record(capsys, tmp_path):
    """A 5 N/mm flexure: the laws' nominal stiffness is it in series with the contact, the drop gate takes
    it, the stroke budget needs F (1/5 - 1/10) mm/N more, and the needle, released from twice the
    deflection, rings past the target about twice as far (`sim`, where the ring is what is left at the
    target). A CS1237 at 640 Hz: the rupture waits on average half a conversion longer to be read."""
    soft = _file(tmp_path, "soft.toml", stiffness_n_per_mm=5.0)
    spec = CampaignSpec(embryos=20, stage="mixed", seed=7, sensor_file=soft)
    sensor = spec.sensor()
    su = prepare_puncture(embryo("gastrula"), spec.settings(), sensor=sensor)
    assert su.force.params[P_KENV] == pytest.approx(1.0 / (1.0 / 5e3 + 1.0 / 2.5e3))
    assert su.sp[P_GATE] == 5e3
    emb = embryo("gastrula")
    grow = stroke_budget(emb, sensor=sensor)["stroke_needed_um"] - stroke_budget(emb)["stroke_needed_um"]
    assert grow == pytest.approx(emb.rupture_force_n * (1 / 5e3 - 1 / 1e4) * 1e6)
    base = run_campaign(CampaignSpec(embryos=20, stage="mixed", seed=7), workers=1)
    res = run_campaign(spec, workers=1)
    assert res["summary"]["outcomes"] == {"done": 20} and all(r.sensor == sensor for r in res["results"])
    ratio = res["summary"]["mean_tip_overshoot_um"] / base["summary"]["mean_tip_overshoot_um"]
    assert 1.5 < ratio < 2.5, ratio
    slow = run_campaign(CampaignSpec(embryos=20, stage="mixed", seed=7, sensor_file=_file(tmp_path, "slow.toml",
                                                                                          rate_hz=640.0)), workers=1)
    delay = [np.mean([r.metrics["detection_delay_s"] for r in c["results"]]) for c in (base, slow)]
    half = 0.5 * (1 / 640 - 1 / 1280)  # 0.39 ms
    assert 0.3 * half < delay[1] - delay[0] < 2.0 * half, delay
    rc, out, _ = _run(capsys, "puncture", "--embryos", "2", "--sensor-file", soft, "--json", "--out",
                      str(tmp_path / "out"))
    obj = json.loads(out)
    assert rc == 0 and obj["sensor_file"] == soft
    with h5py.File(tmp_path / "out" / "campaign.h5") as f:
        (tmp_path / "back.toml").write_text(f.attrs["sensor"])
    assert load_force_sensor(tmp_path / "back.toml") == sensor
    rc, out, _ = _run(capsys, "embryos", "--json", "--sensor-file", soft)
    rc0, out0, _ = _run(capsys, "embryos", "--json")
    a, b = json.loads(out0), json.loads(out)
    assert rc == rc0 == 0 and b["sensor_file"] == soft
    assert [r2["stroke_needed_um"] - r1["stroke_needed_um"] for r1, r2 in zip(a["stages"], b["stages"])] == \
        pytest.approx([r["rupture_force_mN"] * 0.1 for r in a["stages"]])


def test_a_sensor_whose_range_is_below_the_force_limit_is_refused_naming_the_file(capsys, tmp_path):
    """A force trip the sensor cannot read is refused: above its rated range, or above its ADC's full
    scale where the reading clips first (gain 256: 122.6 mN); a reading beyond the rated range is the
    sensor-fault trip's, at the file's range."""
    small = _file(tmp_path, "small.toml", range_mN=120.0)
    rc, out, err = _run(capsys, "puncture", "--embryos", "1", "--sensor-file", small)
    assert rc == 2 and "--force-limit-mn's default, 150 mN, is out of range (valid: 5 < value <= 120 mN" in err
    assert "small.toml" in err and err.count("\n") == 1, err
    rc, out, err = _run(capsys, "puncture", "--embryos", "1", "--sensor-file", small, "--force-limit-mn", "110",
                        "--json")
    assert rc == 0 and json.loads(out)["outcomes"] == {"done": 1}
    spec = CampaignSpec(embryos=1, sensor_file=small, force_limit_n=0.11)
    assert prepare_puncture(embryo("gastrula"), spec.settings(), sensor=spec.sensor()).sp[P_RANGE] == 0.12
    clips = _file(tmp_path, "clips.toml", gain=256.0)
    rc, out, err = _run(capsys, "puncture", "--embryos", "1", "--sensor-file", clips)
    assert rc == 2 and "valid: 5 < value <= 122.636 mN" in err and "ADC's full scale" in err, err


def test_the_way_out_s_bound_and_oracle_run_on_the_lab_s_sensor(capsys, tmp_path):
    """``way-out --sensor-file``: the built-in sensor's file bounds as no file does; through a 5 N/mm
    flexure the needle, released from twice the deflection, cannot be held as near the target."""
    got = {}
    for name, f in (("none", None), ("built-in", _file(tmp_path)), ("soft", _file(tmp_path, "soft.toml",
                                                                                      stiffness_n_per_mm=5.0))):
        rc, out, err = _run(capsys, "way-out", "--embryos", "2", "--lower-bound", "--json",
                            *(() if f is None else ("--sensor-file", f)))
        assert rc == 0, err
        got[name] = json.loads(out)["summary"]
        assert got[name]["sensor_file"] == f
    same = [k for k in got["none"] if k != "sensor_file"]
    assert [got["none"][k] for k in same] == [got["built-in"][k] for k in same]
    assert got["soft"]["mean_tip_lower_bound_um"] > 2 * got["none"]["mean_tip_lower_bound_um"]


def test_a_rig_puncture_on_the_simulated_rig_takes_the_sensor_file(capsys, tmp_path):
    """``rig puncture --sensor-file`` (sim backend): the simulated sensor is the file's, its flexure the
    gate's (recorded with the row); the built-in sensor's file punctures as no file does; a device rig's
    sensor is its rig file's ``[force]``: a sensor file there is refused, and its flexure is the laws'."""
    from cellpuncture.cli_rig import rig_sensor
    from cellpuncture.hardware.rig import parse_rig
    from cellpuncture.hardware.rig_template import rig_template

    got = {}
    for name, f in (("none", None), ("built-in", _file(tmp_path)),
                    ("soft", _file(tmp_path, "soft.toml", stiffness_n_per_mm=5.0))):
        out = tmp_path / name
        rc, so, err = _run(capsys, "rig", "puncture", "--embryos", "2", "--stage", "mixed", "--seed", "7", "--json",
                           "--out", str(out), *(() if f is None else ("--sensor-file", f)))
        assert rc == 0, err
        got[name] = json.loads(so)
        state = json.loads((out / "row.json").read_text())
        assert state["config"]["sensor_file"] == f
        assert state["config"]["drop_gate_stiffness_N_per_mm"] == (5.0 if name == "soft" else 10.0)
    keys = ("outcomes", "mean_peak_force_mN", "max_abs_target_error_um", "max_voltage_step_v")
    assert [got["none"][k] for k in keys] == [got["built-in"][k] for k in keys]
    assert got["soft"]["outcomes"] == {"done": 2} and got["soft"]["max_voltage_step_v"] != got["none"][
        "max_voltage_step_v"]
    cfg = parse_rig(rig_template("daqmx")[0].replace("flexure_n_per_mm = 10.0", "flexure_n_per_mm = 25.0"))
    sensor, gate = rig_sensor("daqmx", cfg, None)
    assert sensor.stiffness_n_per_m == gate == 25e3
    su = prepare_puncture(embryo("gastrula"), CampaignSpec().settings(sensor), conditions="hil", sensor=sensor)
    assert su.force.params[P_KENV] == pytest.approx(1.0 / (1.0 / 25e3 + 1.0 / 2.5e3))
    with pytest.raises(ConfigError, match=r"--sensor-file is the simulated sensor's \(backend = 'daqmx'"):
        rig_sensor("daqmx", cfg, _file(tmp_path))
    rc, so, err = _run(capsys, "hil", "serve", "--port", "47998", "--sensor-file", _file(tmp_path))
    assert rc == 2 and "valid: with --embryo STAGE" in err and err.count("\n") == 1


def test_on_the_emulator_a_client_is_refused_another_sensor_and_reads_its_own(capsys, tmp_path, free_port):
    """``hil serve --sensor-file`` with a bridge 1.5 times as sensitive (strain 1.8e-4 per newton; its ADC
    then clips at 165 mN). A client calibrated on the built-in sensor would read that 165 mN as 248 mN
    (at stop 36 it punctured so, reading the tear at about 1.4 times its force): it is refused in one
    line naming the key and the misreading, before anything is written, and the emulator serves on.
    ``sensor --port`` asks the emulator for its sensor and writes it as a file (the same sensor as the
    emulator's file); a client given that file then reads the chorion's tear at its force (the gastrula
    of seed 0 tears at 92.9 mN). Up to three tries (a 2-core machine)."""
    import subprocess
    import sys

    f = _file(tmp_path, strain_per_n=1.8e-4)
    tear_mn = 92.93
    for attempt in range(3):
        port = free_port()
        emu = subprocess.Popen([sys.executable, "-m", "cellpuncture.cli", "hil", "serve", "--port", str(port),
                                "--embryo", "gastrula", "--sensor-file", f], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        try:
            assert "ready" in emu.stdout.readline()
            out = tmp_path / f"wrong{attempt}"
            rc, so, err = _run(capsys, "rig", "puncture", "--backend", "hil", "--port", str(port), "--json",
                               "--embryos", "2", "--out", str(out))
            assert rc == 2 and err.count("\n") == 1 and so == "", (rc, so, err)
            assert (f"the emulator at port {port} runs another force sensor: the client's calibration reads its "
                    f"165.2 mN as 247.8 mN; [bridge] strain_per_n [1/N] = 0.00018 against the built-in sensor's "
                    f"0.00012" in err), err
            assert not out.exists()  # nothing written
            assert emu.poll() is None  # the emulator serves on
            rc, so, err = _run(capsys, "sensor", "--port", str(port), "--template")  # the emulator's, as a file
            assert rc == 0, err
            asked = tmp_path / f"asked{attempt}.toml"
            asked.write_text(so)
            assert load_force_sensor(asked) == load_force_sensor(f)
            rc, so, err = _run(capsys, "sensor", "--port", str(port), "--json")
            assert rc == 0 and json.loads(so)["port"] == port and json.loads(so)["adc_full_scale_mN"] < 166
            rc, so, err = _run(capsys, "rig", "puncture", "--backend", "hil", "--port", str(port), "--json",
                               "--sensor-file", str(asked))
            emu.communicate(timeout=10)
        finally:
            if emu.poll() is None:
                emu.kill()
        s = json.loads(so)
        if s["outcome"] == "done":
            break
    assert s["outcome"] == "done", (s, err)
    assert s["peak_force_mN"] == pytest.approx(tear_mn, abs=3.0)


def test_the_emulator_says_its_sensor_and_a_client_that_misreads_it_is_refused(capsys, free_port):
    """In-process: the emulator answers the question with its sensor to the last bit (without taking the
    asker for its client), or with none where it serves no embryo. A client whose map reads it right but
    whose model differs (a softer flexure) is refused only where it gives that model; a client whose map
    misreads it by more than 1 mN (a 1 % larger gauge factor: 2 mN at 200 mN) is refused at its first
    read, before anything is written to the emulator; nothing listening is the loop's DeviceGone."""
    import threading

    from cellpuncture.hardware.backends.hil import HilRig, check_emulator_sensor, emulator_sensor, serve
    from cellpuncture.hardware.backends.sim import EmbryoRow
    from cellpuncture.hardware.interfaces import DeviceGone
    from cellpuncture.plant.catalogue import get_plant
    from cellpuncture.plant.contact import resolve_embryos
    from cellpuncture.plant.sensors import calibrate
    from cellpuncture.sim.conditions import get_conditions

    plant = get_conditions("hil").apply(get_plant("book-ch3-lightly-damped"))
    row = EmbryoRow(resolve_embryos(None), "gastrula", seed=0, pitch_m=1.5e-3)
    lab = ForceSensorParams(stiffness_n_per_m=5e3, gauge_factor=131.3, adc_rate_hz=640.0)
    for served in (lab, None):
        port = free_port()
        ready, counts = threading.Event(), {}
        th = threading.Thread(target=lambda: counts.update(serve(port, plant, row=None if served is None else row,
                                                                 sensor=lab, ready=ready.set, max_s=10.0)))
        th.start()
        try:
            assert ready.wait(30.0)
            if served is None:
                assert emulator_sensor(port) is None
                with pytest.raises(ConfigError, match=r"serves no embryo, so it has no force sensor \(valid: start "
                                                      r"it with 'cellpuncture hil serve --embryo STAGE'\)"):
                    check_emulator_sensor(port, calibrate(lab))
                rc, so, err = _run(capsys, "sensor", "--port", str(port))
                assert rc == 2 and err.count("\n") == 1 and "the emulator there serves no embryo" in err, err
                HilRig(port, plant).close()  # (goodbye: the emulator stops)
                continue
            assert emulator_sensor(port) == lab
            assert check_emulator_sensor(port, calibrate(lab), lab) == lab
            reads_right = ForceSensorParams(gauge_factor=131.3, adc_rate_hz=640.0)  # the built-in flexure
            assert check_emulator_sensor(port, calibrate(reads_right)) == lab
            with pytest.raises(ConfigError, match=r"runs another force sensor: \[flexure\] stiffness_n_per_mm "
                                                  r"\[N/mm\] = 5 against the model's 10 \(valid"):
                check_emulator_sensor(port, calibrate(reads_right), reads_right, words="the model's")
            rig = HilRig(port, plant, force_calibration=calibrate(ForceSensorParams(adc_rate_hz=640.0)))
            try:
                with pytest.raises(ConfigError, match=r"the client's calibration reads its 200 mN as 202 mN \("):
                    rig.read(0.5)
            finally:
                rig.close()  # (goodbye: the emulator stops)
        finally:
            th.join(15.0)
        assert counts["received"] == 0 and counts["reason"] == "goodbye", counts  # nothing was commanded
    with pytest.raises(DeviceGone, match="is gone"):
        emulator_sensor(port)
    rc, so, err = _run(capsys, "sensor", "--port", str(port))
    assert rc == 2 and err.count("\n") == 1 and "(valid: the port of a running 'cellpuncture hil serve')" in err


def test_the_calibration_leaves_out_the_weights_past_the_adc_s_full_scale():
    """A weight whose force clips at the ADC would bend the fitted line (a 1.5 times more sensitive bridge
    clips at 165 mN, below the 20 g weight's 196 mN: read through the map fitted with it, its 92.9 mN
    tear read 104 mN); left out, the map is the bridge's to the noise; fewer than two left: refused."""
    from cellpuncture.plant.sensors import STANDARD_WEIGHTS_G, calibrate

    p = ForceSensorParams(strain_per_n=1.8e-4)
    assert p.full_scale_n * 1e3 == pytest.approx(165.2, abs=0.1)
    cal = calibrate(p, seed=0)
    assert cal.newtons_per_count == pytest.approx(p.lsb_v / p.volts_per_n, rel=1e-4)
    assert calibrate(p, seed=0, weights_g=STANDARD_WEIGHTS_G[:-1]) == cal  # the same weights fitted
    with pytest.raises(ConfigError, match=r"fewer than two of the weights \(0.0, 20.0\) g lie within the ADC's"):
        calibrate(p, weights_g=(0.0, 20.0))


def test_a_study_reads_each_file_once(monkeypatch, tmp_path):
    """The mode comparison, the oracle's and the bound's studies run two or more campaigns of one spec:
    the sensor, plant and embryo files are each read once for all of them (until stop 36 three or four
    times, so that a file changed during a study could give its campaigns different sensors), and the
    comparison's figures are the same as when each campaign read its files itself."""
    from dataclasses import replace

    import cellpuncture.core.config as config
    from cellpuncture.core.config import plant_to_toml
    from cellpuncture.plant.catalogue import get_plant
    from cellpuncture.plant.contact import DEFAULT_EMBRYOS
    from cellpuncture.puncture.bound import bound_study
    from cellpuncture.puncture.compare import compare_modes
    from cellpuncture.puncture.oracle import way_out_study

    plant_f, emb_f = tmp_path / "plant.toml", tmp_path / "embryos.toml"
    plant_f.write_text(plant_to_toml(get_plant("book-ch3-lightly-damped")))
    emb_f.write_text(DEFAULT_EMBRYOS.to_toml())
    spec = CampaignSpec(embryos=2, stage="gastrula", seed=3, sensor_file=_file(tmp_path), plant=str(plant_f),
                        embryo_file=str(emb_f))
    reads = []
    load = config.load_toml

    def counted(path):
        reads.append(str(path))
        return load(path)

    monkeypatch.setattr(config, "load_toml", counted)
    every = {spec.sensor_file: 1, str(plant_f): 1, str(emb_f): 1}
    for study in (lambda: compare_modes(spec, ["position"], workers=1), lambda: bound_study(spec, embryos=1),
                  lambda: way_out_study(spec, embryos=1)):
        reads.clear()
        study()
        assert {p: reads.count(p) for p in set(reads)} == every
    mine = compare_modes(spec, ["position"], workers=1)["campaigns"]
    for mode in ("hybrid", "position"):
        alone = run_campaign(replace(spec, mode=mode), workers=1)["summary"]
        assert mine[mode]["summary"] == alone
