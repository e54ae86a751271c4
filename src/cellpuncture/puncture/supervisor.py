"""The puncture supervisor: the four stages, the force/position switching, and the safety trips, compiled.

One step of :func:`puncture_task` reads the laser measurement and the force
sensor's ADC counts (converted with the calibration map), checks the trips,
advances the stage machine of :mod:`~cellpuncture.puncture.stages` (every
transition checked against its table and recorded), plans the position
reference, updates the weight factor and mixes the two controllers::

    u = (1 - rho) u_p + rho u_f                              (8.1)
    rho' = kf (fe - fp2f), projected onto [0, 1]             (8.4, mode "hybrid")

``u_p`` is FONTSM-TDE and ``u_f`` TDE-PID (or PID), both on the voltage
actually applied, so either can take over without a step; in contact TDE-PID
runs every step on the force predicted between the sensor's conversions.  The
baselines: ``hard-switch`` (rho jumps between 0 and 1 at the threshold),
``force`` (a fixed-rate blend towards force control while the force is above
the threshold, back after the rupture), and ``position`` (rho = 0 throughout).

Puncture is detected from the force drop: the reading falls below its running
peak by ``max(drop_abs, drop_frac * peak)``, and by as much more than the stage's
retreat explains (``drop_gate``: an elastic pull-back is no tear).  After it the position reference
is re-planned from where the stage is, with its velocity, to the target depth
(a quintic that never passes the target), the force law holds its last output
(with ``unload_held_force``, that output less the released load's worth) while
the weight hands back (at most at the rate of a zero contact force), and
the position law's model fades the measured force out -- into the needle's
ring on the flexure predicted by :mod:`~cellpuncture.estimation.needle`
where the settings ask for it.  The approach starts from rest and reaches its
speed smoothly.  Settled on target, the puncture is confirmed: a force still
above the contact's threshold on average over the settling means the chorion
did not tear (a false detection), and the needle backs out (trip ``intact``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numba as nb
import numpy as np

from ..control.base import clamp
from ..control.fontsm import fontsm_kernel
from ..control.force import (FLEXURE_STIFFNESS_N_PER_M, P_KENV, force_between_conversions, force_engage,
                             pid_force_kernel, tde_pid_force_kernel)
from ..control.tde import S_FEXT, S_OWN, S_U
from ..control.way_out import L_KE, lq_way_out_start, lq_way_out_step
from ..control.way_out import N_PARAMS as N_LQ
from ..control.way_out import N_STATE as N_LQS
from ..core.errors import ConfigError, check_ranges
from ..estimation.needle import N_PARAMS as N_NEEDLE
from ..estimation.needle import needle_observer_start, needle_observer_step
from .stages import TRANSITIONS

MODES = {"hybrid": 0.0, "position": 1.0, "force": 2.0, "hard-switch": 3.0}
FORCE_LAWS = {"tde-pid-force": 0.0, "pid-force": 1.0}
WAY_OUTS = ("blend", "lq")
"""After the rupture: the book's blend (8.1) handing back to the position law, or the LQ way out."""
WAY_OUT_PLANS = {"stage": 2.0, "rest": 1.0}
"""The LQ way out's plan to the target (:attr:`PunctureSettings.way_out_plan`) and its code in the
parameters' way-out slot (0 there: the blend)."""
IDLE_REFERENCES = {"approach": 0.0, "stage": 1.0, "never-ahead": 2.0}
"""While the force law alone has the command, the idle position law's reference: the approach run on,
the stage followed, or the approach held back to the stage wherever it would run ahead of it
(:attr:`PunctureSettings.idle_reference`)."""

# parameter slots
(P_MODE, P_X0, P_VAPP, P_FP2F, P_KF, P_BLEND, P_FDRATE, P_DROPABS, P_DROPFRAC, P_DEPTH, P_TPOS, P_TEXIT,
 P_FLIM, P_XMAX, P_RANGE, P_CALOFF, P_CALSCALE, P_TPMAX, P_XCMAX, P_TOL, P_TSETTLE, P_TRET, P_LAW,
 P_FPERIOD, P_FADE, P_TRAMP, P_PREDICT, P_HBMIN) = range(28)
P_TRACK = 28
P_UNLOAD = 29
P_NOBS = 30
P_NEEDLE = 31  # the needle observer's parameters (estimation.needle), N_NEEDLE of them
P_TABLE = P_NEEDLE + N_NEEDLE
P_WAYOUT = P_TABLE + TRANSITIONS.size  # the LQ way out after the rupture (control.way_out): its WAY_OUT_PLANS code
P_LQ = P_WAYOUT + 1  # its parameters, N_LQ of them
P_FSLEW = P_LQ + N_LQ  # the force law's slew limit [V/s] (0: none)
P_XPAST = P_FSLEW + 1  # the trip's margin past the target after the rupture [m]
P_GATE = P_XPAST + 1  # the drop gate's stiffness [N/m] (0: off; PunctureSettings.drop_gate)
P_OSLEW = P_GATE + 1  # the command's slew limit from the detection until on target [V/s] (0: none; not the LQ's)
N_PARAMS = P_OSLEW + 1

# state slots
(S_STAGE, S_RHO, S_TSTAGE, S_FPEAK, S_FCONTACT, S_TCONTACT, S_MX0, S_MV0, S_MX1, S_MT, S_MT0, S_XRUP,
 S_FMEAS, S_SETTLE, S_ULAST, S_TDETECT, S_FD, S_XTARGET, S_RHORATE, S_UF, S_FDET, S_FANCH, S_YANCH,
 S_NQ, S_NQD, S_FLAST, S_FPREV, S_NSTEP, S_NCONV) = range(29)
S_FSETTLE = 29  # the force reading integrated over the settling on target [N s]
S_YFAR = 30  # the stage's furthest since the force's running peak [m] (the drop gate's retreat is from there)
S_LQ = 31  # the LQ way out's observer and last command, N_LQS of them
N_STATE = S_LQ + N_LQS

N_EVENTS = 64
SIGNALS = ("stage", "rho", "f_meas", "fd", "xd_task", "u_p", "u_f")
UNITS = ("1", "1", "N", "N", "m", "V", "V")


