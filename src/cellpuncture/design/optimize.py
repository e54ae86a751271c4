"""Design optimization of the PBDAM's hinge (ch. 2.5): differential evolution under Table 2.1's constraints.

Maximise the working mode's natural frequency over ``(a, b, c, t)`` within
Table 2.2's ranges, subject to Table 2.1:

* amplification > 8,
* safety factor > 10 at the design input (10 um per side),
* input stiffness below the piezo stack's (ours 5 N/um: not given; a
  3 x 3 mm stack of our length is about 9 N/um),
* natural frequency > 200 Hz,

using :func:`scipy.optimize.differential_evolution` with its
``NonlinearConstraint`` support, seeded.  Two models can drive it:

* ``frame`` (default): the whole-mechanism frame, its lowest mode as the
  frequency (about 5 ms an evaluation, 10-30 s a search);
* ``3``: model 3 with the Lagrangian frequency, the book's choice
  (microseconds an evaluation, about 2 s).  Model 3 treats the blocks as
  rigid, which flatters stiff hinges: its optimum (a, b, c at their lower
  bounds, t = 0.49 mm) has amplification 8.0 in model 3 but 6.9 in the frame.

The result is checked with the other model and the check reported.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import NonlinearConstraint, differential_evolution

from ..core.errors import ConfigError
from . import pbdam as pb
from .evaluate import DESIGN_INPUT, analytic_metrics, evaluate

BOUNDS_MM = {"a": (2.0, 5.0), "b": (5.0, 10.0), "c": (1.0, 5.0), "t": (0.25, 0.5)}  # Table 2.2
BOOK_OPTIMUM_MM = {"a": 3.1252, "b": 6.4608, "c": 4.3552, "t": 0.2905}
BOOK_FREQUENCY_HZ = 201.68


@dataclass(frozen=True)
class DesignLimits:
    """Table 2.1's constraints (SI)."""

    min_amplification: float = 8.0
    min_safety_factor: float = 10.0
    pea_stiffness: float = 5e6
    min_frequency: float = 200.0
    design_input: float = DESIGN_INPUT


def _hinge(base: pb.PBDAMGeometry, x_mm) -> pb.PBDAMGeometry:
    """``base`` with the hinge ``x_mm = (a, b, c, t)`` [mm]."""
    a, b, c, t = np.asarray(x_mm, float) * 1e-3
    return replace(base, a=a, b=b, c=c, t=t)


def _metrics(x_mm: np.ndarray, base: pb.PBDAMGeometry, dx: float) -> tuple[float, float, float, float]:
    """``(A, k_in, fn, safety)`` of model 3 (with the Lagrangian frequency) at hinge ``x_mm``."""
    g = _hinge(base, x_mm)
    amp, k_in, stress = analytic_metrics(g, "3", dx)
    return amp, k_in, pb.lagrange_frequency(g, amp, k_in), g.yield_strength / stress


@dataclass(frozen=True)
class OptimizationResult:
    """The optimum, its checks and how it compares with the book's."""

    geometry: pb.PBDAMGeometry
    model: str
    amplification: float
    input_stiffness: float
    frequency: float
    safety_factor: float
    constraints_satisfied: bool
    evaluations: int
    distinct_designs: int
    wall_s: float
    seed: int
    active: list[str]
    check: dict
    fem_check: dict | None
    explanation: str

    def to_json(self) -> dict:
        g = self.geometry
        return {
            "model": self.model,
            "a_mm": g.a * 1e3, "b_mm": g.b * 1e3, "c_mm": g.c * 1e3, "t_mm": g.t * 1e3,
            "amplification": self.amplification,
            "input_stiffness_n_per_m": self.input_stiffness,
            "natural_frequencies_hz": [self.frequency],
            "max_stress_mpa": self.geometry.yield_strength / self.safety_factor / 1e6,
            "safety_factor": self.safety_factor,
            "constraints_satisfied": self.constraints_satisfied,
            "active_constraints": self.active,
            "evaluations": self.evaluations,
            "distinct_designs": self.distinct_designs,
            "wall_s": self.wall_s,
            "seed": self.seed,
            "check": self.check,
            "fem_check": self.fem_check,
            "book": {**{k + "_mm": v for k, v in BOOK_OPTIMUM_MM.items()}, "natural_frequency_hz": BOOK_FREQUENCY_HZ},
            "explanation": self.explanation,
        }


