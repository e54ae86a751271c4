"""The supervisor's detection rule offline: on the readings a puncture ran on it finds the supervisor's own
samples; on closed-form traces the sample the rule names; bad traces and the CLI."""

import json

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.hardware.backends.sim import EmbryoRow, PunctureSimRig
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.contact import embryo, resolve_embryos
from cellpuncture.puncture.campaign import prepare_puncture
from cellpuncture.puncture.detection import detect_rupture, load_trace
from cellpuncture.puncture.measure import event_time
from cellpuncture.puncture.rig_campaign import row_on_rig
from cellpuncture.puncture.supervisor import PunctureSettings, drop_threshold
from cellpuncture.sim.conditions import get_conditions

HIL = get_conditions("hil")


@pytest.mark.parametrize("mode", ["hybrid", "position"])
def test_on_a_punctures_own_readings_it_finds_the_supervisors_contact_and_rupture(mode):
    st = PunctureSettings(mode=mode)
    su = prepare_puncture(embryo("gastrula"), st, conditions="hil", seed=1)
    rig = PunctureSimRig(HIL.apply(get_plant("book-ch3-lightly-damped")), HIL.dt_s, seed=7,
                         row=EmbryoRow(resolve_embryos(None), "mixed", seed=7))
    row = row_on_rig(rig, su, embryos=3, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    for p in row.punctures:
        d = detect_rupture(p["t"], p["f"], st)
        assert d.contact_s == event_time(p.events, "contact") and d.rupture_s == event_time(p.events, "rupture")
        with_law = detect_rupture(p["t"], p["f"], st, rho=p["rho"], fd_n=p["fd"])  # the rule with the record's
        assert (with_law.contact_s, with_law.rupture_s) == (d.contact_s, d.rupture_s)  # weight: the same here
        assert d.peak_force_n == pytest.approx(np.nanmax(p["f"][p["t"] <= d.rupture_s]), abs=0.0)
        assert d.trip_s is None and d.force_at_rupture_n < d.peak_force_n - d.drop_threshold_n


def test_a_fall_the_force_law_commands_is_not_a_tear():
    """A fast approach (1000 um/s) carries the chorion's force above the force law's 0.48 N/s ramp, and
    the law pulls it back down as it takes over.  Measured from the running peak that fall reads as a
    tear (the force-only rule, a trace without the law's signals, finds it before the simulator's tear
    on 3 of these 10 embryos, which failed so before stop 32); measured, while force control has weight,
    from the desired force when it is below the peak (``drop_reference``), it does not: every embryo is
    done, each detected after its tear, and the offline rule given the record's weight and desired
    force finds the supervisor's own rupture sample."""
    from cellpuncture.puncture.campaign import CampaignSpec, run_campaign

    res = run_campaign(CampaignSpec(embryos=10, stage="mixed", seed=3, approach_speed_m_per_s=1000e-6), workers=1)
    assert res["summary"]["outcomes"] == {"done": 10}
    early = 0
    for r in res["results"]:
        run, tear = r.run, r.run.torn_at_s
        rupture = event_time(r.events, "rupture")
        assert 0 < tear < rupture <= tear + 5e-3
        law = detect_rupture(run["t"], run["f_meas"], rho=run["rho"], fd_n=run["fd"])
        assert law.rupture_s == rupture and law.contact_s == event_time(r.events, "contact")
        force_only = detect_rupture(run["t"], run["f_meas"])
        early += force_only.rupture_s < tear
    assert early == 3
    with pytest.raises(ConfigError, match="the weight and the desired force go together"):
        detect_rupture(run["t"], run["f_meas"], rho=run["rho"])


def test_a_fall_the_stage_s_retreat_explains_is_not_a_tear_offline():
    """``force`` mode at 1000 um/s: the supervisor's gate (``drop_gate``) lets most chorions tear where the
    force alone reads the law's elastic pull-back as the tear. Given the stage's position (the laser's
    readings, as a campaign's ``campaign.h5`` and a rig's record hold them) the offline rule is the
    supervisor's and finds its own rupture sample on every embryo; given the weight and desired force
    alone, it finds a false rupture before the tear on the embryos the gate saved."""
    from cellpuncture.puncture.campaign import CampaignSpec, run_campaign

    res = run_campaign(CampaignSpec(embryos=10, stage="mixed", mode="force", seed=3, approach_speed_m_per_s=1e-3),
                       workers=1)
    saved = 0
    for r in res["results"]:
        run = r.run
        rupture = event_time(r.events, "rupture")
        gated = detect_rupture(run["t"], run["f_meas"], rho=run["rho"], fd_n=run["fd"], y_m=run["y_meas"])
        assert gated.rupture_s == rupture and gated.contact_s == event_time(r.events, "contact")
        if r.outcome == "done":
            assert 0 < run.torn_at_s < rupture
            alone = detect_rupture(run["t"], run["f_meas"], rho=run["rho"], fd_n=run["fd"])
            saved += alone.rupture_s < run.torn_at_s
        off = detect_rupture(run["t"], run["f_meas"], PunctureSettings(drop_gate=False), rho=run["rho"],
                             fd_n=run["fd"], y_m=run["y_meas"])  # the book's rule: the position unused
        assert off.rupture_s == detect_rupture(run["t"], run["f_meas"], rho=run["rho"], fd_n=run["fd"]).rupture_s
    assert saved >= 5
    with pytest.raises(ConfigError, match="positions against"):
        detect_rupture(run["t"], run["f_meas"], y_m=run["y_meas"][:-1])


def test_on_a_fast_rig_row_the_gated_rule_is_the_supervisors(tmp_path):
    """A fast ``force`` row on the rig loop, written as records: read back (``load_traces``, the stage's
    ``y`` with them) the gated rule finds each record's own rupture sample, where the force alone does
    not on at least one."""
    from cellpuncture.puncture.detection import load_traces
    from cellpuncture.puncture.rig_record import write_rig_record

    st = PunctureSettings(mode="force", approach_speed_m_per_s=1e-3)
    su = prepare_puncture(embryo("gastrula"), st, conditions="hil", seed=1)
    rig = PunctureSimRig(HIL.apply(get_plant("book-ch3-lightly-damped")), HIL.dt_s, seed=3,
                         row=EmbryoRow(resolve_embryos(None), "mixed", seed=3))
    row = row_on_rig(rig, su, embryos=4, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    alone_differs = 0
    for i, p in enumerate(row.punctures):
        path = write_rig_record(p, tmp_path / f"rig_puncture_{i:03d}.h5", {"embryo": i})
        (tr,) = load_traces(path)
        assert tr["y"] is not None and tr["recorded_rupture_s"] == event_time(p.events, "rupture")
        gated = detect_rupture(tr["t"], tr["f"], st, rho=tr["rho"], fd_n=tr["fd"], y_m=tr["y"])
        assert gated.rupture_s == tr["recorded_rupture_s"]
        alone = detect_rupture(tr["t"], tr["f"], st, rho=tr["rho"], fd_n=tr["fd"])
        alone_differs += alone.rupture_s != tr["recorded_rupture_s"]
    assert alone_differs >= 1


def test_detect_rupture_cli_gate_on_a_fast_campaign(tmp_path, capsys):
    """``detect-rupture campaign.h5``: on a fast ``force`` row, every embryo done, the gated rule is the
    supervisor's to the sample with no false detection; ``--no-drop-gate`` finds a false one on nearly
    every embryo, and a gate through the laws' nominal 2 N/mm of flexure and contact in series on some
    (stop 33's stiffness; a stiffer chorion's pull-back explained too little). A bad stiffness is one line."""
    assert main(["puncture", "--embryos", "10", "--stage", "mixed", "--mode", "force", "--seed", "3",
                 "--approach-speed-um-s", "2000", "--out", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["outcomes"] == {"done": 10}
    got = {}
    for gate in (("--drop-gate",), ("--no-drop-gate",), ("--gate-stiffness-n-per-mm", "2")):
        assert main(["detect-rupture", str(tmp_path / "campaign.h5"), *gate, "--json"]) == 0
        got[gate[0]] = json.loads(capsys.readouterr().out)
    assert got["--drop-gate"]["max_abs_minus_recorded_ms"] == 0.0 and got["--drop-gate"]["false_detections"] == 0
    assert got["--drop-gate"]["drop_gate"] is True
    assert got["--drop-gate"]["gate_stiffness_N_per_mm"] * 1e3 == PunctureSettings().drop_gate_stiffness_n_per_m
    assert got["--no-drop-gate"]["false_detections"] >= 8  # (9)
    assert 0 < got["--gate-stiffness-n-per-mm"]["false_detections"] < 10
    for bad in ("0", "-1", "nan"):
        assert main(["detect-rupture", str(tmp_path / "campaign.h5"), "--gate-stiffness-n-per-mm", bad]) == 2
        err = capsys.readouterr().err
        assert f"--gate-stiffness-n-per-mm = {float(bad)!r} is out of range" in err and "Traceback" not in err


def test_on_a_closed_form_trace_the_rule_names_its_sample():
    """A 1 kHz ramp to 92 mN, then a fall of 0.5 mN a sample: contact at the first sample above 5 mN, the
    rupture at the first sample more than max(5 mN, 0.15 x 92 mN) = 13.8 mN below the peak."""
    t = np.arange(400) * 1e-3
    f = np.where(t < 0.2, 0.46 * t, 0.092 - 0.5e-3 * (np.arange(400) - 199))
    d = detect_rupture(t, f)
    k_contact = int(np.argmax(f > 5e-3))
    running = np.maximum.accumulate(np.where(np.arange(400) >= k_contact, f, 0.0))  # the peak since contact
    k_rupture = int(np.argmax((np.arange(400) > k_contact) & (f < running - np.maximum(5e-3, 0.15 * running))))
    peak = f.max()
    assert k_rupture > 200 and f[k_rupture] < 0.85 * peak <= f[k_rupture - 1]
    assert d.contact_s == t[k_contact] and d.rupture_s == t[k_rupture] and d.peak_force_n == peak
    assert d.drop_threshold_n == pytest.approx(0.15 * peak) and drop_threshold(0.01, 5e-3, 0.15) == 5e-3
    # a larger fraction waits for a deeper fall; a small one hands over to the absolute 5 mN
    later = detect_rupture(t, f, PunctureSettings(drop_frac=0.3))
    early = detect_rupture(t, f, PunctureSettings(drop_frac=0.01))
    assert later.rupture_s > d.rupture_s > early.rupture_s and early.drop_threshold_n == 5e-3
    # noise alone below the switch: no contact; a NaN or a force above the limit: the supervisor's trips
    quiet = detect_rupture(t, np.random.default_rng(0).normal(0.0, 1e-3, 400))
    assert quiet.contact_s is None and quiet.rupture_s is None and quiet.trip_s is None
    g = f.copy()
    g[150] = np.nan
    assert detect_rupture(t, g).trip_s == t[150] and "NaN" in detect_rupture(t, g).trip_reason
    over = detect_rupture(t, f, PunctureSettings(force_limit_n=0.08))
    assert over.rupture_s is None and over.trip_s == t[int(np.argmax(f > 0.08))]
    assert over.trip_reason == "force above its limit"
    with pytest.raises(ConfigError, match="its times do not increase"):
        detect_rupture(t[::-1], f)
    with pytest.raises(ConfigError, match="400 times against 3 forces"):
        detect_rupture(t, f[:3])


def test_detect_rupture_cli_on_a_rows_records_and_a_csv(tmp_path, capsys):
    rc = main(["rig", "puncture", "--embryos", "2", "--seed", "7", "--out", str(tmp_path / "row"), "--json"])
    assert rc == 0
    capsys.readouterr()
    t, f, recorded = load_trace(tmp_path / "row" / "rig_puncture_001.h5")
    assert recorded is not None and t.size == f.size
    csv = tmp_path / "trace.csv"
    csv.write_text("t,f_mN\n" + "".join(f"{a:.6f},{b * 1e3:.6f}\n" for a, b in zip(t, f)))
    rc = main(["detect-rupture", str(tmp_path / "row"), str(csv), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["traces"] == 3 and out["ruptures"] == 3 and out["compared_with_recorded"] == 2
    assert out["max_abs_minus_recorded_ms"] == 0.0
    assert out["rows"][2]["rupture_ms"] == pytest.approx(recorded * 1e3, abs=1e-6)  # the CSV: the same trace
    rc = main(["detect-rupture", str(csv)])
    assert rc == 0 and "rupture detection on 1 trace" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("t,f_N\n0,1\n")
    for argv, needle in (([str(bad)], "missing column 'f_mN'"), ([str(tmp_path / "none.h5")], "cannot read"),
                         ([str(tmp_path)], "no rig_puncture*.h5 in it"),
                         ([str(csv), "--drop-frac", "2"], "drop_frac = 2.0 is out of range")):
        rc = main(["detect-rupture", *argv])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and err.count("\n") == 1, err


def test_on_a_simulated_campaign_it_is_measured_against_the_simulators_tears(tmp_path, capsys):
    """`puncture --out` keeps every embryo's readings and the simulator's tear: at the defaults each rupture
    falls on the sample the campaign detected, all within 5 ms of the tear and none before it; a drop of
    0.1 mN (the ADC's noise is 0.05 mN) says "rupture" before the chorion has torn."""
    rc = main(["puncture", "--embryos", "12", "--stage", "mixed", "--seed", "5", "--out", str(tmp_path), "--json"])
    assert rc == 0
    camp = json.loads(capsys.readouterr().out)
    rc = main(["detect-rupture", str(tmp_path / "campaign.h5"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["traces"] == 12 and out["with_tear"] == 12 and out["false_detections"] == 0
    assert out["max_abs_minus_recorded_ms"] == 0.0 and out["detected_within_5ms_rate"] == 1.0
    assert out["delay_ms_p95"] == pytest.approx(camp["detection_delay_ms_p95"], abs=1e-9)
    rc = main(["detect-rupture", str(tmp_path / "campaign.h5"), "--drop-mn", "0.1", "--drop-frac", "0.0001",
               "--json"])
    touchy = json.loads(capsys.readouterr().out)
    assert rc == 0 and touchy["false_detections"] > 0
    early = [r for r in touchy["rows"] if r["false_detection"]]
    assert all(r["rupture_ms"] < r["tear_ms"] for r in early)
    with pytest.raises(ConfigError, match="12 traces"):
        load_trace(tmp_path / "campaign.h5")
