"""Commands on a rig: ``rig init`` (a commented rig file to start from), ``rig check`` (a rig file
validated, each sensor read once, a command-response device's exchanges timed), ``rig puncture`` (the
supervisor in the real-time loop against the sim, hil, daqmx or ljm backend, one embryo or a row),
``rig characterize`` (the rig's built-in test), ``rig calibrate-force`` and ``rig plot`` (a puncture's
record drawn); which rig a command means and opening it."""

from __future__ import annotations

from typing import Any, Optional

import typer
from rich.markup import escape
from typer.exceptions import Exit

from .cli_common import (console, out_dir_option, out_file_option, pitch_mm_option, print_figures, print_json,
                         rule_options, seed_option, setting_options, survival_options)
from .core.errors import CellpunctureError, ConfigError
from .hardware.rig import BACKENDS, DEVICE_BACKENDS, MANIPULATORS, load_rig
from .plant.catalogue import DEFAULT_PLANT

RIG_PUNCTURE_CONDITIONS = "hil"
"""The conditions whose laws and 1 ms step a puncture on a rig runs with (a real-time loop at 1 kHz)."""

_SETTINGS = setting_options()
_RULES = rule_options()
_SURVIVAL = survival_options()

NOT_DONE_EXIT = 3
"""``rig puncture``'s exit status when the puncture did not end on target and home (a trip, a safe stop)."""


def embryo_row(stage: str, embryo_file: str | None, seed: int, pitch_mm: float, option: str = "--stage",
               first: int = 0):
    """The seeded row of embryos a simulated rig puts under the needle (a campaign's own draw), its embryo
    ``first`` at y = 0."""
    from .hardware.backends.sim import EmbryoRow
    from .plant.contact import resolve_embryos

    return EmbryoRow(resolve_embryos(embryo_file), stage, seed=seed, pitch_m=pitch_mm * 1e-3, field=option,
                     first=first)


