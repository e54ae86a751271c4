"""Rig files for a LabJack T7 and the ljm backend against a scripted stand-in for ``labjack.ljm`` with the
book's stage behind its DAC and its inputs."""

import json
import sys
import types

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.control import make_controller
from cellpuncture.core.errors import ConfigError
from cellpuncture.hardware.backends.sim import SimRig
from cellpuncture.hardware.loop import LoopSettings, run_loop
from cellpuncture.hardware.rig import ljm_ain_range, load_rig
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.sim.conditions import get_conditions
from cellpuncture.sim.references import Sine, triangle_slow

RIG = """[rig]
name = "t7-rig"
backend = "ljm"
rate_hz = 1000.0

[actuator]
channel = "DAC0"
v_max = 120.0

[displacement]
channel = "AIN0"
scale_um_per_v = 10.0
"""

FORCE = """
[force]
channel = "AIN2"
input_v_min = -1.0
input_v_max = 1.0
scale_mn_per_v = 200.0
"""

PERIOD_S = 1e-3
WATCHDOG = ["WATCHDOG_ENABLE_DEFAULT", "WATCHDOG_TIMEOUT_S_DEFAULT", "WATCHDOG_DAC0_ENABLE_DEFAULT",
            "WATCHDOG_DAC0_DEFAULT"]


class LjmError(Exception):
    pass


class T7:
    """A stand-in for ``labjack.ljm``: records every exchange; behind DAC0 an amplifier of the rig file's
    gain drives the book's simulated stage (one period per DAC write, at rest at 0 um), AIN0 reads its laser through the
    file's 10 um/V, AIN2 reads ``force_v``.  A packet's frames run in order, and the stage moves on
    only after the packet (its inputs are sampled as the DAC is set); ``fail_at`` makes that exchange
    raise."""

    DAC = {"DAC0": 1000, "DAC1": 1002}

    def __init__(self, gain=24.0, offset_v=0.0):
        self.calls = []
        self.gain, self.offset = gain, offset_v
        # at rest at 0 um, where the 0 V a rig holds when it opens leaves it
        plant = get_conditions("hil").apply(get_plant("book-ch3-lightly-damped"))
        SimRig(plant, PERIOD_S).write(0.0)  # its kernels compiled now, not in a real-time loop's first period
        self.stage = SimRig(plant, PERIOD_S, x0=0.0)
        self.force_v = 0.05
        self.fail_at = None
        self.open_error = None
        self.truth = []
        self.registers = {}  # what eWriteNames set (the watchdog's settings persist in a T7's flash)
        self.exchanges = 0
        self.dac_now = 0.0  # what DAC0 holds (its power-up default: the amplifier's 0 V)
        t7 = self

        def exchange():
            t7.exchanges += 1
            if t7.fail_at is not None and t7.exchanges >= t7.fail_at:
                raise LjmError("LJME_RECONNECT_FAILED")

        def sample(addr):
            if addr == 0:
                return t7.stage.read(0.0)[0] / 10e-6
            return t7.force_v() if callable(t7.force_v) else t7.force_v

        def set_dac(v):
            t7.truth.append(t7.stage.x)  # where the stage is as the command goes out
            t7.dac_now = v
            t7.stage.write(t7.gain * (v + t7.offset))

        def openS(device_type, connection, identifier):
            t7.calls.append(("openS", device_type, connection, identifier))
            if t7.open_error:
                raise LjmError(t7.open_error)
            return 7

        def eWriteNames(handle, n, names, values):
            t7.calls.append(("eWriteNames", handle, n, list(names), list(values)))
            t7.registers.update(zip(names, values))

        def eReadNames(handle, n, names):
            t7.calls.append(("eReadNames", handle, n, list(names)))
            return [float(t7.registers.get(nm, 0.0)) for nm in names]

        def namesToAddresses(n, names):
            t7.calls.append(("namesToAddresses", n, list(names)))
            addrs = [t7.DAC[nm] if nm in t7.DAC else 2 * int(nm[3:]) for nm in names]
            return addrs, [3] * n

        def eReadAddresses(handle, n, addrs, types_):
            exchange()
            t7.calls.append(("eReadAddresses", n, list(addrs)))
            return [sample(a) for a in addrs]

        def eWriteAddress(handle, addr, type_, value):
            exchange()
            t7.calls.append(("eWriteAddress", addr, round(value, 9)))
            set_dac(value)

        def eAddresses(handle, n, addrs, types_, writes, counts, values):
            exchange()
            t7.calls.append(("eAddresses", n, list(addrs), list(writes), round(values[0], 9)))
            out, dac = [], None
            for a, w, v in zip(addrs, writes, values):
                if w == 1:
                    dac = v
                    out.append(v)
                else:
                    out.append(sample(a))
            if dac is not None:
                set_dac(dac)
            return out

        def eWriteName(handle, name, value):
            t7.calls.append(("eWriteName", name, round(value, 9)))
            if name in t7.DAC:
                t7.dac_now = value

        def eReadName(handle, name):
            t7.calls.append(("eReadName", name))
            return t7.dac_now if name in t7.DAC else float(t7.registers.get(name, 0.0))

        def close(handle):
            t7.calls.append(("close", handle))

        mod = types.ModuleType("labjack.ljm")
        for f in (openS, eWriteNames, eReadNames, namesToAddresses, eReadAddresses, eWriteAddress, eAddresses,
                  eWriteName, eReadName, close):
            setattr(mod, f.__name__, f)
        mod.LJMError = LjmError
        mod.constants = types.SimpleNamespace(READ=0, WRITE=1, FLOAT32=3)
        pkg = types.ModuleType("labjack")
        pkg.ljm = mod
        self.modules = {"labjack": pkg, "labjack.ljm": mod}

    def written(self):
        """The amplifier's voltages the loop wrote (the packets' and the single writes' DAC values)."""
        return [self.gain * (c[-1] + self.offset) for c in self.calls if c[0] in ("eAddresses", "eWriteAddress")]


