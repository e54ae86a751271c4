"""Sliding-mode control with a PI-type reaching law (PISMC), (4.10)-(4.16), and FF + PISMC.

The model (4.1) divided by ``ke d``::

    Mb x'' + Cb x' + x/d = u - h/d + f_d/(ke d),   Mb = M/(ke d), Cb = C/(ke d)

With ``e = xd - x``, ``s = e' + Lambda e``, ``xr' = xd' + Lambda e``::

    tau   = tau_m + Kp s + Ki int(s) + Kr sat(s / phi)
    tau_m = Mb0 xr'' + Cb0 xr' + x / d0

``sat`` replaces the ``sgn`` of the proof (boundary layer ``phi`` [m/s]), as
the book does to remove chattering.  FF + PISMC adds the feedforward's
hysteresis compensation ``hh/d0``; it does not add ``u_d`` as well, because
``tau_m`` already contains the inverse linear dynamics that ``u_d`` provides
(adding both would count the linear model twice).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..plant.catalogue import PlantConfig
from .base import (N_MODEL, Controller, clamp, hysteresis_observer, inverse_model_voltage,
                   model_array)
from .feedforward import FF_STATE, ff_initial
from .gains import PISMCGains

# gains at p[N_MODEL:]: Lambda [1/s], Kp [V s/m], Ki [V/m], Kr [V], phi [m/s], then 1/phi [s/m]
# state: [S, y_prev, v_est]


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def pismc_core(p, s, i, y, xd, vd, ad, dt, bias, sig, j):
    """PISMC plus ``bias`` [V]; state slots ``s[i:i+3]``; signals ``sig[j:j+3]`` = s, tau_m, tau_fb.

    The law is affine in the measurement ``y`` apart from the saturation, so
    it is evaluated as ``u = U0 - Gu y + Kr sat((S0 - Gs y) / phi)``, with
    every term that does not wait for ``y`` computed first: the loop's
    critical path (y -> u -> plant -> y) then holds six operations instead
    of about twenty (measured in ``benchmarks/engine.py``).  Expanded from::

        v  = v_prev + a ((y - y_prev)/dt - v_prev)          (velocity_estimate)
        s  = (vd - v) + Lambda (xd - y)
        tau_m = Mb (ad + Lambda (vd - v)) + Cb (vd + Lambda (xd - y)) + y/d
        u  = bias + tau_m + Kp s + Ki (S + s dt) + Kr sat(s/phi)

    and, where the integral would wind up (``u`` beyond a limit with ``s``
    pushing it further), the same without the new ``s dt`` in the integral.
    """
    lam = p[N_MODEL]
    kp = p[N_MODEL + 1]
    ki = p[N_MODEL + 2]
    kr = p[N_MODEL + 3]
    mb = p[0] * p[10]
    cb = p[1] * p[10]
    inv_d = p[11]
    inv_phi = p[N_MODEL + 5]
    # the velocity estimate as v0 + gv y (see velocity_estimate)
    a = dt / (p[9] + dt)
    gv = a * (1.0 / dt)
    y_prev, v_prev = s[i + 1], s[i + 2]
    v0 = (1.0 - a) * v_prev - gv * y_prev
    s0 = vd - v0 + lam * xd  # sliding variable s = s0 - gs y
    gs = gv + lam
    t0 = mb * (ad + lam * (vd - v0)) + cb * (vd + lam * xd)  # tau_m = t0 - gt y
    gt = mb * lam * gv + cb * lam - inv_d
    kq = kp + ki * dt
    u0 = bias + t0 + ki * s[i] + kq * s0
    gu = gt + kq * gs
    # --- the critical path: y arrives
    sl = s0 - gs * y
    sat = sl * inv_phi
    if sat > 1.0:
        sat = 1.0
    elif sat < -1.0:
        sat = -1.0
    u = u0 - gu * y + kr * sat
    # --- off the critical path: the integral's anti-windup, the state, the signals
    if (u > p[8] and sl > 0.0) or (u < p[7] and sl < 0.0):
        u = u - ki * dt * sl
    else:
        s[i] = s[i] + sl * dt
    s[i + 1] = y
    s[i + 2] = v0 + gv * y
    tau_m = t0 - gt * y
    sig[j] = sl
    sig[j + 1] = tau_m
    sig[j + 2] = u - bias - tau_m
    return clamp(u, p[7], p[8])


@nb.njit(cache=True, nogil=True, error_model="numpy")
def pismc_kernel(p, s, y, tr, xd, vd, ad, dt, sig):
    """PISMC feedback (``pismc``)."""
    return pismc_core(p, s, 0, y, xd, vd, ad, dt, 0.0, sig, 0)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def ff_pismc_kernel(p, s, y, tr, xd, vd, ad, dt, sig):
    """FF + PISMC (``ff-pismc``): PISMC plus the observer's hysteresis compensation hh/d0."""
    comp = hysteresis_observer(p, s, 3, inverse_model_voltage(p, xd, vd, ad)) * p[11]
    sig[3] = comp
    return pismc_core(p, s, 0, y, xd, vd, ad, dt, comp, sig, 0)


def _tau_m0(p, x0, ref0):
    kd_ = p[2] * p[3]
    return (p[0] * ref0[2] + p[1] * ref0[1]) / kd_ + x0 / p[3]


def _pismc_init(p, x0, u0, ref0):
    ki = p[N_MODEL + 2]
    return np.array([(u0 - _tau_m0(p, x0, ref0)) / ki if ki > 0 else 0.0, x0, ref0[1]])


def _ff_pismc_init(p, x0, u0, ref0):
    ffs, u_ff0 = ff_initial(p, *ref0)
    comp0 = u_ff0 - float(inverse_model_voltage(p, *ref0))
    ki = p[N_MODEL + 2]
    s0 = (u0 - comp0 - _tau_m0(p, x0, ref0)) / ki if ki > 0 else 0.0
    return np.concatenate([[s0, x0, ref0[1]], ffs])


def _params(model: PlantConfig, g: PISMCGains) -> np.ndarray:
    return np.concatenate([model_array(model, velocity_filter_s=g.velocity_filter_s),
                           [g.lam, g.kp, g.ki, g.kr, g.phi, 1.0 / g.phi]])


_SIG = ("s", "tau_m", "tau_fb")
_UNITS = ("m/s", "V", "V")


def make_pismc(model: PlantConfig, gains: PISMCGains) -> Controller:
    """Build PISMC feedback on a nominal model."""
    return Controller("pismc", pismc_kernel, _params(model, gains), 3, _SIG, _UNITS, _pismc_init,
                      inline=True)


def make_ff_pismc(model: PlantConfig, gains: PISMCGains) -> Controller:
    """Build FF + PISMC on a nominal model."""
    return Controller("ff-pismc", ff_pismc_kernel, _params(model, gains), 3 + FF_STATE,
                      _SIG + ("u_hyst",), _UNITS + ("V",), _ff_pismc_init, inline=True)
