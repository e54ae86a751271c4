"""Rig files and the NI-DAQmx backend against a scripted stand-in for the nidaqmx task API."""

import json
import sys
import types

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.control import make_controller
from cellpuncture.core.errors import ConfigError
from cellpuncture.hardware.loop import LoopSettings, run_loop
from cellpuncture.hardware.rig import load_rig
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.sensors import ForceSensorParams
from cellpuncture.sim.references import Sine

RIG = """[rig]
name = "book-rig"
backend = "daqmx"
rate_hz = 1000.0

[actuator]
channel = "Dev1/ao0"
dac_v_min = -5.0
dac_v_max = 5.0
gain = 12.0
input_offset_v = 5.0
v_min = 0.0
v_max = 120.0

[displacement]
channel = "Dev1/ai0"
input_v_min = -10.0
input_v_max = 10.0
scale_um_per_v = 10.0
"""


class Carriage:
    """The stage's row axis behind the stand-in's channels: ``M q'' + B q' + friction = F``, with ``F``
    the drive's DAQ voltage times the amplifier's N/V, integrated over each period of the output
    (the same carriage as :mod:`cellpuncture.sim.xyz`'s: 0.8 kg, 30 N s/m, 0.05 N Coulomb), each write
    taking effect one period later, at the next sample clock."""

    def __init__(self, n_per_v=4.0, dt=1e-3, m=0.8, b=30.0, fric=0.05, m_per_count=5e-9, delay=1):
        self.n_per_v, self.dt, self.m, self.b, self.fric, self.res = n_per_v, dt, m, b, fric, m_per_count
        self.q = self.v = 0.0
        self.jammed = False
        self.drives = []
        self.delay = delay  # periods from a write to the output's update (HWTSP: the next sample clock)

    def apply(self, drive_v):
        self.drives.append(drive_v)
        if self.jammed:
            return
        drive_v = self.drives[-1 - self.delay] if len(self.drives) > self.delay else 0.0
        h = self.dt / 20
        for _ in range(20):
            f = drive_v * self.n_per_v - self.b * self.v - self.fric * np.sign(self.v)
            self.v += f / self.m * h
            self.q += self.v * h

    def encoder(self):
        return round(self.q / self.res) * self.res


class Script:
    """A stand-in for ``nidaqmx``: records every call; the input reads a fixed 5 V (50 um); the internal
    channel ``_ao0_vs_aognd`` reads what the output holds (``ao_now``, at first the amplifier's 0 V); with a
    ``carriage``, the output's second channel drives it and a counter reads it."""

    def __init__(self, carriage=None):
        self.calls = []
        self.carriage = carriage
        script = self

        class Chans:
            def __init__(self, name):
                self.name = name

            def add_ao_voltage_chan(self, ch, min_val, max_val):
                script.calls.append((self.name, "add_ao_voltage_chan", ch, min_val, max_val))

            def add_ai_voltage_chan(self, ch, min_val, max_val):
                script.calls.append((self.name, "add_ai_voltage_chan", ch, min_val, max_val))
                if ch.endswith("_vs_aognd"):  # the internal channel that measures an output
                    if script.internal_error:
                        raise RuntimeError(script.internal_error)
                    script.internal_task = self.name

            def add_ci_lin_encoder_chan(self, ch, decoding_type, units, dist_per_pulse, initial_pos):
                script.calls.append((self.name, "add_ci_lin_encoder_chan", ch, decoding_type, units,
                                     dist_per_pulse, initial_pos))
                script.counter_task = self.name

        class Timing:
            def __init__(self, name):
                self.name = name

            def cfg_samp_clk_timing(self, rate, sample_mode, source=None):
                script.calls.append((self.name, "cfg_samp_clk_timing", rate, sample_mode)
                                    + ((source,) if source is not None else ()))

        class Task:
            count = 0

            def __init__(self):
                self.name = f"task{Task.count}"
                Task.count += 1
                script.calls.append((self.name, "Task"))
                self.ao_channels = self.ai_channels = self.ci_channels = Chans(self.name)
                self.timing = Timing(self.name)

            def start(self):
                script.calls.append((self.name, "start"))

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.close()

            def write(self, v):
                if isinstance(v, list):
                    script.calls.append((self.name, "write", round(v[0], 9), round(v[1], 9)))
                    script.ao_now = v[0]
                    if script.carriage is not None:
                        script.carriage.apply(v[1])
                else:
                    script.calls.append((self.name, "write", round(v, 9)))
                    script.ao_now = v

            def read(self, timeout=10.0):
                script.calls.append((self.name, "read"))
                if self.name == script.internal_task:
                    return script.ao_now
                if self.name == script.counter_task:
                    return script.carriage.encoder()
                return script.ai_value() if callable(script.ai_value) else script.ai_value

            def stop(self):
                script.calls.append((self.name, "stop"))

            def close(self):
                script.calls.append((self.name, "close"))

        self.counter_task = None  # the task with the encoder's channel
        self.internal_task = None  # the task reading the output's internal channel
        self.internal_error = None  # a device without that channel: its driver's refusal
        self.ao_now = -5.0  # the output's DAQ voltage: the amplifier's 0 V, as a rig's close leaves it
        self.ai_value = 5.0
        mod = types.ModuleType("nidaqmx")
        mod.Task = Task
        consts = types.ModuleType("nidaqmx.constants")
        consts.AcquisitionType = types.SimpleNamespace(HW_TIMED_SINGLE_POINT="HWTSP")
        consts.EncoderType = types.SimpleNamespace(X_4="X4")
        consts.LengthUnits = types.SimpleNamespace(METERS="M")
        mod.constants = consts
        self.modules = {"nidaqmx": mod, "nidaqmx.constants": consts}


