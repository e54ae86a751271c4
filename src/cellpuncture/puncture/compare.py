"""The same seeded campaign in several supervisor modes, embryo against embryo.

Every mode punctures the same embryos (drawn from the campaign's seed) with the
same noise seeds, so each embryo's figures pair across modes: the difference of
two modes is taken per embryo and summarized by its mean and a 95 % confidence
interval (Student's t on the paired differences), which says whether a
difference is resolved by the campaign or lies within the embryo-to-embryo
scatter.

The chorion's deformation at rupture has a closed form in the contact model
(8.5): the chorion tears where ``k d + c v`` reaches the rupture force, so::

    d = (f_rupture - c v) / k

and the only thing a controller changes about it is the tip's speed ``v`` into
the chorion at the tear.  For a pair of modes on one embryo the difference is
``-c (v_a - v_b) / k``; :func:`compare_modes` reports it, from the measured
speeds, beside the measured difference.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import stats

from ..core.errors import ConfigError
from ..core.stats import check_confidence, paired_rates
from .campaign import CampaignSpec, run_campaign

PAIRED = ("deformation_um", "speed_at_rupture_um_per_s", "overshoot_um", "tip_overshoot_um", "peak_force_mN",
          "max_voltage_step_v", "switch_share_step_v", "way_out_step_v", "cycle_s")
"""Per-embryo figures (:meth:`~cellpuncture.puncture.campaign.PunctureResult.row`) compared in pairs."""


def paired_difference(a: list, b: list, confidence: float = 0.95) -> dict:
    """Mean of the paired differences ``a - b`` over the embryos where both are known.

    Parameters
    ----------
    a, b : list of float or None
        One figure per embryo under two modes (``None``: not measured, e.g. no rupture).
    confidence : float
        Level of the two-sided interval, in (0, 1).

    Returns
    -------
    dict
        ``n``, ``mean_a``, ``mean_b``, ``mean_diff``, ``ci`` (the interval of the mean
        difference, ``None`` below two pairs), ``relative`` (``mean_diff / |mean_b|``, ``None``
        where ``mean_b`` is 0) and ``verdict``: ``less`` or ``more`` where the interval lies
        wholly below or above 0, else ``not resolved``.
    """
    if len(a) != len(b):
        raise ConfigError(f"paired figures: {len(a)} against {len(b)} embryos (valid: the same embryos)")
    check_confidence(confidence)
    pairs = np.array([(x, y) for x, y in zip(a, b) if x is not None and y is not None], float).reshape(-1, 2)
    n = int(pairs.shape[0])
    if n == 0:
        return {"n": 0, "mean_a": None, "mean_b": None, "mean_diff": None, "ci": None, "relative": None,
                "verdict": "not resolved"}
    d = pairs[:, 0] - pairs[:, 1]
    mean = float(d.mean())
    ci = None
    verdict = "not resolved"
    if n >= 2:
        half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1) * d.std(ddof=1) / np.sqrt(n))
        ci = [mean - half, mean + half]
        if ci[1] < 0.0:
            verdict = "less"
        elif ci[0] > 0.0:
            verdict = "more"
    mb = float(pairs[:, 1].mean())
    return {"n": n, "mean_a": float(pairs[:, 0].mean()), "mean_b": mb, "mean_diff": mean, "ci": ci,
            "relative": mean / abs(mb) if mb != 0.0 else None, "verdict": verdict}


def _deformation_from_speeds(res_a: dict, res_b: dict) -> float | None:
    """Mean of ``-c (v_a - v_b) / k`` over the embryos torn in both modes [um]: the deformation
    difference that (8.5) predicts from the tip's measured speeds at the tear."""
    out = []
    for ra, rb in zip(res_a["results"], res_b["results"]):
        va, vb = ra.metrics["speed_at_rupture_m_per_s"], rb.metrics["speed_at_rupture_m_per_s"]
        if va is None or vb is None:
            continue
        e = ra.embryo
        out.append(-e.damping_ns_per_m * (va - vb) / e.stiffness_n_per_m)
    return float(np.mean(out)) * 1e6 if out else None


def compare_modes(spec: CampaignSpec, against: list[str], *, workers: int | None = None,
                  scheduler: str | None = None) -> dict:
    """Run ``spec`` in its own mode and in each mode of ``against``; pair the embryos.

    Parameters
    ----------
    spec : CampaignSpec
        The campaign; its ``mode`` is the one compared (the other modes run with the same
        settings, but the book's way out after the rupture: ``way_out="blend"``).
    against : list of str
        Modes to compare it with (each different from ``spec.mode``).
    workers, scheduler
        As :func:`~cellpuncture.puncture.campaign.run_campaign`.

    Returns
    -------
    dict
        ``mode``, ``summaries`` (mode -> campaign summary), ``paired`` (other mode -> figure ->
        :func:`paired_difference` of ``spec.mode`` minus the other; the deformation's also carries
        ``predicted_from_speeds``, the difference [um] (8.5) predicts from the tip's speeds),
        ``paired_outcomes`` (other mode -> ``done`` / ``survived`` ->
        :func:`~cellpuncture.core.stats.paired_rates` of ``spec.mode`` against the other),
        ``campaigns`` (mode -> :func:`run_campaign`'s result, for writing files).

    Raises
    ------
    ConfigError
        For an invalid spec, an unknown or repeated mode, or no mode to compare with.
    """
    from .supervisor import MODES

    resolved = spec.resolve()  # each file read once, for every mode's campaign
    if not against:
        raise ConfigError(f"--compare is empty (valid: one or more of {', '.join(MODES)}, comma-separated)")
    for m in against:
        if m not in MODES:
            raise ConfigError(f"--compare mode {m!r} is not valid (valid: {', '.join(MODES)})")
        if m == spec.mode:
            raise ConfigError(f"--compare mode {m!r} is the campaign's own --mode (valid: another mode)")
    if len(set(against)) != len(against):
        raise ConfigError(f"--compare = {','.join(against)!r} repeats a mode (valid: each mode once)")
    # the modes compared against take the book's way out after the rupture (a ``way_out`` of
    # ``lq`` is the compared campaign's own law, not the other modes')
    campaigns = {m: run_campaign(spec if m == spec.mode else
                                 replace(spec, mode=m, way_out="blend", way_out_slew_v_per_s=None,
                                         way_out_rate_v_per_s=None, way_out_plan="stage"),
                                 workers=workers, scheduler=scheduler, resolved=resolved)
                 for m in (spec.mode, *against)}
    base = campaigns[spec.mode]
    paired, outcomes = {}, {}
    for m in against:
        other = campaigns[m]
        fig = {k: paired_difference([r[k] for r in base["embryos"]], [r[k] for r in other["embryos"]])
               for k in PAIRED}
        fig["deformation_um"]["predicted_from_speeds"] = _deformation_from_speeds(base, other)
        paired[m] = fig
        outcomes[m] = {"done": paired_rates([r["outcome"] == "done" for r in base["embryos"]],
                                            [r["outcome"] == "done" for r in other["embryos"]]),
                       "survived": paired_rates([r["survived"] for r in base["embryos"]],
                                                [r["survived"] for r in other["embryos"]])}
    return {"mode": spec.mode, "summaries": {m: c["summary"] for m, c in campaigns.items()}, "paired": paired,
            "paired_outcomes": outcomes, "campaigns": campaigns}


__all__ = ["compare_modes", "paired_difference", "PAIRED"]
