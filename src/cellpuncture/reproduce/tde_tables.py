"""Tables 5.1, 5.2, 6.2 and the semi-physical comparison of §6.4: the TDE controllers, ours beside the book's.

Every table runs on the default plant (``book-ch3-lightly-damped``) and on the
book's printed one (``book-ch3``, whose damping makes the TDE's sampled
acceleration meaningless; see ``EQUATIONS.md``), each controller built on the
true plant as its nominal model.  Each is run with the state from the robust
exact differentiator on the residual of the nominal model with hysteresis
(``red``, the default) and of its linear part (``red-linear``), and, in the
simulation tables (``sim``), with the simulator's exact derivatives
(``exact``); see :mod:`~cellpuncture.control.tde`.  The ``red`` state also runs
at the book's TDE delay and with our hysteresis model in the model-based laws.

References (the book's do not fit the 0-120 V amplifier; see
:func:`~cellpuncture.sim.references.sine_slow`): the 0.5 Hz sine 10-100 um
for Tables 5.1 and 6.2, the 50 um/s triangle 10-100 um for Table 5.2 and §6.4.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..control import make_controller
from ..control.tde import P_MB, tde_error_v
from ..core.config import resolve_plant
from ..plant.catalogue import DEFAULT_PLANT
from ..sim.batch import Job, run_batch
from ..sim.conditions import get_conditions
from ..sim.references import PiecewiseLinear, Reference, sine_slow, triangle_slow

MODEL_FREE = ("wang", "mf-fntsm", "jin", "hsia")


@dataclass(frozen=True)
class TableSpec:
    """One book table: controllers, reference, conditions and the book's figures (um)."""

    table: str
    controllers: tuple[str, ...]
    proposed: str
    reference: str
    conditions: str
    book: dict  # controller -> (rmse um, max error um) or None where the book gives no number
    note: str
    book_tde_mv: dict | None = None  # controller -> the book's TDE error [mV], where it prints one


SPECS = {
    "5.1": TableSpec("5.1", ("mf-fntsm", "mb-fntsm", "wang", "fontsm-tde"), "fontsm-tde", "sine-slow",
                     "sim", {"mf-fntsm": (4.91e-4, 8.66e-4), "mb-fntsm": (1.02e-4, 5.22e-4),
                             "wang": (1.58e-4, 4.53e-4), "fontsm-tde": (1.11e-4, 2.36e-4)},
                     "book: y = 50 + 50 sin(pi t - pi/2) um; ours 55 + 45 sin(pi t - pi/2) um"),
    "5.2": TableSpec("5.2", ("mf-fntsm", "mb-fntsm", "wang", "fontsm-tde"), "fontsm-tde", "triangle-slow",
                     "hil", {"mf-fntsm": (0.077, 0.532), "mb-fntsm": (0.057, 0.294),
                             "wang": (0.093, 0.298), "fontsm-tde": (0.041, 0.204)},
                     "book: xPC Target rig, triangle of Fig. 5.9; ours 10-100 um at 50 um/s"),
    "6.2": TableSpec("6.2", ("fpid-tde", "fpd-tde", "jin", "hsia"), "fpid-tde", "sine-slow",
                     "sim", {"fpid-tde": (2.2e-5, 0.031), "fpd-tde": (4.6e-5, 0.101),
                             "jin": (2.2e-5, 0.031), "hsia": (7.7e-5, 1.062)},
                     "book: 100 um, 0.5 Hz sine; ours 55 + 45 sin(pi t - pi/2) um",
                     {"fpid-tde": 3.0, "jin": 10.0}),
    "6.2-hil": TableSpec("6.2-hil", ("fpid-tde", "fpd-tde", "jin", "hsia"), "fpid-tde", "triangle-slow",
                         "hil", {"fpid-tde": None, "fpd-tde": None, "jin": None, "hsia": None},
                         "book (§6.4, no table): FPID-TDE most accurate, Jin's and Hsia's worst, "
                         "error peaks at the corners; ours 10-100 um at 50 um/s"),
}


def _reference(name: str) -> Reference:
    return {"sine-slow": sine_slow, "triangle-slow": triangle_slow}[name]()


CORNER_S = 0.1
"""Half-width [s] of the window around each of a triangle's corners in :func:`corner_split`."""

