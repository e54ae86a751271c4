"""Force tracking (ch. 7): TDE-PID (7.9)-(7.12) and the PID baseline (7.24).

The model with the contact force ``fe`` (7.1)::

    m x'' + b x' + k x = zeta u - hbar + tau_d - fe,     zeta = k d

TDE-PID, with ``df = fd - fe``::

    ehat  = u(t-L) - (m x'' + b x' + k x + fe)(t-L) / zeta          (7.9)
    u_aux = (m a_f + b x' + k x + fe) / zeta                        (7.11, our reading)
    u     = ehat + u_aux                                            (7.12)
    a_f   = (Kd df' + Kp df + Ki int(df)) / K_env

**Why not (7.11) as reconstructed** (``u_aux = (m x'' + b x' + k x + fd + Ki
int(df) + Kd df')/zeta``): with ``L`` one sample the model terms cancel and the
law becomes ``u_k = u_(k-1) + (df + Ki int(df) + Kd df')/zeta``, which treats
the force as an algebraic function of the voltage.  The strain-gauge force
is a state (the flexure's deflection), two integrations away from the
voltage.  Measured on the simulated rig, that law oscillates and loses
tracking for every Ki, Kd tried (11-16 mN RMSE on a 5-100 mN ramp, false
rupture detections).  Our reading keeps (7.9) and (7.12) and puts the force
error dynamics where the force is actually commanded, at the acceleration:
the environment in front of the stage (flexure in series with the chorion)
of stiffness ``K_env`` turns an acceleration into ``fe'' ~ K_env x''``, so
``df'' + Kd df' + Kp df + Ki int(df) = TDE error`` (characteristic
``s^3 + Kd s^2 + Kp s + Ki``, a third-order version of (7.13)).  ``Kd, Kp, Ki`` put a triple pole at
``FORCE_BANDWIDTH_HZ``.  The book's Ki = 1200, Kd = 2500 have no printed
units and are not used.

PID on ``df`` [V/N], from the bias it starts at (bumpless)::

    u = u0 + Kp df + Ki int(df) + Kd df'

Both use the measured flexure force ``fe`` (argument), a filtered difference
of it for ``df'``, and the TDE state layout of :mod:`~cellpuncture.control.tde`
(the measured force is also the known external force of the state estimator).

Kernel signature (force controllers)::

    kernel(p, s, y, fe, tr, fd, fd_dot, dt, sig) -> u
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..core.errors import ConfigError
from ..plant.catalogue import PlantConfig
from ..plant.sensors import ForceSensorParams
from .base import Controller, clamp
from .tde import (P_OWN, S_FEXT, S_OWN, TDEOptions, record_output, tde_initial_state, tde_params, tde_push,
                  tde_state, u_paired)

FORCE_BANDWIDTH_HZ = 25.0
"""Triple pole of TDE-PID's force-error dynamics [Hz]: 40 Hz tracks a ramp best (0.4 mN) but rings
on soft chorions (2 false rupture detections in 100 mixed embryos); 25 Hz has none in 300."""

PID_FORCE_BANDWIDTH_HZ = 20.0
"""Crossover of the PID baseline [Hz] (its measured best of the same four; 40 Hz rings)."""

P_KENV = P_OWN + 8
"""Slot of the nominal stiffness in front of the stage (flexure and contact in series) [N/m]."""

FORCE_SIGNALS = ("df", "ehat", "u_aux", "int_df", "dfe", "x_hat", "a_hat")
FORCE_UNITS = ("N", "V", "V", "N s", "N/s", "m", "m/s^2")


@dataclass(frozen=True)
class ForceGains:
    """Gains of the force loops.

    Attributes
    ----------
    ki, kp, kd : float
        TDE-PID force-error dynamics ``s^3 + Kd s^2 + Kp s + Ki`` [1/s^3, 1/s^2, 1/s].
    env_stiffness_n_per_m : float
        Nominal stiffness in front of the stage (flexure in series with the chorion) [N/m].
    pid_kp, pid_ki, pid_kd : float
        PID gains [V/N, V/(N s), V s/N].
    derivative_filter_s : float
        Time constant of the force-derivative filter [s].
    lipschitz : float
        RED Lipschitz constant of the state estimate [m/s^3].
    """

    ki: float
    kp: float
    kd: float
    env_stiffness_n_per_m: float
    pid_kp: float
    pid_ki: float
    pid_kd: float
    derivative_filter_s: float = 2e-3
    lipschitz: float = 1.0


FLEXURE_STIFFNESS_N_PER_M = ForceSensorParams.stiffness_n_per_m
"""The rated force sensor's flexure [N/m] (1e4 N/m): the force laws' nominal model's unless a
sensor of its own is given (:func:`force_gains_for_bandwidth`)."""


def force_gains_for_bandwidth(model: PlantConfig, bandwidth_hz: float = FORCE_BANDWIDTH_HZ,
                              contact_stiffness_n_per_m: float = 2.5e3,
                              pid_bandwidth_hz: float = PID_FORCE_BANDWIDTH_HZ,
                              flexure_stiffness_n_per_m: float = FLEXURE_STIFFNESS_N_PER_M) -> ForceGains:
    """Gains at ``bandwidth_hz``: TDE-PID's error dynamics critically damped there; PID's loop at it.

    For PID the static loop gain from volts to force through the series of
    mechanism (ke), flexure and contact is ``ke d k_s / (ke + k_s)`` (the
    contact's compliance in series too); the integral gain sets the crossover.
    ``flexure_stiffness_n_per_m`` is the force sensor's flexure [N/m] (default: the rated sensor's).
    """
    w = 2 * math.pi * bandwidth_hz
    wp = 2 * math.pi * pid_bandwidth_hz
    st = model.stage
    ks = flexure_stiffness_n_per_m
    k_series = 1.0 / (1.0 / st.stiffness_n_per_m + 1.0 / ks + 1.0 / contact_stiffness_n_per_m)
    gain = st.d_m_per_v * k_series  # N per V
    return ForceGains(ki=w ** 3, kp=3 * w ** 2, kd=3 * w,
                      env_stiffness_n_per_m=env_stiffness(contact_stiffness_n_per_m, flexure_stiffness_n_per_m),
                      pid_kp=0.2 / gain, pid_ki=wp / gain, pid_kd=0.0)


def env_stiffness(contact_stiffness_n_per_m: float = 2.5e3,
                  flexure_stiffness_n_per_m: float = FLEXURE_STIFFNESS_N_PER_M) -> float:
    """The laws' nominal stiffness between the stage and the chorion [N/m]: the sensor's flexure in
    series with the contact (2000 N/m at the default 2.5 N/mm and the rated 10 N/mm flexure).

    >>> round(env_stiffness()), round(env_stiffness(flexure_stiffness_n_per_m=5e3))
    (2000, 1667)
    """
    return 1.0 / (1.0 / flexure_stiffness_n_per_m + 1.0 / contact_stiffness_n_per_m)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _force_derivative(p, s, fe, dt, i, tau):
    """Filtered backward difference of the measured force; state ``s[i] = fe_prev, s[i+1] = dfe``."""
    a = dt / (tau + dt)
    raw = (fe - s[i]) / dt
    d = s[i + 1] + a * (raw - s[i + 1])
    s[i] = fe
    s[i + 1] = d
    return d


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _force_common(p, s, y, fe, tr, fd, fd_dot, dt):
    """What both force laws compute first: the state estimate, the force error, its rate, the new integral."""
    s[S_FEXT] = fe
    xh, vh, ah = tde_state(p, s, y, tr, dt)
    q = S_OWN
    dfe = _force_derivative(p, s, fe, dt, q + 1, p[P_OWN + 2])
    df = fd - fe
    i_new = s[q] + df * dt if s[q + 3] == 1.0 else s[q]
    return xh, vh, ah, dfe, df, fd_dot - dfe, i_new


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _force_finish(p, s, sig, u, df, i_new, ehat, u_aux, dfe, xh, ah):
    """Anti-windup (keep the integral unless saturated the same way), clamp, record, signals; return u."""
    q = S_OWN
    if not ((u > p[8] and df > 0.0) or (u < p[7] and df < 0.0)):
        s[q] = i_new
    u = clamp(u, p[7], p[8])
    record_output(s, u)
    sig[0] = df
    sig[1] = ehat
    sig[2] = u_aux
    sig[3] = s[q]
    sig[4] = dfe
    sig[5] = xh
    sig[6] = ah
    return u


@nb.njit(cache=True, nogil=True, error_model="numpy")
def tde_pid_force_kernel(p, s, y, fe, tr, fd, fd_dot, dt, sig):
    """TDE-PID force tracking (7.12); own state: int(df), fe_prev, dfe, integrate flag, bias."""
    xh, vh, ah, dfe, df, ddf, i_new = _force_common(p, s, y, fe, tr, fd, fd_dot, dt)
    m, b, k = p[0], p[1], p[2]
    zeta = p[2] * p[3]
    ki, kp, kd, kenv = p[P_OWN], p[P_OWN + 6], p[P_OWN + 7], p[P_KENV]
    up = u_paired(p, s)
    ehat = tde_push(p, s, up - (m * ah + b * vh + k * xh + fe) / zeta)
    a_f = (kd * ddf + kp * df + ki * i_new) / kenv if s[S_OWN + 3] == 1.0 else 0.0  # paused: brake
    u_aux = (m * a_f + b * vh + k * xh + fe) / zeta
    return _force_finish(p, s, sig, ehat + u_aux, df, i_new, ehat, u_aux, dfe, xh, ah)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def pid_force_kernel(p, s, y, fe, tr, fd, fd_dot, dt, sig):
    """PID on the force error (7.24) from the bias ``s[q+4]``; own state as TDE-PID's plus the bias."""
    xh, vh, ah, dfe, df, ddf, i_new = _force_common(p, s, y, fe, tr, fd, fd_dot, dt)  # xh, ah: signals only
    u = s[S_OWN + 4] + p[P_OWN + 3] * df + p[P_OWN + 4] * i_new + p[P_OWN + 5] * ddf
    return _force_finish(p, s, sig, u, df, i_new, 0.0, u, dfe, xh, ah)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def force_between_conversions(f_anchor, y_anchor, fe, y, fresh, k_env, gain):
    """The force between a slow sensor's conversions, predicted from a fast displacement.

    ``f_hat = f_anchor + k_env (y - y_anchor)``; when a conversion ``fe`` arrives (``fresh``)
    the anchor moves to ``y`` and to the prediction corrected by ``gain (fe - prediction)``
    (``gain`` 1: the reading itself).  Returns ``(f_hat, f_anchor, y_anchor)`` [N, N, m].
    With the true stiffness the prediction is exact for any gain; with a wrong one, at a
    steady rate, the error settles at ``(1 - gain) / gain`` times one conversion's
    prediction error ``|dk| dy`` just after a conversion and ``1 / gain`` times it just before.
    """
    pred = f_anchor + k_env * (y - y_anchor)
    if fresh != 0.0:
        f_anchor = pred + gain * (fe - pred)
        y_anchor = y
        pred = f_anchor
    return pred, f_anchor, y_anchor


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def force_engage(s, u_now, fe_now, integrate):
    """Start (``integrate`` True) or pause a force loop bumplessly at the applied voltage and force."""
    q = S_OWN
    if integrate and s[q + 3] != 1.0:
        s[q] = 0.0
        s[q + 4] = u_now
        s[q + 1] = fe_now
        s[q + 2] = 0.0
    s[q + 3] = 1.0 if integrate else 0.0


