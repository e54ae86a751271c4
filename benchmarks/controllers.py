"""Benchmark: the cost of one step of every registered controller, against a 10 kHz loop's budget.

For each controller (the fractional ones with a 1000-sample Grünwald–Letnikov
memory, four times the default) it measures, in this run:

* compiled: the kernel called from a compiled loop, as the engine and the
  real-time runner call it (mean over 200 000 steps on a varying measurement);
* from Python: ``Controller.step`` called from the interpreter (mean over
  20 000 calls), the path a Python-level hardware loop would take;

and prints both against the 100 us budget of a 10 kHz loop, and their ratio.
Then what ``Controller.step``'s array checks cost (the same loop through the bare kernel call),
and the puncture supervisor's step (``puncture_task``: the trips, the stage
machine, the references, the weight factor and both laws), in contact, where
both laws run every step, for each force law, compiled and from Python.
Last, the DAQ stage's work each period from Python (``DaqStage.sense`` and ``drive_v``: the
encoder's reading to the sliding law's drive) against the same law in a compiled loop.
Usage: ``python benchmarks/controllers.py``.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numba as nb
import numpy as np

from cellpuncture.control import available_controllers, make_controller
from cellpuncture.control.fontsm import VARIANTS as FONTSM_VARIANTS, make_fontsm
from cellpuncture.control.gains import TDE_TUNING
from cellpuncture.control.tde import TDEOptions
from cellpuncture.plant.catalogue import get_plant

BUDGET_S = 1e-4
N_COMPILED = 200_000
N_PYTHON = 20_000
MEMORY = 1000


@nb.njit(nogil=True)
def _loop(kernel, p, s, y, xd, vd, ad, dt, sig, tr):
    acc = 0.0
    for k in range(y.size):
        acc += kernel(p, s, y[k], tr, xd[k], vd[k], ad[k], dt, sig)
    return acc


HYSTERESIS = ("fontsm-tde", "mb-fntsm", "fpid-tde", "fpd-tde")
"""The model-based laws, timed also with the hysteresis model in the law (``+hys``)."""


def _build(name, plant):
    hm = name.endswith(" +hys")
    name = name.removesuffix(" +hys")
    note = "hysteresis model in the law" if hm else ""
    if name in FONTSM_VARIANTS and FONTSM_VARIANTS[name][1]:
        t = TDE_TUNING["sim"]
        g = replace(t.fontsm, memory=MEMORY)
        if FONTSM_VARIANTS[name][0]:
            g = replace(g, mb_scale=t.fontsm_model_free_mb_scale)
        opts = TDEOptions("red", t.fontsm_lipschitz, hysteresis_model=hm)
        return make_fontsm(name, plant, g, opts), ", ".join(x for x in (f"{MEMORY}-sample memory", note) if x)
    return make_controller(name, plant, hysteresis_model=hm), note


def main() -> None:
    plant = get_plant("book-ch3-lightly-damped")
    dt = 1e-4
    t = np.arange(N_COMPILED) * dt
    xd = 55e-6 - 45e-6 * np.cos(np.pi * t)
    vd = 45e-6 * np.pi * np.sin(np.pi * t)
    ad = 45e-6 * np.pi ** 2 * np.cos(np.pi * t)
    y = xd + 1e-9 * np.random.default_rng(0).standard_normal(t.size)
    tr = np.full(3, np.nan)
    print(f"one controller step, dt = {dt:g} s; budget of a 10 kHz loop: {BUDGET_S * 1e6:.0f} us")
    print(f"{'controller':15s} {'compiled [ns]':>14s} {'% budget':>9s} {'Python [us]':>12s} "
          f"{'% budget':>9s} {'Python/compiled':>16s}  note")
    for name in [*available_controllers(), *(f"{n} +hys" for n in HYSTERESIS)]:
        c, note = _build(name, plant)
        sig = np.zeros(max(len(c.signal_names), 1))
        s = c.initial_state(float(xd[0]), 14.6, (float(xd[0]), float(vd[0]), float(ad[0])))
        _loop(c.kernel, c.params, s, y[:10], xd[:10], vd[:10], ad[:10], dt, sig, tr)  # compile
        s = c.initial_state(float(xd[0]), 14.6, (float(xd[0]), float(vd[0]), float(ad[0])))
        t0 = time.perf_counter()
        _loop(c.kernel, c.params, s, y, xd, vd, ad, dt, sig, tr)
        comp = (time.perf_counter() - t0) / y.size
        s = c.initial_state(float(xd[0]), 14.6, (float(xd[0]), float(vd[0]), float(ad[0])))
        step = c.step
        t0 = time.perf_counter()
        for k in range(N_PYTHON):
            step(s, float(y[k]), (float(xd[k]), float(vd[k]), float(ad[k])), dt, sig)
        py = (time.perf_counter() - t0) / N_PYTHON
        print(f"{name:15s} {comp * 1e9:14.0f} {comp / BUDGET_S * 100:9.2f} {py * 1e6:12.2f} "
              f"{py / BUDGET_S * 100:9.1f} {py / comp:16.0f}  {note}")


def checked_step() -> None:
    """What ``Controller.step``'s array checks cost: the same Python loop through ``step`` and
    through the bare kernel call it guards, interleaved, best of five rounds each."""
    from cellpuncture.control.base import _NO_TRUTH

    plant = get_plant("book-ch3-lightly-damped")
    y = np.linspace(10e-6, 20e-6, N_PYTHON)
    print("\nController.step's array checks (the kernels have no bounds checks), from Python, dt = 1e-4 s")
    print(f"{'controller':15s} {'checked [us]':>13s} {'bare [us]':>10s} {'checks [us]':>12s}")
    for name in ("pid", "fpid-tde"):
        c = make_controller(name, plant)
        k, p = c.kernel, c.params
        sig = np.zeros(max(len(c.signal_names), 1))

        def bare(state, yk, ref, dt, signals):
            return k(p, state, yk, _NO_TRUTH, ref[0], ref[1], ref[2], dt, signals)

        best = {"checked": np.inf, "bare": np.inf}
        for _ in range(5):
            for label, f in (("checked", c.step), ("bare", bare)):
                s = c.initial_state(10e-6, 0.0, (10e-6, 0.0, 0.0))
                t0 = time.perf_counter()
                for i in range(N_PYTHON):
                    f(s, float(y[i]), (float(y[i]), 0.0, 0.0), 1e-4, sig)
                best[label] = min(best[label], (time.perf_counter() - t0) / N_PYTHON)
        print(f"{name:15s} {best['checked'] * 1e6:13.2f} {best['bare'] * 1e6:10.2f} "
              f"{(best['checked'] - best['bare']) * 1e6:12.2f}")


@nb.njit(cache=False)
def _supervisor_loop(task, sp, ss, pp, ps, fp, fs, y, counts, fresh, dt, sig, psig, fsig, ev, fdp):
    tr = np.full(3, np.nan)
    acc = 0.0
    for k in range(y.size):
        acc += task(sp, ss, pp, ps, fp, fs, y[k], counts[k], fresh[k], 0.0, tr, k * dt, dt, sig, psig, fsig, ev, fdp)
    return acc


def supervisor() -> None:
    """Time the supervisor's step in contact (stage 1) with each force law."""
    from cellpuncture.plant.contact import embryo
    from cellpuncture.plant.sensors import ForceSensorParams, calibrate
    from cellpuncture.puncture.campaign import prepare_puncture
    from cellpuncture.puncture.supervisor import PunctureSettings, puncture_task

    sensor = ForceSensorParams()
    cal = calibrate(sensor, seed=0)
    dt = 1e-4
    n = N_COMPILED
    t = np.arange(n) * dt
    # in contact from the first step: the stage moving about 40 um, the force rising slowly from
    # 6 to 106 mN (no rupture; the no-rupture trip set beyond the run)
    y = 40e-6 + 5e-6 * np.sin(2 * np.pi * 0.5 * t)
    force = 6e-3 + 0.1 * t / t[-1]
    counts = cal.offset_counts + force / cal.newtons_per_count
    fresh = (np.arange(n) % 8 == 0).astype(float)
    print(f"\npuncture supervisor step in contact (both laws), dt = {dt:g} s: in a compiled loop, and called")
    print("from Python once a step as the rig loop (puncture/rig_loop.py) calls it")
    print(f"{'force law':14s} {'compiled [ns]':>14s} {'% budget':>9s} {'from Python [ns]':>17s} {'% budget':>9s} "
          f"{'ratio':>6s}")
    for law in ("tde-pid-force", "pid-force"):
        su = prepare_puncture(embryo("gastrula"), PunctureSettings(force_law=law, max_puncture_s=1e3), sensor=sensor)

        def at_rest():
            """The supervisor's and the laws' states at the start, and the signal and event buffers."""
            return (su.sp, su.ss.copy(), su.position.params, su.ps.copy(), su.force.params, su.fs.copy()), \
                (np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(2 + 4 * 64), np.zeros(1))

        args, bufs = at_rest()
        _supervisor_loop(puncture_task, *args, y[:20], counts[:20], fresh[:20], dt, *bufs)  # compile
        args, bufs = at_rest()
        t0 = time.perf_counter()
        _supervisor_loop(puncture_task, *args, y, counts, fresh, dt, *bufs)
        comp = (time.perf_counter() - t0) / n
        stage = int(args[1][0])
        assert stage == 1, f"the benchmark left contact (stage {stage})"
        m = min(n, N_PYTHON)
        tr = np.full(3, np.nan)
        best = np.inf
        for _ in range(5):
            args, bufs = at_rest()
            sig, psig, fsig, ev, fdp = bufs
            t0 = time.perf_counter()
            for k in range(m):
                puncture_task(*args, float(y[k]), float(counts[k]), float(fresh[k]), 0.0, tr, k * dt, dt, sig, psig,
                              fsig, ev, fdp)
            best = min(best, (time.perf_counter() - t0) / m)
        assert int(args[1][0]) == 1, "the benchmark left contact"
        print(f"{law:14s} {comp * 1e9:14.0f} {comp / BUDGET_S * 100:9.2f} {best * 1e9:17.0f} "
              f"{best / BUDGET_S * 100:9.2f} {best / comp:6.1f}")