RAMP_S = 0.4
"""Least distance [s] from every vertex of the samples :func:`corner_split` counts as mid-ramp."""


def corner_split(t: np.ndarray, error: np.ndarray, ref: Reference) -> tuple[float, float] | None:
    """RMS error [m] within :data:`CORNER_S` of a piecewise-linear reference's interior corners,
    and more than :data:`RAMP_S` from every vertex (mid-ramp); ``None`` for other references.

    §6.4 says Jin's and Hsia's errors "increase at the turning point" of the triangle while
    FPID-TDE's and FPD-TDE's "do not fluctuate evidently"; these two figures measure that.
    """
    if not isinstance(ref, PiecewiseLinear):
        return None
    knots = np.asarray(ref.times_s, float)
    inner = knots[1:-1]
    if inner.size == 0:
        return None
    near = np.min(np.abs(t[:, None] - inner[None, :]), axis=1) < CORNER_S
    mid = np.min(np.abs(t[:, None] - knots[None, :]), axis=1) > RAMP_S
    return float(np.sqrt(np.mean(error[near] ** 2))), float(np.sqrt(np.mean(error[mid] ** 2)))


BOOK_TDE_DELAY = 1
"""The book's TDE delay: (6.4) at its minimum, one sampling period (:mod:`~cellpuncture.control.tde`)."""


def reproduce(table: str, *, plants: tuple[str, ...] = (DEFAULT_PLANT, "book-ch3"),
              conditions: str | None = None, seeds: tuple[int, ...] | None = None,
              out: str | Path | None = None) -> dict:
    """Run one table; return ``{"table", "conditions", "reference", "rows", "checks"}``.

    Each row: ``controller, plant, derivatives, tde_delay, hysteresis_model, rmse_um,
    max_error_um, rmse_um_sd, tde_error_max_mv, tde_error_rms_mv, u_max_v,
    completed, book_rmse_um, book_max_error_um, book_tde_error_mv,
    corner_rmse_um, ramp_rmse_um`` (:func:`corner_split`; ``None`` on the sine), the
    figures the means over ``seeds`` (the sensor noise; default one seed for
    ``sim``, which has none, and five for ``hil``) and ``rmse_um_sd`` their
    spread.  Every state source runs at our TDE delay (``tde_delay`` 0, the
    default); the ``red`` state also at the book's (:data:`BOOK_TDE_DELAY`),
    with the same gains, and at both delays with our hysteresis model in the
    model-based laws (``hysteresis_model`` true; :mod:`~cellpuncture.control.tde`; the model-free
    laws have no model and are the same as without it).  ``conditions``
    overrides the table's own preset.
    With ``out``, figures of the error, the TDE error and the parts of the
    control law (first seed) are written as PNG, one per plant, derivative
    source, delay and law.
    """
    spec = SPECS[table]
    cond = get_conditions(conditions or spec.conditions)
    derivs = ("red", "red-linear", "exact") if cond.name == "sim" else ("red", "red-linear")
    # (state source, TDE delay, hysteresis model in the law)
    variants = ([(dv, 0, False) for dv in derivs]
                + [("red", BOOK_TDE_DELAY, False), ("red", 0, True), ("red", BOOK_TDE_DELAY, True)])
    if seeds is None:
        seeds = (0,) if cond.noise_m == 0 else (0, 1, 2, 3, 4)
    ref = _reference(spec.reference)
    jobs, keys = [], []
    for pname in plants:
        model = resolve_plant(pname)
        true_plant = cond.apply(model)
        for dv, lag, hm in variants:
            for c in spec.controllers:
                for sd in seeds:
                    ctrl = make_controller(c, model, conditions=cond.name, derivatives=dv, tde_delay=lag,
                                           hysteresis_model=hm)
                    jobs.append(Job(ctrl, ref, true_plant, {"dt": cond.dt_s, "model": model, "seed": sd}))
                    keys.append((pname, dv, lag, hm, c, ctrl, model, true_plant))
    done = run_batch(jobs)
    rows, runs = [], []
    skip = max(1, int(0.05 / cond.dt_s))  # the first 50 ms: the differentiator converging
    for i in range(0, len(jobs), len(seeds)):
        pname, dv, lag, hm, c, ctrl, model, true_plant = keys[i]
        group = done[i:i + len(seeds)]
        summ = [r.summary() for r in group]
        te = [tde_error_v(r.signals, true_plant, model, model_free=c in MODEL_FREE,
                          mb=float(ctrl.params[P_MB])) for r in group]
        rmse = np.array([x["rmse_m"] for x in summ]) * 1e6
        split = [corner_split(r.t, r.error, ref) for r in group]
        book = spec.book[c]
        rows.append({"controller": c, "plant": pname, "derivatives": dv, "tde_delay": lag,
                     "hysteresis_model": hm, "reference": ref.name,
                     "rmse_um": float(rmse.mean()), "rmse_um_sd": float(rmse.std()),
                     "max_error_um": float(np.mean([x["max_error_m"] for x in summ])) * 1e6,
                     "tde_error_max_mv": float(np.mean([np.nanmax(np.abs(e[skip:])) for e in te])) * 1e3,
                     "tde_error_rms_mv": float(np.mean([np.sqrt(np.nanmean(e[skip:] ** 2)) for e in te])) * 1e3,
                     "u_max_v": float(max(x["u_max_v"] for x in summ)),
                     "completed": all(r.completed for r in group), "seeds": list(seeds),
                     "book_rmse_um": None if book is None else book[0],
                     "book_max_error_um": None if book is None else book[1],
                     "book_tde_error_mv": (spec.book_tde_mv or {}).get(c),
                     "corner_rmse_um": None if split[0] is None else float(np.mean([x[0] for x in split])) * 1e6,
                     "ramp_rmse_um": None if split[0] is None else float(np.mean([x[1] for x in split])) * 1e6})
        runs.append((pname, dv, lag, hm, c, group[0], te[0]))
    result = {"table": table, "conditions": cond.name, "conditions_detail": cond.to_dict(),
              "reference": ref.name, "note": spec.note, "book_tde_delay": BOOK_TDE_DELAY, "rows": rows,
              "checks": checks(spec, rows)}
    if table == "6.2-hil":
        result["inertia_sweep"] = inertia_sweep(plants[0], cond.name, seeds)
    if out is not None:
        from ..reports.plots import plot_tde_table
        result["figures"] = [str(p) for p in plot_tde_table(runs, spec, cond.name, Path(out))]
    return result


