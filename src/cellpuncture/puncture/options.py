"""The supervisor's settings a campaign, a rig file or the CLI sets: the four trip limits (the force,
the travel, the margin past the target, the puncture's timeout) and the task's target depth and
approach speed.

Each is one of :class:`~cellpuncture.puncture.supervisor.PunctureSettings`' fields, given in SI or
left ``None`` for the settings' default.  :func:`check_options` checks them, defaults too, against
the rig they run on, in the CLI's words: a force limit the sensor cannot read, or a travel limit
beyond the stroke, could never trip.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

from ..core.errors import ConfigError

if TYPE_CHECKING:  # (imported where used: a rig file's loader reads TRIP_LIMITS without the supervisor)
    from .supervisor import PunctureSettings

PUNCTURE_TIMEOUT_MAX_S = 10.0
"""The longest puncture timeout [s] (a simulated task grows to hold it:
:func:`~cellpuncture.puncture.campaign.task_length_s`)."""
APPROACH_SPEED_MIN_M_PER_S = 10e-6
"""The slowest approach [m/s]: 10 um/s crosses the 55 um to the no-contact trip in 5.5 s."""


class SettingOption(NamedTuple):
    """One setting: its settings field, its key (a rig file's ``[trips]`` key for a trip limit; the CLI
    option is ``--`` and the key with dashes), the key's unit and its scale from SI, the summaries'
    key, the most it may be whatever it guards [SI], and the option's help."""

    field: str
    key: str
    unit: str
    scale: float
    summary_key: str
    most: float
    help: str

    @property
    def option(self) -> str:
        """The CLI option."""
        return "--" + self.key.replace("_", "-")


TRIP_LIMITS = (
    SettingOption("force_limit_n", "force_limit_mn", "mN", 1e3, "force_limit_mN", 1.0,
                  "Trip: the force above this [mN] (default 150; at most the sensor's 200)."),
    SettingOption("travel_limit_m", "travel_limit_um", "um", 1e6, "travel_limit_um", 1e-3,
                  "Trip: the stage beyond this [um] (default 112; within the stroke)."),
    SettingOption("max_past_target_m", "past_target_limit_um", "um", 1e6, "past_target_limit_um", 100e-6,
                  "Trip: after the rupture, the stage past the target by more than this [um] (default 10)."),
    SettingOption("max_puncture_s", "puncture_timeout_s", "s", 1.0, "puncture_timeout_s", PUNCTURE_TIMEOUT_MAX_S,
                  "Trip: no rupture this long after the contact [s] (default 0.5; at most 10)."),
)
"""The four trip limits a campaign, a rig file's ``[trips]`` or ``rig puncture`` sets."""
TASK_SETTINGS = (
    SettingOption("target_depth_m", "target_depth_um", "um", 1e6, "target_depth_um", 100e-6,
                  "The needle's target past the rupture [um] (default 20; README: the lurch after the tear "
                  "sets the shallowest, the stroke the deepest)."),
    SettingOption("approach_speed_m_per_s", "approach_speed_um_s", "um/s", 1e6, "approach_speed_um_per_s", 2e-3,
                  "The approach's constant speed [um/s] (default 200; 10 to 2000; README: slower needs a "
                  "longer --puncture-timeout-s in position mode)."),
)
"""The task's own settings a campaign or ``rig puncture`` sets (a protocol's, not a rig's)."""
OPTIONS = TRIP_LIMITS + TASK_SETTINGS
"""Every setting, in the order the CLI lists them."""


def option_ranges(stroke_m: float, sensor_range_n: float, settings: PunctureSettings | None = None,
                  sensor: str = "the force sensor's rated range") -> dict[str, tuple[float, float, str, bool]]:
    """Each setting's valid range, ``field: (low, high, why, low included)``, ``low < value <= high``
    (``low <= value`` where the low is included) [SI].

    Parameters
    ----------
    stroke_m : float
        The piezo stage's stroke under the conditions it runs in [m].
    sensor_range_n : float
        The largest force the force sensor reads [N].
    settings : PunctureSettings or None
        The settings they go into (their switch force and start position bound two of the limits;
        ``None``: the defaults).
    sensor : str
        What ``sensor_range_n`` is, for the messages.
    """
    if settings is None:
        from .supervisor import PunctureSettings
        settings = PunctureSettings()
    most = {t.field: t.most for t in OPTIONS}
    return {"force_limit_n": (settings.switch_force_n, sensor_range_n, f"above the switch force, within {sensor}",
                              False),
            "travel_limit_m": (settings.x_start_m, stroke_m, "beyond the needle's start, within the stroke", False),
            "max_past_target_m": (0.0, most["max_past_target_m"], "past the target, at most 100 um", False),
            "max_puncture_s": (0.0, most["max_puncture_s"], "from the contact, at most 10 s", False),
            "target_depth_m": (0.0, most["target_depth_m"], "past the rupture, at most 100 um", False),
            "approach_speed_m_per_s": (APPROACH_SPEED_MIN_M_PER_S, most["approach_speed_m_per_s"],
                                       "10 to 2000 um/s", True)}


