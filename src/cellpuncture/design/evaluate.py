"""One entry point for every PBDAM model: amplification, input stiffness, frequencies, stress, safety.

``evaluate(g, model)`` with ``model`` one of ``1, 2, 3, frame, fem``:

* ``1``: rigid links (large-displacement ratio at the design input), the
  pseudo-rigid body's torsion springs for the stiffness (links rigid in tension);
* ``2``, ``3``: the analytical models of :mod:`cellpuncture.design.pbdam`,
  with the hinge-root compliance unless ``root_compliance=False`` (the book's form);
* ``1``-``3`` give one frequency, the Lagrangian working mode;
* ``frame``, ``fem``: the first six modes, lowest first.

Stress is the largest normal (models, frame) or von Mises (FEM) stress at the
design input per side (default 10 um, the book's Fig. 2.12 load); the safety
factor is the resin's allowable stress over it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import ConfigError
from . import pbdam as pb

MODELS = ("1", "2", "3", "frame", "fem")
DESIGN_INPUT = 10e-6  # per side [m]: the book's Fig. 2.12 load


@dataclass(frozen=True)
class DesignReport:
    """A model's verdict on a geometry (SI inside; ``to_json`` gives the reported units)."""

    model: str
    amplification: float
    input_stiffness: float
    natural_frequencies: tuple[float, ...]
    max_stress: float
    safety_factor: float
    design_input: float

    def to_json(self) -> dict:
        return {
            "model": self.model,
            "amplification": self.amplification,
            "input_stiffness_n_per_m": self.input_stiffness,
            "natural_frequencies_hz": list(self.natural_frequencies),
            "max_stress_mpa": self.max_stress / 1e6,
            "safety_factor": self.safety_factor,
            "design_input_um": self.design_input * 1e6,
        }


def analytic_metrics(g: pb.PBDAMGeometry, model: str, dx: float,
                     root_compliance: bool = True) -> tuple[float, float, float]:
    """``(A, k_in [N/m], hinge stress [Pa])`` of model 1, 2 or 3 at ``dx`` per side."""
    if model == "3":
        k_perp = pb.link_perp_stiffness(g, root_compliance=root_compliance)
        amp, kq = pb.quarter(g.link_kt, k_perp, g.alpha)
        return amp, pb.input_stiffness(kq), pb.hinge_stress(g, dx, k_perp)
    k_perp = pb.hinge_pair_perp_stiffness(g, pb.hinge_kr_effective(g, root_compliance))
    k_par = np.inf if model == "1" else g.link_kt
    amp, kq = pb.quarter(k_par, k_perp, g.alpha)
    if model == "1":
        amp = pb.model1_ratio(g, dx)  # large-displacement kinematics at the design input
    return amp, pb.input_stiffness(kq), pb.hinge_stress(g, dx, k_perp, lever=g.pivot_length, k_par=k_par)


def evaluate(g: pb.PBDAMGeometry, model: str = "3", *, design_input: float = DESIGN_INPUT,
             root_compliance: bool = True, fem_refine: int = 2) -> DesignReport:
    """Evaluate ``g`` with one model (see the module docstring).

    Raises
    ------
    ConfigError
        On an unknown model or a design input out of range.
    """
    model = str(model)
    if model not in MODELS:
        raise ConfigError(f"model = {model!r} is not one of {', '.join(MODELS)}")
    if not (0 < design_input <= 100e-6):
        raise ConfigError(f"design input = {design_input!r} m is out of range (valid: 0 < value <= 1e-4 m)")
    if model in ("1", "2", "3"):
        amp, k_in, stress = analytic_metrics(g, model, design_input, root_compliance)
        freqs = (pb.lagrange_frequency(g, amp, k_in),)
    elif model == "frame":
        from .pbdam_frame import build_frame, frame_modes, frame_statics

        fr = build_frame(g)
        st = frame_statics(g, design_input, fr)
        amp, k_in, stress = st.amplification, st.input_stiffness, st.max_hinge_stress
        freqs = tuple(frame_modes(g, 6, fr)[0])
    else:
        from .fem import fem_analysis

        res = fem_analysis(g, refine=fem_refine, dx=design_input)
        amp, k_in, stress, freqs = res.amplification, res.input_stiffness, res.max_stress, tuple(res.frequencies)
    return DesignReport(model, float(amp), float(k_in), tuple(float(f) for f in freqs), float(stress),
                        float(g.yield_strength / stress), design_input)
