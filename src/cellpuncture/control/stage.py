"""Robust sliding control of the XYZ stage (9.3)-(9.8): the law of one axis and the quintic path it
follows (the moves it makes are simulated in :mod:`cellpuncture.sim.xyz`; on a DAQ rig the law drives
the stage's amplifier, :mod:`cellpuncture.hardware.backends.daqmx`).

    qe  = q - qd,   Sr = qe' + alpha qe
    tau = M0 (qd'' - alpha qe') + B0 (qd' - alpha qe) + G0 - K tanh(Sr / phi)

``tanh`` with a boundary ``phi`` replaces the sign of the proof (smooth, no
chattering).  Gains are ours: alpha = 60 /s, K = 5 N, phi = 2 mm/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np


@dataclass(frozen=True)
class StageGains:
    """Sliding gains: alpha [1/s], K [N], phi [m/s]."""

    alpha: float = 60.0
    k: float = 5.0
    phi: float = 2e-3


@nb.njit(cache=True, nogil=True, error_model="numpy")
def quintic(dist, T, t):
    """The move's path at ``t`` [s]: ``(qd [m], qd' [m/s], qd'' [m/s^2])`` of a quintic of ``dist`` [m]
    over ``T`` [s] from rest to rest (then ``dist`` at rest)."""
    if t >= T:
        return dist, 0.0, 0.0
    s = t / T
    return (dist * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5), dist / T * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4),
            dist / T ** 2 * (60 * s - 180 * s ** 2 + 120 * s ** 3))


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


def sampled_loop_radius(m0: float, b0: float, gains: StageGains, dt: float, *, velocity_filter_s: float = 0.0,
                        delay: int = 1) -> float:
    """Spectral radius of the law (9.8) sampled every ``dt`` [s] about a path at rest, on the carriage
    ``m0 q'' + b0 q' = tau`` (its nominal model): stable below 1.

    Inside the boundary layer the law is linear, ``tau = -(M0 alpha + K/phi) qe' - (B0 alpha +
    K alpha/phi) qe``.  The position is the encoder's (exact), the velocity its backward difference
    through a first-order low-pass of ``velocity_filter_s`` [s], the force holds over each period
    (zero-order hold) and reaches the carriage ``delay`` periods after it was computed (a
    hardware-timed output updates at the next sample clock: 1).

    Raises
    ------
    ValueError
        For a ``delay`` other than 0 or 1.
    """
    from scipy.linalg import expm

    if delay not in (0, 1):
        raise ValueError(f"delay = {delay!r} is not valid (valid: 0, 1)")
    kv = m0 * gains.alpha + gains.k / gains.phi
    kp = b0 * gains.alpha + gains.k * gains.alpha / gains.phi
    cont = np.zeros((3, 3))  # [q, v, tau held]: exact ZOH discretisation
    cont[0, 1] = 1.0
    cont[1, 1] = -b0 / m0
    cont[1, 2] = 1.0 / m0
    ad = expm(cont * dt)
    beta = dt / (velocity_filter_s + dt)
    # state [q_k, v_k, tau applied over this period, q_{k-1}, ve_{k-1}]
    a = np.zeros((5, 5))
    # ve_k = (1 - beta) ve_{k-1} + beta (q_k - q_{k-1}) / dt;  tau_k = -kv ve_k - kp q_k
    ve = np.array([beta / dt, 0.0, 0.0, -beta / dt, 1.0 - beta])
    tau = -kv * ve - kp * np.array([1.0, 0, 0, 0, 0])
    applied = np.array([0.0, 0.0, 1.0, 0.0, 0.0]) if delay else tau
    a[0] = ad[0, 0] * np.eye(5)[0] + ad[0, 1] * np.eye(5)[1] + ad[0, 2] * applied
    a[1] = ad[1, 0] * np.eye(5)[0] + ad[1, 1] * np.eye(5)[1] + ad[1, 2] * applied
    a[2] = tau if delay else np.zeros(5)
    a[3] = np.eye(5)[0]
    a[4] = ve
    return float(np.max(np.abs(np.linalg.eigvals(a))))
