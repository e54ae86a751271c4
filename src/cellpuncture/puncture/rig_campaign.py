"""A row of embryos on a rig: the XYZ stage to each in turn, one puncture each in the real-time loop, the row's summary.

The rig's ``stage`` (:class:`~cellpuncture.hardware.interfaces.Stage`) moves along the row by
the pitch; :func:`~cellpuncture.puncture.rig_loop.puncture_on_rig` punctures the embryo there
with the supervisor and laws of one :func:`~cellpuncture.puncture.campaign.prepare_puncture`
(their states start afresh each time, bumpless from the voltage the rig holds).  A trip ends
that embryo's cycle and the row goes on, as a campaign does, unless it is the
:data:`MAX_TRIPS_IN_A_ROW`-th in a row (the needle or the sensor, rather than the embryos, is then the
likely cause, and an unattended row stops for an operator); the loop's safe stop (a device
fault), or a fault during the stage's move (the needle home, the piezo holding), ends the row,
the rest of it not punctured, and says why; so does a Ctrl-C between two punctures (the needle
is home then).  A row longer than the stage's travel is refused before anything moves.  An
``on_embryo`` callback sees each embryo's line the moment its puncture ends (the CLI writes the
embryo's files there, :class:`~cellpuncture.puncture.row_record.RowRecorder`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from numbers import Integral

import numpy as np

from ..core.errors import ConfigError
from ..core.stats import rate_ci
from ..hardware.loop import LOOP_FAULTS, fault_reason
from ..plant.contact import check_pitch
from .campaign import MAX_TASK_S, PunctureSetup
from .measure import SURVIVAL_CRITERIA, SurvivalCriterion, survival_lost_to
from .rig_loop import RigPuncture, puncture_on_rig
from .row_record import interrupt_after


MAX_TRIPS_IN_A_ROW = 3
"""By default a row on a rig stops after this many punctures in a row that did not end ``done``."""


@dataclass
class RigRow:
    """What a row on a rig did: each embryo's puncture, the stage's move before it [s] and where the
    stage then said it was against its place in the row [m]; ``first`` is the row's embryo the run
    began at (0, or where a row was resumed), ``embryos`` how many it was to puncture."""

    punctures: list[RigPuncture]
    moves_s: list[float]
    embryos: int
    pitch_m: float
    stop_reason: str = "completed"
    stage_errors_m: list[float] = field(default_factory=list)
    first: int = 0

    def rows(self) -> list[dict]:
        """One row per embryo punctured (um, mN, s): the puncture's summary, the move and the cycle."""
        return [embryo_line(self.first + j, p, m, e)
                for j, (p, m, e) in enumerate(zip(self.punctures, self.moves_s, self.stage_errors_m))]

    def summary(self, survival: SurvivalCriterion = SurvivalCriterion()) -> dict:
        """The row's figures (the campaign's names where they mean the same), survival by ``survival``."""
        return row_summary(self.rows(), self.embryos, self.pitch_m, self.stop_reason, survival)


def survival_summary(lines: list[dict], survival: SurvivalCriterion = SurvivalCriterion()) -> dict:
    """Survival on a rig by ``survival``, from each line's estimated deformation and tip past the target
    (:meth:`~cellpuncture.puncture.rig_loop.RigPuncture.harm`; not measured: lost to it, as in a
    campaign): the rate over the lines judged (a resumed row's lines written before the estimates were,
    without their keys, are not), with its 95 % interval, and what each criterion lost."""
    judged = [r for r in lines if "deformation_um" in r and "tip_overshoot_um" in r]
    lost = [line_lost_to(r, survival) for r in judged]
    alive = sum(not x for x in lost)
    return {**survival.summary(), "survival_judged": len(judged),
            "survival_rate": alive / len(judged) if judged else None,
            "survival_rate_ci95": rate_ci(alive, len(judged)) if judged else None,
            "survival_lost_to": {c: sum(c in x for x in lost) for c in SURVIVAL_CRITERIA}}


def line_lost_to(line: dict, survival: SurvivalCriterion = SurvivalCriterion()) -> tuple[str, ...]:
    """The survival criteria a rig puncture's line (or summary: its ``outcome``, estimated ``deformation_um``
    and ``tip_overshoot_um``) failed by ``survival`` (empty: survived;
    :func:`~cellpuncture.puncture.measure.survival_lost_to`)."""
    d, tip = line.get("deformation_um"), line.get("tip_overshoot_um")
    return survival_lost_to(line["outcome"], None if d is None else d * 1e-6, None if tip is None else tip * 1e-6,
                            survival)


