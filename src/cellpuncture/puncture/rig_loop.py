"""One puncture in the real-time loop against a rig: the compiled supervisor on the rig's laser and force readings.

The supervisor, the two laws and their settings are those of the simulator
(:func:`~cellpuncture.puncture.campaign.prepare_puncture` builds them for the
conditions whose step is the loop's period); only the readings come from a rig
(:mod:`~cellpuncture.hardware.backends`: the in-process ``PunctureSimRig``, the
real-time emulator with an embryo, or a DAQ with a force bridge).  Each period:
wait for its start, read the laser and the force (newtons, with the time of the
sensor's conversion, so the supervisor knows a new one), step
:func:`~cellpuncture.puncture.supervisor.puncture_task`, clamp to the actuator's
range, write.  A rig off the settings' start by more than the settling tolerance is first brought to
the start under the position law (:func:`lead_in`): from below (a piezo at rest at 0 V, or where the way
down's hysteresis left it) because home below the start would need less than 0 V on the way back; from
above (a DAQ whose output was left mid-stroke) because the approach would start nearer the embryo with
less of the stroke left. A rig beyond the travel limit is refused before anything moves; one whose
lead-in does not settle starts its approach where it is (and comes home there), if an approach may
start there.

Faults end the same two ways as in the simulator, or the loop runner's way:

* a NaN or out-of-range force, force above its limit, travel beyond its limit, no
  contact, no rupture, not on target: the supervisor's own trip, its safe retract
  under position control, recorded with its reason;
* ``max_consecutive_overruns`` late periods in a row: the supervisor is told its loop
  overran (its ``watchdog`` trip, the same safe retract);
* a NaN laser reading, a sensor timeout, the device gone, Ctrl-C, or a task that has
  not ended by ``max_s``: the loop's safe stop, the output ramped to 0 V over
  ``ramp_s`` (without the laser there is nothing to retract under control); a stage
  beyond the travel limit: the same stop before anything is written.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..control.stage import quintic
from ..core.errors import ConfigError
from ..hardware.interfaces import PunctureRig
from ..hardware.loop import LOOP_FAULTS, LoopSettings, collector_paused, fault_reason, ramp_down, sensor_timeout
from ..hardware.timing import wait_until
from .campaign import MAX_TASK_S, PunctureSetup, _scaled
from .measure import event_time, outcome_of
from .rig_estimate import rig_harm
from .stages import decode_events
from .supervisor import (N_EVENTS, P_CALOFF, P_CALSCALE, P_FP2F, P_TEXIT, P_TOL, P_TSETTLE, P_X0, P_XCMAX, P_XMAX,
                         S_UF, S_ULAST, puncture_task)

LEAD_IN_MAX_S = 0.3
"""The lead-in's settling may take this long after its move [s] (then the approach starts where it is)."""

LOG = ("t", "y", "f", "u", "stage", "rho", "xd", "fd", "lateness", "compute", "step", "t_reading")
LOG_UNITS = ("s", "m", "N", "V", "1", "1", "m", "N", "s", "s", "s", "s")
"""The log's columns: ``t_reading`` is the laser reading's timestamp on the rig's clock (the
emulator's own time for ``hil``), ``compute`` is the period's work from its start (the reads included: the
emulator's client waits up to 0.45 of a period for a reading just due), ``step`` the supervisor's
step and the write alone, ``stage`` the supervisor's (:class:`~cellpuncture.puncture.stages.Stage`; -1: the
lead-in)."""


