"""Mechanism design (ch. 2): the bridge-type amplifier's geometry, models 1-3, frame, FEM and optimizer."""

from .evaluate import DesignReport, evaluate  # noqa: F401
from .geometry_file import load_geometry  # noqa: F401
from .optimize import DesignLimits, optimize, pareto  # noqa: F401
from .pbdam import PBDAMGeometry  # noqa: F401
