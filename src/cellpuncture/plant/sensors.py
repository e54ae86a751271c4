"""Measurement models: the laser displacement sensor (resolution, noise, range, delay) and the strain-gauge
force sensor (flexure, full bridge, CS1237 ADC, calibration with standard weights)."""

from __future__ import annotations

from dataclasses import dataclass, asdict
from numbers import Integral

import numba as nb
import numpy as np

from ..core.errors import ConfigError, check_ranges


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

    def __post_init__(self) -> None:
        """Refuse a field out of the plant file's ``[sensor]`` range (in SI here)."""
        check_ranges(self, {"resolution_m": (0.0, True, 1e-3), "noise_m": (0.0, True, 1e-3),
                            "range_m": (0.0, False, 1.0)})
        n = self.delay_samples
        if isinstance(n, bool) or not isinstance(n, Integral) or not 0 <= n <= 1000:
            raise ConfigError(f"delay_samples = {n!r} is out of range (valid: integer 0..1000)")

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


# --- the strain-gauge force sensor (ch. 7) --------------------------------------------------

_FORCE_SENSOR_RANGES = {  # field: (low, low included, high) [SI]: finite, so that the range check stays on
    "stiffness_n_per_m": (0.0, False, 1e8),
    "needle_mass_kg": (0.0, False, 1.0),
    "damping_ns_per_m": (0.0, True, 1e3),
    "strain_per_n": (0.0, False, 1.0),
    "gauge_factor": (0.0, False, 1e3),
    "gauge_ohm": (0.0, False, 1e6),
    "excitation_v": (0.0, False, 50.0),
    "imbalance_v": (-1.0, True, 1.0),
    "adc_gain": (0.0, False, 1e4),
    "adc_vref_v": (0.0, False, 50.0),
    "adc_rate_hz": (0.0, False, 1e6),
    "noise_v": (0.0, True, 1.0),
    "range_n": (0.0, False, 10.0),
}


ADC_BITS_RANGE = (8, 32)
"""The ADC's resolutions a force sensor may have [bit]."""


