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


class Script:
    """A stand-in for ``nidaqmx``: records every call; the input reads a fixed 5 V (50 um)."""

    def __init__(self):
        self.calls = []
        script = self

        class Chans:
            def __init__(self, name):
                self.name = name

            def add_ao_voltage_chan(self, ch, min_val, max_val):
                script.calls.append((self.name, "add_ao_voltage_chan", ch, min_val, max_val))

            def add_ai_voltage_chan(self, ch, min_val, max_val):
                script.calls.append((self.name, "add_ai_voltage_chan", ch, min_val, max_val))

        class Timing:
            def __init__(self, name):
                self.name = name

            def cfg_samp_clk_timing(self, rate, sample_mode):
                script.calls.append((self.name, "cfg_samp_clk_timing", rate, sample_mode))

        class Task:
            count = 0

            def __init__(self):
                self.name = f"task{Task.count}"
                Task.count += 1
                script.calls.append((self.name, "Task"))
                self.ao_channels = self.ai_channels = Chans(self.name)
                self.timing = Timing(self.name)

            def start(self):
                script.calls.append((self.name, "start"))

            def write(self, v):
                script.calls.append((self.name, "write", round(v, 9)))

            def read(self, timeout):
                script.calls.append((self.name, "read"))
                return 5.0

            def stop(self):
                script.calls.append((self.name, "stop"))

            def close(self):
                script.calls.append((self.name, "close"))

        mod = types.ModuleType("nidaqmx")
        mod.Task = Task
        consts = types.ModuleType("nidaqmx.constants")
        consts.AcquisitionType = types.SimpleNamespace(HW_TIMED_SINGLE_POINT="HWTSP")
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
    from cellpuncture.hardware.backends.daqmx import DaqmxRig

    rig = DaqmxRig(load_rig(rig_file))
    x, _ = rig.read(0.01)
    rig.write(60.0)
    rig.close()
    assert x == pytest.approx(50e-6)
    assert script.calls == [
        ("task0", "Task"), ("task1", "Task"),
        ("task0", "add_ao_voltage_chan", "Dev1/ao0", -5.0, 5.0),
        ("task1", "add_ai_voltage_chan", "Dev1/ai0", -10.0, 10.0),
        ("task0", "cfg_samp_clk_timing", 1000.0, "HWTSP"), ("task1", "cfg_samp_clk_timing", 1000.0, "HWTSP"),
        ("task0", "start"), ("task1", "start"),
        ("task1", "read"), ("task0", "write", 0.0),  # 60 V: 60/12 - 5 at the DAQ
        ("task0", "write", -5.0), ("task0", "stop"), ("task0", "close"), ("task1", "stop"), ("task1", "close"),
    ]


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
