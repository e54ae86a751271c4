"""Engine: equivalence with the plant stepper, delays, determinism, batch, records."""

from dataclasses import replace

import numpy as np
import pytest

from cellpuncture.control import make_controller
from cellpuncture.control.base import N_MODEL
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.amplifier import amplifier_output
from cellpuncture.plant.piezo_stage import plant_step, step_args
from cellpuncture.plant.sensors import DisplacementSensorParams, sensor_reading
from cellpuncture.records import Recorder, read_record
from cellpuncture.sim.batch import Job, run_batch
from cellpuncture.sim.disturbances import Shock
from cellpuncture.sim.engine import prepare, simulate
from cellpuncture.sim.references import Sine, ramp_hold


def test_logged_output_is_the_plant_driven_by_the_logged_voltage(light):
    run = simulate(make_controller("ff-pismc", light), Sine(duration_s=0.3), light)
    args = step_args(light.stage, 1e-4)
    ini = run.config["initial"]
    xk, vk, hk, ul = ini["x0_m"], 0.0, ini["h0_m"], ini["u0_v"]
    x = np.empty(run.steps)
    for k in range(run.steps):
        x[k] = xk
        xk, vk, hk = plant_step(xk, vk, hk, ul, run["u"][k], 0.0, *args)
        ul = run["u"][k]
    assert np.allclose(x, run["x"], atol=1e-15)


@pytest.mark.parametrize("resolution, dac_bits, delay", [(0.0, 0, 0), (2e-8, 16, 0), (2e-8, 0, 2),
                                                         (0.0, 16, 1)])
def test_engine_equals_a_step_by_step_loop(light, resolution, dac_bits, delay):
    # each combination of sensor quantisation, DAC and delay is its own compiled loop
    cfg = replace(light, sensor=DisplacementSensorParams(resolution_m=resolution, noise_m=1e-8,
                                                         delay_samples=delay),
                  amplifier=replace(light.amplifier, dac_bits=dac_bits))
    ctrl = make_controller("ff-pismc", cfg)
    run = simulate(ctrl, Sine(duration_s=0.05), cfg, seed=3)
    sim = prepare(ctrl, Sine(duration_s=0.05), cfg, seed=3)
    args = step_args(cfg.stage, 1e-4)
    ak, sk = cfg.amplifier.kernel_args(1e-4), cfg.sensor.kernel_args()
    ini = run.config["initial"]
    x, v, h, ul = ini["x0_m"], 0.0, ini["h0_m"], ini["u0_v"]
    cs = sim._state["cs"].copy()
    buf = [float(sensor_reading(x, 0.0, *sk))] * (delay + 1)
    u_ref = np.empty(run.steps)
    for k in range(run.steps):
        buf = buf[1:] + [float(sensor_reading(x, sim.noise[k], *sk))]
        u_ref[k] = amplifier_output(ctrl.step(cs, buf[0], (sim.xd[k], sim.vd[k], sim.ad[k]), 1e-4), ul, *ak)
        x, v, h = plant_step(x, v, h, ul, u_ref[k], 0.0, *args)
        ul = u_ref[k]
    assert np.allclose(run["u"], u_ref, rtol=0, atol=1e-9)
    if dac_bits:
        lsb = ak[3]
        assert np.allclose(run["u"] / lsb, np.round(run["u"] / lsb), atol=1e-6)


def test_sensor_delay_is_whole_samples(light):
    cfg = replace(light, sensor=DisplacementSensorParams(delay_samples=3))
    run = simulate(make_controller("pid", cfg), Sine(duration_s=0.2), cfg)
    assert np.array_equal(run["y"][3:], run["x"][:-3])


def test_noise_is_seeded(light):
    cfg = replace(light, sensor=DisplacementSensorParams(noise_m=1e-8))
    a = simulate(make_controller("pid", cfg), Sine(duration_s=0.2), cfg, seed=4)
    b = simulate(make_controller("pid", cfg), Sine(duration_s=0.2), cfg, seed=4)
    c = simulate(make_controller("pid", cfg), Sine(duration_s=0.2), cfg, seed=5)
    assert np.array_equal(a["y"], b["y"]) and not np.array_equal(a["y"], c["y"])
    assert np.std(a["y"] - a["x"]) == pytest.approx(1e-8, rel=0.05)