def _metrics_frame(x_mm: np.ndarray, base: pb.PBDAMGeometry, dx: float) -> tuple[float, float, float, float]:
    """``(A, k_in, f1, safety)`` of the frame model (its lowest mode) at hinge ``x_mm``."""
    from .pbdam_frame import build_frame, frame_statics

    g = _hinge(base, x_mm)
    fr = build_frame(g)
    st = frame_statics(g, dx, fr)
    return st.amplification, st.input_stiffness, float(fr.frame.frequencies(1)[0]), \
        g.yield_strength / st.max_hinge_stress


OPTIMIZER_MODELS = {"3": _metrics, "frame": _metrics_frame}


def optimize(base: pb.PBDAMGeometry | None = None, *, model: str = "frame", seed: int = 0,
             limits: DesignLimits | None = None, maxiter: int | None = None,
             popsize: int | None = None, check_fem: bool = False) -> OptimizationResult:
    """Run the constrained differential evolution (see the module docstring).

    Raises
    ------
    ConfigError
        On an unknown model, or if no design in the ranges meets the constraints.
    """
    if model not in OPTIMIZER_MODELS:
        raise ConfigError(f"model = {model!r} is not one the optimizer uses ({', '.join(OPTIMIZER_MODELS)})")
    base = base or pb.PBDAMGeometry()
    lim = limits or DesignLimits()
    dx = lim.design_input
    fast = model == "3"
    maxiter = (300 if fast else 100) if maxiter is None else maxiter
    popsize = (20 if fast else 10) if popsize is None else popsize
    metric_fn = OPTIMIZER_MODELS[model]
    cache: dict[tuple, np.ndarray] = {}

    def metrics(x) -> np.ndarray:
        key = tuple(np.round(np.asarray(x, float), 12))
        if key not in cache:
            try:
                cache[key] = np.array(metric_fn(x, base, dx))
            except ConfigError:
                cache[key] = np.array([np.nan] * 4)
        return cache[key]

    def margins(m: np.ndarray) -> np.ndarray:
        out = np.array([m[0] - lim.min_amplification, m[3] - lim.min_safety_factor,
                        lim.pea_stiffness - m[1], m[2] - lim.min_frequency])
        return np.where(np.isfinite(out), out, -np.inf)

    t0 = time.perf_counter()
    res = differential_evolution(lambda x: -np.nan_to_num(metrics(x)[2]), list(BOUNDS_MM.values()),
                                 constraints=[NonlinearConstraint(lambda x: margins(metrics(x)), 0, np.inf)],
                                 seed=seed, maxiter=maxiter, popsize=popsize, tol=1e-8, polish=False,
                                 updating="deferred")
    wall = time.perf_counter() - t0
    x = res.x
    m = metrics(x)
    marg = margins(m)
    ok = bool(np.all(marg >= 0))
    if not ok:
        raise ConfigError(f"design optimize: no design in Table 2.2's ranges meets the constraints "
                          f"(best: amplification {m[0]:.2f}, safety {m[3]:.1f}, fn {m[2]:.0f} Hz)")
    names = ["amplification > %g" % lim.min_amplification, "safety factor > %g" % lim.min_safety_factor,
             "input stiffness < PEA", "fn > %g Hz" % lim.min_frequency]
    scale = np.array([lim.min_amplification, lim.min_safety_factor, lim.pea_stiffness, lim.min_frequency])
    active = [n for n, mg, sc in zip(names, marg, scale) if mg <= 0.01 * sc]
    g = _hinge(base, x)
    def check(name: str) -> dict:
        r = evaluate(g, name, design_input=dx)
        mr = np.array([r.amplification, r.input_stiffness, r.natural_frequencies[0], r.safety_factor])
        return {"model": name, "amplification": r.amplification, "input_stiffness_n_per_m": r.input_stiffness,
                "natural_frequencies_hz": list(r.natural_frequencies), "safety_factor": r.safety_factor,
                "constraints_satisfied": bool(np.all(margins(mr) >= 0))}

    fem = check("fem") if check_fem else None
    return OptimizationResult(g, model, float(m[0]), float(m[1]), float(m[2]), float(m[3]), ok, int(res.nfev),
                              len(cache), wall, seed, active, check("frame" if model == "3" else "3"), fem,
                              _explain(x, float(m[2]), active, base, model))