def row_summary(lines: list[dict], embryos: int, pitch_m: float, stop_reason: str,
                survival: SurvivalCriterion = SurvivalCriterion()) -> dict:
    """A row's figures from its embryos' lines (:func:`embryo_line`; a resumed row's earlier ones too), the
    success rate over ``embryos``, survival by ``survival`` (:func:`survival_summary`)."""
    done = [r for r in lines if r["outcome"] == "done"]
    cyc = np.array([r["cycle_s"] for r in lines])
    moves = [r["move_s"] for r in lines if r["move_s"] > 0]  # not the first of a run: it was put there
    outcomes: dict[str, int] = {}
    for r in lines:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    total = float(cyc.sum()) if cyc.size else 0.0
    return {"embryos": embryos, "punctured": len(lines), "success_rate": len(done) / embryos,
            "success_rate_ci95": rate_ci(len(done), embryos),
            "outcomes": outcomes, "mean_cycle_s": float(cyc.mean()) if cyc.size else None,
            "embryos_per_min": 60.0 * len(lines) / total if total > 0 else None,
            "mean_move_s": float(np.mean(moves)) if moves else 0.0,
            "mean_peak_force_mN": float(np.mean([r["peak_force_mN"] for r in done])) if done else None,
            **survival_summary(lines, survival),
            "mean_deformation_um": _mean(done, "deformation_um"),
            "mean_tip_overshoot_um": _mean(done, "tip_overshoot_um"),
            "max_abs_target_error_um": (float(max(abs(r["target_error_um"]) for r in done)) if done else None),
            "mean_stage_past_target_um": (float(np.mean([r["stage_past_target_um"] for r in done])) if done else None),
            "max_stage_past_target_um": (float(max(r["stage_past_target_um"] for r in done)) if done else None),
            "max_voltage_step_v": float(max(r["max_voltage_step_v"] for r in lines)) if lines else None,
            "max_abs_stage_error_um": (float(max(abs(r["stage_error_um"]) for r in lines)) if lines else None),
            "overruns": int(sum(r["overruns"] for r in lines)),
            "stale_readings": int(sum(r.get("stale_readings", 0) for r in lines)), "pitch_mm": pitch_m * 1e3,
            "stop_reason": stop_reason}


def _mean(lines: list[dict], key: str) -> float | None:
    """The mean of ``key`` over the lines that have it (``None``: none)."""
    v = [r[key] for r in lines if r.get(key) is not None]
    return float(np.mean(v)) if v else None


def embryo_line(i: int, p: RigPuncture, move_s: float, stage_error_m: float) -> dict:
    """Embryo ``i``'s line (um, mN, s): the puncture's summary, the stage's move before it and where the
    stage then said it was, and the cycle (the move, a lead-in to the start, the puncture)."""
    s = p.summary()
    return {"embryo": i, "move_s": move_s, "stage_error_um": stage_error_m * 1e6,
            "puncture_s": s["periods"] / p.rate_hz, "cycle_s": move_s + p.lead_in_s + s["periods"] / p.rate_hz,
            **s}


def _trips_in_a_row(punctures: list[RigPuncture]) -> list[str]:
    """The outcomes of the last punctures that did not end ``done``, oldest first."""
    out: list[str] = []
    for p in reversed(punctures):
        if p.outcome == "done":
            break
        out.append(p.outcome)
    return out[::-1]


def check_trips_in_a_row(n: int) -> None:
    """``--max-trips-in-a-row`` (0..1000; 0: never stop), checked."""
    if isinstance(n, bool) or not isinstance(n, Integral) or not 0 <= n <= 1000:
        raise ConfigError(f"--max-trips-in-a-row = {n!r} is out of range (valid: 0..1000; 0: the row never "
                          f"stops on trips)")


def check_row(embryos: int, pitch_m: float, travel_m: float | None = None) -> None:
    """A row's count (1..100000) and pitch, and its length within the stage's travel ``travel_m`` [m]
    where the stage has one, checked (before any rig is opened, where a caller can).

    Raises
    ------
    ConfigError
        Naming the bad one: ``--embryos = 0 is out of range (valid: 1..100000)``.
    """
    if isinstance(embryos, bool) or not isinstance(embryos, Integral) or not 1 <= embryos <= 100_000:
        raise ConfigError(f"--embryos = {embryos!r} is out of range (valid: 1..100000)")
    check_pitch(pitch_m)
    if travel_m is not None and (embryos - 1) * pitch_m > travel_m * (1 + 1e-12):
        raise ConfigError(f"a row of --embryos = {embryos} at --pitch-mm = {pitch_m * 1e3:g} is "
                          f"{(embryos - 1) * pitch_m * 1e3:g} mm long, beyond the stage's travel "
                          f"(valid: (embryos - 1) x pitch <= travel_mm = {travel_m * 1e3:g} mm)")


