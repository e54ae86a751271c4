"""Tables 2.3 and 2.4: the PBDAM at the book's hinge, every model beside the book's FEA.

Our complete geometry is :class:`~cellpuncture.design.pbdam.PBDAMGeometry`'s
default: the book's manufactured hinge (a = 3.13, b = 6.46, c = 4.35,
t = 0.29 mm) in our documented layout.  Loads as in the book: 5 um on each
side for the output, 10 um on each side for the stress.
"""

from __future__ import annotations

from ..design.evaluate import evaluate
from ..design.fem import fem_analysis
from ..design.pbdam import PBDAMGeometry
from ..design.pbdam_frame import build_frame, frame_modes, frame_statics

BOOK_2_3 = {"output_um": 89.916, "amplification": 8.99, "input_stiffness_n_per_m": 6.61e3, "safety_factor": 15.0,
            "natural_frequency_hz": 213.15, "max_stress_mpa": 1.0}
"""Table 2.3, result 1 (and the 1 MPa of Fig. 2.12 at 10 um a side)."""
BOOK_2_4 = (41.91, 135.82, 160.85, 328.75, 387.11, 708.05)
"""Table 2.4: the first six modes of the book's FEA [Hz]."""

INPUT_OUTPUT = 5e-6  # per side, Table 2.3's load
INPUT_STRESS = 10e-6  # per side, Fig. 2.12's load
REFINES = (1, 2, 3)

NOTE_2_3 = (
    "Amplification is the one figure comparable as such: the book's width, link angle, blocks and platform are not "
    "given, and ours (8 mm, 6 degrees, a compact layout around a 3 x 3 mm piezo) set the stiffness and the masses. "
    "Our input stiffness is about 4x the book's 6.61e3 N/m: the hinge's stiffness scales with the width and the "
    "book's would need about 2 mm. Our working mode (~83 Hz) is far below the book's 213 Hz: with k_in = 6.61e3 "
    "N/m and A = 8.99 a 213 Hz working mode needs an equivalent mass of 3.7 g at the piezo, i.e. under 0.05 g on "
    "the needle platform (it moves A times the input; under 0.1 g if both platforms float): lighter than a "
    "platform that holds a needle, so the book's "
    "frequency cannot be the working mode of the mechanism it describes with the stiffness it reports. The FEM's "
    "largest stress sits at the hinges' sharp corners, where it is singular and grows slowly with the mesh.")


def _row(name: str, amp: float, k_in: float, stress: float, fn: float | None, yield_strength: float) -> dict:
    return {"model": name, "output_um": amp * 2 * INPUT_OUTPUT * 1e6, "amplification": amp,
            "input_stiffness_n_per_m": k_in, "max_stress_mpa": stress / 1e6,
            "safety_factor": yield_strength / stress, "natural_frequency_hz": fn}


