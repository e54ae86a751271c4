"""Open-loop playback: a "controller" that plays a voltage waveform sample by sample.

Identification experiments (swept sine, large sine) run through it, so the
same code drives the simulator's engine and a rig's real-time loop
(:mod:`~cellpuncture.experiments.rig`).
Parameters: the shared model block, then ``n`` and the ``n`` samples [V];
state: the sample index.  The last sample is held after the end.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..core.errors import ConfigError
from ..plant.catalogue import PlantConfig
from .base import N_MODEL, Controller, clamp, model_array


@nb.njit(cache=True, nogil=True, error_model="numpy")
def playback_kernel(p, s, y, tr, xd, vd, ad, dt, sig):
    """The next sample of the waveform, within the amplifier limits."""
    n = int(p[N_MODEL])
    k = int(s[0])
    if k >= n:
        k = n - 1
    s[0] += 1.0
    u = clamp(p[N_MODEL + 1 + k], p[7], p[8])
    sig[0] = u
    return u


def make_playback(model: PlantConfig, waveform_v: np.ndarray) -> Controller:
    """A playback controller for ``waveform_v`` [V] (one sample per control step).

    Raises
    ------
    ConfigError
        For an empty or non-finite waveform, or one beyond the amplifier range.
    """
    w = np.asarray(waveform_v, dtype=float)
    if w.ndim != 1 or w.size == 0 or not np.all(np.isfinite(w)):
        raise ConfigError("waveform must be a non-empty, finite 1-D array of volts")
    lo, hi = model.amplifier.v_min, model.amplifier.v_max
    if w.min() < lo or w.max() > hi:
        raise ConfigError(f"waveform spans {w.min():g}..{w.max():g} V, beyond the amplifier "
                          f"(valid: {lo:g} <= u <= {hi:g} V)")
    params = np.concatenate([model_array(model, velocity_filter_s=0.0), [float(w.size)], w])
    return Controller("playback", playback_kernel, params, 1, ("u_cmd",), ("V",),
                      lambda p, x0, u0, ref0: np.zeros(1))
