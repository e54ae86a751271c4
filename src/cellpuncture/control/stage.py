"""Robust sliding control of the XYZ stage (9.3)-(9.8): the law of one axis (the moves it makes
are simulated in :mod:`cellpuncture.sim.xyz`).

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
