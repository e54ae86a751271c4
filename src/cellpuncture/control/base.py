"""The controller shape: parameters and explicit state held in arrays, a compiled step kernel.

Every kernel has the signature::

    kernel(p, s, y, tr, xd, vd, ad, dt, sig) -> u

``p`` float64 parameters, ``s`` float64 state (mutated in place), ``y`` the
measured displacement [m], ``tr`` the simulator's true ``[x, x', x'']`` at this
sample [m, m/s, m/s^2] (NaN on hardware; only a controller built with the
clearly labelled ``exact`` derivative option reads it), ``xd, vd, ad`` the reference and its first two
derivatives [m, m/s, m/s^2], ``dt`` the step [s], ``sig`` an output array the
kernel fills with the internal signals it exposes (logged by the engine).
A kernel never integrates the plant, reads a clock or touches a device.

Parameter layout shared by all chapter-4 kernels (see :func:`model_array`)::

    p[0:7]  nominal model  M0, C0, ke0, d0, xi1, xi2, xi3
    p[7:9]  output limits  v_min, v_max [V]
    p[9]    velocity filter time constant [s] (0: plain backward difference)
    p[10]   1 / (ke0 d0) [V/N] and p[11] = 1 / d0 [V/m]: reciprocals, so that
            no kernel divides by a parameter at every step (the divider, not the arithmetic,
            limits a compiled loop that divides; measured in ``benchmarks/engine.py``)
    p[12:]  the controller's own gains
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numba as nb
import numpy as np

from ..core.errors import ConfigError
from ..plant.catalogue import PlantConfig
from ..plant.piezo_stage import bouc_wen_jump

N_MODEL = 12
"""Number of leading parameter slots holding the nominal model, limits and filter."""


def model_array(model: PlantConfig, *, velocity_filter_s: float) -> np.ndarray:
    """The leading ``N_MODEL`` parameters from a nominal model."""
    st = model.stage
    return np.concatenate([st.as_array(),
                           [model.amplifier.v_min, model.amplifier.v_max, velocity_filter_s,
                            1.0 / (st.stiffness_n_per_m * st.d_m_per_v), 1.0 / st.d_m_per_v]])


@dataclass
class Controller:
    """A registered controller: name, compiled kernel, parameters and state layout.

    Attributes
    ----------
    name : str
        Registry name (``ff``, ``pid``, ...).
    kernel : Callable
        The compiled step (``numba`` dispatcher) with the signature in the module docstring.
    params : ndarray
        Parameter vector handed to the kernel.
    state_size : int
        Length of the state vector.
    signal_names : tuple of str
        Names of the internal signals written into ``sig``, in order.
    signal_units : tuple of str
        Their units.
    init : Callable
        ``init(params, x0, u0, ref0) -> state``: the state for a bumpless start with
        the stage at rest at ``x0`` [m] under a held voltage ``u0`` [V] and the
        reference sample ``ref0 = (xd, vd, ad)``.
    inline : bool
        Whether the simulation engine compiles the kernel into its loop instead of
        calling it: worth it for the chapter-4 laws, whose whole step (10-20 ns) is
        comparable to the call, and not for the TDE laws (0.1-1.3 us a step, and
        3-4 s of compiling each when inlined).
    """

    name: str
    kernel: Callable
    params: np.ndarray
    state_size: int
    signal_names: tuple[str, ...]
    signal_units: tuple[str, ...]
    init: Callable
    inline: bool = False

    def initial_state(self, x0: float = 0.0, u0: float = 0.0,
                      ref0: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        """State for a bumpless start (see ``init``)."""
        s = np.asarray(self.init(self.params, x0, u0, ref0), dtype=np.float64)
        assert s.shape == (self.state_size,)
        return s

    def step(self, state: np.ndarray, y: float, ref: tuple[float, float, float], dt: float,
             signals: np.ndarray | None = None, truth: np.ndarray | None = None) -> float:
        """One control update from Python (for tests and the hardware loop).

        Parameters
        ----------
        state : ndarray
            Controller state, mutated in place.
        y : float
            Measured displacement [m].
        ref : tuple of float
            ``(xd, vd, ad)`` [m, m/s, m/s^2].
        dt : float
            Step [s].
        signals : ndarray, optional
            Receives the internal signals.
        truth : ndarray, optional
            True ``[x, x', x'']`` (simulation only); NaN when not given.

        Returns
        -------
        float
            Voltage command [V], within the nominal model's amplifier limits.
        """
        # the compiled kernel has no bounds checks: arrays of the wrong size or type would be read
        # and written past their ends, so they are refused here
        if type(state) is not np.ndarray or state.dtype is not _F64 or state.size != self.state_size:
            raise ConfigError(f"{self.name}: the state must be a float64 array of {self.state_size} values "
                              f"(from initial_state), not {_describe(state)}")
        if signals is None:
            signals = np.zeros(max(len(self.signal_names), 1))
        elif type(signals) is not np.ndarray or signals.dtype is not _F64 or signals.size < len(self.signal_names):
            raise ConfigError(f"{self.name}: signals must be a float64 array of at least "
                              f"{len(self.signal_names)} values, not {_describe(signals)}")
        if truth is None:
            truth = _NO_TRUTH
        elif type(truth) is not np.ndarray or truth.dtype is not _F64 or truth.size < 3:
            raise ConfigError(f"{self.name}: truth must be a float64 array of 3 values, not {_describe(truth)}")
        return self.kernel(self.params, state, y, truth, ref[0], ref[1], ref[2], dt, signals)


_NO_TRUTH = np.full(3, np.nan)
"""What a controller sees as the true state outside the simulator."""

_F64 = np.dtype(np.float64)
"""The one float64 dtype NumPy hands out (native byte order), compared by identity: fast, and it
refuses a byte-swapped array too."""


def _describe(a: object) -> str:
    """``float32 array of shape (3,)`` or the type's name, for an error."""
    return f"{a.dtype} array of shape {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__


# --- shared compiled pieces -------------------------------------------------------------

@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def clamp(u: float, lo: float, hi: float) -> float:
    """Clamp ``u`` to ``[lo, hi]``."""
    if u < lo:
        return lo
    if u > hi:
        return hi
    return u


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def velocity_estimate(p: np.ndarray, s: np.ndarray, i: int, y: float, dt: float) -> float:
    """Filtered backward difference of the measurement; state ``s[i] = y_prev, s[i+1] = v``.

    The first-order filter has time constant ``p[9]`` [s] (0 disables it).
    """
    # 1/dt does not change from step to step: a compiled loop computes it once
    inv_dt = 1.0 / dt
    a = dt / (p[9] + dt)
    v_raw = (y - s[i]) * inv_dt
    v = s[i + 1] + a * (v_raw - s[i + 1])
    s[i] = y
    s[i + 1] = v
    return v


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def inverse_model_voltage(p: np.ndarray, xd: float, vd: float, ad: float) -> float:
    """u_d = (M0 xd'' + C0 xd' + ke0 xd) / (ke0 d0) of (4.4) [V]."""
    return (p[0] * ad + p[1] * vd + p[2] * xd) * p[10]


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def hysteresis_observer(p: np.ndarray, s: np.ndarray, i: int, u_d: float) -> float:
    """Observer hh of (4.5), driven by the desired voltage u_d; state ``s[i] = hh, s[i+1] = u_d prev``.

    Returns the updated estimate hh [m].
    """
    hh = bouc_wen_jump(s[i], u_d - s[i + 1], p[3], p[4], p[5], p[6])
    s[i] = hh
    s[i + 1] = u_d
    return hh


def virgin_hysteresis(p: np.ndarray, u0: float) -> float:
    """Model hysteresis after a slow ramp from 0 V to ``u0`` (consistent observer start) [m]."""
    return float(bouc_wen_jump(0.0, u0, p[3], p[4], p[5], p[6]))
