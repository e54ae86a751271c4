"""Chapter 8: the adaptive weight factor, on its own under a noisy force and through a puncture.

:func:`weight_study` (Figs 8.4-8.5): the three weight laws driven by a noisy
contact force of known course, with no plant, as the book simulates (8.4) --
a ramp from rest that crosses the threshold, Gaussian noise, and a sudden drop
at the tear.  Each law runs through the supervisor's own compiled
:func:`~cellpuncture.puncture.supervisor.weight_step`: (8.4) integrates
``kf (fe - fp2f)``; the hard switch and the fixed-rate blend act on each
reading's side of the threshold.  For each: how far noise alone raised the
weight before the force truly crossed the threshold, how many times the
weight crossed 0.5 (chatter), how long it took to reach 1 after the crossing
and to fall to 0 after the tear, and its largest change in a sample.
Without noise (8.4) has closed forms, which the tests check: on a ramp of
slope ``r`` it reaches 1 ``sqrt(2 / (kf r))`` after the crossing, and after
the tear it falls in ``1 / (kf fp2f)``.

:func:`reproduce` (Figs 8.7-8.8): one gastrula embryo (the book's 92 mN)
punctured in each mode on the same seed; for each: the switching times
(contact, rupture detected, weight back at 0), the rupture force and
detection delay, the largest force and voltage steps through the switch in
and the switch out (the tear itself excluded), deformation and overshoot.
Figures (``--out``): the weight study and its zoom, and weight factor,
measured and desired force, and stage against time for the hybrid run.
"""

from __future__ import annotations

from pathlib import Path

import numba as nb
import numpy as np

from ..core.errors import ConfigError
from ..plant.contact import embryo
from ..plant.sensors import ForceSensorParams
from ..puncture.campaign import puncture_one
from ..puncture.supervisor import MODES, PunctureSettings, weight_step
from ..sim.conditions import get_conditions

STUDY_LAWS = ("hybrid", "hard-switch", "force")
"""The weight laws of the study: (8.4), the threshold, the fixed-rate blend (:data:`MODES` names)."""


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _weights(f, mode, kf, fp2f, blend, dt):
    """The weight law ``mode`` driven by the force readings ``f`` [N], from 0; one weight a sample."""
    rho = np.empty(f.size)
    r = 0.0
    for k in range(f.size):
        # (8.4) is the integral law itself (the supervisor's contact stage throughout); the
        # threshold laws see each reading's side of the threshold as the stage
        stage = 1 if (mode == 0.0 or f[k] > fp2f) else 0
        r = weight_step(mode, stage, r, f[k], kf, fp2f, blend, 0.0, 0.0, dt)
        rho[k] = r
    return rho


def study_force(dt: float, *, noise_n: float, seed: int, rate_n_per_s: float = 0.1, start_s: float = 0.1,
                rupture_n: float = 0.092, drop_s: float = 0.5e-3, after_s: float = 0.1) -> tuple:
    """The study's contact force: rest, a ramp of ``rate_n_per_s`` from ``start_s`` to the
    rupture force, a linear drop over ``drop_s``, rest again; plus white Gaussian noise of
    ``noise_n`` [N] at every sample.  Returns ``(t, f_noisy, f_clean, t_tear)`` (SI)."""
    t_tear = start_s + rupture_n / rate_n_per_s
    t = np.arange(0.0, t_tear + after_s, dt)
    clean = np.clip((t - start_s) * rate_n_per_s, 0.0, None)
    clean = np.where(t < t_tear, clean, rupture_n * np.clip(1.0 - (t - t_tear) / drop_s, 0.0, 1.0))
    noisy = clean + noise_n * np.random.default_rng(seed).standard_normal(t.size)
    return t, noisy, clean, t_tear


