"""Inverse Bouc-Wen feedforward with a hysteresis observer, (4.4)-(4.6).

    u_d  = (M xd'' + C xd' + ke xd) / (ke d)
    hh'  = xi1 d u_d' - xi2 |u_d'| hh - xi3 u_d' |hh|
    u_ff = u_d + hh / d

As in the book, the observer is driven by the desired voltage ``u_d``, not by
the voltage actually applied; this is what leaves FF with an error of a few
micrometres even on an exact model.  The observer is updated event-wise (the
same exact jump as the plant's hysteresis).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..plant.catalogue import PlantConfig
from .base import (Controller, clamp, hysteresis_observer, inverse_model_voltage, model_array,
                   virgin_hysteresis)

# state: [hh, u_d_prev]
FF_STATE = 2


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def ff_voltage(p: np.ndarray, s: np.ndarray, i: int, xd: float, vd: float, ad: float) -> float:
    """Feedforward voltage u_ff [V]; uses state slots ``s[i], s[i+1]``."""
    u_d = inverse_model_voltage(p, xd, vd, ad)
    hh = hysteresis_observer(p, s, i, u_d)
    return u_d + hh * p[11]


@nb.njit(cache=True, nogil=True, error_model="numpy")
def ff_kernel(p, s, y, tr, xd, vd, ad, dt, sig):
    """Feedforward only (``ff``); signals: u_ff [V], hh [m]."""
    u = ff_voltage(p, s, 0, xd, vd, ad)
    sig[0] = u
    sig[1] = s[0]
    return clamp(u, p[7], p[8])


def ff_initial(p: np.ndarray, xd0: float, vd0: float, ad0: float) -> tuple[np.ndarray, float]:
    """Observer state at the start and the feedforward voltage it gives [V]."""
    u_d0 = float(inverse_model_voltage(p, xd0, vd0, ad0))
    hh0 = virgin_hysteresis(p, max(u_d0, 0.0))
    return np.array([hh0, u_d0]), u_d0 + hh0 / p[3]


def _init(p, x0, u0, ref0):
    return ff_initial(p, *ref0)[0]


def make_ff(model: PlantConfig, *, velocity_filter_s: float = 0.0) -> Controller:
    """Build the feedforward controller on a nominal model."""
    return Controller("ff", ff_kernel, model_array(model, velocity_filter_s=velocity_filter_s),
                      FF_STATE, ("u_ff", "hh"), ("V", "m"), _init, inline=True)