@dataclass
class RigPuncture:
    """What one puncture on a rig did: the log (SI), the recorded transitions, how it ended.

    ``start_m`` is where the approach started (the settings' start, or where the rig was);
    ``lead_in_s`` how long bringing it to the start took first (0: it was there), and
    ``lead_log`` its periods (:data:`LOG`'s columns; ``t`` from ``-lead_in_s`` to the approach's start at
    0, a tare between them not counted; ``stage`` -1; ``xd`` its reference; ``rho`` and ``fd`` NaN) and
    ``lead_in_overruns`` its late periods (``overruns`` counts the puncture's);
    ``force_offset_n`` the force sensor's offset at rest that its tare removed (0 without one: the
    log's force is the reading less it, the force the supervisor saw); ``flexure_n_per_m`` the sensor's
    flexure stiffness and ``laser_delay_samples`` the laser's delay, from which the summary estimates
    the chorion's deformation and the tip past the target (:mod:`~cellpuncture.puncture.rig_estimate`;
    NaN stiffness: not estimated).
    ``outcome`` is ``done`` (on target and home), ``not_home`` (on target, but the way back ended
    more than 1 um from the start), the reason of the supervisor's trip
    (``force_limit``, ``sensor_fault``, ``watchdog``, ...), or ``safe_stop`` when the loop
    itself stopped (``stop_reason`` says why).  Whether the chorion truly tore only a
    simulator knows; a rig reports what the supervisor saw.
    """

    log: np.ndarray
    events: list
    outcome: str
    safe_stop: bool
    stop_reason: str
    overruns: int
    rate_hz: float
    target_depth_m: float
    start_m: float = float("nan")
    ramp_u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force_offset_n: float = 0.0
    lead_in_s: float = 0.0
    lead_log: np.ndarray = field(default_factory=lambda: np.zeros((0, len(LOG))))
    lead_in_overruns: int = 0
    flexure_n_per_m: float = float("nan")
    laser_delay_samples: int = 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.log[:, LOG.index(name)]

    @property
    def record_log(self) -> np.ndarray:
        """The lead-in's rows (``t`` < 0, ``stage`` -1), then the puncture's: what the record holds."""
        return np.vstack([self.lead_log, self.log])

    def summary(self) -> dict:
        """The ``--json`` object of ``cellpuncture rig puncture`` (um, mN, ms, us)."""
        t, y, f, u = self["t"], self["y"], self["f"], self["u"]
        t_rup = event_time(self.events, "rupture")
        out = {"outcome": self.outcome, "safe_stop": self.safe_stop, "stop_reason": self.stop_reason,
               "periods": int(t.size), "rate_hz": self.rate_hz, "overruns": self.overruns,
               "contact_s": event_time(self.events, "contact"), "rupture_detected_s": t_rup,
               "rupture_reading_rig_clock_s": None,
               "peak_force_mN": float(np.nanmax(f)) * 1e3 if np.isfinite(f).any() else None,
               "max_voltage_step_v": float(np.max(np.abs(np.diff(u)))) if u.size > 1 else 0.0,
               "target_error_um": None, "stage_past_target_um": None,
               "force_offset_mN": self.force_offset_n * 1e3, "lead_in_ms": self.lead_in_s * 1e3,
               "lead_in_overruns": self.lead_in_overruns}
        if t_rup is not None:
            out["rupture_reading_rig_clock_s"] = float(self["t_reading"][np.searchsorted(t, t_rup - 1e-12)])
        on = event_time(self.events, "on_target")
        if t_rup is not None and on is not None:
            k_rup, k_on = np.searchsorted(t, [t_rup - 1e-12, on - 1e-12])
            target = y[k_rup] + self.target_depth_m
            out["target_error_um"] = float(y[k_on] - target) * 1e6
            out["stage_past_target_um"] = float(max(0.0, np.max(y[k_rup:k_on + 1]) - target)) * 1e6
        out["home_error_um"] = float(y[-1] - self.start_m) * 1e6 if y.size else None
        out.update(self.harm())
        lat = self["lateness"] * 1e6
        out["lateness_p99_us"] = float(np.percentile(lat, 99)) if lat.size else 0.0
        out["compute_p99_us"] = float(np.percentile(self["compute"] * 1e6, 99)) if lat.size else 0.0
        out["step_p99_us"] = float(np.percentile(self["step"] * 1e6, 99)) if lat.size else 0.0
        # a laser reading stamped as the one before: the rig delivered nothing new that period (an
        # emulator that stalled: the law stepped on a stale reading, the HIL run is not real time there)
        same = np.diff(self["t_reading"]) == 0.0
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], same.astype(np.int8), [0]]))))[::2]
        out["stale_readings"] = int(same.sum())
        out["stale_readings_in_a_row"] = int(runs.max()) if runs.size else 0
        out["transitions"] = len(self.events)
        return out

    def harm(self) -> dict:
        """The chorion's deformation at the tear and the tip past the target, estimated from the laser and
        the force (:func:`~cellpuncture.puncture.rig_estimate.rig_harm`; um, mN; ``None`` where they cannot
        be), the force's noise over the approach, and the flexure and laser delay they took."""
        est = {"deformation_m": None, "tip_overshoot_m": None, "force_noise_n": None}
        if np.isfinite(self.flexure_n_per_m) and self.log.shape[0]:
            est = rig_harm(self["t"], self["y"], self["f"], self.events, flexure_n_per_m=self.flexure_n_per_m,
                           laser_delay_samples=self.laser_delay_samples, target_depth_m=self.target_depth_m)
        return {"deformation_um": _scaled(est["deformation_m"], 1e6),
                "tip_overshoot_um": _scaled(est["tip_overshoot_m"], 1e6),
                "force_noise_mN": _scaled(est["force_noise_n"], 1e3),
                "flexure_N_per_mm": self.flexure_n_per_m * 1e-3 if np.isfinite(self.flexure_n_per_m) else None,
                "laser_delay_samples": self.laser_delay_samples}


