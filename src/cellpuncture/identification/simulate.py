"""The full model of chapter 3 driven by a recorded voltage, compiled, for the identification costs.

Convention (the engine's): ``x[k]`` is measured at ``t_k``, before ``u[k]`` is
applied over ``[t_k, t_(k+1))``; the stage starts at rest under ``u[0]``,
reached along the virgin hysteresis curve from 0 V.

The response is linear in ``d``: with ``h = d eta``, ``eta`` obeys the
Bouc-Wen law with ``d = 1`` and ``x = d z`` where ``z`` is the response to
``u - eta``.  The costs therefore simulate ``z`` once per candidate and take
the best ``d`` (and the sensor's zero offset) by linear least squares.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..control.tde import zoh2
from ..plant.piezo_stage import bouc_wen_jump


@nb.njit(cache=True, nogil=True, error_model="numpy")
def unit_response(u, dt, m, c, k, xi1, xi2, xi3, out):
    """``z`` (the response for ``d = 1``) to the voltages ``u``, written into ``out``."""
    p00, p01, p10, p11, g0, g1 = zoh2(m, c, k, dt)
    eta = bouc_wen_jump(0.0, u[0], 1.0, xi1, xi2, xi3)
    z = u[0] - eta
    v = 0.0
    ulast = u[0]
    for i in range(u.size):
        out[i] = z
        eta = bouc_wen_jump(eta, u[i] - ulast, 1.0, xi1, xi2, xi3)
        w = k * (u[i] - eta)
        z, v = p00 * z + p01 * v + g0 * w, p10 * z + p11 * v + g1 * w
        ulast = u[i]


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _fit_d_offset(z, x):
    """Least-squares ``d, b`` in ``x ~ d z + b``; return ``(d, b, rmse)``."""
    n = z.size
    sz = 0.0
    sx = 0.0
    szz = 0.0
    szx = 0.0
    for i in range(n):
        sz += z[i]
        sx += x[i]
        szz += z[i] * z[i]
        szx += z[i] * x[i]
    den = n * szz - sz * sz
    if den <= 0.0:
        return 0.0, sx / n, np.inf
    d = (n * szx - sz * sx) / den
    b = (sx - d * sz) / n
    ss = 0.0
    for i in range(n):
        r = x[i] - d * z[i] - b
        ss += r * r
    return d, b, np.sqrt(ss / n)


@nb.njit(cache=True, nogil=True, error_model="numpy", parallel=True)
def swarm_costs(u, x, dt, m, c, k, xi, out_cost, out_d, out_b):
    """For each row ``xi[j] = (xi1, xi2, xi3)``: the RMSE with the best ``d`` and offset."""
    for j in nb.prange(xi.shape[0]):
        z = np.empty(u.size)
        unit_response(u, dt, m, c, k, xi[j, 0], xi[j, 1], xi[j, 2], z)
        d, b, r = _fit_d_offset(z, x)
        out_cost[j] = r
        out_d[j] = d
        out_b[j] = b


def model_response(u: np.ndarray, dt: float, mass: float, damping: float, stiffness: float,
                   d: float, xi1: float, xi2: float, xi3: float, offset: float = 0.0) -> np.ndarray:
    """The model's displacement [m] for the voltages ``u`` [V] (plus a sensor offset [m])."""
    z = np.empty(u.size)
    unit_response(np.ascontiguousarray(u, dtype=float), dt, mass, damping, stiffness, xi1, xi2, xi3, z)
    return d * z + offset