def reproduce_2_3(g: PBDAMGeometry | None = None, *, refines: tuple[int, ...] = REFINES) -> dict:
    """Table 2.3 at the book's hinge: models 1-3 (with and without the hinge roots), frame, FEM at each refinement.

    Returns ``{"table": "2.3", "rows": [...], "book": {...}, "checks": [...], "convergence": [...], "note": ...}``;
    the checks are the issue's: amplification within 10 % of the book's; models 2, 3 and the frame within 5 %
    of the FEM (finest mesh) in amplification and 10 % in input stiffness.
    """
    g = g or PBDAMGeometry()
    rows = []
    for model, rc, label in (("1", False, "1 (rigid links)"), ("2", False, "2 (book's form)"),
                             ("2", True, "2 (+ hinge roots)"), ("3", False, "3 (book's form)"),
                             ("3", True, "3 (+ hinge roots)")):
        r = evaluate(g, model, design_input=INPUT_STRESS, root_compliance=rc)
        rows.append(_row(label, r.amplification, r.input_stiffness, r.max_stress, r.natural_frequencies[0],
                         g.yield_strength))
    fr = build_frame(g)
    st = frame_statics(g, INPUT_STRESS, fr)
    rows.append(_row("frame", st.amplification, st.input_stiffness, st.max_hinge_stress,
                     float(frame_modes(g, 1, fr)[0][0]), g.yield_strength))
    conv = []
    for r in refines:
        res = fem_analysis(g, refine=r, dx=INPUT_STRESS, n_modes=3)
        conv.append({"refine": r, "elements": int(res.n_elements), "dofs": int(res.n_dofs),
                     "amplification": res.amplification,
                     "input_stiffness_n_per_m": res.input_stiffness, "max_stress_mpa": res.max_stress / 1e6,
                     "modes_hz": [float(f) for f in res.frequencies]})
    fem = conv[-1]
    rows.append(_row(f"fem (refine {fem['refine']})", fem["amplification"], fem["input_stiffness_n_per_m"],
                     fem["max_stress_mpa"] * 1e6, fem["modes_hz"][0], g.yield_strength))
    def check(name: str, items: list[tuple[str, float, float]]) -> dict:
        rows_ = [{"quantity": q, "rel": rel, "limit": lim} for q, rel, lim in items]
        return {"name": name, "items": rows_, "pass": all(abs(r["rel"]) <= r["limit"] for r in rows_)}

    checks = [check("fem vs book", [("amplification", fem["amplification"] / BOOK_2_3["amplification"] - 1, 0.10)])]
    for row in rows:
        if row["model"] in ("2 (+ hinge roots)", "3 (+ hinge roots)", "frame"):
            checks.append(check(f"{row['model']} vs fem", [
                ("amplification", row["amplification"] / fem["amplification"] - 1, 0.05),
                ("input stiffness", row["input_stiffness_n_per_m"] / fem["input_stiffness_n_per_m"] - 1, 0.10)]))
    return {"table": "2.3", "geometry": {k: v for k, v in g.to_dict().items()}, "rows": rows, "book": BOOK_2_3,
            "checks": checks, "convergence": conv, "conditions": "static: 5 um / 10 um each side, bottom clamped",
            "note": NOTE_2_3}


def reproduce_2_4(g: PBDAMGeometry | None = None, *, refine: int = 2) -> dict:
    """Table 2.4: the first six modes, FEM and frame, beside the book's.

    Returns ``{"table": "2.4", "rows": [{"mode", "fem_hz", "frame_hz", "frame_vs_fem", "book_hz"}], ...}``.
    """
    g = g or PBDAMGeometry()
    res = fem_analysis(g, refine=refine)
    ff, _ = frame_modes(g, 6)
    rows = [{"mode": i + 1, "fem_hz": float(fe), "frame_hz": float(fr), "frame_vs_fem": float(fr / fe - 1),
             "book_hz": b} for i, (fe, fr, b) in enumerate(zip(res.frequencies, ff, BOOK_2_4))]
    worst3 = max(abs(r["frame_vs_fem"]) for r in rows[:3])
    return {"table": "2.4", "rows": rows, "frame_vs_fem_first3_max": worst3, "pass_first3_within_10pct": worst3 <= 0.10,
            "conditions": f"modes: bottom platform clamped, piezo out; FEM refine {refine}",
            "note": ("The book's 41.91 Hz first mode 'comes from the outer link of the output platform', a part "
                     "whose shape the book does not give and our layout does not have; its Table 2.3 gives "
                     "213 Hz for the same mechanism, which is none of Table 2.4's modes. Ours are the modes of "
                     "our documented layout, the working mode first (blocks out, needle platform down: the "
                     "Lagrangian's mode); the shapes are in pbdam_modes.png (--out).")}


def design_figures(g: PBDAMGeometry, out, *, refine: int = 2) -> list:
    """Deformed shape (5 um each side) and the first six modes, FEM with the frame drawn over, as PNG."""
    from ..reports.design_plots import plot_deformed, plot_modes

    res = fem_analysis(g, refine=refine, dx=INPUT_OUTPUT)
    fr = build_frame(g)
    st = frame_statics(g, INPUT_OUTPUT, fr)
    ff, shapes = frame_modes(g, 6, fr)
    return [plot_deformed(res, fr, st.displacements, out / "pbdam_deformed.png"),
            plot_modes(res, fr, ff, shapes, out / "pbdam_modes.png")]
