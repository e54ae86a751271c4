"""PID feedback (4.8) and the composite FF + PID (4.9), with anti-windup.

    e = xd - x,   u_fb = Kp e + Ki int(e) + Kd e'

``e'`` uses the reference velocity and a filtered backward difference of the
measurement.  The integrator stops while the output is saturated and the
error would drive it further (conditional integration).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..plant.catalogue import PlantConfig
from .base import N_MODEL, Controller, clamp, model_array, velocity_estimate
from .feedforward import FF_STATE, ff_initial, ff_voltage
from .gains import PIDGains

# gains at p[N_MODEL:]: Kp [V/m], Ki [V/(m s)], Kd [V s/m]
# state: [I, y_prev, v_est]


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def pid_core(p, s, i, y, xd, vd, dt, bias, sig, j):
    """PID on ``e = xd - y`` plus ``bias`` [V]; state slots ``s[i:i+3]``; signals at ``sig[j:j+3]``."""
    kp = p[N_MODEL]
    ki = p[N_MODEL + 1]
    kd = p[N_MODEL + 2]
    v = velocity_estimate(p, s, i + 1, y, dt)
    e = xd - y
    de = vd - v
    i_new = s[i] + e * dt
    u = bias + kp * e + ki * i_new + kd * de
    if (u > p[8] and e > 0.0) or (u < p[7] and e < 0.0):
        u = bias + kp * e + ki * s[i] + kd * de  # hold the integrator
    else:
        s[i] = i_new
    sig[j] = kp * e
    sig[j + 1] = ki * s[i]
    sig[j + 2] = kd * de
    return clamp(u, p[7], p[8])


@nb.njit(cache=True, nogil=True, error_model="numpy")
def pid_kernel(p, s, y, tr, xd, vd, ad, dt, sig):
    """PID feedback only (``pid``); signals: u_prop, u_int, u_der [V]."""
    return pid_core(p, s, 0, y, xd, vd, dt, 0.0, sig, 0)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def ff_pid_kernel(p, s, y, tr, xd, vd, ad, dt, sig):
    """FF + PID (``ff-pid``); signals: u_prop, u_int, u_der, u_ff [V]."""
    u_ff = ff_voltage(p, s, 3, xd, vd, ad)
    sig[3] = u_ff
    return pid_core(p, s, 0, y, xd, vd, dt, u_ff, sig, 0)


def _pid_init(p, x0, u0, ref0):
    ki = p[N_MODEL + 1]
    return np.array([u0 / ki if ki > 0 else 0.0, x0, ref0[1]])


def _ff_pid_init(p, x0, u0, ref0):
    ffs, u_ff0 = ff_initial(p, *ref0)
    ki = p[N_MODEL + 1]
    return np.concatenate([[(u0 - u_ff0) / ki if ki > 0 else 0.0, x0, ref0[1]], ffs])


def _params(model: PlantConfig, g: PIDGains) -> np.ndarray:
    return np.concatenate([model_array(model, velocity_filter_s=g.velocity_filter_s),
                           [g.kp, g.ki, g.kd]])


def make_pid(model: PlantConfig, gains: PIDGains) -> Controller:
    """Build PID feedback on a nominal model (the model only supplies the output limits)."""
    return Controller("pid", pid_kernel, _params(model, gains), 3,
                      ("u_prop", "u_int", "u_der"), ("V", "V", "V"), _pid_init, inline=True)


def make_ff_pid(model: PlantConfig, gains: PIDGains) -> Controller:
    """Build FF + PID on a nominal model."""
    return Controller("ff-pid", ff_pid_kernel, _params(model, gains), 3 + FF_STATE,
                      ("u_prop", "u_int", "u_der", "u_ff"), ("V", "V", "V", "V"), _ff_pid_init,
                      inline=True)
