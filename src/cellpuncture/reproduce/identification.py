"""The book's identification procedure (ch. 3) on both simulated catalogue rigs, recovered beside true and book.

Each rig (``book-ch3-lightly-damped``, ``book-ch3``) is simulated through the
playback experiments with 0.02 um sensor noise: a 10 s, 5 V swept sine
(1 Hz-1 kHz around 60 V) and a 5 s, 0-80 V, 1 Hz sine; then
:func:`~cellpuncture.identification.workflow.identify_all` runs with the mass
weighed (the true mass, as the book weighs it).  The book's figures are its
identified values (Table of §3) and the model's 2.8 um maximum error.
"""

from __future__ import annotations

import time
from pathlib import Path

from ..experiments.identification import sine_experiment, sweep_experiment
from ..identification.workflow import KEYS, identify_all
from ..plant.catalogue import BOOK_CH3, get_plant

RIGS = ("book-ch3-lightly-damped", "book-ch3")
BOOK_MAX_ERROR_UM = 2.8
BOOK_CONVERGED_GENERATION = 20


def reproduce(*, seed: int = 0, out: str | Path | None = None) -> dict:
    """Run the procedure on both rigs; return ``{"test": "identification", "rigs": [...]}``.

    Each rig: ``plant``, ``rows`` (``parameter, true, identified, std, book,
    error_pct``; ``identified`` is ``None`` where the data do not determine it),
    ``rmse_um, max_error_um`` (model on the sine), ``book_max_error_um``,
    ``converged_generation``, ``notes``, ``wall_s``.
    """
    rigs = []
    book = BOOK_CH3.to_dict()
    for name in RIGS:
        true = get_plant(name).stage.to_dict()
        sweep = sweep_experiment(plant=name, seed=seed)
        sine = sine_experiment(plant=name, seed=seed + 1)
        t0 = time.perf_counter()
        res = identify_all(sweep, sine, mass_kg=true["mass_kg"], seed=seed)
        wall = time.perf_counter() - t0
        rows = []
        for k in KEYS:
            v = res.values[k]
            rows.append({"parameter": k, "true": true[k], "identified": v, "std": res.std.get(k),
                         "book": book[k],
                         "error_pct": None if v is None else 100 * (v - true[k]) / true[k]})
        rig = {"plant": name, "rows": rows, "rmse_um": res.rmse_m * 1e6, "max_error_um": res.max_error_m * 1e6,
               "book_max_error_um": BOOK_MAX_ERROR_UM, "converged_generation": res.extra["converged_generation"],
               "book_converged_generation": BOOK_CONVERGED_GENERATION,
               "time_constant_s": res.extra.get("time_constant_s"),
               "true_time_constant_s": true["damping_ns_per_m"] / true["stiffness_n_per_m"],
               "notes": res.notes, "not_determined": res.not_determined, "wall_s": wall}
        if out is not None:
            from ..reports.plots import plot_bode, plot_hysteresis_fit
            o = Path(out)
            figs = [str(plot_bode(res.linear, o / f"{name}-bode.png", title=f"swept sine, {name}"))]
            figs += [str(p) for p in plot_hysteresis_fit(sine, res.x_model, res.hysteresis.history_, o,
                                                        prefix=f"{name}-")]
            rig["figures"] = figs
        rigs.append(rig)
    return {"test": "identification", "noise_um": 0.02, "rigs": rigs}
