"""The supervisor's trip limits as a campaign or a rig's puncture sets them: the force limit, the
travel limit, the margin past the target and the puncture's timeout.

Each is one of :class:`~cellpuncture.puncture.supervisor.PunctureSettings`' fields, given in SI or
left ``None`` for the settings' default.  :func:`check_trip_limits` checks them against the rig
they guard, in the CLI's words: a force limit the sensor cannot read, or a travel limit beyond the
stroke, could never trip.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

from ..core.errors import ConfigError

if TYPE_CHECKING:  # (imported where used: a rig file's loader reads TRIP_LIMITS without the supervisor)
    from .supervisor import PunctureSettings

PUNCTURE_TIMEOUT_MAX_S = 1.0
"""The longest puncture timeout [s]: half a simulated task's 2 s
(:data:`~cellpuncture.puncture.campaign.MAX_TASK_S`), so that the trip fires within it."""


class TripLimit(NamedTuple):
    """One trip limit: its settings field, its key (a rig file's ``[trips]`` key; the CLI option is
    ``--`` and the key with dashes), the key's unit and its scale from SI, the summaries' key, and the
    most it may be whatever it guards [SI]."""

    field: str
    key: str
    unit: str
    scale: float
    summary_key: str
    most: float

    @property
    def option(self) -> str:
        """The CLI option."""
        return "--" + self.key.replace("_", "-")


TRIP_LIMITS = (
    TripLimit("force_limit_n", "force_limit_mn", "mN", 1e3, "force_limit_mN", 1.0),
    TripLimit("travel_limit_m", "travel_limit_um", "um", 1e6, "travel_limit_um", 1e-3),
    TripLimit("max_past_target_m", "past_target_limit_um", "um", 1e6, "past_target_limit_um", 100e-6),
    TripLimit("max_puncture_s", "puncture_timeout_s", "s", 1.0, "puncture_timeout_s", PUNCTURE_TIMEOUT_MAX_S),
)
"""The four limits a campaign, a rig file's ``[trips]`` or ``rig puncture`` sets, in the order the CLI
lists them."""
_MOST = {t.field: t.most for t in TRIP_LIMITS}


def trip_limit_ranges(stroke_m: float, sensor_range_n: float, settings: PunctureSettings | None = None,
                      sensor: str = "the force sensor's rated range") -> dict[str, tuple[float, float, str]]:
    """Each limit's valid range, ``field: (low, high, why)`` with ``low < value <= high`` [SI].

    Parameters
    ----------
    stroke_m : float
        The piezo stage's stroke under the conditions it runs in [m].
    sensor_range_n : float
        The largest force the force sensor reads [N].
    settings : PunctureSettings or None
        The settings the limits go into (their switch force and start position bound two of them;
        ``None``: the defaults).
    sensor : str
        What ``sensor_range_n`` is, for the messages.
    """
    if settings is None:
        from .supervisor import PunctureSettings
        settings = PunctureSettings()
    return {"force_limit_n": (settings.switch_force_n, sensor_range_n, f"above the switch force, within {sensor}"),
            "travel_limit_m": (settings.x_start_m, stroke_m, "beyond the needle's start, within the stroke"),
            "max_past_target_m": (0.0, _MOST["max_past_target_m"], "past the target, at most 100 um"),
            "max_puncture_s": (0.0, _MOST["max_puncture_s"], "from the contact, within the task")}


def check_trip_limits(limits: dict[str, float | None], *, stroke_m: float, sensor_range_n: float,
                      settings: PunctureSettings | None = None, sensor: str = "the force sensor's rated range",
                      labels: dict[str, str] | None = None) -> dict[str, float]:
    """Check the limits given (SI; ``None``: the settings' default, checked too) and return the given
    ones as settings fields.

    A default is checked as well as a value given: on a plant of a shorter stroke, or a rig whose force
    channel reads less, the default could never trip, and the message says which option to give.

    Parameters
    ----------
    limits : dict
        Field of :data:`TRIP_LIMITS` to its value [SI] or ``None``.
    stroke_m, sensor_range_n, settings, sensor
        As :func:`trip_limit_ranges` takes them.
    labels : dict or None
        Field to the name a message gives a value by (default: the CLI option; a rig file's
        ``[trips]`` key, for one the file gave).

    Returns
    -------
    dict
        The limits given, ``field: value`` [SI], for :class:`PunctureSettings`.

    Raises
    ------
    ConfigError
        For an unknown field, or a value or default out of its range (NaN too), naming the CLI option,
        the value and the range in the option's unit.

    Examples
    --------
    >>> check_trip_limits({"force_limit_n": 0.1, "travel_limit_m": None}, stroke_m=115e-6, sensor_range_n=0.2)
    {'force_limit_n': 0.1}
    >>> check_trip_limits({"force_limit_n": 0.3}, stroke_m=115e-6, sensor_range_n=0.2)
    Traceback (most recent call last):
    ...
    cellpuncture.core.errors.ConfigError: --force-limit-mn = 300 mN is out of range (valid: 5 < value <= 200 mN, \
above the switch force, within the force sensor's rated range)
    >>> check_trip_limits({}, stroke_m=80e-6, sensor_range_n=0.2)
    Traceback (most recent call last):
    ...
    cellpuncture.core.errors.ConfigError: --travel-limit-um's default, 112 um, is out of range (valid: 10 < value \
<= 80 um, beyond the needle's start, within the stroke): give --travel-limit-um
    """
    if settings is None:
        from .supervisor import PunctureSettings
        settings = PunctureSettings()
    ranges = trip_limit_ranges(stroke_m, sensor_range_n, settings, sensor)
    known = {t.field: t for t in TRIP_LIMITS}
    for field in limits:
        if field not in known:
            raise ConfigError(f"trip limit {field!r} is not valid (valid: {', '.join(known)})")
    given = {}
    for t in TRIP_LIMITS:
        value = limits.get(t.field)
        lo, hi, why = ranges[t.field]
        if value is None:
            d = getattr(settings, t.field)
            if not lo < d <= hi:
                raise ConfigError(f"{t.option}'s default, {d * t.scale:g} {t.unit}, is out of range (valid: "
                                  f"{lo * t.scale:.6g} < value <= {hi * t.scale:.6g} {t.unit}, {why}): give "
                                  f"{t.option}")
            continue
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and lo < value <= hi):
            shown = f"{value * t.scale:g}" if isinstance(value, (int, float)) else repr(value)
            label = (labels or {}).get(t.field, t.option)
            raise ConfigError(f"{label} = {shown} {t.unit} is out of range (valid: {lo * t.scale:.6g} < value "
                              f"<= {hi * t.scale:.6g} {t.unit}, {why})")
        given[t.field] = float(value)
    return given


def trip_limit_summary(settings: PunctureSettings) -> dict[str, float]:
    """The limits a puncture ran with, keyed and scaled as the summaries report them (mN, um, s)."""
    return {t.summary_key: getattr(settings, t.field) * t.scale for t in TRIP_LIMITS}


__all__ = ["TRIP_LIMITS", "TripLimit", "check_trip_limits", "trip_limit_ranges", "trip_limit_summary",
           "PUNCTURE_TIMEOUT_MAX_S"]