FORCE_CONTROLLERS = {
    "tde-pid-force": ("TDE-PID force tracking (7.12)", tde_pid_force_kernel),
    "pid-force": ("PID on the force error (7.24)", pid_force_kernel),
}


def make_force_controller(name: str, model: PlantConfig, gains: ForceGains | None = None, *,
                          measurement_delay: int = 0) -> Controller:
    """Build a registered force controller on a nominal model.

    Raises
    ------
    ConfigError
        For an unregistered name.
    """
    if name not in FORCE_CONTROLLERS:
        raise ConfigError(f"force controller {name!r} is not registered (valid: {', '.join(FORCE_CONTROLLERS)})")
    g = gains or force_gains_for_bandwidth(model)
    opts = TDEOptions("red", g.lipschitz, 2, 0, measurement_delay)
    params = np.concatenate([tde_params(model, opts, 0.0),
                             [g.ki, g.kd, g.derivative_filter_s, g.pid_kp, g.pid_ki, g.pid_kd, g.kp, g.kd,
                              g.env_stiffness_n_per_m]])

    def init(p, x0, u0, ref0):
        s = tde_initial_state(p, np.array([0.0, 0.0, 0.0, 0.0, u0]), x0, u0)
        # the model-free-like TDE of (7.9) at rest with no contact: u0 - (k x0)/zeta
        s[20:28] = u0 - p[2] * x0 / (p[2] * p[3])
        return s

    return Controller(name, FORCE_CONTROLLERS[name][1], params, S_OWN + 5, FORCE_SIGNALS, FORCE_UNITS, init)