@dataclass(frozen=True)
class ForceSensorParams:
    """Parallelogram flexure with four semiconductor gauges in a full bridge, read by a CS1237.

    The needle hangs on the flexure: the flexure force ``F = k (x - y) + c (x' - y')``
    (stage at ``x``, needle tip at ``y``) is what the gauges see, and the needle's
    mass and the flexure's light damping make the body ring after a rupture.

    Attributes
    ----------
    stiffness_n_per_m : float
        Flexure stiffness (1e4 N/m: 10 um at 100 mN, under the 15 um the issue allows).
    needle_mass_kg : float
        Mass moving with the tip (needle, holder, half the flexure) [kg].
    damping_ns_per_m : float
        Flexure damping [N s/m] (damping ratio about 0.02: it rings).
    strain_per_n : float
        Gauge strain per newton of flexure force (1.2e-4: 24 ue at 200 mN).
    gauge_factor : float
        HU-101B-350: 130.
    gauge_ohm : float
        350 ohm (for the record; the bridge output depends on dR/R only).
    excitation_v : float
        Bridge excitation E [V].
    imbalance_v : float
        Bridge output at zero force after the balance trimmer [V].
    adc_bits : int
        CS1237: 24.
    adc_gain : float
        Programmable gain: 128.
    adc_vref_v : float
        Reference; the input range is +/- 0.5 vref / gain.
    adc_rate_hz : float
        Conversion rate (CS1237: 10, 40, 640 or 1280 Hz); readings are held between conversions.
    noise_v : float
        Input-referred noise per conversion (1 sigma) [V]: 4 uV, 0.05 mN, half the
        rated 0.1 mN resolution (the book gives the resolution, not the noise).
    range_n : float
        Rated range (200 mN); beyond it the reading is flagged as a sensor fault.
    """

    stiffness_n_per_m: float = 1.0e4
    needle_mass_kg: float = 2.0e-3
    damping_ns_per_m: float = 0.18
    strain_per_n: float = 1.2e-4
    gauge_factor: float = 130.0
    gauge_ohm: float = 350.0
    excitation_v: float = 5.0
    imbalance_v: float = 2.0e-4
    adc_bits: int = 24
    adc_gain: float = 128.0
    adc_vref_v: float = 5.0
    adc_rate_hz: float = 1280.0
    noise_v: float = 4.0e-6
    range_n: float = 0.2

    def __post_init__(self) -> None:
        check_ranges(self, _FORCE_SENSOR_RANGES, prefix="force sensor ")
        b, (lo, hi) = self.adc_bits, ADC_BITS_RANGE
        if isinstance(b, bool) or not isinstance(b, Integral) or not lo <= b <= hi:
            raise ConfigError(f"force sensor adc_bits = {b!r} is out of range (valid: integer {lo}..{hi})")

    @property
    def volts_per_n(self) -> float:
        """Bridge output per newton: full bridge of four active gauges, ``U = GF eps E`` [V/N]."""
        return self.gauge_factor * self.strain_per_n * self.excitation_v

    @property
    def lsb_v(self) -> float:
        """ADC step referred to the bridge output [V]."""
        return self.adc_vref_v / self.adc_gain / 2 ** self.adc_bits

    @property
    def noise_n(self) -> float:
        """Force noise per conversion (1 sigma) [N]."""
        return self.noise_v / self.volts_per_n

    @property
    def full_scale_n(self) -> float:
        """The largest force the ADC reads before it clips [N]: its input span, ``vref / 2 gain``, less
        the bridge's imbalance, in force."""
        return (0.5 * self.adc_vref_v / self.adc_gain - abs(self.imbalance_v)) / self.volts_per_n

    @property
    def reads_n(self) -> float:
        """The largest force the sensor reads [N]: its rated range, or the ADC's full scale where that
        is less (a force trip above it could never fire: the reading clips below it)."""
        return min(self.range_n, self.full_scale_n)

    def kernel_args(self) -> tuple[float, ...]:
        """``(volts_per_n, imbalance_v, lsb_v, noise_v, full_scale_counts)`` for :func:`force_counts`."""
        return (self.volts_per_n, self.imbalance_v, self.lsb_v, self.noise_v,
                float(2 ** (self.adc_bits - 1) - 1))

    def to_dict(self) -> dict:
        """Plain dictionary of the fields (SI)."""
        return asdict(self)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def force_counts(force_n: float, noise_sample: float, volts_per_n: float, imbalance_v: float,
                 lsb_v: float, noise_v: float, full_scale: float) -> float:
    """ADC counts for a flexure force [N]: bridge output plus noise, quantised, clipped to 24 bits."""
    u = volts_per_n * force_n + imbalance_v + noise_v * noise_sample
    c = np.round(u / lsb_v)
    if c > full_scale:
        c = full_scale
    elif c < -full_scale - 1.0:
        c = -full_scale - 1.0
    return c


@dataclass(frozen=True)
class ForceCalibration:
    """The run-time map from ADC counts to newtons: ``F = (counts - offset) newtons_per_count``.

    Attributes
    ----------
    offset_counts : float
        Reading at zero load.
    newtons_per_count : float
        Scale.
    residual_n : float
        RMS residual of the calibration fit [N].
    """

    offset_counts: float
    newtons_per_count: float
    residual_n: float = 0.0

    def force(self, counts):
        """Newtons for counts."""
        return (counts - self.offset_counts) * self.newtons_per_count


STANDARD_WEIGHTS_G = (0.0, 1.0, 2.0, 5.0, 10.0, 20.0)
"""Calibration weights [g] (20 g = 196 mN, near the 200 mN range)."""

GRAVITY = 9.80665


def calibrate(params: ForceSensorParams, *, weights_g: tuple[float, ...] = STANDARD_WEIGHTS_G,
              readings_per_weight: int = 200, seed: int = 0) -> ForceCalibration:
    """Calibrate with standard weights hung on the needle: a least-squares line through the averages.

    Each weight is read ``readings_per_weight`` times (seeded noise); the map is
    fitted on the mean counts.  A weight whose force passes the ADC's full scale
    (:attr:`ForceSensorParams.full_scale_n`) is left out: its reading clips and would bend the line.
    With hardware the same fit takes the rig's readings.

    Raises
    ------
    ConfigError
        Where fewer than two weights lie within the ADC's full scale.
    """
    rng = np.random.default_rng(seed)
    f = np.array(weights_g) * 1e-3 * GRAVITY
    f = f[f <= params.full_scale_n]
    if np.unique(f).size < 2:
        raise ConfigError(f"calibration: fewer than two of the weights {tuple(weights_g)!r} g lie within the ADC's "
                          f"full scale ({params.full_scale_n * 1e3:.4g} mN; valid: two or more below it)")
    args = params.kernel_args()
    means = np.array([np.mean([force_counts(fi, rng.standard_normal(), *args)
                               for _ in range(readings_per_weight)]) for fi in f])
    slope, intercept = np.polyfit(f, means, 1)
    resid = means - (slope * f + intercept)
    return ForceCalibration(float(intercept), float(1.0 / slope), float(np.sqrt(np.mean(resid ** 2)) / slope))


