"""The XYZ stage's move from one embryo to the next, for the cycle time of a campaign."""

from __future__ import annotations

from functools import lru_cache

from ..sim.xyz import simulate_move


@lru_cache(maxsize=64)
def stage_move_time(pitch_m: float) -> float:
    """Settling time of a one-pitch move along y with the sliding controller of ch. 9 [s]."""
    return simulate_move(pitch_m)
