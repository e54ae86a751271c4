"""The tuned gains of the chapter-4 controllers: the one place they are kept.

The book gives no gains for chapter 4.  Ours come from one design rule applied
to both feedbacks on the default nominal model (``book-ch3-lightly-damped``):
place the closed-loop poles at the same bandwidth ``DESIGN_BANDWIDTH_HZ``.

* PID on ``ke d / (M s^2 + C s + ke)``: characteristic polynomial
  ``M s^3 + (C + ke d Kd) s^2 + ke (1 + d Kp) s + ke d Ki`` set to
  ``M (s + w)^3``.
* PISMC: ``Lambda = w``; the sliding variable obeys
  ``Mb s' + (Cb + Kp) s + Ki int(s) = E`` which is set to a double pole at ``w``;
  the robust gain ``Kr`` is chosen above the largest lumped uncertainty it
  must reject, the hysteresis ``h/d`` (``xi1/(xi2+xi3)`` = 7.5 V), as the
  proof requires (``Kr >= |E|``), with a boundary layer ``phi``.

Units are SI: error in metres, output in volts.  The README ("Tuning the
chapter-4 gains") gives the reasoning and the measured effect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..plant.catalogue import BOOK_CH3_LIGHTLY_DAMPED
from ..plant.piezo_stage import PiezoStageParams

DESIGN_BANDWIDTH_HZ = 150.0
"""Closed-loop pole location of both feedback designs [Hz]."""

ROBUST_GAIN_V = 8.0
"""PISMC robust gain Kr [V]: above the hysteresis bound xi1/(xi2+xi3) = 7.5 V."""

BOUNDARY_LAYER_M_PER_S = 3e-4
"""PISMC saturation boundary layer phi [m/s]."""


@dataclass(frozen=True)
class PIDGains:
    """PID gains.

    Attributes
    ----------
    kp : float
        Proportional gain [V/m].
    ki : float
        Integral gain [V/(m s)].
    kd : float
        Derivative gain [V s/m].
    velocity_filter_s : float
        Time constant of the measured-velocity filter [s] (0: backward difference).
    """

    kp: float
    ki: float
    kd: float
    velocity_filter_s: float = 0.0


@dataclass(frozen=True)
class PISMCGains:
    """PISMC gains.

    Attributes
    ----------
    lam : float
        Sliding-surface slope Lambda [1/s].
    kp : float
        Proportional gain on s [V s/m].
    ki : float
        Integral gain on s [V/m].
    kr : float
        Robust (switching) gain [V].
    phi : float
        Boundary layer of the saturation [m/s].
    velocity_filter_s : float
        Time constant of the measured-velocity filter [s].
    """

    lam: float
    kp: float
    ki: float
    kr: float
    phi: float
    velocity_filter_s: float = 0.0


def pid_gains_for_bandwidth(stage: PiezoStageParams, bandwidth_hz: float) -> PIDGains:
    """PID gains placing a triple closed-loop pole at ``-2 pi bandwidth_hz``."""
    m, c, k, d = stage.mass_kg, stage.damping_ns_per_m, stage.stiffness_n_per_m, stage.d_m_per_v
    w = 2 * math.pi * bandwidth_hz
    return PIDGains(kp=(3 * m * w * w / k - 1) / d, ki=m * w ** 3 / (k * d), kd=(3 * m * w - c) / (k * d))


def pismc_gains_for_bandwidth(stage: PiezoStageParams, bandwidth_hz: float, *, kr: float,
                              phi: float) -> PISMCGains:
    """PISMC gains: ``Lambda = w`` and a double pole of the sliding dynamics at ``-w``."""
    kd_ = stage.stiffness_n_per_m * stage.d_m_per_v
    mb, cb = stage.mass_kg / kd_, stage.damping_ns_per_m / kd_
    w = 2 * math.pi * bandwidth_hz
    return PISMCGains(lam=w, kp=2 * mb * w - cb, ki=mb * w * w, kr=kr, phi=phi)


PID_DEFAULT = pid_gains_for_bandwidth(BOOK_CH3_LIGHTLY_DAMPED, DESIGN_BANDWIDTH_HZ)
"""Gains of ``pid`` and ``ff-pid`` (Kp 5.2e6 V/m, Ki 2.0e9 V/(m s), Kd 6.5e3 V s/m)."""

PISMC_DEFAULT = pismc_gains_for_bandwidth(BOOK_CH3_LIGHTLY_DAMPED, DESIGN_BANDWIDTH_HZ,
                                          kr=ROBUST_GAIN_V, phi=BOUNDARY_LAYER_M_PER_S)
"""Gains of ``pismc`` and ``ff-pismc`` (Lambda 942 /s, Kp 4.3e3 V s/m, Ki 2.1e6 V/m, Kr 8 V)."""


# --- chapters 5 and 6: the TDE controllers -------------------------------------------------

def ntsm_floor_m(dt_s: float, p: float = 10.0, alpha: float = 0.7) -> float:
    """The ``|e|`` [m] below which the manifold's gain on ``e'``, ``p alpha |e|^(alpha-1)``, would
    pass ``1/dt``, the bound of a sampled first-order loop that also sets ``k1``: ``(p alpha dt)^(1/(1-alpha))``.

    Below it the gain would grow without bound as ``e -> 0`` and a 0.1 ms loop answers each zero
    crossing with a spike (measured: 0.4 nm spikes on a 0.02 nm RMSE at a floor of 1e-12 m).
    3.0e-11 m at 0.1 ms, 6.6e-8 m at 1 ms with the default ``p, alpha``.
    """
    return (p * alpha * dt_s) ** (1.0 / (1.0 - alpha))


@dataclass(frozen=True)
class FONTSMGains:
    """Gains of the FONTSM family (chapter 5), SI units with ``e = x - xd`` in metres.

    Attributes
    ----------
    alpha : float
        Exponent of ``sig(e)^alpha`` in the manifold, in (0, 1).
    beta : float
        Exponent of the fast-TSM reaching term, in (0, 1).
    lam : float
        Fractional order ``lam`` of the law (the manifold has ``lam - 1``), in (0, 1).
    p : float
        Manifold gain [m^(1-alpha) s^(lam-2)]; the book's 4e-6 is not in SI units
        and, tried in SI, leaves 0.04 um of drift (see the README).
    k1 : float
        Linear reaching gain [1/s] (the book's -2e4 in its sign convention; ours is
        limited to ``1/dt`` at 0.1 ms).
    k2 : float
        Power reaching gain [m^(1-beta) s^(beta-2)].
    memory : int
        Grünwald–Letnikov memory [samples].
    e_floor_m : float
        Floor of ``|e|`` in the integer-order derivative ``alpha |e|^(alpha-1) e'`` [m]; the
        presets put it where that term's gain on ``e'`` reaches the sampling bound
        (:func:`ntsm_floor_m`).
    mb_scale : float
        ``mb`` of the model-free variants as a fraction of the nominal ``m/(k d)``.
    """

    alpha: float = 0.7
    beta: float = 0.9
    lam: float = 0.9
    p: float = 10.0
    k1: float = 1e4
    k2: float = 0.05
    memory: int = 256
    e_floor_m: float = ntsm_floor_m(1e-4)
    mb_scale: float = 1.0


@dataclass(frozen=True)
class FPIDGains:
    """Gains of the FPID family (chapter 6, Table 6.1), SI units with ``e = xd - x`` in metres.

    Attributes
    ----------
    beta : float
        Reaching gain [m^(1-rho) s^(rho-2)].
    rho : float
        Reaching exponent, in (0, 1).
    kp : float
        KP [1/s].
    ki : float
        KI [1/s^2].
    mb_scale : float
        ``mb`` of the model-free variants as a fraction of the nominal ``m/(k d)``.
    """

    beta: float = 13.0
    rho: float = 0.6
    kp: float = 200.0
    ki: float = 1e5
    mb_scale: float = 1.0


FONTSM_DEFAULT = FONTSMGains()
"""Our gains for chapter 5: the book's alpha, beta, lam, k2; p = 10 and k1 = 1e4 (README)."""

