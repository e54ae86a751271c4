"""Observer of the needle ringing on the force sensor's flexure once the embryo lets go.

The needle (mass ``m``) hangs on the flexure (stiffness ``k``, damping ``c``)
from the stage at ``x``; the gauges read the flexure force ``F = k q + c q'``
with ``q = x - y`` the flexure's deflection.  Inside the embryo, after the
chorion has torn, nothing but the yolk's drag (micronewtons) acts on the tip::

    m q'' + c q' + k q = m x''

so the needle rings at ``sqrt(k/m)`` (356 Hz with the default sensor), faster
than the sensor's 1280 conversions a second can follow: held, the readings are
a staircase 40 mN off the force at times.  The observer's state is
``(q, q')``.  It is propagated every control step by the exact zero-order-hold
solution (the stage acceleration held over the step) and corrected at each
conversion with a deadbeat gain designed for the conversion period: from any
start, the error of the state vanishes after two conversions (1.6 ms) with
the model exact.

Parameter vector (:func:`needle_observer_params`)::

    p[0:4]   A, the 2x2 transition over one control step (row-major)
    p[4:6]   B, the response to one step of stage acceleration [per m/s^2]
    p[6:8]   K, the correction per newton of innovation
    p[8:10]  k, c of the flexure (the force read: k q + c q')
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..control.tde import zoh2
from ..core.errors import ConfigError

N_PARAMS = 10


def _zoh(m: float, c: float, k: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition of ``(q, q')`` over ``dt`` and its response to a held stage acceleration
    (the force ``m x''`` of ``m q'' + c q' + k q = m x''``), by :func:`~cellpuncture.control.tde.zoh2`."""
    p00, p01, p10, p11, g0, g1 = zoh2(m, c, k, dt)
    return np.array([[p00, p01], [p10, p11]]), m * np.array([g0, g1])


def needle_observer_params(mass_kg: float, damping_ns_per_m: float, stiffness_n_per_m: float, dt_s: float,
                           conversion_s: float) -> np.ndarray:
    """The observer's parameter vector.

    Parameters
    ----------
    mass_kg, damping_ns_per_m, stiffness_n_per_m : float
        The needle's mass [kg] and the flexure's damping [N s/m] and stiffness [N/m].
    dt_s : float
        Control step [s].
    conversion_s : float
        The force sensor's conversion period [s] (the correction's rate).

    Raises
    ------
    ConfigError
        For a non-positive input (a negative damping).
    """
    for name, v in (("mass_kg", mass_kg), ("damping_ns_per_m", damping_ns_per_m),
                    ("stiffness_n_per_m", stiffness_n_per_m), ("dt_s", dt_s), ("conversion_s", conversion_s)):
        zero_ok = name == "damping_ns_per_m"
        if not (v >= 0.0 if zero_ok else v > 0.0) or not np.isfinite(v):
            raise ConfigError(f"{name} = {v!r} is out of range (valid: {'>= 0' if zero_ok else '> 0'})")
    ad, bd = _zoh(mass_kg, damping_ns_per_m, stiffness_n_per_m, dt_s)
    ac, _ = _zoh(mass_kg, damping_ns_per_m, stiffness_n_per_m, conversion_s)
    h = np.array([stiffness_n_per_m, damping_ns_per_m])
    return np.concatenate([ad.ravel(), bd, deadbeat_gain(ac, h), h])


def deadbeat_gain(a: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Gain ``K`` of the correction ``z += K (y - h z)`` before each propagation ``z = A z``
    that puts both eigenvalues of ``A (I - K h)`` at zero.

    Ackermann's formula for the predictor gain ``L = A K = A^2 O^-1 (0, 1)``, with the
    observability matrix ``O = (h; h A)``.
    """
    obs = np.vstack([h, h @ a])
    el = a @ a @ np.linalg.solve(obs, np.array([0.0, 1.0]))
    return np.linalg.solve(a, el)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def needle_observer_step(p, z, accel, reading, fresh):
    """Correct ``z = (q, q')`` (in place) with a ``fresh`` reading [N], then propagate it one step
    under the stage acceleration ``accel`` [m/s^2]; return the mean flexure force predicted over
    that step [N] (the trapezoid of its two ends)."""
    if fresh != 0.0:
        innov = reading - (p[8] * z[0] + p[9] * z[1])
        z[0] += p[6] * innov
        z[1] += p[7] * innov
    f0 = p[8] * z[0] + p[9] * z[1]
    q0 = p[0] * z[0] + p[1] * z[1] + p[4] * accel
    q1 = p[2] * z[0] + p[3] * z[1] + p[5] * accel
    z[0] = q0
    z[1] = q1
    return 0.5 * (f0 + p[8] * q0 + p[9] * q1)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def needle_observer_start(p, z, f_prev, f_now, n_steps):
    """Start ``z`` (in place) from two conversions ``n_steps`` control steps apart, ``f_prev`` then
    ``f_now`` [N]: the state of the free needle that reads both (the stage acceleration between
    them neglected).  With the two too close to tell apart, from ``f_now`` at rest."""
    # A^n by repeated products (n is a handful of steps)
    a00, a01, a10, a11 = 1.0, 0.0, 0.0, 1.0
    for _ in range(n_steps):
        a00, a01, a10, a11 = (a00 * p[0] + a01 * p[2], a00 * p[1] + a01 * p[3],
                              a10 * p[0] + a11 * p[2], a10 * p[1] + a11 * p[3])
    k, c = p[8], p[9]
    # rows: h z_prev = f_prev, h A^n z_prev = f_now
    r0, r1 = k * a00 + c * a10, k * a01 + c * a11
    det = k * r1 - c * r0
    if n_steps < 1 or abs(det) < 1e-9 * k * k:
        z[0] = f_now / k
        z[1] = 0.0
        return
    q = (f_prev * r1 - c * f_now) / det
    qd = (k * f_now - r0 * f_prev) / det
    z[0] = a00 * q + a01 * qd
    z[1] = a10 * q + a11 * qd
