"""Tracking metrics of the book's appendix: RMSE, maximum error, nonlinearity, settling time."""

from __future__ import annotations

import numpy as np


def rmse(xd: np.ndarray, x: np.ndarray) -> float:
    """Root-mean-square error sqrt(mean((xd - x)^2)) [m].

    Examples
    --------
    >>> rmse([0.0, 0.0, 0.0, 0.0], [1e-6, -1e-6, 1e-6, -1e-6]) == 1e-6
    True
    """
    e = np.asarray(xd) - np.asarray(x)
    return float(np.sqrt(np.mean(e * e)))


def max_error(xd: np.ndarray, x: np.ndarray) -> float:
    """Maximum absolute error max|xd - x| [m].

    Examples
    --------
    >>> max_error([0.0, 1e-6], [0.5e-6, 1e-6])
    5e-07
    """
    return float(np.max(np.abs(np.asarray(xd) - np.asarray(x))))


def nonlinearity(xd: np.ndarray, x: np.ndarray) -> float:
    """Nonlinearity theta = Delta_max / y_FS (fraction; the book prints it in %).

    ``Delta_max`` is the largest deviation of the output from its
    least-squares straight line against the reference, and ``y_FS`` the full
    scale (range) of the reference.  An output that is any straight line of the
    reference has none:

    Examples
    --------
    >>> import numpy as np
    >>> xd = np.linspace(0.0, 50e-6, 101)
    >>> nonlinearity(xd, 0.9 * xd + 2e-6) < 1e-12
    True
    >>> bow = 1e-6 * np.sin(np.pi * xd / 50e-6)  # a 1 um bow over 50 um, 0.65 um off its best line
    >>> round(nonlinearity(xd, xd + bow), 3)
    0.013
    """
    xd = np.asarray(xd, float)
    x = np.asarray(x, float)
    span = float(np.ptp(xd))
    if span == 0.0:
        return float("nan")
    a, b = np.polyfit(xd, x, 1)
    return float(np.max(np.abs(x - (a * xd + b))) / span)


def settling_time(t: np.ndarray, e: np.ndarray, onset_s: float, *, band_fraction: float = 0.02,
                  baseline_window_s: float = 0.2) -> float:
    """Time after ``onset_s`` until the error stays inside its band [s].

    The band is the larger of ``band_fraction`` times the peak |e| after the
    onset and twice the peak |e| over the ``baseline_window_s`` before it (the
    tracking error the controller had anyway).  Returns ``inf`` if the error
    never re-enters the band before the end of the record.
    """
    t = np.asarray(t)
    ae = np.abs(np.asarray(e))
    after = t >= onset_s
    before = (t < onset_s) & (t >= onset_s - baseline_window_s)
    if not np.any(after):
        return float("nan")
    peak = float(np.max(ae[after]))
    base = float(np.max(ae[before])) if np.any(before) else 0.0
    band = max(band_fraction * peak, 2.0 * base)
    idx = np.nonzero(after & (ae > band))[0]
    if idx.size == 0:
        return 0.0
    last = idx[-1]
    if last >= t.size - 1:
        return float("inf")
    return float(t[last + 1] - onset_s)