def install_t7(monkeypatch) -> T7:
    """A stand-in T7 behind ``labjack.ljm`` (its modules in ``sys.modules``) for one test."""
    s = T7()
    for k, v in s.modules.items():
        monkeypatch.setitem(sys.modules, k, v)
    return s


def t7_rig(tmp_path, text: str):
    """The T7 rig (not real-time) of a rig file holding ``text``, and the file."""
    from cellpuncture.hardware.backends.ljm import LjmRig

    p = tmp_path / "t7.toml"
    p.write_text(text)
    return LjmRig(load_rig(p), realtime=False), p


@pytest.fixture
def t7(monkeypatch):
    return install_t7(monkeypatch)


@pytest.fixture
def rig_file(tmp_path):
    p = tmp_path / "t7.toml"
    p.write_text(RIG)
    return p


def test_a_t7_rig_file_takes_the_t7s_defaults(rig_file):
    cfg = load_rig(rig_file)
    assert (cfg.backend, cfg.ao_channel, cfg.ai_channel) == ("ljm", "DAC0", "AIN0")
    assert (cfg.dac_v_min, cfg.dac_v_max, cfg.gain, cfg.input_offset_v) == (0.0, 5.0, 24.0, 0.0)  # 0-5 V -> 0-120 V
    assert (cfg.ljm_connection, cfg.ljm_identifier, cfg.ljm_resolution_index, cfg.ljm_one_transaction) == \
        ("USB", "ANY", 1, True)
    assert [ljm_ain_range(-v, v) for v in (0.005, 0.01, 0.05, 1.0, 2.0, 10.0)] == [0.01, 0.01, 0.1, 1.0, 10.0, 10.0]


BAD_T7 = {
    "ni-channel": ('channel = "DAC0"', 'channel = "Dev1/ao0"', "[actuator] channel = 'Dev1/ao0' is not a T7 output"),
    "ni-input": ('channel = "AIN0"', 'channel = "Dev1/ai0"', "[displacement] channel = 'Dev1/ai0' is not a T7 input"),
    "dac-10v": ("v_max = 120.0", "v_max = 120.0\ndac_v_max = 10.0", "dac_v_max = 10.0 is beyond the T7's DAC "
                                                                    "(valid: 0 <= value <= 5 V)"),
    "bipolar-dac": ("v_max = 120.0", "v_max = 120.0\ndac_v_min = -5.0", "dac_v_min = -5.0 is beyond the T7's DAC"),
    "amp-beyond": ("v_max = 120.0", "v_max = 150.0", "v_max = 150.0 is beyond what the DAQ can command"),
    "resolution": ("", "\n[ljm]\nresolution_index = 13\n", "[ljm] resolution_index = 13 is out of range (valid: "
                                                           "1..8 on a T7, 1..12 on a T7-Pro)"),
    "connection": ("", "\n[ljm]\nconnection = 'serial'\n", "[ljm] connection = 'SERIAL' is not valid"),
    "not-bool": ("", "\n[ljm]\none_transaction = 'yes'\n", "[ljm] one_transaction = 'yes' must be true or false"),
    "stage": ("", '\n[stage]\ndrive_channel = "DAC1"\ndrive_n_per_v = 4.0\nencoder_channel = "DIO0"\n'
                  'encoder_um_per_pulse = 0.02\n', "[stage] is not driven by the ljm backend"),
    "same-input": ("", FORCE.replace("AIN2", "AIN0"), "[force] channel = 'AIN0' is the displacement's too"),
}