@pytest.fixture
def script(monkeypatch):
    s = Script()
    for k, v in s.modules.items():
        monkeypatch.setitem(sys.modules, k, v)
    return s


@pytest.fixture
def rig_file(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text(RIG)
    return p


def test_daqmx_call_sequence(script, rig_file):
    """Opening reads back what the output holds (its internal channel, before the inputs' task), a
    period's read and write, and closing ramps the amplifier from the 60 V it holds to 0 V over 50 ms
    (one write a period) before the outputs' 0 V."""
    from cellpuncture.hardware.backends.daqmx import DaqmxRig

    rig = DaqmxRig(load_rig(rig_file))
    assert rig.u0 == 0.0 and rig.held_at_open == "0.00 V, read back from Dev1/_ao0_vs_aognd"
    x, _ = rig.read(0.01)
    rig.write(60.0)
    rig.close()
    assert x == pytest.approx(50e-6)
    ramp = [("task1", "write", round(60.0 * (1 - i / 50) / 12.0 - 5.0, 9)) for i in range(1, 51)]
    assert script.calls == [
        ("task0", "Task"), ("task0", "add_ai_voltage_chan", "Dev1/_ao0_vs_aognd", -10.0, 10.0), ("task0", "read"),
        ("task0", "close"),
        ("task1", "Task"), ("task2", "Task"),
        ("task1", "add_ao_voltage_chan", "Dev1/ao0", -5.0, 5.0),
        ("task2", "add_ai_voltage_chan", "Dev1/ai0", -10.0, 10.0),
        ("task1", "cfg_samp_clk_timing", 1000.0, "HWTSP"), ("task2", "cfg_samp_clk_timing", 1000.0, "HWTSP"),
        ("task1", "start"), ("task2", "start"),
        ("task2", "read"), ("task1", "write", 0.0),  # 60 V: 60/12 - 5 at the DAQ
        *ramp,
        ("task1", "write", -5.0), ("task1", "stop"), ("task1", "close"), ("task2", "stop"), ("task2", "close"),
    ]


def test_a_daq_left_at_0_v_holds_the_piezo_mid_stroke_and_the_rig_starts_from_there(script, rig_file):
    """A DAQ at power-up outputs 0 V: through the amplifier's 5 V input offset that is 60 V on the piezo.
    The rig reads it back, so a loop starts from 60 V (before, it took 0 V and its first write stepped
    the piezo 60 V down), and closing ramps down from there; a device without the internal channel is
    taken as 0 V and says so."""
    from cellpuncture.hardware.backends.daqmx import DaqmxRig

    script.ao_now = 0.0
    rig = DaqmxRig(load_rig(rig_file), realtime=False)
    assert rig.u0 == pytest.approx(60.0) and rig.held_at_open == "60.00 V, read back from Dev1/_ao0_vs_aognd"
    ctrl = make_controller("pid", get_plant("book-ch3"))
    res = run_loop(ctrl, rig, Sine(amplitude_m=0.0, offset_m=50e-6), LoopSettings(duration_s=0.05, realtime=False))
    assert abs(res.u[0] - 60.0) < 1.0, res.u[:3]  # bumpless from what it held (the stand-in reads 50 um)
    n = len(script.calls)
    rig.close()
    writes = [c[2] for c in script.calls[n:] if c[1] == "write"]
    assert len(writes) == 51 and np.max(np.abs(np.diff(writes[:-1]))) * 12.0 < 1.3 and writes[-1] == -5.0
    script.internal_error = "DAQmx Error -200170: physical channel does not exist"
    rig = DaqmxRig(load_rig(rig_file), realtime=False)
    assert rig.u0 == 0.0 and rig.held_at_open == ("not read (Dev1/_ao0_vs_aognd: DAQmx Error -200170: physical "
                                                  "channel does not exist): taken as 0 V")
    rig.close()


def test_loop_on_the_stand_in_writes_only_the_amplifier_range(script, rig_file):
    from cellpuncture.hardware.backends.daqmx import DaqmxRig

    rig = DaqmxRig(load_rig(rig_file))
    ctrl = make_controller("pid", get_plant("book-ch3-lightly-damped"))
    res = run_loop(ctrl, rig, Sine(duration_s=0.05), LoopSettings(rate_hz=1000.0, duration_s=0.05, realtime=False))
    rig.close()
    writes = [(c[2] + 5.0) * 12 for c in script.calls if c[1] == "write"]
    assert len(writes) >= 50 and min(writes) >= 0 and max(writes) <= 120
    assert not res.safe_stop


def test_run_cli_with_a_rig_file(script, rig_file, capsys):
    rc = main(["run", "--controller", "pid", "--reference", "sine", "--rig", str(rig_file), "--duration", "0.02",
               "--json"])
    out = capsys.readouterr().out
    assert rc == 0 and json.loads(out)["periods"] == 20


FORCE = """
[force]
channel = "Dev1/ai1"
input_v_min = -10.0
input_v_max = 10.0
scale_mn_per_v = 20.0
"""


def test_daqmx_force_bridge_and_a_puncture_on_the_stand_in(script, tmp_path):
    """The force channel reads newtons through its scale, with each sample's time; the supervisor runs
    on the stand-in (a laser stuck at 50 um, where the approach then starts: no contact ever comes)
    and trips, writing only the range."""
    from cellpuncture.hardware.backends.daqmx import DaqmxRig
    from cellpuncture.plant.contact import embryo
    from cellpuncture.puncture.campaign import prepare_puncture
    from cellpuncture.puncture.rig_loop import puncture_on_rig
    from cellpuncture.puncture.supervisor import PunctureSettings

    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE)
    rig = DaqmxRig(load_rig(p))
    rig.ai.read = lambda timeout: [1.0, 0.05]  # 10 um, 1 mN
    x, t = rig.read(0.01)
    f, tf = rig.force.read(0.01)
    assert x == pytest.approx(10e-6) and f == pytest.approx(1e-3) and tf == t
    rig.ai.read = lambda timeout: [5.0, 0.0]
    st = PunctureSettings()
    res = puncture_on_rig(rig, prepare_puncture(embryo("gastrula"), st, conditions="hil"), realtime=False,
                          target_depth_m=st.target_depth_m)
    rig.close()
    assert res.outcome == "no_contact" and res.events[-1]["to"] == "tripped"
    writes = [(c[2] + 5.0) * 12 for c in script.calls if c[1] == "write"]
    assert res.events[-2]["t_s"] == pytest.approx((65e-6 - 50e-6) / st.approach_speed_m_per_s, abs=5e-3)
    assert len(writes) > 100 and min(writes) >= 0 and max(writes) <= 120


