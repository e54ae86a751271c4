"""PBDAM design: model 3 and its limits, the quarter reduction, frame, FEM, Lagrangian, optimizer, files, CLI."""

import json
from dataclasses import replace

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.design import pbdam as pb
from cellpuncture.design.evaluate import MODELS, evaluate
from cellpuncture.design.fem import fem_analysis, mesh_pbdam
from cellpuncture.design.frame import Frame
from cellpuncture.design.geometry_file import geometry_from_dict, geometry_to_toml, load_geometry
from cellpuncture.design.layout import layout
from cellpuncture.design.optimize import BOUNDS_MM, optimize
from cellpuncture.design.pbdam_frame import build_frame, frame_modes, frame_statics
from cellpuncture.reproduce.table_2 import reproduce_2_3, reproduce_2_4

G = pb.PBDAMGeometry()


def test_quarter_matches_an_explicit_solve_of_the_link_stiffness():
    k_par, k_perp, alpha = 3e5, 150.0, np.deg2rad(7.0)
    e = np.array([np.cos(alpha), -np.sin(alpha)])  # platform -> block
    n = np.array([np.sin(alpha), np.cos(alpha)])
    K = k_par * np.outer(e, e) + k_perp * np.outer(n, n)  # block-end stiffness in (x, y)
    dx = 1e-6
    dyb = -K[1, 0] * dx / K[1, 1]  # F_y = 0
    fx = K[0, 0] * dx + K[0, 1] * dyb
    amp, kq = pb.quarter(k_par, k_perp, alpha)
    assert amp == pytest.approx(dyb / dx, rel=1e-12) and kq == pytest.approx(fx / dx, rel=1e-12)
    assert pb.quarter(np.inf, k_perp, alpha) == pytest.approx((1 / np.tan(alpha), k_perp / np.sin(alpha) ** 2))


def test_model3_is_the_guided_beam_formula_for_a_uniform_link():
    g = replace(G, c=G.t * (1 + 1e-9))  # rigid beam as thin as the hinges: one prismatic beam
    ei = g.E * g.w * g.t ** 3 / 12
    assert pb.link_perp_stiffness(g, root_compliance=False) == pytest.approx(12 * ei / g.l ** 3, rel=1e-6)


def test_model3_tends_to_model2_as_the_hinges_shorten():
    # short hinges on a stiff beam: the chain becomes two pivots at the hinges' centres, a + b apart
    g = replace(G, a=0.05e-3, c=4.9e-3)
    k3 = pb.link_perp_stiffness(g, root_compliance=False)
    k2 = 2 * g.hinge_kr / g.pivot_length ** 2
    assert k3 == pytest.approx(k2, rel=0.01)


def test_root_compliance_softens_and_vanishes_for_slender_hinges():
    for m in (pb.model2, pb.model3):
        assert m(G)[1] < m(G, root_compliance=False)[1]
    slim = replace(G, t=0.25e-3, a=5e-3)
    loss = [1 - pb.model3(g)[1] / pb.model3(g, root_compliance=False)[1] for g in (G, slim)]
    assert 0 < loss[1] < loss[0] < 0.15  # the roots add ~0.44 t of length per end


def test_layout_keeps_the_parts_apart_and_the_mesh_has_the_layout_area():
    lay = layout(G)
    ht, hc = lay.half_thickness
    floor = G.piezo_height / 2 + G.clearance
    assert lay.y_block[0] - ht >= floor - 1e-15 and lay.y_block[0] + G.a * np.sin(G.alpha) - hc >= floor - 1e-15
    assert lay.platform_y0 == pytest.approx(floor)
    p, t = mesh_pbdam(G, 1)
    a = p[t]
    area = 0.5 * np.abs((a[:, 1, 0] - a[:, 0, 0]) * (a[:, 2, 1] - a[:, 0, 1])
                        - (a[:, 2, 0] - a[:, 0, 0]) * (a[:, 1, 1] - a[:, 0, 1])).sum()
    expect = (2 * G.block_width * 2 * lay.block_half_height
              + 2 * G.platform_width * (lay.platform_y1 - lay.platform_y0) + 8 * (2 * G.a * G.t + G.b * G.c))
    assert area == pytest.approx(expect, rel=1e-9)
    # conforming: every edge belongs to one triangle (boundary) or two (interior), never more
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert counts.max() == 2


