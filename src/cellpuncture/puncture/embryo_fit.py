"""A lab's own embryos, identified from its rig's punctures: each chorion's rupture force and stiffness, and
the embryo file (:class:`~cellpuncture.plant.contact.EmbryoModel`) they make, for the simulator to draw from.

Per puncture (a rig's log: the laser, the tared force, the transitions), with the needle's tip estimated
as :mod:`~cellpuncture.puncture.rig_estimate` does (the stage, its laser's delay undone, less the
flexure's deflection) and the chorion's surface where the force left its noise:

* **rupture force**: the largest force from the surface until the rupture's detection;
* **stiffness**: the least-squares slope of the force against the tip's way into the chorion over
  the readings between :data:`LOADING_BAND` of that peak, before it (the contact's spring of (8.5); its
  damping, ``c y'``, is some 0.06 mN at the approach's 200 um/s, below the sensor's noise, and is not
  identified: the file keeps the base model's);
* **deformation at the tear**: :func:`~cellpuncture.puncture.rig_estimate.rig_harm`'s.

Per stage, as the embryo file draws them (lognormal, :meth:`~cellpuncture.plant.contact.EmbryoModel.draw`):
the median of each is the geometric mean of the punctures', and the two spreads (common to every stage
in the file) are the standard deviations of their logarithms about their stage's mean, pooled over the
stages fitted.  A stage needs :data:`MIN_PUNCTURES` punctures that tore.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..core.errors import ConfigError
from ..plant.contact import EmbryoModel
from .rig_estimate import loading

LOADING_BAND = (0.2, 0.9)
"""The stiffness is fitted over the readings between these fractions of the rupture force."""
MIN_LOADING_READINGS = 5
"""Fewer readings in the band: no stiffness (a tear too fast for the loop)."""
MIN_PUNCTURES = 3
"""A stage is fitted from at least this many punctures that tore (the spread needs two)."""


@dataclass(frozen=True)
class Chorion:
    """One chorion as a rig measured it (SI): ``rupture_force_n``, ``stiffness_n_per_m``,
    ``deformation_m`` (at the tear), ``loading_readings`` (the stiffness' readings), ``source``, and
    ``row_stage``, the stage its record says the row was (a simulated row's ``--stage``; ``None``: a rig's,
    which does not know)."""

    rupture_force_n: float
    stiffness_n_per_m: float
    deformation_m: float
    loading_readings: int
    source: str = ""
    row_stage: str | None = None


def chorion_of(t: np.ndarray, laser_m: np.ndarray, force_n: np.ndarray, events: list, *, flexure_n_per_m: float,
               laser_delay_samples: int, source: str = "") -> Chorion | None:
    """The chorion one puncture's log measures (``None``: no contact and rupture detected, no quiet approach
    to find the surface by, or too few readings to fit the stiffness over).

    Parameters
    ----------
    t, laser_m, force_n : ndarray
        The puncture's periods [s], laser [m] and tared force [N] (from the approach's start).
    events : list of dict
        Its transitions (``contact``, ``rupture``).
    flexure_n_per_m : float
        The force sensor's flexure stiffness [N/m].
    laser_delay_samples : int
        The laser's delay [samples].
    source : str
        What the log came from (for the report).
    """
    ld = loading(t, laser_m, force_n, events, flexure_n_per_m=flexure_n_per_m, laser_delay_samples=laser_delay_samples)
    k_s, k_peak = ld["k_surface"], ld["k_peak"]
    if k_s is None:
        return None
    f = np.asarray(force_n, float)
    depth = ld["tip"] - ld["tip"][k_s]
    peak = float(f[k_peak])
    lo, hi = LOADING_BAND
    band = np.flatnonzero((f[:k_peak + 1] >= lo * peak) & (f[:k_peak + 1] <= hi * peak) & (depth[:k_peak + 1] > 0))
    if band.size < MIN_LOADING_READINGS:
        return None
    slope = float(np.polyfit(depth[band], f[band], 1)[0])
    if not slope > 0.0:
        return None
    return Chorion(peak, slope, float(depth[k_peak]), int(band.size), source)


def record_chorion(path: str | Path, *, flexure_n_per_m: float | None = None,
                   laser_delay_samples: int | None = None) -> Chorion | None:
    """The chorion of a rig puncture's record (``rig_puncture*.h5``; its approach on, the lead-in left
    out), with the flexure and the laser's delay its summary records, or those given (a record written
    before stop 38 records neither: given, or 10 N/mm and 1 sample).

    Raises
    ------
    ConfigError
        One line for a file that is not a rig puncture's record.
    """
    import json

    from ..records import read_record

    p = Path(path)
    try:
        sig, _, attrs = read_record(p)
        summary = json.loads(attrs.get("summary", "{}")) if isinstance(attrs.get("summary"), str) else {}
        events = attrs["config"].get("events", [])
        t, y, f = sig["t"], sig["y"], sig["f"]
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ConfigError(f"{p}: not a rig puncture's record ({type(exc).__name__}: {exc}; valid: a record of "
                          f"'rig puncture --out')") from None
    k = flexure_n_per_m if flexure_n_per_m is not None else summary.get("flexure_N_per_mm", 10.0) * 1e3
    d = laser_delay_samples if laser_delay_samples is not None else summary.get("laser_delay_samples", 1)
    keep = t >= 0.0  # the approach on (the lead-in's periods come first, at t < 0)
    c = chorion_of(t[keep], y[keep], f[keep], events, flexure_n_per_m=float(k), laser_delay_samples=int(d),
                   source=str(p))
    return None if c is None else replace(c, row_stage=attrs["config"].get("stage"))


TRACE_COLUMNS = ("t", "f_mN", "y_um")
"""A trace from any rig (CSV columns, or MATLAB variables): time [s], force [mN], stage position [um]."""


def trace_chorion(path: str | Path, *, flexure_n_per_m: float, laser_delay_samples: int = 0,
                  settings=None) -> Chorion | None:
    """The chorion of a trace from any rig (a CSV with columns ``t, f_mN, y_um`` or a ``.mat`` with those
    variables: one puncture, the approach first): the contact and the rupture found by the supervisor's
    own rule (:func:`~cellpuncture.puncture.detection.detect_rupture`, the stage's position its drop
    gate's; ``settings``: :class:`~cellpuncture.puncture.supervisor.PunctureSettings`, default its own),
    the force tared by its median over the readings before the contact.

    Raises
    ------
    ConfigError
        One line for an unreadable file or one without the columns.
    """
    from ..core.files import read_columns
    from .detection import detect_rupture
    from .supervisor import PunctureSettings

    arr = read_columns(path, TRACE_COLUMNS, min_rows=2)
    t, f, y = arr[:, 0], arr[:, 1] * 1e-3, arr[:, 2] * 1e-6
    st = replace(PunctureSettings() if settings is None else settings, drop_gate_stiffness_n_per_m=flexure_n_per_m)
    found = detect_rupture(t, f, st, source=str(path), y_m=y)
    if found.contact_s is None or found.rupture_s is None:
        return None
    k_c = int(np.searchsorted(t, found.contact_s - 1e-12))
    if k_c >= MIN_LOADING_READINGS:
        f = f - float(np.median(f[:k_c]))
    events = [{"t_s": found.contact_s, "reason": "contact"}, {"t_s": found.rupture_s, "reason": "rupture"}]
    return chorion_of(t, y, f, events, flexure_n_per_m=flexure_n_per_m, laser_delay_samples=laser_delay_samples,
                      source=str(path))


def fit_embryos(chorions: dict[str, list[Chorion]], base: EmbryoModel) -> EmbryoModel:
    """The embryo model of these stages' chorions: each stage's medians (geometric means), the two spreads
    pooled over them; the base model's other stages, each stage's damping (the base's, or 0.3 N s/m for a
    new stage) and the common fields kept.

    Raises
    ------
    ConfigError
        For a stage named ``mixed`` or with fewer than :data:`MIN_PUNCTURES` chorions.
    """
    if not chorions:
        raise ConfigError("no stage to fit (valid: one or more --row STAGE=PATH)")
    stages = dict(base.stages)
    dev_f: list[float] = []
    dev_k: list[float] = []
    for name, cs in chorions.items():
        if name == "mixed":
            raise ConfigError("stage 'mixed' is reserved (it draws from every stage; valid: one stage per --row)")
        if len(cs) < MIN_PUNCTURES:
            raise ConfigError(f"stage {name!r}: {len(cs)} punctures that tore and were measured (valid: at least "
                              f"{MIN_PUNCTURES}, for the spread)")
        lf = np.log([c.rupture_force_n for c in cs])
        lk = np.log([c.stiffness_n_per_m for c in cs])
        damping = base.stages[name][2] if name in base.stages else 0.3
        stages[name] = (float(np.exp(lf.mean())), float(np.exp(lk.mean())), damping)
        dev_f += list(lf - lf.mean())
        dev_k += list(lk - lk.mean())
    dof = len(dev_f) - len(chorions)
    cv_f = float(np.sqrt(np.sum(np.square(dev_f)) / dof))
    cv_k = float(np.sqrt(np.sum(np.square(dev_k)) / dof))
    return replace(base, stages=stages, rupture_cv=min(cv_f, 1.0), stiffness_cv=min(cv_k, 1.0),
                   source="fitted")


__all__ = ["Chorion", "chorion_of", "record_chorion", "trace_chorion", "fit_embryos", "TRACE_COLUMNS", "LOADING_BAND",
           "MIN_PUNCTURES", "MIN_LOADING_READINGS"]