INERTIA_SCALES = (1.0, 0.5, 0.3, 0.2)
"""Fractions of the nominal inertia ``m/(k d)`` tried for Jin's law in :func:`inertia_sweep`."""


def inertia_sweep(plant: str, conditions: str, seeds: tuple[int, ...],
                  scales: tuple[float, ...] = INERTIA_SCALES) -> dict:
    """Jin's law on the §6.4 triangle at each fraction of the nominal inertia, beside FPD-TDE.

    The book reduces the model-free laws' inertia "to decrease the influence of noise" (§5.4)
    and prints no value; at our L = 0 and the full inertia Jin's law is FPID-TDE.  Returns
    ``{"plant", "derivatives": "red", "fpd_tde_rmse_um", "jin": [{"mb_scale", "rmse_um"}],
    "jin_worse_than_fpd_below"}``: the largest fraction tried at which Jin's law is the worse of
    the two (``None`` if none), i.e. where the book's order of the two begins.
    """
    from dataclasses import replace

    from ..control.fpid import make_fpid
    from ..control.gains import TDE_TUNING
    from ..control.tde import TDEOptions

    cond = get_conditions(conditions)
    model = resolve_plant(plant)
    true_plant = cond.apply(model)
    t = TDE_TUNING[cond.name]
    opts = TDEOptions("red", t.fpid_lipschitz, 2, 0, t.measurement_delay)
    ref = triangle_slow()
    laws = [("fpd-tde", 1.0)] + [("jin", sc) for sc in scales]
    jobs = [Job(make_fpid(name, model, replace(t.fpid, mb_scale=sc), opts), ref, true_plant,
                {"dt": cond.dt_s, "model": model, "seed": sd}) for name, sc in laws for sd in seeds]
    done = run_batch(jobs)
    n = len(seeds)
    rmse = [float(np.mean([r.summary()["rmse_m"] for r in done[i * n:(i + 1) * n]])) * 1e6
            for i in range(len(laws))]
    fpd = rmse[0]
    jin = [{"mb_scale": sc, "rmse_um": e} for (_, sc), e in zip(laws[1:], rmse[1:])]
    worse = [j["mb_scale"] for j in jin if j["rmse_um"] > fpd]
    return {"plant": plant, "derivatives": "red", "fpd_tde_rmse_um": fpd, "jin": jin,
            "jin_worse_than_fpd_below": max(worse) if worse else None}