def _explain(x: np.ndarray, fn: float, active: list[str], base: pb.PBDAMGeometry, model: str) -> str:
    """Why our optimum is where it is, and why it is not the book's."""
    at_bound = []
    for (name, (lo, hi)), v in zip(BOUNDS_MM.items(), x):
        if v <= lo + 1e-3 * (hi - lo):
            at_bound.append(f"{name} at its lower bound {lo:g} mm")
        elif v >= hi - 1e-3 * (hi - lo):
            at_bound.append(f"{name} at its upper bound {hi:g} mm")
    book = np.array(list(BOOK_OPTIMUM_MM.values()))
    amp_b, _, fn_b, sf_b = _metrics(book, base, DESIGN_INPUT)
    return (f"Our optimum sits on {', '.join(at_bound) or 'no bound'} with "
            f"{' and '.join(active) or 'no constraint'} active: in both our models shorter, "
            f"lighter links (small a, b, c) raise the frequency, and a thicker hinge raises it further until the "
            f"amplification or the stress limit stops it. The book's point (a, b, c, t = "
            f"{', '.join(f'{v:g}' for v in book)} mm) is interior: in model 3 it has amplification "
            f"{amp_b:.2f}, safety factor {sf_b:.1f} and fn {fn_b:.0f} Hz, so none of Table 2.1's constraints holds "
            f"it there, and its fn is below our optimum's {fn:.0f} Hz. The book's frequency (201.68 Hz) also rests "
            f"on masses it does not give; ours are the blocks and platform of our documented layout, which make "
            f"the working mode {fn_b:.0f} Hz at the book's hinge. The 200 Hz limit is met at our optimum, "
            f"not at the book's hinge in our layout. "
            + ("Model 3 treats the blocks as rigid, which flatters stiff hinges: see the frame's check."
               if model == "3" else "The frame includes the blocks' and platforms' own bending, which model 3 "
               "leaves out and which takes amplification away once the hinges are stiff."))


def pareto(base: pb.PBDAMGeometry | None = None, *, model: str = "3", seed: int = 0, points: int = 6,
           amplifications: tuple[float, float] | None = None) -> list[dict]:
    """Amplification against frequency: the optimum for a rising amplification floor (epsilon constraint).

    ``amplifications`` is the floor's range (default from Table 2.1's 8 to
    97 % of ``cot(alpha)``, the rigid-link ceiling).  A floor no design meets
    ends the front with ``feasible: False``.
    """
    base = base or pb.PBDAMGeometry()
    if not 2 <= points <= 50:
        raise ConfigError(f"points = {points!r} is out of range (valid: 2 <= value <= 50)")
    lo, hi = amplifications or (DesignLimits().min_amplification, 0.97 / np.tan(base.alpha))
    front = []
    for a_min in np.linspace(lo, hi, points):
        try:
            r = optimize(base, model=model, seed=seed, limits=DesignLimits(min_amplification=float(a_min)))
        except ConfigError:
            front.append({"min_amplification": float(a_min), "feasible": False})
            break
        g = r.geometry
        front.append({"min_amplification": float(a_min), "feasible": True, "amplification": r.amplification,
                      "natural_frequency_hz": r.frequency, "safety_factor": r.safety_factor,
                      "a_mm": g.a * 1e3, "b_mm": g.b * 1e3, "c_mm": g.c * 1e3, "t_mm": g.t * 1e3,
                      "check_model": r.check["model"], "check_amplification": r.check["amplification"],
                      "check_frequency_hz": r.check["natural_frequencies_hz"][0]})
    return front
