"""Errors raised for bad input: one line, naming the field, the value and the valid range."""

from __future__ import annotations


class CellpunctureError(ValueError):
    """Base class of every user-facing error; its message is one line."""


class ConfigError(CellpunctureError):
    """A configuration value (TOML key, CLI option, CSV content) is invalid."""


def out_of_range(field: str, value: object, valid: str) -> ConfigError:
    """Build the standard one-line message for an out-of-range value.

    Parameters
    ----------
    field : str
        Name of the offending field, e.g. ``"[plant] mass_kg"``.
    value : object
        The value received.
    valid : str
        Human-readable valid range, e.g. ``"0 < value <= 10"``.

    Examples
    --------
    >>> print(out_of_range("[plant] mass_kg", -2.0, "0 < value <= 10"))
    [plant] mass_kg = -2.0 is out of range (valid: 0 < value <= 10)
    """
    return ConfigError(f"{field} = {value!r} is out of range (valid: {valid})")


def check_seed(seed: object, field: str = "--seed") -> int:
    """A seed as the random generators take it: a whole number, zero or more (any size).

    Parameters
    ----------
    seed : object
        The seed received.
    field : str
        The option or field that named it, for the error.

    Returns
    -------
    int
        The seed.

    Raises
    ------
    ConfigError
        If it is negative or not a whole number.

    Examples
    --------
    >>> check_seed(7)
    7
    >>> check_seed(-1)
    Traceback (most recent call last):
    ...
    cellpuncture.core.errors.ConfigError: --seed = -1 is out of range (valid: a whole number >= 0)
    """
    from numbers import Integral

    if isinstance(seed, bool) or not isinstance(seed, Integral) or seed < 0:
        raise out_of_range(field, seed, "a whole number >= 0")
    return int(seed)


UNIT_SUFFIXES = (("_ns_per_m", " N s/m"), ("_n_per_m", " N/m"), ("_m_per_s", " m/s"), ("_n_per_s", " N/s"),
                 ("_per_s", " 1/s"), ("_m", " m"), ("_s", " s"), ("_n", " N"), ("_kg", " kg"), ("_v", " V"),
                 ("_hz", " Hz"), ("_ohm", " ohm"))
"""Field-name endings and the SI unit each names, longest first."""


def check_ranges(obj: object, ranges: dict[str, tuple[float, bool, float]], *, prefix: str = "") -> None:
    """Check numeric fields of ``obj`` against ``{name: (low, low included, high)}``.

    A field must be a real number (not a bool) with ``low < value`` (or ``<=``) and
    ``value <= high``: NaN and the infinities fail, so that no limit can be switched off by
    them (every comparison with NaN is false).

    Parameters
    ----------
    obj : object
        The settings (a dataclass instance).
    ranges : dict
        Field name to ``(low, low_included, high)`` [SI].
    prefix : str
        Put before the field's name in the message (e.g. ``"embryo "``).

    Raises
    ------
    ConfigError
        Naming the first bad field, its value, and its range with the unit its name ends in.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> check_ranges(SimpleNamespace(force_limit_n=0.15), {"force_limit_n": (0.0, False, 1.0)})
    >>> check_ranges(SimpleNamespace(force_limit_n=float("nan")), {"force_limit_n": (0.0, False, 1.0)})
    Traceback (most recent call last):
    ...
    cellpuncture.core.errors.ConfigError: force_limit_n = nan is out of range (valid: 0 < value <= 1 N)
    """
    from numbers import Real

    for name, (lo, lo_incl, hi) in ranges.items():
        v = getattr(obj, name)
        if not (isinstance(v, Real) and not isinstance(v, bool) and (lo <= v if lo_incl else lo < v) and v <= hi):
            unit = next((u for suffix, u in UNIT_SUFFIXES if name.endswith(suffix)), "")
            raise out_of_range(f"{prefix}{name}", v, f"{lo:g} {'<=' if lo_incl else '<'} value <= {hi:g}{unit}")
