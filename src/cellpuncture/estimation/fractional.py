"""Grünwald–Letnikov fractional derivatives and integrals of any order, offline and online.

For order ``q`` (``q > 0`` a derivative, ``q < 0`` an integral of order ``-q``)
and step ``h``::

    D^q f(t_k) ~ h^(-q) sum_(j=0..k) w_j f(t_(k-j)),   w_0 = 1,  w_j = w_(j-1) (1 - (q + 1)/j)

(the Riemann–Liouville operator from ``t_0 = 0`` for functions that start at 0;
first-order accurate in ``h``).  Order 0 is the identity, order 1 the backward
difference, order -1 the rectangle-rule running integral.  The online
operator keeps a short memory of the last ``memory`` samples in a ring buffer
(the "short-memory principle"): its weights are truncated there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba as nb
import numpy as np
from scipy.signal import fftconvolve

from ..core.errors import ConfigError


def gl_weights(order: float, n: int) -> np.ndarray:
    """The first ``n`` Grünwald–Letnikov weights ``w_0 .. w_(n-1)`` of order ``order``.

    ``w_j = (-1)^j C(order, j)``: order 1 is the backward difference, order 0.5
    has the half-derivative's slowly decaying memory.

    Examples
    --------
    >>> gl_weights(1.0, 4).tolist()
    [1.0, -1.0, -0.0, -0.0]
    >>> gl_weights(0.5, 3).tolist()
    [1.0, -0.5, -0.125]
    """
    if not np.isfinite(order):
        raise ConfigError(f"order = {order!r} is out of range (valid: finite)")
    if n < 1:
        raise ConfigError(f"memory = {n!r} is out of range (valid: >= 1 sample)")
    j = np.arange(1, n)
    w = np.empty(n)
    w[0] = 1.0
    w[1:] = np.cumprod(1.0 - (order + 1.0) / j)
    return w


def gl_derivative(f: np.ndarray, dt: float, order: float, *, memory: int | None = None) -> np.ndarray:
    """Offline ``D^order f`` at every sample of ``f`` (whole history, or the last ``memory`` samples).

    Parameters
    ----------
    f : ndarray
        Samples ``f(t_0), f(t_1), ...`` every ``dt``.
    dt : float
        Step [s].
    order : float
        Order; negative for an integral.
    memory : int, optional
        Number of samples kept (default: all of them).
    """
    f = np.asarray(f, dtype=np.float64)
    if f.ndim != 1 or f.size < 1:
        raise ConfigError("signal must be a non-empty 1-D array")
    if not (np.isfinite(dt) and dt > 0):
        raise ConfigError(f"dt = {dt!r} is out of range (valid: dt > 0 s)")
    n = f.size if memory is None else min(int(memory), f.size)
    w = gl_weights(order, n)
    conv = fftconvolve(f, w)[: f.size] if f.size > 512 else np.convolve(f, w)[: f.size]
    return conv * dt ** (-order)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def gl_push(buf: np.ndarray, b0: int, n: int, pos: float, x: float) -> int:
    """Write sample ``x`` into the ring buffer ``buf[b0:b0+n]``; return its slot index (0..n-1).

    ``pos`` is the slot of the previous sample (stored as a float in a state array).
    """
    p = int(pos) + 1
    if p >= n:
        p = 0
    buf[b0 + p] = x
    return p


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def gl_sum(buf: np.ndarray, b0: int, n: int, p: int, w: np.ndarray, w0: int) -> float:
    """``sum_j w[w0+j] buf[slot p - j]`` over the ``n`` slots (newest first), without the ``h^-q`` scale."""
    acc = 0.0
    j = 0
    for i in range(p, -1, -1):
        acc += w[w0 + j] * buf[b0 + i]
        j += 1
    for i in range(n - 1, p, -1):
        acc += w[w0 + j] * buf[b0 + i]
        j += 1
    return acc


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _online_run(f, w, n, scale, fill):
    buf = np.full(n, fill)
    out = np.empty(f.size)
    pos = n - 1.0
    for k in range(f.size):
        p = gl_push(buf, 0, n, pos, f[k])
        pos = float(p)
        out[k] = gl_sum(buf, 0, n, p, w, 0) * scale
    return out


@dataclass
class FractionalOperator:
    """Online Grünwald–Letnikov operator of order ``order`` at step ``dt`` with a short memory.

    Parameters
    ----------
    order : float
        ``q``: a derivative for ``q > 0``, an integral of order ``-q`` for ``q < 0``.
    dt : float
        Step [s].
    memory : int
        Samples kept (the weights are truncated after them).

    ``step(x)`` feeds one sample and returns ``D^q`` at it; ``reset()`` empties
    the memory (samples before the first are taken as 0).
    """

    order: float
    dt: float
    memory: int = 256
    weights: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"dt = {self.dt!r} is out of range (valid: dt > 0 s)")
        if int(self.memory) != self.memory or not (1 <= self.memory <= 1_000_000):
            raise ConfigError(f"memory = {self.memory!r} is out of range (valid: integer 1..1000000)")
        self.weights = gl_weights(self.order, int(self.memory))
        self.scale = self.dt ** (-self.order)
        self.reset()

    def reset(self) -> None:
        """Forget the past (every earlier sample is 0)."""
        self._buf = np.zeros(int(self.memory))
        self._pos = float(self.memory - 1)

    def step(self, x: float) -> float:
        """Feed one sample; return the operator's value at it."""
        p = gl_push(self._buf, 0, int(self.memory), self._pos, float(x))
        self._pos = float(p)
        return float(gl_sum(self._buf, 0, int(self.memory), p, self.weights, 0) * self.scale)

    def run(self, f: np.ndarray) -> np.ndarray:
        """Apply from an empty memory to a whole signal (compiled; the same numbers as :meth:`step`)."""
        f = np.ascontiguousarray(f, dtype=np.float64)
        return _online_run(f, self.weights, int(self.memory), self.scale, 0.0)
