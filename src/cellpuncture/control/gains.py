"""The tuned gains of the chapter-4 controllers: the one place they are kept.

The book gives no gains for chapter 4.  These were tuned on the default plant
(``book-ch3-lightly-damped``) at a 0.1 ms step with an exact nominal model; the
procedure and the reasoning are in the README ("Tuning the chapter-4 gains").
Units are SI: the error is in metres and the output in volts.
"""

from __future__ import annotations

from dataclasses import dataclass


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
        Time constant of the measured-velocity filter [s].
    """

    kp: float = 2.0e6
    ki: float = 4.0e9
    kd: float = 2.0e3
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

    lam: float = 2.0e3
    kp: float = 1.0e4
    ki: float = 1.0e7
    kr: float = 1.0
    phi: float = 1.0e-3
    velocity_filter_s: float = 0.0


PID_DEFAULT = PIDGains()
"""Gains of ``pid`` and ``ff-pid``."""

PISMC_DEFAULT = PISMCGains()
"""Gains of ``pismc`` and ``ff-pismc``."""
