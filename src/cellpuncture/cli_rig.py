"""The puncture on a rig: ``rig puncture`` (the supervisor in the real-time loop against the sim, hil or daqmx backend)."""

from __future__ import annotations

from typing import Optional

import typer
from typer.exceptions import Exit

from .cli_common import out_dir_option, print_figures, print_json, seed_option
from .core.errors import CellpunctureError
from .plant.catalogue import DEFAULT_PLANT

RIG_PUNCTURE_CONDITIONS = "hil"
"""The conditions whose laws and 1 ms step a puncture on a rig runs with (a real-time loop at 1 kHz)."""

NOT_DONE_EXIT = 3
"""``rig puncture``'s exit status when the puncture did not end on target and home (a trip, a safe stop)."""


def one_embryo(stage: str, embryo_file: str | None, option: str = "--stage"):
    """The mean embryo of one stage (a rig punctures one embryo: ``mixed``, a row's draw, is refused)."""
    from .plant.contact import resolve_embryos

    model = resolve_embryos(embryo_file)
    if stage not in model.stages:
        raise CellpunctureError(f"{option} = {stage!r} is not a stage (valid: {', '.join(model.stages)})")
    return model.embryo(stage)


def rig_puncture_cmd(
    backend: str = typer.Option("sim", "--backend", help="sim | hil | daqmx"),
    rig: Optional[str] = typer.Option(None, "--rig", help="Rig file (TOML): backend, channels, limits, force bridge."),
    port: int = typer.Option(47000, "--port", help="The emulator's UDP port (hil backend: start it with "
                                                   "'cellpuncture hil serve --embryo STAGE')."),
    stage: str = typer.Option("gastrula", "--stage", help="The simulated embryo (sim backend): blastula | gastrula | "
                                                          "pharyngula | prehatching."),
    embryo_file: Optional[str] = typer.Option(None, "--embryo-file", help="Embryo file (TOML) for the sim backend."),
    mode: str = typer.Option("hybrid", "--mode", help="hybrid | position | force | hard-switch"),
    force_law: str = typer.Option("tde-pid-force", "--force-law", help="tde-pid-force | pid-force"),
    plant: str = typer.Option(DEFAULT_PLANT, "--plant", help="The laws' nominal model (and the sim backend's rig)."),
    seed: int = seed_option(help="Seed of the force sensor's calibration and the simulated rig's noise."),
    max_s: float = typer.Option(2.0, "--max-s", help="Longest the task may run before the loop's safe stop [s]."),
    out: Optional[str] = out_dir_option(help="Directory for rig_puncture.h5."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Puncture one embryo on a rig: the supervisor in the real-time loop at 1 kHz; print what it did.

    Exit status 0 when the puncture ended on target and back home, 3 when it tripped (safe retract)
    or the loop stopped safely (ramp to 0 V), 2 for bad input.
    """
    from pathlib import Path

    from .core.config import resolve_plant
    from .plant.sensors import ForceSensorParams, calibrate
    from .puncture.campaign import prepare_puncture
    from .puncture.rig_loop import puncture_on_rig, write_rig_record
    from .puncture.supervisor import PunctureSettings
    from .sim.conditions import get_conditions

    rig_cfg = None
    if rig is not None:
        from .hardware.rig import load_rig

        rig_cfg = load_rig(rig)
        backend, port = rig_cfg.backend, rig_cfg.hil_port
    if backend not in ("sim", "hil", "daqmx"):
        raise CellpunctureError(f"--backend = {backend!r} is not valid (valid: sim, hil, daqmx)")
    cond = get_conditions(RIG_PUNCTURE_CONDITIONS)
    if rig_cfg is not None and abs(rig_cfg.rate_hz * cond.dt_s - 1.0) > 1e-9:
        raise CellpunctureError(f"rate_hz = {rig_cfg.rate_hz!r} in {rig}: a puncture runs at "
                                f"{1.0 / cond.dt_s:g} Hz (valid: {1.0 / cond.dt_s:g})")
    if backend == "daqmx" and rig_cfg is None:
        raise CellpunctureError("--backend daqmx needs --rig FILE.toml (channels, limits and the force bridge)")
    settings = PunctureSettings(mode=mode, force_law=force_law)
    emb = one_embryo(stage, embryo_file)
    sensor = ForceSensorParams()
    setup = prepare_puncture(emb, settings, plant=plant, conditions=cond.name, sensor=sensor, seed=seed)
    true = cond.apply(resolve_plant(plant))
    if backend == "sim":
        from .hardware.backends.sim import PunctureSimRig

        the_rig = PunctureSimRig(true, cond.dt_s, emb, sensor=sensor, x0=settings.x_start_m, seed=seed)
    elif backend == "hil":
        from .hardware.backends.hil import HilRig

        the_rig = HilRig(port, true, x0=settings.x_start_m, force_calibration=calibrate(sensor, seed=seed))
    else:
        from .hardware.backends.daqmx import DaqmxRig

        the_rig = DaqmxRig(rig_cfg)
    try:
        res = puncture_on_rig(the_rig, setup, realtime=backend != "sim", target_depth_m=settings.target_depth_m,
                              max_s=max_s)
    finally:
        the_rig.close()
    s = {"backend": backend, **res.summary()}
    if backend == "sim":  # what only a simulator knows
        s["simulated_tear_s"] = the_rig.plant.torn_at_s if the_rig.plant.torn_at_s >= 0 else None
    if out is not None:
        s["record"] = str(write_rig_record(res, Path(out) / "rig_puncture.h5",
                                           {"backend": backend, "mode": mode, "force_law": force_law, "seed": seed,
                                            "plant": plant, "embryo": emb.to_dict() if backend == "sim" else None}))
    if as_json:
        print_json(s)
    else:
        print_figures(f"one puncture on the {backend} rig, {mode} mode (um, mN, ms, us)", s)
        for e in res.events:
            print(f"  {e['t_s'] * 1e3:8.1f} ms  {e['from']} -> {e['to']}  ({e['reason']})")
    if res.outcome != "done":
        raise Exit(NOT_DONE_EXIT)
