"""Levant's robust exact differentiator (RED) of arbitrary order, discretized for a sampled loop.

Recursive form of order ``n`` (estimates of ``f, f', ..., f^(n)``), with
``L >= |f^(n+1)|`` the Lipschitz constant, the only tuning knob::

    v_0 = -lam_n L^(1/(n+1)) |z_0 - f|^(n/(n+1)) sign(z_0 - f) + z_1
    v_i = -lam_(n-i) L^(1/(n+1-i)) |z_i - v_(i-1)|^((n-i)/(n-i+1)) sign(z_i - v_(i-1)) + z_(i+1)
    z_n' = -lam_0 L sign(z_n - v_(n-1))

with Levant's coefficients ``lam = 1.1, 1.5, 3, 5, 8, 12`` (index 0 first). For
``n = 2`` this is (5.18) exactly: ``3 L^(1/3)``, ``1.5 L^(1/2)``, ``1.1 L``.

Discretization (step ``tau``): each sample first corrects the prediction with
the new measurement (explicit Euler of the correction terms) and then predicts
the next sample with the Taylor terms of the chain of integrators::

    z_i <- z_i + tau (v_i - z_(i+1))                  (correction, i < n; z_n: tau z_n')
    z_i <- z_i + sum_(j>=1) tau^j / j! z_(i+j)        (prediction to the next sample)

The corrections are homogeneous (sub-linear in the output error), so the
scheme cannot blow up at any step size; its accuracy degrades as ``L tau^(n+1-i)``
for the ``i``-th derivative (Livne & Levant 2014), and with noise of amplitude
``eps`` as ``L^(i/(n+1)) eps^((n+1-i)/(n+1))``.  The estimate returned for a
sample is the corrected one, before the prediction: it has used that sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..core.errors import ConfigError

LEVANT_LAMBDA = np.array([1.1, 1.5, 3.0, 5.0, 8.0, 12.0])
"""Levant's coefficients ``lam_0 .. lam_5`` of the recursive form (orders up to 5)."""

MAX_ORDER = LEVANT_LAMBDA.size - 1


def red_gains(order: int, lipschitz: float) -> np.ndarray:
    """Gains ``k_i = lam_(n-i) L^(1/(n+1-i))`` for ``i = 0..n`` (``k_n = lam_0 L``).

    Raises
    ------
    ConfigError
        For an order outside 1..5 or a non-positive Lipschitz constant.
    """
    if not (1 <= int(order) <= MAX_ORDER) or int(order) != order:
        raise ConfigError(f"order = {order!r} is out of range (valid: integer 1..{MAX_ORDER})")
    if not (np.isfinite(lipschitz) and lipschitz > 0):
        raise ConfigError(f"lipschitz = {lipschitz!r} is out of range (valid: 0 < L < inf)")
    n = int(order)
    return np.array([LEVANT_LAMBDA[n - i] * lipschitz ** (1.0 / (n + 1 - i)) for i in range(n + 1)])


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def red_update(z: np.ndarray, i0: int, n: int, f: float, k: np.ndarray, k0: int, dt: float) -> None:
    """One sample of the order-``n`` RED, in place on ``z[i0:i0+n+1]``.

    Parameters
    ----------
    z : ndarray
        Holds the prediction for this sample on entry; on exit ``z[i0:i0+n+1]``
        is the prediction for the next sample and ``z[i0+n+1:i0+2n+2]`` the
        corrected estimate of this sample (``f, f', ..., f^(n)``).
    i0 : int
        First slot of the differentiator in ``z`` (it uses ``2 (n + 1)`` slots).
    n : int
        Order (number of derivatives).
    f : float
        The new sample.
    k : ndarray
        Gains from :func:`red_gains` at ``k[k0:k0+n+1]``.
    dt : float
        Step [s].
    """
    # correction with the new sample (recursive form)
    e = z[i0] - f
    vprev = 0.0
    for i in range(n + 1):
        zi = z[i0 + i]
        if i > 0:
            e = zi - vprev
        ae = abs(e)
        sg = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)
        if i < n:
            expo = (n - i) / (n - i + 1.0)
            corr = -k[k0 + i] * ae ** expo * sg
            vprev = corr + z[i0 + i + 1]
        else:
            corr = -k[k0 + i] * sg
        z[i0 + n + 1 + i] = zi + dt * corr
    # prediction to the next sample: Taylor terms of the integrator chain
    for i in range(n + 1):
        acc = 0.0
        c = 1.0
        for j in range(0, n + 1 - i):
            if j > 0:
                c *= dt / j
            acc += c * z[i0 + n + 1 + i + j]
        z[i0 + i] = acc


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _red_run(f, n, k, dt, z0):
    out = np.empty((f.size, n + 1))
    z = np.zeros(2 * (n + 1))
    z[: n + 1] = z0
    for m in range(f.size):
        red_update(z, 0, n, f[m], k, 0, dt)
        for i in range(n + 1):
            out[m, i] = z[n + 1 + i]
    return out


@dataclass
class RobustExactDifferentiator:
    """Levant's RED as an estimator: ``fit`` runs it over a sampled signal.

    Parameters
    ----------
    lipschitz : float
        ``L >= |f^(n+1)|`` in the signal's units per s^(n+1).
    order : int
        Number of derivatives estimated (1..5; 2 is the book's).

    Attributes
    ----------
    estimates_ : ndarray, shape (n_samples, order + 1)
        ``f, f', ..., f^(n)`` after :meth:`fit`.
    """

    lipschitz: float
    order: int = 2

    def __post_init__(self) -> None:
        self.gains = red_gains(self.order, self.lipschitz)

    def fit(self, f: np.ndarray, dt: float, *, initial: np.ndarray | None = None
            ) -> "RobustExactDifferentiator":
        """Run over the samples ``f`` taken every ``dt`` [s]; ``initial`` is the first prediction.

        The default initial prediction is ``(f[0], 0, ..., 0)``.
        """
        f = np.ascontiguousarray(f, dtype=np.float64)
        if f.ndim != 1 or f.size < 2 or not np.all(np.isfinite(f)):
            raise ConfigError("signal must be a finite 1-D array of at least 2 samples")
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt = {dt!r} is out of range (valid: dt > 0 s)")
        z0 = np.zeros(self.order + 1)
        z0[0] = f[0]
        if initial is not None:
            z0[:] = np.asarray(initial, dtype=float)
        self.estimates_ = _red_run(f, self.order, self.gains, float(dt), z0)
        return self

    def transform(self, f: np.ndarray, dt: float) -> np.ndarray:
        """``fit(f, dt).estimates_``."""
        return self.fit(f, dt).estimates_
