"""Linear identification from a small swept sine: ``X/U = g ke / (M s^2 + C s + ke)`` (ch. 3).

The fit is to the *sampled* experiment: the model's exact zero-order-hold
frequency response (what a DAC-driven stage measured every ``dt`` really
has), times a whole-sample measurement delay chosen from 0..3, against the
Welch estimate, over the frequencies where the coherence is high.  Residuals
are relative, weighted by the coherence; parameters are fitted in logarithms,
and their uncertainties come from the Jacobian at the optimum
(``cov = s^2 (J^T J)^-1``).

What such data can tell (and the estimator says so rather than printing a
number):

* with ``M`` free only the natural frequency, the damping ratio and the gain
  are determined (``M, C, ke`` scaled together give the same response);
* with ``M`` weighed, ``C`` and ``ke`` follow, *if* the data cover both poles.
  With the book's printed damping the fast pole ``C/M`` is near 11 kHz, above
  the Nyquist frequency of 10 kHz sampling and deep below the noise: only
  ``C/ke`` is determined;
* the gain ``g`` is the small-signal gain around the sweep's operating point,
  ``d`` less the local slope of the hysteresis, not ``d`` itself (about
  ``d (1 - xi1)`` near ``h = 0``): ``d`` comes from the large-signal
  (hysteresis) identification.

A parameter counts as determined when its relative standard uncertainty is at
most :data:`DETERMINED_REL_STD`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..control.tde import zoh2
from ..core.errors import ConfigError, out_of_range
from .data import IdentificationData
from .frequency_response import frequency_response

DETERMINED_REL_STD = 0.05
"""Largest relative standard uncertainty of a parameter reported as determined."""

MIN_COHERENCE = 0.9
"""Frequencies with a lower coherence are left out of the fit."""


def zoh_response(f_hz: np.ndarray, dt: float, mass: float, damping: float, stiffness: float,
                 gain: float, delay: int = 0) -> np.ndarray:
    """Frequency response of the ZOH-sampled model ``g ke / (M s^2 + C s + ke)`` [m/V] at ``f_hz``."""
    p00, p01, p10, p11, g0, g1 = zoh2(mass, damping, stiffness, dt)
    z = np.exp(2j * np.pi * f_hz * dt)
    num = (z - p11) * g0 + p01 * g1
    den = (z - p00) * (z - p11) - p01 * p10
    return stiffness * gain * num / den * z ** (-delay)


def continuous_response(f_hz: np.ndarray, mass: float, damping: float, stiffness: float,
                        gain: float) -> np.ndarray:
    """``g ke / (M s^2 + C s + ke)`` at ``s = 2 pi i f`` [m/V]."""
    s = 2j * np.pi * f_hz
    return stiffness * gain / (mass * s * s + damping * s + stiffness)


@dataclass
class LinearFit:
    """Estimator of the linear part from a swept-sine record.

    Parameters
    ----------
    mass_kg : float, optional
        The weighed moving mass [kg]; ``None`` fits it too (then only the
        natural frequency, damping ratio and gain are determined).
    f_min_hz, f_max_hz : float, optional
        Band of the fit (default: all frequencies with high coherence).

    Attributes (after :meth:`fit`)
    ------------------------------
    mass_kg_, damping_ns_per_m_, stiffness_n_per_m_, gain_m_per_v_ : float
        The fitted values (``gain`` is the small-signal gain).
    std_ : dict
        Standard uncertainty of each fitted value, same units.
    determined_ : dict of bool
        Whether each value is determined by the data (see the module docstring).
    natural_frequency_hz_, damping_ratio_ : float
        Always determined (with their uncertainties in ``std_``).
    time_constant_s_ : float
        ``C / ke`` (determined when the damping is large, even if ``C`` and ``ke`` are not).
    delay_samples_ : int
        The whole-sample measurement delay that fitted best.
    dt_ : float
        The record's sampling interval [s].
    frf_ : FrequencyResponse
        The empirical response; ``used_`` marks the frequencies fitted.
    poles_hz_ : list of float
        Magnitudes of the fitted poles [Hz].
    rms_relative_residual_ : float
        RMS of ``|H_model - H_data| / |H_data|`` over the fitted frequencies.
    notes_ : list of str
        What the data do not determine, in words.
    """

    mass_kg: float | None = None
    f_min_hz: float | None = None
    f_max_hz: float | None = None
    std_: dict = field(default_factory=dict, init=False)
    determined_: dict = field(default_factory=dict, init=False)
    notes_: list = field(default_factory=list, init=False)

    def fit(self, data: IdentificationData) -> "LinearFit":
        """Fit the model to a record; return ``self``.

        Raises
        ------
        ConfigError
            For a non-positive mass, or too few coherent frequencies to fit.
        """
        if self.mass_kg is not None and not (np.isfinite(self.mass_kg) and 0 < self.mass_kg <= 100):
            raise out_of_range("--mass", self.mass_kg, "0 < value <= 100 kg")
        frf = frequency_response(data)
        self.frf_ = frf
        dt = data.dt
        self.dt_ = dt
        use = (frf.coherence >= MIN_COHERENCE) & np.isfinite(frf.h) & (np.abs(frf.h) > 0)
        if self.f_min_hz is not None:
            use &= frf.f_hz >= self.f_min_hz
        if self.f_max_hz is not None:
            use &= frf.f_hz <= self.f_max_hz
        if np.count_nonzero(use) < 8:
            raise ConfigError(f"{data.source}: only {np.count_nonzero(use)} frequencies with coherence "
                              f">= {MIN_COHERENCE}; a swept sine over the stage's band is needed")
        self.used_ = use
        f, h, w = frf.f_hz[use], frf.h[use], np.sqrt(frf.coherence[use])
        mass_fixed = self.mass_kg
        m_guess = mass_fixed if mass_fixed is not None else 0.02

        # start from the data: gain at the lowest frequency, resonance at the magnitude peak
        g0 = float(np.abs(h[0]))
        fpk = float(f[np.argmax(np.abs(h))])
        k0 = m_guess * (2 * np.pi * max(fpk, f[0])) ** 2
        starts = [(k0, c) for c in (2 * 0.05 * np.sqrt(k0 * m_guess), 2 * 1.0 * np.sqrt(k0 * m_guess),
                                    2 * 30.0 * np.sqrt(k0 * m_guess))]

        def unpack(q):
            m = mass_fixed if mass_fixed is not None else np.exp(q[3])
            return m, np.exp(q[0]), np.exp(q[1]), np.exp(q[2])

        def resid(q, delay):
            m, c, k, g = unpack(q)
            r = (zoh_response(f, dt, m, c, k, g, delay) - h) / np.abs(h) * w
            return np.concatenate([r.real, r.imag])

        best = None
        # log-parameters bounded to 1e-6..1e6 of the starting scale (keeps the search finite)
        span = np.log(1e6)
        with np.errstate(all="ignore"):
            for delay in range(4):
                for k_s, c_s in starts:
                    q0 = [np.log(c_s), np.log(k_s), np.log(g0)]
                    if mass_fixed is None:
                        q0.append(np.log(m_guess))
                    q0 = np.array(q0)
                    sol = least_squares(resid, q0, args=(delay,), method="trf", bounds=(q0 - span, q0 + span),
                                        x_scale=1.0, max_nfev=2000)
                    if best is None or sol.cost < best[0].cost:
                        best = (sol, delay)
        sol, delay = best
        self.delay_samples_ = delay
        m, c, k, g = unpack(sol.x)
        self.mass_kg_, self.damping_ns_per_m_, self.stiffness_n_per_m_, self.gain_m_per_v_ = m, c, k, g
        n, p = sol.fun.size, sol.x.size
        s2 = 2 * sol.cost / max(n - p, 1)
        jac = sol.jac
        try:
            cov = np.linalg.pinv(jac.T @ jac) * s2
        except np.linalg.LinAlgError:  # pragma: no cover - pinv does not raise in practice
            cov = np.full((p, p), np.inf)
        rel = np.sqrt(np.clip(np.diag(cov), 0, None))  # log-parameters: relative std
        names = ["damping_ns_per_m", "stiffness_n_per_m", "gain_m_per_v"] + ([] if mass_fixed is not None
                                                                              else ["mass_kg"])
        vals = {"damping_ns_per_m": c, "stiffness_n_per_m": k, "gain_m_per_v": g, "mass_kg": m}
        self.std_ = {nm: float(rel[i] * vals[nm]) for i, nm in enumerate(names)}
        self.determined_ = {nm: bool(rel[i] <= DETERMINED_REL_STD) for i, nm in enumerate(names)}
        if mass_fixed is not None:
            self.std_["mass_kg"] = 0.0
            self.determined_["mass_kg"] = True
        # derived: natural frequency, damping ratio, C/ke (their log-variances from cov)
        ic, ik = 0, 1
        im = 3 if mass_fixed is None else None

        def lin_std(coef):
            v = np.zeros(p)
            for i, a in coef.items():
                if i is not None:
                    v[i] = a
            return float(np.sqrt(max(v @ cov @ v, 0.0)))

        self.natural_frequency_hz_ = float(np.sqrt(k / m) / (2 * np.pi))
        self.damping_ratio_ = float(c / (2 * np.sqrt(k * m)))
        self.time_constant_s_ = float(c / k)
        self.std_["natural_frequency_hz"] = lin_std({ik: 0.5, im: -0.5}) * self.natural_frequency_hz_
        self.std_["damping_ratio"] = lin_std({ic: 1.0, ik: -0.5, im: -0.5}) * self.damping_ratio_
        self.std_["time_constant_s"] = lin_std({ic: 1.0, ik: -1.0}) * self.time_constant_s_
        self.determined_["time_constant_s"] = self.std_["time_constant_s"] <= DETERMINED_REL_STD * c / k
        self.rms_relative_residual_ = float(np.sqrt(np.mean(np.abs(
            (zoh_response(f, dt, m, c, k, g, delay) - h) / h) ** 2)))
        self.notes_ = []
        # poles the data do not cover cannot be fitted, whatever the local covariance says
        band = (float(f.min()), float(f.max()))
        poles_hz = np.abs(np.roots([m, c, k])) / (2 * np.pi)
        self.poles_hz_ = sorted(float(v) for v in poles_hz)
        covered = [(band[0] / 2 <= p <= 2 * band[1]) for p in self.poles_hz_]
        if mass_fixed is not None and self.damping_ratio_ > 1 and not covered[1]:
            for nm in ("damping_ns_per_m", "stiffness_n_per_m"):
                self.determined_[nm] = False
            self.determined_["time_constant_s"] = bool(covered[0]) and self.determined_["time_constant_s"]
            self.notes_.append(
                f"damping and stiffness are not determined separately: the fitted fast pole "
                f"C/M ~ {self.poles_hz_[1]:.3g} Hz is beyond the coherent band ({band[0]:.3g}-{band[1]:.3g} Hz; "
                f"Nyquist {0.5 / dt:.3g} Hz)"
                + (f"; only C/ke = {c / k:.4g} s is" if self.determined_["time_constant_s"] else ""))
        if not covered[0] and self.damping_ratio_ > 1:
            self.notes_.append(f"the slow pole ~ {self.poles_hz_[0]:.3g} Hz is below the coherent band; "
                               "sweep from a lower frequency")
            self.determined_["time_constant_s"] = False
            self.determined_["gain_m_per_v"] = False
        if mass_fixed is None:
            self.notes_.append("mass, damping and stiffness are not determined separately with the mass "
                               "free (they scale together); weigh the moving mass and pass --mass")
            for nm in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m"):
                self.determined_[nm] = False
        elif not any("not determined separately" in n for n in self.notes_):
            for nm in ("damping_ns_per_m", "stiffness_n_per_m"):
                if not self.determined_[nm]:
                    fast = c / m / (2 * np.pi)
                    self.notes_.append(
                        f"{nm} is not determined (relative uncertainty {rel[names.index(nm)]:.0%}); "
                        f"the fitted fast pole C/M ~ {fast:.3g} Hz is beyond the coherent band "
                        f"(up to {f.max():.3g} Hz, Nyquist {0.5 / dt:.3g} Hz)"
                        + (f"; only C/ke = {c / k:.4g} s is" if self.determined_["time_constant_s"] else ""))
        self.notes_.append("the gain is the small-signal gain at the sweep's operating point, d less "
                           "the hysteresis slope; d itself comes from the hysteresis identification")
        return self

    def value(self, name: str) -> float | None:
        """A fitted value if the data determine it, else ``None``."""
        v = getattr(self, name + "_")
        return float(v) if self.determined_.get(name, True) else None

    def model_response(self, f_hz: np.ndarray, *, sampled: bool = True) -> np.ndarray:
        """The fitted model's response at ``f_hz`` (ZOH-sampled with the delay, or continuous)."""
        if sampled:
            return zoh_response(f_hz, self.dt_, self.mass_kg_, self.damping_ns_per_m_, self.stiffness_n_per_m_,
                                self.gain_m_per_v_, self.delay_samples_)
        return continuous_response(f_hz, self.mass_kg_, self.damping_ns_per_m_, self.stiffness_n_per_m_,
                                   self.gain_m_per_v_)