def test_shock_adds_voltage_at_the_piezo(light):
    run = simulate(make_controller("ff-pismc", light), Sine(), light, disturbance=Shock())
    i = np.searchsorted(run.t, 1.0)
    assert np.max(np.abs(run.error[i:i + 100])) > 20e-6  # tens of micrometres
    assert abs(run.error[-1]) < 1e-7


def test_batch_equals_serial(light):
    jobs = [Job(make_controller(c, light), Sine(duration_s=0.5), light, {"seed": 1})
            for c in ("pid", "ff-pismc", "pismc")]
    par = run_batch(jobs, workers=2)
    ser = [simulate(j.controller, j.reference, j.plant, **j.options) for j in jobs]
    for a, b in zip(par, ser):
        assert np.array_equal(a["x"], b["x"])
    with pytest.raises(ConfigError, match=r"--workers = -1 is out of range"):
        run_batch(jobs, workers=-1)


def test_thread_count():
    from cellpuncture.core.parallel import thread_count

    assert thread_count(np.int64(2), 10) == 2 and thread_count(8, 3) == 3 and thread_count(None, 1) == 1
    for bad in (0, 2.5, 1025):
        with pytest.raises(ConfigError, match=r"\(valid: 1\.\.1024\)"):
            thread_count(bad, 4)


def test_chunks_equal_one_pass(light):
    s1 = prepare(make_controller("ff-pid", light), Sine(duration_s=0.5), light)
    s2 = prepare(make_controller("ff-pid", light), Sine(duration_s=0.5), light)
    r1 = s1.run()
    r2 = s2.run(chunk_steps=777)
    assert np.array_equal(r1["u"], r2["u"])


def test_non_finite_plant_state_stops_the_run(light):
    """A loop whose plant state is no longer finite stops there and says so."""
    sim = prepare(make_controller("pid", light), ramp_hold(), light)
    sim.advance(500)
    sim._state["xs"][0] = np.nan  # what an unbounded divergence ends in
    run = sim.run()
    assert not run.completed and run.steps == 500


def test_nan_command_gives_the_safe_lower_limit(light):
    ctrl = make_controller("pid", light)
    ctrl.params[N_MODEL] = np.nan  # a corrupted gain makes the command NaN
    run = simulate(ctrl, Sine(duration_s=0.1), light)
    assert np.all(run["u"] == light.amplifier.v_min)


def test_reference_beyond_stroke_is_refused(light):
    with pytest.raises(ConfigError, match="beyond the stroke"):
        prepare(make_controller("ff", light), Sine(amplitude_m=80e-6, offset_m=60e-6), light)
    with pytest.raises(ConfigError, match="dt"):
        prepare(make_controller("ff", light), Sine(), light, dt=0.0)


KILLED_WRITER = """
import os, sys
from cellpuncture.control import make_controller
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.records import Recorder
from cellpuncture.sim.engine import prepare
from cellpuncture.sim.references import Sine
p = get_plant("book-ch3-lightly-damped")
sim = prepare(make_controller("ff-pismc", p), Sine(duration_s=1.0), p, seed=7)
rec = Recorder(sys.argv[1], sim.signal_names, sim.signal_units, sim.config)
rec.append(sim.advance(3000))
rec.append(sim.advance(3000))
os._exit(9)  # killed midway: nothing closed
"""


def test_record_of_a_killed_run_is_readable(tmp_path):
    import subprocess
    import sys
    path = tmp_path / "killed.h5"
    rc = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(path)]).returncode
    assert rc == 9
    sig, units, attrs = read_record(path)
    assert sig["x"].shape == (6000,) and units["u"] == "V"
    assert not attrs["complete"] and attrs["seed"] == 7
    assert np.all(np.isfinite(sig["x"]))


def test_record_round_trip(tmp_path, light):
    sim = prepare(make_controller("ff-pismc", light), Sine(duration_s=1.0), light, seed=7)
    path = tmp_path / "r.h5"
    rec = Recorder(path, sim.signal_names, sim.signal_units, sim.config)
    while not sim.finished:
        rec.append(sim.advance(3000))
    rec.close(summary={"ok": 1})
    sig, units, attrs = read_record(path)
    assert sig["t"].size == sim.n and units["x"] == "m" and attrs["seed"] == 7
    assert attrs["config"]["controller"] == "ff-pismc" and attrs["complete"]
    assert attrs["config"]["plant"]["plant"]["damping_ns_per_m"] == 1.6
    assert np.array_equal(sig["u"], sim.result()["u"])
