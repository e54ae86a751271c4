"""Empirical frequency response from an input/output record: Welch H1 estimate with coherence."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from .data import IdentificationData


@dataclass(frozen=True)
class FrequencyResponse:
    """An estimated frequency response ``x/u``.

    Attributes
    ----------
    f_hz : ndarray
        Frequencies [Hz].
    h : ndarray of complex
        ``X/U`` [m/V] (H1 estimate: cross spectrum over input spectrum).
    coherence : ndarray
        Magnitude-squared coherence, 0..1.
    """

    f_hz: np.ndarray
    h: np.ndarray
    coherence: np.ndarray


def frequency_response(data: IdentificationData, *, segment_s: float | None = None) -> FrequencyResponse:
    """Welch estimate of ``X/U`` and the coherence (Hann windows, 50 % overlap, means removed).

    Parameters
    ----------
    data : IdentificationData
        The record.
    segment_s : float, optional
        Window length [s]; default a tenth of the record (at least 256 samples).
    """
    fs = 1.0 / data.dt
    n = data.n
    nper = int(round((segment_s or data.t[-1] / 10) * fs))
    nper = int(min(max(nper, 256), n))
    f, puu = signal.welch(data.u, fs=fs, nperseg=nper, detrend="constant")
    _, pux = signal.csd(data.u, data.x, fs=fs, nperseg=nper, detrend="constant")
    _, coh = signal.coherence(data.u, data.x, fs=fs, nperseg=nper, detrend="constant")
    keep = f > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        h = pux[keep] / puu[keep]
    return FrequencyResponse(f[keep], h, coh[keep])