def row_on_rig(rig, setup: PunctureSetup, *, embryos: int, pitch_m: float, realtime: bool,
               target_depth_m: float, max_s: float = MAX_TASK_S,
               on_embryo: Callable[[dict, RigPuncture], None] | None = None, first: int = 0,
               max_trips_in_a_row: int = MAX_TRIPS_IN_A_ROW) -> RigRow:
    """Puncture ``embryos`` in a row on ``rig``, moving its ``stage`` one ``pitch_m`` along y before
    each but the first (the first is under the needle at y = 0).

    ``first``: the row resumed at its embryo ``first`` (0 <= first < embryos), which is under the
    needle at the stage's y = 0; the run punctures embryos ``first .. embryos - 1`` (their lines
    numbered so) and needs the travel of those only.

    ``on_embryo(line, puncture)`` is called as each puncture ends (``line``: :func:`embryo_line`), before
    the stage moves on; a Ctrl-C from the puncture's end to its return waits until then (the row stops
    after that embryo).  A Ctrl-C outside the loops' own
    handling (between two punctures) ends the row there as a fault does.

    ``max_trips_in_a_row``: after this many punctures in a row that did not end ``done`` (each a trip
    with its safe retract, or ``not_home``) the row stops, the needle home, and says which and why
    (0: never; a row resumed starts counting afresh).

    Raises
    ------
    ConfigError
        For a count or pitch out of range, a rig without a stage, or a row longer than the stage's
        travel (``travel_m``, where the stage has one), before anything is written (and as
        :func:`~cellpuncture.puncture.rig_loop.puncture_on_rig`).
    """
    check_row(embryos, pitch_m)
    if isinstance(first, bool) or not isinstance(first, Integral) or not 0 <= first < embryos:
        raise ConfigError(f"the row's first embryo = {first!r} is out of range (valid: 0..{embryos - 1})")
    if embryos - first > 1 and getattr(rig, "stage", None) is None:
        raise ConfigError("this rig has no XYZ stage to move along a row (valid: --embryos 1)")
    if embryos - first > 1:
        check_row(embryos - first, pitch_m, getattr(rig.stage, "travel_m", None))
    check_trips_in_a_row(max_trips_in_a_row)
    punctures: list[RigPuncture] = []
    moves: list[float] = []
    errors: list[float] = []
    reason = "completed"
    for i in range(first, embryos):
        move = error = 0.0
        try:
            if i > first:
                t0 = rig.clock.now()
                try:
                    rig.stage.move_to((0.0, (i - first) * pitch_m, 0.0))
                except LOOP_FAULTS as exc:  # the needle is home, the piezo holds: the row stops here
                    reason = f"the stage's move to embryo {i}: {fault_reason(exc)}"
                    break
                move = rig.clock.now() - t0
                error = rig.stage.position()[1] - (i - first) * pitch_m
            res = puncture_on_rig(rig, setup, realtime=realtime, target_depth_m=target_depth_m, max_s=max_s)
            with interrupt_after():  # the puncture kept whole, its files too, then the Ctrl-C
                park = getattr(getattr(rig, "stage", None), "park", None)
                if park is not None:  # no force held open-loop on the stage while nothing runs its law
                    park()
                punctures.append(res)
                moves.append(move)
                errors.append(error)
                if on_embryo is not None:
                    on_embryo(embryo_line(i, res, move, error), res)
        except KeyboardInterrupt:  # outside the loops (which take their own): the needle is home
            kept = len(punctures) == i - first + 1
            reason = f"interrupted (Ctrl-C) {'after' if kept else 'at'} embryo {i}"
            break
        if res.safe_stop:  # the rig itself failed: the rest of the row waits for an operator
            reason = f"embryo {i}: {res.stop_reason}"
            break
        trips = _trips_in_a_row(punctures)
        if max_trips_in_a_row and len(trips) >= max_trips_in_a_row and i < embryos - 1:
            reason = (f"{len(trips)} trips in a row (embryos {i - len(trips) + 1}-{i}: {', '.join(trips)}): the "
                      f"needle or the sensor rather than the embryos is the likely cause; the rest of the row "
                      f"waits for an operator")
            break
    return RigRow(punctures, moves, embryos - first, pitch_m, reason, errors, first)
