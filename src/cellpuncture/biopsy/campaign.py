"""Biopsy campaigns: N cells of a type, one organelle, seeded; the summary beside Table 9.1."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..core.errors import ConfigError, check_seed
from ..core.stats import rate_ci
from ..core.parallel import thread_count
from .injector import BOOK_RATES
from .workflow import BiopsySettings, calibrate, extract, new_cell

BOOK_TABLE_9_1 = {("nb4", "mitochondria"): (125, 78), ("nb4", "nucleus"): (125, 86),
                  ("hdf", "mitochondria"): (50, 29), ("hdf", "nucleus"): (50, 36)}
"""Table 9.1: (cells, successes)."""


def _one_cell(seed: int, i: int, cell: str, settings: BiopsySettings, keep_frames: bool) -> dict:
    """Cell ``i`` of a campaign, from its own generator (so any number of threads gives the same rows)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i,)))
    mic = new_cell(rng, cell, settings)
    cal = calibrate(mic, pixel_um=settings.nominal_pixel_um)
    r = extract(mic, cal, settings, rng)
    row = {k: v for k, v in r.items() if k != "frames" or keep_frames}
    row.update({"pixel_um_calibrated": cal.pixel_um, "rotation_rad_calibrated": cal.rotation_rad})
    return row


def _p95(rows: list[dict], key: str) -> float | None:
    """The 95th percentile of ``key`` over the cells that have it (None where none has)."""
    v = [r[key] for r in rows if r[key] is not None]
    return float(np.percentile(v, 95)) if v else None


def run_biopsy(*, cells: int = 20, cell: str = "nb4", organelle: str = "mitochondria", tip_um: float | None = None,
               volume: str = "p1", seed: int = 0, keep_frames: bool = False, workers: int | None = None,
               pipette_xy_um: tuple[float, float] = (8.0, 30.0), pipette_angle_rad: float = 0.0,
               pixel_um: float = 0.2) -> dict:
    """Extract from ``cells`` cells; return ``{"summary": ..., "cells": [per-cell rows]}``.

    Each cell draws from its own generator, spawned from ``seed`` by its
    index (``SeedSequence(seed, spawn_key=(i,))``): the cell, its images and
    its outcome.  Cells run across this machine's cores (threads: OpenCV and
    NumPy's random draws release the GIL), with the same rows for any
    ``workers``; the same seed and index give the same cell at any tip or
    volume, so campaigns that differ only in those are paired.  ``pipette_xy_um`` [um, image] and
    ``pipette_angle_rad`` place the simulated pipette (a new one); the workflow finds its tip in
    every frame it aims from and is never told where it is.  ``pixel_um`` is the simulated
    objective's pixel [um/px] (a new objective; the field stays 80 x 60 um): the workflow is told the
    nominal 0.2 and works from its calibration.

    Raises
    ------
    ConfigError
        For an unknown cell type, organelle or volume, or counts or the seed out of range.
    """
    if not (1 <= cells <= 100_000):
        raise ConfigError(f"--cells = {cells!r} is out of range (valid: 1..100000)")
    # the cell, organelle, volume and tip checked by the settings, before any cell (not at the first aspiration)
    settings = BiopsySettings(organelle=organelle, cell=cell, tip_um=tip_um, volume=volume,
                              pipette_xy_um=tuple(pipette_xy_um), pipette_angle_rad=pipette_angle_rad,
                              camera_pixel_um=pixel_um)
    seed = check_seed(seed)
    n = thread_count(workers, cells)
    if n == 1:
        rows = [_one_cell(seed, i, cell, settings, keep_frames) for i in range(cells)]
    else:
        with ThreadPoolExecutor(max_workers=n) as pool:
            rows = list(pool.map(lambda i: _one_cell(seed, i, cell, settings, keep_frames), range(cells)))
    done = [r for r in rows if r["events"] and r["events"][-1]["to"] == "done"]
    summary = {"cells": cells, "cell": cell, "organelle": organelle, "tip_um": settings.tip_um or
               {"mitochondria": 2.0, "nucleus": 6.5}[organelle], "volume": volume,
               "extraction_rate": sum(r["extracted"] for r in done) / cells,
               "extraction_rate_ci95": rate_ci(sum(bool(r["extracted"]) for r in done), cells),
               "survival_rate": sum(r["survived"] for r in rows) / cells,
               "survival_rate_ci95": rate_ci(sum(bool(r["survived"]) for r in rows), cells),
               "completed_rate": len(done) / cells,
               "mean_time_s": float(np.mean([r["time_s"] for r in rows])),
               "align_error_x_um_p95": _p95(rows, "align_error_x_um"),
               "align_error_y_um_p95": _p95(rows, "align_error_y_um"),
               "detection_error_um_p95": _p95(rows, "detection_error_um"),
               "tip_error_um_p95": _p95(rows, "tip_error_um"),
               "book_rate": BOOK_RATES[(cell, organelle)]}
    return {"summary": summary, "cells": rows}


def reproduce_table_9_1(*, seed: int = 0) -> dict:
    """Table 9.1 with the book's cell counts, ours beside the book's successes and rates."""
    rows = []
    for (cell, org), (n, ok) in BOOK_TABLE_9_1.items():
        s = run_biopsy(cells=n, cell=cell, organelle=org, seed=seed)["summary"]
        rows.append({"cell": cell, "organelle": org, "cells": n, "successes": round(s["extraction_rate"] * n),
                     "rate": s["extraction_rate"], "survival_rate": s["survival_rate"],
                     "book_successes": ok, "book_rate": ok / n,
                     "align_error_x_um_p95": s["align_error_x_um_p95"],
                     "align_error_y_um_p95": s["align_error_y_um_p95"], "mean_time_s": s["mean_time_s"]})
    sweep = []
    for org, tips in (("mitochondria", (1.0, 2.0, 3.0)), ("nucleus", (5.0, 6.5, 8.0))):
        for tip in tips:
            s = run_biopsy(cells=60, cell="nb4", organelle=org, tip_um=tip, seed=seed + 1)["summary"]
            sweep.append({"organelle": org, "tip_um": tip, "extraction_rate": s["extraction_rate"],
                          "survival_rate": s["survival_rate"]})
    return {"table": "9.1", "rows": rows, "tip_sweep": sweep,
            "note": "the injector model is fitted to the book's rates at its tips and P1 "
                    "(see biopsy/injector.py): agreement here is by construction"}
