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


ENCODER_RESOLUTION_M = 5e-9
FRICTION_N = 0.05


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
def _move(dist, T, dt, m, b, g, m0, b0, g0, alpha, k, phi, fmax, tol, n, res=0.0, fric=0.0):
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
        qm = np.round(q / res) * res if res > 0.0 else q  # the encoder
        tau = stage_law(qm, qv, qd, vd, ad, m0, b0, g0, alpha, k, phi, fmax)
        f = tau - b * qv - g
        if qv > 0.0:
            f -= fric
        elif qv < 0.0:
            f += fric
        a = f / m
        qv += a * dt
        q += qv * dt
        if t >= T and abs(q - dist) < tol:
            inside += dt
            if inside >= 0.02 and settled < 0:
                settled = t
        else:
            inside = 0.0
    return settled, q


def move_axis(distance_m: float, *, params: XYZStageParams = XYZStageParams(), gains: StageGains = StageGains(),
              move_time_s: float | None = None, tol_m: float = 0.02e-6, dt: float = 1e-4,
              axis: int = 1) -> tuple[float, float]:
    """A quintic move of ``distance_m`` on one axis: ``(settling time [s], final error [m])``.

    The move time defaults to ``0.1 s + 2 sqrt(|d| / 1 m/s^2)`` (a 1 m/s^2
    profile); settled means within ``tol_m`` for 20 ms.  The time is ``inf``
    when it does not settle within 5 s.
    """
    m, b = params.mass_kg[axis], params.damping_ns_per_m[axis]
    g = params.gravity()[axis]
    T = move_time_s if move_time_s is not None else 0.1 + 2.0 * float(np.sqrt(abs(distance_m)))
    # the controller's model is 10 % light and 20 % over-damped; the carriage has 0.05 N of
    # Coulomb friction; the encoder resolves 5 nm
    settled, q = _move(distance_m, T, dt, m, b, g, 0.9 * m, 1.2 * b, g, gains.alpha, gains.k, gains.phi,
                       params.force_limit_n, tol_m, int(5.0 / dt), ENCODER_RESOLUTION_M, FRICTION_N)
    return (float(settled) if settled >= 0 else float("inf")), float(q - distance_m)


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
