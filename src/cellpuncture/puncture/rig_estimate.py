"""What a rig can tell of a puncture's harm to its embryo, which it cannot see: the chorion's deformation at
the tear and the needle's tip past the target, from the laser and the force sensor alone.

A rig measures the stage (the laser) and the flexure's force (the sensor), not the needle's tip nor the
chorion.  The needle hangs on the flexure, whose force is ``k (x - y_tip)`` (its damping aside, about 4 %
of the ring's amplitude at the flexure's ring), so the tip is where the stage was less the flexure's
deflection::

    y_tip[k] = x[k] - f[k] / k_flexure,   x[k] = laser[k + d]

with the laser's own delay of ``d`` samples undone (its reading of period ``k + d`` is the stage at
period ``k``; the rig puncture's nominal plant's, 1 sample at 1 ms).  From it, by the simulator's own
definitions (:func:`~cellpuncture.puncture.measure.measure`):

* **the chorion's surface**: the tip at the last reading before the contact's detection whose force was
  within :data:`ONSET_SIGMAS` of the force's noise of zero (its robust sigma over the approach until
  then); the chorion pushes back only once the tip is in it;
* **the deformation at the tear**: the tip at the largest force before the rupture's detection, less
  the surface;
* **the tip past the target**: the most the tip went past the target (the stage at the detection plus
  the target depth) from the detection on.

:func:`~cellpuncture.puncture.measure.survival_lost_to` judges them as it judges the simulator's.  On
the simulated rig, whose truth is known, these estimates are within 0.5 um of the simulator's figures
at 1 ms and at 0.1 ms (README, *Puncture on a rig*; tested); without the delay undone the tip's would
miss the hand-back's lurch by up to 1.5 um at 1 ms (the stage moves 5 um a sample there).
"""

from __future__ import annotations

from numbers import Integral

import numpy as np

from ..core.errors import ConfigError
from .measure import event_time

ONSET_SIGMAS = 4.0
"""The chorion's surface is where the tip was at the last reading this many of the force's noise
sigmas of zero or nearer, before the contact's detection."""
MIN_QUIET_READINGS = 10
"""The force's noise is measured over at least this many readings of the approach (fewer: no surface)."""


def needle_tip(laser_m: np.ndarray, force_n: np.ndarray, flexure_n_per_m: float,
               laser_delay_samples: int = 0) -> np.ndarray:
    """The needle's tip per sample [m]: the stage where the laser says it was ``laser_delay_samples``
    later, less the flexure's deflection under the force (the last readings, whose stage the laser has
    not yet reported, take its last reading).

    >>> needle_tip(np.array([0.0, 1e-6, 2e-6, 3e-6]), np.array([0.0, 1e-2, 1e-2, 0.0]), 1e4, 1) * 1e6
    array([1., 1., 2., 3.])
    """
    if not flexure_n_per_m > 0.0:
        raise ConfigError(f"flexure_n_per_m = {flexure_n_per_m!r} is out of range (valid: > 0 N/m)")
    return stage_m(laser_m, laser_delay_samples) - np.asarray(force_n, float) / flexure_n_per_m


def stage_m(laser_m: np.ndarray, laser_delay_samples: int = 0) -> np.ndarray:
    """The stage per sample [m]: where the laser says it was ``laser_delay_samples`` later (the last
    samples, which the laser has not yet reported, take its last reading).

    >>> stage_m(np.array([0.0, 1.0, 2.0]), 1)
    array([1., 2., 2.])
    """
    d = laser_delay_samples
    if isinstance(d, bool) or not isinstance(d, Integral) or not 0 <= d <= 1000:
        raise ConfigError(f"laser_delay_samples = {d!r} is out of range (valid: integer 0..1000)")
    y = np.asarray(laser_m, float)
    return np.concatenate([y[d:], np.repeat(y[-1:], min(d, y.size))]) if d else y


def force_noise_n(force_n: np.ndarray) -> float:
    """The force's noise [N]: the robust sigma (1.4826 times the median absolute deviation) of ``force_n``."""
    f = np.asarray(force_n, float)
    return float(1.4826 * np.median(np.abs(f - np.median(f))))


