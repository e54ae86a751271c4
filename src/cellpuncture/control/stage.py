"""Robust sliding control of the XYZ stage (9.3)-(9.8), and a compiled point-to-point move.

    qe  = q - qd,   Sr = qe' + alpha qe
    tau = M0 (qd'' - alpha qe') + B0 (qd' - alpha qe) + G0 - K tanh(Sr / phi)

``tanh`` with a boundary ``phi`` replaces the sign of the proof (smooth, no
chattering).  Gains are ours: alpha = 60 /s, K = 5 N, phi = 2 mm/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..plant.xyz_stage import XYZStageParams


@dataclass(frozen=True)
class StageGains:
    """Sliding gains: alpha [1/s], K [N], phi [m/s]."""

    alpha: float = 60.0
    k: float = 5.0
    phi: float = 2e-3


@nb.njit(cache=True, nogil=True, error_model="numpy")
def stage_law(q, qv, qd, vd, ad, m0, b0, g0, alpha, k, phi, fmax):
    """One axis of (9.8) [N], within the actuator limit."""
    e = q - qd
    ev = qv - vd
    sr = ev + alpha * e
    tau = m0 * (ad - alpha * ev) + b0 * (vd - alpha * e) + g0 - k * np.tanh(sr / phi)
    if tau > fmax:
        tau = fmax
    elif tau < -fmax:
        tau = -fmax
    return tau


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _move(dist, T, dt, m, b, g, m0, b0, g0, alpha, k, phi, fmax, tol, n):
    q = 0.0
    qv = 0.0
    settled = -1.0
    inside = 0.0
    for i in range(n):
        t = i * dt
        tau_ = t / T if t < T else 1.0
        s = tau_
        qd = dist * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
        vd = dist / T * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) if t < T else 0.0
        ad = dist / T ** 2 * (60 * s - 180 * s ** 2 + 120 * s ** 3) if t < T else 0.0
        tau = stage_law(q, qv, qd, vd, ad, m0, b0, g0, alpha, k, phi, fmax)
        a = (tau - b * qv - g) / m
        qv += a * dt
        q += qv * dt
        if t >= T and abs(q - dist) < tol:
            inside += dt
            if inside >= 0.02 and settled < 0:
                settled = t
        else:
            inside = 0.0
    return settled, q


def simulate_move(distance_m: float, *, params: XYZStageParams = XYZStageParams(), gains: StageGains = StageGains(),
                  move_time_s: float = 0.25, tol_m: float = 1e-6, dt: float = 1e-4, axis: int = 1) -> float:
    """Time for a quintic move of ``distance_m`` along ``axis`` to settle within ``tol_m`` for 20 ms [s].

    The controller's nominal model is the stage's own here (``M0 = M``, ...).
    Returns ``inf`` if it does not settle within 5 s.
    """
    m, b = params.mass_kg[axis], params.damping_ns_per_m[axis]
    g = params.gravity()[axis]
    settled, _ = _move(distance_m, move_time_s, dt, m, b, g, m, b, g, gains.alpha, gains.k, gains.phi,
                       params.force_limit_n, tol_m, int(5.0 / dt))
    return float(settled) if settled >= 0 else float("inf")
