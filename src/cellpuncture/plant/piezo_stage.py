"""The piezo-actuated mechanism of ch. 3: second-order linear part plus Bouc-Wen hysteresis.

Model (EQUATIONS.md, ch. 3)::

    M x'' + C x' + ke x = ke (d u - h) + f_d                 (3.1)
    h' = xi1 d u' - xi2 |u'| h - xi3 u' |h|                  (3.2)

``x`` output displacement [m], ``u`` piezo voltage [V], ``h`` hysteresis [m],
``f_d`` lumped disturbance force [N].

Discretisation used by the engine: the voltage is held over a step (the DAC
is a zero-order hold), so ``u'`` is a train of impulses at the sample
instants.  The Bouc-Wen state is therefore updated *event-wise*: at each
voltage jump ``du`` we integrate ``dh/du`` exactly (it is linear in ``h`` on
each sign segment), and the linear part is then advanced over the step with
its exact zero-order-hold matrices.  This is exact for a held input and
unconditionally stable for both catalogue entries (the printed one has a pole
near -7e4 rad/s, the lightly damped one resonates near 105 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numba as nb
import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class PiezoStageParams:
    """Identified parameters of the mechanism.

    Attributes
    ----------
    mass_kg : float
        Moving mass M [kg].
    damping_ns_per_m : float
        Viscous damping C [N s/m].
    stiffness_n_per_m : float
        Stiffness ke [N/m].
    d_m_per_v : float
        Piezo gain d [m/V].
    xi1 : float
        Bouc-Wen shape parameter [1].
    xi2 : float
        Bouc-Wen parameter [1/V].
    xi3 : float
        Bouc-Wen parameter [1/V].
    """

    mass_kg: float
    damping_ns_per_m: float
    stiffness_n_per_m: float
    d_m_per_v: float
    xi1: float
    xi2: float
    xi3: float

    def __post_init__(self) -> None:
        """Refuse a field that is not a finite number in the plant file's range (``[plant]``, the
        same ranges and messages: ``mass_kg = -1.0 is out of range (valid: 0 < value <= 100 kg)``)."""
        from ..core.config import SCHEMA, check_key

        for name, key in SCHEMA["plant"].items():
            check_key(key, name, getattr(self, name))

    def as_array(self) -> np.ndarray:
        """Parameters as ``[M, C, ke, d, xi1, xi2, xi3]`` (SI), for compiled kernels."""
        return np.array(
            [self.mass_kg, self.damping_ns_per_m, self.stiffness_n_per_m,
             self.d_m_per_v, self.xi1, self.xi2, self.xi3], dtype=np.float64)

    def to_dict(self) -> dict:
        """Plain dictionary of the fields (SI)."""
        return asdict(self)

    @property
    def natural_frequency_hz(self) -> float:
        """Undamped natural frequency sqrt(ke/M)/(2 pi) [Hz]."""
        return float(np.sqrt(self.stiffness_n_per_m / self.mass_kg) / (2 * np.pi))

    @property
    def damping_ratio(self) -> float:
        """Damping ratio C / (2 sqrt(ke M)) [1]."""
        return float(self.damping_ns_per_m / (2 * np.sqrt(self.stiffness_n_per_m * self.mass_kg)))

    @property
    def hysteresis_bound_m(self) -> float:
        """Asymptotic |h| under a monotone voltage, xi1 d / (xi2 + xi3) [m]."""
        return self.xi1 * self.d_m_per_v / (self.xi2 + self.xi3)


def zoh_matrices(params: PiezoStageParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of the linear part.

    Parameters
    ----------
    params : PiezoStageParams
        Mechanism parameters.
    dt : float
        Step [s].

    Returns
    -------
    phi : ndarray, shape (2, 2)
        State transition of ``[x, x']`` over one step.
    gamma : ndarray, shape (2,)
        Response of ``[x, x']`` to a unit force [N] held over one step.
    """
    m, c, k = params.mass_kg, params.damping_ns_per_m, params.stiffness_n_per_m
    a = np.zeros((3, 3))
    a[0, 1] = 1.0
    a[1, 0] = -k / m
    a[1, 1] = -c / m
    a[1, 2] = 1.0 / m
    e = expm(a * dt)
    return np.ascontiguousarray(e[:2, :2]), np.ascontiguousarray(e[:2, 2])


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def bouc_wen_jump(h: float, du: float, d: float, xi1: float, xi2: float, xi3: float) -> float:
    """Exact Bouc-Wen update for a voltage jump ``du`` [V] (event-wise integration of dh/du).

    On each segment of constant sign of ``du`` and ``h``,
    ``dh/dr = a - k h`` with ``r = |u - u0|``, ``a = sign(du) xi1 d`` and
    ``k = xi2 + sign(du) xi3 sign(h)``, which has a closed-form solution; a
    zero crossing of ``h`` splits the jump in two segments.

    Returns
    -------
    float
        Hysteresis after the jump [m].
    """
    if du == 0.0:
        return h
    sig = 1.0 if du > 0.0 else -1.0
    r = abs(du)
    a = sig * xi1 * d
    # Fast path (every sample of a closed loop): one segment with |k r| <= 1e-3.
    # hn = h + (a - k h) r (1 - e^-z)/z with z = k r; the series to z^3 leaves a
    # relative error below z^4/120 ~ 1e-14, and needs neither exp nor a division.
    sh = sig if h == 0.0 else (1.0 if h > 0.0 else -1.0)
    k = xi2 + sig * xi3 * sh
    z = k * r
    if abs(z) <= 1e-3:
        # (1 - e^-z)/z to z^3 in Estrin's form: two short chains instead of one long one
        hn = h + (a - k * h) * r * ((1.0 - 0.5 * z) + (z * z) * (1.0 / 6.0 - z * (1.0 / 24.0)))
        if h == 0.0 or hn * h >= 0.0:
            return hn
    for _ in range(3):
        if r <= 0.0:
            break
        sh = sig if h == 0.0 else (1.0 if h > 0.0 else -1.0)
        k = xi2 + sig * xi3 * sh
        if abs(k) < 1e-15:
            hn = h + a * r
            r = 0.0
        else:
            hinf = a / k
            hn = hinf + (h - hinf) * np.exp(-k * r)
            r_used = r
            if h != 0.0 and hn * h < 0.0:
                # h crosses zero inside the jump: stop there, continue with the other sign
                r0 = -np.log(hinf / (hinf - h)) / k
                if r0 < 0.0:
                    r0 = 0.0
                if r0 > r:
                    r0 = r
                hn = 0.0
                r_used = r0
            r -= r_used
        h = hn
    return h


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def plant_step(x: float, v: float, h: float, u_last: float, u: float, f_d: float,
               p00: float, p01: float, p10: float, p11: float, g0: float, g1: float,
               ke: float, d: float, xi1: float, xi2: float, xi3: float) -> tuple[float, float, float]:
    """Advance the plant one held step.

    Scalars rather than arrays so that the compiled loop keeps the state in
    registers (array loads and stores cost the engine about 2x).

    Parameters
    ----------
    x, v, h : float
        Displacement [m], velocity [m/s] and hysteresis [m] at the start of the step.
    u_last : float
        Voltage held over the previous step [V] (the hysteresis jumps by ``u - u_last``).
    u : float
        Voltage applied to the piezo over this step [V].
    f_d : float
        Lumped disturbance force held over this step [N].
    p00, p01, p10, p11, g0, g1 : float
        Entries of ``phi`` and ``gamma`` from :func:`zoh_matrices`.
    ke, d, xi1, xi2, xi3 : float
        Stiffness [N/m], piezo gain [m/V] and Bouc-Wen parameters.

    Returns
    -------
    x, v, h : float
        State at the end of the step.
    """
    # x' = phi x + gamma (ke (d u - h') + f_d), arranged so that the new hysteresis h', the last
    # value to arrive, enters with one product and one difference (the loop's critical path)
    drive = ke * d * u + f_d
    hn = bouc_wen_jump(h, u - u_last, d, xi1, xi2, xi3)
    return (p00 * x + p01 * v + g0 * drive) - (g0 * ke) * hn, (p10 * x + p11 * v + g1 * drive) - (g1 * ke) * hn, hn