def test_the_frame_tends_to_model3_as_blocks_and_platforms_stiffen():
    gaps = []
    for w in (4e-3, 10e-3, 20e-3):
        g = replace(G, block_width=w, platform_width=w)
        gaps.append(pb.model3(g, root_compliance=False)[0] - frame_statics(g).amplification)
    assert gaps[0] > gaps[1] > gaps[2] > 0 and gaps[2] < 0.005 * pb.model3(G)[0]


def test_timoshenko_cantilever_adds_the_shear_deflection():
    L, b, h, E, nu = 0.02, 0.01, 0.01, 2e11, 0.3
    G_ = E / (2 * (1 + nu))
    n = 4
    x = np.linspace(0, L, n + 1)
    fr = Frame(np.column_stack([x, 0 * x]), np.column_stack([np.arange(n), np.arange(1, n + 1)]), E, b * h,
               b * h ** 3 / 12, 7800.0, h / 2, fixed=[0, 1, 2], G=G_)
    d = fr.solve({3 * n + 1: 1.0})
    expect = L ** 3 / (3 * E * b * h ** 3 / 12) + L / (5 / 6 * G_ * b * h)
    assert d[3 * n + 1] == pytest.approx(expect, rel=1e-9)


def test_fem_converges_and_agrees_with_the_frame_and_the_models():
    r1, r2 = fem_analysis(G, refine=1, n_modes=3), fem_analysis(G, refine=2, n_modes=3)
    assert abs(r2.amplification / r1.amplification - 1) < 1e-3
    assert abs(r2.input_stiffness / r1.input_stiffness - 1) < 0.03 and r2.input_stiffness < r1.input_stiffness
    assert np.all(np.abs(r2.frequencies / r1.frequencies - 1) < 0.02)
    fr = frame_statics(G)
    assert fr.amplification == pytest.approx(r2.amplification, rel=0.02)
    assert fr.input_stiffness == pytest.approx(r2.input_stiffness, rel=0.10)
    ff, _ = frame_modes(G, 3)
    assert np.all(np.abs(ff / r2.frequencies - 1) < 0.10)
    # the Lagrangian working mode is the first mode
    amp, kq = pb.model3(G)
    assert pb.lagrange_frequency(G, amp, pb.input_stiffness(kq)) == pytest.approx(r2.frequencies[0], rel=0.05)


def test_table_2_3_meets_the_issue_s_targets():
    res = reproduce_2_3(refines=(1, 2))
    assert all(c["pass"] for c in res["checks"]), res["checks"]
    fem = res["rows"][-1]
    assert fem["amplification"] == pytest.approx(8.99, rel=0.10)
    assert fem["output_um"] == pytest.approx(2 * 5 * fem["amplification"])
    # the hinge stress at 10 um a side is the book's order (1 MPa)
    frame = next(r for r in res["rows"] if r["model"] == "frame")
    assert 0.5 < frame["max_stress_mpa"] < 2.0


def test_table_2_4_first_three_modes_frame_within_10_percent_of_fem():
    res = reproduce_2_4(refine=1)
    assert res["pass_first3_within_10pct"] and len(res["rows"]) == 6
    assert [r["book_hz"] for r in res["rows"]] == [41.91, 135.82, 160.85, 328.75, 387.11, 708.05]


def _feasible(res) -> bool:
    return (res.amplification > 8 - 1e-9 and res.safety_factor > 10 and res.frequency > 200
            and res.input_stiffness < 5e6)


def test_optimizer_model3_meets_the_constraints_within_the_ranges_and_repeats():
    a, b = optimize(model="3", seed=3), optimize(model="3", seed=3)
    assert a.geometry == b.geometry and a.constraints_satisfied and _feasible(a)
    for name, (lo, hi) in BOUNDS_MM.items():
        assert lo <= getattr(a.geometry, name) * 1e3 <= hi
    assert a.check["model"] == "frame" and "book" in a.to_json() and a.explanation


def test_optimizer_frame_meets_the_constraints_and_repeats():
    a = optimize(model="frame", seed=1, maxiter=12, popsize=6)
    b = optimize(model="frame", seed=1, maxiter=12, popsize=6)
    assert a.geometry == b.geometry and a.constraints_satisfied and _feasible(a)
    j = a.to_json()
    for key in ("a_mm", "b_mm", "c_mm", "t_mm", "constraints_satisfied", "evaluations", "wall_s"):
        assert key in j


