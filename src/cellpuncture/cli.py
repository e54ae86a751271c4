"""Command-line interface: parse, call the library, print (rich tables or one JSON object)."""

from __future__ import annotations

import sys
from typing import Optional

import typer
from typer.exceptions import Abort, Exit, TyperException
from rich import box
from rich.markup import escape
from rich.table import Table

from .cli_common import (command_group, console, created_dirs, out_dir_option, out_file_option, pitch_mm_option,
                         print_figures, print_json, seed_option)
from .cli_design import design_app, table_2_3_cmd, table_2_4_cmd
from .cli_puncture import (detect_rupture_cmd, embryos_cmd, identify_embryos_cmd, puncture_cmd,
                           reproduce_force_tracking_cmd, reproduce_hybrid_cmd, sensor_cmd, way_out_cmd)
from .cli_rig import (embryo_row, open_rig, resolve_rig, rig_calibrate_force_cmd, rig_characterize_cmd, rig_check_cmd,
                      rig_init_cmd, rig_plot_cmd, rig_puncture_cmd)
from .core.errors import CellpunctureError
from .plant.catalogue import DEFAULT_PLANT

app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None, pretty_exceptions_enable=False,
                  help="Autonomous positioning of a piezo-actuated cell puncture mechanism.")
reproduce_app = command_group("Reproduce the book's tables, ours beside the book's.")
app.add_typer(reproduce_app, name="reproduce")
experiment_app = command_group("Identification experiments (open loop) on the simulator.")
app.add_typer(experiment_app, name="experiment")
identify_app = command_group("Identify the plant from experiment records, or a lab's embryos from its punctures.")
app.add_typer(identify_app, name="identify")
hil_app = command_group("The real-time hardware-in-the-loop emulator.")
app.add_typer(hil_app, name="hil")
rig_app = command_group("Rigs: a rig file to start from, check a rig file (reading each sensor once), the rig's "
                        "built-in test, puncture on a rig.")
app.add_typer(rig_app, name="rig")
app.add_typer(design_app, name="design")
reproduce_app.command("table-2.3")(table_2_3_cmd)
reproduce_app.command("table-2.4")(table_2_4_cmd)
app.command("puncture")(puncture_cmd)
app.command("embryos")(embryos_cmd)
app.command("sensor")(sensor_cmd)
app.command("detect-rupture")(detect_rupture_cmd)
app.command("way-out")(way_out_cmd)
reproduce_app.command("force-tracking")(reproduce_force_tracking_cmd)
reproduce_app.command("hybrid")(reproduce_hybrid_cmd)
identify_app.command("embryos")(identify_embryos_cmd)



