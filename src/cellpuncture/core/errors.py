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