def calibration_errors_n(calibration: ForceCalibration, params: ForceSensorParams) -> tuple[tuple[float, float], ...]:
    """What a counts-to-newtons map reads a sensor's forces as: ``((force, read), ...)`` [N] at zero and
    at the largest force the sensor reads (:attr:`ForceSensorParams.reads_n`), noise-free.

    The map and the sensor are both straight lines, so the map's largest error over the sensor's
    range is at one of the two ends.  A map fitted on the sensor itself reads them within its fit's
    noise (micronewtons); a map fitted on another sensor reads its scale and offset.

    >>> cal = calibrate(ForceSensorParams(), seed=1)
    >>> [round(read * 1e3, 2) for _, read in calibration_errors_n(cal, ForceSensorParams())]
    [0.0, 200.0]
    >>> [round(read * 1e3, 1) for _, read in calibration_errors_n(cal, ForceSensorParams(strain_per_n=1.8e-4))]
    [0.0, 247.8]
    """
    args = params.kernel_args()
    return tuple((f, float(calibration.force(force_counts(f, 0.0, *args)))) for f in (0.0, params.reads_n))


SPEC_DEFLECTION_AT_100MN_M = 15e-6
"""Issue #5: 100 mN deflects the flexure by less than this [m]."""
SPEC_RANGE_N = 0.2
"""Issue #5: the rated range [N]."""
SPEC_RESOLUTION_N = 1e-4
"""Issue #5 (and the book's sensor): the resolution [N]."""


def sensor_figures(p: ForceSensorParams) -> dict:
    """What a force sensor does, and whether it meets issue #5's specification (um, mN, mV, Hz, ms at
    the edge).

    The resolution is the larger of the ADC's step and the noise per conversion (1 sigma), in force;
    the ADC's full scale, in force, must hold the rated range and the bridge's imbalance, or the
    reading clips before the rated range.

    >>> f = sensor_figures(ForceSensorParams())
    >>> round(f["deflection_at_100mN_um"], 1), round(f["ring_hz"]), round(f["damping_ratio"], 3)
    (10.0, 356, 0.02)
    >>> round(f["resolution_mN"], 3), f["meets"]
    (0.051, {'deflection': True, 'rings': True, 'range': True, 'resolution': True, 'adc_holds_range': True})
    """
    k, m, c = p.stiffness_n_per_m, p.needle_mass_kg, p.damping_ns_per_m
    zeta = c / (2.0 * np.sqrt(k * m))
    lsb_n = p.lsb_v / p.volts_per_n
    resolution_n = max(lsb_n, p.noise_n)
    full_scale_n = p.full_scale_n
    deflection = 0.1 / k
    return {"deflection_at_100mN_um": deflection * 1e6, "ring_hz": float(np.sqrt(k / m) / (2 * np.pi)),
            "damping_ratio": float(zeta), "bridge_mV_per_N": p.volts_per_n * 1e3, "lsb_mN": lsb_n * 1e3,
            "noise_mN": p.noise_n * 1e3, "resolution_mN": resolution_n * 1e3, "range_mN": p.range_n * 1e3,
            "adc_full_scale_mN": full_scale_n * 1e3, "conversion_ms": 1e3 / p.adc_rate_hz,
            "meets": {"deflection": bool(deflection < SPEC_DEFLECTION_AT_100MN_M), "rings": bool(zeta < 1.0),
                      "range": bool(p.range_n >= SPEC_RANGE_N), "resolution": bool(resolution_n <= SPEC_RESOLUTION_N),
                      "adc_holds_range": bool(full_scale_n >= p.range_n)}}
