"""Benchmark: the cost of each PBDAM model, and of the optimizer, against the FEM measured in the same run.

For the default geometry it times, in this run:

* model 3 (with the Lagrangian frequency): one full evaluation;
* the frame: assembly plus statics, and assembly plus six modes;
* the FEM at refinement 2: statics plus six modes (the baseline);
* ``design optimize`` with each model (seed 0), against the 60 s the issue allows.

and prints each time and its speed-up over the FEM.
Usage: ``python benchmarks/design.py``.
"""

from __future__ import annotations

import time

from cellpuncture.design.evaluate import evaluate
from cellpuncture.design.fem import fem_analysis
from cellpuncture.design.optimize import optimize
from cellpuncture.design.pbdam import PBDAMGeometry
from cellpuncture.design.pbdam_frame import build_frame, frame_modes, frame_statics


def _time(fn, n: int) -> float:
    fn()  # warm
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main() -> None:
    g = PBDAMGeometry()
    fem = _time(lambda: fem_analysis(g, refine=2), 3)
    rows = [
        ("model 3 + Lagrange", _time(lambda: evaluate(g, "3"), 2000)),
        ("frame: build + statics", _time(lambda: frame_statics(g, 10e-6, build_frame(g)), 200)),
        ("frame: build + 6 modes", _time(lambda: frame_modes(g, 6, build_frame(g)), 100)),
        ("FEM refine 2: statics + 6 modes (baseline)", fem),
    ]
    print(f"{'what':<44} {'time':>12} {'vs FEM':>10}")
    for name, t in rows:
        print(f"{name:<44} {t * 1e3:>9.3f} ms {fem / t:>9.0f}x")
    for model in ("3", "frame"):
        res = optimize(g, model=model, seed=0)
        print(f"design optimize --model {model:<6} {res.wall_s:>8.1f} s  ({res.evaluations} objective calls, "
              f"{res.distinct_designs} designs, "
              f"{res.wall_s / 60:.0%} of the 60 s allowed; constraints satisfied: {res.constraints_satisfied})")


if __name__ == "__main__":
    main()
