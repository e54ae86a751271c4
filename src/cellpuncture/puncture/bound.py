"""What no controller can do after the tear: a lower bound on the tip's overshoot under a bound on
the voltage's steps.

The oracle (:mod:`cellpuncture.puncture.oracle`) finds commands that exist (witnesses: an upper
bound on the least achievable step or tip).  This module bounds from below, for one simulated
puncture, what *any* command from the rupture's detection on can do, on the simulator's own plant,
given the puncture's own command up to the detection; or (``start="tear"``) from the sample of the
tear itself, given only the command before it, so that the bound covers whatever a law does between
the tear and its detection.  The target is then where the command has put the stage at the
detection, plus the depth (as the campaign measures it), and the detection may come at any sample
from the tear's to the puncture's own: the bound is the least over them.  (A law detecting later
could push the stage deeper first and so deepen its own target: that is the measure's weakness,
not the needle's, and the bound does not follow it there.)

From the detection on (the chorion torn) the plant is linear but for three parts:

* the Bouc-Wen hysteresis, which makes the stage's drive ``w = d u - h`` (``m x'' + b x' + ke x =
  ke w - f``) respond to a voltage change ``du`` by ``dw = g(h, sign du) du`` with
  ``g = d (1 - xi1) + xi2 sign(du) h + xi3 |h|`` (from (3.2));  ``g <= d`` for any ``|h| <= h_max``,
  and for a fall of the voltage ``g`` decreases with ``h``: after the approach ``h`` is saturated
  upwards and a fall moves the drive by about 12 % of ``d``;
* the yolk's drag ``c max(y', 0)`` on the tip (``c`` about 1e-4 N s/m, 1-Lipschitz in the tip's
  speed);
* where the detection comes inside the tear's 0.5 ms drop (6 of 100 `hil` embryos, 0.45 ms after
  it), what is left of the membrane's force, a falling fraction of (8.5), for the rest of the drop.

So the tip's position is ``y(t) = y_free(t) + sum_k G(t - t_k) dw_k / d + (the forces' share)``, with
``y_free`` the exact replay of the command held at its last value before the detection and ``G``
the linear plant's tip response to a one-volt step (a replay with the hysteresis and the embryo
taken out; the loop is time-invariant, so one response serves every sample).  With every change at
most ``s`` (plus one DAC step), before the ``m``-th change (``m = 0, 1, ...``) the voltage has fallen
by at most ``m s``, so (the Bouc-Wen flow being monotone in ``h``, a rise only raising ``h``) ``h``
is at least the value ``h_m`` that ``m`` falls of ``s`` from the detection's ``h`` reach; ``g(., -)``
decreasing in ``h`` (``xi3 <= xi2``; a plant where not is refused), the ``m``-th change, if a fall,
moves the drive by at most the exact fall of ``s`` from ``h_m``, ``s g_m = d s - (h_m - h_(m+1))``
(between ``g(h_m, -) s`` and ``g(h_(m+1), -) s``), and any rise by at most ``d s``.  The most any
command can pull the tip back at sample ``j`` is then

    R_j(s) = s sum_{m < j} (max(G_(j-m), 0) g_m / d + max(-G_(j-m), 0)) + D_j(s),

``D`` the share of the forces on the tip that depend on the command (the drag, the membrane's
rest), bounded by a small-gain argument on the continuous model's responses (about 2e-4 of the
rest where the bound is decided; about 1 % where the membrane's rest acts), and
``y(t_j) >= y_free(t_j) - R_j(s)``.  Hence

* the least tip overshoot with steps of at most ``s`` is at least
  ``max_j (y_free(t_j) - R_j(s)) - target`` (from the tear, with the target ``x(t_kd) + depth``
  moving with the command: :meth:`_Bound.moving`), and
* the least largest step that keeps the tip within ``b`` of the target is at least the least ``s``
  with ``max_j (y_free(t_j) - R_j(s)) - target <= b`` (``R`` grows with ``s``: bisection).

The bound leaves out the positioning's own constraint (on target by the positioning time), which
can only raise what is needed, and holds for every sample up to the oracle's horizon (the
positioning time and twice the settling time) while the tip stays inside the embryo whatever the
command.  It is exact arithmetic on the simulator's own loop but for the forces' small-gain term,
which uses the continuous model of the same plant (its step response within 2 % of the loop's,
tested).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from ..core.errors import ConfigError
from .campaign import CampaignSpec, PunctureResult, puncture_of
from .options import options_summary
from .oracle import Replay, check_start, replay_task
from ..sim.puncture import run_loop
from ..plant.piezo_stage import bouc_wen_jump

# the plant kernel's arguments (plant.piezo_stage.step_args, then mass and damping)
_PK_KE, _PK_D, _PK_XI = 6, 7, slice(8, 11)
# the embryo kernel's (plant.contact.EmbryoParams.kernel_args)
_EK_DROP, _EK_DRAG, _EK_SURFACE = 3, 4, 5


@dataclass
class WayOutBound:
    """What no command from the detection on can do for one puncture (SI).

    Attributes
    ----------
    step_bound_v : float or None
        The step bound asked about [V a sample].
    tip_lower_bound_m : float or None
        With steps of at most ``step_bound_v``, the tip goes at least this far past the target [m].
    tip_bound_m : float or None
        The tip bound asked about [m].
    step_lower_bound_v : float or None
        Keeping the tip within ``tip_bound_m`` takes a largest step of at least this [V].
    free_peak_m : float
        How far past the target the tip goes with the command held from the detection on [m].
    h_m : float
        The hysteresis at the detection [m] (``h_max`` is ``xi1 d / (xi2 + xi3)``).
    fall_gain : float
        ``g(h, -) / d`` at the detection: the drive's share of a first fall of the voltage.
    force_share : float
        The forces' term (the drag, the membrane's rest) against the rest of the pull-back where the
        bound is decided, at the step bound (or the step found).
    target_m, dt, start_s : float
        The target [m] (from the tear: the puncture's own; a command's moves with it), the control step
        [s], the first free sample (the detection's or the tear's) [s].
    """

    step_bound_v: float | None
    tip_lower_bound_m: float | None
    tip_bound_m: float | None
    step_lower_bound_v: float | None
    free_peak_m: float
    h_m: float
    fall_gain: float
    force_share: float
    target_m: float
    dt: float
    start_s: float


class _Bound:
    """The free tip, the linear response and the hysteresis of one puncture from its first free sample
    (``start``: the detection's or the tear's)."""

    def __init__(self, spec: CampaignSpec, index: int, result: PunctureResult, n: int, start: str = "detection"):
        rp = Replay(spec, index, result, start)
        su = rp.setup
        self.dt, self.target, self.t0 = rp.dt, rp.target, rp.t0
        u_prev = float(rp.u_before[-1])
        # the chorion torn: from the detection on what acts on the tip is the drag and, where the
        # detection comes inside the tear's drop, what is left of the membrane's force
        drop, torn = su.ek[_EK_DROP], result.run.torn_at_s
        if torn < 0.0:
            raise ConfigError(f"embryo {index}: the rupture was detected but the chorion never tore: "
                              "its force still acts, and the bound does not apply")
        # what is left of it from the detection on: a fraction at most frac0 of (8.5) for delta
        delta = max(0.0, torn + drop - rp.t0)
        frac0 = delta / drop if drop > 0.0 else 0.0
        # the hysteresis at the detection: the puncture's own command up to it, replayed
        xs = su.xs.copy()
        run_loop(replay_task, su.sp, su.ss.copy(), su.position.params, su.ps.copy(), su.force.params,
                 su.fs.copy(), xs, su.pk, su.ak, su.sk, su.fk, su.ek, n=rp.u_before.size, dt=self.dt, seed=0,
                 noise_m=0.0, delay=su.delay, force_profile=rp.u_before.copy())
        self.h = float(xs[2])
        self.d = float(su.pk[_PK_D])
        self.xi = tuple(float(v) for v in su.pk[_PK_XI])
        if self.xi[2] > self.xi[1]:
            # a fall's gain d (1 - xi1) - (xi2 - xi3) h would grow with h > 0: the bound's argument fails
            raise ConfigError(f"the plant's hysteresis has xi3 = {self.xi[2]!r} > xi2 = {self.xi[1]!r}: a fall's "
                              "gain does not fall with h, and the bound does not apply")
        self.lsb = float(su.ak[3])
        self.y_free, self.x_free = rp(np.array([u_prev]), n, quantize=True)
        # from the tear, the detection may come at any sample up to the puncture's own, and the
        # target is where the command has put the stage by then, plus the depth (as measured)
        self.depth = float(spec.settings(result.sensor).target_depth_m)
        self.k_det = rp.k_det
        # the linear plant's response: the hysteresis and the embryo taken out, a one-volt step at
        # the first free sample (down where a rise would pass the amplifier's range)
        pk = list(su.pk)
        pk[_PK_XI] = (0.0, 0.0, 0.0)
        ek = list(su.ek)
        ek[_EK_DRAG], ek[_EK_SURFACE] = 0.0, 1.0
        rp.setup = replace(su, pk=tuple(pk), ek=tuple(ek))
        du = 1.0 if u_prev + 1.0 <= su.ak[1] else -1.0
        ya, xa = rp(np.array([u_prev]), n)
        yb, xb = rp(np.array([u_prev + du]), n)
        rp.setup = su
        self.g, self.gx = (yb - ya) / du, (xb - xa) / du
        self._gjm = None  # G_(j-m), built when first needed (:meth:`_toeplitz`)
        self.pos = np.cumsum(np.maximum(self.g, 0.0))
        self.neg = np.cumsum(np.maximum(-self.g, 0.0))
        self.surface = su.ek[_EK_SURFACE]
        ks, mn, cs = su.fk[5], su.fk[6], su.fk[7]
        resp = _responses(float(su.pk[-2]), float(su.pk[-1]), float(su.pk[_PK_KE]), self.d, float(ks), float(cs),
                          float(mn), self.dt, n)
        self.force_term, self.stage_term = _force_term(resp, float(su.ek[_EK_DRAG]), float(su.ek[0]),
                                                       float(su.ek[1]), frac0, delta)

    def fall_gain(self, h: np.ndarray | float) -> np.ndarray | float:
        """``g(h, -) / d``: the drive's change per volt of a fall at hysteresis ``h``."""
        xi1, xi2, xi3 = self.xi
        return (self.d * (1.0 - xi1) - xi2 * h + xi3 * np.abs(h)) / self.d

    def _gains(self, s: float) -> np.ndarray:
        """The most the ``m``-th change can move the drive on a fall, per volt of ``s`` and ``d``, for
        every ``m``, with steps of at most ``s`` (the DAC's step included).  It comes after at most
        ``m`` falls of at most ``s`` (and rises, which only raise ``h``), so the hysteresis before it
        is at least ``h_m``, where ``m`` falls of ``s`` take it; the fall gain decreasing with ``h``
        and the flow monotone, a fall of at most ``s`` from there moves the drive by at most the
        exact fall of ``s`` from ``h_m``: ``d s - (h_m - h_(m+1))``."""
        if s <= 0.0:  # no change at all: the limit, the fall gain where the hysteresis is
            return np.full(self.g.size, self.fall_gain(self.h))
        h = np.empty(self.g.size + 1)
        h[0] = self.h
        for m in range(self.g.size):
            h[m + 1] = bouc_wen_jump(h[m], -s, self.d, *self.xi)
        return 1.0 - (h[:-1] - h[1:]) / (self.d * s)

    def pull_back(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """``R_j(s)`` for every sample [m] and the drag's term in it (the module's docstring)."""
        s = s + self.lsb
        n = self.g.size
        gain = self._gains(s)
        # sample j: changes m < j act through G_(j - m); sum_m G+_(j-m) gain_m + G-_(j-m)
        gp, gn = np.maximum(self.g, 0.0), np.maximum(-self.g, 0.0)
        r = np.convolve(gp[1:], gain)[:n - 1] + np.cumsum(gn[1:])
        drag = s * self.force_term
        return s * np.concatenate([[0.0], r]) + drag, drag

    def inside(self, s: float) -> int:
        """How many samples from the detection the tip stays inside the embryo whatever the
        command with steps of at most ``s`` (the drag's law holds there; the bound looks no further)."""
        most = (s + self.lsb) * (self.pos + self.neg + self.force_term)
        out = np.nonzero(self.y_free - most <= self.surface)[0]
        return int(out[0]) if out.size else self.g.size

    def lowest_tip(self, s: float, horizon: int) -> tuple[float, float]:
        """The least the tip's largest excursion past the target over the first ``horizon``
        samples can be with steps of at most ``s`` [m], and the drag's share of the pull-back where
        it is decided (valid where ``horizon <= inside(s)``)."""
        if self.k_det is not None:
            return self._lowest_tip_moving(s, horizon)
        r, drag = self.pull_back(s)
        worst = (self.y_free - r)[:horizon]
        j = int(np.argmax(worst))
        return float(worst[j] - self.target), float(drag[j] / max(r[j] - drag[j], 1e-30))

    def moving(self, s: float, kd: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Free from the tear, with the detection at sample ``kd`` from the first free one: for every
        sample ``j``, the least ``y(t_j) - x(t_kd) - depth`` (the tip past the target that
        detection sets) any command with steps of at most ``s`` can reach [m], the tip's response
        ``D_jm`` to each change (``G_(j-m) - Gx_(kd-m)``, ``Gx`` the stage's response, nothing of it
        for ``m >= kd``) and the forces' term [m].  The most a command can pull back at ``j`` is
        ``s sum_m (max(D_jm, 0) g_m / d + max(-D_jm, 0))``, and the forces' terms on the tip at
        ``j`` and on the stage at ``kd`` add (the DAC's step is added to ``s``)."""
        se = s + self.lsb
        resp = self._toeplitz().copy()
        resp[:, :kd] -= self.gx[kd - np.arange(kd)]
        pull = se * (np.maximum(resp, 0.0) @ self._gains(se) + np.maximum(-resp, 0.0).sum(axis=1))
        forces = se * (self.force_term + self.stage_term[kd])
        return self.y_free - self.x_free[kd] - self.depth - pull - forces, resp, forces

    def _toeplitz(self) -> np.ndarray:
        """``G_(j-m)`` for every sample ``j`` and change ``m < j`` (0 elsewhere), built once."""
        if self._gjm is None:
            n = self.g.size
            lag = np.subtract.outer(np.arange(n), np.arange(n))  # j - m
            self._gjm = np.where(lag > 0, self.g[np.clip(lag, 0, n - 1)], 0.0)
        return self._gjm

    def _lowest_tip_moving(self, s: float, horizon: int) -> tuple[float, float]:
        """:meth:`lowest_tip` free from the tear: the least over the detection's sample ``kd`` (from
        the tear's to the puncture's own) of the largest of :meth:`moving` over ``kd <= j <
        horizon``, and the forces' share of the pull-back there."""
        best, share = np.inf, 0.0
        for kd in range(min(self.k_det, horizon - 1) + 1):
            least, _, forces = self.moving(s, kd)
            j = kd + int(np.argmax(least[kd:horizon]))
            if least[j] < best:
                pulled = self.y_free[j] - self.x_free[kd] - self.depth - least[j]
                best, share = float(least[j]), float(forces[j] / max(pulled - forces[j], 1e-30))
        return best, share

    def tip_lower_bound(self, s: float) -> tuple[float, float]:
        """The least tip overshoot with steps of at most ``s`` [m] (at least 0) and the drag's share."""
        horizon = self.inside(s)
        if horizon < 1:
            raise ConfigError("the tip could leave the embryo at once: the bound does not apply")
        tip, share = self.lowest_tip(s, horizon)
        return max(0.0, tip), share

    def step_lower_bound(self, tip_bound_m: float) -> tuple[float, float]:
        """The least largest step [V] that can keep the tip within ``tip_bound_m`` of the target,
        and the drag's share there.  The horizon is fixed by the bracket's top (every smaller step
        keeps the tip inside at least that long), so that the bisection is on a bound that falls
        with the step: first an estimate, then the bracket twice it (or the amplifier's range)."""
        def search(top: float, horizon: int) -> float:
            if self.lowest_tip(0.0, horizon)[0] <= tip_bound_m:
                return 0.0
            if self.lowest_tip(top, horizon)[0] > tip_bound_m:
                return top
            lo, hi = 0.0, top
            while hi - lo > 1e-4:
                mid = 0.5 * (lo + hi)
                if self.lowest_tip(mid, horizon)[0] <= tip_bound_m:
                    hi = mid
                else:
                    lo = mid
            return lo

        estimate = search(120.0, max(1, self.inside(1.0)))
        top = min(120.0, max(2.0 * estimate, 0.01))
        horizon = self.inside(top)
        if horizon < 1:
            raise ConfigError("the tip could leave the embryo at once: the bound does not apply")
        s = search(top, horizon)
        return s, self.lowest_tip(s, horizon)[1]


@functools.lru_cache(maxsize=8)
def _responses(mass, damping, ke, d, ks, cs, mn, dt, n):
    """The continuous model of the stage, the flexure and the needle, at each sample ``j`` from the
    detection (200 points a step): the L1 norms up to ``t_j`` of the tip's position and speed
    responses to a unit force impulse on it (``hq1``, ``hv1``) and their largest values
    (``hqs``, ``hvs``), and the sums over the steps before ``j`` of the largest tip position and
    speed of a one-volt step's response within each (``sy``, ``sv``)."""
    a = np.array([[0.0, 1.0, 0.0, 0.0],
                  [-(ke + ks) / mass, -(damping + cs) / mass, ks / mass, cs / mass],
                  [0.0, 0.0, 0.0, 1.0],
                  [ks / mn, cs / mn, -ks / mn, -cs / mn]])
    lam, vec = np.linalg.eig(a)
    inv = np.linalg.inv(vec)
    fine = 200
    t = np.arange(n * fine) * (dt / fine)
    e = np.exp(np.outer(t, lam))  # (time, mode)
    imp = np.real((e * (inv @ np.array([0.0, 0.0, 0.0, -1.0 / mn]))) @ vec.T)  # a unit force impulse
    c_step = inv @ np.array([0.0, ke * d / mass, 0.0, 0.0])
    stp = np.real(((e - 1.0) * (c_step / lam)) @ vec.T)  # a one-volt step: A^-1 (e^{At} - I) b

    def before(v):  # per step: [0, v_0, v_0 + v_1, ...]
        return np.concatenate([[0.0], np.cumsum(v)[:-1]])

    cells = {k: np.abs(v).reshape(n, fine) for k, v in
             (("q", imp[:, 2]), ("v", imp[:, 3]), ("x", imp[:, 0]), ("sq", stp[:, 2]), ("sv", stp[:, 3]))}
    return {"hq1": before(cells["q"].sum(axis=1)) * dt / fine, "hv1": before(cells["v"].sum(axis=1)) * dt / fine,
            "hx1": before(cells["x"].sum(axis=1)) * dt / fine,
            "hqs": np.maximum.accumulate(cells["q"].max(axis=1)), "hvs": np.maximum.accumulate(cells["v"].max(axis=1)),
            "hxs": np.maximum.accumulate(cells["x"].max(axis=1)),
            "sy": before(cells["sq"].max(axis=1)), "sv": before(cells["sv"].max(axis=1))}


def _force_term(resp: dict, drag: float, k_m: float, c_m: float, frac0: float,
                delta: float) -> tuple[np.ndarray, np.ndarray]:
    """The share of the pull-back [m per volt of step] of the forces on the tip that depend on the
    command, on the tip and on the stage: the drag ``c max(y', 0)`` and, for ``delta`` [s] after the detection, at most
    ``frac0`` of the torn membrane's ``k (y - xe) + c y'``.  Their difference between any command's
    trajectory and the free one is at most ``a(t) |dy| + b(t) |dy'|``, so with ``Y``, ``V`` the
    largest ``|dy|``, ``|dy'|`` up to ``t_j`` (a small-gain argument, componentwise):
    ``[Y, V] <= [sy, sv] + M [Y, V]``, ``M = [[Aq, Bq], [Av, Bv]]``, and the term is
    ``Aq Y + Bq V``; on the stage, through its own impulse response, ``Ax Y + Bx V``."""
    a_w, b_w = k_m * frac0 * delta, c_m * frac0 * delta
    aq, bq = a_w * resp["hqs"], drag * resp["hq1"] + b_w * resp["hqs"]
    av, bv = a_w * resp["hvs"], drag * resp["hv1"] + b_w * resp["hvs"]
    ax, bx = a_w * resp["hxs"], drag * resp["hx1"] + b_w * resp["hxs"]
    det = (1.0 - aq) * (1.0 - bv) - bq * av
    if np.any(aq >= 1.0) or np.any(bv >= 1.0) or np.any(det <= 0.0):
        raise ConfigError("the forces left on the tip are too large for the bound's small-gain term")
    y = ((1.0 - bv) * resp["sy"] + bq * resp["sv"]) / det
    v = (av * resp["sy"] + (1.0 - aq) * resp["sv"]) / det
    return aq * y + bq * v, ax * y + bx * v


def way_out_bound(spec: CampaignSpec, index: int, *, step_bound_v: float | None = None,
                  tip_bound_m: float | None = None, result: PunctureResult | None = None,
                  start: str = "detection") -> WayOutBound:
    """What no command from the detection on (``start="tear"``: from the tear's sample on) can do for
    embryo ``index`` of ``spec`` (its own mode up to there), on the simulator's plant: give exactly one
    of ``step_bound_v`` (then the least tip overshoot with steps of at most that [V] is bounded from
    below) and ``tip_bound_m`` (then the least largest step that keeps the tip within that of the
    target [m]).

    Raises
    ------
    ConfigError
        For a bad bound, a puncture with no rupture detected or none torn, or a tip that could
        leave the embryo at once.
    """
    if (step_bound_v is None) == (tip_bound_m is None):
        raise ConfigError("give exactly one of step_bound_v and tip_bound_m")
    if step_bound_v is not None and not (0.0 < step_bound_v <= 120.0):
        raise ConfigError(f"step bound = {step_bound_v!r} V is out of range (valid: 0 < step <= 120 V)")
    if tip_bound_m is not None and not (0.0 <= tip_bound_m <= 1e-4):
        raise ConfigError(f"tip bound = {tip_bound_m!r} m is out of range (valid: 0..1e-4 m)")
    if not (0 <= index < spec.embryos):
        raise ConfigError(f"embryo index = {index!r} is out of range (valid: 0..{spec.embryos - 1})")
    if result is None:
        result = puncture_of(spec, index)
    b = _bound_for(spec, index, result, start)
    tip_lb = step_lb = None
    if step_bound_v is not None:
        tip_lb, share = b.tip_lower_bound(step_bound_v)
    else:
        step_lb, share = b.step_lower_bound(tip_bound_m)
    return WayOutBound(step_bound_v, tip_lb, tip_bound_m, step_lb, float(np.max(b.y_free) - b.target), b.h,
                       float(b.fall_gain(b.h)), share, b.target, b.dt, b.t0)


def _bound_for(spec: CampaignSpec, index: int, result: PunctureResult, start: str = "detection") -> _Bound:
    """The bound's parts for one puncture, over the oracle's horizon (the positioning time and twice
    the settling time)."""
    check_start(start)
    settings = spec.settings(result.sensor)
    dt = result.run.dt
    n = int(round(settings.position_time_s / dt)) + int(round(2 * settings.settle_time_s / dt))
    return _Bound(spec, index, result, n, start)


def bound_study(spec: CampaignSpec, *, step_bound_v: float = 0.5, embryos: int | None = None,
                against: str = "position", start: str = "detection") -> dict:
    """The lower bounds beside the modes' own way out for the first ``embryos`` of a row, for commands
    free from the detection on (``start="tear"``: from the tear's sample on).

    For each embryo: ``spec``'s mode's and ``against``'s tip overshoot and largest way-out step;
    the least tip any command with steps of at most ``step_bound_v`` can reach (a bound from
    below), and with steps no larger than the mode's own largest (``own_step_tip_lower_bound_um``:
    how near the mode's way out is to the best its steps allow); and the least largest step any
    command needs to keep the tip within ``against``'s.

    Returns
    -------
    dict
        ``rows`` (um, V; ``not_bounded`` says why where the bound's assumptions do not hold:
        no rupture detected, or none torn) and ``summary``: the target depth and approach speed
        studied and, over the bounded embryos, the mean tips (the mode, ``against``, the bound at
        the step bound and at the mode's own steps), whether the bound's mean exceeds ``against``'s
        (``against_unbeatable``: then no command with such steps overshoots less on average than
        ``against``), how many embryos' bounds exceed ``against``'s own tip, and the least steps'
        median, largest and counts above 0.5, 1 and 2 V.
    """
    from .campaign import run_campaign
    from .supervisor import MODES
    if against not in MODES:
        raise ConfigError(f"--against = {against!r} is not valid (valid: {', '.join(MODES)})")
    if not (0.0 < step_bound_v <= 120.0):
        raise ConfigError(f"--step-v = {step_bound_v!r} is out of range (valid: 0 < step <= 120 V)")
    check_start(start)
    resolved = spec.resolve()  # each file read once, for both campaigns and the summary
    n = spec.embryos if embryos is None else int(embryos)
    if not (1 <= n <= spec.embryos):
        raise ConfigError(f"embryos = {embryos!r} is out of range (valid: 1..{spec.embryos})")
    mine = run_campaign(replace(spec, embryos=n), resolved=resolved)["results"]
    theirs = run_campaign(replace(spec, embryos=n, mode=against), resolved=resolved)["results"]
    rows = []
    for i, (r, q) in enumerate(zip(mine, theirs)):
        row = {"embryo": i, "stage": r.embryo.stage, "outcome": r.outcome,
               f"{spec.mode}_tip_um": _um(r.metrics["tip_overshoot_m"]),
               f"{spec.mode}_step_v": r.metrics["way_out_voltage_step_v"],
               f"{against}_tip_um": _um(q.metrics["tip_overshoot_m"]),
               f"{against}_step_v": q.metrics["way_out_voltage_step_v"],
               "tip_lower_bound_um": None, "own_step_tip_lower_bound_um": None, "step_lower_bound_v": None,
               "free_peak_um": None, "not_bounded": None}
        if r.metrics["target_m"] is None or q.metrics["tip_overshoot_m"] is None:
            row["not_bounded"] = "no rupture detected"
        else:
            try:
                b = _bound_for(spec, i, r, start)
                tip_lb, _ = b.tip_lower_bound(step_bound_v)
                own_lb, _ = b.tip_lower_bound(r.metrics["way_out_voltage_step_v"])
                step_lb, _ = b.step_lower_bound(q.metrics["tip_overshoot_m"])
            except ConfigError as e:  # the bound's assumptions do not hold for this puncture
                row["not_bounded"] = str(e)
            else:
                row.update(tip_lower_bound_um=tip_lb * 1e6, own_step_tip_lower_bound_um=own_lb * 1e6,
                           step_lower_bound_v=step_lb,
                           free_peak_um=(float(np.max(b.y_free)) - b.target) * 1e6)
        rows.append(row)
    done = [r for r in rows if r["tip_lower_bound_um"] is not None]

    def col(key):
        return np.array([r[key] for r in done], float)

    if not done:
        raise ConfigError(f"none of the {n} punctures can be bounded: {rows[0]['not_bounded']}")
    lb, theirs_tip, steps = col("tip_lower_bound_um"), col(f"{against}_tip_um"), col("step_lower_bound_v")
    summary = {"embryos": n, "bounded": len(done), "mode": spec.mode, "against": against,
               "conditions": spec.conditions,
               **options_summary(spec.settings(resolved[2]), only=("target_depth_m", "approach_speed_m_per_s")),
               "sensor_file": spec.sensor_file,
               "step_bound_v": step_bound_v, "free_from": start,
               f"mean_{spec.mode}_tip_um": float(np.mean(col(f"{spec.mode}_tip_um"))),
               f"mean_{against}_tip_um": float(np.mean(theirs_tip)),
               "mean_tip_lower_bound_um": float(np.mean(lb)),
               "mean_own_step_tip_lower_bound_um": float(np.mean(col("own_step_tip_lower_bound_um"))),
               "against_unbeatable": bool(np.mean(lb) > np.mean(theirs_tip)),
               "embryos_bound_past_against": int(np.sum(lb > theirs_tip)),
               "median_step_lower_bound_v": float(np.median(steps)),
               "largest_step_lower_bound_v": float(np.max(steps)),
               "step_lower_bound_over_0_5_v": int(np.sum(steps > 0.5)),
               "step_lower_bound_over_1_v": int(np.sum(steps > 1.0)),
               "step_lower_bound_over_2_v": int(np.sum(steps > 2.0))}
    return {"summary": summary, "rows": rows}


def _um(v: float | None) -> float | None:
    return None if v is None else v * 1e6


__all__ = ["WayOutBound", "bound_study", "way_out_bound"]
