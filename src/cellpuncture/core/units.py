"""Unit conversions used at the edges (CLI, reports, files); SI is used inside."""

UM = 1e-6
"""One micrometre in metres."""
MS = 1e-3
"""One millisecond in seconds."""
MN = 1e-3
"""One millinewton in newtons."""


def to_um(x_m):
    """Convert metres to micrometres (works on floats and arrays).

    Examples
    --------
    >>> round(to_um(2.5e-6), 9)
    2.5
    """
    return x_m / UM


def from_um(x_um):
    """Convert micrometres to metres (works on floats and arrays).

    Examples
    --------
    >>> abs(from_um(12.5) - 12.5e-6) < 1e-20
    True
    """
    return x_um * UM
