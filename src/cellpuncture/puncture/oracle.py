"""The way out after the tear that an oracle finds: a witness of what a controller could do.

After the chorion tears, the needle and stage, released from the load, lurch
forward and ring.  How gently can any controller take them to the target?
This module answers it for one simulated puncture by optimization with
perfect knowledge: the plant, the needle, the embryo and the tear are the
simulator's own, and the command is free from the sample of the rupture's
detection on (before it, no controller can know of the tear, so the command is
the puncture's own; or, ``start="tear"``, from the tear's own sample, the target then moving
with the command as the campaign measures it).  From there the command is found that

* keeps the largest change between two samples as small as possible with the
  needle's tip at most ``tip_bound_m`` past the target (``least_step``), or
* keeps the tip as near the target as possible with changes of at most
  ``step_bound_v`` a sample (``least_tip``),

and in both brings the stage within the supervisor's tolerance of the target
by the positioning time (``PunctureSettings.position_time_s`` after the
detection) and keeps it there, the voltage then held, for twice the settling
time, within the amplifier's range.  The step is measured from the last sample
before the detection.

Method: sequential linear programming.  Each iteration replays the puncture
through the simulator's own loop (:func:`~cellpuncture.sim.puncture.run_loop`
with :func:`replay_task`: exact, since in an open-loop replay no sensor's noise
reaches the plant), takes the tip's and stage's sensitivities to each sample
of the command by finite differences, and solves the linearized problem
(scipy's HiGHS) within a trust region; a step is taken where the true replay
improves the merit (the objective plus a penalty on any violated bound), the
trust region grows, and shrinks otherwise.  The optimization runs without the
DAC's quantization (its sensitivities would be steps); the command found is
then replayed with the real amplifier, and the figures reported are that
replay's.

What it proves: the command found is a witness.  It exists and meets what it
reports, so the least achievable step (or tip) is at most the one found.  It is
a local optimum, not a bound from below: a smaller one may exist.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numba as nb
import numpy as np
from scipy.optimize import linprog

from ..core.errors import ConfigError
from ..core.parallel import thread_count
from .campaign import CampaignSpec, PunctureResult, prepare_puncture, puncture_of
from .options import options_summary
from ..sim.puncture import run_loop


TIP_SLACK_M = 5e-9
"""How far past its bound a replayed tip may go and still count as within it [m] (the search aims
10 nm inside; the DAC's quantization, which the search leaves out, moves the stage by nanometres)."""


@nb.njit(cache=True, nogil=True)
def replay_task(sp, ss, pp, ps, fp, fs, ym, counts, fresh, late, tr, t, dt, sig, psig, fsig, ev, fdp):
    """The supervisor's place in the loop taken by a recorded command: sample ``k`` of ``fdp`` [V]
    at step ``k``; ``ev[0]`` ends the run at the last sample."""
    k = int(t / dt + 0.5)
    if k >= fdp.size - 1:
        ev[0] = 1.0
        k = fdp.size - 1
    return fdp[k]


@dataclass
class WayOut:
    """The way out an oracle found for one puncture (SI; the command from the detection on).

    Attributes
    ----------
    problem : str
        ``least_step`` or ``least_tip``.
    start : str
        Where the command is free from (:data:`STARTS`).
    bound : float
        The problem's bound: the tip's [m] for ``least_step``, the step's [V] for ``least_tip``.
    largest_step_v : float
        The largest change of the command between two samples from the detection on [V].
    tip_overshoot_m : float
        How far the needle's tip went past the target [m] (0 if it did not).
    settle_error_m : float
        The stage's largest distance from the target over the hold [m].
    feasible : bool
        Whether every bound holds in the final replay (the tip's within ``TIP_SLACK_M``, 5 nm,
        about two of the DAC's steps; the step's within 1 mV).
    command_v : numpy.ndarray
        The command from the detection's sample on [V] (held after its end).
    tip_m, stage_m : numpy.ndarray
        The tip's and the stage's positions over the move and the hold, replayed [m].
    target_m, dt, start_s : float
        The target [m], the control step [s] and the time of the command's first sample [s].
    own_step_v, own_tip_overshoot_m : float
        The puncture's own figures over the same window (its controllers' way out).
    iterations, replays : int
        Work done.
    """

    problem: str
    start: str
    bound: float
    largest_step_v: float
    tip_overshoot_m: float
    settle_error_m: float
    feasible: bool
    command_v: np.ndarray = field(repr=False)
    tip_m: np.ndarray = field(repr=False)
    stage_m: np.ndarray = field(repr=False)
    target_m: float
    dt: float
    start_s: float
    own_step_v: float
    own_tip_overshoot_m: float
    iterations: int
    replays: int


STARTS = ("detection", "tear")
"""Where the command is free from: the sample of the rupture's detection (what a law can know), or
the first sample at or after the tear itself (a law that reacts before its detection; its target then
where its own command has put the stage by the detection, plus the depth)."""


def check_start(start: str) -> None:
    """Refuse a start that is not one of :data:`STARTS`, naming it (``--from``)."""
    if start not in STARTS:
        raise ConfigError(f"--from = {start!r} is not valid (valid: {', '.join(STARTS)})")


def free_from(result: PunctureResult, start: str) -> float | None:
    """The time [s] from which the oracle's command is free (:data:`STARTS`), ``None`` where the
    puncture detected no rupture (or, from the tear, where the chorion never tore)."""
    det = next((e["t_s"] for e in result.events if e["reason"] == "rupture"), None)
    if start == "tear" and det is not None:
        return result.run.torn_at_s if result.run.torn_at_s >= 0 else None
    return det


class Replay:
    """One puncture replayed with its own command up to the detection and a free one after.

    The oracle (:func:`best_way_out`) and the bound from below
    (:mod:`cellpuncture.puncture.bound`) both evaluate commands through it: the
    same compiled loop, plant, seeds and noise as the puncture, with the
    command from the first free sample on given instead of computed.  Calls
    are thread-safe (``count`` is the number of replays run).

    Parameters
    ----------
    spec : CampaignSpec
        The campaign the puncture belongs to.
    index : int
        The embryo's place in the row.
    result : PunctureResult
        The puncture (its record holds the command up to the detection; its ``plant`` is the stage
        the replay runs on).
    start : {"detection", "tear"}
        Where the command becomes free.

    Raises
    ------
    ConfigError
        Where no rupture was detected (or, from the tear, the chorion never tore).
    """

    def __init__(self, spec: CampaignSpec, index: int, result: PunctureResult, start: str = "detection"):
        run = result.run
        det = free_from(result, start)
        if det is None or result.metrics["target_m"] is None:
            raise ConfigError(f"embryo {index}: no rupture was detected (outcome {result.outcome!r}): "
                              "there is no way out to optimize")
        self.setup = prepare_puncture(result.embryo, spec.settings(result.sensor), plant=result.plant,
                                      conditions=spec.conditions, sensor=result.sensor,  # what it ran on
                                      seed=spec.embryo_seed(index))
        self.dt = run.dt
        self.kd = int(np.searchsorted(run["t"], det - 1e-12))
        self.t0 = float(run["t"][self.kd])
        # from the tear: the puncture's own detection, in samples from the first free one (None from
        # the detection, where it is that sample)
        self.k_det = (int(np.searchsorted(run["t"], free_from(result, "detection") - 1e-12)) - self.kd
                      if start == "tear" else None)
        self.target = float(result.metrics["target_m"])
        self.u_before = run["u"][:self.kd].copy()
        self.own = run["u"][self.kd:].copy()
        self.own_y = run["y_tip"][self.kd:].copy()
        self.count = 0
        self._lock = threading.Lock()

    def __call__(self, command: np.ndarray, n: int, quantize: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The tip's and the stage's positions [m] over ``n`` samples from the first free one on
        (``command`` from there, its last value held)."""
        su = self.setup
        u = np.concatenate([self.u_before, command, np.full(max(1, n - command.size + 1), command[-1])])
        ak = su.ak if quantize else su.ak[:3] + (0.0,)
        r = run_loop(replay_task, su.sp, su.ss.copy(), su.position.params, su.ps.copy(), su.force.params,
                     su.fs.copy(), su.xs.copy(), su.pk, ak, su.sk, su.fk, su.ek, n=u.size, dt=self.dt, seed=0,
                     noise_m=0.0, delay=su.delay, force_profile=u)
        with self._lock:
            self.count += 1
        k = self.kd
        return r["y_tip"][k:k + n], r["x"][k:k + n]


def best_way_out(spec: CampaignSpec, index: int, *, step_bound_v: float | None = None,
                 tip_bound_m: float | None = None, result: PunctureResult | None = None,
                 knot_s: float = 1e-3, start: str = "detection", max_iterations: int = 80) -> WayOut:
    """The oracle's way out for embryo ``index`` of the campaign ``spec`` (its own mode up to the
    detection).

    Give exactly one of ``step_bound_v`` (find the least tip overshoot with steps of at most this
    many volts a sample) and ``tip_bound_m`` (find the least largest step with the tip at most
    this far past the target).

    Parameters
    ----------
    spec : CampaignSpec
        The campaign (embryos, seeds, mode, conditions) the puncture belongs to.
    index : int
        The embryo's place in the row.
    step_bound_v : float, optional
        Largest change of the command a sample [V], > 0.
    tip_bound_m : float, optional
        How far past the target the tip may go [m], >= 0.
    result : PunctureResult, optional
        The puncture, if already run (else it is run here).
    knot_s : float
        The command is piecewise linear between knots this far apart [s] (at a 1 ms step, a free
        value every sample; at 0.1 ms, ten samples a segment: the witness is then a smoother
        command than the loop could send).
    start : str
        ``detection`` (the command is free from the rupture's detection on, the default: what a
        law can know) or ``tear`` (from the first sample at or after the tear: a law that reacts
        before its detection, which still comes where the puncture's did; its target is then where
        its own command has put the stage by the detection, plus the depth, as the campaign
        measures it).
    max_iterations : int
        Of the sequential linear programming.

    Returns
    -------
    WayOut
        The command found and the figures of its replay.

    Raises
    ------
    ConfigError
        For a bad bound, or a puncture with no rupture detected.
    """
    if (step_bound_v is None) == (tip_bound_m is None):
        raise ConfigError("give exactly one of step_bound_v and tip_bound_m")
    if step_bound_v is not None and not (0.0 < step_bound_v <= 120.0):
        raise ConfigError(f"step bound = {step_bound_v!r} V is out of range (valid: 0 < step <= 120 V)")
    if tip_bound_m is not None and not (0.0 <= tip_bound_m <= 1e-4):
        raise ConfigError(f"tip bound = {tip_bound_m!r} m is out of range (valid: 0..1e-4 m)")
    check_start(start)
    if not (0.0 < knot_s <= 0.05):
        raise ConfigError(f"knot spacing = {knot_s!r} s is out of range (valid: 0 < knot_s <= 0.05 s)")
    if not (0 <= index < spec.embryos):
        raise ConfigError(f"embryo index = {index!r} is out of range (valid: 0..{spec.embryos - 1})")
    if result is None:
        result = puncture_of(spec, index)
    settings = spec.settings(result.sensor)
    rp = Replay(spec, index, result, start)
    # the command is piecewise linear between knots every m samples (every sample at 1 ms), the
    # first segment starting from the last command before the detection: its largest step is
    # the largest knot-to-knot change over m
    m = max(1, int(round(knot_s / rp.dt)))
    n_knots = max(1, int(round(settings.position_time_s / (m * rp.dt))))
    n_move = n_knots * m
    n_hold = int(round(2 * settings.settle_time_s / rp.dt))
    n = n_move + n_hold
    # the search aims 5 % inside the tolerance, so that the DAC's quantization in the final replay
    # does not carry the stage out of it
    # (and 10 nm inside the tip's bound: the DAC's step at the output moves the stage by about 2 nm)
    tol_report, target = settings.settle_tol_m, rp.target
    # from the tear the law detects where the puncture did, and its target is where its own command
    # has put the stage by then, plus the depth (as the campaign measures it); from the detection
    # that is the puncture's own
    kt = rp.k_det
    depth = settings.target_depth_m

    def aim(x):
        return target if kt is None else float(x[kt]) + depth

    k0 = 0 if kt is None else kt
    tol = 0.95 * tol_report
    tip_aim = None if tip_bound_m is None else max(0.0, tip_bound_m - 10e-9)
    v_lo, v_hi = rp.setup.ak[0], rp.setup.ak[1]
    u_prev = float(rp.u_before[-1])
    least_tip = step_bound_v is not None
    frac = (np.arange(n_move) % m + 1.0) / m
    seg = np.arange(n_move) // m
    interp = np.zeros((n_move, n_knots))
    interp[np.arange(n_move), seg] = frac
    interp[np.arange(n_move)[seg > 0], seg[seg > 0] - 1] = (1.0 - frac)[seg > 0]
    offset = np.where(seg == 0, (1.0 - frac) * u_prev, 0.0)

    def command(knots):
        return interp @ knots + offset

    def figures(cmd, y, x):
        step = float(np.max(np.abs(np.diff(np.concatenate([[u_prev], cmd])))))
        tip = max(0.0, float(np.max(y[k0:]) - aim(x)))
        settle = float(np.max(np.abs(x[n_move:] - aim(x))))
        return step, tip, settle

    # the penalty on a violated position bound, per metre: 10 (V, or um of tip) per micrometre
    w = 1e7

    def merit(cmd, y, x):
        step, tip, settle = figures(cmd, y, x)
        miss = np.maximum(0.0, np.abs(x[n_move:] - aim(x)) - tol).sum()
        if least_tip:
            return tip * 1e6 + w * miss + 1e3 * max(0.0, step - step_bound_v)
        return step + w * (np.maximum(0.0, y[k0:] - aim(x) - tip_aim).sum() + miss)

    # start: holding the voltage (no step at all; the puncture's own way out, with its large
    # steps, was measured to lead the search to a worse local optimum)
    knots = np.full(n_knots, u_prev)
    y, x = rp(command(knots), n)
    m0 = merit(command(knots), y, x)
    radius, eps, it = 5.0, 0.01, 0
    nh = n - n_move
    nk = n_knots
    nv = nk + 1 + n + 2 * nh      # the knots' change, the objective's variable, the slacks
    for it in range(1, max_iterations + 1):
        jy, jx = np.empty((n, nk)), np.empty((n, nk))

        def nudged(j, knots=knots):
            k2 = knots.copy()
            k2[j] += eps
            return rp(command(k2), n)

        # the replays release the GIL (the compiled loop): one column of the sensitivities a thread
        with ThreadPoolExecutor(max_workers=thread_count(None, nk)) as pool:
            for j, (y2, x2) in enumerate(pool.map(nudged, range(nk))):
                jy[:, j], jx[:, j] = (y2 - y) / eps, (x2 - x) / eps
        c = np.zeros(nv)
        c[nk] = 1.0  # the largest step [V], or the tip's overshoot [um]
        a = np.zeros((2 * nk + n + 2 * nh, nv))
        b = np.zeros(a.shape[0])
        prev = np.concatenate([[u_prev], knots[:-1]])
        for k in range(nk):
            a[2 * k, k], a[2 * k + 1, k] = 1.0, -1.0
            if k > 0:
                a[2 * k, k - 1], a[2 * k + 1, k - 1] = -1.0, 1.0
            if least_tip:
                b[2 * k] = m * step_bound_v - (knots[k] - prev[k])
                b[2 * k + 1] = m * step_bound_v + (knots[k] - prev[k])
            else:
                a[2 * k, nk] = a[2 * k + 1, nk] = -float(m)
                b[2 * k], b[2 * k + 1] = -(knots[k] - prev[k]), knots[k] - prev[k]
        o = 2 * nk
        # the target's own sensitivity (from the tear: the stage at the detection's sample)
        ja = np.zeros(nk) if kt is None else jx[kt]
        tg = aim(x)
        # the tip from the detection's sample on (before it, rows that always hold)
        live = (np.arange(n) >= k0)[:, None]
        if least_tip:
            # the tip's overshoot z [um] above every sample of the tip
            a[o:o + n, :nk] = np.where(live, jy - ja, 0.0) * 1e6
            a[o:o + n, nk] = np.where(live[:, 0], -1.0, 0.0)
            b[o:o + n] = np.where(live[:, 0], (tg - y) * 1e6, 1.0)
        else:
            a[o:o + n, :nk] = np.where(live, jy - ja, 0.0)
            a[o:o + n, nk + 1:nk + 1 + n] = -np.eye(n)
            b[o:o + n] = np.where(live[:, 0], tg + tip_aim - y, 1.0)
            c[nk + 1:nk + 1 + n] = w
        o += n
        s0 = nk + 1 + n
        a[o:o + nh, :nk] = jx[n_move:] - ja
        a[o:o + nh, s0:s0 + nh] = -np.eye(nh)
        b[o:o + nh] = tg + tol - x[n_move:]
        a[o + nh:o + 2 * nh, :nk] = -(jx[n_move:] - ja)
        a[o + nh:o + 2 * nh, s0 + nh:] = -np.eye(nh)
        b[o + nh:o + 2 * nh] = x[n_move:] - (tg - tol)
        c[s0:] = w
        bounds = ([(max(-radius, v_lo - knots[k]), min(radius, v_hi - knots[k])) for k in range(nk)]
                  + [(0.0, None)] * (1 + n + 2 * nh))
        sol = linprog(c, A_ub=a, b_ub=b, bounds=bounds, method="highs")
        if sol.status == 0:
            cand = np.clip(knots + sol.x[:nk], v_lo, v_hi)
            yc, xc = rp(command(cand), n)
            m1 = merit(command(cand), yc, xc)
            if m1 < m0:
                knots, y, x, m0 = cand, yc, xc, m1
                radius = min(1.5 * radius, 20.0)
                continue
        radius *= 0.5
        if radius < 1e-3:
            break
    cmd = command(knots)
    # the figures of the command found, replayed with the real amplifier (its DAC quantizes)
    y, x = rp(cmd, n, quantize=True)
    step, tip, settle = figures(cmd, y, x)
    ok = settle <= tol_report and (step <= step_bound_v + 1e-3 if least_tip else tip <= tip_bound_m + TIP_SLACK_M)
    own_step = float(np.max(np.abs(np.diff(np.concatenate([[u_prev], rp.own[:n]])))))
    return WayOut("least_tip" if least_tip else "least_step", start,
                  float(step_bound_v if least_tip else tip_bound_m), step, tip, settle, bool(ok), cmd, y, x,
                  aim(x), rp.dt, rp.t0, own_step, max(0.0, float(np.max(rp.own_y[k0:n]) - target)), it, rp.count)


def way_out_study(spec: CampaignSpec, *, step_bound_v: float = 0.5, embryos: int | None = None,
                  against: str = "position", start: str = "detection") -> dict:
    """The oracle's way out beside the modes' for the first ``embryos`` of a row.

    For each embryo: the tip's overshoot and the largest step of ``spec``'s mode and of
    ``against`` (the same embryo, the same seeds); the oracle's least tip with steps of at most
    ``step_bound_v`` (free from ``spec``'s mode's detection, or from the tear: ``start``); and the
    oracle's least step with the tip no further past the target than ``against``'s.

    Returns
    -------
    dict
        ``rows`` (one per embryo, um and V) and ``summary``: mean tips (the mode, ``against``, the
        oracle at the step bound), how many embryos the oracle at the bound puts at most as far as
        ``against`` does, the least steps' median and largest, for how many embryos the least tip's
        command met its step bound and settled on target (``oracle_tip_feasible``), and for how many
        a least step was found that keeps the tip within ``against``'s (``oracle_step_feasible``);
        ``first``: ``(index, result, against's result, WayOut)`` of the first embryo with a rupture
        (for :func:`plot_way_out`), or ``None``.
    """
    from dataclasses import replace

    from .campaign import run_campaign
    from .supervisor import MODES
    check_start(start)
    if against not in MODES:
        raise ConfigError(f"--against = {against!r} is not valid (valid: {', '.join(MODES)})")
    if not (0.0 < step_bound_v <= 120.0):
        raise ConfigError(f"--step-v = {step_bound_v!r} is out of range (valid: 0 < step <= 120 V)")
    resolved = spec.resolve()  # each file read once, for both campaigns and the summary
    n = spec.embryos if embryos is None else int(embryos)
    if not (1 <= n <= spec.embryos):
        raise ConfigError(f"embryos = {embryos!r} is out of range (valid: 1..{spec.embryos})")
    mine = run_campaign(replace(spec, embryos=n), resolved=resolved)["results"]
    theirs = run_campaign(replace(spec, embryos=n, mode=against), resolved=resolved)["results"]
    rows, first = [], None
    for i, (r, q) in enumerate(zip(mine, theirs)):
        row = {"embryo": i, "stage": r.embryo.stage, "outcome": r.outcome,
               f"{spec.mode}_tip_um": _um(r.metrics["tip_overshoot_m"]),
               f"{spec.mode}_step_v": r.metrics["max_voltage_step_v"],
               f"{against}_tip_um": _um(q.metrics["tip_overshoot_m"]),
               f"{against}_step_v": q.metrics["max_voltage_step_v"],
               "oracle_tip_um": None, "oracle_tip_feasible": None, "oracle_step_v": None,
               "oracle_step_feasible": None}
        if r.metrics["target_m"] is not None:
            a = best_way_out(spec, i, step_bound_v=step_bound_v, result=r, start=start)
            row["oracle_tip_um"], row["oracle_tip_feasible"] = a.tip_overshoot_m * 1e6, a.feasible
            if first is None:
                first = (i, r, q, a)
            if q.metrics["tip_overshoot_m"] is not None:
                b = best_way_out(spec, i, tip_bound_m=q.metrics["tip_overshoot_m"], result=r, start=start)
                row["oracle_step_v"], row["oracle_step_feasible"] = b.largest_step_v, b.feasible
        rows.append(row)

    def col(key):
        return np.array([r[key] for r in rows if r[key] is not None and r["oracle_tip_um"] is not None], float)

    tips, theirs_tip = col("oracle_tip_um"), col(f"{against}_tip_um")
    steps = col("oracle_step_v")
    summary = {"embryos": n, "mode": spec.mode, "against": against, "conditions": spec.conditions,
               **options_summary(spec.settings(resolved[2]), only=("target_depth_m", "approach_speed_m_per_s")),
               "sensor_file": spec.sensor_file,
               "step_bound_v": step_bound_v, "free_from": start,
               f"mean_{spec.mode}_tip_um": float(np.mean(col(f"{spec.mode}_tip_um"))),
               f"mean_{against}_tip_um": float(np.mean(theirs_tip)),
               "mean_oracle_tip_um": float(np.mean(tips)),
               "oracle_at_most_as_far": int(np.sum(tips <= theirs_tip + 1e-3)),
               f"largest_{spec.mode}_step_v": float(np.max(col(f"{spec.mode}_step_v"))),
               "median_oracle_step_v": float(np.median(steps)) if steps.size else None,
               "largest_oracle_step_v": float(np.max(steps)) if steps.size else None,
               "oracle_tip_feasible": int(sum(bool(r["oracle_tip_feasible"]) for r in rows)),
               "oracle_step_feasible": int(sum(bool(r["oracle_step_feasible"]) for r in rows))}
    return {"summary": summary, "rows": rows, "first": first}


def _um(v: float | None) -> float | None:
    return None if v is None else v * 1e6


def plot_way_out(first: tuple, path, *, against: str = "position") -> str:
    """Write a PNG of one embryo's way out: the command and the tip past the target, the mode's,
    ``against``'s and the oracle's, from 5 ms before the detection; return the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    i, r, q, w = first
    start = w.start
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
    for res, name in ((r, "own"), (q, against)):
        run = res.run
        t0 = free_from(res, start)
        k = int(np.searchsorted(run["t"], t0 - 1e-12))
        sl = slice(max(0, k - 5), k + w.tip_m.size)
        t_ms = (run["t"][sl] - run["t"][k]) * 1e3
        ax1.step(t_ms, run["u"][sl], where="post", label=f"{name} command")
        ax2.plot(t_ms, (run["y_tip"][sl] - res.metrics["target_m"]) * 1e6, label=f"{name} tip")
    t_ms = np.arange(w.tip_m.size) * w.dt * 1e3
    ax1.step(t_ms[:w.command_v.size], w.command_v, where="post", label=f"oracle, steps <= {w.bound:.3g} V")
    ax2.plot(t_ms, (w.tip_m - w.target_m) * 1e6, label="oracle tip")
    ax2.axhline(0.0, color="k", lw=0.5)
    ax1.set_ylabel("voltage [V]")
    ax2.set_ylabel("tip past the target [um]")
    ax2.set_xlabel(f"time from the {'rupture' + chr(39) + 's detection' if start == 'detection' else 'tear'} [ms]")
    ax1.set_title(f"embryo {i}: the way out after the tear")
    ax1.legend(fontsize=8)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


__all__ = ["STARTS", "Replay", "WayOut", "best_way_out", "check_start", "free_from", "plot_way_out", "replay_task",
           "way_out_study"]