class _NoStart(Exception):
    """The rig's stage is where no approach may start, or its force sensor cannot be tared."""


class _Periods:
    """The loop's schedule on the wall clock: each period's start, how late it began, and the overruns
    (a period that began more than a period late, or whose predecessor's work took more than one)."""

    def __init__(self, T: float, realtime: bool, max_in_a_row: int):
        self.T, self.realtime, self.max_in_a_row = T, realtime, max_in_a_row
        self.overruns = self.in_a_row = 0
        self.compute = 0.0
        self.t_start = time.perf_counter()

    def begin(self, k: int) -> tuple[float, float]:
        """Wait for period ``k``'s start: when it began on the wall clock [s], and how late [s] (0 when
        not real-time)."""
        if not self.realtime:
            return time.perf_counter(), 0.0
        target = self.t_start + k * self.T
        wait_until(target)
        t0 = time.perf_counter()
        late = max(0.0, t0 - target)
        if late > self.T or self.compute > self.T:
            self.overruns += 1
            self.in_a_row += 1
        else:
            self.in_a_row = 0
        return t0, late

    @property
    def overran(self) -> bool:
        """``max_in_a_row`` late periods in a row, this one included."""
        return self.in_a_row >= self.max_in_a_row

    def end(self, t0: float) -> float:
        """The period that began at ``t0`` is done: its work [s]."""
        self.compute = time.perf_counter() - t0
        return self.compute


@dataclass
class LeadIn:
    """Where a lead-in stands: the voltage it last wrote [V] (the loop's ramp starts there on a fault),
    its periods, where it left the needle [m], and its log (a row of :data:`LOG` per period, ``t`` from
    0, ``stage`` -1, ``xd`` its reference; its last period, in which it settled, only reads: its ``u`` is
    the voltage held)."""

    u: float
    periods: int = 0
    y: float = float("nan")
    log: np.ndarray = field(default_factory=lambda: np.zeros((0, len(LOG))))
    overruns: int = 0


