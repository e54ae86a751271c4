"""Identification experiments on a rig: the waveform through the real-time loop after a lead-in, the
record identified like the simulator's."""

import json
import sys

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.experiments.identification import sine_samples, sweep_samples
from cellpuncture.experiments.rig import LEAD_RATE_V_PER_S, lead_in, waveform_on_rig
from cellpuncture.hardware.backends.sim import SimRig
from cellpuncture.hardware.interfaces import DeviceGone
from cellpuncture.identification.workflow import identify_all
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.sim.conditions import get_conditions

HIL_PLANT = get_conditions("hil").apply(get_plant("book-ch3-lightly-damped"))


class Recording:
    """A rig that records what is written to it (and can fail after ``fail_after`` writes)."""

    def __init__(self, rig, fail_after=None):
        self.rig, self.fail_after, self.writes = rig, fail_after, []
        self.actuator, self.displacement, self.clock = self, rig.displacement, rig.clock
        self.v_min, self.v_max, self.u0 = rig.v_min, rig.v_max, rig.u0

    def write(self, volts):
        if self.fail_after is not None and len(self.writes) >= self.fail_after:
            raise DeviceGone("unplugged")
        self.writes.append(volts)
        self.rig.write(volts)

    def close(self):
        pass


def test_the_lead_in_ramps_from_the_held_voltage_and_rests():
    u = lead_in(7.0, 60.0, 1e-3)
    assert np.max(np.abs(np.diff(np.concatenate([[7.0], u])))) <= LEAD_RATE_V_PER_S * 1e-3 + 1e-12
    assert np.all(u[-500:] == 60.0) and u[-501] == 60.0  # the ramp ends on it, then 0.5 s of rest
    assert lead_in(60.0, 60.0, 1e-3).size == 501


def test_a_rig_record_identifies_the_rig_it_came_from():
    """The swept sine and the large sine at 1 kHz on the in-process rig (the hil conditions' plant),
    each after a lead-in that never steps: identify_all recovers C and ke within 1 %, d and xi1, xi2
    within 3 %; xi3 (a fortieth of xi2) is not held to a figure."""
    rig = Recording(SimRig(HIL_PLANT, 1e-3))
    held = rig.u0  # at rest at 10 um
    sw_u = sweep_samples(v_min=0.0, v_max=120.0, dt=1e-3, duration_s=10.0)
    sw = waveform_on_rig(sw_u, rig, 1000.0, HIL_PLANT, realtime=False)
    si_u = sine_samples(v_min=0.0, v_max=120.0, dt=1e-3, duration_s=5.0)
    rig.u0 = rig.rig.u0
    si = waveform_on_rig(si_u, rig, 1000.0, HIL_PLANT, realtime=False)
    assert not sw.safe_stop and sw.data.n == sw_u.size and np.array_equal(sw.data.u, sw_u)
    assert si.data.n == si_u.size and np.array_equal(si.data.u, si_u) and si.data.t[0] == 0.0
    w = np.concatenate([[held], rig.writes])
    steps = np.abs(np.diff(w))
    assert steps.max() <= max(LEAD_RATE_V_PER_S * 1e-3, np.abs(np.diff(sw_u)).max()) + 1e-9
    res = identify_all(sw.data, si.data, mass_kg=0.023, seed=0)
    st = HIL_PLANT.stage
    for k, rel in (("damping_ns_per_m", 0.01), ("stiffness_n_per_m", 0.01), ("d_m_per_v", 0.03), ("xi1", 0.03),
                   ("xi2", 0.03)):
        assert res.values[k] == pytest.approx(getattr(st, k), rel=rel), k


def test_a_rig_that_fails_mid_waveform_keeps_what_it_recorded():
    u = sine_samples(v_min=0.0, v_max=120.0, dt=1e-3, duration_s=2.0)
    rig = Recording(SimRig(HIL_PLANT, 1e-3))
    lead = lead_in(rig.u0, 0.0, 1e-3).size
    rig.fail_after = lead + 700
    res = waveform_on_rig(u, rig, 1000.0, HIL_PLANT, realtime=False)
    assert res.safe_stop and "device gone: unplugged" in res.stop_reason
    assert res.samples == 700 and res.data.n == 700 and np.array_equal(res.data.u, u[:700])
    rig = Recording(SimRig(HIL_PLANT, 1e-3), fail_after=lead + 100)  # too few samples to be a record
    res = waveform_on_rig(u, rig, 1000.0, HIL_PLANT, realtime=False)
    assert res.safe_stop and res.data is None and res.samples == 100


def test_a_waveform_beyond_the_rig_is_refused_with_nothing_written():
    rig = Recording(SimRig(HIL_PLANT, 1e-3))
    rig.v_max = 100.0
    with pytest.raises(ConfigError, match=r"spans 0..110 V, beyond the rig's actuator \(valid: 0 <= u <= 100 V\)"):
        waveform_on_rig(sine_samples(v_min=0.0, v_max=120.0, high_v=110.0, dt=1e-3, duration_s=1.0), rig, 1000.0,
                        HIL_PLANT, realtime=False)
    assert rig.writes == []