_SETTING_RANGES = {  # field: (low, low included, high) [SI]; finite, so that no check or trip is ever disabled
    "x_start_m": (0.0, True, 1e-3),
    "approach_speed_m_per_s": (0.0, False, 0.01),
    "switch_force_n": (0.0, False, 1.0),
    "weight_gain": (0.0, False, 1e9),
    "blend_rate_per_s": (0.0, False, 1e6),
    "force_rate_n_per_s": (0.0, False, 100.0),
    "drop_abs_n": (0.0, False, 1e3),
    "drop_frac": (0.0, False, 1.0),
    "target_depth_m": (0.0, False, 1e-3),
    "position_time_s": (0.0, False, 10.0),
    "exit_time_s": (0.0, False, 10.0),
    "retract_time_s": (0.0, False, 10.0),
    "force_limit_n": (0.0, False, 1.0),
    "travel_limit_m": (0.0, False, 1e-3),
    "max_past_target_m": (0.0, False, 1e-4),
    "max_puncture_s": (0.0, False, 3600.0),
    "max_contact_travel_m": (0.0, False, 1e-3),
    "settle_tol_m": (0.0, False, 1e-4),
    "settle_time_s": (0.0, False, 10.0),
    "force_feed_fade_s": (0.0, False, 1.0),
    "approach_ramp_s": (0.0, True, 1.0),
    "drop_gate_stiffness_n_per_m": (0.0, False, 1e9),
}