@app.command("controllers")
def controllers_cmd(as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """List the registered controllers."""
    from .control import available_controllers

    from .control.force import FORCE_CONTROLLERS

    ctrls = available_controllers()
    force = {k: v[0] for k, v in FORCE_CONTROLLERS.items()}
    if as_json:
        print_json({"controllers": ctrls, "force_controllers": force})
        return
    t = Table("name", "description")
    for k, v in ctrls.items():
        t.add_row(k, v)
    for k, v in force.items():
        t.add_row(k, v + escape(" [force]"))
    console.print(t)


@app.command("track")
def track_cmd(
    controller: str = typer.Option(..., "--controller", help="Registered controller name."),
    reference: str = typer.Option(..., "--reference",
                                  help="sine | chirp | triangle | ramp-hold | sine-slow | triangle-slow | "
                                       "PATH.csv | PATH.mat"),
    duration: Optional[float] = typer.Option(None, "--duration", help="Length [s] (default: the reference's)."),
    dt: Optional[float] = typer.Option(None, "--dt", help="Step [s] (default: the conditions', else 1e-4)."),
    conditions: Optional[str] = typer.Option(None, "--conditions", help="sim | hil (presets; README)."),
    derivatives: str = typer.Option("red", "--derivatives",
                                    help="TDE state source: red | red-linear | red-raw | exact (simulation only)."),
    tde_delay: int = typer.Option(0, "--tde-delay",
                                  help="TDE delay L [samples], 0..7: 0 ours, 1 the book's (6.4)."),
    hysteresis_model: bool = typer.Option(False, "--hysteresis-model",
                                          help="Model-based TDE laws: the nominal hysteresis out of the "
                                               "lumped term (ours; needs --derivatives red)."),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="True plant: catalogue name or TOML file."),
    model: str = typer.Option(DEFAULT_PLANT, "--model", help="Nominal model: catalogue name or TOML file."),
    disturbance: Optional[str] = typer.Option(None, "--disturbance", help="none | shock"),
    noise_um: Optional[float] = typer.Option(None, "--noise-um", help="Sensor noise std [um]."),
    seed: int = seed_option(help="Seed of every random draw."),
    out: Optional[str] = out_dir_option(help="Directory for run.h5 and run.png."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Track a reference with a controller on the simulator; print RMSE, max error, theta, max |u|."""
    from .experiments.track import track

    res = track(controller, reference, plant=plant, model=model, dt=dt, duration_s=duration,
                disturbance=disturbance, noise_um=noise_um, seed=seed, out=out,
                conditions=conditions, derivatives=derivatives, tde_delay=tde_delay,
                hysteresis_model=hysteresis_model)
    s = res.summary()
    if as_json:
        print_json(s)
        return
    t = Table(title=f"{s['controller']} tracking {s['reference']}")
    t.add_column(escape("RMSE [um]"), justify="right")
    t.add_column(escape("max error [um]"), justify="right")
    t.add_column(escape("theta [%]"), justify="right")
    t.add_column(escape("max |u| [V]"), justify="right")
    t.add_column("steps", justify="right")
    t.add_column(escape("sim wall [ms]"), justify="right")
    t.add_row(f"{s['rmse_um']:.4g}", f"{s['max_error_um']:.4g}", f"{s['nonlinearity_pct']:.3g}",
              f"{s['u_max_v']:.1f}", str(s["steps"]), f"{s['sim_wall_s'] * 1e3:.1f}")
    console.print(t)
    if not s["completed"]:
        console.print("[red]the run diverged and stopped early[/red]")
    if res.record is not None:
        console.print(f"record: {res.record}\nplot:   {res.plot}")


@reproduce_app.command("table-4.1")
def table_4_1_cmd(
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="Catalogue name or TOML file."),
    conditions: str = typer.Option("sim", "--conditions", help="sim | hil (presets; README)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Table 4.1: FF, PID, PISMC, FF+PID, FF+PISMC on sine, chirp and triangle."""
    from .reproduce import table_4_1

    res = table_4_1.reproduce(plant=plant, conditions=conditions)
    if as_json:
        print_json(res)
        return
    t = Table(title=f"Table 4.1 on {res['plant']}, conditions {res['conditions']} (ours / book)")
    for col in ("reference", "controller", "RMSE [um]", "max error [um]", "theta [%]"):
        t.add_column(escape(col), justify="right" if "[" in col else "left")
    for r in res["rows"]:
        t.add_row(r["reference"], r["controller"],
                  f"{r['rmse_um']:.4f} / {r['book_rmse_um']:.4f}",
                  f"{r['max_error_um']:.3f} / {r['book_max_error_um']:.2f}",
                  f"{r['nonlinearity_pct']:.3f} / {r['book_nonlinearity_pct']:.2f}")
    console.print(t)
    for ref in table_4_1.REFERENCES:
        ok, ours, book = table_4_1.ranking_matches(res["rows"], ref)
        console.print(f"{ref}: worst to best, ours {' > '.join(ours)}; book {' > '.join(book)}"
                      f" -> FF worst and FF+PISMC best: {'yes' if ok else 'NO'}")
    console.print("References are 10-100 um, about 0.75x the book's (stroke); see the README.")


@reproduce_app.command("shock")
def shock_cmd(
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="Catalogue name or TOML file."),
    conditions: str = typer.Option("sim", "--conditions", help="sim | hil (presets; README)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Section 4.4.2: settling after a 60 V, 2 ms shock on the control input."""
    from .reproduce import shock

    res = shock.reproduce(plant=plant, conditions=conditions)
    if as_json:
        print_json(res)
        return
    t = Table(title=f"Shock test on {res['plant']}, conditions {res['conditions']}")
    for col in ("controller", "settling [ms] ours", "book [ms]", "peak error [um]", "final error [um]"):
        t.add_column(escape(col))
    for r in res["rows"]:
        ts = "never" if r["settling_ms"] is None else f"{r['settling_ms']:.1f}"
        bk = "loses tracking" if r["book_settling_ms"] is None else f"{r['book_settling_ms']:.0f}"
        t.add_row(r["controller"], ts, bk, f"{r['peak_error_um']:.2f}", f"{r['final_error_um']:.4f}")
    console.print(t)


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.3g}"


def _tde_table(table: str, plant: Optional[str], conditions: Optional[str], out: Optional[str],
               as_json: bool) -> None:
    from .reproduce import tde_tables

    plants = (plant,) if plant else (DEFAULT_PLANT, "book-ch3")
    res = tde_tables.reproduce(table, plants=plants, conditions=conditions, out=out)
    if as_json:
        print_json(res)
        return
    for plant_name in dict.fromkeys(r["plant"] for r in res["rows"]):
        t = Table(title=f"Table {table} on {plant_name}, conditions {res['conditions']}, "
                        f"reference {res['reference']}", box=box.SIMPLE_HEAD, pad_edge=False,
                  collapse_padding=True)
        for col in ("state", "L", "law", "RMSE um", "book", "max um", "book", "TDE mV", "book"):
            t.add_column(escape(col), justify="left" if col in ("state", "law") else "right",
                         no_wrap=True)
        for r in (r for r in res["rows"] if r["plant"] == plant_name):
            t.add_row(r["derivatives"] + (" +hys" if r["hysteresis_model"] else ""),
                      str(r["tde_delay"]), r["controller"],
                      f"{r['rmse_um']:.3g}", _fmt(r["book_rmse_um"]),
                      f"{r['max_error_um']:.2g}", _fmt(r["book_max_error_um"]),
                      f"{r['tde_error_rms_mv']:.3g}", _fmt(r.get("book_tde_error_mv")))
        console.print(t)
    console.print(escape(f"L: the TDE delay in samples; 0 is ours (the lumped term at this sample), "
                         f"{res['book_tde_delay']} the book's (6.4) at one sampling period; same gains. "
                         "TDE: the RMS TDE error (its maximum and the largest |u| are in --json). "
                         "+hys: ours, the model-based laws with the nominal hysteresis taken out of the "
                         "lumped term and an inverse-hysteresis feedforward of the reference's step "
                         "(the model-free laws are unchanged)."))
    for c in res["checks"]:
        hys = ", hysteresis model" if c["hysteresis_model"] else ""
        line = (f"{c['plant']}, {c['derivatives']}, L = {c['tde_delay']}{hys}: worst to best by RMSE "
                f"{' > '.join(c['order_rmse'])}; by max error {' > '.join(c['order_max_error'])}")
        if "book_order_rmse" in c:
            line += (f"; book {' > '.join(c['book_order_rmse'])} / {' > '.join(c['book_order_max_error'])}"
                     f" -> RMSE order agrees: {'yes' if c['rmse_order_matches'] else 'NO'}, "
                     f"max-error order agrees: {'yes' if c['max_error_order_matches'] else 'NO'}; "
                     f"proposed RMSE {c['proposed_rmse_ratio']:.2g}x the book's")
        line += (f"; model-based beat model-free: {'yes' if c['model_based_beat_model_free_rmse'] else 'no'}"
                 f"; model-free / model-based TDE error {c['tde_error_ratio_mf_mb']:.2g}x"
                 + ("" if c["book_tde_error_ratio_mf_mb"] is None
                    else f" (book {c['book_tde_error_ratio_mf_mb']:.2g}x)"))
        if "corner_ramp_rmse_um" in c:
            line += "; RMS error at the corners / mid-ramp [um]: " + ", ".join(
                f"{k} {a:.2g} / {b:.2g}" for k, (a, b) in c["corner_ramp_rmse_um"].items())
        console.print(escape(line))
    console.print(escape(res["note"]))
    sw = res.get("inertia_sweep")
    if sw is not None:
        jin = ", ".join(f"{j['mb_scale']:g}: {j['rmse_um']:.3g}" for j in sw["jin"])
        at = sw["jin_worse_than_fpd_below"]
        console.print(escape(f"Jin's RMSE [um] at each fraction of the nominal inertia ({sw['plant']}, red): {jin}; "
                             f"FPD-TDE {sw['fpd_tde_rmse_um']:.3g}: the book's order of the two "
                             + (f"from a fraction of {at:g} down" if at is not None else "at none of these")
                             + " (the book reduces it without a value; ours: 0.5)"))
    for p in res.get("figures", []):
        console.print(f"figure: {p}")


_PLANT_HELP = "Catalogue name or TOML file (default: both book-ch3-lightly-damped and book-ch3)."
_COND_HELP = "Override the table's conditions: sim | hil."


@reproduce_app.command("table-5.1")
def table_5_1_cmd(plant: Optional[str] = typer.Option(None, "--plant", help=_PLANT_HELP),
                  conditions: Optional[str] = typer.Option(None, "--conditions", help=_COND_HELP),
                  out: Optional[str] = out_dir_option(help="Directory for the figures (PNG)."),
                  as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """Table 5.1 (simulation): FONTSM-TDE, Wang's, MB-FNTSM, MF-FNTSM on the 0.5 Hz sine."""
    _tde_table("5.1", plant, conditions, out, as_json)


@reproduce_app.command("table-5.2")
def table_5_2_cmd(plant: Optional[str] = typer.Option(None, "--plant", help=_PLANT_HELP),
                  conditions: Optional[str] = typer.Option(None, "--conditions", help=_COND_HELP),
                  out: Optional[str] = out_dir_option(help="Directory for the figures (PNG)."),
                  as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """Table 5.2 (semi-physical, hil): the chapter-5 controllers on the triangle."""
    _tde_table("5.2", plant, conditions, out, as_json)


@reproduce_app.command("table-6.2")
def table_6_2_cmd(plant: Optional[str] = typer.Option(None, "--plant", help=_PLANT_HELP),
                  conditions: Optional[str] = typer.Option(None, "--conditions", help=_COND_HELP),
                  out: Optional[str] = out_dir_option(help="Directory for the figures (PNG)."),
                  as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """Table 6.2 (simulation): FPID-TDE, FPD-TDE, Jin's, Hsia's on the 0.5 Hz sine."""
    _tde_table("6.2", plant, conditions, out, as_json)


@reproduce_app.command("table-6.2-hil")
def table_6_2_hil_cmd(plant: Optional[str] = typer.Option(None, "--plant", help=_PLANT_HELP),
                      conditions: Optional[str] = typer.Option(None, "--conditions", help=_COND_HELP),
                      out: Optional[str] = out_dir_option(help="Directory for the figures (PNG)."),
                      as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """Section 6.4 (semi-physical, hil): the chapter-6 controllers on the triangle."""
    _tde_table("6.2-hil", plant, conditions, out, as_json)


@reproduce_app.command("red")
def red_cmd(out: Optional[str] = out_dir_option(help="Directory for the figures (PNG)."),
            seed: int = seed_option(help="Seed of the noise."),
            as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """The robust exact differentiator on the book's test signals (Figs 5.2, 6.1)."""
    from .reproduce import red

    res = red.reproduce(seed=seed, out=out)
    if as_json:
        print_json(res)
        return
    t = Table(title=f"RED tests: errors after {res['settle_s']} s")
    for col in ("signal", "dt [s]", "noise", "L", "RMSE x", "RMSE x'", "RMSE x''", "max x", "max x'",
                "max x''"):
        t.add_column(escape(col), justify="right")
    for r in res["rows"]:
        L = f"{r['lipschitz']:.3g}" + (" (book)" if r["lipschitz_source"] == "book" else "")
        t.add_row(r["signal"], f"{r['dt_s']:g}", f"{r['noise_std']:g}", L,
                  *(f"{r[k]:.2e}" for k in ("rmse_x", "rmse_v", "rmse_a", "max_x", "max_v", "max_a")))
    console.print(t)
    for p in res.get("figures", []):
        console.print(f"figure: {p}")


_NOISE_HELP = "Sensor noise std [um] (default 0.02; the simulator's only)."
_BACKEND_HELP = ("sim (the simulator's engine) | hil | daqmx | ljm (the real-time loop on a rig: the "
                 "emulator, or --rig FILE.toml).")


def _rig_experiment(kind: str, samples, out: str, backend: str, rig: Optional[str], port: int, dt: Optional[float],
                    noise_um: Optional[float], plant: str) -> None:
    """An experiment on a rig (hil, daqmx or ljm) in the real-time loop: the waveform ``samples(v_min,
    v_max, dt)`` after a lead-in from the voltage the rig holds; the record to ``out``."""
    from .core.config import resolve_plant
    from .experiments.rig import waveform_on_rig
    from .sim.conditions import get_conditions

    if noise_um is not None:
        raise CellpunctureError("--noise-um is the simulator's (a rig's sensor has its own noise; valid: "
                                "leave it out with --backend hil|daqmx|ljm)")
    rate_hz = 1.0 / dt if dt is not None else 1000.0
    backend, rate_hz, port, rig_cfg = resolve_rig(backend, rig, port, rate_hz)
    if dt is not None and abs(dt * rate_hz - 1.0) > 1e-9:
        raise CellpunctureError(f"--dt = {dt!r} is not the rig's period (valid: {1.0 / rate_hz:g} s at its "
                                f"{rate_hz:g} Hz)")
    true = get_conditions("hil").apply(resolve_plant(plant))
    lo, hi = (rig_cfg.v_min, rig_cfg.v_max) if rig_cfg is not None else (true.amplifier.v_min, true.amplifier.v_max)
    u = samples(lo, hi, 1.0 / rate_hz)  # checked before the rig is opened
    the_rig = open_rig(backend, rig_cfg, port, true, rate_hz)
    try:
        res = waveform_on_rig(u, the_rig, rate_hz, true, realtime=backend != "sim", source=f"{backend} rig")
    finally:
        the_rig.close()
    if res.data is not None:
        console.print(f"wrote {res.data.save(out)}: {res.data.n} samples at {rate_hz:g} Hz on the {backend} rig, "
                      f"u {res.data.u.min():.2f}..{res.data.u.max():.2f} V (after a {res.lead_s:.2f} s lead-in); "
                      f"lateness p99 {res.lateness_p99_us:.0f} us, {res.overruns} overruns", soft_wrap=True)
    if res.safe_stop:
        console.print(f"{kind}: the loop stopped safely after {res.samples} of {res.planned} samples: "
                      f"{escape(res.stop_reason)}" + ("" if res.data is not None else "; too few to write"),
                      soft_wrap=True)
        raise Exit(RUN_SAFE_STOP_EXIT)


@experiment_app.command("sweep")
def experiment_sweep_cmd(
    out: str = out_file_option(help="File to write: t,u_v,x_um CSV, or .mat (MATLAB variables t, u_v, x_um)."),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="Simulated rig: catalogue name or TOML file."),
    amplitude_v: float = typer.Option(5.0, "--amplitude-v", help="Sweep amplitude [V]."),
    offset_v: float = typer.Option(60.0, "--offset-v", help="Operating point [V]."),
    f0: float = typer.Option(1.0, "--f0", help="Start frequency [Hz]."),
    f1: Optional[float] = typer.Option(None, "--f1", help="End frequency [Hz] (default 1000, or 0.4 of the sample "
                                                          "rate where lower)."),
    duration: float = typer.Option(10.0, "--duration", help="Length [s]."),
    dt: Optional[float] = typer.Option(None, "--dt", help="Sampling step [s] (default 1e-4; a rig's period)."),
    noise_um: Optional[float] = typer.Option(None, "--noise-um", help=_NOISE_HELP),
    seed: int = seed_option(help="Seed of the sensor noise (the simulator's; a rig has its own)."),
    backend: str = typer.Option("sim", "--backend", help=_BACKEND_HELP),
    rig: Optional[str] = typer.Option(None, "--rig", help="Rig file (TOML): backend, rate, channels, limits."),
    port: int = typer.Option(47000, "--port", help="The emulator's UDP port (hil backend)."),
) -> None:
    """Small-amplitude exponential swept sine (linear identification), on the simulator or a rig.

    On a rig (exit status 3 if its loop stopped safely, what it recorded written).
    """
    from .experiments.identification import sweep_experiment, sweep_samples

    if backend != "sim" or rig is not None:
        _rig_experiment("sweep", lambda lo, hi, step: sweep_samples(
            v_min=lo, v_max=hi, amplitude_v=amplitude_v, offset_v=offset_v, f0_hz=f0, f1_hz=f1,
            duration_s=duration, dt=step), out, backend, rig, port, dt, noise_um, plant)
        return
    d = sweep_experiment(plant=plant, amplitude_v=amplitude_v, offset_v=offset_v, f0_hz=f0, f1_hz=f1,
                         duration_s=duration, dt=1e-4 if dt is None else dt, noise_um=noise_um, seed=seed)
    console.print(f"wrote {d.save(out)}: {d.n} samples, u {d.u.min():.2f}..{d.u.max():.2f} V")


@experiment_app.command("sine")
def experiment_sine_cmd(
    out: str = out_file_option(help="File to write: t,u_v,x_um CSV, or .mat (MATLAB variables t, u_v, x_um)."),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="Simulated rig: catalogue name or TOML file."),
    low_v: float = typer.Option(0.0, "--low-v", help="Lowest voltage [V]."),
    high_v: float = typer.Option(80.0, "--high-v", help="Highest voltage [V]."),
    frequency_hz: float = typer.Option(1.0, "--frequency-hz", help="Frequency [Hz]."),
    duration: float = typer.Option(5.0, "--duration", help="Length [s]."),
    dt: Optional[float] = typer.Option(None, "--dt", help="Sampling step [s] (default 1e-4; a rig's period)."),
    noise_um: Optional[float] = typer.Option(None, "--noise-um", help=_NOISE_HELP),
    seed: int = seed_option(help="Seed of the sensor noise (the simulator's; a rig has its own)."),
    backend: str = typer.Option("sim", "--backend", help=_BACKEND_HELP),
    rig: Optional[str] = typer.Option(None, "--rig", help="Rig file (TOML): backend, rate, channels, limits."),
    port: int = typer.Option(47000, "--port", help="The emulator's UDP port (hil backend)."),
) -> None:
    """Large sine (hysteresis identification; book: 0-80 V, 1 Hz), on the simulator or a rig.

    On a rig (exit status 3 if its loop stopped safely, what it recorded written).
    """
    from .experiments.identification import sine_experiment, sine_samples

    if backend != "sim" or rig is not None:
        _rig_experiment("sine", lambda lo, hi, step: sine_samples(
            v_min=lo, v_max=hi, low_v=low_v, high_v=high_v, frequency_hz=frequency_hz, duration_s=duration,
            dt=step), out, backend, rig, port, dt, noise_um, plant)
        return
    d = sine_experiment(plant=plant, low_v=low_v, high_v=high_v, frequency_hz=frequency_hz,
                        duration_s=duration, dt=1e-4 if dt is None else dt, noise_um=noise_um, seed=seed)
    console.print(f"wrote {d.save(out)}: {d.n} samples, u {d.u.min():.2f}..{d.u.max():.2f} V")


def _print_identification(title: str, res, as_json: bool) -> None:
    s = res.summary()
    if as_json:
        print_json(s)
        return
    t = Table(title=title)
    t.add_column("parameter")
    t.add_column("value", justify="right")
    t.add_column("std", justify="right")
    for k, v in res.values.items():
        sd = res.std.get(k)
        t.add_row(k, "not determined" if v is None else f"{v:.5g}", "" if sd is None else f"{sd:.2g}")
    console.print(t)
    if res.rmse_m is not None:
        console.print(f"model on the large sine: RMSE {res.rmse_m * 1e6:.4g} um, "
                      f"max error {res.max_error_m * 1e6:.4g} um (book: 2.8 um)")
    for k in ("natural_frequency_hz", "damping_ratio", "time_constant_s", "small_signal_gain_m_per_v",
              "converged_generation"):
        if s.get(k) is not None:
            console.print(f"{k}: {s[k]:.5g}")
    for n in res.notes:
        console.print(escape(f"note: {n}"))


@identify_app.command("linear")
def identify_linear_cmd(
    data: str = typer.Option(..., "--data", help="Swept-sine record: t,u_v,x_um CSV or .mat, or track HDF5."),
    mass: Optional[float] = typer.Option(None, "--mass", help="Weighed moving mass [kg] (else fitted)."),
    out: Optional[str] = out_dir_option(help="Directory for bode.png and linear.toml."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Linear part from a swept sine: frequency response, coherence, fit of ke d/(M s^2 + C s + ke)."""
    from pathlib import Path

    from .identification.data import load_data
    from .identification.workflow import identify_linear

    res = identify_linear(load_data(data), mass_kg=mass)
    if out is not None:
        from .reports.plots import plot_bode

        o = Path(out)
        res.extra["figure"] = str(plot_bode(res.linear, o / "bode.png", title=f"swept sine: {data}"))
        if all(res.values[k] is not None for k in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m")):
            p = o / "linear.toml"
            p.write_text("# linear part identified by cellpuncture identify linear\n[plant]\n"
                         + "".join(f"{k} = {res.values[k]!r}\n"
                                   for k in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m")),
                         encoding="utf-8")
            res.extra["linear_toml"] = str(p)
        else:
            res.notes.append("linear.toml not written: the linear part is not determined")
    _print_identification(f"linear part from {data}", res, as_json)


@identify_app.command("hysteresis")
def identify_hysteresis_cmd(
    data: str = typer.Option(..., "--data", help="Large-sine record: t,u_v,x_um CSV or .mat, or track HDF5."),
    linear: str = typer.Option(..., "--linear", help="Plant file (or catalogue name) with the linear part."),
    seed: int = seed_option(help="Seed of the swarm."),
    out: Optional[str] = out_dir_option(help="Directory for the figures (Figs 3.2-3.4)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Bouc-Wen d, xi1, xi2, xi3 by particle swarm (the book's RMSE cost), then least squares."""
    from pathlib import Path

    from .identification.data import load_data
    from .identification.workflow import identify_hysteresis, linear_from_plant

    rec = load_data(data)
    m, c, k = linear_from_plant(linear)
    res = identify_hysteresis(rec, m, c, k, seed=seed)
    if out is not None:
        from .reports.plots import plot_hysteresis_fit

        res.extra["figures"] = [str(p) for p in plot_hysteresis_fit(rec, res.x_model, res.hysteresis.history_,
                                                                    Path(out))]
    _print_identification(f"hysteresis from {data}", res, as_json)


@identify_app.command("all")
def identify_all_cmd(
    sweep: str = typer.Option(..., "--sweep", help="Swept-sine record (CSV, .mat or HDF5)."),
    sine: str = typer.Option(..., "--sine", help="Large-sine record (CSV, .mat or HDF5)."),
    out: str = out_file_option(help="Plant file to write (TOML), accepted by track --model."),
    mass: Optional[float] = typer.Option(None, "--mass",
                                         help="Weighed moving mass [kg] (without it M, C, ke are not determined)."),
    seed: int = seed_option(help="Seed of the swarm."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """The whole procedure: linear fit, swarm, joint refinement; writes the plant file."""
    from .identification.data import load_data
    from .identification.workflow import identify_all

    res = identify_all(load_data(sweep), load_data(sine), mass_kg=mass, seed=seed)
    try:
        res.extra["plant_file"] = str(res.write_toml(out))
    except CellpunctureError:
        res.extra["plant_file"] = None
        _print_identification("identified plant", res, as_json)  # what was determined, then the error
        raise
    _print_identification("identified plant", res, as_json)
    if not as_json:
        console.print(f"plant file: {res.extra['plant_file']}")


@reproduce_app.command("identification")
def reproduce_identification_cmd(
    seed: int = seed_option(help="Seed of the noise and the swarm."),
    out: Optional[str] = out_dir_option(help="Directory for the figures."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Chapter 3: the identification procedure on both simulated rigs, beside the true and the book's values."""
    from .reproduce import identification

    res = identification.reproduce(seed=seed, out=out)
    if as_json:
        print_json(res)
        return
    for rig in res["rigs"]:
        t = Table(title=f"identification of {rig['plant']} (sensor noise {res['noise_um']} um)")
        for col in ("parameter", "true", "identified", "error [%]", "book"):
            t.add_column(escape(col), justify="left" if col == "parameter" else "right")
        for r in rig["rows"]:
            ident = "not determined" if r["identified"] is None else f"{r['identified']:.5g}"
            err = "" if r["error_pct"] is None else f"{r['error_pct']:+.2f}"
            t.add_row(r["parameter"], f"{r['true']:.5g}", ident, err, f"{r['book']:.5g}")
        console.print(t)
        console.print(f"model on the 0-80 V sine: RMSE {rig['rmse_um']:.3g} um, max {rig['max_error_um']:.3g} um "
                      f"(book {rig['book_max_error_um']} um); swarm within 1 % of its final cost at generation "
                      f"{rig['converged_generation']} (book: about {rig['book_converged_generation']}); "
                      f"{rig['wall_s']:.1f} s")
        if rig["time_constant_s"] is not None:
            console.print(f"C/ke: {rig['time_constant_s']:.4g} s (true {rig['true_time_constant_s']:.4g} s)")
        for n in rig["notes"]:
            console.print(escape(f"note: {n}"))


@hil_app.command("serve")
def hil_serve_cmd(
    port: int = typer.Option(47000, "--port", help="UDP port on 127.0.0.1."),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="Emulated rig: catalogue name or TOML file."),
    conditions: str = typer.Option("hil", "--conditions", help="Sensor and DAC preset applied to the plant."),
    rate: float = typer.Option(1000.0, "--rate", help="Emulator rate [Hz]."),
    seed: int = seed_option(help="Seed of the sensor noise."),
    embryo: Optional[str] = typer.Option(None, "--embryo",
                                         help="Emulate a puncture rig: the needle on the force sensor and a row of "
                                              "embryos of this stage (blastula | gastrula | pharyngula | prehatching "
                                              "| mixed; drawn with --seed as 'puncture --seed' draws them), its XYZ "
                                              "stage moving along the row on command."),
    embryo_file: Optional[str] = typer.Option(None, "--embryo-file", help="Embryo file (TOML) for --embryo."),
    sensor_file: Optional[str] = typer.Option(None, "--sensor-file",
                                              help="Force sensor file (TOML) of the emulated sensor (with --embryo; "
                                                   "give 'rig puncture --sensor-file' the same; default: built in)."),
    pitch_mm: float = pitch_mm_option(help="The row's pitch [mm] (with --embryo)."),
    first_embryo: int = typer.Option(0, "--first-embryo", help="The row's embryo under the needle at the start "
                                                               "(with --embryo: for 'rig puncture --resume')."),
    rest_um: Optional[float] = typer.Option(None, "--rest-um", help="Where the needle rests at the start [um] "
                                            "(with --embryo; default: at the puncture's 10 um start; 0: a piezo at "
                                            "rest at 0 V, as a real rig at power-up). The embryos stay where the "
                                            "start puts them; the client's lead-in brings the needle up."),
) -> None:
    """Run the plant in real time behind UDP; stops when its client goes away."""
    from .core.config import resolve_plant
    from .hardware.backends.hil import serve
    from .sim.conditions import get_conditions

    cfg = get_conditions(conditions).apply(resolve_plant(plant))
    if embryo is None and first_embryo != 0:
        from .core.errors import ConfigError

        raise ConfigError(f"--first-embryo = {first_embryo} needs a row to be in (valid: with --embryo STAGE)")
    row = None if embryo is None else embryo_row(embryo, embryo_file, seed, pitch_mm, "--embryo", first_embryo)
    if sensor_file is not None and row is None:
        from .core.errors import ConfigError

        raise ConfigError(f"--sensor-file = {sensor_file!r} is the emulated puncture rig's force sensor (valid: with "
                          f"--embryo STAGE)")
    from .plant.sensor_file import resolve_force_sensor

    res = serve(port, cfg, rate_hz=rate, seed=seed, row=row, rest_m=None if rest_um is None else rest_um * 1e-6,
                sensor=resolve_force_sensor(sensor_file), ready=lambda: print(f"ready on 127.0.0.1:{port}", flush=True))
    tears = res.get("tears_s")
    tail = ""
    if tears is not None:
        tail = "; chorions torn at " + (", ".join(f"{t * 1e3:.1f}" if t >= 0 else "-" for t in tears) or "-") + \
            " ms (the emulator's clock; - where one did not tear)"
    print(f"stopped: {res['reason']} after {res['ticks']} ticks, {res['received']} commands{tail}", flush=True)


rig_app.command("puncture")(rig_puncture_cmd)
rig_app.command("characterize")(rig_characterize_cmd)
rig_app.command("calibrate-force")(rig_calibrate_force_cmd)
rig_app.command("check")(rig_check_cmd)
rig_app.command("init")(rig_init_cmd)
rig_app.command("plot")(rig_plot_cmd)


RUN_SAFE_STOP_EXIT = 3
"""``run``'s exit status when the loop ended in a safe stop (a fault) rather than completing."""


@app.command("run")
def run_cmd(
    controller: str = typer.Option(..., "--controller", help="Registered controller name."),
    reference: str = typer.Option(..., "--reference", help="A built-in reference or a t,x_um CSV or .mat."),
    backend: str = typer.Option("sim", "--backend", help="sim | hil | daqmx | ljm"),
    rate: float = typer.Option(1000.0, "--rate", help="Loop rate [Hz]."),
    duration: float = typer.Option(2.0, "--duration", help="Length [s]."),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="Simulated rig (sim backend)."),
    model: str = typer.Option(DEFAULT_PLANT, "--model", help="Controller's nominal model."),
    port: int = typer.Option(47000, "--port", help="The emulator's UDP port (hil backend)."),
    rig: Optional[str] = typer.Option(None, "--rig", help="Rig file (TOML): backend, channels, limits."),
    hysteresis_model: bool = typer.Option(False, "--hysteresis-model",
                                          help="Model-based TDE laws: the nominal hysteresis out of the "
                                               "lumped term (ours)."),
    out: Optional[str] = out_dir_option(help="Directory for run.h5 and its figure run.png."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Run a controller in the real-time loop against a backend, with safe stop and timing statistics.

    Exit status 0 when the run completed, 3 when it ended in a safe stop (its reason printed, the
    record written), 2 for bad input.
    """
    from pathlib import Path

    from .control import make_controller
    from .core.config import resolve_plant
    from .hardware.loop import LoopSettings, run_loop, write_record
    from .sim.conditions import get_conditions
    from .sim.references import resolve_reference

    nominal = resolve_plant(model)
    cond = get_conditions("hil")
    true = cond.apply(resolve_plant(plant))
    ctrl = make_controller(controller, nominal, conditions="hil", hysteresis_model=hysteresis_model)
    ref = resolve_reference(reference, stroke_m=true.stroke_m)
    backend, rate, port, rig_cfg = resolve_rig(backend, rig, port, rate)
    settings = LoopSettings(rate_hz=rate, duration_s=duration, realtime=backend != "sim")
    settings.validate()  # before any rig is opened
    the_rig = open_rig(backend, rig_cfg, port, true, rate)
    try:
        res = run_loop(ctrl, the_rig, ref, settings)
    finally:
        the_rig.close()
    s = res.summary()
    if out is not None:
        s["record"] = str(write_record(res, Path(out) / "run.h5", {"controller": controller, "backend": backend,
                                                                  "rate_hz": rate, "reference": ref.to_dict(),
                                                                  "hysteresis_model": hysteresis_model}))
        from .reports.plots import plot_loop

        s["figure"] = str(plot_loop(res, Path(out) / "run.png", title=f"{controller} on the {backend} rig at "
                                                                       f"{rate:g} Hz"))
    if as_json:
        print_json(s)
    else:
        print_figures(f"{controller} on {backend} at {rate:g} Hz", s)
    if res.safe_stop:  # the summary and the record are out; the exit status tells a script it was cut short
        raise Exit(RUN_SAFE_STOP_EXIT)


@app.command("detect")
def detect_cmd(
    image: str = typer.Argument(..., help="PNG or TIFF (colour: fluorescence channels, or bright field)."),
    organelle: str = typer.Option("mitochondria", "--organelle",
                                  help="mitochondria | nucleus | store | tip (the pipette's, entering from an edge)"),
    pixel_um: float = typer.Option(0.2, "--pixel-um", help="Object-side pixel size [um/px]."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Find an organelle (or the store) in a microscope image; print its position or 'not found'."""
    from .vision.detect import detect, read_image

    d = detect(read_image(image), organelle, pixel_um)
    out = {k: getattr(d, k) for k in ("found", "x_px", "y_px", "x_um", "y_um", "confidence")}
    if not d.found:
        out["reason"] = d.reason
    if as_json:
        print_json(out)
        return
    if d.found:
        console.print(f"{organelle}: x = {d.x_um:.3f} um, y = {d.y_um:.3f} um "
                      f"({d.x_px:.1f}, {d.y_px:.1f} px), confidence {d.confidence:.2f}")
    else:
        console.print(f"{organelle}: not found ({d.reason})")


@app.command("biopsy")
def biopsy_cmd(
    cells: int = typer.Option(20, "--cells", help="Cells to operate on."),
    cell: str = typer.Option("nb4", "--cell", help="nb4 | hdf"),
    organelle: str = typer.Option("mitochondria", "--organelle", help="mitochondria | nucleus"),
    tip_um: Optional[float] = typer.Option(None, "--tip-um", help="Pipette tip [um] (default 2 / 6.5)."),
    volume: str = typer.Option("p1", "--volume", help="p1 | p2 (aspiration volume)."),
    pipette_xy_um: str = typer.Option("8,30", "--pipette-xy-um",
                                      help="X,Y: the simulated pipette's tip in the image [um] (a new pipette); "
                                           "the workflow finds it in each frame."),
    pipette_angle_deg: float = typer.Option(0.0, "--pipette-angle-deg",
                                            help="The simulated pipette's axis against the image's x [deg]."),
    pixel_um: float = typer.Option(0.2, "--pixel-um", help="The simulated objective's pixel [um/px] (a new "
                                                           "objective, 0.1..0.3); the workflow is told 0.2 and "
                                                           "calibrates."),
    seed: int = seed_option(help="Seed of the cells, the images and the outcomes."),
    workers: Optional[int] = typer.Option(None, "--workers",
                                          help="Threads (default: one per core). Any number gives the same cells."),
    out: Optional[str] = out_dir_option(help="Directory for cells.csv."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Automated organelle extraction on the simulated microscope; print the summary."""
    from .biopsy.campaign import run_biopsy

    import math

    from .core.errors import ConfigError

    try:
        xy = tuple(float(v) for v in pipette_xy_um.split(","))
    except ValueError:
        xy = ()
    if len(xy) != 2:
        raise ConfigError(f"--pipette-xy-um = {pipette_xy_um!r} is not two numbers (valid: X,Y in um, e.g. 8,30)")
    res = run_biopsy(cells=cells, cell=cell, organelle=organelle, tip_um=tip_um, volume=volume, seed=seed,
                     workers=workers, pipette_xy_um=xy, pipette_angle_rad=math.radians(pipette_angle_deg),
                     pixel_um=pixel_um)
    s = res["summary"]
    if out is not None:
        import csv
        from pathlib import Path

        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        cols = ["extracted", "survived", "detection_error_um", "tip_error_um", "miss_um", "align_error_x_um",
                "align_error_y_um", "time_s", "reason", "pixel_um_calibrated", "rotation_rad_calibrated"]
        with open(o / "cells.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["index", *cols])
            for i, r in enumerate(res["cells"]):
                w.writerow([i, *[r.get(c) for c in cols]])
        s = {**s, "file": str(o / "cells.csv")}
    if as_json:
        print_json(s)
        return
    print_figures(f"biopsy: {cells} {cell} cells, {organelle}", s)


@reproduce_app.command("table-9.1")
def reproduce_table_9_1_cmd(
    seed: int = seed_option(help="Seed."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Table 9.1: extraction rates for NB4 and HDF cells, mitochondria and nuclei, ours beside the book's."""
    from .biopsy.campaign import reproduce_table_9_1

    res = reproduce_table_9_1(seed=seed)
    if as_json:
        print_json(res)
        return
    t = Table(title="Table 9.1 (ours / book)")
    for c in ("cell", "organelle", "cells", "successes", "rate", "survival", "align x p95 [um]", "align y p95 [um]"):
        t.add_column(escape(c))
    for r in res["rows"]:
        t.add_row(r["cell"], r["organelle"], str(r["cells"]), f"{r['successes']} / {r['book_successes']}",
                  f"{r['rate']:.1%} / {r['book_rate']:.1%}", f"{r['survival_rate']:.1%}",
                  f"{r['align_error_x_um_p95']:.3f}", f"{r['align_error_y_um_p95']:.3f}")
    console.print(t)
    for r in res["tip_sweep"]:
        console.print(f"{r['organelle']}, tip {r['tip_um']:g} um: extraction {r['extraction_rate']:.0%}, "
                      f"survival {r['survival_rate']:.0%}")
    console.print(escape("note: " + res["note"]))


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app; bad input prints one line on stderr and exits with 2 (and an
    ``--out`` directory the command created, still empty, is removed)."""
    created_dirs.chains.clear()
    try:
        rc = app(args=argv, standalone_mode=False, prog_name="cellpuncture")
    except CellpunctureError as exc:
        created_dirs.discard_empty()
        sys.stderr.write(f"error: {exc}\n")
        return 2
    except Exit as exc:
        return int(exc.exit_code or 0)
    except (Abort, KeyboardInterrupt):
        sys.stderr.write("error: aborted\n")
        return 130
    except TyperException as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # a group without its command: its help (plain text)
            print(exc.format_message())
            return 0
        msg = " ".join(exc.format_message().split())
        created_dirs.discard_empty()
        sys.stderr.write(f"error: {msg}\n")
        return 2
    return rc if isinstance(rc, int) else 0  # a command's typer.Exit(code) comes back as its value


if __name__ == "__main__":
    sys.exit(main())
