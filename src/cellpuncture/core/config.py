"""Plant and model files (TOML): schema, validation with one-line errors, and loading.

A plant file has up to three tables; any table or key left out takes the
value of the default catalogue entry (``book-ch3-lightly-damped``)::

    [plant]       mass_kg, damping_ns_per_m, stiffness_n_per_m, d_m_per_v, xi1, xi2, xi3
    [amplifier]   v_min, v_max, slew_v_per_s, dac_bits, dac_range_v, gain
    [sensor]      resolution_um, noise_um, delay_samples, range_mm

Values in the file use the units in their key names; they are converted to SI here.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

from .errors import ConfigError
from .files import read_text


@dataclass(frozen=True)
class Key:
    """One documented key of a configuration table.

    Attributes
    ----------
    kind : type
        ``float`` or ``int``.
    lo, hi : float
        Valid range.
    lo_open : bool
        Whether the lower bound is excluded.
    unit : str
        Unit as written in the file.
    doc : str
        One-line description (used in the README table).
    """

    kind: type
    lo: float
    hi: float
    lo_open: bool
    unit: str
    doc: str

    def describe(self) -> str:
        """Valid range as text, e.g. ``0 < value <= 10``."""
        op = "<" if self.lo_open else "<="
        return f"{self.lo:g} {op} value <= {self.hi:g}"


SCHEMA: dict[str, dict[str, Key]] = {
    "plant": {
        "mass_kg": Key(float, 0.0, 100.0, True, "kg", "moving mass M"),
        "damping_ns_per_m": Key(float, 0.0, 1e6, False, "N s/m", "viscous damping C"),
        "stiffness_n_per_m": Key(float, 0.0, 1e9, True, "N/m", "stiffness ke"),
        "d_m_per_v": Key(float, 0.0, 1e-3, True, "m/V", "piezo gain d"),
        "xi1": Key(float, 0.0, 10.0, False, "1", "Bouc-Wen xi1"),
        "xi2": Key(float, 0.0, 10.0, False, "1/V", "Bouc-Wen xi2"),
        "xi3": Key(float, -10.0, 10.0, False, "1/V", "Bouc-Wen xi3"),
    },
    "amplifier": {
        "v_min": Key(float, -1000.0, 1000.0, False, "V", "lower output limit"),
        "v_max": Key(float, -1000.0, 1000.0, False, "V", "upper output limit (> v_min)"),
        "slew_v_per_s": Key(float, 0.0, math.inf, True, "V/s", "slew-rate limit (inf: none)"),
        "dac_bits": Key(int, 0, 32, False, "bit", "DAC resolution, 0 = no quantisation"),
        "dac_range_v": Key(float, 0.0, 100.0, True, "V", "DAC full scale +/-"),
        "gain": Key(float, 0.0, 1000.0, True, "V/V", "amplifier gain"),
    },
    "sensor": {
        "resolution_um": Key(float, 0.0, 1000.0, False, "um", "quantisation step, 0 = ideal"),
        "noise_um": Key(float, 0.0, 1000.0, False, "um", "white-noise standard deviation"),
        "delay_samples": Key(int, 0, 1000, False, "samples", "transport (I/O) delay"),
        "range_mm": Key(float, 0.0, 1000.0, True, "mm", "measuring range +/-"),
    },
}


def check_key(spec: Key, label: str, value: object, *, source: str = "") -> float | int:
    """Validate one value against its :class:`Key`; ``label`` names it (``[table] key``).

    Raises
    ------
    ConfigError
        Naming the key, the value and the valid range.
    """
    where = f"{source}: " if source else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}{label} = {value!r} has the wrong type "
                          f"(expected {'a number' if spec.kind is float else 'an integer'} in {spec.unit}, "
                          f"{spec.describe()})")
    if spec.kind is int and not isinstance(value, int):
        raise ConfigError(f"{where}{label} = {value!r} must be an integer "
                          f"({spec.describe()})")
    v = float(value)
    if math.isnan(v) or v > spec.hi or v < spec.lo or (spec.lo_open and v == spec.lo):
        raise ConfigError(f"{where}{label} = {value!r} is out of range "
                          f"(valid: {spec.describe()} {spec.unit})")
    return int(value) if spec.kind is int else v


def parse_tables(data: dict, *, source: str, schema: dict[str, dict[str, Key]] | None = None,
                 extra_tables: tuple[str, ...] = ()) -> dict[str, dict[str, float | int]]:
    """Validate a parsed TOML document; return the checked values by table.

    Parameters
    ----------
    data : dict
        The parsed document.
    source : str
        Where it came from (in the messages).
    schema : dict, optional
        Table -> key -> :class:`Key` (default: the plant file's :data:`SCHEMA`).
    extra_tables : tuple of str
        Tables the caller validates itself (left out of the result, named in the message).

    Raises
    ------
    ConfigError
        On an unknown table or key, a wrong type or an out-of-range value.
    """
    schema = SCHEMA if schema is None else schema
    out: dict[str, dict[str, float | int]] = {}
    for table, content in data.items():
        if table in extra_tables:
            continue
        if table not in schema:
            raise ConfigError(f"{source}: unknown table [{table}] (valid: "
                              f"{', '.join('[' + t + ']' for t in (*schema, *extra_tables))})")
        if not isinstance(content, dict):
            raise ConfigError(f"{source}: {table} must be a table ([{table}]), got {content!r}")
        out[table] = parse_table(content, schema[table], f"[{table}]", source=source)
    return out


def parse_table(content: dict, keys: dict[str, Key], label: str, *, source: str) -> dict[str, float | int]:
    """Validate one table's keys (``label``, e.g. ``[plant]``, names it in the messages)."""
    checked = {}
    for key, value in content.items():
        if key not in keys:
            raise ConfigError(f"{source}: unknown key {key!r} in {label} (valid: {', '.join(keys)})")
        checked[key] = check_key(keys[key], f"{label} {key}", value, source=source)
    return checked


def load_toml(path: Path) -> dict:
    """Read a TOML file, turning read and syntax errors into one-line :class:`ConfigError`."""
    text = read_text(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML ({exc})") from None


def plant_from_tables(tables: dict[str, dict[str, float | int]], base, *, name: str, source: str):
    """Apply checked tables on top of a base :class:`~cellpuncture.plant.catalogue.PlantConfig`.

    Raises
    ------
    ConfigError
        If the result is inconsistent (``v_min >= v_max``).
    """
    stage = replace(base.stage, **tables.get("plant", {}))
    a = tables.get("amplifier", {})
    v_min, v_max = a.get("v_min", base.amplifier.v_min), a.get("v_max", base.amplifier.v_max)
    if v_min >= v_max:  # the file's message, before the parameters' own check
        raise ConfigError(f"{source}: [amplifier] v_min = {v_min:g} must be below v_max = {v_max:g}")
    amp = replace(base.amplifier, **a)
    s = tables.get("sensor", {})
    sensor = base.sensor
    if "resolution_um" in s:
        sensor = replace(sensor, resolution_m=s["resolution_um"] * 1e-6)
    if "noise_um" in s:
        sensor = replace(sensor, noise_m=s["noise_um"] * 1e-6)
    if "delay_samples" in s:
        sensor = replace(sensor, delay_samples=int(s["delay_samples"]))
    if "range_mm" in s:
        sensor = replace(sensor, range_m=s["range_mm"] * 1e-3)
    return replace(base, name=name, stage=stage, amplifier=amp, sensor=sensor)


def resolve_plant(spec):
    """A catalogue name or a TOML plant file, as a :class:`~cellpuncture.plant.catalogue.PlantConfig`
    (one given already is returned as it is).

    Parameters
    ----------
    spec : str or PlantConfig
        ``book-ch3``, ``book-ch3-lightly-damped`` or a path to a ``.toml`` file.

    Raises
    ------
    ConfigError
        Unknown name, unreadable file or invalid content.
    """
    from ..plant.catalogue import DEFAULT_PLANT, PlantConfig, catalogue_names, get_plant

    if isinstance(spec, PlantConfig):
        return spec
    if spec in catalogue_names():
        return get_plant(spec)
    path = Path(spec)
    if path.suffix.lower() != ".toml" and not path.exists():
        return get_plant(spec)  # raises with the list of valid names
    if not path.is_file():
        raise ConfigError(f"plant file {spec!r} does not exist")
    tables = parse_tables(load_toml(path), source=str(path))
    return plant_from_tables(tables, get_plant(DEFAULT_PLANT), name=str(path), source=str(path))


def plant_to_toml(cfg) -> str:
    """Write a :class:`~cellpuncture.plant.catalogue.PlantConfig` as a plant file (round-trips)."""
    s, a, z = cfg.stage, cfg.amplifier, cfg.sensor
    lines = ["[plant]"]
    for k, v in s.to_dict().items():
        lines.append(f"{k} = {v!r}")
    lines += ["", "[amplifier]", f"v_min = {a.v_min!r}", f"v_max = {a.v_max!r}"]
    if math.isfinite(a.slew_v_per_s):
        lines.append(f"slew_v_per_s = {a.slew_v_per_s!r}")
    lines += [f"dac_bits = {a.dac_bits}", f"dac_range_v = {a.dac_range_v!r}", f"gain = {a.gain!r}",
              "", "[sensor]", f"resolution_um = {z.resolution_m * 1e6!r}",
              f"noise_um = {z.noise_m * 1e6!r}", f"delay_samples = {z.delay_samples}",
              f"range_mm = {z.range_m * 1e3!r}"]
    return "\n".join(lines) + "\n"