def weight_study(*, conditions: str = "sim", noise_n: float = 2e-3, seed: int = 0,
                 settings: PunctureSettings = PunctureSettings()) -> dict:
    """The weight laws under a noisy contact force (Figs 8.4-8.5).

    Parameters
    ----------
    conditions : str
        ``sim`` or ``hil``: the step (0.1 or 1 ms).
    noise_n : float
        Standard deviation of the force noise [N], >= 0; default 2 mN, 40 % of our 5 mN
        threshold (the book "amplified" its force to show the effect; our sensor's own noise is
        0.05 mN).
    seed : int
        Seed of the noise.
    settings : PunctureSettings
        Threshold, ``kf`` and the blend's rate (the supervisor's).

    Returns
    -------
    dict
        ``{"dt_s", "noise_mN", "threshold_mN", "t_cross_s", "t_tear_s", "noise_crossings",
        "laws": {law: {...}}, "series": {...}}`` (``series``: the force and weights, SI, for the
        figures; left out of ``reproduce``'s JSON).
    """
    if not (noise_n >= 0.0 and np.isfinite(noise_n)):
        raise ConfigError(f"noise_n = {noise_n!r} N is out of range (valid: >= 0)")
    dt = get_conditions(conditions).dt_s
    fp2f, kf = settings.switch_force_n, settings.weight_gain
    t, f, clean, t_tear = study_force(dt, noise_n=noise_n, seed=seed)
    t_cross = float(t[np.argmax(clean > fp2f)])
    above = f > fp2f
    laws, series = {}, {"t": t, "f": f, "f_clean": clean}
    for law in STUDY_LAWS:
        rho = _weights(f, MODES[law], kf, fp2f, settings.blend_rate_per_s, dt)
        series[law] = rho
        before = t < t_cross
        high = rho > 0.5
        ups = np.nonzero(high[1:] & ~high[:-1])[0] + 1
        full = np.nonzero((t >= t_cross) & (t < t_tear) & (rho >= 0.99))[0]
        # released: the first sample after the tear with the weight at or below 0.01; then how
        # far noise raises it again (the pure (8.4) may re-engage; the supervisor does not let it)
        free = np.nonzero((t >= t_tear) & (rho <= 0.01))[0]
        laws[law] = {"max_rho_before_crossing": float(rho[before].max()) if before.any() else 0.0,
                     "false_engagements": int(np.sum(t[ups] < t_cross)),
                     "crossings_of_half": int(ups.size + np.sum(~high[1:] & high[:-1])),
                     "engaged_after_s": float(t[full[0]] - t_cross) if full.size else None,
                     "released_after_s": float(t[free[0]] - t_tear) if free.size else None,
                     "max_rho_after_release": float(rho[free[0]:].max()) if free.size else None,
                     "max_step": float(np.max(np.abs(np.diff(rho))))}
    return {"conditions": conditions, "dt_s": dt, "noise_mN": noise_n * 1e3, "threshold_mN": fp2f * 1e3,
            "kf": kf, "t_cross_s": t_cross, "t_tear_s": float(t_tear),
            "noise_crossings": int(np.sum(above[1:] != above[:-1])), "laws": laws, "series": series}


def reproduce(*, conditions: str = "sim", seed: int = 0, out: str | Path | None = None) -> dict:
    """Run every mode on the mean gastrula; return ``{"test": "hybrid", "rows": [...]}``."""
    emb = embryo("gastrula")
    rows, hybrid_run = [], None
    for mode in MODES:
        r = puncture_one(emb, settings=PunctureSettings(mode=mode), conditions=conditions, seed=seed)
        m = r.metrics
        ev = {e["reason"]: e["t_s"] for e in r.events}
        rho = r.run["rho"]
        t = r.run["t"]
        k_det = np.searchsorted(t, ev.get("rupture", t[-1]))
        back = np.nonzero(rho[k_det:] <= 1e-3)[0]
        row = r.row()  # the campaign's per-embryo figures, in the units of the edge
        rows.append({"mode": mode, "outcome": r.outcome, "contact_s": ev.get("contact"),
                     "rupture_detected_s": ev.get("rupture"),
                     "weight_back_at_0_s": float(t[k_det + back[0]]) if back.size else None,
                     **{k: row[k] for k in ("rupture_force_mN", "peak_force_mN", "detection_delay_ms")},
                     "switch_in_force_step_mN": m["switch_in_force_step_n"] * 1e3,
                     "switch_out_force_step_mN": m["switch_out_force_step_n"] * 1e3,
                     "switch_in_voltage_step_v": m["switch_in_voltage_step_v"],
                     "switch_out_voltage_step_v": m["switch_out_voltage_step_v"],
                     **{k: row[k] for k in ("deformation_um", "overshoot_um", "tip_overshoot_um",
                                            "puncture_time_s")}})
        if mode == "hybrid":
            hybrid_run = r
    # the weight laws at our sensor's own noise and at 2 mN (40 % of the threshold), as the book
    # "amplified" its force to show the effect; the figures from the latter
    studies = [weight_study(conditions=conditions, seed=seed, noise_n=n)
               for n in (ForceSensorParams().noise_n, 2e-3)]
    series = [st.pop("series") for st in studies]
    res = {"test": "hybrid", "conditions": conditions, "embryo": emb.to_dict(), "rows": rows,
           "weight_study": studies}
    if out is not None:
        from ..reports.plots import plot_puncture, plot_weight_study
        res["figures"] = [*(str(p) for p in plot_weight_study(studies[-1], series[-1], Path(out))),
                          str(plot_puncture(hybrid_run, Path(out) / "hybrid.png", title="hybrid puncture"))]
    return res