@pytest.mark.parametrize("argv,needle", [
    (["experiment", "sine", "--backend", "hil", "--noise-um", "0.1"], "--noise-um is the simulator's"),
    (["experiment", "sweep", "--backend", "hil", "--f1", "600"], "--f1 = 600.0 is out of range"),
    (["experiment", "sweep", "--backend", "hil", "--dt", "2e-3", "--f1", "900"], "--f1 = 900.0 is out of range"),
    (["experiment", "sine", "--backend", "daqmx"], "--backend daqmx needs --rig"),
    (["experiment", "sine", "--backend", "usb"], "--backend = 'usb' is not valid"),
])
def test_bad_rig_experiment_options(capsys, tmp_path, argv, needle):
    out = tmp_path / "x.csv"
    rc = main(argv + ["--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1 and not out.exists()


def test_a_rig_file_fixes_the_period(capsys, tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text('[rig]\nbackend = "hil"\nrate_hz = 1000.0\n')
    rc = main(["experiment", "sine", "--rig", str(p), "--dt", "1e-4", "--out", str(tmp_path / "x.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "--dt = 0.0001 is not the rig's period (valid: 0.001 s at its 1000 Hz)" in err


def test_a_sine_on_the_daqmx_stand_in_ramps_in_from_0_v(capsys, tmp_path, monkeypatch):
    """On the DAQ stand-in (its laser stuck at 50 um) the sine starts at 60 V: the rig holds 0 V (read
    back), so the writes ramp up at 60 V/s, rest, then play the sine, all within 0..120 V, and closing
    ramps down to 0 V over 50 ms; the record is written."""
    from test_rig_daqmx import RIG, Script

    s = Script()
    for k, v in s.modules.items():
        monkeypatch.setitem(sys.modules, k, v)
    p = tmp_path / "rig.toml"
    p.write_text(RIG)
    out = tmp_path / "si.csv"
    rc = main(["experiment", "sine", "--rig", str(p), "--low-v", "60", "--high-v", "70", "--duration", "0.3",
               "--out", str(out)])
    assert rc == 0 and out.exists(), capsys.readouterr()
    volts = np.array([(c[2] + 5.0) * 12 for c in s.calls if c[1] == "write"])
    run, close = volts[:-51], volts[-51:]  # closing: a 50 ms ramp down from the last, then the amplifier's 0 V
    assert np.abs(np.diff(run)).max() <= 0.06 + 1e-6 and run.min() >= 0 and run.max() <= 120
    assert run[0] == pytest.approx(0.06) and run[-1] == pytest.approx(60.0 + 10.0 * 0.5 * (1 - np.cos(0.6 * np.pi)))
    assert np.allclose(close[:-1], run[-1] * (1 - np.arange(1, 51) / 50)) and close[-1] == 0.0
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert rows.shape == (301, 3) and np.all(rows[:, 2] == 50.0)


def test_experiments_on_the_emulator_identify_it(capsys, tmp_path, free_port):
    """The swept sine (4 s, to 400 Hz) and the large sine (2 s) on the emulator in real time at 1 kHz,
    then ``identify all``: the emulator's own C, ke and d within 5 % (up to five tries: a busy
    machine's long stall spoils a record; a few late periods do not. At stop 37 one CI run's three
    tries in a row left the damping undetermined, where the test passes alone six times of six)."""
    from test_hardware import _emulator

    st = HIL_PLANT.stage
    for _ in range(5):
        sw, si = tmp_path / "sw.csv", tmp_path / "si.csv"
        rcs = []
        for kind, f, extra in (("sweep", sw, ["--duration", "4"]), ("sine", si, ["--duration", "2"])):
            port = free_port()
            emu = _emulator(port)
            try:
                rcs.append(main(["experiment", kind, "--backend", "hil", "--port", str(port), "--out", str(f)]
                                + extra))
            finally:
                emu.kill()
                emu.communicate(timeout=10)
        capsys.readouterr()
        if rcs != [0, 0]:
            continue
        rc = main(["identify", "all", "--sweep", str(sw), "--sine", str(si), "--mass", "0.023", "--json",
                   "--out", str(tmp_path / "rig.toml")])
        obj = json.loads(capsys.readouterr().out)
        if rc == 0 and all(abs(obj[k] / getattr(st, k) - 1) < 0.05
                           for k in ("damping_ns_per_m", "stiffness_n_per_m", "d_m_per_v")):
            break
    assert rcs == [0, 0]
    for k in ("damping_ns_per_m", "stiffness_n_per_m", "d_m_per_v"):
        assert obj[k] == pytest.approx(getattr(st, k), rel=0.05), k