def lead_in(rig, setup: PunctureSetup, y0: float, u0: float, lead: LeadIn, *, realtime: bool, timeout: float,
            max_consecutive_overruns: int) -> None:
    """Bring the needle from ``y0`` to the settings' start under the position law before a puncture.

    The reference is a quintic from rest at ``y0`` to the start over the settings' exit time (the way
    back's), bumpless from ``u0``; the lead-in ends once the needle has been within the settling
    tolerance of the start for the settling time, or ``LEAD_IN_MAX_S`` after the move (the approach then
    starts where it is). Each period is clamped to the amplifier's range. A NaN laser, a needle force
    that changes by more than the switching threshold from its first reading (it touched something on
    the way up), or ``max_consecutive_overruns`` late periods stop it (:class:`_NoStart`; the caller
    ramps down from ``lead.u``).
    """
    sp, T = setup.sp, setup.dt
    x0, tol, settle = float(sp[P_X0]), float(sp[P_TOL]), float(sp[P_TSETTLE])
    t_move = float(sp[P_TEXIT])
    ctrl = setup.position
    state = ctrl.initial_state(y0, u0, (y0, 0.0, 0.0))
    v_lo, v_hi = rig.actuator.v_min, rig.actuator.v_max
    limit_n = float(sp[P_FP2F])  # the switching threshold: contact
    f_ref = None
    within = 0.0
    log = np.full((int(round((t_move + LEAD_IN_MAX_S) / T)) + 1, len(LOG)), np.nan)
    quintic(x0 - y0, t_move, 0.0)  # warm before the clock starts (a cold cache compiles)
    ctrl.step(state.copy(), y0, (y0, 0.0, 0.0), T)
    clock = _Periods(T, realtime, max_consecutive_overruns)
    for k in range(log.shape[0]):
        t0, late = clock.begin(k)
        lead.overruns = clock.overruns
        if clock.overran:
            raise _NoStart(f"the loop overran {clock.in_a_row} periods in a row while the needle was brought to "
                           f"its start")
        y, t_read = rig.displacement.read(timeout)
        f, _ = rig.force.read(timeout)
        if not np.isfinite(y):
            raise _NoStart("the laser returned NaN while the needle was brought to its start")
        f_ref = f if f_ref is None else f_ref
        if not abs(f - f_ref) <= limit_n:  # NaN too
            raise _NoStart(f"the needle's force changed by {(f - f_ref) * 1e3:+.1f} mN while it was brought to its "
                           f"start at {x0 * 1e6:g} um (limit {limit_n * 1e3:g} mN: it touched something)")
        t1 = time.perf_counter()
        lead.y, lead.periods = y, k + 1
        t = k * T
        within = within + T if abs(y - x0) < tol else 0.0
        d, v, a = quintic(x0 - y0, t_move, t)
        done = t >= t_move and within >= settle
        if not done:
            u = ctrl.step(state, y, (y0 + d, v, a), T)
            u = min(max(u if np.isfinite(u) else lead.u, v_lo), v_hi)
            rig.actuator.write(u)
            lead.u = u
        t2 = time.perf_counter()
        log[k] = (t, y, f, lead.u, -1.0, np.nan, y0 + d, np.nan, late, clock.end(t0), t2 - t1, t_read)
        lead.log = log[:k + 1]
        if done:
            return


