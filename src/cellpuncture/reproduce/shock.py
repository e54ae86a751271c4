"""Section 4.4.2: a 60 V, 2 ms shock on the control input during the 1 Hz sine; settling times.

Book: FF loses tracking; FF+PID settles in about 100 ms, FF+PISMC in about 70 ms.
Settling uses :func:`~cellpuncture.core.metrics.settling_time` (band: 2 % of the
peak shock error or twice the pre-shock tracking error, whichever is larger).
"""

from __future__ import annotations

import numpy as np

from ..control import make_controller
from ..core.config import resolve_plant
from ..core.metrics import settling_time
from ..plant.catalogue import DEFAULT_PLANT
from ..sim.batch import Job, run_batch
from ..sim.conditions import get_conditions
from ..sim.disturbances import Shock
from ..sim.references import Sine

CONTROLLERS = ("ff", "ff-pid", "ff-pismc")
BOOK_SETTLING_MS = {"ff": None, "ff-pid": 100.0, "ff-pismc": 70.0}


def reproduce(*, plant: str = DEFAULT_PLANT, conditions: str = "sim") -> dict:
    """Run the shock test; return ``{"test": "shock", "conditions": ..., "rows": [...]}`` (ms, um)."""
    model = resolve_plant(plant)
    cond = get_conditions(conditions)
    cfg = cond.apply(model)
    shock = Shock()
    ref = Sine(duration_s=2.0)
    jobs = [Job(make_controller(c, model, conditions=cond.name), ref, cfg,
                {"dt": cond.dt_s, "disturbance": shock, "model": model}) for c in CONTROLLERS]
    rows = []
    for c, run in zip(CONTROLLERS, run_batch(jobs)):
        e = run.error
        after = run.t >= shock.start_s
        ts = settling_time(run.t, e, shock.start_s)
        rows.append({"controller": c, "settling_ms": ts * 1e3 if np.isfinite(ts) else None,
                     "peak_error_um": float(np.max(np.abs(e[after]))) * 1e6,
                     "final_error_um": float(abs(e[-1])) * 1e6,
                     "book_settling_ms": BOOK_SETTLING_MS[c]})
    return {"test": "shock", "plant": cfg.name, "conditions": cond.name, "shock": shock.to_dict(),
            "rows": rows}