def test_a_daqmx_rig_without_a_force_bridge_cannot_puncture(script, rig_file, capsys):
    rc = main(["rig", "puncture", "--rig", str(rig_file)])
    err = capsys.readouterr().err
    assert rc == 2 and "no force sensor" in err and "Traceback" not in err, err


BAD_RIGS = {
    "unknown-key": ("[actuator]\ngains = 12.0", "unknown key [actuator] gains"),
    "unknown-table": ("[laser]\nchannel = 'x'", "unknown table [laser]"),
    "missing-channel": (None, "[displacement] channel is missing"),
    "dac-beyond": ("[actuator]\ndac_v_max = 12.0", "dac_v_max = 12.0 is beyond the DAQ"),
    "amp-beyond": ("[actuator]\nv_max = 150.0", "v_max = 150.0 is beyond what the DAQ can command"),
    "bad-backend": ("[rig]\nbackend = 'usb'", "backend = 'usb' is not valid"),
    "bad-type": ("[actuator]\ngain = 'twelve'", "must be a float"),
}


@pytest.mark.parametrize("case", sorted(BAD_RIGS))
def test_bad_rig_files_are_refused(tmp_path, capsys, case):
    extra, needle = BAD_RIGS[case]
    text = RIG
    if case == "missing-channel":
        text = RIG.replace('[displacement]\nchannel = "Dev1/ai0"\n', "[displacement]\n")
    elif case in ("bad-backend",):
        text = RIG.replace('backend = "daqmx"', "backend = 'usb'")
    elif extra is not None:
        table, line = extra.split("\n", 1)
        key = line.split("=")[0].strip()
        lines = [ln for ln in text.splitlines() if not ln.startswith(key + " ")]
        text = "\n".join(lines) + "\n"
        if table in text:
            text = text.replace(table + "\n", table + "\n" + line + "\n")
        else:
            text += "\n" + extra + "\n"
    p = tmp_path / "rig.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        load_rig(p)
    rc = main(["rig", "check", "--rig", str(p)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err


def test_rig_check_without_hardware(rig_file, capsys):
    rc = main(["rig", "check", "--rig", str(rig_file), "--json"])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and obj["valid"] and obj["rig"]["ao_channel"] == "Dev1/ao0"


def test_real_device(request, tmp_path):
    """Runs only with ``pytest --daq-device NAME`` (a rig with the book's wiring on that device)."""
    dev = request.config.getoption("--daq-device")
    if not dev:
        pytest.skip("no --daq-device given: real-device test not requested")
    p = tmp_path / "rig.toml"
    p.write_text(RIG.replace("Dev1", dev))
    from cellpuncture.hardware.backends.daqmx import DaqmxRig

    rig = DaqmxRig(load_rig(p))
    try:
        x, _ = rig.read(1.0)
        assert np.isfinite(x)
    finally:
        rig.close()


STAGE = """
[stage]
drive_channel = "Dev1/ao1"
drive_n_per_v = 4.0
encoder_channel = "Dev1/ctr0"
encoder_um_per_pulse = 0.02
"""


def stage_rig(script, tmp_path, extra="", carriage=None):
    """A DAQ rig with the force bridge and the stage, on the stand-in with a carriage behind it."""
    from cellpuncture.hardware.backends.daqmx import DaqmxRig

    script.carriage = carriage or Carriage()
    script.ai_value = [5.0, 0.0]  # the needle at 50 um, no force
    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE + STAGE + extra)
    return DaqmxRig(load_rig(p), realtime=False), p


def test_daqmx_stage_call_sequence(script, tmp_path):
    """The drive shares the piezo's output task, the encoder's counter samples on the inputs' clock
    and starts before them; every write carries both outputs; closing ramps the piezo down and zeroes
    both (after the output's read-back, task0)."""
    rig, _ = stage_rig(script, tmp_path)
    rig.read(0.01)
    rig.write(60.0)
    rig.close()
    assert script.calls[:4] == [("task0", "Task"), ("task0", "add_ai_voltage_chan", "Dev1/_ao0_vs_aognd", -10.0, 10.0),
                                ("task0", "read"), ("task0", "close")]
    calls = [c for c in script.calls[4:] if c[1] not in ("read",)]
    assert calls[:3] == [("task1", "Task"), ("task2", "Task"), ("task3", "Task")]
    assert ("task1", "add_ao_voltage_chan", "Dev1/ao1", -5.0, 5.0) in calls
    assert ("task3", "add_ci_lin_encoder_chan", "Dev1/ctr0", "X4", "M", 2e-8, 0.0) in calls
    assert ("task3", "cfg_samp_clk_timing", 1000.0, "HWTSP", "/Dev1/ai/SampleClock") in calls
    starts = [c[0] for c in calls if c[1] == "start"]
    assert starts == ["task1", "task3", "task2"]
    writes = [c for c in calls if c[1] == "write"]
    assert writes[0][2] == 0.0 and abs(writes[0][3]) < 1e-3  # 60 V; the stage at rest holds with ~0 N
    assert len(writes) == 1 + 50 + 1 and writes[50][2] == -5.0  # the ramp down to the amplifier's 0 V
    assert writes[-1] == ("task1", "write", -5.0, 0.0)
    assert [c[0] for c in calls if c[1] == "close"] == ["task1", "task3", "task2"]


def test_daqmx_stage_moves_and_holds_like_the_simulated_stage(script, tmp_path):
    """On a carriage like the simulator's, the law settles each move of the row within the rig's 5 um
    in the simulated stage's time (0.27 s for 1.5 mm), never drives beyond the output's limit, and
    holds the stage there while the piezo works."""
    from cellpuncture.hardware.backends.sim import row_move_time

    rig, _ = stage_rig(script, tmp_path)
    car = script.carriage
    for y in (1.5e-3, 3.0e-3, 0.0):
        rig.stage.move_to((0.0, y, 0.0))
        m = rig.stage.moves[-1]
        assert abs(car.q - y) < 5e-6 and abs(rig.stage.position()[1] - y) < 5e-6
        assert m["settled_s"] == pytest.approx(row_move_time(1.5e-3), abs=0.01)
        assert m["max_following_m"] < 10e-6
    assert max(abs(d) for d in car.drives) <= 5.0
    n = len(car.drives)
    with pytest.raises(ConfigError, match=r"y = 30 mm is beyond the stage's travel \(valid: \|y\| <= travel_mm = 25"):
        rig.stage.move_to((0.0, 30e-3, 0.0))
    assert len(car.drives) == n  # nothing written
    q = []
    for _ in range(1000):  # one second of punctures' periods: the piezo moves, the stage holds
        rig.read(0.01)
        rig.write(60.0)
        q.append(car.q)
    assert max(abs(np.array(q))) < 5e-6
    rig.close()


def test_sampled_loop_radius_says_which_gains_the_carriage_settles_with(script, tmp_path, monkeypatch):
    """The law sampled at 1 kHz with the output's one-sample delay: the radius is above 1 for a 5 mm/s
    boundary and below for 10 mm/s, and the stand-in's carriage (integrated finely, delayed one period)
    rings without settling in the first and settles in the second; a rig file with the first is refused."""
    from dataclasses import replace

    from cellpuncture.control.stage import StageGains, sampled_loop_radius
    from cellpuncture.hardware.backends import daqmx
    from cellpuncture.hardware.backends.daqmx import DaqmxRig
    from cellpuncture.hardware.interfaces import StageFault

    r5 = sampled_loop_radius(0.8, 30.0, StageGains(phi=5e-3), 1e-3)
    r10 = sampled_loop_radius(0.8, 30.0, StageGains(phi=10e-3), 1e-3)
    assert r5 > 1.1 and r10 < 0.96
    # without the delay, a fine step: the slowest pole is the sliding surface's, exp(-alpha dt)
    assert sampled_loop_radius(0.8, 30.0, StageGains(), 1e-5, delay=0) == pytest.approx(np.exp(-60 * 1e-5), abs=1e-6)
    rig, p = stage_rig(script, tmp_path, extra="timeout_s = 0.5\n")
    rig.cfg = replace(rig.cfg, stage=replace(rig.cfg.stage, phi_m_per_s=5e-3))
    with pytest.raises(ConfigError, match="unstable"):  # the Python API refuses it too
        type(rig.stage)(rig)
    monkeypatch.setattr(daqmx, "check_stage_loop", lambda *a: None)  # to see what the law would do
    rig.stage = type(rig.stage)(rig)
    with pytest.raises(StageFault, match="did not settle"):
        rig.stage.move_to((0.0, 1.5e-3, 0.0))
    assert script.carriage.drives[-1] == 0.0  # the drive off after the fault
    rig.close()
    rig = DaqmxRig(load_rig(p), realtime=False)
    rig.stage.move_to((0.0, 1.5e-3, 0.0))
    rig.close()
    p.write_text(p.read_text() + "phi_mm_per_s = 5.0\n")
    with pytest.raises(ConfigError, match=r"unstable sampled at 1000 Hz \(spectral radius 1\.1"):
        load_rig(p)


@pytest.mark.parametrize("fault", ["jammed", "force", "friction"])
def test_daqmx_stage_faults_end_the_move_with_the_drive_off(script, tmp_path, fault):
    """A jammed carriage (it falls behind its path), a force on the needle rising during the move, a
    friction the law cannot overcome within the tolerance (it never settles): each is a stage fault,
    the drive off, and the stage refuses to move again."""
    from cellpuncture.hardware.interfaces import StageFault

    car = Carriage(fric=1.0 if fault == "friction" else 0.05)
    car.jammed = fault == "jammed"
    rig, _ = stage_rig(script, tmp_path, extra="timeout_s = 0.5\n", carriage=car)
    if fault == "force":  # 12 mN on the needle from the 10th reading of the move, beyond the 10 mN guard
        reads = iter(range(10 ** 6))
        script.ai_value = lambda: [5.0, 0.6 if next(reads) >= 10 else 0.0]
    needle = {"jammed": "behind its path", "force": r"changed by \+12\.0 mN during the stage's move \(limit 10 mN "
              r"from its 0\.0 mN", "friction": "did not settle"}
    with pytest.raises(StageFault, match=needle[fault]):
        rig.stage.move_to((0.0, 1.5e-3, 0.0))
    assert car.drives[-1] == 0.0
    with pytest.raises(StageFault, match="drive is off"):
        rig.stage.move_to((0.0, 1.5e-3, 0.0))
    rig.close()


def test_a_stage_fault_ends_the_row(script, tmp_path):
    """The first embryo is punctured; the move to the second falls behind (jammed): the row stops there."""
    from cellpuncture.plant.contact import embryo
    from cellpuncture.puncture.campaign import prepare_puncture
    from cellpuncture.puncture.rig_campaign import row_on_rig
    from cellpuncture.puncture.supervisor import PunctureSettings

    car = Carriage()
    car.jammed = True
    rig, _ = stage_rig(script, tmp_path, carriage=car)
    st = PunctureSettings()
    row = row_on_rig(rig, prepare_puncture(embryo("gastrula"), st, conditions="hil"), embryos=3, pitch_m=1.5e-3,
                     realtime=False, target_depth_m=st.target_depth_m)
    rig.close()
    assert len(row.punctures) == 1 and row.stop_reason.startswith("the stage's move to embryo 1: stage fault: ")


def test_between_two_punctures_the_stages_drive_is_parked_at_0_n(script, tmp_path):
    """After each puncture (whose periods run the stage's law) the rig writes the drive at 0 N once, the
    piezo at its held voltage, before the row's bookkeeping and files: the output would otherwise hold
    the law's last force open-loop. The next move takes the law up again and settles."""
    from cellpuncture.plant.contact import embryo
    from cellpuncture.puncture.campaign import prepare_puncture
    from cellpuncture.puncture.rig_campaign import row_on_rig
    from cellpuncture.puncture.supervisor import PunctureSettings

    rig, _ = stage_rig(script, tmp_path)
    st = PunctureSettings()
    marks = []
    row = row_on_rig(rig, prepare_puncture(embryo("gastrula"), st, conditions="hil"), embryos=2, pitch_m=1.5e-3,
                     realtime=False, target_depth_m=st.target_depth_m,
                     on_embryo=lambda line, p: marks.append((len(script.calls), rig.u0)))
    rig.close()  # (it ramps the piezo down: what it held at each embryo is kept with the mark)
    assert row.stop_reason == "completed" and len(row.punctures) == 2 and len(marks) == 2
    for m, held in marks:  # the last write before the embryo's bookkeeping: the piezo held, the drive 0 N
        last = [c for c in script.calls[:m] if c[1] == "write"][-1]
        assert last[3] == 0.0 and last[2] == round(held / 12.0 - 5.0, 9)
    drives = [c[3] for c in script.calls[marks[0][0]:marks[1][0]] if c[1] == "write"]
    assert any(d != 0.0 for d in drives)  # the move, and the second puncture's hold, under the law again
    assert abs(rig.stage.position()[1] - 1.5e-3) < 5e-6


def test_a_row_on_the_daqmx_stand_in_from_the_cli(script, tmp_path, capsys):
    """``rig puncture --embryos 3`` on a DAQ rig with a stage: three punctures (each trips no_contact on
    the stand-in's stuck laser, and the row goes on), two moves, each embryo's place within 5 um; a
    row beyond the stage's travel is refused before any task is made."""
    rig, p = stage_rig(script, tmp_path)
    rig.close()
    for _ in range(3):  # in real time: up to three tries, as the other real-time tests (a busy machine's stall)
        script.carriage = Carriage()
        rc = main(["rig", "puncture", "--rig", str(p), "--embryos", "3", "--pitch-mm", "1.5", "--json"])
        obj = json.loads(capsys.readouterr().out)
        if obj["overruns"] == 0 and obj["stop_reason"] == "completed" and abs(obj["mean_move_s"] - 0.27) < 0.03:
            break
    assert rc == 3 and obj["punctured"] == 3 and obj["stop_reason"] == "completed"
    assert obj["outcomes"] == {"no_contact": 3} and obj["max_abs_stage_error_um"] < 5.0
    assert obj["mean_move_s"] == pytest.approx(0.27, abs=0.03)  # on the wall clock
    assert abs(script.carriage.q - 3e-3) < 5e-6
    script.calls.clear()
    rc = main(["rig", "puncture", "--rig", str(p), "--embryos", "18", "--pitch-mm", "1.5"])
    err = capsys.readouterr().err
    assert rc == 2 and "beyond the stage's travel" in err and "25.5 mm long" in err and script.calls == []


def test_rig_check_reads_the_stage(script, tmp_path, capsys):
    rig, p = stage_rig(script, tmp_path)
    rig.close()
    rc = main(["rig", "check", "--rig", str(p), "--json"])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and obj["hardware"] == "present" and obj["readings"]["stage_y_um"] == 0.0
    assert obj["rig"]["stage"]["phi_m_per_s"] == 0.01 and obj["rig"]["stage"]["settle_m"] == 5e-6


BAD_STAGES = {
    "drive_n_per_v = 0.0": r"\[stage\] drive_n_per_v = 0.0 is out of range \(valid: 0 < value <= 1000 N/V\)",
    "drive_v_max = 12.0": r"drive_v_max = 12.0 is out of range \(valid: 0 < value <= 10 V\)",
    "travel_mm = nan": r"travel_mm = nan is out of range",
    "velocity_filter_ms = -1.0": r"velocity_filter_ms = -1.0 is out of range \(valid: 0 <= value <= 100 ms\)",
    "drive_channel = 'Dev2/ao1'": r"drive_channel = 'Dev2/ao1' must be another output of the actuator's device",
    "drive_channel = 'Dev1/ao0'": r"drive_channel = 'Dev1/ao0' must be another output",
    "gain = 3.0": r"unknown key \[stage\] gain",
    "drive_direction = 2": r"drive_direction = 2 is not valid \(valid: 1, -1\)",
}


def test_a_stage_config_checks_its_fields_in_si():
    from dataclasses import replace

    from cellpuncture.hardware.rig import StageConfig

    st = StageConfig("Dev1/ao1", 4.0, "Dev1/ctr0", 2e-8, "/Dev1/ai/SampleClock")
    with pytest.raises(ConfigError, match=r"stage settle_m = 0.0 is out of range \(valid: 0 < value <= 0.001 m\)"):
        replace(st, settle_m=0.0)


@pytest.mark.parametrize("line", sorted(BAD_STAGES))
def test_bad_stage_tables_are_refused(tmp_path, line):
    key = line.split(" =")[0]
    text = "\n".join(ln for ln in STAGE.strip().splitlines() if not ln.startswith(key + " ")) + "\n" + line + "\n"
    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE + "\n" + text)
    with pytest.raises(ConfigError, match=BAD_STAGES[line]):
        load_rig(p)


