"""Time-delay estimation (TDE) shared by the chapter 5 and 6 controllers.

The simplified model (5.5)::

    x'' = (kd/m) u - (b/m) x' - (k/m) x + dP,    dP = -(k/m) h + tau_d / m

TDE takes the lumped term of ``L`` samples ago as today's (5.15).  In a
sampled loop the pair that belongs together is the state at a sample and the
input held over the period that *ended* there, so the instant estimate formed
at sample ``k`` is::

    dP_k = a_k - (kd/m) u_(k-1) + (b/m) v_k + (k/m) x_k          (model-based)
    N_k  = u_(k-1) - mb a_k                                       (model-free: mb x'' + N = u)

and the estimate used is ``dP_(k-L)``.  ``L`` counts as the book's (6.4)
``dP_hat(t) = dP(t - L)`` does, in whole samples:

* ``L = 1`` is the book's TDE at its minimum delay, one sampling period.  Both
  ``dP`` and ``N`` are continuous across a sample (the jumps of ``x''`` and
  ``u`` cancel, up to the hysteresis), so ``dP(t - L)`` is ``dP_(k-1)``.
  Measured with it, the model-free laws' TDE error is about three times the
  model-based ones' (Table 6.2, sim: 12.5 against 4.4 mV RMS), as the book's
  "10 mV" against "3 mV": the model-free laws also miss the one-sample change
  of the state terms ``b x' + k x``, which the model-based laws compute.
* ``L = 0`` (our default) is the lumped term at this sample itself, from the
  left limits at ``t_k``: the state now and the input held over the period
  that ended now, both known when the step runs.  It is the ``L -> 0`` limit
  of (6.4) that a zero-order-hold loop can still evaluate (``u(t)`` itself is
  what the step computes).  Only the change over the coming period is left to
  the TDE error, half the book's; and the model-based and model-free laws at
  ``mb = m/(kd)`` are then one law (their model terms cancel).

Where the state ``x, x', x''`` comes from (``derivatives``):

* ``"red"`` (default): the robust exact differentiator on the *model
  residual*.  The controller runs its nominal model of chapter 3 -- the linear
  part ``m x'' + b x' + k x = k (d u - h)`` (exact ZOH) with the Bouc-Wen
  hysteresis ``h`` driven by the inputs it applied -- and differentiates only
  ``r = y - x_model``; the state is the model's plus the residual's.  In a
  zero-order-hold loop the measured position has a kink in its acceleration
  at every sample (``(kd/m) du`` from the input, about half as much again
  from the hysteresis jump), so ``xPRIME3`` has no useful bound and the RED on
  ``y`` itself (its Lipschitz assumption broken) lags the acceleration by many
  samples; measured, that closes a TDE loop that diverges for every Lipschitz
  constant tried.  The residual carries only what the model lacks
  (disturbance, model error), which is what the RED is for.  The control law
  is still the chapter 5/6 law on the simplified model (5.5); the instant
  TDE estimate is the model's lumped term plus the residual's forcing.
* ``"red-linear"``: the same with the linear model only (the hysteresis left
  in the residual), for controllers built without a hysteresis model.
* ``"red-raw"``: the RED on the measurement itself, literally as in the book
  (kept for comparison; it diverges in closed loop).
* ``"exact"``: the simulator's true state (simulation only, clearly labelled).

The hysteresis model in the law (``hysteresis_model``; ours, off by default).
The book's model-based laws (5.16), (6.5) leave the hysteresis ``h`` in the
lumped term ``dP = -(k/m) h + tau_d/m``, which the TDE takes from the past.
But a Bouc-Wen hysteresis answers a voltage step at once: it takes the share
``g = (dh/du)/d = xi1 - (xi2 sign(du) h + xi3 |h|)/d`` of it, from 0 at
saturation to 0.88 just after a reversal (nominal model), so for a few hundred
milliseconds after every turn of the reference the plant's input gain is a
fraction of the ``kd`` the law divides by, and the TDE, one sample late, makes
up the difference sample after sample.  With the option the lumped term is
split, ``dP = -(k/m) h_model + R``: the TDE delays only the residual ``R``,
and the hysteresis is the model's at this sample plus the exact jump of the
step the *reference's own* step needs: the law is solved for the step ``inc``
that moves ``u - h/d`` by the reference's ``vd dt / d``, to first order
``(vd dt / d) / (1 - g)`` (``g`` at most :data:`HYSTERESIS_SHARE_MAX`), and
adds ``inc - vd dt / d`` to the book's output.  This is an inverse-hysteresis
feedforward on the reference, as chapter 4's, with the book's TDE feedback on
top: the feedback's own steps are the book's, and the hysteresis' share of
them is left to the TDE.  It is symmetric in the sign of the law's steps, so
it does not rectify a sliding-mode law's chatter: measured, the earlier form
(the law's whole step solved for where it went the reference's way, the
book's step otherwise) cost MB-FNTSM, whose manifold runs at the sampling
bound, its lead in Table 5.1 (1.48e-5 against FONTSM-TDE's 1.22e-5 um), and
counting the share of the law's steps of both signs set it chattering under
``hil`` (40 V RMS steps).  The estimate logged as ``lumped_hat`` is the lumped
term the law used (with the jump of the feedforward's step), so
:func:`tde_error_v` measures the whole estimate.

With a measurement delay of ``D`` samples the RED's estimate refers to
``t_(k-D)``; it is carried to ``t_k`` by its Taylor terms (and the model part
by the model), so the pairing above holds at the current sample.

Parameter layout of every TDE kernel (after the shared model block of
:mod:`~cellpuncture.control.base`)::

    p[12]      derivative source: 0 RED on the model residual, 1 exact (simulation only),
               2 RED on the measurement, 3 RED on the linear model's residual
    p[13]      RED order n (2 or 3)
    p[14]      TDE delay L [samples], 0..7 (the estimate used is dP_(k-L))
    p[15]      mb [V s^2/m], the inertia of the model-free variants
    p[16]      measurement delay D [samples], 0..4
    p[17:23]   RED gains (red_gains(n, Lipschitz))
    p[23]      the hysteresis model in the law: the largest share g it counts, 0 for off
    p[24:]     the controller's own gains

State layout::

    s[0:12]    RED (prediction and corrected estimate)
    s[12:20]   applied outputs u_(k-1), u_(k-2), ... (shift register)
    s[20:28]   instant lumped estimates, newest first (shift register)
    s[28:42]   nominal model: step of the cached ZOH, its 6 entries, x' now, x now .. 4 samples
               ago, the model's hysteresis
    s[42]      a known external force on the stage [N], written by the caller before each step
               (the measured flexure force during a puncture; 0 otherwise)
    s[43:]     the controller's own state
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..core.errors import ConfigError
from ..estimation.red import red_gains, red_update
from ..plant.piezo_stage import bouc_wen_jump
from ..plant.catalogue import PlantConfig
from .base import N_MODEL, model_array

P_DERIV, P_ORDER, P_L, P_MB, P_DELAY, P_RED = range(N_MODEL, N_MODEL + 6)
P_HYS = P_RED + 6
P_OWN = P_HYS + 1
S_RED, S_U, S_TDE, S_M, S_FEXT, S_OWN = 0, 12, 20, 28, 42, 43
N_HIST = 8
MAX_L = 8
MAX_DELAY = 4

HYSTERESIS_SHARE_MAX = 0.9
"""With ``hysteresis_model``, the largest share of the feedforward's voltage step the model-based
laws let the hysteresis take (the nominal model's own largest, just after a reversal from saturation, is
0.88); stored in ``p[P_HYS]``, 0 there for off."""

TDE_SIGNALS = ("s", "lumped_hat", "u_tde", "u_smc", "x_hat", "v_hat", "a_hat")


DERIVATIVE_SOURCES = {"red": 0.0, "exact": 1.0, "red-raw": 2.0, "red-linear": 3.0}


@dataclass(frozen=True)
class TDEOptions:
    """How a TDE controller gets its state and its delayed term.

    Attributes
    ----------
    derivatives : str
        ``"red"`` (the robust exact differentiator on the residual of the
        nominal model with hysteresis), ``"red-linear"`` (of its linear part),
        ``"red-raw"`` (on the measurement itself) or ``"exact"`` (the
        simulator's true state; simulation only).
    lipschitz : float
        RED Lipschitz constant ``L >= |r'''|`` of the differentiated signal [m/s^3].
    red_order : int
        RED order (2 gives x, x', x''; 3 adds x''' and smooths x'').
    tde_delay : int
        ``L`` of (5.15)/(6.4) in whole samples, 0..7: 0 the lumped term at this
        sample (ours, the default), 1 the book's minimum, one sampling period
        (see the module docstring).
    measurement_delay : int
        Samples of delay between the stage and the measurement the controller
        receives (0..4); the state is carried forward by as many samples.
    hysteresis_model : bool
        Model-based laws with the ``red`` state only: take the nominal model's
        hysteresis out of the lumped term, so that the TDE estimates only the
        residual, and add an inverse-hysteresis feedforward of the reference's own
        step (see "The hysteresis model in the law" in the module docstring).
        Off (default): the book's laws, the hysteresis in the lumped term.
    """

    derivatives: str = "red"
    lipschitz: float = 0.05
    red_order: int = 2
    tde_delay: int = 0
    measurement_delay: int = 0
    hysteresis_model: bool = False

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid field."""
        if self.derivatives not in DERIVATIVE_SOURCES:
            raise ConfigError(f"derivatives = {self.derivatives!r} is not valid "
                              f"(valid: {', '.join(DERIVATIVE_SOURCES)})")
        if self.red_order not in (2, 3):
            raise ConfigError(f"red_order = {self.red_order!r} is out of range (valid: 2, 3)")
        red_gains(self.red_order, self.lipschitz)
        if not (0 <= int(self.tde_delay) < MAX_L) or int(self.tde_delay) != self.tde_delay:
            raise ConfigError(f"tde_delay = {self.tde_delay!r} is out of range "
                              f"(valid: integer 0..{MAX_L - 1})")
        if self.hysteresis_model and self.derivatives != "red":
            raise ConfigError(f"hysteresis_model needs derivatives = 'red' (the state from the nominal "
                              f"model with hysteresis), not {self.derivatives!r}")
        if (not (0 <= int(self.measurement_delay) <= MAX_DELAY)
                or int(self.measurement_delay) != self.measurement_delay):
            raise ConfigError(f"measurement_delay = {self.measurement_delay!r} is out of range "
                              f"(valid: integer 0..{MAX_DELAY})")


