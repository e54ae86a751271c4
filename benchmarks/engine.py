"""Benchmark: one closed loop (FF+PISMC on the default plant, 0.1 ms step) in three engines.

* ours: the compiled engine (``cellpuncture.sim.engine``), compile time excluded;
* python-control: ``input_output_response`` of a discrete ``nlsys`` whose
  update runs the same plant (exact ZOH + event-wise Bouc-Wen) and the same
  controller, in two variants: written in plain Python/numpy as a
  python-control user would, and calling our compiled kernels (the fastest
  python-control can be made to go on this loop);
* scipy: ``solve_ivp`` (LSODA) on the continuous plant over every held sample,
  the same controller kernel between samples.

All three run in this process, now, each the best of ``--repeats`` runs (5: the machine is shared);
the baselines run a shorter span (they are slow) and their time is scaled to
the full span, which the output says.
Usage: ``python benchmarks/engine.py [--duration 10] [--baseline-duration 1] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp

from cellpuncture.control import make_controller
from cellpuncture.control.base import N_MODEL
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.piezo_stage import bouc_wen_jump, derivatives, rest_state, zoh_matrices
from cellpuncture.sim.engine import prepare
from cellpuncture.sim.references import Sine

DT = 1e-4


def ours(duration: float) -> tuple[float, np.ndarray]:
    plant = get_plant("book-ch3-lightly-damped")
    sim = prepare(make_controller("ff-pismc", plant), Sine(duration_s=duration), plant, dt=DT)
    sim._compile()
    t0 = time.perf_counter()
    run = sim.run()
    return time.perf_counter() - t0, run["x"]


def best_of(repeats: int, engine, *args, **kw) -> tuple[float, np.ndarray]:
    """The shortest wall time of ``repeats`` runs of ``engine`` (and the output of the last)."""
    runs = [engine(*args, **kw) for _ in range(repeats)]
    return min(r[0] for r in runs), runs[-1][1]


def _setup(duration):
    plant = get_plant("book-ch3-lightly-damped")
    ctrl = make_controller("ff-pismc", plant)
    ref = Sine(duration_s=duration)
    n = int(round(duration / DT)) + 1
    t = np.arange(n) * DT
    xd, vd, ad = ref.sample(t)
    u0, h0 = rest_state(plant.stage, float(xd[0]))
    cs = ctrl.initial_state(float(xd[0]), u0, (xd[0], vd[0], ad[0]))
    return plant, ctrl, t, xd, vd, ad, u0, h0, cs


_bw_python = bouc_wen_jump.py_func
"""The event-wise Bouc-Wen jump run as plain Python (the same source, not compiled)."""


def _ff_pismc_python(cp, s, y, xd, vd, ad, dt):
    """FF + PISMC in plain Python, the same law as ``ff_pismc_kernel``."""
    m, c, k, d, xi1, xi2, xi3, vmin, vmax, tau = cp[:10]
    lam, kp, ki, kr, phi = cp[N_MODEL:N_MODEL + 5]
    u_d = (m * ad + c * vd + k * xd) / (k * d)
    s[3] = _bw_python(s[3], u_d - s[4], d, xi1, xi2, xi3)
    s[4] = u_d
    comp = s[3] / d
    vr = (y - s[1]) / dt
    v = s[2] + dt / (tau + dt) * (vr - s[2])
    s[1], s[2] = y, v
    e, de = xd - y, vd - v
    sl = de + lam * e
    tau_m = m / (k * d) * (ad + lam * de) + c / (k * d) * (vd + lam * e) + y / d
    sat = min(max(sl / phi, -1.0), 1.0)
    i_new = s[0] + sl * dt
    u = comp + tau_m + kp * sl + ki * i_new + kr * sat
    if (u > vmax and sl > 0) or (u < vmin and sl < 0):
        u = comp + tau_m + kp * sl + ki * s[0] + kr * sat
    else:
        s[0] = i_new
    return min(max(u, vmin), vmax)


def python_control(duration: float, *, compiled: bool) -> tuple[float, np.ndarray]:
    import control as ct

    plant, ctrl, t, xd, vd, ad, u0, h0, cs = _setup(duration)
    p = plant.stage
    phi, gamma = zoh_matrices(p, DT)
    ncs = cs.size
    sig = np.zeros(8)
    cp = [float(v) for v in ctrl.params]
    bw = bouc_wen_jump if compiled else _bw_python

    def upd(_t, z, r, _params):
        z = np.array(z, dtype=float)
        x, v, h, ulast = z[:4]
        s = z[4:4 + ncs].copy()
        if compiled:
            u = ctrl.step(s, x, (r[0], r[1], r[2]), DT, sig)
        else:
            u = _ff_pismc_python(cp, s, x, r[0], r[1], r[2], DT)
        u = min(max(u, 0.0), 120.0)
        h = bw(h, u - ulast, p.d_m_per_v, p.xi1, p.xi2, p.xi3)
        w = p.stiffness_n_per_m * (p.d_m_per_v * u - h)
        xv = phi @ np.array([x, v]) + gamma * w
        return np.concatenate([[xv[0], xv[1], h, u], s])

    sys = ct.nlsys(upd, lambda _t, z, r, _p: z[:1], inputs=3, outputs=1, states=4 + ncs, dt=DT)
    z0 = np.concatenate([[xd[0], 0.0, h0, u0], cs])
    t0 = time.perf_counter()
    resp = ct.input_output_response(sys, t, np.vstack([xd, vd, ad]), z0)
    return time.perf_counter() - t0, np.asarray(resp.outputs).ravel()


def scipy_lsoda(duration: float) -> tuple[float, np.ndarray]:
    plant, ctrl, t, xd, vd, ad, u0, h0, cs = _setup(duration)
    p = plant.stage
    z = np.array([xd[0], 0.0, h0])
    ulast = u0
    sig = np.zeros(8)
    out = np.empty(t.size)
    t0 = time.perf_counter()
    for k in range(t.size):
        out[k] = z[0]
        u = min(max(ctrl.step(cs, z[0], (xd[k], vd[k], ad[k]), DT, sig), 0.0), 120.0)
        z[2] = bouc_wen_jump(z[2], u - ulast, p.d_m_per_v, p.xi1, p.xi2, p.xi3)
        ulast = u
        sol = solve_ivp(lambda _t, y: derivatives(y, u, 0.0, 0.0, p), (0.0, DT), z, method="LSODA",
                        rtol=1e-8, atol=1e-13)
        z = sol.y[:, -1]
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated span of our engine [s]")
    ap.add_argument("--baseline-duration", type=float, default=1.0,
                    help="simulated span of each baseline [s], scaled to --duration")
    ap.add_argument("--repeats", type=int, default=5, help="runs of each engine; the best counts")
    a = ap.parse_args()
    scale = a.duration / a.baseline_duration
    r = max(1, a.repeats)
    t_ours, x_ours = best_of(r, ours, a.duration)
    t_pc, x_pc = best_of(r, python_control, a.baseline_duration, compiled=False)
    t_pk, x_pk = best_of(r, python_control, a.baseline_duration, compiled=True)
    t_sp, x_sp = best_of(r, scipy_lsoda, a.baseline_duration)
    nb_ = x_pc.size
    print(f"closed loop: ff-pismc on book-ch3-lightly-damped, 1 Hz sine, dt = {DT * 1e3:g} ms")
    print(f"agreement over the first {a.baseline_duration:g} s: max |x_ours - x| = "
          f"{np.max(np.abs(x_ours[:nb_] - x_pc)) * 1e6:.1e} um (python-control, Python update), "
          f"{np.max(np.abs(x_ours[:nb_] - x_pk)) * 1e6:.1e} um (compiled update), "
          f"{np.max(np.abs(x_ours[:nb_] - x_sp)) * 1e6:.1e} um (LSODA)")
    print(f"{'engine':<16}{'simulated [s]':>14}{'wall [s]':>12}{'wall for ' + f'{a.duration:g} s':>18}"
          f"{'x real time':>14}{'ratio':>10}")
    rows = [("ours", a.duration, t_ours, t_ours),
            ("python-control", a.baseline_duration, t_pc, t_pc * scale),
            ("p-c + kernels", a.baseline_duration, t_pk, t_pk * scale),
            ("scipy LSODA", a.baseline_duration, t_sp, t_sp * scale)]
    for name, span, wall, full in rows:
        print(f"{name:<16}{span:>14g}{wall:>12.4f}{full:>18.3f}{a.duration / full:>14.0f}"
              f"{full / t_ours:>10.0f}")
    print(f"best of {r} runs each; ratio = wall time of that engine for the full span / ours "
          "(baselines scaled linearly);")
    print("python-control: plain-Python update; p-c + kernels: the update calls our compiled kernels")


if __name__ == "__main__":
    main()