@pytest.mark.parametrize("case", sorted(BAD_T7))
def test_bad_t7_rig_files_are_refused_in_one_line(tmp_path, capsys, case):
    old, new, needle = BAD_T7[case]
    text = RIG.replace(old, new, 1) if old else RIG + new
    p = tmp_path / "t7.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_rig(p)
    assert needle in str(err.value)
    rc = main(["rig", "check", "--rig", str(p)])
    out = capsys.readouterr().err
    assert rc == 2 and out.count("\n") == 1 and "Traceback" not in out, out


def test_an_ljm_table_is_for_the_ljm_backend(tmp_path):
    from test_rig_daqmx import RIG as NI

    p = tmp_path / "ni.toml"
    p.write_text(NI + "\n[ljm]\nconnection = 'USB'\n")
    with pytest.raises(ConfigError, match=r"\[ljm\] is for the ljm backend \(backend = 'daqmx'\)"):
        load_rig(p)


def test_ljm_call_sequence_one_exchange_a_period(t7, tmp_path):
    """The T7 opened as the file says, each input configured (single-ended, the smallest range that
    holds its span, the resolution, auto settling), addresses resolved once; then a write is one packet
    that sets the DAC and samples both inputs, and the next read returns that sample with no exchange;
    close ramps the amplifier from the 60 V it holds to 0 V over 50 ms (a packet a period), then sets
    its 0 V.  What DAC0 holds is read back as it opens (the loops start from it).  The T7's watchdog,
    off in a new one, is read, then written in LabJack's order (disabled, timeout, DAC0's action and
    value, enabled) to put 0 V on after 2 s."""
    from cellpuncture.hardware.backends.ljm import LjmRig

    p = tmp_path / "t7.toml"
    p.write_text(RIG + FORCE + "\n[ljm]\nconnection = 'ethernet'\nidentifier = '192.168.1.207'\n")
    rig = LjmRig(load_rig(p), realtime=False)
    x0, _ = rig.read(0.01)  # nothing sampled yet: its own exchange
    rig.write(60.0)  # 60 V / 24 = 2.5 V at the DAC
    x1, t1 = rig.read(0.01)  # the packet's sample: no exchange
    f1, tf1 = rig.force.read(0.01)
    assert rig.exchanges == 2 and rig.held_at_open == "0.00 V, read back from DAC0"
    rig.close()
    ramp = [("eAddresses", 3, [1000, 0, 4], [1, 0, 0], round(2.5 * (1 - i / 50), 9)) for i in range(1, 51)]
    assert t7.calls == [
        ("openS", "T7", "ETHERNET", "192.168.1.207"),
        ("eWriteNames", 7, 8, ["AIN0_NEGATIVE_CH", "AIN0_RANGE", "AIN0_RESOLUTION_INDEX", "AIN0_SETTLING_US",
                               "AIN2_NEGATIVE_CH", "AIN2_RANGE", "AIN2_RESOLUTION_INDEX", "AIN2_SETTLING_US"],
         [199, 10.0, 1, 0, 199, 1.0, 1, 0]),
        ("namesToAddresses", 2, ["AIN0", "AIN2"]), ("namesToAddresses", 1, ["DAC0"]), ("eReadName", "DAC0"),
        ("eReadNames", 7, 4, WATCHDOG), ("eWriteNames", 7, 5, [WATCHDOG[0], *WATCHDOG[1:], WATCHDOG[0]],
                                         [0, 2, 1, 0.0, 1]),
        ("eReadAddresses", 2, [0, 4]),
        ("eAddresses", 3, [1000, 0, 4], [1, 0, 0], 2.5),
        *ramp,
        ("eWriteName", "DAC0", 0.0), ("close", 7),
    ]
    assert x1 == pytest.approx(x0, abs=0.1e-6)  # sampled as the DAC was set
    assert f1 == pytest.approx(0.05 * 0.2) and tf1 == t1
    rig.close()  # a second close does nothing
    assert t7.calls[-1] == ("close", 7)