def puncture_on_rig(rig: PunctureRig, setup: PunctureSetup, *, realtime: bool, target_depth_m: float,
                    max_s: float = MAX_TASK_S, max_consecutive_overruns: int = 10,
                    sensor_timeout_s: float | None = None, ramp_s: float = 0.05) -> RigPuncture:
    """Puncture once against ``rig`` with the supervisor and laws of ``setup``; never raises on a device fault.

    Parameters
    ----------
    rig : PunctureRig
        ``actuator`` (``write``, ``v_min``, ``v_max``), ``displacement`` and ``force`` (``read``:
        metres and newtons, each with a timestamp; the force's is its conversion's time), ``clock``,
        and optionally ``u0``, the voltage it holds now [V].
    setup : PunctureSetup
        From :func:`~cellpuncture.puncture.campaign.prepare_puncture`; its step is the loop's period.
    realtime : bool
        Wait for each period's start on the wall clock (False: as fast as an in-process rig allows).
    target_depth_m : float
        The settings' target depth [m] (for the summary's target error).
    max_s : float
        The longest the task may run [s] before the loop's safe stop (0 < max_s <= 600).
    max_consecutive_overruns, sensor_timeout_s, ramp_s
        As :class:`~cellpuncture.hardware.loop.LoopSettings`.

    Raises
    ------
    ConfigError
        For settings out of range, or a rig without a force sensor.
    """
    if not 0.0 < max_s <= 600.0:
        raise ConfigError(f"max_s = {max_s!r} s is out of range (valid: 0 < max_s <= 600 s)")
    T = setup.dt
    loop = LoopSettings(rate_hz=1.0 / T, duration_s=max_s, max_consecutive_overruns=max_consecutive_overruns,
                        sensor_timeout_s=sensor_timeout_s, ramp_s=ramp_s, realtime=realtime)
    loop.validate()
    if getattr(rig, "force", None) is None:
        raise ConfigError("this rig has no force sensor (a puncture needs one: the rig file's [force] table)")
    timeout = sensor_timeout(T, loop.sensor_timeout_s)
    v_lo, v_hi = rig.actuator.v_min, rig.actuator.v_max
    sp = setup.sp.copy()
    sp[P_CALOFF], sp[P_CALSCALE] = 0.0, 1.0  # the rig reads newtons (its own calibration)
    pp, fp = setup.position.params, setup.force.params
    tr = np.full(3, np.nan)  # a rig has no true state
    sig, psig, fsig = np.zeros(7), np.zeros(7), np.zeros(7)
    ev = np.zeros(2 + 4 * N_EVENTS)
    fdp = np.zeros(1)
    n = int(round(max_s / T))
    log = np.full((n, len(LOG)), np.nan)
    u_last = float(getattr(rig, "u0", setup.ss[S_ULAST]))
    lead = LeadIn(u_last)
    x0 = float(sp[P_X0])
    offset = 0.0
    clock = None
    reason, safe = "completed", False
    k = 0
    with collector_paused(realtime):  # no collection pauses inside the loop
        try:
            # a warm kernel before the clock starts (compiling on a cold cache takes seconds)
            puncture_task(sp.copy(), setup.ss.copy(), pp, setup.ps.copy(), fp, setup.fs.copy(), x0, 0.0, 1.0, 0.0,
                          tr, 0.0, T, sig, psig.copy(), fsig.copy(), ev.copy(), fdp)
            y0, _ = rig.displacement.read(max(timeout, 0.5))
            if not np.isfinite(y0):
                raise _NoStart("the laser returned NaN before the start")
            u_last = lead.u = float(getattr(rig, "u0", u_last))  # (an emulator says what it holds in its readings)
            if not y0 <= sp[P_XMAX]:
                raise _NoStart(f"the stage is at {y0 * 1e6:.3f} um, beyond the travel limit ({sp[P_XMAX] * 1e6:g} um): "
                               f"nothing moved (is the laser's scale or offset right? rig check)")
            if abs(y0 - x0) > sp[P_TOL]:
                # off the start: brought to it first (below it, home there needs no voltage below 0 V;
                # above it, the approach would start nearer the embryo with less of the stroke left)
                lead_in(rig, setup, y0, u_last, lead, realtime=realtime, timeout=timeout,
                        max_consecutive_overruns=max_consecutive_overruns)
                y0, u_last = lead.y, lead.u
            if abs(y0 - x0) > sp[P_TOL]:
                # the lead-in did not settle at the start: the approach starts (and the retract ends)
                # where it is, if an approach may start there
                if not 0.0 <= y0 < sp[P_XCMAX]:
                    raise _NoStart(f"the stage is at {y0 * 1e6:.3f} um, where no approach may start (valid: 0 <= x < "
                                   f"{sp[P_XCMAX] * 1e6:g} um, the contact's travel limit)")
                sp[P_X0] = x0 = y0
            offset = sp[P_CALOFF] = _tare(rig, u_last, T, timeout, realtime)
            # bumpless from where the rig is and what it holds
            ss = setup.ss.copy()
            ss[S_ULAST] = ss[S_UF] = u_last
            ps = setup.position.initial_state(y0, u_last, (x0, 0.0, 0.0))
            fs = setup.force.initial_state(y0, u_last, (x0, 0.0, 0.0))
            t_conv_last = None
            clock = _Periods(T, realtime, max_consecutive_overruns)  # the wall clock's (the rig's stamps readings)
            for k in range(n):
                t0, late = clock.begin(k)
                y, t_read = rig.displacement.read(timeout)
                if not np.isfinite(y):
                    reason, safe = "the laser returned NaN", True
                    break
                f, t_conv = rig.force.read(timeout)
                t1 = time.perf_counter()
                fresh = 1.0 if t_conv != t_conv_last else 0.0
                t_conv_last = t_conv
                watchdog = 1.0 if clock.overran else 0.0
                u = puncture_task(sp, ss, pp, ps, fp, fs, y, f, fresh, watchdog, tr, k * T, T, sig, psig, fsig, ev,
                                  fdp)
                if not np.isfinite(u):
                    u = u_last
                u = min(max(u, v_lo), v_hi)
                rig.actuator.write(u)
                u_last = u
                t2 = time.perf_counter()
                log[k] = (k * T, y, f - offset, u, sig[0], sig[1], sig[4], sig[3], late, clock.end(t0), t2 - t1,
                          t_read)
                if ev[0] == 1.0:
                    k += 1
                    break
            else:
                k = n
                reason, safe = f"the task had not ended after {max_s:g} s", True
        except _NoStart as exc:
            reason, safe = str(exc), True
        except LOOP_FAULTS as exc:
            reason, safe = fault_reason(exc), True
    if k == 0:  # (a fault before the supervisor's first period: the lead-in's last voltage, if it wrote one)
        u_last = lead.u
    wrote = k > 0 or lead.periods > 0
    ramp = ramp_down(rig, u_last, loop, T) if safe and wrote else np.zeros(0)  # nothing written: nothing to ramp
    events = decode_events(ev)
    outcome = "safe_stop" if safe else outcome_of(events)  # whether a chorion tore, a rig cannot know
    lead_log = lead.log.copy()
    lead_log[:, 0] -= lead.periods * T  # it ends where the approach starts, at 0
    lead_log[:, 2] -= offset  # the force as the supervisor's (the tare after it)
    return RigPuncture(log[:k], events, outcome, safe, reason, clock.overruns if clock is not None else 0, 1.0 / T,
                       target_depth_m, x0, ramp, offset, lead.periods * T, lead_log, lead.overruns,
                       setup.flexure_n_per_m, setup.delay)


def _tare(rig, u_hold: float, T: float, timeout: float, realtime: bool) -> float:
    """The force sensor's offset at rest [N] where it asks for a tare (``force.tare_s`` > 0: the
    mean over that long, the rig holding ``u_hold``), else 0; an offset beyond its ``max_tare_n``,
    or a NaN, stops the puncture before anything moves."""
    n = int(round(getattr(rig.force, "tare_s", 0.0) / T))
    if n <= 0:
        return 0.0
    f = np.empty(n)
    t0 = time.perf_counter()
    for i in range(n):
        if realtime:
            wait_until(t0 + i * T)
        rig.displacement.read(timeout)
        f[i] = rig.force.read(timeout)[0]
        rig.actuator.write(u_hold)
    offset = float(np.mean(f))
    limit = rig.force.max_tare_n
    if not abs(offset) <= limit:
        raise _NoStart(f"the force at rest is {offset * 1e3:.1f} mN, beyond the tare's {limit * 1e3:g} mN "
                       f"(the needle touches something, or the bridge needs balancing): nothing moved")
    return offset
