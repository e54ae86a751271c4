"""An LQ way out after the tear: a Kalman observer of the released stage and needle, and an LQ law
on the voltage's changes.

After the chorion tears, the stage and the needle on the force sensor's flexure are a lightly damped
pair released from the load.  The oracle of :mod:`cellpuncture.puncture.oracle` shows that taking
them to the target needs no braking on most embryos, only a command that does not fight the
release.  This law does that with the nominal model:

* the model: the stage ``m x'' + b x' + ke x = ke d (u + delta) - f``, the needle
  ``mn q'' = f``, ``f = ks (x - q) + cs (x' - q')`` (the flexure), ``delta`` a constant offset of
  the voltage (the hysteresis, the model's error), exact zero-order hold at the control step; with
  one sample of I/O delay the laser reads the previous sample's position;
* a steady-state Kalman observer of ``(x, x', q, q', delta[, x_prev])`` from the laser alone;
* an LQ law on ``du`` (the state augmented with the last command) for the cost
  ``sum ((x - x_r)^2 + (q - x_r)^2) / s_x^2 + du^2 / s_u^2`` (Bryson's scales ``s_x``, ``s_u``),
  about the steady state of a reference ``x_r`` (the supervisor's quintic), whose voltage is
  ``x_r / d - delta``; optionally with ``du`` limited to a largest change a sample (a slew
  limit: the observer predicts with the command applied, so the limit winds nothing up).

It starts at the detection from the stage's reading and velocity estimate, the flexure's force
reading (the needle's deflection) and the offset that balances the load just released before the
tear: ``delta = (x + f_peak / ke) / d - u``.  Parameters are arguments of the compiled kernels.
"""

from __future__ import annotations

import functools

import numba as nb
import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

from ..core.errors import ConfigError

NX = 6
"""Observer states: x, x', q, q', delta, the previous x (the laser's delay)."""
(L_H, L_D, L_KE, L_KS) = range(4)
L_A = 4
L_B = L_A + NX * NX
L_L = L_B + NX
L_K = L_L + NX
L_DUMAX = L_K + 5
N_PARAMS = L_DUMAX + 1
N_STATE = NX + 1
"""The observer's states and the last command."""


def lq_way_out_params(mass_kg: float, damping_ns_per_m: float, stiffness_n_per_m: float, d_m_per_v: float,
                      flexure_n_per_m: float, flexure_ns_per_m: float, needle_kg: float, dt: float,
                      delay: int, *, position_scale_m: float = 1e-6, step_scale_v: float = 0.018,
                      laser_noise_m: float = 1e-9, offset_rate_v: float = 10.0,
                      max_step_v: float = float("inf")) -> np.ndarray:
    """The law's parameter vector (SI): a copy of the design, solved once for each set of arguments
    (every embryo of a campaign shares one).

    Parameters
    ----------
    mass_kg, damping_ns_per_m, stiffness_n_per_m, d_m_per_v : float
        The stage's nominal model.
    flexure_n_per_m, flexure_ns_per_m, needle_kg : float
        The force sensor's flexure and the needle.
    dt : float
        Control step [s].
    delay : int
        Samples of I/O delay of the laser (0 or 1).
    position_scale_m, step_scale_v : float
        Bryson's scales of the cost: a position error of ``position_scale_m`` costs as much as a
        voltage change of ``step_scale_v`` a sample.
    laser_noise_m : float
        The laser's noise for the observer (a floor of 1 nm: an ideal sensor still quantizes).
    offset_rate_v : float
        How fast the offset may wander, per square root of a second [V/sqrt(s)].
    max_step_v : float
        The largest change of the command a sample [V] (``inf``: none).

    Raises
    ------
    ConfigError
        For a delay other than 0 or 1, or a non-positive scale or step.
    """
    return _design(float(mass_kg), float(damping_ns_per_m), float(stiffness_n_per_m), float(d_m_per_v),
                   float(flexure_n_per_m), float(flexure_ns_per_m), float(needle_kg), float(dt), delay,
                   float(position_scale_m), float(step_scale_v), float(laser_noise_m), float(offset_rate_v),
                   float(max_step_v)).copy()