@nb.njit(cache=True)
def _stage_loop(law, q, qv, m0, b0, alpha, k, phi, fmax):
    acc = 0.0
    for i in range(q.size):
        acc += law(q[i], qv[i], 0.0, 0.0, 0.0, m0, b0, 0.0, alpha, k, phi, fmax)
    return acc


def daq_stage() -> None:
    """Time the DAQ stage's work each period from Python (the encoder's reading to the law's drive,
    ``DaqStage.sense`` then ``drive_v``), against the same law in a compiled loop."""
    from types import SimpleNamespace

    from cellpuncture.control.stage import stage_law
    from cellpuncture.hardware.backends.daqmx import DaqStage
    from cellpuncture.hardware.rig import StageConfig

    cfg = StageConfig("Dev1/ao1", 4.0, "Dev1/ctr0", 2e-8, "/Dev1/ai/SampleClock")
    stage = DaqStage(SimpleNamespace(cfg=SimpleNamespace(stage=cfg, rate_hz=1000.0)))
    n = N_PYTHON
    q = 2e-6 * np.sin(np.arange(n) * 0.01)  # holding, within a few um of the target
    qv = np.gradient(q) * 1e3
    args = (cfg.mass_kg, cfg.damping_ns_per_m, cfg.alpha_per_s, cfg.k_n, cfg.phi_m_per_s, cfg.force_limit_n)
    _stage_loop(stage_law, q[:10], qv[:10], *args)  # compile
    t0 = time.perf_counter()
    _stage_loop(stage_law, q, qv, *args)
    comp = (time.perf_counter() - t0) / n
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for k in range(n):
            stage.sense(float(q[k]))
            stage.drive_v()
        best = min(best, (time.perf_counter() - t0) / n)
    print("\nDAQ stage each period (encoder reading to drive, DaqStage.sense + drive_v) from Python, "
          "against its law in a compiled loop")
    print(f"{'compiled [ns]':>14s} {'from Python [ns]':>17s} {'% of 1 kHz':>11s} {'% of 10 kHz':>12s} {'ratio':>6s}")
    print(f"{comp * 1e9:14.0f} {best * 1e9:17.0f} {best / 1e-3 * 100:11.2f} {best / BUDGET_S * 100:12.2f} "
          f"{best / comp:6.1f}")


if __name__ == "__main__":
    main()
    checked_step()
    supervisor()
    daq_stage()