def test_a_stage_table_is_for_the_daqmx_backend(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text(RIG.replace('backend = "daqmx"', 'backend = "hil"') + STAGE)
    with pytest.raises(ConfigError, match=r"\[stage\] is for the daqmx backend"):
        load_rig(p)
    p.write_text(RIG + STAGE.replace('encoder_channel = "Dev1/ctr0"\n', ""))
    with pytest.raises(ConfigError, match=r"\[stage\] encoder_channel is missing"):
        load_rig(p)


@pytest.mark.parametrize("how", ["late", "ctrl-c"])
def test_a_stalled_or_interrupted_move_turns_the_drive_off(script, tmp_path, how):
    """In real time, reads that start taking 3 ms (the software late, the force-mode drive holding its
    last force) are a stage fault after 10 late periods; Ctrl-C mid-move turns the drive off too."""
    import time

    from cellpuncture.hardware.backends.daqmx import DaqmxRig
    from cellpuncture.hardware.interfaces import StageFault

    _, p = stage_rig(script, tmp_path)
    rig = DaqmxRig(load_rig(p), realtime=True)
    calls = [0]
    read = rig.ai.read

    def slow(timeout):
        calls[0] += 1
        if calls[0] > 100:
            if how == "ctrl-c":
                raise KeyboardInterrupt
            time.sleep(3e-3)
        return read(timeout)

    rig.ai.read = slow
    with pytest.raises(StageFault if how == "late" else KeyboardInterrupt,
                       match="10 periods late in a row" if how == "late" else None):
        rig.stage.move_to((0.0, 1.5e-3, 0.0))
    assert script.carriage.drives[-1] == 0.0 and not rig.stage.enabled
    assert calls[0] < 100 + 12
    rig.close()


@pytest.mark.parametrize("offset_v,tared", [(0.1, True), (1.5, False)])
def test_the_daq_force_bridge_is_tared_at_rest_before_each_puncture(script, tmp_path, offset_v, tared):
    """A bridge 2 mN off zero is tared in the 50 ms at rest (the supervisor and the log see the force less
    it); 30 mN off, beyond the 20 mN limit, stops the puncture before anything moves (only the held
    voltage written)."""
    from cellpuncture.hardware.backends.daqmx import DaqmxRig
    from cellpuncture.plant.contact import embryo
    from cellpuncture.puncture.campaign import prepare_puncture
    from cellpuncture.puncture.rig_loop import puncture_on_rig
    from cellpuncture.puncture.supervisor import PunctureSettings

    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE)
    rig = DaqmxRig(load_rig(p))
    assert rig.force.tare_s == 0.05 and rig.force.max_tare_n == 0.02
    rig.ai.read = lambda timeout: [5.0, offset_v]
    st = PunctureSettings()
    res = puncture_on_rig(rig, prepare_puncture(embryo("gastrula"), st, conditions="hil"), realtime=False,
                          target_depth_m=st.target_depth_m)
    rig.close()
    volts = [(c[2] + 5.0) * 12 for c in script.calls if c[1] == "write"]
    if tared:
        assert res.outcome == "no_contact" and res.force_offset_n == pytest.approx(2e-3)
        assert np.allclose(res["f"], 0.0) and res.summary()["force_offset_mN"] == pytest.approx(2.0)
        assert volts[:50] == [0.0] * 50  # the tare's 50 periods hold the rig's voltage
    else:
        assert res.safe_stop and res.outcome == "safe_stop" and res.log.shape[0] == 0
        assert "the force at rest is 30.0 mN, beyond the tare's 20 mN" in res.stop_reason
        assert set(volts) == {0.0}  # held 0 V, then closed at 0 V