def tde_params(model: PlantConfig, opts: TDEOptions, mb: float) -> np.ndarray:
    """The shared leading parameters ``p[0:P_OWN]`` of a TDE kernel."""
    opts.validate()
    k = np.zeros(6)
    g = red_gains(opts.red_order, opts.lipschitz)
    k[: g.size] = g
    return np.concatenate([model_array(model, velocity_filter_s=0.0),
                           [DERIVATIVE_SOURCES[opts.derivatives], float(opts.red_order),
                            float(opts.tde_delay), float(mb), float(opts.measurement_delay)], k,
                           [HYSTERESIS_SHARE_MAX if opts.hysteresis_model else 0.0]])


def tde_initial_state(p: np.ndarray, own: np.ndarray, x0: float, u0: float) -> np.ndarray:
    """State for a bumpless start at rest at ``x0`` [m] under ``u0`` [V]."""
    s = np.zeros(S_OWN + own.size)
    n = int(p[P_ORDER])
    s[S_U:S_U + N_HIST] = u0
    m, ke, d = p[0], p[2], p[3]
    if p[P_DERIV] == 3.0:
        # the linear model at rest under u0 (x = d u0), the residual (-h0 at rest) in the RED
        s[S_M + 8:S_M + 13] = d * u0
        s[S_RED] = s[S_RED + n + 1] = x0 - d * u0
    elif p[P_DERIV] == 0.0:
        # the full model at rest under u0 after a slow ramp from 0 V (the virgin curve)
        h0 = bouc_wen_jump(0.0, max(u0, 0.0), d, p[4], p[5], p[6])
        s[S_M + 13] = h0
        s[S_M + 8:S_M + 13] = d * u0 - h0
        s[S_RED] = s[S_RED + n + 1] = x0 - (d * u0 - h0)
    else:
        s[S_RED] = s[S_RED + n + 1] = x0
    # the lumped term at rest: model-based dP = (k/m) x0 - (kd/m) u0; model-free N = u0;
    # with the hysteresis taken out of the TDE, its residual R = dP + (k/m) h_model
    s[S_TDE:S_TDE + MAX_L] = (ke / m) * x0 - (ke * d / m) * u0
    if p[P_HYS] > 0.0:  # (only with the red state: TDEOptions.validate)
        s[S_TDE:S_TDE + MAX_L] += (ke / m) * s[S_M + 13]
    s[S_OWN:] = own
    return s


