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