def rig_puncture_cmd(
    backend: str = typer.Option("sim", "--backend", help="sim | hil | daqmx | ljm"),
    rig: Optional[str] = typer.Option(None, "--rig", help="Rig file (TOML): backend, channels, limits, force bridge."),
    port: int = typer.Option(47000, "--port", help="The emulator's UDP port (hil backend: start it with "
                                                   "'cellpuncture hil serve --embryo STAGE')."),
    embryos: int = typer.Option(1, "--embryos", help="Embryos in the row (the rig's XYZ stage moves one pitch "
                                                     "between them)."),
    pitch_mm: float = pitch_mm_option(help="Between two embryos of the row [mm]."),
    stage: str = typer.Option("gastrula", "--stage", help="The simulated row (sim backend): blastula | gastrula | "
                                                          "pharyngula | prehatching | mixed, drawn as "
                                                          "'puncture --seed' draws it."),
    embryo_file: Optional[str] = typer.Option(None, "--embryo-file", help="Embryo file (TOML) for the sim backend."),
    sensor_file: Optional[str] = typer.Option(None, "--sensor-file",
                                              help="Force sensor file (TOML) of the simulated sensor (sim backend; "
                                                   "hil: the one the emulator was started with): its flexure is the "
                                                   "laws' and the drop gate's (default: built in)."),
    rest_um: Optional[float] = typer.Option(None, "--rest-um", help="Where the simulated needle rests as the row "
                                                                    "begins [um] (sim backend; default: the "
                                                                    "settings' 10 um start; 0: a piezo at 0 V, "
                                                                    "brought up to the start first)."),
    mode: str = typer.Option("hybrid", "--mode", help="hybrid | position | force | hard-switch"),
    force_law: str = typer.Option("tde-pid-force", "--force-law", help="tde-pid-force | pid-force"),
    way_out: str = typer.Option("blend", "--way-out", help="After the rupture: blend (the book's hand-back) | "
                                                           "lq (the LQ way out; as 'puncture --way-out')."),
    way_out_slew: Optional[float] = typer.Option(None, "--way-out-slew", help="The way out's slew limit [V/s] "
                                                                              "(as 'puncture --way-out-slew'; "
                                                                              "default: none)."),
    way_out_rate: Optional[float] = typer.Option(None, "--way-out-rate", help="The LQ way out's cost's rate "
                                                                              "scale [V/s] (default 250; as "
                                                                              "'puncture --way-out-rate')."),
    way_out_plan: str = typer.Option("stage", "--way-out-plan", help="The LQ way out's plan: stage | rest (as "
                                                                     "'puncture --way-out-plan')."),
    force_slew: Optional[float] = typer.Option(None, "--force-slew", help="The force law's slew limit [V/s] "
                                                                          "(default: none)."),
    idle_reference: str = _RULES["idle_reference"],
    drop_gate: bool = _RULES["drop_gate"],
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="The laws' nominal model (and the sim backend's rig)."),
    force_limit_mn: Optional[float] = _SETTINGS["force_limit_mn"],
    travel_limit_um: Optional[float] = _SETTINGS["travel_limit_um"],
    past_target_limit_um: Optional[float] = _SETTINGS["past_target_limit_um"],
    puncture_timeout_s: Optional[float] = _SETTINGS["puncture_timeout_s"],
    target_depth_um: Optional[float] = _SETTINGS["target_depth_um"],
    approach_speed_um_s: Optional[float] = _SETTINGS["approach_speed_um_s"],
    survival_deformation_um: Optional[float] = _SURVIVAL["survival_deformation_um"],
    survival_tip_um: Optional[float] = _SURVIVAL["survival_tip_um"],
    seed: int = seed_option(help="Seed of the force sensor's calibration, the simulated rig's row and noise."),
    max_s: Optional[float] = typer.Option(None, "--max-s", help="Longest one puncture may run before the loop's "
                                                                "safe stop [s] (default: the longest the settings "
                                                                "allow, at least 2)."),
    max_trips_in_a_row: int = typer.Option(3, "--max-trips-in-a-row",
                                           help="A row stops after this many punctures in a row that did not "
                                                "end done (the needle or the sensor is then the likely cause; "
                                                "0: never)."),
    out: Optional[str] = out_dir_option(help="Directory for rig_puncture.h5 and its figure rig_puncture.png (a "
                                             "row: rig_puncture_NNN.h5, embryos.csv and row.json, written as the "
                                             "row goes; 'rig plot' draws them)."),
    resume: bool = typer.Option(False, "--resume", help="Go on with the row in --out (begun with the same options) "
                                                        "from its first embryo without files, which must be under "
                                                        "the needle (hil: 'hil serve --first-embryo K')."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Puncture one embryo, or a row, on a rig: the supervisor in the real-time loop at 1 kHz; print what it did.

    Exit status 0 when every puncture ended on target and back home, 3 when one tripped (safe
    retract) or the loop stopped safely (ramp to 0 V), 2 for bad input.
    """
    from pathlib import Path

    from .cli_puncture import survival_note
    from .core.config import resolve_plant
    from .hardware.interfaces import ROW_STAGE_TRAVEL_M
    from .plant.sensors import calibrate
    from .puncture.campaign import check_idle_reference, check_way_out, prepare_puncture, sensor_words, task_length_s
    from .puncture.rig_campaign import check_row, check_trips_in_a_row, line_lost_to, row_on_rig, row_summary
    from .puncture.rig_record import write_rig_figure, write_rig_record
    from .puncture.row_record import ROW_FILE, RowRecorder
    from .puncture.measure import SurvivalCriterion
    from .puncture.supervisor import PunctureSettings
    from .puncture.options import options_si, options_summary

    backend, _, port, rig_cfg = resolve_rig(backend, rig, port, 1000.0)
    cond = check_rig_rate(rig_cfg, rig, "a puncture runs")
    survival = SurvivalCriterion(**{k: v * 1e-6 for k, v in (("deformation_m", survival_deformation_um),
                                                             ("tip_overshoot_m", survival_tip_um)) if v is not None})
    check_row(embryos, pitch_mm * 1e-3)
    check_trips_in_a_row(max_trips_in_a_row)
    check_way_out(way_out, way_out_slew, force_slew, way_out_rate, way_out_plan)
    check_idle_reference(idle_reference)
    model = resolve_plant(plant)  # read once
    true = cond.apply(model)
    sensor, gate = rig_sensor(backend, rig_cfg, sensor_file)
    limits = rig_settings(options_si({"force_limit_mn": force_limit_mn, "travel_limit_um": travel_limit_um,
                                      "past_target_limit_um": past_target_limit_um,
                                      "puncture_timeout_s": puncture_timeout_s, "target_depth_um": target_depth_um,
                                      "approach_speed_um_s": approach_speed_um_s}),
                          rig, rig_cfg, true.stroke_m, sensor.reads_n, sensor_words(sensor_file))
    settings = PunctureSettings(mode=mode, force_law=force_law, way_out=way_out, way_out_slew_v_per_s=way_out_slew,
                                force_slew_v_per_s=force_slew, idle_reference=idle_reference,
                                drop_gate=drop_gate, way_out_plan=way_out_plan, drop_gate_stiffness_n_per_m=gate,
                                **({} if way_out_rate is None else {"way_out_rate_scale_v_per_s": way_out_rate}),
                                **limits)
    if max_s is None:
        max_s = task_length_s(settings)
    if rest_um is not None:
        if backend != "sim":
            raise ConfigError(f"--rest-um is for the sim backend (backend = {backend!r}: a rig's needle rests "
                              f"where it is; the emulator's where 'hil serve --rest-um' puts it)")
        if not 0.0 <= rest_um < settings.max_contact_travel_m * 1e6:
            raise ConfigError(f"--rest-um = {rest_um!r} is out of range (valid: 0 <= value < "
                              f"{settings.max_contact_travel_m * 1e6:g} um, the contact's travel limit)")
    base = {"backend": backend, "mode": mode, "force_law": force_law, "seed": seed, "plant": plant,
            "stage": stage if backend == "sim" else None, "pitch_mm": pitch_mm, "rig": rig, "sensor_file": sensor_file}
    # every option with its value, defaults too (row.json's format 2: a row resumed after a default
    # changed is refused, not run on with the new one)
    config = {**base, "way_out": way_out, "way_out_slew_V_per_s": way_out_slew, "force_slew_V_per_s": force_slew,
              "way_out_rate_V_per_s": settings.way_out_rate_scale_v_per_s, "way_out_plan": way_out_plan,
              "idle_reference": idle_reference, "drop_gate": drop_gate,
              "drop_gate_stiffness_N_per_mm": settings.drop_gate_stiffness_n_per_m * 1e-3, **options_summary(settings)}
    legacy = _legacy_row_config(base, way_out, way_out_slew, force_slew, way_out_rate, way_out_plan,
                                idle_reference, drop_gate, options_summary(settings, only=limits))
    if resume and (out is None or embryos == 1):
        raise ConfigError("--resume goes on with a row in its --out directory (valid: --embryos 2 or more "
                          "and --out DIR, the row's)")
    calibration = emulated = None
    if backend == "hil":  # a client that would read the emulator's force wrong is refused before anything is written
        from .hardware.backends.hil import check_emulator_sensor
        from .hardware.interfaces import DeviceGone, SensorTimeout

        calibration = calibrate(sensor, seed=seed)
        words = "the built-in sensor's" if sensor_file is None else f"sensor file {sensor_file!r}'s"
        try:
            emulated = check_emulator_sensor(port, calibration, sensor, words=words)
        except (DeviceGone, SensorTimeout):
            pass  # no emulator there: the loop's first read meets it and stops safely
    recorder = RowRecorder.resume(Path(out), config, embryos, legacy) if resume else None
    first = recorder.next_embryo if recorder is not None else 0
    travel = ROW_STAGE_TRAVEL_M if backend not in DEVICE_BACKENDS else rig_cfg.row_travel_m
    check_row(embryos - first, pitch_mm * 1e-3, travel)  # the rest of the row, before any rig is opened
    if recorder is None and out is not None and embryos > 1:
        recorder = RowRecorder(Path(out), config, embryos)
    row = embryo_row(stage, embryo_file, seed, pitch_mm, first=first)
    setup = prepare_puncture(row.at(0.0), settings, plant=model, conditions=cond.name, sensor=sensor,
                             seed=seed)
    if backend in DEVICE_BACKENDS:  # how far its laser lags its force, as its rig file says (the estimates undo it)
        from dataclasses import replace

        setup = replace(setup, delay=int(round(rig_cfg.laser_latency_s / cond.dt_s)))
    if backend == "sim":
        from .hardware.backends.sim import PunctureSimRig

        rest = None if rest_um is None else rest_um * 1e-6  # (the row's embryos stay where the start puts them)
        the_rig = PunctureSimRig(true, cond.dt_s, sensor=sensor, x0=settings.x_start_m, rest_m=rest, seed=seed,
                                 row=row)
    elif backend == "hil":
        from .hardware.backends.hil import HilRig

        the_rig = HilRig(port, true, x0=settings.x_start_m, force_calibration=calibration, sensor=sensor)
        the_rig.emulated_sensor = emulated  # (checked above; None: checked again at the first read)
    else:
        from .hardware.backends.device import open_device

        the_rig = open_device(rig_cfg)
    if first and not as_json:
        print(f"resuming the row at embryo {first} (the one under the needle now) of {embryos}")
    try:
        res = row_on_rig(the_rig, setup, embryos=embryos, pitch_m=pitch_mm * 1e-3, realtime=backend != "sim",
                         target_depth_m=settings.target_depth_m, max_s=max_s,
                         on_embryo=recorder.add if recorder is not None else None, first=first,
                         max_trips_in_a_row=max_trips_in_a_row)
    except BaseException as exc:  # what was written stays; row.json says the row did not end by itself
        if recorder is not None:
            recorder.abandon(f"{type(exc).__name__}: {exc}")
        raise
    finally:
        the_rig.close()
    lines = recorder.lines if recorder is not None else res.rows()  # the whole row's, a resumed one's too
    if embryos == 1:
        one = res.punctures[0]
        s = {"backend": backend, **one.summary()}
        lost = line_lost_to(s, survival)
        s.update({"survived": not lost, "lost_to": "+".join(lost), **survival.summary(), **options_summary(settings)})
        if backend == "sim":  # what only a simulator knows
            from .puncture.rig_estimate import simulated_harm

            s["simulated_tear_s"] = the_rig.plant.torn_at_s if the_rig.plant.torn_at_s >= 0 else None
            truth = simulated_harm(the_rig, one)
            s["simulated_deformation_um"] = None if truth["deformation_m"] is None else truth["deformation_m"] * 1e6
            s["simulated_tip_overshoot_um"] = (None if truth["tip_overshoot_m"] is None
                                               else truth["tip_overshoot_m"] * 1e6)
        if out is not None:
            s["record"] = str(write_rig_record(one, Path(out) / "rig_puncture.h5", config))
            s["figure"] = str(write_rig_figure(one, Path(out) / "rig_puncture.png", config))
        title = f"one puncture on the {backend} rig, {mode} mode (um, mN, ms, us)"
    else:
        s = {"backend": backend, "mode": mode, **({"resumed_at": first} if first else {}),
             **row_summary(lines, embryos, pitch_mm * 1e-3, res.stop_reason, survival), **options_summary(settings)}
        if recorder is not None:
            recorder.close(s)
            s["files"] = [*recorder.files, str(recorder.out / ROW_FILE)]
        title = f"{embryos} embryos in a row on the {backend} rig, {mode} mode"
    if as_json:
        print_json(s)
    else:
        print_figures(title, s, skip=("files",))
        note = survival_note(s) if embryos > 1 else None  # the estimates' tip, judged as a campaign's
        if note:
            console.print(escape(note.replace("note: ", "note (estimated from the laser and the force): ", 1)))
        if embryos == 1:
            for e in res.punctures[0].events:
                print(f"  {e['t_s'] * 1e3:8.1f} ms  {e['from']} -> {e['to']}  ({e['reason']})")
        for f in s.get("files", []):
            print(f"wrote {f}")
    if len(lines) < embryos or any(line["outcome"] != "done" for line in lines):
        raise Exit(NOT_DONE_EXIT)


def _legacy_row_config(base: dict, way_out: str, way_out_slew: Optional[float], force_slew: Optional[float],
                       way_out_rate: Optional[float], way_out_plan: str, idle_reference: str, drop_gate: bool,
                       limits: dict) -> dict:
    """The options as a format-1 ``row.json`` recorded them (before 2026-12-24): those given or not at
    their default, and the trip limits an option or the rig file set (``limits``, as the summaries key
    them), so that such a row resumes with the options it began with. Its defaults are today's: a row
    begun before a default changed (the LQ way out's plan at stop 34, the idle reference and the drop
    gate at stop 33) cannot be told from one begun after."""
    config = dict(base)
    if (way_out, way_out_slew, force_slew) != ("blend", None, None):
        config.update(way_out=way_out, way_out_slew_V_per_s=way_out_slew, force_slew_V_per_s=force_slew)
    if way_out_rate is not None:
        config.update(way_out_rate_V_per_s=way_out_rate)
    if way_out_plan != "stage":
        config.update(way_out_plan=way_out_plan)
    if idle_reference != "never-ahead":
        config.update(idle_reference=idle_reference)
    if not drop_gate:
        config.update(drop_gate=False)
    return {**config, **limits}


def rig_sensor(backend: str, rig_cfg, sensor_file: str | None):
    """The force sensor a rig puncture's laws take, and the drop gate's stiffness [N/m].

    A sensor file (``--sensor-file``) is the simulated sensor's, for the sim and hil backends (the
    emulator must run the same file): its flexure is the laws' and the gate's. A device rig's sensor is
    its rig file's ``[force]`` table: the built-in sensor with the file's flexure (the laws' nominal one
    and the gate's), needle mass and damping (the needle observer's and the LQ way out's). Otherwise the
    built-in sensor, the gate at a rig file's flexure where one is given.
    """
    from dataclasses import replace

    from .plant.sensor_file import resolve_force_sensor
    from .plant.sensors import ForceSensorParams

    if sensor_file is not None:
        if backend in DEVICE_BACKENDS:
            raise ConfigError(f"--sensor-file is the simulated sensor's (backend = {backend!r}: a device rig's "
                              f"force sensor is its rig file's [force] table; valid: with the sim or hil backend)")
        sensor = resolve_force_sensor(sensor_file)
        return sensor, sensor.stiffness_n_per_m
    if backend in DEVICE_BACKENDS:
        sensor = replace(ForceSensorParams(), stiffness_n_per_m=rig_cfg.force_flexure_n_per_m,
                         needle_mass_kg=rig_cfg.force_needle_mass_kg, damping_ns_per_m=rig_cfg.force_damping_ns_per_m)
        return sensor, sensor.stiffness_n_per_m
    sensor = ForceSensorParams()
    return sensor, (sensor.stiffness_n_per_m if rig_cfg is None else rig_cfg.force_flexure_n_per_m)


def rig_settings(options: dict, rig: str | None, rig_cfg, stroke_m: float, sensor_range_n: float,
                 sensor_words: str) -> dict:
    """The settings a puncture on this rig runs with (:data:`~cellpuncture.puncture.options.OPTIONS`),
    ``settings field: value`` [SI], checked: each option given (``options``, SI, ``None`` where not), else
    the rig file's ``[trips]``, else the settings' default; against the stroke [m] and what the force
    sensor reads: a device rig's bridge once tared
    (:attr:`~cellpuncture.hardware.rig.RigConfig.force_reads_n`), else what the simulated sensor reads,
    ``sensor_range_n`` [N], which ``sensor_words`` names
    (:func:`~cellpuncture.puncture.campaign.sensor_words`)."""
    from .puncture.options import TRIP_LIMITS, check_options

    given = {k: v for k, v in options.items() if v is not None}
    in_file = {} if rig_cfg is None else {k: v for k, v in rig_cfg.trip_limits.items() if k not in given}
    reads = rig_cfg.force_reads_n if rig_cfg is not None and rig_cfg.backend in DEVICE_BACKENDS else None
    sensor = (sensor_words if reads is None else
              f"what {rig}'s [force] reads once tared (input span x scale_mn_per_v, less max_tare_mn)")
    return check_options({**in_file, **given}, stroke_m=stroke_m,
                         sensor_range_n=sensor_range_n if reads is None else reads, sensor=sensor,
                         labels={t.field: f"{rig}: [trips] {t.key}" for t in TRIP_LIMITS if t.field in in_file})


def resolve_rig(backend: str, rig: Optional[str], port: int, rate_hz: float) -> tuple[str, float, int, Any]:
    """``(backend, rate [Hz], port, the rig file's config or None)``: a rig file names its backend,
    its rate and its port; the backend is checked."""
    rig_cfg = None
    if rig is not None:
        rig_cfg = load_rig(rig)
        backend, rate_hz, port = rig_cfg.backend, rig_cfg.rate_hz, rig_cfg.hil_port
    if backend not in BACKENDS:
        raise CellpunctureError(f"--backend = {backend!r} is not valid (valid: {', '.join(BACKENDS)})")
    if backend in DEVICE_BACKENDS and rig_cfg is None:
        raise CellpunctureError(f"--backend {backend} needs --rig FILE.toml (channels and limits)")
    return backend, rate_hz, port, rig_cfg


def check_rig_rate(rig_cfg: Any, rig: Optional[str], what: str) -> Any:
    """The conditions whose laws a rig command runs (:data:`RIG_PUNCTURE_CONDITIONS`), refusing a
    rig file at another rate than theirs (``what`` says which command: "a puncture runs")."""
    from .sim.conditions import get_conditions

    cond = get_conditions(RIG_PUNCTURE_CONDITIONS)
    if rig_cfg is not None and abs(rig_cfg.rate_hz * cond.dt_s - 1.0) > 1e-9:
        raise CellpunctureError(f"rate_hz = {rig_cfg.rate_hz!r} in {rig}: {what} at {1.0 / cond.dt_s:g} Hz, "
                                f"where its laws are tuned (valid: {1.0 / cond.dt_s:g})")
    return cond


def open_rig(backend: str, rig_cfg: Any, port: int, true: Any, rate_hz: float) -> Any:
    """The rig of a real-time loop: the in-process simulator at ``rate_hz`` (``true`` its plant),
    the emulator at ``port``, or the DAQ of ``rig_cfg``."""
    if backend == "sim":
        from .hardware.backends.sim import SimRig

        return SimRig(true, 1.0 / rate_hz)
    if backend == "hil":
        from .hardware.backends.hil import HilRig

        return HilRig(port, true)
    from .hardware.backends.device import open_device

    return open_device(rig_cfg)


def rig_calibrate_force_cmd(
    rig: str = typer.Option(..., "--rig", help="The DAQ rig's file (TOML) with [force]: its bridge's channel."),
    weights_g: str = typer.Option("0,5,10,20", "--weights-g", help="The standard weights, in the order hung [g] "
                                                                   "(0: nothing on)."),
    hold_s: float = typer.Option(1.0, "--hold-s", help="Averaged at each weight [s]."),
    settle_s: float = typer.Option(0.5, "--settle-s", help="Left out before it, once the weight is on [s]."),
    out: Optional[str] = out_file_option(help="CSV of the points (load_mN, volts_mean, volts_std, residual_mN).",
                                         required=False),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Calibrate the DAQ rig's force bridge with standard weights: the scale_mn_per_v its rig file needs.

    The needle's axis vertical, each weight hung from its holder when asked (Enter when it is on);
    the bridge is read at the rig's rate while the piezo holds. Prints the scale, the zero, the
    nonlinearity and the noise, and the line for [force].
    """
    from pathlib import Path

    from .experiments.force_calibration import calibrate_bridge, check_weights
    from .hardware.backends.device import open_device

    try:
        weights = [float(v) * 1e-3 for v in weights_g.split(",")]
    except ValueError:
        raise ConfigError(f"--weights-g = {weights_g!r} is not a list of numbers (valid: grams, e.g. "
                          f"0,5,10,20)") from None
    check_weights(weights, hold_s, settle_s)  # before the rig is opened
    _, rate_hz, _, rig_cfg = resolve_rig("daqmx", rig, 0, 1000.0)
    if rig_cfg.backend not in DEVICE_BACKENDS or not rig_cfg.force_channel:
        raise ConfigError(f"{rig}: calibrate-force is for a DAQ's bridge (valid: backend = \"daqmx\" or "
                          f"\"ljm\" and a [force] table; the simulated sensors come calibrated)")

    def operator(line: str) -> None:
        try:
            input(f"{line}: ")
        except EOFError:
            raise ConfigError("no operator at the prompt (standard input closed): nothing calibrated") from None

    the_rig = open_device(rig_cfg)
    try:
        cal = calibrate_bridge(the_rig, weights, rate_hz=rate_hz, hold_s=hold_s, settle_s=settle_s,
                               prompt=operator, realtime=getattr(the_rig, "realtime", True))
    finally:
        the_rig.close()
    s = {**cal.summary(), "rig_file_scale_mn_per_v": rig_cfg.n_per_v * 1e3}
    s["rig_file_error_pct"] = ((rig_cfg.n_per_v * 1e3 / s["scale_mn_per_v"] - 1.0) * 100.0
                               if s["scale_mn_per_v"] else None)
    if out is not None:
        s["file"] = cal.to_csv(Path(out))
    if as_json:
        print_json(s)
        return
    print_figures(f"force bridge of {rig} ({len(weights)} weights; mN, mV, %)", s, skip=("file",))
    print(f"[force]\n{cal.rig_lines()}")
    if "file" in s:
        print(f"wrote {s['file']}")


def rig_characterize_cmd(
    backend: str = typer.Option("sim", "--backend", help="sim | hil | daqmx | ljm"),
    rig: Optional[str] = typer.Option(None, "--rig", help="Rig file (TOML): backend, rate, channels, limits."),
    port: int = typer.Option(47000, "--port", help="The emulator's UDP port (hil backend)."),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="The sim backend's rig, and the controller's model."),
    controller: str = typer.Option("fontsm-tde", "--controller", help="The positioning part's controller."),
    reference: str = typer.Option("ramp-hold", "--reference", help="What it tracks: a built-in reference or a "
                                                                    "t,x_um CSV or .mat."),
    hold_s: float = typer.Option(2.0, "--hold-s", help="The rest's length [s] (noise and drift)."),
    low_v: float = typer.Option(0.0, "--low-v", help="The large sine's lowest voltage [V]."),
    high_v: float = typer.Option(80.0, "--high-v", help="Its highest [V]."),
    cycles: int = typer.Option(2, "--cycles", help="Its cycles at 1 Hz (the last one is measured)."),
    out: Optional[str] = out_dir_option(help="Directory for rest.csv, sine.csv (t,u_v,x_um: identification "
                                             "records) and positioning.h5."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """The rig's built-in test at 1 kHz: noise and drift at rest, open-loop gain and hysteresis, and a
    controller's positioning accuracy.

    Exit status 0 when every part ran, 3 when one ended in the loop's safe stop (what it measured
    printed, its records written), 2 for bad input.
    """
    from pathlib import Path

    from .control import make_controller
    from .core.config import resolve_plant
    from .experiments.characterize import CharacterizeSettings, characterize
    from .hardware.loop import write_record
    from .sim.references import resolve_reference

    settings = CharacterizeSettings(hold_s=hold_s, low_v=low_v, high_v=high_v, cycles=cycles,
                                    controller=controller, reference=reference)
    settings.validate()
    backend, rate_hz, port, rig_cfg = resolve_rig(backend, rig, port, 1000.0)
    cond = check_rig_rate(rig_cfg, rig, "the built-in test runs")
    nominal = resolve_plant(plant)
    true = cond.apply(nominal)
    ctrl = make_controller(controller, nominal, conditions=cond.name)
    ref = resolve_reference(reference, stroke_m=true.stroke_m)
    the_rig = open_rig(backend, rig_cfg, port, true, rate_hz)
    try:
        res = characterize(the_rig, rate_hz, true, ctrl, ref, realtime=backend != "sim", settings=settings,
                           source=f"{backend} rig")
    finally:
        the_rig.close()
    s = {"backend": backend, "controller": controller, "reference": reference, **res.summary()}
    if out is not None:
        files = []
        for name, part in (("rest", res.rest), ("sine", res.sine)):
            if part is not None and part.data is not None:
                files.append(str(part.data.to_csv(Path(out) / f"{name}.csv")))
        if res.tracking is not None:
            files.append(str(write_record(res.tracking, Path(out) / "positioning.h5",
                                          {"controller": controller, "backend": backend, "rate_hz": rate_hz,
                                           "reference": ref.to_dict()})))
        s["files"] = files
    if as_json:
        print_json(s)
    else:
        print_figures(f"built-in test of the {backend} rig (um, V, s, us)", s, skip=("files",))
        for f in s.get("files", []):
            print(f"wrote {f}")
    if res.safe_stop:
        raise Exit(NOT_DONE_EXIT)


def rig_plot_cmd(
    records: list[str] = typer.Argument(..., help="Rig puncture records (rig_puncture*.h5; a directory: every one "
                                                  "in it)."),
    out: Optional[str] = typer.Option(None, "--out", help="Directory for the PNGs (default: beside each record)."),
) -> None:
    """Plot rig punctures from their records: force, laser and reference, voltage, weight factor and
    stage against time (a lead-in at t < 0), each transition marked."""
    from pathlib import Path

    from .puncture.detection import trace_paths
    from .puncture.rig_record import plot_rig_record

    paths = trace_paths(records)
    for p in paths:  # each checked before any is drawn
        if p.suffix.lower() not in (".h5", ".hdf5"):
            raise ConfigError(f"{p}: not a rig puncture's record (valid: an .h5 file of 'rig puncture --out')")
    for p in paths:
        png = plot_rig_record(p, None if out is None else Path(out) / p.with_suffix(".png").name)
        console.print(f"wrote {escape(str(png))}")


def rig_init_cmd(
    backend: str = typer.Option(..., "--backend", help=f"The rig's backend: {' | '.join(BACKENDS)}."),
    manipulator: Optional[str] = typer.Option(None, "--manipulator", help="A manipulator that moves the row: "
                                              + " | ".join(MANIPULATORS) + " (daqmx, ljm)."),
    daq_stage: bool = typer.Option(False, "--daq-stage", help="The row on the NI DAQ's own servo stage "
                                                              "(its [stage] table; daqmx)."),
    no_force: bool = typer.Option(False, "--no-force", help="No force bridge (no [force] table; a puncture "
                                                                  "needs one)."),
    name: str = typer.Option("my-rig", "--name", help="The rig's name."),
    out: Optional[str] = out_file_option("Write the rig file here (an existing file is refused unless "
                                         "--overwrite); without it, print it.", required=False),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out file."),
) -> None:
    """A commented rig file to start from: each key with its default or the book rig's value, its unit
    and range; change its channels and scales to your wiring, then 'rig check' it."""
    from pathlib import Path

    from .hardware.rig_template import rig_template

    text, cfg = rig_template(backend, manipulator, daq_stage=daq_stage, force=not no_force, name=name)
    if out is None:
        print(text, end="")
        return
    p = Path(out)
    if p.exists() and not overwrite:
        raise ConfigError(f"--out {out} exists (valid: a new file, or --overwrite to replace it)")
    p.write_text(text, encoding="utf-8")
    mover = (f", the row on a {manipulator}" if manipulator else ", the row on the DAQ's stage" if daq_stage
             else "")
    console.print(f"wrote {escape(out)} ({cfg.backend} backend{escape(mover)}); next: cellpuncture rig check "
                  f"--rig {escape(out)}")


def rig_check_cmd(
    rig: str = typer.Option(..., "--rig", help="Rig file (TOML)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Validate a rig file; where the hardware is there, read each sensor once."""
    from dataclasses import asdict

    cfg = load_rig(rig)
    out = {"rig": asdict(cfg), "valid": True, "readings": None, "hardware": "not checked",
           "force_reads_mN": None if cfg.force_reads_n is None else cfg.force_reads_n * 1e3}
    if cfg.backend in DEVICE_BACKENDS:
        try:
            from .hardware.backends.device import open_device

            r = open_device(cfg)
            try:
                x, _ = r.read(1.0)
                out["readings"] = {"displacement_um": x * 1e6, "force_mN": r.force_n * 1e3,
                                   "amplifier_at_open_V": r.u0, "amplifier_at_open": r.held_at_open}
                if r.stage is not None:  # the encoder counts from 0 where the stage is now
                    out["readings"]["stage_y_um"] = r.stage.position()[1] * 1e6
                if hasattr(r.stage, "readings"):  # a manipulator: where it is, what it is
                    out["readings"].update(r.stage.readings())
                out["hardware"] = "present"
                if hasattr(r, "exchange_times_s"):  # a command-response device: does a period hold its exchanges?
                    out["exchanges"] = exchange_budget(r.exchange_times_s(), cfg.rate_hz, 1 if r.one_transaction else 2)
            finally:
                r.close()
        except CellpunctureError as exc:
            out["hardware"] = f"not available: {exc}"
    if as_json:
        print_json(out)
        return
    console.print(f"{rig}: valid ({cfg.backend} backend, {cfg.rate_hz:g} Hz); hardware: {escape(out['hardware'])}")
    if out["force_reads_mN"] is not None:
        from .puncture.supervisor import PunctureSettings

        default = PunctureSettings().force_limit_n * 1e3
        beyond = "; the default is beyond it: give one" if default > out["force_reads_mN"] else ""
        console.print(escape(f"[force] reads up to {out['force_reads_mN']:.4g} mN once tared: a puncture's force "
                             f"trip (rig puncture --force-limit-mn, default {default:g} mN) must lie below it{beyond}"))
    if out["readings"]:
        console.print(f"readings: {out['readings']}")
    if out.get("exchanges"):
        e = out["exchanges"]
        console.print(f"one exchange: p50 {e['p50_ms']:.3f} ms, max {e['max_ms']:.3f} ms; {e['per_period']} a period "
                      f"of {e['period_ms']:g} ms: {escape(e['verdict'])}")


def exchange_budget(times_s, rate_hz: float, per_period: int) -> dict:
    """Whether ``per_period`` exchanges of the measured durations ``times_s`` [s] fit a period at ``rate_hz``
    (the slowest one measured, with a quarter of the period left for the law and the wait)."""
    import numpy as np

    T = 1.0 / rate_hz
    p50, mx = float(np.median(times_s)), float(np.max(times_s))
    fits = per_period * mx <= 0.75 * T
    verdict = "fits" if fits else (f"does not fit: {per_period} x {mx * 1e3:.3f} ms is more than 0.75 of the period "
                                   f"(a faster connection, one_transaction = true, or a lower rate_hz)")
    return {"p50_ms": p50 * 1e3, "max_ms": mx * 1e3, "per_period": per_period, "period_ms": T * 1e3,
            "fits": fits, "verdict": verdict}