def test_geometry_files_round_trip_and_refuse_bad_values(tmp_path):
    g = replace(G, a=2.5e-3, alpha=np.deg2rad(7.0), output_mass=1e-3)
    p = tmp_path / "g.toml"
    p.write_text(geometry_to_toml(g))
    back = load_geometry(p)
    for f in ("a", "alpha", "output_mass", "w"):
        assert getattr(back, f) == pytest.approx(getattr(g, f), rel=1e-12)
    bad = [({"a_mm": -1.0}, "a_mm"), ({"t_mm": 0.0}, "t_mm"), ({"b_mm": 500.0}, "b_mm"), ({"t_mm": 5.0}, "t ="),
           ({"link_gap_mm": 0.0}, "link_gap_mm"), ({"alpha_deg": "6"}, "alpha_deg"), ({"zz": 1.0}, "zz")]
    for content, name in bad:
        with pytest.raises(ConfigError, match=name):
            geometry_from_dict({"geometry": content})
    with pytest.raises(ConfigError, match="intersect"):
        replace(G, link_gap=0.0)
    with pytest.raises(ConfigError, match="table"):
        geometry_from_dict({"plant": {}})


def test_evaluate_reports_every_model_and_refuses_unknown_ones():
    for m in MODELS[:4]:
        r = evaluate(G, m)
        assert 8 < r.amplification < 10 and 2e4 < r.input_stiffness < 4e4 and r.safety_factor > 10
    assert len(evaluate(G, "frame").natural_frequencies) == 6
    with pytest.raises(ConfigError, match="model"):
        evaluate(G, "4")


def test_cli_design_evaluate_and_optimize_json(capsys, tmp_path):
    assert main(["design", "evaluate", "--model", "frame", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"model", "amplification", "input_stiffness_n_per_m", "natural_frequencies_hz",
                        "max_stress_mpa", "safety_factor"}
    assert out["natural_frequencies_hz"] == sorted(out["natural_frequencies_hz"])
    assert main(["design", "optimize", "--model", "3", "--seed", "2", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["constraints_satisfied"] and {"a_mm", "b_mm", "c_mm", "t_mm", "evaluations", "wall_s"} <= set(out)
    assert (tmp_path / "optimum.toml").exists() and (tmp_path / "pbdam_modes.png").exists()
    assert load_geometry(tmp_path / "optimum.toml").t == pytest.approx(out["t_mm"] * 1e-3)


def test_cli_refuses_a_bad_geometry_file_in_one_line(capsys, tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[geometry]\nc_mm = 0\n")
    assert main(["design", "evaluate", "--geometry", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "c_mm" in err and "Traceback" not in err


def test_the_frame_has_the_book_s_sixteen_hinges_two_beams_each():
    fr = build_frame(G)
    assert len(fr.hinge_elements) == 16 * 2
    assert np.allclose(fr.frame.A[fr.hinge_elements], G.w * G.t)


@pytest.mark.slow
def test_default_optimizer_run_meets_every_constraint_in_both_models():
    res = optimize(seed=0, check_fem=True)  # the frame drives it; model 3 and the FEM check it
    assert res.model == "frame" and res.constraints_satisfied and _feasible(res)
    assert res.check["constraints_satisfied"] and res.fem_check["constraints_satisfied"]


def test_pareto_front_trades_frequency_for_amplification(capsys, tmp_path):
    from cellpuncture.design.optimize import pareto

    front = pareto(points=4)
    ok = [p for p in front if p["feasible"]]
    assert len(ok) >= 3
    assert all(p["amplification"] >= p["min_amplification"] - 1e-9 for p in ok)
    amps, fns = [p["amplification"] for p in ok], [p["natural_frequency_hz"] for p in ok]
    assert amps == sorted(amps) and fns == sorted(fns, reverse=True)
    assert main(["design", "pareto", "--points", "2", "--out", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["front"] and (tmp_path / "pareto.png").exists()
    with pytest.raises(ConfigError, match="points"):
        pareto(points=1)


def test_optimizer_says_when_no_design_meets_the_constraints():
    from cellpuncture.design.optimize import DesignLimits

    with pytest.raises(ConfigError, match="no design"):
        optimize(model="3", seed=0, limits=DesignLimits(min_frequency=1e5), maxiter=20)
    with pytest.raises(ConfigError, match="model"):
        optimize(model="fem")
