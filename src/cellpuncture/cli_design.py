"""The mechanism-design commands: ``design evaluate``, ``design optimize``, ``reproduce table-2.3 / table-2.4``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from .cli_common import command_group, console, out_dir_option, print_json, seed_option

design_app = command_group("Design the bridge-type displacement amplifier (ch. 2).")

_GEOMETRY_HELP = "Geometry file (TOML, [geometry] table; see the README). Default: the book's hinge in our layout."


@design_app.command("evaluate")
def evaluate_cmd(
    geometry: Optional[str] = typer.Option(None, "--geometry", help=_GEOMETRY_HELP),
    model: str = typer.Option("3", "--model", help="1, 2, 3, frame or fem."),
    design_input_um: float = typer.Option(10.0, "--design-input-um", help="Input per side for the stress [um]."),
    book_form: bool = typer.Option(False, "--book-form", help="Models 1-3 without the hinge-root compliance."),
    refine: int = typer.Option(2, "--refine", min=1, max=6, help="FEM mesh refinement (1 coarse .. 6 fine)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Amplification, input stiffness, natural frequencies, stress and safety factor of one model."""
    from .design.evaluate import evaluate
    from .design.geometry_file import load_geometry

    g = load_geometry(geometry)
    r = evaluate(g, model, design_input=design_input_um * 1e-6, root_compliance=not book_form, fem_refine=refine)
    out = r.to_json()
    if as_json:
        print_json(out)
        return
    t = Table(title=f"PBDAM, model {r.model}")
    t.add_column("quantity")
    t.add_column("value")
    t.add_row("amplification", f"{r.amplification:.3f}")
    t.add_row("input stiffness [N/m]", f"{r.input_stiffness:.4g}")
    t.add_row("natural frequencies [Hz]", ", ".join(f"{f:.1f}" for f in r.natural_frequencies))
    t.add_row(escape(f"max stress at {design_input_um:g} um a side [MPa]"), f"{r.max_stress / 1e6:.3f}")
    t.add_row("safety factor", f"{r.safety_factor:.1f}")
    console.print(t)