def test_ljm_two_exchanges_a_period_read_fresh_inputs(t7, tmp_path):
    from cellpuncture.hardware.backends.ljm import LjmRig

    p = tmp_path / "t7.toml"
    p.write_text(RIG + "\n[ljm]\none_transaction = false\nresolution_index = 4\n")
    rig = LjmRig(load_rig(p), realtime=False)
    rig.read(0.01)
    rig.write(120.0)
    rig.read(0.01)
    rig.close()
    assert t7.calls[1][4] == [199, 10.0, 4, 0] and t7.calls[4] == ("eReadName", "DAC0")
    names = [c[0] for c in t7.calls[7:]]
    assert names == ["eReadAddresses", "eWriteAddress", "eReadAddresses", *["eWriteAddress"] * 50, "eWriteName",
                     "close"]  # close: the ramp from 120 V, one write a period, then the amplifier's 0 V
    assert t7.calls[8] == ("eWriteAddress", 1000, 5.0) and rig.exchanges == 3 + 50


def _track(t7, rig_file, controller, one_transaction, duration=2.0):
    from cellpuncture.hardware.backends.ljm import LjmRig

    text = RIG + ("" if one_transaction else "\n[ljm]\none_transaction = false\n")
    rig_file.write_text(text)
    rig = LjmRig(load_rig(rig_file), realtime=False)
    ctrl = make_controller(controller, get_plant("book-ch3-lightly-damped"), conditions="hil")
    res = run_loop(ctrl, rig, triangle_slow(), LoopSettings(rate_hz=1000.0, duration_s=duration, realtime=False))
    rig.loop_exchanges = rig.exchanges
    t7.loop_written, t7.loop_truth = t7.written(), list(t7.truth)  # the loop's (closing then ramps down)
    rig.close()
    return res, rig


@pytest.mark.parametrize("controller", ["fontsm-tde", "fpid-tde"])
def test_a_loop_on_the_t7_tracks_with_one_exchange_a_period_and_writes_only_the_range(t7, rig_file, controller):
    """The loop through the stand-in T7: one exchange a period (and two for the first readings), only
    0-120 V written, and the inputs a period old cost little: the stage's RMSE on the triangle within
    1.5x of the two-exchange loop's (fresh inputs), on the same simulated stage from 0.2 s on."""
    res1, rig1 = _track(t7, rig_file, controller, True)
    w, x1 = t7.loop_written, np.array(t7.loop_truth)
    t7.__init__()  # a fresh stage for the second loop (the modules already point at this stand-in)
    res2, rig2 = _track(t7, rig_file, controller, False)
    x2 = np.array(t7.loop_truth)
    assert not res1.safe_stop and not res2.safe_stop
    assert rig1.loop_exchanges == 2000 + 2 and rig2.loop_exchanges == 2 * 2000 + 1  # + the first readings
    assert min(w) >= 0.0 and max(w) <= 120.0 and len(w) == 2000
    # the stage's true position against the triangle, once the start's step (the stage at 0 um, the
    # triangle at 10 um) has settled: the loop fed inputs a period old makes them track, the stage leads
    e1, e2 = (float(np.sqrt(np.mean((x - r.xd)[r.t >= 0.2] ** 2))) for x, r in ((x1, res1), (x2, res2)))
    print(controller, e1, e2)
    assert e2 < 0.2e-6, e2
    assert e1 < 1.5 * e2, (e1, e2)


