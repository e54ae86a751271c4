"""Point-to-point moves of one XYZ-stage axis (9.1) under the sliding law (9.8), compiled.

The carriage ``M q'' + B q' + G = tau - friction`` is integrated here, in the
simulator, with the law of :func:`~cellpuncture.control.stage.stage_law` computing
``tau`` from the encoder's reading each step; the law never integrates the plant.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..control.stage import StageGains, quintic, stage_law
from ..core.errors import ConfigError
from ..plant.xyz_stage import XYZStageParams

ENCODER_RESOLUTION_M = 5e-9
"""The encoder's step [m] (ours)."""
FRICTION_N = 0.05
"""Coulomb friction of the carriage [N] (ours)."""
ROW_MOVE_S = 0.25
"""The quintic of a move between two embryos of a row [s] (ch. 9; ours)."""


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _move(dist, T, dt, m, b, g, m0, b0, g0, alpha, k, phi, fmax, tol, n, res=0.0, fric=0.0):
    q = 0.0
    qv = 0.0
    settled = -1.0
    inside = 0.0
    for i in range(n):
        t = i * dt
        qd, vd, ad = quintic(dist, T, t)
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


def _check_move(distance_m: float, move_time_s: float | None, tol_m: float, dt: float, axis: int) -> None:
    """Refuse a move the compiled loop cannot run as asked (one line naming the field)."""
    if not abs(distance_m) <= 1.0:
        raise ConfigError(f"distance_m = {distance_m!r} m is out of range (valid: |distance| <= 1 m)")
    if move_time_s is not None and not 0.0 < move_time_s <= 60.0:
        raise ConfigError(f"move_time_s = {move_time_s!r} s is out of range (valid: 0 < value <= 60 s)")
    if not 0.0 < tol_m <= 1e-3:
        raise ConfigError(f"tol_m = {tol_m!r} m is out of range (valid: 0 < value <= 1e-3 m)")
    if not 1e-6 <= dt <= 1e-2:
        raise ConfigError(f"dt = {dt!r} s is out of range (valid: 1e-6 <= dt <= 0.01 s)")
    if axis not in (0, 1, 2) or isinstance(axis, bool):
        raise ConfigError(f"axis = {axis!r} is not valid (valid: 0, 1, 2 for x, y, z)")


def _settle(distance_m: float, T: float, tol_m: float, dt: float, axis: int, params: XYZStageParams,
            gains: StageGains, *, model_mass: float = 1.0, model_damping: float = 1.0, encoder_m: float = 0.0,
            friction_n: float = 0.0) -> tuple[float, float]:
    """One checked quintic move of ``T`` [s] on ``axis``: ``(settling time [s] or inf, final error [m])``;
    the controller's model is the stage's mass and damping scaled by ``model_mass``, ``model_damping``."""
    m, b = params.mass_kg[axis], params.damping_ns_per_m[axis]
    g = params.gravity()[axis]
    settled, q = _move(distance_m, T, dt, m, b, g, model_mass * m, model_damping * b, g, gains.alpha, gains.k,
                       gains.phi, params.force_limit_n, tol_m, int(max(5.0, 2.0 * T) / dt), encoder_m, friction_n)
    return (float(settled) if settled >= 0 else float("inf")), float(q - distance_m)


def move_axis(distance_m: float, *, params: XYZStageParams = XYZStageParams(), gains: StageGains = StageGains(),
              move_time_s: float | None = None, tol_m: float = 0.02e-6, dt: float = 1e-4,
              axis: int = 1) -> tuple[float, float]:
    """A quintic move of ``distance_m`` on one axis: ``(settling time [s], final error [m])``.

    The move time defaults to ``0.1 s + 2 sqrt(|d| / 1 m/s^2)`` (a 1 m/s^2
    profile); settled means within ``tol_m`` for 20 ms.  The time is ``inf``
    when it does not settle within 5 s (or twice the move, if longer).

    Raises
    ------
    ConfigError
        For a distance, move time, tolerance, step or axis out of range.
    """
    _check_move(distance_m, move_time_s, tol_m, dt, axis)
    T = move_time_s if move_time_s is not None else 0.1 + 2.0 * float(np.sqrt(abs(distance_m)))
    # the controller's model is 10 % light and 20 % over-damped; the carriage has 0.05 N of
    # Coulomb friction; the encoder resolves 5 nm
    return _settle(distance_m, T, tol_m, dt, axis, params, gains, model_mass=0.9, model_damping=1.2,
                   encoder_m=ENCODER_RESOLUTION_M, friction_n=FRICTION_N)


def simulate_move(distance_m: float, *, params: XYZStageParams = XYZStageParams(), gains: StageGains = StageGains(),
                  move_time_s: float = ROW_MOVE_S, tol_m: float = 1e-6, dt: float = 1e-4, axis: int = 1) -> float:
    """Time for a quintic move of ``distance_m`` along ``axis`` to settle within ``tol_m`` for 20 ms [s].

    The controller's nominal model is the stage's own here (``M0 = M``, ...).
    Returns ``inf`` if it does not settle within 5 s (or twice the move, if longer).

    Raises
    ------
    ConfigError
        For a distance, move time, tolerance, step or axis out of range.
    """
    _check_move(distance_m, move_time_s, tol_m, dt, axis)
    return _settle(distance_m, move_time_s, tol_m, dt, axis, params, gains)[0]
