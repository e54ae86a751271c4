"""The tracking experiment behind ``cellpuncture track``: one closed loop, summarised, optionally recorded."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from ..control import make_controller
from ..core.config import resolve_plant
from ..core.errors import ConfigError
from ..core.results import Run
from ..plant.catalogue import DEFAULT_PLANT
from ..records import Recorder
from ..sim.conditions import get_conditions
from ..sim.disturbances import resolve_disturbance
from ..sim.engine import prepare
from ..sim.references import resolve_reference


@dataclass
class TrackResult:
    """Outcome of :func:`track`.

    Attributes
    ----------
    run : Run
        The closed-loop run.
    record : Path or None
        The HDF5 record, when ``out`` was given.
    plot : Path or None
        The PNG, when ``out`` was given.
    """

    run: Run
    record: Path | None = None
    plot: Path | None = None

    def summary(self) -> dict:
        """The ``--json`` object of ``cellpuncture track`` (um, %, V)."""
        s = self.run.summary()
        cfg = self.run.config
        return {"controller": cfg["controller"], "reference": cfg["reference"]["name"],
                "rmse_um": s["rmse_m"] * 1e6, "max_error_um": s["max_error_m"] * 1e6,
                "nonlinearity_pct": s["nonlinearity"] * 100, "u_max_v": s["u_max_v"],
                "steps": self.run.steps, "sim_wall_s": self.run.wall_s,
                "completed": self.run.completed}


def track(controller: str, reference: str, *, plant: str = DEFAULT_PLANT, model: str = DEFAULT_PLANT,
          dt: float | None = None, duration_s: float | None = None, disturbance: str | None = None,
          noise_um: float | None = None, seed: int = 0, out: str | Path | None = None,
          conditions: str | None = None, derivatives: str = "red", tde_delay: int = 0,
          hysteresis_model: bool = False) -> TrackResult:
    """Run one tracking experiment on the simulator.

    Parameters
    ----------
    controller : str
        Registered controller name.
    reference : str
        ``sine``, ``chirp``, ``triangle``, ``ramp-hold`` or a ``t,x_um`` CSV path.
    plant, model : str
        True plant and the controller's nominal model: catalogue names or TOML files.
    dt : float, optional
        Step [s]; default the conditions' (0.1 ms without conditions).
    duration_s : float, optional
        Length [s]; default the reference's own.
    disturbance : str, optional
        ``shock`` or None.
    noise_um : float, optional
        Overrides the true plant's sensor noise standard deviation [um].
    seed : int
        Seed of every random draw.
    out : path, optional
        Directory receiving ``run.h5`` and ``run.png``.
    conditions : str, optional
        ``sim`` or ``hil`` (:mod:`~cellpuncture.sim.conditions`): sets the step,
        the true plant's sensor and DAC, and the TDE controllers' tuning.
        Without it the plant files are used as they are.
    derivatives : str
        State source of the TDE controllers (``red``, ``red-linear``, ``red-raw`` or ``exact``).
    tde_delay : int
        ``L`` of the TDE controllers in samples: 0 ours (default), 1 the book's (6.4)
        (:mod:`~cellpuncture.control.tde`).
    hysteresis_model : bool
        The model-based TDE laws with the nominal hysteresis out of the lumped term (ours;
        :func:`~cellpuncture.control.registry.make_controller`); off: the book's laws.
    """
    true_plant = resolve_plant(plant)
    nominal = resolve_plant(model)
    cond = get_conditions(conditions) if conditions is not None else None
    if cond is not None:
        true_plant = cond.apply(true_plant)
    if dt is None:
        dt = cond.dt_s if cond is not None else 1e-4
    if noise_um is not None:
        if not (0 <= noise_um <= 1000):
            raise ConfigError(f"--noise-um = {noise_um!r} is out of range (valid: 0 <= value <= 1000 um)")
        true_plant = replace(true_plant, sensor=replace(true_plant.sensor, noise_m=noise_um * 1e-6))
    ctrl = make_controller(controller, nominal, conditions=cond.name if cond is not None else "sim",
                           derivatives=derivatives, tde_delay=tde_delay, hysteresis_model=hysteresis_model)
    ref = resolve_reference(reference, stroke_m=true_plant.stroke_m)
    sim = prepare(ctrl, ref, true_plant, dt=dt, duration_s=duration_s,
                  disturbance=resolve_disturbance(disturbance), seed=seed, model=nominal)
    sim.config["conditions"] = cond.to_dict() if cond is not None else None
    sim.config["derivatives"] = derivatives
    sim.config["tde_delay"] = tde_delay
    sim.config["hysteresis_model"] = bool(hysteresis_model)
    if out is None:
        return TrackResult(sim.run())
    out = Path(out)
    rec_path = out / "run.h5"
    rec = Recorder(rec_path, sim.signal_names, sim.signal_units, sim.config)
    chunk = max(1, int(round(0.5 / dt)))
    try:
        run = sim.run(chunk_steps=chunk, on_chunk=rec.append)
    except BaseException:
        rec.close()
        raise
    result = TrackResult(run, record=rec_path)
    rec.close(summary=result.summary())
    from ..reports.plots import plot_tracking

    result.plot = plot_tracking(run, out / "run.png", title=f"{controller} on {ref.name}")
    return result