def test_a_dac_left_holding_a_voltage_is_where_the_loop_starts_and_closing_ramps_down_from(t7, rig_file):
    """DAC0 left at 2.5 V by its last user (60 V on the piezo): the rig reads it back as it opens, the
    loop's first write is near 60 V (before, the rig took 0 V and its first write stepped the piezo down
    60 V), and closing ramps down linearly over 50 ms from where the loop left it."""
    from cellpuncture.hardware.backends.ljm import LjmRig

    t7.dac_now = 2.5
    rig = LjmRig(load_rig(rig_file), realtime=False)
    assert rig.u0 == pytest.approx(60.0) and rig.held_at_open == "60.00 V, read back from DAC0"
    res = run_loop(make_controller("pid", get_plant("book-ch3-lightly-damped")), rig,
                   Sine(amplitude_m=0.0, offset_m=0.0), LoopSettings(rate_hz=1000.0, duration_s=0.05, realtime=False))
    assert not res.safe_stop and abs(res.u[0] - 60.0) < 1.0, res.u[:3]  # (held where the laser reads, 0 um)
    n, held = len(t7.calls), rig.u0
    rig.close()
    ramp = [24.0 * c[-1] for c in t7.calls[n:] if c[0] == "eAddresses"]
    assert len(ramp) == 50 and ramp[-1] == 0.0 and np.allclose(np.diff([held, *ramp]), -held / 50, atol=1e-5)
    assert t7.calls[-2:] == [("eWriteName", "DAC0", 0.0), ("close", 7)]


def test_a_t7_that_goes_away_mid_run_ends_in_a_safe_stop(t7, rig_file):
    from cellpuncture.hardware.backends.ljm import LjmRig

    rig = LjmRig(load_rig(rig_file), realtime=False)
    t7.fail_at = 200
    res = run_loop(make_controller("pid", get_plant("book-ch3-lightly-damped")), rig, Sine(duration_s=0.5),
                   LoopSettings(rate_hz=1000.0, duration_s=0.5, realtime=False))
    rig.close()
    assert res.safe_stop and res.stop_reason == "device gone: ljm write failed (LJME_RECONNECT_FAILED)"
    assert len(res.t) == 197 and t7.calls[-2:] == [("eWriteName", "DAC0", 0.0), ("close", 7)]


def test_a_t7_that_cannot_be_opened_or_is_not_installed_says_so_in_one_line(t7, rig_file, capsys, monkeypatch):
    t7.open_error = "LJME_DEVICE_NOT_FOUND"
    rc = main(["rig", "check", "--rig", str(rig_file), "--json"])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and obj["hardware"] == ("not available: ljm: cannot set up the T7 (USB, ANY): "
                                           "LJME_DEVICE_NOT_FOUND")
    monkeypatch.setitem(sys.modules, "labjack", None)  # no labjack-ljm installed
    rc = main(["run", "--controller", "pid", "--reference", "sine", "--rig", str(rig_file), "--duration", "0.02"])
    err = capsys.readouterr().err
    assert rc == 2 and "the ljm backend needs the optional 'labjack' extra" in err and err.count("\n") == 1


