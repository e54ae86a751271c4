"""Unit conversions used at the edges (CLI, reports, files); SI is used inside."""

UM = 1e-6
"""One micrometre in metres."""
MS = 1e-3
"""One millisecond in seconds."""
MN = 1e-3
"""One millinewton in newtons."""


def to_um(x_m):
    """Convert metres to micrometres (works on floats and arrays)."""
    return x_m / UM


def from_um(x_um):
    """Convert micrometres to metres (works on floats and arrays)."""
    return x_um * UM
