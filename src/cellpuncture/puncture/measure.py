"""What one simulated puncture did to its embryo, measured from its log and its recorded transitions.

Per embryo: outcome (``done``, the trip -- ``intact`` where the supervisor found, on target, that
a detected rupture was false -- or ``not_torn`` where the cycle ran to its end on a false
rupture detection while the chorion never tore and the supervisor did not find it), rupture time and detection delay,
peak force (at the tear itself, which the plant's sub-steps record), chorion deformation at
rupture and the tip's speed into it just before the tear, overshoot past the target (of the
stage, which the laser measures, and of the needle's tip, which rings on the sensor's flexure
after the tear), the largest force step between samples while the weight factor hands over
in either direction (the membrane's own tear left out), the largest voltage step (the tear
included) and the switch's own share of it, the largest voltage step of the whole way out
(from the detection until on target), and the puncture's duration.

Survival criterion (ours, documented; :class:`SurvivalCriterion`, a lab's own too): an embryo
survives a successful puncture if the chorion was deformed by at most ``SURVIVAL_DEFORMATION_M``
(45 um, about 4 % of its 1.2 mm diameter) and the needle's tip went at most
``SURVIVAL_OVERSHOOT_M`` (5 um) past the target depth (the tip, not the stage: it is what
enters the embryo, and it rings on the sensor's flexure past where the stage stops).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import ConfigError
from ..plant.contact import EmbryoParams
from ..sim.puncture import PunctureRun

SURVIVAL_DEFORMATION_M = 45e-6
SURVIVAL_OVERSHOOT_M = 5e-6
SURVIVAL_CRITERIA = ("outcome", "deformation", "tip_overshoot")
"""The criteria an embryo survives by (:func:`survival_lost_to`), in the order they are judged."""
SURVIVAL_DEFORMATION_MAX_M = 600e-6
"""The largest deformation a criterion may allow [m]: half the chorion's 1.2 mm diameter."""
SURVIVAL_OVERSHOOT_MAX_M = 100e-6
"""The largest tip overshoot a criterion may allow [m] (the deepest target)."""


@dataclass(frozen=True)
class SurvivalCriterion:
    """What a successful puncture may do to its embryo and still count as survived (ours by default:
    45 um of deformation, about 4 % of the chorion's diameter, and the tip 5 um past the target; a
    lab sets its own, ``puncture --survival-deformation-um / --survival-tip-um``).

    Attributes
    ----------
    deformation_m : float
        The most the chorion may deform at the tear [m] (0 < value <= 600 um).
    tip_overshoot_m : float
        The most the needle's tip may go past the target [m] (0 <= value <= 100 um).
    """

    deformation_m: float = SURVIVAL_DEFORMATION_M
    tip_overshoot_m: float = SURVIVAL_OVERSHOOT_M

    def __post_init__(self) -> None:
        d, t = self.deformation_m, self.tip_overshoot_m
        if not 0.0 < d <= SURVIVAL_DEFORMATION_MAX_M:
            raise ConfigError(f"--survival-deformation-um = {d * 1e6:g} um is out of range (valid: 0 < value <= "
                              f"{SURVIVAL_DEFORMATION_MAX_M * 1e6:g} um)")
        if not 0.0 <= t <= SURVIVAL_OVERSHOOT_MAX_M:
            raise ConfigError(f"--survival-tip-um = {t * 1e6:g} um is out of range (valid: 0 <= value <= "
                              f"{SURVIVAL_OVERSHOOT_MAX_M * 1e6:g} um)")

    def summary(self) -> dict:
        """The criterion as the summaries name it [um]: ``survival_deformation_um``, ``survival_tip_um``."""
        return {"survival_deformation_um": self.deformation_m * 1e6, "survival_tip_um": self.tip_overshoot_m * 1e6}


WINDOW_MARGIN = 5
"""Samples either side of a hand-over that its step measures include."""


def event_time(events: list, reason: str) -> float | None:
    """The time of the first transition recorded with ``reason`` [s], ``None`` if none."""
    return next((e["t_s"] for e in events if e["reason"] == reason), None)


def outcome_of(events: list, torn_at_s: float | None = None) -> str:
    """``done``, the reason of the trip that retracted, ``unfinished``, ``not_home`` (the cycle ran
    to its end but the needle did not come back within 1 um of the start), or ``not_torn``: the
    cycle ran to its end on a false rupture detection while the chorion never tore (which only the
    simulator knows: ``torn_at_s``, -1 for never; ``None`` on a rig, where nobody knows), a failed
    puncture."""
    last = events[-1] if events else None
    if last and last["to"] == "done":
        if last["reason"] == "not_home":
            return "not_home"
        return "not_torn" if torn_at_s is not None and torn_at_s < 0 else "done"
    return next((e["reason"] for e in events if e["to"] == "retract"), "unfinished")