def test_run_and_rig_check_on_the_t7_from_the_cli(t7, rig_file, capsys):
    rc = main(["rig", "check", "--rig", str(rig_file), "--json"])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and obj["hardware"] == "present" and obj["rig"]["ljm_one_transaction"] is True
    e = obj["exchanges"]  # the stand-in answers in microseconds (its slowest of 50: whatever the machine did)
    assert e["per_period"] == 1 and e["p50_ms"] < 0.5 and e["fits"] == (e["max_ms"] <= 0.75)
    assert obj["readings"]["displacement_um"] == pytest.approx(0.0, abs=0.5)  # the stage at rest at 0 um
    assert obj["readings"]["amplifier_at_open_V"] == 0.0  # what DAC0 held, read back
    assert obj["readings"]["amplifier_at_open"] == "0.00 V, read back from DAC0"
    rc = main(["run", "--controller", "pid", "--reference", "sine", "--rig", str(rig_file), "--duration", "0.02",
               "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["periods"] == 20 and not out["safe_stop"]


def test_rig_check_says_whether_a_period_holds_the_t7s_exchanges():
    """LabJack's 0.6-0.7 ms an exchange on USB high-speed (datasheet table A.1.2): one a period fits 1 kHz,
    two do not; 2.2 ms on full-speed USB fits neither."""
    from cellpuncture.cli_rig import exchange_budget

    hs, fs = np.full(50, 0.65e-3), np.full(50, 2.2e-3)
    assert exchange_budget(hs, 1000.0, 1)["fits"] and not exchange_budget(hs, 1000.0, 2)["fits"]
    assert exchange_budget(hs, 500.0, 2)["fits"] and not exchange_budget(fs, 1000.0, 1)["fits"]
    v = exchange_budget(hs, 1000.0, 2)["verdict"]
    assert v.startswith("does not fit: 2 x 0.650 ms is more than 0.75 of the period"), v


def test_a_t7_bridge_is_calibrated_with_standard_weights(t7, tmp_path, capsys, monkeypatch):
    """calibrate-force on the T7's AIN2: the scale back within 0.2 %, one exchange a sample (the hold's
    write samples the bridge), the amplifier held at 0 V."""
    from test_rig_daqmx import Bridge

    p = tmp_path / "t7.toml"
    p.write_text(RIG + FORCE.replace("-1.0", "-10.0").replace("= 1.0", "= 10.0"))
    bridge = Bridge([0, 10, 20])
    t7.force_v = lambda: bridge.read()[1]
    monkeypatch.setattr("builtins.input", bridge.hang)
    rc = main(["rig", "calibrate-force", "--rig", str(p), "--weights-g", "0,10,20", "--hold-s", "0.2",
               "--settle-s", "0", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and s["scale_mn_per_v"] == pytest.approx(25.0, rel=2e-3) and len(bridge.prompts) == 3
    assert set(t7.written()) == {0.0} and t7.exchanges == 3 * 200  # held at 0 V, one packet a sample


def test_a_puncture_on_the_t7_from_the_cli_trips_safely_with_no_embryo(t7, tmp_path, capsys):
    """``rig puncture`` on a T7 with a force bridge: the same supervisor, the bridge tared at rest (its
    10 mN offset), no contact ever comes (no embryo behind the stand-in), so the approach runs past its
    travel and trips into the safe retract, exit status 3, only 0-120 V written; a row needs a stage."""
    p = tmp_path / "t7.toml"
    p.write_text(RIG + FORCE)
    rc = main(["rig", "puncture", "--rig", str(p), "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 3 and s["outcome"] == "no_contact" and s["backend"] == "ljm"
    w = t7.written()
    assert len(w) > 100 and min(w) >= 0.0 and max(w) <= 120.0
    assert s["laser_delay_samples"] == 1 and s["flexure_N_per_mm"] == 10.0 and s["deformation_um"] is None
    late = tmp_path / "t7_late.toml"  # a laser 3 ms behind the force: the survival estimates undo 3 samples
    late.write_text((RIG + FORCE).replace("[displacement]\n", "[displacement]\nlatency_ms = 3.0\n", 1))
    assert "latency_ms = 3.0" in late.read_text()
    assert main(["rig", "puncture", "--rig", str(late), "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["laser_delay_samples"] == 3
    rc = main(["rig", "puncture", "--rig", str(p), "--embryos", "3"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err


def test_a_t7_record_identifies_the_stage_with_its_inputs_a_period_late(t7, rig_file):
    """An 8 s swept sine through the T7 in both modes, then the linear fit with the mass weighed: the
    stand-in's stage's C and ke within 5 % either way (measured: C -4.5 %, ke -0.9 % in both), the
    two modes' fits within 1 % and 0.1 % of each other, and the one-exchange mode's inputs found one
    sample later (the fit tries delays of 0-3 samples)."""
    from cellpuncture.experiments.identification import sweep_samples
    from cellpuncture.experiments.rig import waveform_on_rig
    from cellpuncture.hardware.backends.ljm import LjmRig
    from cellpuncture.identification.workflow import identify_linear

    true = t7.stage.plant.stage
    model = get_conditions("hil").apply(get_plant("book-ch3-lightly-damped"))
    fits = {}
    for one in (True, False):
        t7.__init__()
        rig_file.write_text(RIG + f"\n[ljm]\none_transaction = {str(one).lower()}\n")
        rig = LjmRig(load_rig(rig_file), realtime=False)
        u = sweep_samples(v_min=0.0, v_max=120.0, duration_s=8.0, dt=PERIOD_S)
        exp = waveform_on_rig(u, rig, 1000.0, model, realtime=False, source="ljm")
        rig.close()
        assert not exp.safe_stop and exp.samples == u.size
        fits[one] = identify_linear(exp.data, mass_kg=true.mass_kg)
    for one, fit in fits.items():
        assert fit.values["damping_ns_per_m"] == pytest.approx(true.damping_ns_per_m, rel=0.05), one
        assert fit.values["stiffness_n_per_m"] == pytest.approx(true.stiffness_n_per_m, rel=0.05), one
    for k, rel in (("damping_ns_per_m", 0.01), ("stiffness_n_per_m", 0.001)):
        assert fits[True].values[k] == pytest.approx(fits[False].values[k], rel=rel), k
    assert fits[True].extra["delay_samples"] == fits[False].extra["delay_samples"] + 1


def test_with_labjacks_wrapper_but_not_its_library_the_t7_is_one_line_and_json_stays_clean(rig_file):
    """The real ``labjack-ljm`` (a dev dependency) on a machine without LabJack's libLabJackM: the
    wrapper prints its failure on standard output when imported and imports anyway; ``rig check
    --json`` still prints one JSON object saying the library is missing, and ``run`` exits 2 with one
    line (a fresh process, so the wrapper's first import happens there)."""
    import subprocess

    cmd = [sys.executable, "-m", "cellpuncture.cli"]
    chk = subprocess.run(cmd + ["rig", "check", "--rig", str(rig_file), "--json"], capture_output=True, text=True,
                         timeout=120)
    obj = json.loads(chk.stdout)
    assert chk.returncode == 0 and obj["hardware"].startswith("not available: ljm: LabJack's LJM library is not "
                                                              "installed ("), obj["hardware"]
    run = subprocess.run(cmd + ["run", "--controller", "pid", "--reference", "sine", "--rig", str(rig_file)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stdout == "" and run.stderr.count("\n") == 1, (run.stdout, run.stderr)
    assert "install it from labjack.com/ljm" in run.stderr


def test_a_writes_sample_gone_stale_is_not_returned(t7, rig_file):
    """In real time, a read more than two periods after the last write (a pause between two runs)
    makes its own exchange rather than return the write's sample."""
    from cellpuncture.hardware.backends.ljm import LjmRig

    class Clock:  # the rig's clock, set by hand (the wall clock's pauses are the machine's)
        t = 100.0

        def now(self):
            return self.t

    rig = LjmRig(load_rig(rig_file), realtime=True)
    rig.clock = clock = Clock()
    rig.write(24.0)
    clock.t += 1.9e-3
    _, t1 = rig.read(0.01)  # 1.9 periods on: the write's sample
    n = rig.exchanges
    rig.write(24.0)
    clock.t += 2.1e-3
    _, t2 = rig.read(0.01)  # 2.1 periods on: an exchange of its own
    assert n == 1 and t1 == 100.0 and rig.exchanges == 3 and t2 == pytest.approx(100.0 + 4.0e-3)
    assert t7.calls[-1][0] == "eReadAddresses"
    rig.close()


def test_the_t7s_watchdog_is_written_only_where_its_flash_differs(t7, rig_file):
    """Opened again with the same file, the watchdog's settings are read and left alone (each write
    wears the T7's flash); a new timeout writes them again; ``watchdog_s = 0`` touches nothing; an
    amplifier offset makes the watchdog's DAC value the offset's 0 V."""
    from cellpuncture.hardware.backends.ljm import LjmRig

    def opened(text):
        rig_file.write_text(text)
        n = len(t7.calls)
        rig = LjmRig(load_rig(rig_file), realtime=False)
        rig.close()
        return rig.watchdog_written, [c for c in t7.calls[n:] if c[0] in ("eReadNames", "eWriteNames")
                                      and c[3][0].startswith("WATCHDOG")]

    assert opened(RIG)[0] is True
    assert opened(RIG) == (False, [("eReadNames", 7, 4, WATCHDOG)])
    written, calls = opened(RIG + "\n[ljm]\nwatchdog_s = 10\n")
    assert written and calls[-1][4] == [0, 10, 1, 0.0, 1]
    assert opened(RIG + "\n[ljm]\nwatchdog_s = 0\n") == (False, [])
    written, calls = opened(RIG.replace("v_max = 120.0", "v_max = 80.0\ninput_offset_v = -1.0\ngain = 20.0")
                            + "\n[ljm]\nwatchdog_s = 10\n")
    assert written and calls[-1][4] == [0, 10, 1, 1.0, 1]  # 0 V at the amplifier: 1 V at the DAC
    for bad, needle in (("watchdog_s = 7200", "[ljm] watchdog_s = 7200 is out of range (valid: 0..3600 s"),
                        ("watchdog_s = 1.5", "[ljm] watchdog_s = 1.5 must be an int")):
        rig_file.write_text(RIG + f"\n[ljm]\n{bad}\n")
        with pytest.raises(ConfigError) as err:
            load_rig(rig_file)
        assert needle in str(err.value), str(err.value)