@design_app.command("optimize")
def optimize_cmd(
    seed: int = seed_option(help="Seed of the differential evolution."),
    model: str = typer.Option("frame", "--model", help="frame (default) or 3 (the book's model 3, faster)."),
    geometry: Optional[str] = typer.Option(None, "--geometry", help=_GEOMETRY_HELP + " (a, b, c, t are searched)"),
    out: Optional[str] = out_dir_option(help="Directory: optimum.toml, optimize.json, figures."),
    check_fem: bool = typer.Option(False, "--check-fem", help="Also check the optimum with the FEM (~1 s)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Maximise the natural frequency over (a, b, c, t) in Table 2.2's ranges under Table 2.1's constraints."""
    from .design.geometry_file import geometry_to_toml, load_geometry
    from .design.optimize import optimize

    res = optimize(load_geometry(geometry), model=model, seed=seed, check_fem=check_fem)
    out_json = res.to_json()
    if out:
        from .reproduce.table_2 import design_figures

        d = Path(out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "optimum.toml").write_text(geometry_to_toml(res.geometry), encoding="utf-8")
        (d / "optimize.json").write_text(json.dumps(out_json, indent=1), encoding="utf-8")
        out_json["files"] = [str(d / "optimum.toml"), str(d / "optimize.json"),
                             *map(str, design_figures(res.geometry, d))]
    if as_json:
        print_json(out_json)
        return
    t = Table(title=f"Optimum (model {res.model}; seed {seed}) beside the book's")
    for c in ("", "a [mm]", "b [mm]", "c [mm]", "t [mm]", "amplification", "k_in [N/m]", "fn [Hz]", "safety"):
        t.add_column(escape(c))
    g = res.geometry
    t.add_row("ours", f"{g.a * 1e3:.4f}", f"{g.b * 1e3:.4f}", f"{g.c * 1e3:.4f}", f"{g.t * 1e3:.4f}",
              f"{res.amplification:.2f}", f"{res.input_stiffness:.3g}", f"{res.frequency:.1f}",
              f"{res.safety_factor:.1f}")
    ck = res.check
    t.add_row(f"check: model {ck['model']}", "", "", "", "", f"{ck['amplification']:.2f}",
              f"{ck['input_stiffness_n_per_m']:.3g}", f"{ck['natural_frequencies_hz'][0]:.1f}",
              f"{ck['safety_factor']:.1f}")
    if res.fem_check:
        fc = res.fem_check
        t.add_row("check: FEM", "", "", "", "", f"{fc['amplification']:.2f}", f"{fc['input_stiffness_n_per_m']:.3g}",
                  f"{fc['natural_frequencies_hz'][0]:.1f}", f"{fc['safety_factor']:.1f}")
    b = out_json["book"]
    t.add_row("book", f"{b['a_mm']}", f"{b['b_mm']}", f"{b['c_mm']}", f"{b['t_mm']}", "", "",
              f"{b['natural_frequency_hz']}", "")
    console.print(t)
    console.print(f"constraints satisfied: {res.constraints_satisfied} (active: {', '.join(res.active) or 'none'}); "
                  f"check model satisfies them: {ck['constraints_satisfied']}"
                  + (f"; the FEM: {res.fem_check['constraints_satisfied']}" if res.fem_check else "")
                  + f"; {res.evaluations} evaluations "
                  f"in {res.wall_s:.1f} s")
    console.print(escape(res.explanation))
    if out:
        console.print(f"wrote {out}")


@design_app.command("pareto")
def pareto_cmd(
    points: int = typer.Option(6, "--points", help="Amplification floors from 8 to 0.97 cot(alpha)."),
    model: str = typer.Option("3", "--model", help="3 (default, ~2 s a point) or frame (~30 s a point)."),
    seed: int = seed_option(help="Seed of each search."),
    geometry: Optional[str] = typer.Option(None, "--geometry", help=_GEOMETRY_HELP),
    out: Optional[str] = out_dir_option(help="Directory: pareto.csv and pareto.png."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Amplification against natural frequency: the optimum under a rising amplification floor."""
    from .design.geometry_file import load_geometry
    from .design.optimize import pareto

    front = pareto(load_geometry(geometry), model=model, seed=seed, points=points)
    res = {"model": model, "seed": seed, "front": front}
    if out:
        from .reports.design_plots import plot_pareto

        d = Path(out)
        d.mkdir(parents=True, exist_ok=True)
        keys = [k for k in front[0]]
        lines = [",".join(keys)] + [",".join(str(p.get(k, "")) for k in keys) for p in front]
        (d / "pareto.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
        res["files"] = [str(d / "pareto.csv"), str(plot_pareto(front, model, d / "pareto.png"))]
    if as_json:
        print_json(res)
        return
    t = Table(title=f"Pareto front, model {model} (check: the other model)")
    for c in ("A floor", "A", "fn [Hz]", "safety", "a, b, c, t [mm]", "check A", "check fn [Hz]"):
        t.add_column(escape(c))
    for p in front:
        if not p["feasible"]:
            t.add_row(f"{p['min_amplification']:.2f}", "infeasible", "", "", "", "", "")
            continue
        t.add_row(f"{p['min_amplification']:.2f}", f"{p['amplification']:.2f}", f"{p['natural_frequency_hz']:.0f}",
                  f"{p['safety_factor']:.1f}", ", ".join(f"{p[k]:.3f}" for k in ("a_mm", "b_mm", "c_mm", "t_mm")),
                  f"{p['check_amplification']:.2f}", f"{p['check_frequency_hz']:.0f}")
    console.print(t)


def table_2_3_cmd(
    geometry: Optional[str] = typer.Option(None, "--geometry", help=_GEOMETRY_HELP),
    out: Optional[str] = out_dir_option(help="Directory for the figures (deformed shape, modes)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Table 2.3: amplification, input stiffness, stress and safety of every model beside the book's FEA."""
    from .design.geometry_file import load_geometry
    from .reproduce.table_2 import design_figures, reproduce_2_3

    g = load_geometry(geometry)
    res = reproduce_2_3(g)
    if out:
        res["files"] = [str(p) for p in design_figures(g, Path(out))]
    if as_json:
        print_json(res)
        return
    t = Table(title="Table 2.3 (ours; book's FEA in the last row)")
    for c in ("model", "output [um] (5 um/side)", "amplification", "k_in [N/m]", "stress [MPa] (10 um/side)",
              "safety", "fn [Hz]"):
        t.add_column(escape(c))
    for r in res["rows"]:
        t.add_row(escape(r["model"]), f"{r['output_um']:.2f}", f"{r['amplification']:.3f}",
                  f"{r['input_stiffness_n_per_m']:.4g}", f"{r['max_stress_mpa']:.3f}", f"{r['safety_factor']:.1f}",
                  f"{r['natural_frequency_hz']:.1f}")
    b = res["book"]
    t.add_row("book (FEA)", f"{b['output_um']}", f"{b['amplification']}", f"{b['input_stiffness_n_per_m']:.3g}",
              f"{b['max_stress_mpa']}", f"{b['safety_factor']:g}", f"{b['natural_frequency_hz']}")
    console.print(t)
    for c in res["convergence"]:
        console.print(f"FEM refine {c['refine']}: {c['elements']} elements, {c['dofs']} dofs: amplification "
                      f"{c['amplification']:.4f}, k_in {c['input_stiffness_n_per_m']:.5g} N/m, stress "
                      f"{c['max_stress_mpa']:.3f} MPa, modes {', '.join(f'{f:.1f}' for f in c['modes_hz'])} Hz")
    for c in res["checks"]:
        parts = "; ".join(f"{i['quantity']} {i['rel']:+.1%} (limit {i['limit']:.0%})" for i in c["items"])
        console.print(escape(f"check {c['name']}: {parts} -> {'pass' if c['pass'] else 'MISS'}"))
    console.print(escape("note: " + res["note"]))


def table_2_4_cmd(
    geometry: Optional[str] = typer.Option(None, "--geometry", help=_GEOMETRY_HELP),
    refine: int = typer.Option(2, "--refine", min=1, max=6, help="FEM mesh refinement."),
    out: Optional[str] = out_dir_option(help="Directory for the figures (deformed shape, modes)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Table 2.4: the first six modes, FEM and frame, beside the book's."""
    from .design.geometry_file import load_geometry
    from .reproduce.table_2 import design_figures, reproduce_2_4

    g = load_geometry(geometry)
    res = reproduce_2_4(g, refine=refine)
    if out:
        res["files"] = [str(p) for p in design_figures(g, Path(out), refine=refine)]
    if as_json:
        print_json(res)
        return
    t = Table(title="Table 2.4: first six modes [Hz]")
    for c in ("mode", "FEM (ours)", "frame (ours)", "frame vs FEM", "book"):
        t.add_column(c)
    for r in res["rows"]:
        t.add_row(str(r["mode"]), f"{r['fem_hz']:.1f}", f"{r['frame_hz']:.1f}", f"{r['frame_vs_fem']:+.1%}",
                  f"{r['book_hz']}")
    console.print(t)
    console.print(f"frame vs FEM, first three modes: largest difference {res['frame_vs_fem_first3_max']:.1%} "
                  f"({'within' if res['pass_first3_within_10pct'] else 'beyond'} 10 %)")
    console.print(escape("note: " + res["note"]))