def test_tare_keys_are_checked(tmp_path):
    p = tmp_path / "rig.toml"
    more = "scale_mn_per_v = 20.0\ntare_ms = 0.0\nmax_tare_mn = 5.0"
    p.write_text(RIG + FORCE.replace("scale_mn_per_v = 20.0", more))
    cfg = load_rig(p)
    assert cfg.force_tare_s == 0.0 and cfg.force_max_tare_n == 0.005
    p.write_text(RIG + FORCE.replace("scale_mn_per_v = 20.0", "scale_mn_per_v = 20.0\nmax_tare_mn = 0.0"))
    with pytest.raises(ConfigError, match=r"\[force\] max_tare_mn = 0.0 is out of range \(valid: 0 < value <= 200"):
        load_rig(p)
    assert cfg.force_flexure_n_per_m == ForceSensorParams().stiffness_n_per_m  # the drop gate's: the sensor's
    p.write_text(RIG + FORCE.replace("scale_mn_per_v = 20.0", "scale_mn_per_v = 20.0\nflexure_n_per_mm = 25.0"))
    assert load_rig(p).force_flexure_n_per_m == 25e3
    for key, bad, valid in (("flexure_n_per_mm", "0.0", r"0 < value <= 100000 N/mm"),
                            ("flexure_n_per_mm", "-3.0", r"0 < value <= 100000 N/mm"),
                            ("flexure_n_per_mm", "2e5", r"0 < value <= 100000 N/mm"),
                            ("needle_mass_g", "0.0", r"0 < value <= 1000 g"),
                            ("damping_ns_per_m", "-0.1", r"0 <= value <= 1000 N s/m")):
        p.write_text(RIG + FORCE.replace("scale_mn_per_v = 20.0", f"scale_mn_per_v = 20.0\n{key} = {bad}"))
        with pytest.raises(ConfigError, match=rf"\[force\] {key} = {float(bad)!r} is out of range \(valid: {valid}\)"):
            load_rig(p)