def switch_windows(t: np.ndarray, rho: np.ndarray, t_contact: float | None,
                   t_detect: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The samples of the two hand-overs: in (contact until the weight reaches 1) and out (the
    rupture's detection until it is back at 0), ``WINDOW_MARGIN`` samples either side."""
    win_in = np.zeros(t.size, bool)
    win_out = np.zeros(t.size, bool)
    if t_contact is not None:
        k = int(np.searchsorted(t, t_contact - 1e-12))
        full = np.nonzero(rho[k:] >= 0.999)[0]
        k_end = k + (int(full[0]) if full.size else 0)
        win_in[max(0, k - WINDOW_MARGIN):k_end + WINDOW_MARGIN + 1] = True
    if t_detect is not None:
        k = int(np.searchsorted(t, t_detect - 1e-12))
        zero = np.nonzero(rho[k:] <= 1e-3)[0]
        k_end = k + (int(zero[0]) if zero.size else t.size)
        win_out[max(0, k - WINDOW_MARGIN):k_end + WINDOW_MARGIN + 1] = True
    return win_in, win_out


def largest_change(change: np.ndarray, window: np.ndarray) -> float:
    """The largest of the sample-to-sample ``change`` (one shorter than ``window``) between two
    samples both in ``window``; 0 where there are none."""
    w2 = window[1:] & window[:-1]
    return float(np.max(change[w2])) if w2.any() else 0.0


def measure(run: PunctureRun, emb: EmbryoParams, events: list, *, x_start_m: float,
            target_depth_m: float, blend_out: bool = True,
            survival: SurvivalCriterion = SurvivalCriterion()) -> tuple[str, dict]:
    """The outcome and the figures of one puncture (SI).

    Parameters
    ----------
    run : PunctureRun
        The puncture's log and what the plant recorded at the tear.
    emb : EmbryoParams
        The embryo (its surface relative to the needle's start).
    events : list of dict
        The supervisor's recorded transitions (:func:`~cellpuncture.puncture.stages.decode_events`).
    x_start_m : float
        The needle's start position [m].
    target_depth_m : float
        The depth past the rupture position the supervisor aims for [m].
    blend_out : bool
        Whether the weight's blend has the command after the detection (the book's way out);
        ``False`` for the LQ way out, which has it alone: the switch then has no share on the way
        out (0), whatever the idle laws' logged outputs.
    survival : SurvivalCriterion
        What a done puncture may do and its embryo survive.
    """
    t, fe, rho, x, y, u = run["t"], run["f_contact"], run["rho"], run["x"], run["y_tip"], run["u"]
    xe = x_start_m + emb.surface_m
    outcome = outcome_of(events, run.torn_at_s)
    rupture_t = run.torn_at_s if run.torn_at_s >= 0 else None
    det = event_time(events, "rupture")
    delay = (det - rupture_t) if (det is not None and rupture_t is not None) else None
    # the tip where and how fast it went into the chorion at the tear (recorded by the plant's
    # sub-steps, not interpolated from the log, whose sample may straddle the lurch after the
    # tear): at a force-threshold tear of (8.5) the deformation is (f_rupture - c v) / k, so the
    # speed is the one thing about the deformation that a controller decides
    deform = float(run.tip_at_tear_m - xe) if rupture_t is not None else None
    speed = float(run.tip_speed_at_tear_m_per_s) if rupture_t is not None else None
    target = overshoot = tip_overshoot = None
    if det is not None:
        k_det = int(np.searchsorted(t, det))
        target = float(x[k_det] + target_depth_m)
        overshoot = max(0.0, float(np.max(x[k_det:]) - target))
        tip_overshoot = max(0.0, float(np.max(y[k_det:]) - target))
    # the force's steps leave out the membrane's own tear (its force falls by itself over
    # drop_time_s), which no controller causes; the voltage's are measured through it, since
    # only the controllers make the voltage
    win_in, win_out = switch_windows(t, rho, event_time(events, "contact"), det)
    tear = np.zeros(t.size, bool)
    if rupture_t is not None:
        tear = (t >= rupture_t - run.dt) & (t <= rupture_t + emb.drop_time_s + 1e-3)
    dfe, du = np.abs(np.diff(fe)), np.abs(np.diff(u))
    fin, fout = largest_change(dfe, win_in & ~tear), largest_change(dfe, win_out & ~tear)
    vin, vout = largest_change(du, win_in), largest_change(du, win_out)
    # the switch's own share of a voltage change, d(rho) (u_f - u_p): the rest of it is the laws'
    # own motion, (1 - rho) du_p + rho du_f
    blend = np.abs(np.diff(rho) * (run["u_f"][:-1] - run["u_p"][:-1]))
    # the whole way out, from the last sample before the detection to the one on target (or the
    # run's end): the switch's window ends with the weight, position control's own answer to the
    # tear goes on after it
    way_out = way_in = after_tear = None
    if det is not None:
        k0 = max(0, int(np.searchsorted(t, det - 1e-12)) - 1)
        end = event_time(events, "on_target")
        k1 = t.size if end is None else int(np.searchsorted(t, end - 1e-12)) + 1
        way_out = float(np.max(np.abs(np.diff(u[k0:k1])))) if k1 - k0 > 1 else 0.0
        # what "the voltage never steps" is measured by (the simulator knows the tear): the largest
        # change on the way in, from the task's start to the last sample before the tear (the approach
        # and force control), against the largest from there on until on target (the tear's samples
        # before the detection included)
        if rupture_t is not None:
            kt = int(np.searchsorted(t, rupture_t)) - 1
            way_in = float(np.max(np.abs(np.diff(u[:kt + 1])))) if kt > 0 else 0.0
            after_tear = float(np.max(np.abs(np.diff(u[max(kt, 0):k1])))) if k1 - kt > 1 else 0.0
    # the peak contact force: the log's samples, or the force at the tear itself (between
    # samples at 1 ms, about 0.5 mN above the last sample before it at the puncture's rate)
    peak = float(np.max(fe))
    if rupture_t is not None:
        peak = max(peak, emb.stiffness_n_per_m * deform + emb.damping_ns_per_m * speed)
    lost_to = survival_lost_to(outcome, deform, tip_overshoot, survival)
    survived = not lost_to
    return outcome, {"peak_force_n": peak, "rupture_time_s": rupture_t, "detection_delay_s": delay,
                     "deformation_m": deform, "speed_at_rupture_m_per_s": speed, "overshoot_m": overshoot,
                     "tip_overshoot_m": tip_overshoot, "target_m": target,
                     "max_switch_force_step_n": max(fin, fout), "max_voltage_step_v": max(vin, vout),
                     "switch_in_force_step_n": fin, "switch_out_force_step_n": fout,
                     "switch_in_voltage_step_v": vin, "switch_out_voltage_step_v": vout,
                     "switch_in_blend_step_v": largest_change(blend, win_in),
                     "switch_out_blend_step_v": largest_change(blend, win_out) if blend_out else 0.0,
                     "way_out_voltage_step_v": way_out, "way_in_voltage_step_v": way_in,
                     "after_tear_voltage_step_v": after_tear,
                     "puncture_time_s": float(t[-1] + run.dt), "survived": survived, "lost_to": lost_to}


def survival_lost_to(outcome: str, deformation_m: float | None, tip_overshoot_m: float | None,
                     criterion: SurvivalCriterion = SurvivalCriterion()) -> tuple[str, ...]:
    """The survival criteria an embryo's puncture failed (empty: it survived): ``outcome`` (not
    ``done``; nothing else is then counted), ``deformation`` (the chorion deformed by more than the
    criterion's at the tear), ``tip_overshoot`` (the tip went more than the criterion's past the
    target, or was not measured).

    >>> survival_lost_to("done", 50e-6, 6e-6)
    ('deformation', 'tip_overshoot')
    >>> survival_lost_to("done", 30e-6, 1e-6)
    ()
    >>> survival_lost_to("done", 50e-6, 6e-6, SurvivalCriterion(60e-6, 10e-6))
    ()
    """
    if outcome != "done":
        return ("outcome",)
    lost = []
    if deformation_m is None or not deformation_m <= criterion.deformation_m:
        lost.append("deformation")
    if tip_overshoot_m is None or not tip_overshoot_m <= criterion.tip_overshoot_m:
        lost.append("tip_overshoot")
    return tuple(lost)


__all__ = ["measure", "outcome_of", "survival_lost_to", "SurvivalCriterion", "event_time", "switch_windows",
           "largest_change", "SURVIVAL_DEFORMATION_M", "SURVIVAL_OVERSHOOT_M", "SURVIVAL_CRITERIA"]
