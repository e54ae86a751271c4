"""Tracking metrics of the book's appendix: RMSE, maximum error, nonlinearity, settling time."""

from __future__ import annotations

import numpy as np


def rmse(xd: np.ndarray, x: np.ndarray) -> float:
    """Root-mean-square error sqrt(mean((xd - x)^2)) [m]."""
    e = np.asarray(xd) - np.asarray(x)
    return float(np.sqrt(np.mean(e * e)))


def max_error(xd: np.ndarray, x: np.ndarray) -> float:
    """Maximum absolute error max|xd - x| [m]."""
    return float(np.max(np.abs(np.asarray(xd) - np.asarray(x))))


def nonlinearity(xd: np.ndarray, x: np.ndarray) -> float:
    """Nonlinearity theta = Delta_max / y_FS (fraction; the book prints it in %).

    ``Delta_max`` is the largest deviation of the output from its
    least-squares straight line against the reference, and ``y_FS`` the full
    scale (range) of the reference.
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