def test_a_rig_file_says_how_far_its_laser_lags_its_force(tmp_path):
    """``[displacement] latency_ms``: 1 ms by default (the laws' I/O delay at 1 kHz); given, what the rig
    puncture's survival estimates undo; out of range refused in one line."""
    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE)
    assert load_rig(p).laser_latency_s == 1e-3
    p.write_text((RIG + FORCE).replace("[displacement]\n", "[displacement]\nlatency_ms = 0.0\n", 1))
    assert load_rig(p).laser_latency_s == 0.0
    for bad in ("-1.0", "2000.0", "nan"):
        p.write_text((RIG + FORCE).replace("[displacement]\n", f"[displacement]\nlatency_ms = {bad}\n", 1))
        with pytest.raises(ConfigError, match=r"\[displacement\] latency_ms = .* is out of range \(valid: 0 <= "
                                              r"value <= 1000 ms\)"):
            load_rig(p)


def test_a_device_rig_s_needle_is_its_rig_file_s(tmp_path):
    """``[force] needle_mass_g`` and ``damping_ns_per_m``: by default the built-in sensor's; given, the
    needle observer's and the LQ way out's model of the needle on a device rig (the laws' sensor)."""
    from dataclasses import replace

    from cellpuncture.cli_rig import rig_sensor
    from cellpuncture.plant.contact import embryo
    from cellpuncture.puncture.campaign import CampaignSpec, prepare_puncture

    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE)
    assert rig_sensor("daqmx", load_rig(p), None)[0] == ForceSensorParams()
    more = "scale_mn_per_v = 20.0\nflexure_n_per_mm = 25.0\nneedle_mass_g = 4.0\ndamping_ns_per_m = 0.5"
    p.write_text(RIG + FORCE.replace("scale_mn_per_v = 20.0", more))
    sensor, gate = rig_sensor("daqmx", load_rig(p), None)
    lab = replace(ForceSensorParams(), stiffness_n_per_m=25e3, needle_mass_kg=4e-3, damping_ns_per_m=0.5)
    assert sensor == lab and gate == 25e3
    settings = CampaignSpec(way_out="lq").settings(sensor)
    ours, built_in = (prepare_puncture(embryo("gastrula"), settings, conditions="hil", sensor=s)
                      for s in (sensor, replace(lab, needle_mass_kg=2e-3, damping_ns_per_m=0.18)))
    assert not np.array_equal(ours.sp, built_in.sp)  # the LQ way out's model is the file's needle


