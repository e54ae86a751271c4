"""The puncture commands: ``puncture`` (with ``--compare``), ``embryos``, ``sensor``, ``detect-rupture``,
``reproduce force-tracking`` and ``reproduce hybrid`` (chapters 7-8)."""

from __future__ import annotations

import sys
from dataclasses import replace
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from .cli_common import (console, format_value, out_dir_option, out_file_option, pitch_mm_option, print_figures,
                         print_json, rule_options, seed_option, setting_options, survival_options)
from .plant.catalogue import DEFAULT_PLANT

_SETTINGS = setting_options()
_RULES = rule_options()
_SURVIVAL = survival_options()
_SENSOR_FILE = typer.Option(None, "--sensor-file",
                            help="Force sensor file (TOML): a lab's own flexure, bridge and ADC (`cellpuncture "
                                 "sensor --template` writes the built-in one; default: built in).")


def puncture_cmd(
    embryos: int = typer.Option(20, "--embryos", help="Embryos in the row."),
    stage: str = typer.Option("gastrula", "--stage", help="blastula | gastrula | pharyngula | prehatching | mixed"),
    mode: str = typer.Option("hybrid", "--mode", help="hybrid | position | force | hard-switch"),
    force_law: str = typer.Option("tde-pid-force", "--force-law", help="tde-pid-force | pid-force"),
    needle_observer: bool = typer.Option(False, "--needle-observer/--no-needle-observer",
                                         help="After the rupture, feed the position law the needle's "
                                              "predicted ring (0.1 ms steps only; README)."),
    unload_held_force: bool = typer.Option(False, "--unload-held-force/--no-unload-held-force",
                                           help="After the rupture, unload the force law's held output by the "
                                                "released load's worth (hybrid; README)."),
    way_out: str = typer.Option("blend", "--way-out", help="After the rupture: blend (the book's hand-back) | "
                                                           "lq (the LQ way out; README)."),
    way_out_slew: Optional[float] = typer.Option(None, "--way-out-slew",
                                                 help="The way out's slew limit [V/s]: the command changes by at "
                                                      "most this times the step a sample (the LQ way out's "
                                                      "within its law; any other way out's from the rupture's "
                                                      "detection until on target; README; default: none)."),
    way_out_rate: Optional[float] = typer.Option(None, "--way-out-rate",
                                                 help="The LQ way out's cost: a voltage change at this rate costs "
                                                      "as much as 1 um off the plan [V/s] (default 250; larger "
                                                      "brakes harder: README, shallow targets)."),
    way_out_plan: str = typer.Option("stage", "--way-out-plan",
                                     help="The LQ way out's plan to the target: stage (from where the stage is, "
                                          "as the blend's) | rest (from where the released stage would come to "
                                          "rest; until stop 34)."),
    force_slew: Optional[float] = typer.Option(None, "--force-slew",
                                               help="The force law's slew limit [V/s] (its output changes by at "
                                                    "most this times the step a sample; default: none)."),
    idle_reference: str = _RULES["idle_reference"],
    drop_gate: bool = _RULES["drop_gate"],
    seed: int = seed_option(help="Seed of the embryos and every noise."),
    conditions: str = typer.Option("sim", "--conditions", help="sim | hil"),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="The piezo stage, also the laws' nominal model: "
                                                             "catalogue name or plant file (TOML; `identify all "
                                                             "--out` writes one from a rig's records)."),
    pitch_mm: float = pitch_mm_option(help="Between two embryos of the row [mm] (the XYZ stage's move, in the "
                                           "cycle)."),
    stage_speed_mm_s: Optional[float] = typer.Option(None, "--stage-speed-mm-s",
                                                     help="The XYZ stage's top speed [mm/s]: the move between "
                                                          "embryos is stretched so that its peak speed does not "
                                                          "pass it (default: the ch. 9 stage's 0.25 s move at any "
                                                          "pitch)."),
    embryo_file: Optional[str] = typer.Option(None, "--embryo-file",
                                              help="Embryo file (TOML): chorion mechanics per stage "
                                                   "(`cellpuncture embryos --template` writes the built-in one)."),
    sensor_file: Optional[str] = _SENSOR_FILE,
    survival_deformation_um: Optional[float] = _SURVIVAL["survival_deformation_um"],
    survival_tip_um: Optional[float] = _SURVIVAL["survival_tip_um"],
    force_limit_mn: Optional[float] = _SETTINGS["force_limit_mn"],
    travel_limit_um: Optional[float] = _SETTINGS["travel_limit_um"],
    past_target_limit_um: Optional[float] = _SETTINGS["past_target_limit_um"],
    puncture_timeout_s: Optional[float] = _SETTINGS["puncture_timeout_s"],
    target_depth_um: Optional[float] = _SETTINGS["target_depth_um"],
    approach_speed_um_s: Optional[float] = _SETTINGS["approach_speed_um_s"],
    scheduler: Optional[str] = typer.Option(None, "--scheduler",
                                            help="Dask scheduler address (optional 'distributed' extra)."),
    workers: Optional[int] = typer.Option(None, "--workers",
                                          help="Threads on this machine (default: one per core; a Dask cluster "
                                               "given by --scheduler sets its own). Any number gives the same "
                                               "results."),
    out: Optional[str] = out_dir_option(help="Directory for embryos.csv, campaign.h5, puncture.png "
                                                        "(with --compare: one folder per mode)."),
    compare: Optional[str] = typer.Option(None, "--compare",
                                          help="Also puncture the same seeded row in these modes (comma-separated, "
                                               "e.g. position,hard-switch): summaries side by side and the "
                                               "embryo-by-embryo differences with 95 % intervals."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Puncture a row of zebrafish embryos autonomously on the simulator; print the campaign summary."""
    from .puncture.campaign import CampaignSpec, run_campaign, write_campaign
    from .puncture.options import options_si

    spec = CampaignSpec(embryos=embryos, stage=stage, mode=mode, conditions=conditions, seed=seed,
                        plant=plant, pitch_m=pitch_mm * 1e-3, force_law=force_law, needle_observer=needle_observer,
                        unload_held_force=unload_held_force, way_out=way_out, way_out_slew_v_per_s=way_out_slew,
                        force_slew_v_per_s=force_slew, embryo_file=embryo_file, idle_reference=idle_reference,
                        drop_gate=drop_gate, way_out_rate_v_per_s=way_out_rate, way_out_plan=way_out_plan,
                        sensor_file=sensor_file,
                        survival_deformation_m=_si(survival_deformation_um, 1e6),
                        survival_tip_overshoot_m=_si(survival_tip_um, 1e6),
                        stage_speed_m_per_s=None if stage_speed_mm_s is None else stage_speed_mm_s * 1e-3,
                        **options_si({"force_limit_mn": force_limit_mn, "travel_limit_um": travel_limit_um,
                                      "past_target_limit_um": past_target_limit_um,
                                      "puncture_timeout_s": puncture_timeout_s, "target_depth_um": target_depth_um,
                                      "approach_speed_um_s": approach_speed_um_s}))
    if compare is not None:
        _puncture_compare(spec, [m.strip() for m in compare.split(",") if m.strip()], scheduler, workers, out,
                          as_json)
        return
    res = run_campaign(spec, scheduler=scheduler, workers=workers)
    summary = res["summary"]
    if out is not None:
        summary = {**summary, "files": write_campaign(res, spec, out)}
    if as_json:
        print_json(summary)
        return
    print_figures(f"{embryos} {stage} embryos, {mode} mode, {conditions} conditions", summary, skip=("files",))
    note = survival_note(summary)
    if note:
        console.print(escape(note))
    for p in summary.get("files", []):
        console.print(f"wrote {p}")


def _si(value: float | None, scale: float) -> float | None:
    """An option's value in SI, divided by its unit's ``scale`` from SI (``None`` kept: the default)."""
    return None if value is None else value / scale


def survival_note(summary: dict) -> str | None:
    """A line on the embryos a campaign lost to the tip's overshoot (``None``: none), pointing to the
    README's table of how far past the target each mode and way out carries the tip."""
    lost = summary["survival_lost_to"]["tip_overshoot"]
    if not lost:
        return None
    done = summary["outcomes"].get("done", 0)
    return (f"note: {summary['mode']} mode: {lost} of the {done} done embryos lost to the tip's overshoot (more "
            f"than {summary['survival_tip_um']:g} um past the {summary['target_depth_um']:g} um target; the done "
            f"embryos' mean {summary['mean_tip_overshoot_um']:.2f} um). README, 'Choosing the settings': how far "
            f"past the target each mode and way out carries the tip after the tear, shallow targets included.")


def embryos_cmd(
    embryo_file: Optional[str] = typer.Option(None, "--embryo-file", help="Embryo file (TOML); default: built in."),
    template: bool = typer.Option(False, "--template", help="Print the embryo file of these embryos (TOML)."),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="The stage whose stroke they must fit: catalogue "
                                                             "name or plant file (TOML)."),
    sensor_file: Optional[str] = _SENSOR_FILE,
    target_depth_um: Optional[float] = _SETTINGS["target_depth_um"],
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """List the embryos a campaign draws from: chorion mechanics, deformation and stroke per stage."""
    from .core.config import resolve_plant
    from .plant.contact import resolve_embryos
    from .plant.sensor_file import resolve_force_sensor
    from .puncture.options import check_options, options_si
    from .puncture.stroke import stroke_budget
    from .puncture.supervisor import PunctureSettings

    model = resolve_embryos(embryo_file)
    if template:
        sys.stdout.write(model.to_toml())
        return
    cfg = resolve_plant(plant)  # read once for every stage's row
    sensor = resolve_force_sensor(sensor_file)
    depth = check_options(options_si({"target_depth_um": target_depth_um}), stroke_m=cfg.stroke_m,
                          sensor_range_n=sensor.reads_n, defaults=False)
    settings = PunctureSettings(**depth)
    rows = [stroke_budget(model.embryo(name), plant=cfg, sensor=sensor, settings=settings) for name in model.stages]
    obj = {"source": model.source, "rupture_cv": model.rupture_cv, "stiffness_cv": model.stiffness_cv,
           "plant": plant, "sensor_file": sensor_file, "target_depth_um": settings.target_depth_m * 1e6,
           "stages": rows}
    if as_json:
        print_json(obj)
        return
    t = Table(title=f"embryos ({model.source}) on {plant}; lognormal spread {model.rupture_cv:.3g} (force), "
                    f"{model.stiffness_cv:.3g} (stiffness)", show_edge=False)
    cols = (("stage", "stage"), ("tears at [mN]", "rupture_force_mN"), ("k [N/mm]", "stiffness_n_per_mm"),
            ("c [N s/m]", "damping_ns_per_m"), ("deforms [um]", "deformation_um"),
            ("needs [um]", "stroke_needed_um"), ("of [um]", "stroke_um"), ("fits", "fits"))
    for label, _ in cols:
        t.add_column(escape(label), justify="left" if label == "stage" else "right", no_wrap=label == "stage")
    for r in rows:
        t.add_row(*[("yes" if r[k] else "no") if k == "fits" else
                    (f"{r[k]:.4g}" if isinstance(r[k], float) else escape(str(r[k]))) for _, k in cols])
    console.print(t)
    console.print(escape("needs: the approach gap + the deformation at rupture + the mechanism's and the "
                         "sensor's compliance at the rupture force + the target depth, against the stroke "
                         "(d v_max less the hysteresis at 0 V); a puncture that needs more trips and retracts"))


def identify_embryos_cmd(
    row: list[str] = typer.Option(..., "--row", help="STAGE=PATH: a rig row's --out directory, a rig puncture's "
                                                     "record, or a trace from any rig (CSV t,f_mN,y_um or .mat: "
                                                     "one puncture), its embryos all of that stage (repeat for "
                                                     "more stages, rows or traces)."),
    embryo_file: Optional[str] = typer.Option(None, "--embryo-file", help="The embryo file the fit starts from: "
                                                                          "its other stages, each stage's damping "
                                                                          "and the common keys kept (default: "
                                                                          "built in)."),
    flexure_n_per_mm: Optional[float] = typer.Option(None, "--flexure-n-per-mm",
                                                     help="The force sensor's flexure [N/mm] (default: what each "
                                                          "record says; 10 for a trace, or a record older than "
                                                          "stop 38)."),
    laser_delay_samples: Optional[int] = typer.Option(None, "--laser-delay-samples",
                                                      help="The laser's delay [samples] (default: what each record "
                                                           "says; 1 for a record older than stop 38, 0 for a "
                                                           "trace)."),
    out: Optional[str] = out_file_option(help="Embryo file to write (TOML), for puncture --embryo-file.",
                                         required=False),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """A lab's embryos from its rig's punctures: each chorion's rupture force and stiffness, and the embryo
    file they make (the simulator then draws a lab's own embryos)."""
    import re
    from pathlib import Path

    from .core.errors import ConfigError
    from .plant.contact import load_embryo_model, resolve_embryos
    from .puncture.detection import trace_paths
    from .puncture.embryo_fit import fit_embryos, record_chorion, trace_chorion

    if flexure_n_per_mm is not None and not 0.0 < flexure_n_per_mm <= 1e5:
        raise ConfigError(f"--flexure-n-per-mm = {flexure_n_per_mm!r} is out of range (valid: 0 < value <= 1e5)")
    if laser_delay_samples is not None and not 0 <= laser_delay_samples <= 1000:
        raise ConfigError(f"--laser-delay-samples = {laser_delay_samples!r} is out of range (valid: 0..1000)")
    base = resolve_embryos(embryo_file)
    chorions: dict[str, list] = {}
    measured, skipped = [], []
    for spec in row:
        stage, sep, path = spec.partition("=")
        if not sep or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_-]*", stage) or not path:
            raise ConfigError(f"--row = {spec!r} is not STAGE=PATH (valid: e.g. --row gastrula=out/row; a stage "
                              f"name of letters, digits, - and _)")
        fitted = chorions.setdefault(stage, [])  # (a stage none of whose records measured a chorion: refused)
        for p in trace_paths([path]):
            if p.suffix.lower() in (".h5", ".hdf5"):
                c = record_chorion(p, flexure_n_per_m=None if flexure_n_per_mm is None else flexure_n_per_mm * 1e3,
                                   laser_delay_samples=laser_delay_samples)
            else:  # a trace from any rig: t, f_mN, y_um
                c = trace_chorion(p, flexure_n_per_m=(10.0 if flexure_n_per_mm is None else flexure_n_per_mm) * 1e3,
                                  laser_delay_samples=laser_delay_samples or 0)
            if c is None:
                skipped.append(str(p))
                continue
            if c.row_stage is not None and c.row_stage != stage:
                mixed = "; a mixed row holds every stage: one row per stage" if c.row_stage == "mixed" else ""
                raise ConfigError(f"{p}: its row was punctured as --stage {c.row_stage} (a simulated row), not "
                                  f"{stage} (valid: --row {c.row_stage}=PATH{mixed})")
            fitted.append(c)
            measured.append({"stage": stage, "source": str(p), "rupture_force_mN": c.rupture_force_n * 1e3,
                             "stiffness_n_per_mm": c.stiffness_n_per_m * 1e-3, "deformation_um": c.deformation_m * 1e6,
                             "loading_readings": c.loading_readings})
    model = fit_embryos(chorions, base)
    obj = {"base": base.source, "rupture_cv": model.rupture_cv, "stiffness_cv": model.stiffness_cv,
           "stages": {name: {"embryos": len(chorions[name]), "rupture_force_mN": model.stages[name][0] * 1e3,
                             "stiffness_n_per_mm": model.stages[name][1] * 1e-3,
                             "damping_ns_per_m": model.stages[name][2]} for name in chorions},
           "punctures": measured, "not_measured": skipped, "embryo_file": None}
    if out is not None:
        try:
            rows = ", ".join(row)
            Path(out).write_text(f"# fitted by 'cellpuncture identify embryos' from {len(measured)} punctures "
                                 f"({rows}); the rest from {base.source}\n" + model.to_toml(), encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"--out = '{out}': cannot write ({exc.strerror})") from None
        try:  # what it wrote, read back as a campaign will (a chorion beyond an embryo file's ranges refused)
            load_embryo_model(out)
        except ConfigError as exc:
            Path(out).unlink(missing_ok=True)
            raise ConfigError(f"the fitted embryos are not a valid embryo file, not written: {exc}") from None
        obj["embryo_file"] = out
    if as_json:
        print_json(obj)
        return
    t = Table(title=f"embryos fitted from {len(measured)} punctures ({len(skipped)} not measured); lognormal "
                    f"spread {model.rupture_cv:.3g} (force), {model.stiffness_cv:.3g} (stiffness)", show_edge=False)
    for label in ("stage", "embryos", "tears at [mN]", "k [N/mm]", "c [N s/m] (kept)"):
        t.add_column(escape(label), justify="left" if label == "stage" else "right")
    for name, v in obj["stages"].items():
        t.add_row(escape(name), str(v["embryos"]), f"{v['rupture_force_mN']:.4g}", f"{v['stiffness_n_per_mm']:.4g}",
                  f"{v['damping_ns_per_m']:.4g}")
    console.print(t)
    if out is not None:
        print(f"wrote {out} (puncture --embryo-file {out})")
    else:
        sys.stdout.write(model.to_toml())


def sensor_cmd(
    sensor_file: Optional[str] = typer.Option(None, "--sensor-file", help="Force sensor file (TOML); default: "
                                                                          "built in."),
    port: Optional[int] = typer.Option(None, "--port", help="The sensor the emulator at this UDP port runs "
                                                            "('hil serve --embryo STAGE'), asked over UDP."),
    template: bool = typer.Option(False, "--template", help="Print the sensor file of this sensor (TOML)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """What a force sensor does (deflection, ring, resolution, range) against issue #5's specification."""
    from .core.errors import ConfigError
    from .plant.sensor_file import force_sensor_to_toml, resolve_force_sensor
    from .plant.sensors import SPEC_DEFLECTION_AT_100MN_M, SPEC_RANGE_N, SPEC_RESOLUTION_N, sensor_figures

    if port is None:
        sensor = resolve_force_sensor(sensor_file)
    else:
        from .hardware.backends.hil import emulator_sensor
        from .hardware.interfaces import DeviceGone, SensorTimeout

        if sensor_file is not None:
            raise ConfigError("--port asks the emulator for its sensor (valid: --port or --sensor-file, not both)")
        try:
            sensor = emulator_sensor(port)
        except (DeviceGone, SensorTimeout) as exc:
            raise ConfigError(f"--port = {port}: {exc} (valid: the port of a running 'cellpuncture hil serve')") \
                from None
        if sensor is None:
            raise ConfigError(f"--port = {port}: the emulator there serves no embryo, so it has no force sensor "
                              f"(valid: one started with 'cellpuncture hil serve --embryo STAGE')")
    if template:
        sys.stdout.write(force_sensor_to_toml(sensor))
        return
    figs = sensor_figures(sensor)
    obj = {"sensor_file": sensor_file, **({} if port is None else {"port": port}), **figs}
    if as_json:
        print_json(obj)
        return
    meets = figs["meets"]
    spec = {"deflection_at_100mN_um": (f"< {SPEC_DEFLECTION_AT_100MN_M * 1e6:g}", "deflection"),
            "damping_ratio": ("< 1 (it rings)", "rings"), "range_mN": (f">= {SPEC_RANGE_N * 1e3:g}", "range"),
            "resolution_mN": (f"<= {SPEC_RESOLUTION_N * 1e3:g}", "resolution"),
            "adc_full_scale_mN": (">= the range", "adc_holds_range")}
    label = sensor_file or ("built in" if port is None else f"the emulator at port {port}")
    t = Table(title=f"force sensor ({label})", show_edge=False)
    for col in ("figure", "value", "issue #5", "meets"):
        t.add_column(col, justify="left" if col in ("figure", "issue #5") else "right")
    for k, v in figs.items():
        if k == "meets":
            continue
        want, key = spec.get(k, ("", None))
        t.add_row(escape(k), f"{v:.4g}", escape(want), "" if key is None else ("yes" if meets[key] else "no"))
    console.print(t)


def _gate_stiffness(n_per_mm: float) -> dict:
    """``--gate-stiffness-n-per-mm`` as the settings' field [N/m], checked in the option's words."""
    if not 0.0 < n_per_mm <= 1e6:
        from .core.errors import ConfigError
        raise ConfigError(f"--gate-stiffness-n-per-mm = {n_per_mm!r} is out of range (valid: 0 < value <= 1e6 N/mm)")
    return {"drop_gate_stiffness_n_per_m": n_per_mm * 1e3}


def detect_rupture_cmd(
    paths: list[str] = typer.Argument(..., help="Traces: rig puncture records (.h5), a rig row's --out directory, "
                                                "a simulated campaign's campaign.h5 (with the simulator's "
                                                "tears), or t,f_mN CSV or .mat files (s, mN) from any rig."),
    switch_mn: float = typer.Option(5.0, "--switch-mn", help="Contact: the reading above this [mN]."),
    drop_mn: float = typer.Option(5.0, "--drop-mn", help="Rupture: the reading below its running peak by the larger "
                                                         "of this [mN] ..."),
    drop_frac: float = typer.Option(0.15, "--drop-frac", help="... and this fraction of the peak."),
    force_limit_mn: float = typer.Option(150.0, "--force-limit-mn", help="The force trip [mN]."),
    drop_gate: bool = typer.Option(True, "--drop-gate/--no-drop-gate",
                                   help="Where a trace holds the stage's position: a fall the stage's retreat "
                                        "since the peak explains (an elastic pull-back) is no tear, as the "
                                        "supervisor's rule has it."),
    gate_stiffness_n_per_mm: float = typer.Option(10.0, "--gate-stiffness-n-per-mm",
                                                  help="The gate's stiffness [N/mm]: the stiffest path from the "
                                                       "stage to an intact chorion (default: the force sensor's "
                                                       "flexure, 10 N/mm, as the supervisor's)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """The supervisor's contact and rupture detection on recorded force traces, offline: where these settings
    would have said contact and rupture (and, on a rig's record, against where the puncture said it)."""
    from pathlib import Path

    from .puncture.detection import detect_rupture, load_traces, trace_paths
    from .puncture.supervisor import PunctureSettings

    settings = PunctureSettings(switch_force_n=switch_mn * 1e-3, drop_abs_n=drop_mn * 1e-3, drop_frac=drop_frac,
                                force_limit_n=force_limit_mn * 1e-3, drop_gate=drop_gate,
                                **_gate_stiffness(gate_stiffness_n_per_mm))
    traces = []
    for path in trace_paths(paths):  # each file read and checked before any is reported
        for tr in load_traces(path):
            traces.append(detect_rupture(tr["t"], tr["f"], settings, source=tr["source"], rho=tr["rho"],
                                         fd_n=tr["fd"], y_m=tr["y"],
                                         recorded_rupture_s=tr["recorded_rupture_s"],
                                         tear_s=tr["tear_s"]).summary())
    diffs = [abs(r["rupture_minus_recorded_ms"]) for r in traces if r["rupture_minus_recorded_ms"] is not None]
    truth = [r for r in traces if "false_detection" in r]
    summary = {"traces": len(traces), "contacts": sum(r["contact_ms"] is not None for r in traces),
               "ruptures": sum(r["rupture_ms"] is not None for r in traces),
               "trips": sum(r["trip_ms"] is not None for r in traces),
               "compared_with_recorded": len(diffs), "max_abs_minus_recorded_ms": max(diffs) if diffs else None,
               **(_against_truth(truth) if truth else {}),
               "switch_mN": switch_mn, "drop_mN": drop_mn, "drop_frac": drop_frac, "force_limit_mN": force_limit_mn,
               "drop_gate": drop_gate, "gate_stiffness_N_per_mm": gate_stiffness_n_per_mm}
    if as_json:
        print_json({**summary, "rows": traces})
        return
    t = Table(title=f"rupture detection on {len(traces)} trace(s): contact above {switch_mn:g} mN, rupture "
                    f"{drop_mn:g} mN or {drop_frac:g} of the peak below it", show_edge=False)
    cols = (("trace", "source"), ("contact [ms]", "contact_ms"), ("rupture [ms]", "rupture_ms"),
            ("peak [mN]", "peak_force_mN"), ("recorded [ms]", "recorded_rupture_ms"),
            ("minus rec. [ms]", "rupture_minus_recorded_ms"), ("trip", "trip_reason"))
    for label, _ in cols:
        t.add_column(escape(label), justify="left" if label in ("trace", "trip") else "right")
    for r in traces:
        t.add_row(*[escape(Path(r[k]).name) if k == "source" else format_value(r[k]) for _, k in cols])
    console.print(t)
    print_figures("summary", {k: v for k, v in summary.items() if not k.endswith(("_mN", "_frac"))})


def _against_truth(rows: list[dict]) -> dict:
    """Against the simulator's tears: how many tore, false detections (before the tear, or with none),
    the delays' 95th percentile and the share of tears detected within 5 ms."""
    import numpy as np

    torn = [r for r in rows if r["tear_ms"] is not None]
    delays = [r["delay_ms"] for r in torn if r["delay_ms"] is not None and not r["false_detection"]]
    within = sum(d <= 5.0 for d in delays)
    return {"with_tear": len(torn), "false_detections": sum(bool(r["false_detection"]) for r in rows),
            "delay_ms_p95": float(np.percentile(delays, 95)) if delays else None,
            "detected_within_5ms_rate": within / len(torn) if torn else None}


_PAIRED_LABELS = {"deformation_um": "deform. [um]", "speed_at_rupture_um_per_s": "tear v [um/s]",
                  "overshoot_um": "stage past [um]", "tip_overshoot_um": "tip past [um]",
                  "peak_force_mN": "peak F [mN]", "max_voltage_step_v": "max dV [V]",
                  "switch_share_step_v": "switch dV [V]", "way_out_step_v": "way-out dV [V]",
                  "cycle_s": "cycle [s]"}


def _puncture_compare(spec, against: list[str], scheduler: Optional[str], workers: Optional[int],
                      out: Optional[str], as_json: bool) -> None:
    """``puncture --compare``: the same seeded row in several modes, paired embryo by embryo."""
    from pathlib import Path

    from .puncture.campaign import write_campaign
    from .puncture.compare import compare_modes

    res = compare_modes(spec, against, scheduler=scheduler, workers=workers)
    files = []
    if out is not None:
        for m, c in res["campaigns"].items():
            files += write_campaign(c, replace(spec, mode=m), Path(out) / m)
    if as_json:
        print_json({"mode": res["mode"], "summaries": res["summaries"], "paired": res["paired"],
                    "paired_outcomes": res["paired_outcomes"], **({"files": files} if files else {})})
        return
    modes = list(res["summaries"])
    t = Table(title=f"{spec.embryos} {spec.stage} embryos, seed {spec.seed}, {spec.conditions} conditions")
    t.add_column("figure")
    for m in modes:
        t.add_column(escape(m), justify="right")
    skip = ("embryos", "mode", "force_law", "needle_observer", "unload_held_force", "way_out", "way_out_slew_V_per_s",
            "way_out_rate_V_per_s", "way_out_plan", "idle_reference", "drop_gate", "stage", "conditions", "embryo_file")
    for k in res["summaries"][modes[0]]:
        if k in skip:
            continue
        cells = []
        for m in modes:
            cells.append(format_value(res["summaries"][m][k]))
        t.add_row(escape(k), *cells)
    console.print(t)
    for m in modes:
        note = survival_note(res["summaries"][m])
        if note:
            console.print(escape(note))
    for other, figs in res["paired"].items():
        n = max(d["n"] for d in figs.values())
        p = Table(title=f"{res['mode']} minus {other}, {n} embryos paired: mean, 95 % interval", show_edge=False)
        for col in ("figure", res["mode"], other, "diff.", "95 % CI", "verdict"):
            p.add_column(escape(col), justify="left" if col in ("figure", "verdict") else "right", no_wrap=True)
        for k, d in figs.items():
            label = escape(_PAIRED_LABELS.get(k, k) + ("" if d["n"] == n else f" (n={d['n']})"))
            if d["n"] == 0:
                p.add_row(label, "-", "-", "-", "-", d["verdict"])
                continue
            ci = "-" if d["ci"] is None else f"{d['ci'][0]:.2g}..{d['ci'][1]:.2g}"
            p.add_row(label, f"{d['mean_a']:.4g}", f"{d['mean_b']:.4g}", f"{d['mean_diff']:.2g}", ci,
                      d["verdict"].replace("not resolved", "unresolved"))
        console.print(p)
        for k, d in res["paired_outcomes"][other].items():
            console.print(escape(f"{k}: {d['rate_a']:.1%} against {d['rate_b']:.1%} of {d['n']} embryos; "
                                 f"{d['only_a']} only in {res['mode']}, {d['only_b']} only in {other} "
                                 f"(McNemar's exact p = {d['p_value']:.3g}): {d['verdict']}")
                          if d["n"] else f"{k}: no embryo paired")
        pred = figs["deformation_um"].get("predicted_from_speeds")
        if pred is not None:
            console.print(escape(f"deformation: (8.5) predicts {pred:.3g} um from the tip's speeds at the tear "
                                 f"(d = (f_rupture - c v) / k); measured {figs['deformation_um']['mean_diff']:.3g} um"))
    for f in files:
        console.print(f"wrote {f}")


def reproduce_force_tracking_cmd(
    conditions: str = typer.Option("sim", "--conditions", help="sim | hil"),
    out: Optional[str] = out_dir_option(help="Directory for the figure."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Chapter 7: TDE-PID against PID on a sine and a triangle force reference."""
    from .reproduce import force_tracking

    res = force_tracking.reproduce(conditions=conditions, out=out)
    if as_json:
        print_json(res)
        return
    t = Table(title=f"force tracking ({res['conditions']})")
    for col in ("ref.", "law", "force", "RMSE [mN]", "max [mN]", "RMS du/dt [V/s]", "mean |du| /dt [V/s]",
                "ampl. [V]"):
        t.add_column(escape(col), justify="right" if "[" in col else "left", no_wrap="[" not in col)
    short = {"tde-pid-force": "TDE-PID", "pid-force": "PID"}
    for r in res["rows"]:
        t.add_row(r["reference"], short[r["controller"]] + ("" if r["baseline"] else "*"),
                  r["force_between_conversions"], f"{r['rmse_mN']:.3g}", f"{r['max_error_mN']:.3g}",
                  f"{r['effort_rms_v_per_s']:.4g}", f"{r['effort_mean_abs_v_per_s']:.4g}",
                  f"{r['u_amplitude_v']:.4g}")
    console.print(t)
    console.print("* ablation: the law on the other force between conversions (predicted from the "
                  "displacement, or the held reading)")
    console.print(escape("note: " + res["note"]))
    for ref in ("sine", "triangle"):
        q = res[ref + "_ratios"]
        console.print(f"{ref}, TDE-PID / PID: RMSE {q['rmse']:.2f}, effort {q['effort_rate']:.3f} (RMS rate), "
                      f"{q['effort_mean_abs_rate']:.3f} (mean absolute rate), "
                      f"{q['effort_amplitude']:.3f} (amplitude)")
    for p in res.get("figures", []):
        console.print(f"figure: {p}")


def reproduce_hybrid_cmd(
    conditions: str = typer.Option("sim", "--conditions", help="sim | hil"),
    out: Optional[str] = out_dir_option(help="Directory for the figure."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Chapter 8: the weight factor and the force through the switch, every mode on one embryo."""
    from .reproduce import hybrid

    res = hybrid.reproduce(conditions=conditions, out=out)
    if as_json:
        print_json(res)
        return
    figs = ("outcome", "detection_delay_ms", "switch_in_force_step_mN", "switch_out_force_step_mN",
            "switch_in_voltage_step_v", "switch_out_voltage_step_v", "deformation_um", "overshoot_um",
            "tip_overshoot_um", "puncture_time_s")
    # one column per mode, one row per figure: legible at 80 columns
    t = Table(title=f"hybrid switching ({res['conditions']}), gastrula embryo, rupture at 92 mN")
    t.add_column("figure", no_wrap=True)
    for r in res["rows"]:
        t.add_column(escape(r["mode"]), justify="right")
    for c in figs:
        t.add_row(escape(c), *[("-" if r[c] is None else (f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c])))
                               for r in res["rows"]])
    console.print(t)
    for st in res["weight_study"]:
        w = Table(title=f"weight factor under a noisy contact force (Figs 8.4-8.5): {st['noise_mN']:.3g} mN noise, "
                        f"threshold {st['threshold_mN']:.3g} mN crossed at {st['t_cross_s']:.4g} s")
        w.add_column("figure", no_wrap=True)
        for law, label in (("hybrid", "(8.4)"), ("hard-switch", "hard switch"), ("force", "fixed rate")):
            w.add_column(escape(label), justify="right")
        for key in ("max_rho_before_crossing", "false_engagements", "crossings_of_half", "engaged_after_s",
                    "released_after_s", "max_rho_after_release", "max_step"):
            cells = []
            for law in ("hybrid", "hard-switch", "force"):
                v = st["laws"][law][key]
                cells.append("-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v)))
            w.add_row(escape(key), *cells)
        console.print(w)
    for p in res.get("figures", []):
        console.print(f"figure: {p}")


def way_out_cmd(
    embryos: int = typer.Option(5, "--embryos", help="Embryos of the row to study (each takes seconds)."),
    stage: str = typer.Option("mixed", "--stage", help="blastula | gastrula | pharyngula | prehatching | mixed"),
    mode: str = typer.Option("hybrid", "--mode", help="The mode whose puncture the oracle takes over at the "
                                                      "detection: hybrid | position | force | hard-switch"),
    against: str = typer.Option("position", "--against", help="The mode whose tip the least step must match."),
    step_v: float = typer.Option(0.5, "--step-v", help="Largest voltage change a sample for the least tip [V]."),
    free_from: str = typer.Option("detection", "--from", help="The command is free from the rupture's "
                                                              "detection (what a law can know) or the tear."),
    force_slew: Optional[float] = typer.Option(None, "--force-slew", help="The mode's force law slew-limited "
                                                                          "[V/s] up to there (as 'puncture "
                                                                          "--force-slew')."),
    target_depth_um: Optional[float] = _SETTINGS["target_depth_um"],
    approach_speed_um_s: Optional[float] = _SETTINGS["approach_speed_um_s"],
    sensor_file: Optional[str] = _SENSOR_FILE,
    seed: int = seed_option(help="Seed of the embryos and every noise."),
    conditions: str = typer.Option("hil", "--conditions", help="sim | hil"),
    lower_bound: bool = typer.Option(False, "--lower-bound", help="Instead of the oracle's witnesses, bound from "
                                                                  "below what any command from the detection "
                                                                  "(or the tear) on can do (seconds for 100 "
                                                                  "embryos; README)."),
    out: Optional[str] = out_dir_option(help="Directory for way_out.csv and way_out.png "
                                                        "(with --lower-bound: way_out_bound.csv)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """The way out after the tear an oracle finds (knowing the plant and the embryo), beside the modes';
    with --lower-bound, what no command can do."""
    from pathlib import Path

    import csv

    from .puncture.campaign import CampaignSpec
    from .puncture.oracle import plot_way_out, way_out_study
    from .puncture.options import options_si

    spec = CampaignSpec(embryos=embryos, stage=stage, mode=mode, conditions=conditions, seed=seed,
                        force_slew_v_per_s=force_slew, sensor_file=sensor_file,
                        **options_si({"target_depth_um": target_depth_um, "approach_speed_um_s": approach_speed_um_s}))
    if lower_bound:
        _way_out_bound(spec, step_v, against, free_from, out, as_json)
        return
    res = way_out_study(spec, step_bound_v=step_v, against=against, start=free_from)
    files = []
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        with open(Path(out) / "way_out.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(res["rows"][0]))
            w.writeheader()
            w.writerows(res["rows"])
        files.append(str(Path(out) / "way_out.csv"))
        if res["first"] is not None:
            files.append(plot_way_out(res["first"], Path(out) / "way_out.png", against=against))
    if as_json:
        print_json({"summary": res["summary"], "rows": res["rows"], **({"files": files} if files else {})})
        return
    t = Table(title=f"the way out after the tear: {embryos} {stage} embryos, seed {seed}, {conditions}, target "
                    f"{res['summary']['target_depth_um']:g} um; oracle from {mode}'s {free_from} on")
    cols = ("embryo", f"{mode}_tip_um", f"{mode}_step_v", f"{against}_tip_um", f"{against}_step_v",
            "oracle_tip_um", "oracle_step_v")
    heads = ("embryo", f"{mode} tip [um]", f"{mode} dV [V]", f"{against} tip [um]", f"{against} dV [V]",
             f"oracle tip [um], dV <= {step_v:g} V", f"oracle dV [V], tip <= {against}'s")
    for h in heads:
        t.add_column(escape(h), justify="right")
    for r in res["rows"]:
        cells = []
        for c in cols:
            v = r[c]
            s = "-" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))
            if (c in ("oracle_step_v", "oracle_tip_um") and v is not None
                    and not r["oracle_step_feasible" if c == "oracle_step_v" else "oracle_tip_feasible"]):
                s += " (not met)"
            cells.append(s)
        t.add_row(*cells)
    console.print(t)
    print_figures("summary", res["summary"])
    for f in files:
        console.print(f"wrote {f}")


def _way_out_bound(spec, step_v: float, against: str, free_from: str, out: Optional[str], as_json: bool) -> None:
    """``way-out --lower-bound``: the bounds from below beside the modes' own way out."""
    import csv
    from pathlib import Path

    from .puncture.bound import bound_study

    res = bound_study(spec, step_bound_v=step_v, against=against, start=free_from)
    files = []
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        with open(Path(out) / "way_out_bound.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(res["rows"][0]))
            w.writeheader()
            w.writerows(res["rows"])
        files.append(str(Path(out) / "way_out_bound.csv"))
    if as_json:
        print_json({"summary": res["summary"], "rows": res["rows"], **({"files": files} if files else {})})
        return
    mode = spec.mode
    t = Table(title=f"what no command can do after the tear: {spec.embryos} {spec.stage} embryos, seed {spec.seed}, "
                    f"{spec.conditions}, target {res['summary']['target_depth_um']:g} um; free from {mode}'s "
                    f"{free_from} on")
    cols = ("embryo", f"{mode}_tip_um", f"{mode}_step_v", f"{against}_tip_um", f"{against}_step_v",
            "tip_lower_bound_um", "own_step_tip_lower_bound_um", "step_lower_bound_v")
    heads = ("embryo", f"{mode} tip [um]", f"{mode} dV [V]", f"{against} tip [um]", f"{against} dV [V]",
             f"tip >= [um] with dV <= {step_v:g} V", f"tip >= [um] with {mode}'s dV",
             f"dV >= [V] for tip <= {against}'s")
    for h in heads:
        t.add_column(escape(h), justify="right")
    for r in res["rows"]:
        if r["not_bounded"] is not None:
            t.add_row(str(r["embryo"]), *["-"] * (len(cols) - 1))
            continue
        t.add_row(*[f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c]) for c in cols])
    console.print(t)
    print_figures("summary", res["summary"])
    skipped = [r for r in res["rows"] if r["not_bounded"] is not None]
    if skipped:
        console.print(escape(f"not bounded ({len(skipped)}): " + "; ".join(
            f"{r['embryo']}: {r['not_bounded']}" for r in skipped[:3]) + ("; ..." if len(skipped) > 3 else "")))
    for f in files:
        console.print(f"wrote {f}")
