"""Disturbances injected by the engine: a voltage added at the piezo and a force on the stage."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import ConfigError


@dataclass(frozen=True)
class Shock:
    """The shock of section 4.4.2: a voltage pulse added to the control input at the piezo.

    The book: "strength of 60 V", duration 2 ms (reconstructed from "a
    distance of 2 m").  It is added after the amplifier (an external
    disturbance on the piezo line), so it drives the hysteresis too.

    Attributes
    ----------
    amplitude_v : float
        Pulse height [V].
    start_s : float
        Onset [s].
    duration_s : float
        Pulse length [s].
    """

    amplitude_v: float = 60.0
    start_s: float = 1.0
    duration_s: float = 2e-3
    name: str = "shock"

    def voltage(self, t: np.ndarray) -> np.ndarray:
        """Disturbance voltage at the sample instants ``t`` [V]."""
        on = (t >= self.start_s - 1e-12) & (t < self.start_s + self.duration_s - 1e-12)
        return np.where(on, self.amplitude_v, 0.0)

    def force(self, t: np.ndarray) -> np.ndarray:
        """Disturbance force [N] (none for a shock)."""
        return np.zeros_like(t)

    def to_dict(self) -> dict:
        return {"name": self.name, "amplitude_v": self.amplitude_v, "start_s": self.start_s,
                "duration_s": self.duration_s}


DISTURBANCES = ("shock",)


def resolve_disturbance(spec: str | None):
    """A named disturbance, or ``None``.

    Raises
    ------
    ConfigError
        For an unknown name.
    """
    if spec is None or spec == "none":
        return None
    if spec == "shock":
        return Shock()
    raise ConfigError(f"disturbance {spec!r} is unknown (valid: none, {', '.join(DISTURBANCES)})")