@functools.lru_cache(maxsize=32)
def _design(mass_kg, damping_ns_per_m, stiffness_n_per_m, d_m_per_v, flexure_n_per_m, flexure_ns_per_m, needle_kg,
            dt, delay, position_scale_m, step_scale_v, laser_noise_m, offset_rate_v, max_step_v):
    """The two Riccati solutions and the packed parameters (:func:`lq_way_out_params`)."""
    if delay not in (0, 1):
        raise ConfigError(f"LQ way out: I/O delay = {delay!r} samples is not supported (valid: 0, 1)")
    for name, v in (("position_scale_m", position_scale_m), ("step_scale_v", step_scale_v), ("dt", dt),
                    ("max_step_v", max_step_v)):
        if not v > 0.0:
            raise ConfigError(f"LQ way out: {name} = {v!r} is out of range (valid: > 0)")
    m, b, ke, d = mass_kg, damping_ns_per_m, stiffness_n_per_m, d_m_per_v
    ks, cs, mn = flexure_n_per_m, flexure_ns_per_m, needle_kg
    ac = np.array([[0.0, 1.0, 0.0, 0.0],
                   [-(ke + ks) / m, -(b + cs) / m, ks / m, cs / m],
                   [0.0, 0.0, 0.0, 1.0],
                   [ks / mn, cs / mn, -ks / mn, -cs / mn]])
    bc = np.array([[0.0], [ke * d / m], [0.0], [0.0]])
    ad, bd, *_ = cont2discrete((ac, bc, np.eye(4), np.zeros((4, 1))), dt)
    a = np.zeros((NX, NX))
    a[:4, :4] = ad
    a[:4, 4] = bd[:, 0]
    a[4, 4] = 1.0
    a[5, 0] = 1.0
    bvec = np.zeros(NX)
    bvec[:4] = bd[:, 0]
    h = 5 if delay == 1 else 0
    c = np.zeros((1, NX))
    c[0, h] = 1.0
    # the observer: unknown forces of 2 mN on the stage and 0.2 mN on the needle (rms over a
    # step), the offset wandering at offset_rate_v
    acc = 2e-3 / m * dt, 2e-4 / mn * dt
    w = np.diag([1e-24, acc[0] ** 2, 1e-24, acc[1] ** 2, offset_rate_v ** 2 * dt, 1e-24])
    r = max(laser_noise_m, 1e-9) ** 2
    p = solve_discrete_are(a.T, c.T, w, np.array([[r]]))
    gain = (p @ c.T / (c @ p @ c.T + r))[:, 0]
    # the regulator on (x - x_r, x', q - x_r, q', u - u_r) with du as its input: the observer's
    # first five states, the offset's place taken by the last command
    az = a[:5, :5]
    bz = np.append(bvec[:4], 1.0)[:, None]
    q = np.diag([1.0, 0.0, 1.0, 0.0, 0.0]) / position_scale_m ** 2
    rr = np.array([[1.0 / step_scale_v ** 2]])
    pz = solve_discrete_are(az, bz, q, rr)
    k = np.linalg.solve(rr + bz.T @ pz @ bz, bz.T @ pz @ az)[0]
    out = np.zeros(N_PARAMS)
    out[L_H], out[L_D], out[L_KE], out[L_KS] = h, d, ke, ks
    out[L_A:L_B] = a.ravel()
    out[L_B:L_L] = bvec
    out[L_L:L_K] = gain
    out[L_K:L_DUMAX] = k
    out[L_DUMAX] = max_step_v
    return out


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def lq_way_out_start(lp, ls, x, v, f_flexure, f_load, u_prev):
    """Start the observer at the detection: the stage at ``x`` [m] moving at ``v`` [m/s], the flexure
    reading ``f_flexure`` [N], the load just released ``f_load`` [N], the last command ``u_prev`` [V]."""
    ls[0] = x
    ls[1] = v
    ls[2] = x - f_flexure / lp[L_KS]
    ls[3] = v
    ls[4] = (x + f_load / lp[L_KE]) / lp[L_D] - u_prev
    ls[5] = x
    ls[6] = u_prev


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def lq_way_out_step(lp, ls, ym, xr, vr, v_min, v_max):
    """One step: correct the observer with the laser's ``ym`` [m], the command towards the reference
    ``(xr, vr)`` [m, m/s], changed by at most the largest step and within ``[v_min, v_max]`` [V],
    then predict with it; returns it."""
    h = int(lp[L_H])
    innov = ym - ls[h]
    for i in range(NX):
        ls[i] += lp[L_L + i] * innov
    u_ref = xr / lp[L_D] - ls[4]
    du = -(lp[L_K] * (ls[0] - xr) + lp[L_K + 1] * (ls[1] - vr) + lp[L_K + 2] * (ls[2] - xr)
           + lp[L_K + 3] * (ls[3] - vr) + lp[L_K + 4] * (ls[6] - u_ref))
    du_max = lp[L_DUMAX]
    if du > du_max:
        du = du_max
    elif du < -du_max:
        du = -du_max
    u = ls[6] + du
    if u < v_min:
        u = v_min
    elif u > v_max:
        u = v_max
    nxt = np.empty(NX)
    for i in range(NX):
        acc = lp[L_B + i] * u
        for j in range(NX):
            acc += lp[L_A + i * NX + j] * ls[j]
        nxt[i] = acc
    for i in range(NX):
        ls[i] = nxt[i]
    ls[6] = u
    return u


__all__ = ["N_PARAMS", "N_STATE", "lq_way_out_params", "lq_way_out_start", "lq_way_out_step"]
