"""The closed loop of a puncture: stage, needle on the force-sensor flexure, embryo, ADC, supervisor.

The same plant kernels as the tracking engine (exact-ZOH stage with the
event-wise Bouc-Wen, amplifier, laser sensor), plus the needle: a mass on the
flexure, pushed by the stage and pushed back by the embryo, advanced with the
stage by :func:`~cellpuncture.plant.puncture_plant.puncture_plant_period` (the
kernel the rigs that emulate a puncture advance too).  The force sensor converts at its own rate and
holds its reading between conversions.

Fault injection for tests and studies: ``late[k] != 0`` tells the supervisor
that step ``k`` overran its deadline; ``force_fault[k] != 0`` makes that
force reading NaN.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..core.errors import ConfigError
from ..plant.amplifier import amplifier_output
from ..plant.contact import contact_force
from ..plant.puncture_plant import flexure_force, puncture_plant_period
from ..plant.sensors import force_counts, sensor_reading

LOG = ("t", "x", "y_tip", "y_meas", "f_meas", "f_flexure", "f_contact", "u", "rho", "stage", "xd", "fd",
       "u_p", "u_f")
"""Columns of the puncture log (``u_p``, ``u_f``: the position and force laws' outputs before the mix)."""
LOG_UNITS = ("s", "m", "m", "m", "N", "N", "N", "V", "1", "1", "m", "N", "V", "V")


@nb.njit(nogil=True, error_model="numpy")
def puncture_loop(task, sp, ss, pp, ps, fp, fs, xs, pk, ak, sk, fk, ek, dbuf, noise_y, noise_f, late, fault,
                  dt, nsub, log, psig, fsig, ev, fdp):
    """Run up to ``log.shape[0]`` steps or until the task ends; return the number of steps run."""
    p00, p01, p10, p11, g0, g1, ke, d, xi1, xi2, xi3, mass, damping = pk
    v_min, v_max, du_max, lsb = ak
    res, sd, rng_ = sk
    vpn, imb, lsbf, noisev, fs_counts, ks, mn, cs, period = fk
    kc, cc, frup, tdrop, cin, xe = ek
    x, v, h, up, ua = xs[0], xs[1], xs[2], xs[3], xs[4]
    yt, ytv, torn = xs[5], xs[6], xs[7]
    counts = xs[8]
    t_next = 0.0
    hsub = dt / nsub
    sig = np.zeros(7)
    tr = np.empty(3)
    n = log.shape[0]
    done = n
    for k in range(n):
        t = k * dt
        # the laser reading, delayed by len(dbuf) - 1 samples (newest written last)
        for i in range(dbuf.size - 1):
            dbuf[i] = dbuf[i + 1]
        dbuf[dbuf.size - 1] = sensor_reading(x, noise_y[k], res, sd, rng_)
        y = dbuf[0]
        f_flex = flexure_force(x, v, yt, ytv, ks, cs)
        fresh = 0.0
        if t >= t_next - 1e-12:
            counts = force_counts(f_flex, noise_f[k], vpn, imb, lsbf, noisev, fs_counts)
            t_next += period
            fresh = 1.0
        c_in = np.nan if fault[k] != 0.0 else counts
        fe_now, _ = contact_force(yt, ytv, torn, t, kc, cc, frup, tdrop, cin, xe)
        tr[0] = x
        tr[1] = v
        tr[2] = (ke * (d * up - h) - f_flex - damping * v - ke * x) / mass
        u = amplifier_output(task(sp, ss, pp, ps, fp, fs, y, c_in, fresh, late[k], tr, t, dt, sig, psig, fsig, ev,
                                  fdp),
                             ua, v_min, v_max, du_max, lsb)
        ua = u
        log[k, 0] = t
        log[k, 1] = x
        log[k, 2] = yt
        log[k, 3] = y
        log[k, 4] = sig[2]
        log[k, 5] = f_flex
        log[k, 6] = fe_now
        log[k, 7] = u
        log[k, 8] = sig[1]
        log[k, 9] = sig[0]
        log[k, 10] = sig[4]
        log[k, 11] = sig[3]
        log[k, 12] = sig[5]
        log[k, 13] = sig[6]
        x, v, h, yt, ytv, torn, tear_y, tear_v = puncture_plant_period(x, v, h, up, u, yt, ytv, torn, t, hsub, nsub,
                                                                       pk, ek, ks, cs, mn)
        if np.isfinite(tear_y):
            xs[9], xs[10] = tear_y, tear_v  # the tip where, and how fast, the chorion tore
        up = u
        if not np.isfinite(x):
            done = k + 1
            break
        if ev[0] == 1.0:
            done = k + 1
            break
    xs[0], xs[1], xs[2], xs[3], xs[4], xs[5], xs[6], xs[7], xs[8] = x, v, h, up, ua, yt, ytv, torn, counts
    return done


@dataclass
class PunctureRun:
    """The log of one puncture (SI) and what the supervisor recorded."""

    log: np.ndarray
    events: np.ndarray
    wall_s: float
    dt: float
    torn_at_s: float = -1.0
    tip_at_tear_m: float = float("nan")
    tip_speed_at_tear_m_per_s: float = float("nan")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.log[:, LOG.index(name)]


def per_step(flags, n: int, name: str) -> np.ndarray:
    """A fault-injection array as the compiled loop reads it: one value per step for all ``n`` steps
    (``None``: no fault; a shorter array has none after its end, a longer one is cut), so that the
    loop never reads past its end.

    Raises
    ------
    ConfigError
        If ``flags`` is not one-dimensional.
    """
    out = np.zeros(n)
    if flags is None:
        return out
    a = np.asarray(flags, float)
    if a.ndim != 1:
        raise ConfigError(f"{name} has shape {a.shape} (valid: one value per step, a 1-D array)")
    m = min(n, a.size)
    out[:m] = a[:m]
    return out


def run_loop(task, sp, ss, pp, ps, fp, fs, xs, pk, ak, sk, fk, ek, *, n: int, dt: float, seed: int,
             noise_m: float, delay: int = 0, late=None, fault=None, sub_step_s: float = 1e-5,
             force_profile=None) -> PunctureRun:
    """Prepare the noise and the fault arrays, run the loop (compile excluded), return the log."""
    rng = np.random.default_rng(seed)
    noise_y = rng.standard_normal(n) if noise_m > 0 else np.zeros(n)
    noise_f = rng.standard_normal(n)
    late, fault = per_step(late, n, "late"), per_step(fault, n, "force_fault")
    nsub = max(1, int(np.ceil(dt / sub_step_s - 1e-9)))
    log = np.full((n, len(LOG)), np.nan)
    psig, fsig = np.zeros(7), np.zeros(7)
    ev = np.zeros(2 + 4 * 64)
    t0 = time.perf_counter()
    dbuf = np.full(delay + 1, xs[0])
    k = puncture_loop(task, sp, ss, pp, ps, fp, fs, xs, pk, ak, sk, fk, ek, dbuf, noise_y, noise_f, late, fault,
                      dt, nsub, log, psig, fsig, ev,
                      np.zeros(1) if force_profile is None else np.ascontiguousarray(force_profile, float))
    return PunctureRun(log[:k], ev, time.perf_counter() - t0, dt, float(xs[7]), float(xs[9]), float(xs[10]))
