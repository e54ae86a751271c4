"""Force sensor files (TOML): a lab's own strain-gauge force sensor for the simulator.

A sensor file has up to four tables, units in the keys; a key left out keeps the built-in sensor's
value (:class:`~cellpuncture.plant.sensors.ForceSensorParams`, the book's flexure, bridge and
CS1237)::

    [flexure]  stiffness_n_per_mm, needle_mass_g, damping_ns_per_m
    [bridge]   strain_per_n, gauge_factor, gauge_ohm, excitation_v, imbalance_mV
    [adc]      bits, gain, vref_v, rate_hz, noise_uV
    [rated]    range_mN

``cellpuncture sensor --template`` prints the built-in one, which :func:`load_force_sensor` reads back
exactly; ``cellpuncture sensor --sensor-file FILE`` prints what a file's sensor does (its deflection,
ring, resolution and noise) against the issue's specification.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from ..core.errors import ConfigError
from .sensors import ForceSensorParams

# key: (field, scale from SI to the file's unit, unit, doc); the valid range is the sensor's own
# (sensors._FORCE_SENSOR_RANGES, in the file's unit), so that a file and the parameters check alike
_KEYS: dict[str, dict[str, tuple[str, float, str, str]]] = {
    "flexure": {
        "stiffness_n_per_mm": ("stiffness_n_per_m", 1e-3, "N/mm", "flexure stiffness"),
        "needle_mass_g": ("needle_mass_kg", 1e3, "g", "mass moving with the tip (needle, holder, half the flexure)"),
        "damping_ns_per_m": ("damping_ns_per_m", 1.0, "N s/m", "flexure damping"),
    },
    "bridge": {
        "strain_per_n": ("strain_per_n", 1.0, "1/N", "gauge strain per newton"),
        "gauge_factor": ("gauge_factor", 1.0, "1", "gauge factor"),
        "gauge_ohm": ("gauge_ohm", 1.0, "ohm", "gauge resistance"),
        "excitation_v": ("excitation_v", 1.0, "V", "bridge excitation"),
        "imbalance_mV": ("imbalance_v", 1e3, "mV", "bridge output at zero force after the balance trimmer"),
    },
    "adc": {
        "bits": ("adc_bits", 1.0, "bit", "resolution"),
        "gain": ("adc_gain", 1.0, "V/V", "programmable gain"),
        "vref_v": ("adc_vref_v", 1.0, "V", "reference (input range +/- vref / 2 gain)"),
        "rate_hz": ("adc_rate_hz", 1.0, "Hz", "conversion rate (readings held between)"),
        "noise_uV": ("noise_v", 1e6, "uV", "input-referred noise per conversion, 1 sigma"),
    },
    "rated": {
        "range_mN": ("range_n", 1e3, "mN", "rated range (beyond it: a sensor fault)"),
    },
}
def _to_file(v: float, scale: float) -> float:
    """SI to the file's unit, by an exact power of ten (1 / 1e-3 is 1000.0): the template reads back exactly."""
    return v / round(1.0 / scale) if scale < 1 else v * scale


def _to_si(v: float, scale: float) -> float:
    """The file's unit to SI (:func:`_to_file`'s inverse)."""
    return v * round(1.0 / scale) if scale < 1 else v / scale


def _schema():
    from ..core.config import Key
    from .sensors import _FORCE_SENSOR_RANGES, ADC_BITS_RANGE

    def key(field: str, scale: float, unit: str, doc: str) -> Key:
        if field == "adc_bits":
            return Key(int, *ADC_BITS_RANGE, False, unit, doc)
        lo, lo_in, hi = _FORCE_SENSOR_RANGES[field]
        return Key(float, _to_file(lo, scale), _to_file(hi, scale), not lo_in, unit, doc)

    return {t: {k: key(*spec) for k, spec in keys.items()} for t, keys in _KEYS.items()}


def load_force_sensor(path) -> ForceSensorParams:
    """Read a force sensor file (TOML; :func:`force_sensor_to_toml` writes one).

    Raises
    ------
    ConfigError
        For a missing or unreadable file, an unknown table or key, or a value of the wrong type or
        out of range, naming the key, the value and the valid range.
    """
    from ..core.config import load_toml, parse_tables

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sensor file {str(path)!r} does not exist")
    tables = parse_tables(load_toml(path), source=str(path), schema=_schema())
    kw = {}
    for table, vals in tables.items():
        for key, v in vals.items():
            field, scale = _KEYS[table][key][:2]
            kw[field] = v if field == "adc_bits" else _to_si(v, scale)
    try:
        return ForceSensorParams(**kw)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def force_sensor_to_toml(sensor: ForceSensorParams = ForceSensorParams()) -> str:
    """``sensor`` as a sensor file (:func:`load_force_sensor` reads the built-in one back exactly)."""
    lines = ["# cellpuncture force sensor file: flexure, bridge and ADC (units in the keys)"]
    for table, keys in _KEYS.items():
        lines += ["", f"[{table}]"]
        for key, (field, scale, unit, doc) in keys.items():
            v = getattr(sensor, field)
            lines.append(f"{key} = {int(v) if field == 'adc_bits' else float(_to_file(v, scale))!r}    # {unit}: {doc}")
    return "\n".join(lines) + "\n"


def resolve_force_sensor(spec: str | ForceSensorParams | None) -> ForceSensorParams:
    """The built-in sensor (``None``), a sensor file's (a path) or the sensor itself."""
    if spec is None:
        return ForceSensorParams()
    if isinstance(spec, ForceSensorParams):
        return spec
    return load_force_sensor(spec)


def sensor_differences(a: ForceSensorParams, b: ForceSensorParams, *,
                       rel: float = 1e-9) -> list[tuple[str, float, float]]:
    """The keys in which two sensors differ, as a sensor file writes them: ``("[table] key [unit]", a's, b's)``.

    Values within ``rel`` of each other count as the same (a file's value may come back from SI within a
    unit in the last place).

    >>> sensor_differences(ForceSensorParams(), ForceSensorParams(stiffness_n_per_m=5e3))
    [('[flexure] stiffness_n_per_mm [N/mm]', 10.0, 5.0)]
    """
    out = []
    for table, keys in _KEYS.items():
        for key, (field, scale, unit, _) in keys.items():
            va, vb = (float(_to_file(getattr(s, field), scale)) for s in (a, b))
            if abs(va - vb) > rel * max(abs(va), abs(vb)):
                out.append((f"[{table}] {key} [{unit}]", va, vb))
    return out


SENSOR_FIELDS = tuple(f.name for f in fields(ForceSensorParams))
"""The sensor's fields, each one key of a sensor file."""

__all__ = ["load_force_sensor", "force_sensor_to_toml", "resolve_force_sensor", "sensor_differences",
           "SENSOR_FIELDS"]
