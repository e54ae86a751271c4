"""Measurement models: the laser displacement sensor (resolution, noise, range, delay)."""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numba as nb
import numpy as np


@dataclass(frozen=True)
class DisplacementSensorParams:
    """Laser displacement sensor (book: Keyence LK-H020).

    Attributes
    ----------
    resolution_m : float
        Quantisation step [m]; 0 for an ideal sensor (book's sensor: 0.02 um).
    noise_m : float
        Standard deviation of additive white noise [m].
    range_m : float
        Measuring range is +/- this [m] (book's sensor: 3 mm); readings saturate.
    delay_samples : int
        Whole samples of transport delay (I/O delay) between the plant and the controller.
    """

    resolution_m: float = 0.0
    noise_m: float = 0.0
    range_m: float = 3e-3
    delay_samples: int = 0

    def kernel_args(self) -> tuple[float, float, float]:
        """``(resolution, noise, range)`` [m] for :func:`sensor_reading`."""
        return float(self.resolution_m), float(self.noise_m), float(self.range_m)

    def to_dict(self) -> dict:
        """Plain dictionary of the fields (SI)."""
        return asdict(self)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def sensor_reading(x: float, noise_sample: float, resolution: float, noise: float,
                   range_: float) -> float:
    """Instantaneous reading of the sensor for true displacement ``x`` [m].

    Parameters
    ----------
    x : float
        True displacement [m].
    noise_sample : float
        A standard-normal draw for this sample (scaled here by ``noise_m``).
    resolution, noise, range_ : float
        Quantisation step, noise standard deviation and range [m] (see
        :class:`DisplacementSensorParams`).
    """
    y = x + noise * noise_sample
    if resolution > 0.0:
        y = np.round(y / resolution) * resolution
    if y > range_:
        y = range_
    elif y < -range_:
        y = -range_
    return y