FPID_DEFAULT = FPIDGains()
"""Table 6.1 (FPID-TDE row; the rivals zero KI or beta as the table does)."""


@dataclass(frozen=True)
class TDETuning:
    """Gains and TDE settings of both TDE families under one set of conditions."""

    fontsm: FONTSMGains
    fontsm_lipschitz: float
    fontsm_model_free_mb_scale: float
    fpid: FPIDGains
    fpid_lipschitz: float
    fpid_model_free_mb_scale: float
    measurement_delay: int


TDE_TUNING = {
    # 0.1 ms, ideal sensor: the book's alpha, beta, lam, k2; k1 = 1/dt (the book's 2e4 is
    # 2/dt, where the discrete reaching law flips sign every step), p = 10 (SI).  Table 6.1
    # as printed.  The model-free chapter-5 laws use half the nominal inertia ("the value of
    # m is reduced", §5.4); Jin's and Hsia's use all of it (Table 6.2: Jin's equals FPID-TDE).
    # |e| floored at the sampling bound of the manifold's gain (ntsm_floor_m).
    "sim": TDETuning(FONTSMGains(e_floor_m=ntsm_floor_m(1e-4)), 0.3, 0.5, FPIDGains(), 0.3, 1.0, 0),
    # 1 ms, 0.02 um sensor, one sample of I/O delay: k1 = 1/dt again, p = 10, |e| floored at
    # the sampling bound again (6.6e-8 m, above the 1e-8 m noise level); Table 6.1 as printed;
    # every model-free law at half the nominal inertia, as the book reduces m for its model-free
    # laws (its reason: the noise; measured here the reduction only costs accuracy, since at the
    # full inertia they are the model-based laws, README); RED L = 0.1 m/s^3.
    "hil": TDETuning(FONTSMGains(k1=1e3, e_floor_m=ntsm_floor_m(1e-3)), 0.1, 0.5, FPIDGains(), 0.1, 0.5, 1),
}
"""Our tuning of the chapter 5-6 controllers per conditions preset (README: "Tuning the TDE laws")."""