def test_a_drive_wired_against_the_encoder_runs_away_into_a_fault_until_its_direction_is_set(script, tmp_path):
    """An amplifier that pushes toward the encoder's negative counts: with drive_direction = 1 the loop
    runs away and the following error stops it (the drive off, the carriage well inside the travel);
    with drive_direction = -1 the same carriage settles."""
    from cellpuncture.hardware.interfaces import StageFault

    car = Carriage(n_per_v=-4.0)
    rig, _ = stage_rig(script, tmp_path, carriage=car)
    with pytest.raises(StageFault, match="behind its path"):
        rig.stage.move_to((0.0, 1.5e-3, 0.0))
    assert car.drives[-1] == 0.0 and abs(car.q) < 1e-3
    rig.close()
    car = Carriage(n_per_v=-4.0)
    rig, _ = stage_rig(script, tmp_path, extra="drive_direction = -1\n", carriage=car)
    rig.stage.move_to((0.0, 1.5e-3, 0.0))
    assert abs(car.q - 1.5e-3) < 5e-6
    rig.close()


class Bridge:
    """A strain-gauge bridge on the stand-in's second input: ``zero_v + F / scale`` with white noise, F the
    weight the operator said is on (each prompt hangs the next)."""

    def __init__(self, weights_g, scale_n_per_v=0.025, zero_v=0.013, noise_v=2e-3, seed=3):
        self.weights, self.scale, self.zero, self.noise = list(weights_g), scale_n_per_v, zero_v, noise_v
        self.rng = np.random.default_rng(seed)
        self.load_n = None
        self.prompts = []

    def hang(self, line):
        self.prompts.append(line)
        self.load_n = self.weights[len(self.prompts) - 1] * 1e-3 * 9.80665

    def read(self):
        f = self.load_n if self.load_n is not None else 0.0
        v = self.zero + f / self.scale + self.rng.normal(0.0, self.noise)
        return [5.0, float(np.clip(v, -10.0, 10.0))]  # the input's range


