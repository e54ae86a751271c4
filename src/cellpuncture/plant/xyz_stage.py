"""The motorised XYZ stage of ch. 9 (9.1): ``M q'' + B q' + G(q) = tau``, three decoupled axes.

Defaults are ours (the book gives the form, not the numbers): a 0.8 kg
carriage per axis with 30 N s/m of viscous friction, gravity on z.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

GRAVITY = 9.80665


@dataclass(frozen=True)
class XYZStageParams:
    """Diagonal inertia [kg], damping [N s/m] and the carried mass under gravity [kg]."""

    mass_kg: tuple[float, float, float] = (0.8, 0.8, 0.8)
    damping_ns_per_m: tuple[float, float, float] = (30.0, 30.0, 30.0)
    gravity_mass_kg: float = 0.8
    force_limit_n: float = 20.0

    def gravity(self) -> np.ndarray:
        """``G(q) = [0, 0, m g]`` [N]."""
        return np.array([0.0, 0.0, self.gravity_mass_kg * GRAVITY])

    def to_dict(self) -> dict:
        """Plain dictionary (SI)."""
        return asdict(self)