def step_args(params: PiezoStageParams, dt: float) -> tuple[float, ...]:
    """The trailing arguments of :func:`plant_step` for a plant and a step, as floats."""
    phi, gamma = zoh_matrices(params, dt)
    return (float(phi[0, 0]), float(phi[0, 1]), float(phi[1, 0]), float(phi[1, 1]),
            float(gamma[0]), float(gamma[1]), params.stiffness_n_per_m, params.d_m_per_v,
            params.xi1, params.xi2, params.xi3)


def derivatives(state: np.ndarray, u: float, u_dot: float, f_d: float,
                params: PiezoStageParams) -> np.ndarray:
    """Continuous-time right-hand side of (3.1)-(3.2), for reference integrations.

    Parameters
    ----------
    state : ndarray, shape (3,)
        ``[x (m), x' (m/s), h (m)]``.
    u, u_dot : float
        Voltage [V] and its rate [V/s].
    f_d : float
        Disturbance force [N].
    params : PiezoStageParams
        Mechanism parameters.

    Returns
    -------
    ndarray, shape (3,)
        ``[x', x'', h']``.
    """
    x, v, h = state
    m, c, k, d = params.mass_kg, params.damping_ns_per_m, params.stiffness_n_per_m, params.d_m_per_v
    acc = (k * (d * u - h) + f_d - c * v - k * x) / m
    h_dot = params.xi1 * d * u_dot - params.xi2 * abs(u_dot) * h - params.xi3 * u_dot * abs(h)
    return np.array([v, acc, h_dot])


def rest_state(params: PiezoStageParams, x0: float) -> tuple[float, float]:
    """Voltage and hysteresis of the stage brought to rest at ``x0`` by a slow ramp from 0 V.

    The ramp follows the virgin Bouc-Wen curve ``h(u) = bouc_wen_jump(0, u)``,
    so ``x0 = d u0 - h(u0)``; ``u0`` is found by bisection (the curve is monotone
    because ``dh/du < d``).

    Parameters
    ----------
    params : PiezoStageParams
        Mechanism parameters.
    x0 : float
        Rest displacement [m], ``>= 0``.

    Returns
    -------
    u0, h0 : float
        Held voltage [V] and hysteresis state [m].
    """
    if x0 <= 0.0:
        return 0.0, 0.0
    d = params.d_m_per_v

    def f(u: float) -> float:
        return d * u - bouc_wen_jump(0.0, u, d, params.xi1, params.xi2, params.xi3) - x0

    lo, hi = 0.0, x0 / d
    while f(hi) < 0.0:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if f(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    u0 = 0.5 * (lo + hi)
    return u0, bouc_wen_jump(0.0, u0, d, params.xi1, params.xi2, params.xi3)