@dataclass(frozen=True)
class PunctureSettings:
    """The task's settings (SI).

    Attributes
    ----------
    mode : str
        ``hybrid``, ``position``, ``force`` or ``hard-switch``.
    force_law : str
        ``tde-pid-force`` or ``pid-force``.
    x_start_m : float
        Needle start position (stage coordinates) [m]: 10 um, above the 7 um the
        stage keeps at 0 V after a descent (the hysteresis), so that home is reachable.
    approach_speed_m_per_s : float
        Constant approach speed [m/s] (position control).
    switch_force_n : float
        fp2f, the force above which force control takes over (book: 0.05 N in its
        reconstructed units; ours 5 mN, a gentle contact detection).
    weight_gain : float
        kf of (8.4) [1/(N s)]: 4e4 hands over to force control about 10 ms after contact, and
        back to position control in 1 / (kf fp2f) = 5 ms after the rupture.
    handback_min_s : float
        If above 0, the weight falls after the rupture no faster than over this time [s]
        (0: as (8.4) has it, 5 ms).  Measured on 100 embryos (README): over 50 ms the worst
        voltage change between samples falls from 4.4 / 6.9 V to 1.7 / 1.6 V (``sim`` /
        ``hil``), but the held force-control voltage pushes the needle deeper for longer: its
        tip passes the target by 1.88 / 1.04 um on average against 1.49 / 0.58.
    blend_rate_per_s : float
        Rate of the fixed-rate blend (mode ``force``) [1/s].
    force_rate_n_per_s : float
        Slope of the desired force during the puncture (book: 0.48 N/s) [N/s].
    drop_abs_n, drop_frac : float
        Rupture detection: the reading falls below its peak by the larger of these.
    target_depth_m : float
        Depth past the rupture position to reach [m].
    position_time_s, exit_time_s, retract_time_s : float
        Durations of the positioning, exit and safe-retract moves [s].
    force_limit_n : float
        Safety trip above this force [N].
    travel_limit_m : float
        Safety trip beyond this stage position [m].
    max_past_target_m : float
        Safety trip if, after the rupture (positioning and exit), the stage passes the target by more
        than this [m]: a way out that runs away into the embryo.  10 um: 2.5 times the furthest
        the laser reads the stage past its target over 4000 seeded punctures in every mode and
        way out, both conditions (4.0 um; README), half the target depth.
    max_puncture_s : float
        Safety trip if no rupture is detected this long after contact [s].
    max_contact_travel_m : float
        Safety trip if no contact is made before the approach reference reaches this [m].
    settle_tol_m, settle_time_s : float
        On target when within the tolerance for this long (a trip if not within
        ``position_time_s + 0.2 s``).
    force_feed_fade_s : float
        After the rupture the position law's model stops taking the measured force (the
        flexure's ringing, faster than the sensor converts): the last reading fades out over
        this time [s], to zero or into the needle observer's prediction.
    needle_observer : bool
        After the rupture, give the position law's model the flexure force predicted every
        step by the needle observer (:mod:`~cellpuncture.estimation.needle`, corrected at
        each conversion) instead of nothing: the ring of the unloaded needle pulls the stage
        by tens of millinewtons, and the law's differentiator, tuned for nanometre residuals,
        does not follow it.  Used where the control step resolves the ring
        (``sqrt(k/m) dt < 1``: at 0.1 ms, not at 1 ms).  Off by default: measured on 100
        embryos in ``sim`` (hybrid) it halves the stage's overshoot (0.96 to 0.50 um) and
        shortens the cycle by 0.05 s, but the needle, ringing against a stage that now holds,
        passes the target by more (the tip: 2.51 against 1.49 um on average), and the law's
        compensation swings the voltage by up to 6.6 V a sample (4.4 V without).
    approach_ramp_s : float
        The approach reaches its speed smoothly over this time [s] (a step from rest to
        200 um/s would kick the position law by about 20 V at 0.1 ms).
    force_prediction : bool or None
        In contact, run the force law every control step on the force predicted between the
        sensor's conversions from the laser displacement, ``fe = fe_conv + K_env (y - y_conv)``
        (``K_env`` the law's nominal stiffness of flexure and contact in series), instead of at
        the sensor's rate on the held reading, whose steps the law would pass on to the voltage.
        A model-based element. ``None`` (default): on for TDE-PID, off for the book's PID
        baseline; ``True`` or ``False`` sets it for either law (the ablation of
        ``reproduce force-tracking``).
    idle_reference : str
        While the force law alone has the command (weight 1), the idle position law's reference
        (:data:`IDLE_REFERENCES`):

        * ``never-ahead`` (default): the approach, run on at the approach speed, but held back to
          the stage (the law's own estimate, one step on) wherever it would run ahead of it.  The
          idle law then never stores an intent to push deeper, which it would release at the tear
          as a lurch past the target; it may store the approach's lag behind the stage, which
          after the tear pulls the needle back.
        * ``approach``: the approach run on regardless (the default until stop 33).  Its offset
          from the stage then depends on the approach speed: at 200 um/s it lags the stage by
          some 7 um by the rupture, at 1000 um/s it leads it by over 100 um, and in ``hil`` the
          stored push carries the stage more than 10 um past the target (``past_target``: 8 of
          50 mixed embryos at 1000 um/s, 48 of 50 at 2000 um/s, seed 3).
        * ``stage``: the stage followed (bumpless transfer by tracking): the law takes back over
          with nothing stale in its error, sliding variable or fractional memory, but in ``hil``
          without the lag's pull-back the tip passes the target by 0.92 um on average against
          0.49 (50 mixed embryos of seed 7, 200 um/s).

        Measured (README): ``never-ahead`` moves the default speed's figures by at most 0.03 um
        (tip overshoot, ``hil``), and makes every embryo ``done`` in hybrid mode at 1000 and
        2000 um/s under both conditions.
    drop_gate : bool
        A fall counts as the tear only where the stage's retreat does not explain it as well
        (default, stop 33; its rule stop 35's): besides the fall below the running peak (or the
        desired force), the fall from the force's running peak must exceed, by the same threshold,
        ``K_gate`` (``drop_gate_stiffness_n_per_m``) times the stage's retreat from the furthest it
        reached since that peak.  Pulled back elastically by the law, an intact chorion's force falls
        by no more; at a tear the force falls while the stage lurches forward, and nothing of the
        fall is explained.  Off: the book's rule on the force alone.  Measured (README): the 3200
        seeded punctures are the same to the last bit with the gate and without, and so are 30 mixed
        embryos of every mode at 50 and 100 um/s; at a fast approach the baselines' own pull-backs,
        read as tears by the force alone, no longer are (50 mixed embryos of seed 3, ``force`` mode
        and hybrid with the PID law, 1000 and 2000 um/s, both conditions: every one done, against 0
        to 48 of 50 ungated and 0 to 50 with stop 33's rule).
    drop_gate_stiffness_n_per_m : float
        The gate's ``K_gate`` [N/m]: the stiffest path from the stage to an intact chorion, so that
        no elastic pull-back is read as a tear: the force sensor's flexure, in series with any
        chorion (default 1e4 N/m, :class:`~cellpuncture.plant.sensors.ForceSensorParams`; a rig with
        another flexure sets its own: ``[force] flexure_n_per_mm``).  Stop 33's rule compared
        ``g = fe - K_env y`` with its running peak since the contact through the laws' nominal 2000
        N/m of flexure and contact in series: a chorion stiffer than that, the loading's own drift of
        ``g``, or the needle's dynamics about the peak left a pull-back read as a tear.
    unload_held_force : bool
        After the rupture, the force law's held output unloads: it falls by the released load's
        worth by the law's own model, ``f_peak / (k d)`` (about 9 V at 92 mN), linearly over
        ``force_feed_fade_s``, the time over which the position law's model lets the same load go;
        off (default), it holds the voltage that made ``f_peak`` against a chorion that has torn,
        and while the weight hands back (5 ms) that voltage pulls the command back from the
        position law's braking.  Measured (README; mixed embryos, hybrid, 100 of seed 7 / 300 of
        seed 8): in ``hil`` the needle's tip passes the target by 0.32 / 0.42 um on average
        instead of 0.58 / 0.71 (position mode 0.61 / 0.67), at most 1.5 / 3.2 um instead of
        4.5 / 7.6, but the voltage moves by up to 9.5 / 9.7 V a sample instead of 6.9 / 7.3; in
        ``sim`` the tip and stage overshoots grow by 0.06 um or less and no longer fall below
        position mode's by a resolved amount.
    force_observer_gain : float
        Weight of a new conversion against the prediction when it arrives, in (0, 1]: 1
        re-anchors on every reading (its 0.05 mN of ADC noise steps the voltage at every
        conversion); 0.5 averages the noise over about two conversions, and a wrong ``K_env``
        leaves a bias of one conversion's prediction error (about 0.1 mN at the puncture's rate).
    way_out : str
        After the rupture: ``blend`` (the book's: the weight hands back to the position law,
        (8.1)) or ``lq`` (:mod:`cellpuncture.control.way_out`: from the detection to the end of the
        exit an observer of the released stage and needle and an LQ law on the voltage's changes
        have the command, towards a quintic to the target; README).
    way_out_plan : str
        The LQ way out's quintic: ``stage`` (from where the stage is, with the velocity the position
        law estimates, never passing the target: the blend's plan; since stop 34) or ``rest`` (from
        where the released stage would come to rest, ``x + f_peak / ke``, at most the target, at
        rest: the plan until stop 34).
    way_out_position_scale_m, way_out_rate_scale_v_per_s : float
        The LQ way out's cost: a position error of the first costs as much as a voltage change at
        the second rate [m, V/s] (250 V/s: 25 mV a 0.1 ms sample, 0.25 V a 1 ms one).
    way_out_slew_v_per_s : float or None
        The way out's slew limit [V/s] (7000 V/s: 0.7 V a 0.1 ms sample, 7 V a 1 ms one); ``None``: no
        limit. The LQ way out's command changes by at most this rate times the step a sample, a limit
        its law knows; any other way out's command (the blend's, position mode's, the hard switch's)
        is clamped to it from the rupture's detection until on target, the position law told the
        voltage applied, at a step of 1 ms or longer (since stop 38: at a 10 um target under ``hil`` the
        hard switch limited to 15 V a sample brakes the lurch nearer the target than position mode with
        under half its steps; README, *A slew-limited hard switch at 1 ms*). A retract after a trip is
        never limited.
    force_slew_v_per_s : float or None
        The force law's slew limit: its output changes by at most this rate times its step (the
        control step; PID on the held reading: the sensor's period) [V/s]; ``None``: no limit.
        Tracking the puncture's force ramp moves it by about 0.3 V a 1 ms sample; where it bites is
        the tear's sample, before the detection, when the force falls and the law pushes (1.55 V in
        one 1 ms sample on the campaign of README's *A way out that never steps*).
    """

    mode: str = "hybrid"
    force_law: str = "tde-pid-force"
    x_start_m: float = 10e-6
    approach_speed_m_per_s: float = 200e-6
    switch_force_n: float = 5e-3
    weight_gain: float = 4.0e4
    blend_rate_per_s: float = 50.0
    force_rate_n_per_s: float = 0.48
    drop_abs_n: float = 5e-3
    drop_frac: float = 0.15
    target_depth_m: float = 20e-6
    position_time_s: float = 0.05
    exit_time_s: float = 0.08
    retract_time_s: float = 0.05
    force_limit_n: float = 0.15
    travel_limit_m: float = 112e-6
    max_past_target_m: float = 10e-6
    max_puncture_s: float = 0.5
    max_contact_travel_m: float = 65e-6
    settle_tol_m: float = 0.2e-6
    settle_time_s: float = 0.01
    force_feed_fade_s: float = 2e-3
    approach_ramp_s: float = 5e-3
    force_prediction: bool | None = None
    force_observer_gain: float = 0.5
    needle_observer: bool = False
    handback_min_s: float = 0.0
    idle_reference: str = "never-ahead"
    drop_gate: bool = True
    drop_gate_stiffness_n_per_m: float = FLEXURE_STIFFNESS_N_PER_M
    unload_held_force: bool = False
    way_out: str = "blend"
    way_out_plan: str = "stage"
    way_out_position_scale_m: float = 1e-6
    way_out_rate_scale_v_per_s: float = 250.0
    way_out_slew_v_per_s: float | None = None
    force_slew_v_per_s: float | None = None

    def __post_init__(self) -> None:
        check_ranges(self, _SETTING_RANGES)
        if not self.switch_force_n < self.force_limit_n:
            raise ConfigError(f"switch_force_n = {self.switch_force_n!r} N is not below force_limit_n = "
                              f"{self.force_limit_n!r} N (valid: switch < limit: the force law must take over "
                              f"before the trip)")
        if not self.x_start_m < self.travel_limit_m:
            raise ConfigError(f"x_start_m = {self.x_start_m!r} m is not below travel_limit_m = "
                              f"{self.travel_limit_m!r} m (valid: start < limit)")
        if self.mode not in MODES:
            raise ConfigError(f"mode {self.mode!r} is not one of {', '.join(MODES)}")
        if self.force_law not in FORCE_LAWS:
            raise ConfigError(f"force_law {self.force_law!r} is not one of {', '.join(FORCE_LAWS)}")
        if not 0.0 < self.force_observer_gain <= 1.0:
            raise ConfigError(f"force_observer_gain = {self.force_observer_gain!r} is outside (0, 1]")
        if self.idle_reference not in IDLE_REFERENCES:
            raise ConfigError(f"idle_reference {self.idle_reference!r} is not one of {', '.join(IDLE_REFERENCES)}")
        if self.way_out not in WAY_OUTS:
            raise ConfigError(f"way_out {self.way_out!r} is not one of {', '.join(WAY_OUTS)}")
        if self.way_out_plan not in WAY_OUT_PLANS:
            raise ConfigError(f"way_out_plan {self.way_out_plan!r} is not one of {', '.join(WAY_OUT_PLANS)}")
        if self.way_out_plan != "stage" and self.way_out != "lq":
            raise ConfigError(f"way_out_plan {self.way_out_plan!r} is the LQ way out's, not way_out "
                              f"{self.way_out!r}'s (valid: with way_out 'lq')")
        if not (0.0 < self.way_out_position_scale_m < float("inf")
                and 0.0 < self.way_out_rate_scale_v_per_s < float("inf")):
            raise ConfigError(f"way_out scales = {self.way_out_position_scale_m!r} m, "
                              f"{self.way_out_rate_scale_v_per_s!r} V/s are out of range (valid: 0 < scale < inf)")
        if self.way_out_slew_v_per_s is not None:
            if not 0.0 < self.way_out_slew_v_per_s < float("inf"):
                raise ConfigError(f"way_out_slew_v_per_s = {self.way_out_slew_v_per_s!r} V/s is out of range "
                                  "(valid: 0 < slew < inf, or None for no limit)")
        if self.force_slew_v_per_s is not None and not 0.0 < self.force_slew_v_per_s < float("inf"):
            raise ConfigError(f"force_slew_v_per_s = {self.force_slew_v_per_s!r} V/s is out of range "
                              "(valid: 0 < slew < inf, or None for no limit)")
        if not 0.0 <= self.handback_min_s <= self.position_time_s:
            raise ConfigError(f"handback_min_s = {self.handback_min_s!r} is outside [0, position_time_s = "
                              f"{self.position_time_s!r}] s")

    def predicts_force(self) -> bool:
        """Whether the force law runs on the predicted force (default: TDE-PID yes, PID no)."""
        if self.force_prediction is None:
            return self.force_law == "tde-pid-force"
        return bool(self.force_prediction)

    def params(self, calibration, force_period_s: float, needle: np.ndarray | None = None,
               way_out: np.ndarray | None = None, range_n: float = 0.2) -> np.ndarray:
        """The parameter vector of :func:`puncture_task` (``force_period_s``: the force sensor's
        period; ``needle``: the needle observer's parameters, ``None`` where it is not used;
        ``way_out``: the LQ way out's, :func:`~cellpuncture.control.way_out.lq_way_out_params`,
        used with ``way_out="lq"``; ``range_n``: the force sensor's rated range [N], beyond which a
        reading is a sensor fault)."""
        p = np.zeros(N_PARAMS)
        if self.way_out == "lq":
            if way_out is None:
                raise ConfigError("way_out 'lq' needs its parameters (control.way_out.lq_way_out_params)")
            p[P_WAYOUT] = WAY_OUT_PLANS[self.way_out_plan]
            p[P_LQ:P_LQ + N_LQ] = way_out
        if needle is not None and self.needle_observer:
            p[P_NOBS] = 1.0
            p[P_NEEDLE:P_NEEDLE + N_NEEDLE] = needle
        p[P_FPERIOD] = force_period_s
        p[P_MODE] = MODES[self.mode]
        p[P_X0], p[P_VAPP], p[P_FP2F], p[P_KF] = (self.x_start_m, self.approach_speed_m_per_s,
                                                  self.switch_force_n, self.weight_gain)
        p[P_BLEND], p[P_FDRATE], p[P_DROPABS], p[P_DROPFRAC] = (self.blend_rate_per_s, self.force_rate_n_per_s,
                                                                self.drop_abs_n, self.drop_frac)
        p[P_DEPTH], p[P_TPOS], p[P_TEXIT] = self.target_depth_m, self.position_time_s, self.exit_time_s
        p[P_FLIM], p[P_XMAX], p[P_RANGE] = self.force_limit_n, self.travel_limit_m, range_n
        p[P_XPAST] = self.max_past_target_m
        p[P_GATE] = self.drop_gate_stiffness_n_per_m if self.drop_gate else 0.0
        p[P_CALOFF], p[P_CALSCALE] = calibration.offset_counts, calibration.newtons_per_count
        p[P_TPMAX], p[P_XCMAX], p[P_TOL], p[P_TSETTLE], p[P_TRET] = (self.max_puncture_s, self.max_contact_travel_m,
                                                                      self.settle_tol_m, self.settle_time_s,
                                                                      self.retract_time_s)
        p[P_LAW] = FORCE_LAWS[self.force_law]
        p[P_FADE] = self.force_feed_fade_s
        p[P_TRAMP] = self.approach_ramp_s
        p[P_HBMIN] = self.handback_min_s
        p[P_TRACK] = IDLE_REFERENCES[self.idle_reference]
        p[P_UNLOAD] = 1.0 if self.unload_held_force else 0.0
        p[P_PREDICT] = self.force_observer_gain if self.predicts_force() else 0.0
        p[P_FSLEW] = 0.0 if self.force_slew_v_per_s is None else self.force_slew_v_per_s
        p[P_OSLEW] = 0.0 if self.way_out_slew_v_per_s is None or self.way_out == "lq" else self.way_out_slew_v_per_s
        p[P_TABLE:P_WAYOUT] = TRANSITIONS.ravel()
        return p

    def to_dict(self) -> dict:
        """Plain dictionary (SI)."""
        return asdict(self)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def drop_threshold(peak, drop_abs, drop_frac):  # pragma: no cover - compiled
    """How far below its running peak [N] the reading must fall to say the chorion tore: the larger
    of ``drop_abs`` and ``drop_frac * peak`` (also the offline detector's,
    :mod:`~cellpuncture.puncture.detection`)."""
    d = drop_frac * peak
    return d if d > drop_abs else drop_abs


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def drop_reference(peak, rho, fd):  # pragma: no cover - compiled
    """What a fall is measured from to say the chorion tore [N]: the running peak, or, while the force
    law has weight (``rho > 0``) and its desired force ``fd`` [N] lies below the peak, ``fd``.

    Where the approach has carried the force above the force law's ramp (a fast approach: the
    chorion's force rises faster than 0.48 N/s), the law pulls the force back down to its ramp as it
    takes over; measured from the peak, that fall reads as a tear.  While the law tracks its ramp
    the peak and ``fd`` agree, and a tear's fall is the same from either (also the offline
    detector's, :mod:`~cellpuncture.puncture.detection`)."""
    if rho > 0.0 and fd < peak:
        return fd
    return peak


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def retreat_leaves_fall(peak, fe, y_far, y, k_gate, thr):  # pragma: no cover - compiled
    """The drop gate (:attr:`PunctureSettings.drop_gate`): whether the fall from the force's running
    peak ``peak`` to ``fe`` [N] exceeds, by ``thr`` [N], what the stage's retreat from the furthest it
    reached since that peak, ``y_far - y`` [m], explains through ``k_gate`` [N/m]; always where
    ``k_gate`` is 0 (the gate off).  A NaN position explains nothing and opens nothing (also the
    offline detector's, :mod:`~cellpuncture.puncture.detection`)."""
    return k_gate <= 0.0 or peak - fe > k_gate * (y_far - y) + thr


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _quintic(x0, v0, x1, T, tau):
    """Position, velocity, acceleration of the quintic from (x0, v0, 0) to (x1, 0, 0) at ``tau`` in [0, T]."""
    if tau >= T:
        return x1, 0.0, 0.0
    if tau < 0.0:
        tau = 0.0
    dx = x1 - x0
    a3 = (10.0 * dx - 6.0 * v0 * T) / T ** 3
    a4 = (-15.0 * dx + 8.0 * v0 * T) / T ** 4
    a5 = (6.0 * dx - 3.0 * v0 * T) / T ** 5
    x = x0 + v0 * tau + a3 * tau ** 3 + a4 * tau ** 4 + a5 * tau ** 5
    v = v0 + 3.0 * a3 * tau ** 2 + 4.0 * a4 * tau ** 3 + 5.0 * a5 * tau ** 4
    a = 6.0 * a3 * tau + 12.0 * a4 * tau ** 2 + 20.0 * a5 * tau ** 3
    return x, v, a


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _approach(x0, v, ta, tau):
    """Position, velocity, acceleration of the approach ``tau`` after its start: from rest at
    ``x0`` to the speed ``v`` with a smoothstep over ``ta``, then constant speed."""
    if tau <= 0.0:
        return x0, 0.0, 0.0
    if tau >= ta:
        return x0 + v * (tau - 0.5 * ta), v, 0.0
    r = tau / ta
    return x0 + v * ta * (r ** 3 - 0.5 * r ** 4), v * r * r * (3.0 - 2.0 * r), 6.0 * v / ta * r * (1.0 - r)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def monotone_start_velocity(v0, x0, x1, T):
    """``v0`` limited to ``[0, 2.5 (x1 - x0) / T]`` (for ``x1 > x0``): within it the quintic of
    :func:`_quintic` moves monotonically and never passes ``x1``; beyond it, it would."""
    if x1 <= x0:
        return 0.0
    vmax = 2.5 * (x1 - x0) / T
    if v0 > vmax:
        return vmax
    if v0 < 0.0:
        return 0.0
    return v0


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _plan(ss, x0, v0, x1, T, t):
    ss[S_MX0] = x0
    ss[S_MV0] = v0
    ss[S_MX1] = x1
    ss[S_MT] = T
    ss[S_MT0] = t


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def weight_step(mode, stage, rho, fe, kf, fp2f, blend, hbmin, rhorate, dt):
    """The weight factor one step on, projected onto [0, 1].

    Parameters
    ----------
    mode : float
        :data:`MODES` code: 0 ``hybrid`` ((8.4)), 1 ``position``, 2 ``force`` (fixed-rate
        blend), 3 ``hard-switch``.
    stage : int
        The supervisor's stage (:class:`~cellpuncture.puncture.stages.Stage`): 1 in contact,
        2 after the rupture, 5 and above retracting.
    rho : float
        The weight so far (1: force control).
    fe : float
        The force reading [N].
    kf, fp2f : float
        (8.4)'s growth coefficient [1/(N s)] and threshold [N].
    blend : float
        The fixed-rate blend's rate [1/s].
    hbmin : float
        If above 0, after the rupture the weight falls no faster than over this time [s].
    rhorate : float
        Rate of the fade out of force control while retracting [1/s].
    dt : float
        Step [s].
    """
    if stage >= 5:
        rho -= rhorate * dt
    elif mode == 0.0:
        if stage == 1:
            rho += kf * (fe - fp2f) * dt
        elif stage == 2:  # after the rupture only back towards position control (no re-engaging
            # on the sensor's ringing), at most at the rate kf fp2f of a contact force of zero
            # (the needle cannot pull on the embryo, and a negative reading is the flexure
            # ringing), and no faster than over handback_min_s where it is set: each sample the
            # weight carries d(rho) (u_f - u_p) into the command, tens of volts of gap at the lurch
            f_c = fe if fe > 0.0 else 0.0
            d_rho = kf * (f_c - fp2f) * dt
            if hbmin > 0.0 and d_rho < -dt / hbmin:
                d_rho = -dt / hbmin
            if d_rho < 0.0:
                rho += d_rho
        else:
            rho = 0.0
    elif mode == 2.0:
        rho += (blend if (stage == 1) else -blend) * dt
    elif mode == 3.0:
        rho = 1.0 if stage == 1 else 0.0
    else:
        rho = 0.0
    if rho < 0.0:
        rho = 0.0
    elif rho > 1.0:
        rho = 1.0
    return rho


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _go(sp, ss, ev, t, to, reason):
    """Transition to stage ``to`` if the table allows it (recorded either way); return the new stage."""
    a = int(ss[S_STAGE])
    n = int(ev[1])
    if sp[P_TABLE + a * 7 + to] != 1.0:
        to = 5  # RETRACT
        reason = 10  # ILLEGAL
    if n < (ev.size - 2) // 4:
        ev[2 + 4 * n] = t
        ev[3 + 4 * n] = a
        ev[4 + 4 * n] = to
        ev[5 + 4 * n] = reason
        ev[1] = n + 1
    ss[S_STAGE] = to
    ss[S_TSTAGE] = t
    return to


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _force_step(sp, ss, fp, fs, ym, fe, tr, fd, fd_dot, dt, fsig, engaged):
    """One step of the force law on the voltage applied since its last step; its output to ``ss``,
    changed by at most the slew limit times ``dt`` where there is one."""
    force_engage(fs, ss[S_ULAST], fe, engaged)
    fs[S_U] = ss[S_ULAST]
    if sp[P_LAW] == 0.0:
        u = tde_pid_force_kernel(fp, fs, ym, fe, tr, fd, fd_dot, dt, fsig)
    else:
        u = pid_force_kernel(fp, fs, ym, fe, tr, fd, fd_dot, dt, fsig)
    if sp[P_FSLEW] > 0.0:
        lim = sp[P_FSLEW] * dt
        u = clamp(u, ss[S_UF] - lim, ss[S_UF] + lim)
    ss[S_UF] = u