def rig_harm(t: np.ndarray, laser_m: np.ndarray, force_n: np.ndarray, events: list, *, flexure_n_per_m: float,
             laser_delay_samples: int, target_depth_m: float) -> dict:
    """The chorion's deformation at the tear and the tip past the target, estimated from a rig's log (SI).

    Parameters
    ----------
    t, laser_m, force_n : ndarray
        The puncture's periods [s], the laser's readings [m] and the tared force [N] (the supervisor's).
    events : list of dict
        Its recorded transitions (``contact``, ``rupture``: their times).
    flexure_n_per_m : float
        The force sensor's flexure stiffness [N/m].
    laser_delay_samples : int
        The laser's delay [samples].
    target_depth_m : float
        The target past the stage at the rupture's detection [m].

    Returns
    -------
    dict
        ``deformation_m`` and ``surface_m`` (``None`` without a contact and a rupture detected, or with
        fewer than :data:`MIN_QUIET_READINGS` readings before the contact), ``tip_overshoot_m`` (``None``
        without a rupture detected), ``force_noise_n`` (over the approach before the contact; ``None``
        without one).
    """
    ld = loading(t, laser_m, force_n, events, flexure_n_per_m=flexure_n_per_m,
                 laser_delay_samples=laser_delay_samples)
    tip, k_s, k_peak, k_det = ld["tip"], ld["k_surface"], ld["k_peak"], ld["k_detection"]
    out: dict = {"deformation_m": None, "surface_m": None, "tip_overshoot_m": None,
                 "force_noise_n": ld["force_noise_n"]}
    if k_s is not None:
        out["surface_m"] = float(tip[k_s])
        out["deformation_m"] = float(tip[k_peak] - tip[k_s])
    if k_det is not None and k_det < tip.size:
        target = ld["stage"][k_det] + target_depth_m
        after = tip[k_det:]
        if np.isfinite(after).any():
            out["tip_overshoot_m"] = max(0.0, float(np.nanmax(after)) - float(target))
    return out


def loading(t: np.ndarray, laser_m: np.ndarray, force_n: np.ndarray, events: list, *, flexure_n_per_m: float,
            laser_delay_samples: int) -> dict:
    """Where a rig's log loaded the chorion (what :func:`rig_harm` and the embryo fit both measure from):
    ``stage`` and ``tip`` per sample [m]; ``k_surface``, the sample the chorion's surface is taken at
    (the last reading before the contact's detection within :data:`ONSET_SIGMAS` of zero), and
    ``k_peak``, the largest force's from there until the rupture's detection (both ``None`` without a
    contact and a rupture, or with fewer than :data:`MIN_QUIET_READINGS` quiet readings before the
    contact); ``k_detection`` (``None``: no rupture); ``force_noise_n`` (``None``: no quiet approach)."""
    t = np.asarray(t, float)
    f = np.asarray(force_n, float)
    out: dict = {"stage": stage_m(laser_m, laser_delay_samples),
                 "tip": needle_tip(laser_m, f, flexure_n_per_m, laser_delay_samples),
                 "k_surface": None, "k_peak": None, "k_detection": None, "force_noise_n": None}
    contact, rupture = event_time(events, "contact"), event_time(events, "rupture")
    k_det = out["k_detection"] = None if rupture is None else int(np.searchsorted(t, rupture - 1e-12))
    if contact is not None:
        k_c = int(np.searchsorted(t, contact - 1e-12))
        quiet = f[:k_c]
        if quiet.size >= MIN_QUIET_READINGS and np.isfinite(quiet).all():
            sigma = out["force_noise_n"] = force_noise_n(quiet)
            within = np.flatnonzero(np.abs(f[:k_c + 1]) <= ONSET_SIGMAS * sigma)
            if within.size and k_det is not None and k_det > within[-1]:
                out["k_surface"] = k_s = int(within[-1])
                out["k_peak"] = k_s + int(np.nanargmax(f[k_s:k_det + 1]))
    return out


def simulated_harm(rig, puncture) -> dict:
    """The same two figures by the simulator's truth, for the puncture that just ended on the simulated
    rig ``rig`` (:class:`~cellpuncture.hardware.backends.sim.PunctureSimRig`; SI, ``None`` where they do
    not apply), by :func:`~cellpuncture.puncture.measure.measure`'s definitions: ``deformation_m``, the
    tip where the chorion tore less its surface (``None``: it did not tear), and ``tip_overshoot_m``, the
    most the tip went past the stage at the rupture's detection plus the target depth from the
    detection on (``None``: no detection).
    """
    t = puncture["t"]
    x, tip = rig.truth(puncture["t_reading"])
    plant = rig.plant
    out: dict = {"deformation_m": None, "tip_overshoot_m": None}
    if plant.torn_at_s >= 0.0:
        out["deformation_m"] = float(plant.tip_at_tear_m - plant.surface_m)
    rupture = event_time(puncture.events, "rupture")
    if rupture is not None:
        k_det = int(np.searchsorted(t, rupture - 1e-12))
        if k_det < t.size and np.isfinite(x[k_det]):
            out["tip_overshoot_m"] = max(0.0, float(np.nanmax(tip[k_det:]) - x[k_det] - puncture.target_depth_m))
    return out


__all__ = ["needle_tip", "stage_m", "force_noise_n", "rig_harm", "loading", "simulated_harm", "ONSET_SIGMAS",
           "MIN_QUIET_READINGS"]
