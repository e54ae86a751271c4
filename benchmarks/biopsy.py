"""Benchmark: the synthetic microscope's frame and a biopsy campaign, against baselines in this run.

* frame: :func:`~cellpuncture.vision.synthetic.render` (the compiled scene)
  against the same frame from the whole-image NumPy scene
  (``render(..., reference=True)``: the same blur and the same noise draws),
  best of five rounds of 20 frames each; the images are checked equal;
* campaign: ``run_biopsy`` on one thread against one thread per core (the
  same rows, checked), 20 NB4 cells.

Usage: ``python benchmarks/biopsy.py``.
"""

from __future__ import annotations

import os
import time

import numpy as np

from cellpuncture.biopsy.campaign import run_biopsy
from cellpuncture.vision.synthetic import CameraParams, Scene, random_scene, render


def _best(f, rounds: int = 5) -> float:
    best = np.inf
    for _ in range(rounds):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    rng = np.random.default_rng(0)
    scenes = [random_scene(rng, organelle=o, with_store=True) for o in ("mitochondria", "nucleus")] * 10
    scenes.append(Scene(store_xy_um=(40.0, 30.0)))
    cam = CameraParams()
    for k, sc in enumerate(scenes):  # compile, and check the two paths give the same frames
        assert np.array_equal(render(sc, cam, seed=k).image, render(sc, cam, seed=k, reference=True).image)
    n = len(scenes)
    ours = _best(lambda: [render(sc, cam, seed=k) for k, sc in enumerate(scenes)]) / n
    base = _best(lambda: [render(sc, cam, seed=k, reference=True) for k, sc in enumerate(scenes)]) / n
    print(f"frame 400x300: compiled scene {ours * 1e3:.1f} ms, whole-image NumPy scene {base * 1e3:.1f} ms "
          f"(ratio {base / ours:.2f}; the same images)")
    run_biopsy(cells=2, workers=1)
    cores = os.cpu_count() or 1
    t = time.perf_counter()
    one = run_biopsy(cells=20, seed=1, workers=1)
    t1 = time.perf_counter() - t
    t = time.perf_counter()
    many = run_biopsy(cells=20, seed=1)
    tn = time.perf_counter() - t
    assert one == many
    print(f"biopsy campaign, 20 cells: 1 thread {t1:.2f} s ({t1 / 20 * 1e3:.0f} ms a cell), {cores} threads "
          f"{tn:.2f} s (ratio {t1 / tn:.2f}; the same rows)")


if __name__ == "__main__":
    main()
