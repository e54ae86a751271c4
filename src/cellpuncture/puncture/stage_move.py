"""The XYZ stage's move from one embryo to the next, for the cycle time of a campaign.

The ch. 9 stage follows a quintic of :data:`QUINTIC_S` whatever the pitch (our 0.8 kg,
20 N carriage can, up to about 65 mm). A real stage has a top speed: given one, the
quintic is stretched so that its peak speed, ``15/8 pitch / T``, does not pass it.
"""

from __future__ import annotations

from functools import lru_cache

from ..core.errors import ConfigError
from ..sim.xyz import ROW_MOVE_S, simulate_move

QUINTIC_S = ROW_MOVE_S
"""The move's quintic [s] when the stage's speed does not limit it (ch. 9; ours)."""
MAX_MOVE_S = 60.0
"""The longest move a campaign simulates [s]."""
QUINTIC_PEAK = 15.0 / 8.0
"""A quintic rest-to-rest move's peak speed over its mean speed."""


def move_duration(pitch_m: float, max_speed_m_per_s: float | None = None) -> float:
    """The quintic's duration for one pitch [s]: :data:`QUINTIC_S`, or longer where the stage's top
    speed [m/s] needs it (``15/8 pitch / max_speed``).

    Raises
    ------
    ConfigError
        For a top speed outside 1e-5..1 m/s (0.01-1000 mm/s) or one so slow for the pitch that the
        move would take more than :data:`MAX_MOVE_S`.
    """
    if max_speed_m_per_s is None:
        return QUINTIC_S
    v = max_speed_m_per_s
    if not 1e-5 <= v <= 1.0:  # NaN too
        raise ConfigError(f"--stage-speed-mm-s = {v * 1e3:g} mm/s is out of range (valid: 0.01..1000 mm/s)")
    T = max(QUINTIC_S, QUINTIC_PEAK * pitch_m / v)
    if T > MAX_MOVE_S:
        raise ConfigError(f"--stage-speed-mm-s = {v * 1e3:g} mm/s is too slow for a {pitch_m * 1e3:g} mm pitch: "
                          f"the move would take {T:.4g} s (valid: at least "
                          f"{QUINTIC_PEAK * pitch_m / MAX_MOVE_S * 1e3:.6g} mm/s, a {MAX_MOVE_S:g} s move)")
    return T


@lru_cache(maxsize=64)
def stage_move_time(pitch_m: float, max_speed_m_per_s: float | None = None) -> float:
    """Settling time of a one-pitch move along y with the sliding controller of ch. 9 [s], its quintic
    stretched to the stage's top speed [m/s] where one is given (:func:`move_duration`)."""
    return simulate_move(pitch_m, move_time_s=move_duration(pitch_m, max_speed_m_per_s))
