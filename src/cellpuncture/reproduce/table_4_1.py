"""Table 4.1: the five chapter-4 controllers on three references (simulation, 0.1 ms step).

Differences from the book, all forced by the plant's stroke (d x 120 V = 117.6 um
less up to 7.3 um of hysteresis, and about 7 um of hysteresis to undo at 0 V
after a descent):

* sine: the book's "amplitude 120 um" does not fit in the stroke; we use 1 Hz,
  10-100 um (offset 55 um, amplitude 45 um).
* chirp (4.23, reconstructed): A = 45 um on a 10 um offset instead of 65 um on 0
  (the book's version peaks near 117 um and returns to 0, needing negative volts).
* triangle: vertices 10-100 um with changing amplitude and frequency (the book
  does not give its values).

The stage starts at rest at each reference's first point.  Errors of a
well-tuned loop scale roughly with the amplitude, so our figures are on a
reference about 0.75 times the book's.
"""

from __future__ import annotations

from ..control import make_controller
from ..core.config import resolve_plant
from ..plant.catalogue import DEFAULT_PLANT
from ..sim.batch import Job, run_batch
from ..sim.conditions import get_conditions
from ..sim.references import resolve_reference

CONTROLLERS = ("ff", "pid", "pismc", "ff-pid", "ff-pismc")
REFERENCES = ("sine", "chirp", "triangle")

BOOK = {
    # (reference, controller): (rmse um, max error um, theta %)
    ("sine", "ff"): (4.0184, 8.24, 3.89), ("sine", "pid"): (0.2536, 0.79, 0.66),
    ("sine", "pismc"): (0.0529, 0.27, 0.23), ("sine", "ff-pid"): (0.1879, 0.72, 0.60),
    ("sine", "ff-pismc"): (0.0272, 0.08, 0.08),
    ("chirp", "ff"): (4.6004, 8.89, 5.46), ("chirp", "pid"): (0.2397, 0.90, 0.78),
    ("chirp", "pismc"): (0.0526, 0.30, 0.27), ("chirp", "ff-pid"): (0.1866, 0.65, 0.58),
    ("chirp", "ff-pismc"): (0.0235, 0.12, 0.10),
    ("triangle", "ff"): (3.2102, 6.80, 3.23), ("triangle", "pid"): (0.2292, 0.74, 0.61),
    ("triangle", "pismc"): (0.0514, 0.37, 0.33), ("triangle", "ff-pid"): (0.1872, 1.03, 0.85),
    ("triangle", "ff-pismc"): (0.0229, 0.36, 0.30),
}
"""Table 4.1 of the book."""


def reproduce(*, plant: str = DEFAULT_PLANT, conditions: str = "sim") -> dict:
    """Run the table; return ``{"table": "4.1", "plant": ..., "conditions": ..., "rows": [...]}``.

    Each row has ``controller, reference, rmse_um, max_error_um, nonlinearity_pct``
    and the book's ``book_rmse_um, book_max_error_um, book_nonlinearity_pct``.
    The nominal model of every controller is the plant file; the true plant is
    that file under the conditions preset (the book's table is ``sim``).
    """
    model = resolve_plant(plant)
    cond = get_conditions(conditions)
    cfg = cond.apply(model)
    dt = cond.dt_s
    jobs, keys = [], []
    for ref in REFERENCES:
        for c in CONTROLLERS:
            jobs.append(Job(make_controller(c, model, conditions=cond.name),
                            resolve_reference(ref, stroke_m=cfg.stroke_m), cfg,
                            {"dt": dt, "model": model}))
            keys.append((ref, c))
    rows = []
    for (ref, c), run in zip(keys, run_batch(jobs)):
        s = run.summary()
        b = BOOK[(ref, c)]
        rows.append({"controller": c, "reference": ref, "rmse_um": s["rmse_m"] * 1e6,
                     "max_error_um": s["max_error_m"] * 1e6,
                     "nonlinearity_pct": s["nonlinearity"] * 100, "u_max_v": s["u_max_v"],
                     "completed": run.completed,
                     "book_rmse_um": b[0], "book_max_error_um": b[1], "book_nonlinearity_pct": b[2]})
    return {"table": "4.1", "plant": cfg.name, "conditions": cond.name, "dt_s": dt, "rows": rows}


def ranking_matches(rows: list[dict], reference: str) -> tuple[bool, list[str], list[str]]:
    """Whether FF is worst and FF+PISMC best by RMSE on one reference; also both full orders."""
    sel = [r for r in rows if r["reference"] == reference]
    ours = [r["controller"] for r in sorted(sel, key=lambda r: -r["rmse_um"])]
    book = [r["controller"] for r in sorted(sel, key=lambda r: -r["book_rmse_um"])]
    return ours[0] == "ff" and ours[-1] == "ff-pismc", ours, book
