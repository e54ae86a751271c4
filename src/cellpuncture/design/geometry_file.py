"""PBDAM geometry files (TOML): one ``[geometry]`` table, units in the key names, one-line errors.

Any key left out keeps the default of :class:`~cellpuncture.design.pbdam.PBDAMGeometry`::

    [geometry]
    a_mm = 3.13          # flexible-hinge length
    b_mm = 6.46          # rigid-beam length
    c_mm = 4.35          # rigid-beam thickness
    t_mm = 0.29          # hinge thickness
    w_mm = 8.0           # out-of-plane width
    alpha_deg = 6.0      # link inclination
    link_gap_mm = 1.0    # clear gap in a parallel link pair
    block_width_mm = 4.0
    piezo_height_mm = 3.0
    clearance_mm = 0.3
    platform_width_mm = 4.0
    margin_mm = 0.5
    output_mass_g = 0.0
    E_gpa = 1.5
    rho_kg_per_m3 = 905.0
    nu = 0.41
    yield_strength_mpa = 30.0
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core.config import Key, check_key, load_toml
from ..core.errors import ConfigError
from .pbdam import PBDAMGeometry

# key -> (field, factor to SI, Key)
GEOMETRY_KEYS: dict[str, tuple[str, float, Key]] = {
    "a_mm": ("a", 1e-3, Key(float, 0.0, 50.0, True, "mm", "flexible-hinge length a")),
    "b_mm": ("b", 1e-3, Key(float, 0.0, 100.0, True, "mm", "rigid-beam length b")),
    "c_mm": ("c", 1e-3, Key(float, 0.0, 50.0, True, "mm", "rigid-beam thickness c")),
    "t_mm": ("t", 1e-3, Key(float, 0.0, 10.0, True, "mm", "hinge thickness t (< c)")),
    "w_mm": ("w", 1e-3, Key(float, 0.0, 100.0, True, "mm", "out-of-plane width w")),
    "alpha_deg": ("alpha", math.pi / 180, Key(float, 0.0, 45.0, True, "deg", "link inclination")),
    "link_gap_mm": ("link_gap", 1e-3, Key(float, 0.0, 50.0, True, "mm", "clear gap of a parallel link pair")),
    "block_width_mm": ("block_width", 1e-3, Key(float, 0.0, 100.0, True, "mm", "input block width")),
    "piezo_height_mm": ("piezo_height", 1e-3, Key(float, 0.0, 100.0, True, "mm", "piezo stack height")),
    "clearance_mm": ("clearance", 1e-3, Key(float, 0.0, 10.0, True, "mm", "clearance to the piezo")),
    "platform_width_mm": ("platform_width", 1e-3, Key(float, 0.0, 100.0, True, "mm", "output platform width")),
    "margin_mm": ("margin", 1e-3, Key(float, 0.0, 50.0, True, "mm", "material beyond the outer hinges")),
    "output_mass_g": ("output_mass", 1e-3, Key(float, 0.0, 1000.0, False, "g", "mass on the needle platform")),
    "E_gpa": ("E", 1e9, Key(float, 0.0, 1000.0, True, "GPa", "Young's modulus")),
    "rho_kg_per_m3": ("rho", 1.0, Key(float, 0.0, 30000.0, True, "kg/m^3", "density")),
    "nu": ("nu", 1.0, Key(float, 0.0, 0.5, False, "1", "Poisson ratio (< 0.5)")),
    "yield_strength_mpa": ("yield_strength", 1e6, Key(float, 0.0, 1e5, True, "MPa", "allowable stress")),
}


def geometry_from_dict(data: dict, *, source: str = "geometry", base: PBDAMGeometry | None = None) -> PBDAMGeometry:
    """Build a geometry from a parsed document (``{"geometry": {...}}``).

    Raises
    ------
    ConfigError
        On an unknown table or key, a wrong type, an out-of-range value, or
        parts that would intersect; the message names the key.
    """
    for table in data:
        if table != "geometry":
            raise ConfigError(f"{source}: unknown table [{table}] (valid: [geometry])")
    content = data.get("geometry", {})
    if not isinstance(content, dict):
        raise ConfigError(f"{source}: geometry must be a table ([geometry]), got {content!r}")
    values = {}
    for key, value in content.items():
        if key not in GEOMETRY_KEYS:
            raise ConfigError(f"{source}: unknown key {key!r} in [geometry] (valid: {', '.join(GEOMETRY_KEYS)})")
        name, factor, spec = GEOMETRY_KEYS[key]
        values[name] = check_key(spec, f"[geometry] {key}", value, source=source) * factor
    try:
        return replace(base or PBDAMGeometry(), **values)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_geometry(path: str | Path | None) -> PBDAMGeometry:
    """The default geometry, or one read from a TOML file."""
    if path is None:
        return PBDAMGeometry()
    p = Path(path)
    return geometry_from_dict(load_toml(p), source=str(p))


def geometry_to_toml(g: PBDAMGeometry) -> str:
    """A geometry file that :func:`load_geometry` reads back to ``g``."""
    lines = ["[geometry]"]
    for key, (name, factor, spec) in GEOMETRY_KEYS.items():
        lines.append(f"{key} = {float(np.float64(getattr(g, name)) / factor)!r}  # {spec.doc}")
    return "\n".join(lines) + "\n"