def check_options(values: dict[str, float | None], *, stroke_m: float, sensor_range_n: float,
                  settings: PunctureSettings | None = None, sensor: str = "the force sensor's rated range",
                  labels: dict[str, str] | None = None, defaults: bool = True) -> dict[str, float]:
    """Check the settings given (SI; ``None`` or left out: the settings' default, checked too) and
    return the given ones as settings fields.

    A default is checked as well as a value given: on a plant of a shorter stroke, or a rig whose force
    channel reads less, the default could never trip, and the message says which option to give.

    Parameters
    ----------
    values : dict
        Field of :data:`OPTIONS` to its value [SI] or ``None``.
    stroke_m, sensor_range_n, settings, sensor
        As :func:`option_ranges` takes them.
    labels : dict or None
        Field to the name a message gives a value by (default: the CLI option; a rig file's
        ``[trips]`` key, for one the file gave).
    defaults : bool
        Check the defaults of those not given too (``False``: only those given).

    Returns
    -------
    dict
        The settings given, ``field: value`` [SI], for :class:`PunctureSettings`.

    Raises
    ------
    ConfigError
        For an unknown field, or a value or default out of its range (NaN too), naming the CLI option,
        the value and the range in the option's unit.

    Examples
    --------
    >>> check_options({"force_limit_n": 0.1, "travel_limit_m": None}, stroke_m=115e-6, sensor_range_n=0.2)
    {'force_limit_n': 0.1}
    >>> check_options({"force_limit_n": 0.3}, stroke_m=115e-6, sensor_range_n=0.2)
    Traceback (most recent call last):
    ...
    cellpuncture.core.errors.ConfigError: --force-limit-mn = 300 mN is out of range (valid: 5 < value <= 200 mN, \
above the switch force, within the force sensor's rated range)
    >>> check_options({}, stroke_m=80e-6, sensor_range_n=0.2)
    Traceback (most recent call last):
    ...
    cellpuncture.core.errors.ConfigError: --travel-limit-um's default, 112 um, is out of range (valid: 10 < value \
<= 80 um, beyond the needle's start, within the stroke): give --travel-limit-um
    """
    if settings is None:
        from .supervisor import PunctureSettings
        settings = PunctureSettings()
    ranges = option_ranges(stroke_m, sensor_range_n, settings, sensor)
    known = {t.field for t in OPTIONS}
    for name in values:
        if name not in known:
            raise ConfigError(f"setting {name!r} is not one of these (valid: {', '.join(t.field for t in OPTIONS)})")
    given = {}
    for t in OPTIONS:
        value = values.get(t.field)
        lo, hi, why, lo_in = ranges[t.field]
        valid = f"{lo * t.scale:.6g} {'<=' if lo_in else '<'} value <= {hi * t.scale:.6g} {t.unit}, {why}"
        if value is None:
            if not defaults:
                continue
            d = getattr(settings, t.field)
            if not ((lo <= d if lo_in else lo < d) and d <= hi):
                raise ConfigError(f"{t.option}'s default, {d * t.scale:g} {t.unit}, is out of range (valid: "
                                  f"{valid}): give {t.option}")
            continue
        if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                and (lo <= value if lo_in else lo < value) and value <= hi):
            shown = f"{value * t.scale:g}" if isinstance(value, (int, float)) else repr(value)
            label = (labels or {}).get(t.field, t.option)
            raise ConfigError(f"{label} = {shown} {t.unit} is out of range (valid: {valid})")
        given[t.field] = float(value)
    return given


def options_summary(settings: PunctureSettings, only=None) -> dict[str, float]:
    """The settings a puncture ran with, keyed and scaled as the summaries report them (mN, um, um/s, s);
    ``only``: just these fields (e.g. those a row was begun with)."""
    return {t.summary_key: getattr(settings, t.field) * t.scale for t in OPTIONS if only is None or t.field in only}


def options_si(cli: dict[str, float | None]) -> dict[str, float | None]:
    """The CLI's values (``key: value`` in the key's unit, ``None``: not given) as settings fields [SI]."""
    by_key = {t.key: t for t in OPTIONS}
    return {by_key[k].field: None if v is None else v / by_key[k].scale for k, v in cli.items()}


__all__ = ["OPTIONS", "TRIP_LIMITS", "TASK_SETTINGS", "SettingOption", "check_options", "option_ranges",
           "options_summary", "options_si", "PUNCTURE_TIMEOUT_MAX_S", "APPROACH_SPEED_MIN_M_PER_S"]