TIE = 0.05
"""Two figures within 5 % of each other count as a tie when orders are compared."""


def _order(rows: list[dict], key: str) -> list[str]:
    return [r["controller"] for r in sorted(rows, key=lambda r: -r[key])]


def orders_agree(rows: list[dict], ours: str, book: str) -> bool:
    """Whether every pair the book separates (by more than :data:`TIE`) is in the same order in ours."""
    for i, a in enumerate(rows):
        for b in rows[i + 1:]:
            ba, bb = a[book], b[book]
            if abs(ba - bb) <= TIE * max(ba, bb):
                continue
            if (a[ours] - b[ours]) * (ba - bb) <= 0:
                return False
    return True


def checks(spec: TableSpec, rows: list[dict]) -> list[dict]:
    """Ranking and accuracy checks, per plant, derivative source, TDE delay and law (the
    book's, or with our hysteresis model: ``hysteresis_model``).

    For each group: our order worst to best by RMSE and by maximum error beside
    the book's (where it has numbers), whether they agree (:func:`orders_agree`:
    ties in the book, such as its equal FPID-TDE and Jin's, are not ranked),
    the proposed controller's RMSE against the book's (``ratio`` = ours / book),
    and the model-free laws' RMS TDE error over the model-based ones'
    (``tde_error_ratio_mf_mb``; Table 6.2: Jin's over FPID-TDE's, the book's
    "10 mV" over "3 mV").
    """
    out = []
    # the model-free laws' TDE error over the model-based ones' (RMS) is taken over the
    # controllers the book gives a TDE error for, where it gives any
    bk = spec.book_tde_mv or {}

    def key(r):
        return r["plant"], r["derivatives"], r["tde_delay"], r["hysteresis_model"]

    def pick(rs):
        return [r for r in rs if not bk or r["controller"] in bk]

    for plant, dv, lag, hm in sorted({key(r) for r in rows}):
        sel = [r for r in rows if key(r) == (plant, dv, lag, hm)]
        prop = next(r for r in sel if r["controller"] == spec.proposed)
        entry = {"plant": plant, "derivatives": dv, "tde_delay": lag, "hysteresis_model": hm,
                 "order_rmse": _order(sel, "rmse_um"), "order_max_error": _order(sel, "max_error_um"),
                 "proposed_rmse_um": prop["rmse_um"]}
        if all(r["book_rmse_um"] is not None for r in sel):
            entry["book_order_rmse"] = _order(sel, "book_rmse_um")
            entry["book_order_max_error"] = _order(sel, "book_max_error_um")
            entry["rmse_order_matches"] = orders_agree(sel, "rmse_um", "book_rmse_um")
            entry["max_error_order_matches"] = orders_agree(sel, "max_error_um", "book_max_error_um")
            entry["proposed_rmse_ratio"] = prop["rmse_um"] / prop["book_rmse_um"]
        mb = [r for r in sel if r["controller"] not in MODEL_FREE]
        mf = [r for r in sel if r["controller"] in MODEL_FREE]
        entry["model_based_beat_model_free_rmse"] = (max(r["rmse_um"] for r in mb)
                                                     < min(r["rmse_um"] for r in mf))
        entry["proposed_best_max_error"] = entry["order_max_error"][-1] == spec.proposed
        if all(r.get("corner_rmse_um") is not None for r in sel):
            # RMS error at the corners and mid-ramp [um] per law (§6.4's "turning points")
            entry["corner_ramp_rmse_um"] = {r["controller"]: [r["corner_rmse_um"], r["ramp_rmse_um"]]
                                            for r in sel}
        # beside the book's own ratio
        entry["tde_error_ratio_mf_mb"] = (float(np.mean([r["tde_error_rms_mv"] for r in pick(mf)]))
                                          / float(np.mean([r["tde_error_rms_mv"] for r in pick(mb)])))
        entry["book_tde_error_ratio_mf_mb"] = (float(np.mean([bk[r["controller"]] for r in pick(mf)])
                                                     / np.mean([bk[r["controller"]] for r in pick(mb)]))
                                               if bk else None)
        out.append(entry)
    return out