@nb.njit(cache=True, nogil=True, error_model="numpy")
def puncture_task(sp, ss, pp, ps, fp, fs, ym, counts, fresh, late, tr, t, dt, sig, psig, fsig, ev, fdp):
    """One supervisor step; returns the voltage command. ``ev[0]`` becomes 1 when the task has ended.

    ``fdp``: a desired-force profile [N] per step from the contact on (force-tracking
    studies), or a single value (ignored) for the puncture's own ramp.
    ``fresh`` is 1 when the force sensor delivered a new conversion this step.
    With ``force_prediction`` (TDE-PID's default) the force law runs every step
    in contact on the force predicted from the displacement since the last
    conversion, each new conversion weighted ``force_observer_gain`` against
    the prediction; without it (the PID baseline) the law runs at the sensor's
    rate on the held reading (its TDE delay one conversion) and holds its output
    in between.
    """
    stage = int(ss[S_STAGE])
    mode = sp[P_MODE]
    fe = (counts - sp[P_CALOFF]) * sp[P_CALSCALE]
    working = stage <= 3
    # --- safety trips -------------------------------------------------------------------
    if working:
        reason = -1
        if late != 0.0:
            reason = 7
        elif not np.isfinite(fe) or abs(fe) > sp[P_RANGE]:
            reason = 6
        elif fe > sp[P_FLIM]:
            reason = 4
        elif ym > sp[P_XMAX] or not np.isfinite(ym):
            reason = 5
        elif stage == 0 and _approach(sp[P_X0], sp[P_VAPP], sp[P_TRAMP], t - ss[S_TSTAGE])[0] > sp[P_XCMAX]:
            reason = 9
        elif stage == 1 and t - ss[S_TCONTACT] > sp[P_TPMAX]:
            reason = 8
        elif stage == 2 and t - ss[S_TSTAGE] > sp[P_TPOS] + 0.2:
            reason = 11
        elif stage >= 2 and ym > ss[S_XTARGET] + sp[P_XPAST]:
            reason = 13
        if reason >= 0:
            stage = _go(sp, ss, ev, t, 5, reason)
            ss[S_SETTLE] = 0.0
            y0 = ym if np.isfinite(ym) else ss[S_MX1]
            _plan(ss, y0, 0.0, sp[P_X0], sp[P_TRET], t)
            ss[S_RHORATE] = ss[S_RHO] / 5e-3  # force control off within 5 ms: no voltage step
    if not np.isfinite(fe):
        fe = ss[S_FMEAS]
    ss[S_FMEAS] = fe
    # the last two conversions and the steps between them (to start the needle observer)
    if sp[P_NOBS] != 0.0:
        if fresh != 0.0:
            ss[S_FPREV] = ss[S_FLAST]
            ss[S_FLAST] = fe
            ss[S_NCONV] = ss[S_NSTEP]
            ss[S_NSTEP] = 0.0
        ss[S_NSTEP] += 1.0
    # --- stage logic ----------------------------------------------------------------------
    if stage == 0 and fe > sp[P_FP2F]:
        ss[S_MX1] = _approach(sp[P_X0], sp[P_VAPP], sp[P_TRAMP], t - ss[S_TSTAGE])[0]  # where the reference is
        stage = _go(sp, ss, ev, t, 1, 0)
        ss[S_FCONTACT] = fe
        ss[S_TCONTACT] = t
        ss[S_FPEAK] = fe
        ss[S_YFAR] = ym
    elif stage == 1:
        if fe > ss[S_FPEAK]:
            ss[S_FPEAK] = fe
            ss[S_YFAR] = ym
        elif ym > ss[S_YFAR]:
            ss[S_YFAR] = ym
        ref = drop_reference(ss[S_FPEAK], ss[S_RHO], ss[S_FD])  # the last step's weight and desired force
        thr = drop_threshold(ref, sp[P_DROPABS], sp[P_DROPFRAC])
        # the tear: a fall below the reference that the stage's retreat does not explain as well (pulled
        # back elastically, an intact chorion's force falls from its peak by at most K_gate times the
        # stage's retreat from the furthest it reached since)
        if fe < ref - thr and retreat_leaves_fall(ss[S_FPEAK], fe, ss[S_YFAR], ym, sp[P_GATE], thr):
            stage = _go(sp, ss, ev, t, 2, 1)
            ss[S_TDETECT] = t
            ss[S_FDET] = fe
            # the needle observer starts from the last two readings
            if sp[P_NOBS] != 0.0:
                needle_observer_start(sp[P_NEEDLE:P_NEEDLE + N_NEEDLE], ss[S_NQ:S_NQ + 2], ss[S_FPREV], fe,
                                      int(ss[S_NCONV]))
            ss[S_XRUP] = ym
            ss[S_XTARGET] = ym + sp[P_DEPTH]
            if sp[P_WAYOUT] != 0.0:
                # the LQ way out: its observer starts from the readings, the blend is over (the
                # weight falls no further than 0)
                lq_way_out_start(sp[P_LQ:P_LQ + N_LQ], ss[S_LQ:S_LQ + N_LQS], ym, psig[5], fe, ss[S_FPEAK],
                                 ss[S_ULAST])
                ss[S_RHO] = 0.0
            if sp[P_WAYOUT] == 1.0:
                # the LQ way out's plan until stop 34: from where the released stage comes to rest
                # (the load's worth on the mechanism further on, at most the target)
                x0 = ym + ss[S_FPEAK] / sp[P_LQ + L_KE]
                if x0 > ss[S_XTARGET]:
                    x0 = ss[S_XTARGET]
                v0 = 0.0
            else:
                # from where the stage is, with the velocity the position law estimates (the stage
                # lurches forward as the load vanishes): a plan from rest would have the law brake
                # the lurch, then push on to the target, and the voltage would step
                # (limited so that the plan never passes the target, whatever the estimate); the LQ
                # way out's too (an LQ law on a plan the stage is far from closes the gap, and at
                # 1 ms pushes the lurch past a shallow target)
                x0 = ym
                v0 = monotone_start_velocity(psig[5], ym, ss[S_XTARGET], sp[P_TPOS])
            _plan(ss, x0, v0, ss[S_XTARGET], sp[P_TPOS], t)
    elif stage == 2:
        if t - ss[S_MT0] >= ss[S_MT] and abs(ym - ss[S_XTARGET]) < sp[P_TOL]:
            ss[S_SETTLE] += dt
            ss[S_FSETTLE] += fe * dt
        else:
            ss[S_SETTLE] = 0.0
            ss[S_FSETTLE] = 0.0
        if ss[S_SETTLE] >= sp[P_TSETTLE] and ss[S_FSETTLE] > sp[P_FP2F] * ss[S_SETTLE]:
            # settled on target, the needle still bears more than the contact's force on average
            # (a torn chorion leaves the yolk's micronewtons and the flexure's ring about zero):
            # the chorion did not tear, the detection was false; back out of the intact embryo
            stage = _go(sp, ss, ev, t, 5, 14)
            ss[S_SETTLE] = 0.0
            _plan(ss, ym, 0.0, sp[P_X0], sp[P_TRET], t)
            ss[S_RHORATE] = ss[S_RHO] / 5e-3
        elif ss[S_SETTLE] >= sp[P_TSETTLE]:
            stage = _go(sp, ss, ev, t, 3, 2)
            _plan(ss, ym, 0.0, sp[P_X0], sp[P_TEXIT], t)
    elif stage == 3 and t - ss[S_MT0] >= ss[S_MT] + sp[P_TSETTLE]:
        # done once the move out has had its settling time, home within 1 um (or, failing that,
        # 0.3 s later, recorded as not home)
        if abs(ym - sp[P_X0]) < 1e-6:
            stage = _go(sp, ss, ev, t, 4, 3)
            ev[0] = 1.0
        elif t - ss[S_MT0] >= ss[S_MT] + sp[P_TSETTLE] + 0.3:
            stage = _go(sp, ss, ev, t, 4, 12)
            ev[0] = 1.0
    elif stage == 5 and t - ss[S_MT0] >= ss[S_MT]:
        # home when within 1 um for the settling time (or, failing that, 0.3 s after the move,
        # recorded as not home)
        if abs(ym - sp[P_X0]) < 1e-6:
            ss[S_SETTLE] += dt
        else:
            ss[S_SETTLE] = 0.0
        if ss[S_SETTLE] >= sp[P_TSETTLE]:
            stage = _go(sp, ss, ev, t, 6, 3)
            ev[0] = 1.0
        elif t - ss[S_MT0] >= ss[S_MT] + 0.3:
            stage = _go(sp, ss, ev, t, 6, 12)
            ev[0] = 1.0
    # --- references -------------------------------------------------------------------------
    if stage == 0:
        xd, vd, ad = _approach(sp[P_X0], sp[P_VAPP], sp[P_TRAMP], t - ss[S_TSTAGE])
    elif stage == 1 and ss[S_RHO] >= 1.0 and (sp[P_TRACK] == 1.0 or (
            sp[P_TRACK] == 2.0 and ss[S_MX1] + sp[P_VAPP] * dt > psig[4] + psig[5] * dt)):
        # the force law alone has the command: the idle position law's reference follows the
        # stage (its own estimate, one step on), always (``stage``: bumpless transfer by
        # tracking, nothing stale in its error, sliding variable or fractional memory) or
        # wherever the approach would run ahead of the stage (``never-ahead``: the idle law stores
        # no push deeper, which it would release at the tear; it may keep the approach's lag)
        xd = psig[4] + psig[5] * dt
        vd = psig[5] + psig[6] * dt
        ad = psig[6]
        ss[S_MX1] = xd
    elif stage == 1:
        # the position law keeps the approach going while the weight hands over to force
        # control (position-only: it pushes on until the rupture)
        xd = ss[S_MX1] + sp[P_VAPP] * dt
        vd = sp[P_VAPP]
        ad = 0.0
        ss[S_MX1] = xd
    else:
        xd, vd, ad = _quintic(ss[S_MX0], ss[S_MV0], ss[S_MX1], ss[S_MT], t - ss[S_MT0])
    fd = 0.0
    fd_dot = 0.0
    if stage == 1:
        if fdp.size > 1:
            i = int((t - ss[S_TCONTACT]) / dt + 0.5)
            if i > fdp.size - 2:
                i = fdp.size - 2
            fd = fdp[i]
            fd_dot = (fdp[i + 1] - fdp[i]) / dt
        else:
            fd = ss[S_FCONTACT] + sp[P_FDRATE] * (t - ss[S_TCONTACT])
            fd_dot = sp[P_FDRATE]
    ss[S_FD] = fd
    # --- weight factor ----------------------------------------------------------------------
    rho = weight_step(mode, stage, ss[S_RHO], fe, sp[P_KF], sp[P_FP2F], sp[P_BLEND], sp[P_HBMIN],
                      ss[S_RHORATE], dt)
    ss[S_RHO] = rho
    # --- the two laws, then the mix ---------------------------------------------------------
    if stage == 2 or stage == 3 or (stage == 5 and ss[S_TDETECT] > 0.0):
        # (and on a retract after a detected rupture: feeding the model the reading again at once
        # would step the voltage by its worth, 12 V towards the embryo on an intact chorion's
        # 58 mN, enough to tear it on the way out)
        # after the rupture the force on the stage is the flexure's ringing (the yolk's drag is
        # micronewtons), which the sensor's 1280 conversions a second cannot follow: the position
        # law's model hands its share over to the TDE, or to the needle observer, fading the last
        # reading out (over 2 ms, about three conversions: at once, the model's force would step,
        # and the voltage with it)
        w = 1.0 - (t - ss[S_TDETECT]) / sp[P_FADE]
        if w < 0.0:
            w = 0.0
        f_ring = 0.0
        if sp[P_NOBS] != 0.0:
            # the needle's ring, predicted between conversions (none at the detection's own step,
            # whose reading started the observer); the stage's acceleration is the law's estimate
            f_ring = needle_observer_step(sp[P_NEEDLE:P_NEEDLE + N_NEEDLE], ss[S_NQ:S_NQ + 2], psig[6], fe,
                                          fresh if t > ss[S_TDETECT] else 0.0)
        ps[S_FEXT] = ss[S_FDET] * w + (1.0 - w) * f_ring
    else:
        ps[S_FEXT] = fe
    u_p = fontsm_kernel(pp, ps, ym, tr, xd, vd, ad, dt, psig)
    engaged = stage == 1 and mode != 1.0
    # from the rupture on the force law holds its last output: chasing a desired force of zero
    # after the tear would step the voltage while the weight still gives it the command
    if stage <= 1 and sp[P_PREDICT] != 0.0:
        # every control step, in contact on the force predicted from the displacement since the
        # last conversion (before contact the anchor just follows the readings)
        fe_f, ss[S_FANCH], ss[S_YANCH] = force_between_conversions(
            ss[S_FANCH], ss[S_YANCH], fe, ym, fresh, fp[P_KENV], sp[P_PREDICT] if engaged else 1.0)
        _force_step(sp, ss, fp, fs, ym, fe_f if engaged else fe, tr, fd, fd_dot, dt, fsig, engaged)
    elif stage <= 1 and (fresh != 0.0 or (engaged and fs[S_OWN + 3] != 1.0)):
        _force_step(sp, ss, fp, fs, ym, fe, tr, fd, fd_dot, sp[P_FPERIOD], fsig, engaged)
    u_f = ss[S_UF]
    if sp[P_UNLOAD] != 0.0 and ss[S_TDETECT] > 0.0:
        # after a rupture the held output unloads over the fade, within the law's range, by the
        # released load's worth by the force law's model (the running peak, fixed from the rupture)
        gone = (t - ss[S_TDETECT]) / sp[P_FADE]
        u_f = clamp(u_f - (gone if gone < 1.0 else 1.0) * ss[S_FPEAK] / (fp[2] * fp[3]), fp[7], fp[8])
    u = (1.0 - rho) * u_p + rho * u_f
    if 2 <= stage <= 4 and sp[P_WAYOUT] != 0.0:
        # the LQ way out has the command to the target and on the exit (the position law runs
        # beside it on the applied voltage, and takes over a retract after a trip)
        u = lq_way_out_step(sp[P_LQ:P_LQ + N_LQ], ss[S_LQ:S_LQ + N_LQS], ym, xd, vd, pp[7], pp[8])
    elif stage == 2 and sp[P_OSLEW] > 0.0:
        # any other way out slew-limited from the detection until on target (the laws told the
        # voltage applied; a retract after a trip is stage 5, never limited)
        lim = sp[P_OSLEW] * dt
        u = clamp(u, ss[S_ULAST] - lim, ss[S_ULAST] + lim)
    ps[S_U] = u
    ss[S_ULAST] = u
    sig[0] = stage
    sig[1] = rho
    sig[2] = fe
    sig[3] = fd
    sig[4] = xd
    sig[5] = u_p
    sig[6] = u_f
    return u