def init_model_free(s: np.ndarray, u0: float) -> None:
    """Overwrite the instant estimates with the model-free value at rest (``N = u0``)."""
    s[S_TDE:S_TDE + MAX_L] = u0


@nb.njit(cache=True, nogil=True, error_model="numpy")
def zoh2(m, b, k, dt):
    """Exact ZOH of ``m x'' + b x' + k x = F``: ``(phi00, phi01, phi10, phi11, g0, g1)`` per unit force."""
    mu = -0.5 * b / m
    w2 = k / m - mu * mu
    if w2 > 1e-12 * (k / m):
        w = np.sqrt(w2)
        c = np.cos(w * dt)
        sn = np.sin(w * dt) / w
    elif w2 < -1e-12 * (k / m):
        w = np.sqrt(-w2)
        c = np.cosh(w * dt)
        sn = np.sinh(w * dt) / w
    else:
        c = 1.0
        sn = dt
    ex = np.exp(mu * dt)
    p00 = ex * (c - mu * sn)
    p01 = ex * sn
    p10 = -ex * sn * k / m
    p11 = ex * (c + (-b / m - mu) * sn)
    g0 = -(b * p01 + m * (p11 - 1.0)) / (k * m)
    g1 = p01 / m
    return p00, p01, p10, p11, g0, g1


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def tde_state(p, s, y, tr, dt):
    """The state ``(x, x', x'')`` at this sample used by the law (see the module docstring)."""
    mode = p[P_DERIV]
    if mode == 1.0:
        return tr[0], tr[1], tr[2]
    m, b, k = p[0], p[1], p[2]
    kd = p[2] * p[3]
    n = int(p[P_ORDER])
    dl = int(p[P_DELAY])
    xm = 0.0
    vm = 0.0
    am = 0.0
    r = y
    if mode == 0.0 or mode == 3.0:
        if s[S_M] != dt:  # (re)build the cached ZOH of the nominal model for this step
            q = zoh2(m, b, k, dt)
            for i in range(6):
                s[S_M + 1 + i] = q[i]
            s[S_M] = dt
        # advance the model to now with the input held over the last period
        f = kd * s[S_U] - s[S_FEXT]
        if mode == 0.0:
            s[S_M + 13] = bouc_wen_jump(s[S_M + 13], s[S_U] - s[S_U + 1], p[3], p[4], p[5], p[6])
            f -= k * s[S_M + 13]
        x0 = s[S_M + 8]
        v0 = s[S_M + 7]
        xm = s[S_M + 1] * x0 + s[S_M + 2] * v0 + s[S_M + 5] * f
        vm = s[S_M + 3] * x0 + s[S_M + 4] * v0 + s[S_M + 6] * f
        for i in range(4, 0, -1):
            s[S_M + 8 + i] = s[S_M + 8 + i - 1]
        s[S_M + 8] = xm
        s[S_M + 7] = vm
        am = (f - b * vm - k * xm) / m
        r = y - s[S_M + 8 + dl]  # residual at the measurement's time
    red_update(s, S_RED, n, r, p, P_RED, dt)
    if dl == 0:
        rx, rv, ra = s[S_RED + n + 1], s[S_RED + n + 2], s[S_RED + n + 3]
    else:
        # the RED's prediction is one step ahead; further steps by its Taylor terms
        rx, rv, ra = s[S_RED], s[S_RED + 1], s[S_RED + 2]
        j3 = s[S_RED + 3] if n >= 3 else 0.0
        for _ in range(dl - 1):
            rx = rx + dt * rv + 0.5 * dt * dt * ra
            rv = rv + dt * ra + 0.5 * dt * dt * j3
            ra = ra + dt * j3
    return xm + rx, vm + rv, am + ra


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def tde_push(p, s, inst):
    """Store this sample's instant estimate; return the one of ``L`` samples ago."""
    for i in range(MAX_L - 1, 0, -1):
        s[S_TDE + i] = s[S_TDE + i - 1]
    s[S_TDE] = inst
    return s[S_TDE + int(p[P_L])]


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def u_paired(p, s):
    """The applied input that the state at this sample responds to: ``u_(k-1)``."""
    return s[S_U]


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def tde_law(p, s, a_cmd, xh, vh, ah, vd, dt, model_free):
    """The delayed estimate and the two parts of the output for a commanded acceleration.

    Model-based (5.16)/(6.5): ``u = (m a_cmd + b x' + k x)/kd - (m/kd) dP_hat``;
    model-free (5.39)/Jin's: ``u = mb a_cmd + N_hat``.  Returns ``(estimate, u_tde, u_smc)``.
    ``vd`` [m/s], the reference's velocity, and ``dt`` [s], the step, are used only with the
    hysteresis model in the law (:func:`_tde_law_hysteresis`), whose inverse-hysteresis
    feedforward takes the reference's own step of the input, ``vd dt / d``.
    """
    up = u_paired(p, s)
    if model_free:
        mb = p[P_MB]
        est = tde_push(p, s, up - mb * ah)
        return est, est, mb * a_cmd
    if p[P_HYS] > 0.0:  # (only with the red state: TDEOptions.validate)
        return _tde_law_hysteresis(p, s, a_cmd, xh, vh, ah, vd, dt, up)
    m, b, k = p[0], p[1], p[2]
    kd = p[2] * p[3]
    est = tde_push(p, s, ah - (kd / m) * up + (b / m) * vh + (k / m) * xh)
    return est, -(m / kd) * est, (m * a_cmd + b * vh + k * xh) / kd


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _tde_law_hysteresis(p, s, a_cmd, xh, vh, ah, vd, dt, up):
    """The model-based law with the hysteresis model's part of the lumped term taken out of the TDE.

    The lumped term is split into the model's hysteresis and a residual,
    ``dP = -(k/m) h_model + R``.  The TDE delays only ``R``; the hysteresis is the
    model's own at this sample plus the exact jump of the step ``inc`` that the
    reference's own step needs: ``inc - (h(inc) - h_model)/d = vd dt / d`` (the step of
    the nominal input ``x_d / d`` over this period, the stiffness term of the inverse of
    (5.5), which dominates the others at these speeds by orders of magnitude), solved
    by Newton from ``inc = (vd dt / d) / (1 - g)`` with ``g = (dh/du)/d``
    (:func:`hysteresis_slope`), up to 0.88 just after a reversal (nominal model).  The
    output is the book's with the hysteresis at ``h(inc)`` instead of ``h_model``,
    i.e. the book's step plus ``inc - vd dt / d``: an inverse-hysteresis feedforward on
    the reference (as chapter 4's), the feedback's own steps left as the book's.  The
    estimate returned is the lumped term the law used; the hysteresis' share of the
    feedback's steps is left to the TDE, as in the book's law.
    """
    m, b, k = p[0], p[1], p[2]
    d = p[3]
    kd = k * d
    hm = s[S_M + 13]
    r_hat = tde_push(p, s, ah - (kd / m) * up + (b / m) * vh + (k / m) * (xh + hm))
    dur = vd * dt / d
    # solve inc - (h(inc) - hm)/d = dur with the exact Bouc-Wen jump h(inc); the left side
    # grows monotonically with inc, its slope 1 - g in [1 - HYSTERESIS_SHARE_MAX, 1]
    inc = dur / (1.0 - _capped_share(p, hm, dur))
    for _ in range(3):
        hn = bouc_wen_jump(hm, inc, d, p[4], p[5], p[6])
        inc -= (inc - (hn - hm) / d - dur) / (1.0 - _capped_share(p, hn, inc))
    est = r_hat - (k / m) * bouc_wen_jump(hm, inc, d, p[4], p[5], p[6])
    return est, -(m / kd) * est, (m * a_cmd + b * vh + k * xh) / kd


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _capped_share(p, h, du):
    """:func:`hysteresis_slope` of the controller's model, at most ``p[P_HYS]``."""
    g = hysteresis_slope(h, du, p[3], p[4], p[5], p[6])
    return p[P_HYS] if g > p[P_HYS] else g


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def hysteresis_slope(h, du, d, xi1, xi2, xi3):
    """The share of a voltage step ``du`` that the Bouc-Wen hysteresis at ``h`` [m] takes up:
    ``(dh/du) / d`` in the direction of ``du`` (0 at saturation in that direction, up to
    ``xi1 + (xi2 - xi3) |h| / d`` just after a reversal)."""
    sig = 1.0 if du >= 0.0 else -1.0
    ah = h if h >= 0.0 else -h
    return xi1 - (sig * xi2 * h + xi3 * ah) / d


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def tde_signals(sig, sl, est, u_tde, u_smc, xh, vh, ah):
    """Write :data:`TDE_SIGNALS` in order."""
    sig[0] = sl
    sig[1] = est
    sig[2] = u_tde
    sig[3] = u_smc
    sig[4] = xh
    sig[5] = vh
    sig[6] = ah


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def record_output(s, u):
    """Shift the applied-output history and store ``u`` (already within the limits)."""
    for i in range(N_HIST - 1, 0, -1):
        s[S_U + i] = s[S_U + i - 1]
    s[S_U] = u


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def sig_power(x, a):
    """``sig(x)^a = |x|^a sign(x)``."""
    if x > 0.0:
        return x ** a
    if x < 0.0:
        return -((-x) ** a)
    return 0.0