def test_the_bridges_line_through_exact_points_is_exact_and_a_curve_shows_as_nonlinearity():
    from cellpuncture.experiments.force_calibration import fit_bridge

    f = np.array([0.0, 0.05, 0.1, 0.2])
    cal = fit_bridge(f, 0.01 + f / 0.025, np.full(4, 1e-3), 1000)
    assert cal.scale_n_per_v == pytest.approx(0.025, rel=1e-12) and cal.offset_v == pytest.approx(0.01, abs=1e-12)
    assert np.allclose(cal.residuals_n, 0.0, atol=1e-12) and cal.summary()["scale_mn_per_v"] == pytest.approx(25.0)
    # V = F/s + q F^2: the line's residuals are those of the parabola's least-squares fit, in newtons
    q = 5.0
    v = 0.01 + f / 0.025 + q * f ** 2
    curved = fit_bridge(f, v, np.full(4, 1e-3), 1000)
    slope, v0 = np.polyfit(f, v, 1)
    assert curved.residuals_n == pytest.approx((v - v0 - slope * f) / slope, abs=1e-12)
    assert curved.summary()["nonlinearity_pct"] == pytest.approx(np.max(np.abs(curved.residuals_n)) / 0.2 * 100)
    with pytest.raises(ConfigError, match=r"moved 0\.000 mV over the loads, within its noise .* "
                                          r"\(valid: a reading that follows the load\)"):
        fit_bridge(f, np.full(4, 0.3), np.full(4, 1e-3), 1000)


def test_a_bridge_is_calibrated_with_standard_weights_on_the_stand_in(script, tmp_path):
    """0, 5, 10 and 20 g on a 25 mN/V bridge with 2 mV of noise: the scale within 0.1 %, the zero within
    0.5 mV, the noise its 0.05 mN, the piezo held (only its voltage written), one prompt a weight."""
    from cellpuncture.experiments.force_calibration import calibrate_bridge
    from cellpuncture.hardware.backends.daqmx import DaqmxRig

    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE)
    bridge = Bridge([0, 5, 10, 20])
    script.ai_value = bridge.read
    rig = DaqmxRig(load_rig(p))
    cal = calibrate_bridge(rig, [0.0, 0.005, 0.010, 0.020], rate_hz=1000.0, hold_s=0.5, settle_s=0.1,
                           prompt=bridge.hang, realtime=False)
    rig.close()
    s = cal.summary()
    assert s["scale_mn_per_v"] == pytest.approx(25.0, rel=1e-3) and s["zero_mv"] == pytest.approx(13.0, abs=0.5)
    assert s["noise_mN"] == pytest.approx(0.05, rel=0.1) and s["points"] == 4 and s["samples_per_point"] == 500
    assert s["max_residual_mN"] < 0.02 and s["largest_load_mN"] == pytest.approx(196.133)
    assert len(bridge.prompts) == 4 and "hang 20 g" in bridge.prompts[-1]
    writes = {c[2] for c in script.calls if c[1] == "write"}
    assert writes == {-5.0}  # 0 V at the amplifier, held, then 0 V at close
    assert "scale_mn_per_v = 25.0" in cal.rig_lines()
    text = cal.to_csv(tmp_path / "points.csv")
    assert open(text).read().splitlines()[0] == "load_mN,volts_mean,volts_std,residual_mN"


@pytest.mark.parametrize("case,needle", [
    ("saturated", r"at 20 g is at the input's limit \(-10\.\.10 V\): saturated"),
    ("nan", "the bridge read NaN at 0 g"),
    ("deaf", "within its noise"),
])
def test_a_bridge_that_cannot_be_calibrated_says_why(script, tmp_path, case, needle):
    from cellpuncture.experiments.force_calibration import calibrate_bridge
    from cellpuncture.hardware.backends.daqmx import DaqmxRig

    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE)
    bridge = Bridge([0, 20], scale_n_per_v={"saturated": 0.001, "nan": 0.025, "deaf": 1e6}[case])
    script.ai_value = (lambda: [5.0, float("nan")]) if case == "nan" else bridge.read
    rig = DaqmxRig(load_rig(p))
    with pytest.raises(ConfigError, match=needle):
        calibrate_bridge(rig, [0.0, 0.020], rate_hz=1000.0, hold_s=0.05, settle_s=0.0, prompt=bridge.hang,
                         realtime=False)
    rig.close()


def test_rig_calibrate_force_cli(script, tmp_path, capsys, monkeypatch):
    p = tmp_path / "rig.toml"
    p.write_text(RIG + FORCE)
    bridge = Bridge([0, 10, 20])
    script.ai_value = bridge.read
    monkeypatch.setattr("builtins.input", bridge.hang)
    rc = main(["rig", "calibrate-force", "--rig", str(p), "--weights-g", "0,10,20", "--hold-s", "0.2",
               "--settle-s", "0", "--out", str(tmp_path / "cal" / "points.csv"), "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and s["scale_mn_per_v"] == pytest.approx(25.0, rel=2e-3) and s["rig_file_scale_mn_per_v"] == 20.0
    assert s["rig_file_error_pct"] == pytest.approx(-20.0, abs=0.3)  # the file's 20 mN/V reads 20 % low
    assert (tmp_path / "cal" / "points.csv").exists() and len(bridge.prompts) == 3

    def closed(line):
        raise EOFError

    monkeypatch.setattr("builtins.input", closed)
    for argv, needle in ((["--weights-g", "0,10"], "no operator at the prompt (standard input closed)"),
                         (["--weights-g", "5"], "--weights-g: 1 different weight(s) (valid: at least two"),
                         (["--weights-g", "0,x"], "--weights-g = '0,x' is not a list of numbers"),
                         (["--weights-g", "0,2000"],
                          "--weights-g = 2000 is out of range (valid: 0 <= value <= 1000 g)"),
                         (["--hold-s", "0"], "--hold-s = 0.0 is out of range")):
        rc = main(["rig", "calibrate-force", "--rig", str(p), *argv])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and err.count("\n") == 1, err
    q = tmp_path / "no_force.toml"
    q.write_text(RIG)
    rc = main(["rig", "calibrate-force", "--rig", str(q)])
    assert rc == 2 and "calibrate-force is for a DAQ's bridge" in capsys.readouterr().err