def tde_error_v(run_signals: dict, plant: PlantConfig, model: PlantConfig, *, model_free: bool,
                mb: float, du: np.ndarray | None = None, fd: np.ndarray | None = None) -> np.ndarray:
    """TDE error of a logged run, in volts at the amplifier input, per sample [V].

    The true lumped term in force over step ``k`` (after the hysteresis jump
    of that step) in the controller's own frame, minus the estimate it used:
    ``(m/kd) (dP_true - dP_hat)`` for the model-based laws and
    ``N_true - N_hat`` for the model-free ones.  The last sample is NaN.
    ``du`` [V] and ``fd`` [N] are the run's disturbance, if it had one.
    """
    x, v, u, h = (np.asarray(run_signals[k]) for k in ("x", "v", "u", "h"))
    st = plant.stage
    h_after = np.append(h[1:], np.nan)
    u_p = u if du is None else u + du
    f_d = 0.0 if fd is None else fd
    a_true = (st.stiffness_n_per_m * (st.d_m_per_v * u_p - h_after) + f_d - st.damping_ns_per_m * v
              - st.stiffness_n_per_m * x) / st.mass_kg
    est = np.asarray(run_signals["lumped_hat"])
    if model_free:
        return u - mb * a_true - est
    m0, b0, k0, d0 = (model.stage.mass_kg, model.stage.damping_ns_per_m,
                      model.stage.stiffness_n_per_m, model.stage.d_m_per_v)
    dp_true = a_true - (k0 * d0 / m0) * u + (b0 / m0) * v + (k0 / m0) * x
    return (m0 / (k0 * d0)) * (dp_true - est)
