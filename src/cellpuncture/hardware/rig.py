"""Rig files (TOML): which backend, which channels, with units and limits, validated key by key.

Example (the book's rig: NI PCI-6229, a gain-12 amplifier, a Keyence laser)::

    [rig]
    name = "book-rig"
    backend = "daqmx"          # sim | hil | daqmx
    rate_hz = 1000.0

    [actuator]
    channel = "Dev1/ao0"
    dac_v_min = -5.0           # the DAQ output's span [V]
    dac_v_max = 5.0
    gain = 12.0                # amplifier gain [V/V]
    input_offset_v = 5.0       # amplifier output = gain (DAQ output + offset): -5..5 V -> 0..120 V
    v_min = 0.0                # the amplifier's output limits [V]
    v_max = 120.0

    [displacement]
    channel = "Dev1/ai0"
    input_v_min = -10.0        # the DAQ input's span [V]
    input_v_max = 10.0
    scale_um_per_v = 10.0      # the sensor's analog output [um/V]
    offset_um = 0.0

    [force]                    # optional
    channel = "Dev1/ai1"
    input_v_min = -10.0
    input_v_max = 10.0
    scale_mn_per_v = 20.0

    [hil]                      # for backend = "hil"
    port = 47000

Every table and key is checked: unknown ones, wrong types, a missing
channel, and limits beyond what the hardware can do (the PCI-6229's +/-10 V
on its inputs and outputs; an amplifier range beyond ``gain x`` the DAQ's
span) are refused with a message naming the key, the value and the range.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import ConfigError

DAQ_LIMIT_V = 10.0
"""The PCI-6229's analog input and output range is +/-10 V."""

BACKENDS = ("sim", "hil", "daqmx")

_SCHEMA = {
    "rig": {"name": (str, False), "backend": (str, True), "rate_hz": (float, False)},
    "actuator": {"channel": (str, False), "dac_v_min": (float, False), "dac_v_max": (float, False),
                 "gain": (float, False), "input_offset_v": (float, False), "v_min": (float, False),
                 "v_max": (float, False)},
    "displacement": {"channel": (str, False), "input_v_min": (float, False), "input_v_max": (float, False),
                     "scale_um_per_v": (float, False), "offset_um": (float, False)},
    "force": {"channel": (str, True), "input_v_min": (float, False), "input_v_max": (float, False),
              "scale_mn_per_v": (float, True)},
    "hil": {"port": (int, False)},
}


@dataclass(frozen=True)
class RigConfig:
    """A validated rig file (SI inside)."""

    name: str
    backend: str
    rate_hz: float
    ao_channel: str | None
    dac_v_min: float
    dac_v_max: float
    gain: float
    input_offset_v: float
    v_min: float
    v_max: float
    ai_channel: str | None
    ai_v_min: float
    ai_v_max: float
    m_per_v: float
    offset_m: float
    force_channel: str | None = None
    force_v_min: float = -10.0
    force_v_max: float = 10.0
    n_per_v: float = 0.0
    hil_port: int = 47000


def _get(tables, source):
    out = {}
    for tname, table in tables.items():
        if tname not in _SCHEMA:
            raise ConfigError(f"{source}: unknown table [{tname}] (valid: {', '.join(_SCHEMA)})")
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [{tname}] must be a table")
        for key, val in table.items():
            if key not in _SCHEMA[tname]:
                raise ConfigError(f"{source}: unknown key [{tname}] {key} (valid: {', '.join(_SCHEMA[tname])})")
            typ = _SCHEMA[tname][key][0]
            if typ is float and isinstance(val, int) and not isinstance(val, bool):
                val = float(val)
            if not isinstance(val, typ) or isinstance(val, bool):
                raise ConfigError(f"{source}: [{tname}] {key} = {val!r} must be a {typ.__name__}")
            out[(tname, key)] = val
        for key, (_, required) in _SCHEMA[tname].items():
            if required and (tname, key) not in out:
                raise ConfigError(f"{source}: [{tname}] {key} is missing")
    return out


def load_rig(path: str | Path) -> RigConfig:
    """Read and validate a rig file.

    Raises
    ------
    ConfigError
        One line naming the table, key, value and valid range.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    if "rig" not in data:
        raise ConfigError(f"{p}: [rig] is missing")
    v = _get(data, str(p))
    src = str(p)

    def g(t, k, default):
        return v.get((t, k), default)

    backend = g("rig", "backend", "sim")
    if backend not in BACKENDS:
        raise ConfigError(f"{src}: [rig] backend = {backend!r} is not valid (valid: {', '.join(BACKENDS)})")
    rate = g("rig", "rate_hz", 1000.0)
    if not (10.0 <= rate <= 20000.0):
        raise ConfigError(f"{src}: [rig] rate_hz = {rate!r} is out of range (valid: 10 <= value <= 20000)")
    cfg = dict(name=g("rig", "name", p.stem), backend=backend, rate_hz=rate,
               ao_channel=g("actuator", "channel", None), dac_v_min=g("actuator", "dac_v_min", -5.0),
               dac_v_max=g("actuator", "dac_v_max", 5.0), gain=g("actuator", "gain", 12.0),
               input_offset_v=g("actuator", "input_offset_v", 5.0),
               v_min=g("actuator", "v_min", 0.0), v_max=g("actuator", "v_max", 120.0),
               ai_channel=g("displacement", "channel", None), ai_v_min=g("displacement", "input_v_min", -10.0),
               ai_v_max=g("displacement", "input_v_max", 10.0),
               m_per_v=g("displacement", "scale_um_per_v", 10.0) * 1e-6,
               offset_m=g("displacement", "offset_um", 0.0) * 1e-6,
               force_channel=g("force", "channel", None), force_v_min=g("force", "input_v_min", -10.0),
               force_v_max=g("force", "input_v_max", 10.0), n_per_v=g("force", "scale_mn_per_v", 0.0) * 1e-3,
               hil_port=g("hil", "port", 47000))
    for t, klo, khi in (("actuator", "dac_v_min", "dac_v_max"), ("displacement", "input_v_min", "input_v_max"),
                        ("force", "input_v_min", "input_v_max")):
        lo, hi = v.get((t, klo)), v.get((t, khi))
        for k, val in ((klo, lo), (khi, hi)):
            if val is not None and not (-DAQ_LIMIT_V <= val <= DAQ_LIMIT_V):
                raise ConfigError(f"{src}: [{t}] {k} = {val!r} is beyond the DAQ "
                                  f"(valid: -{DAQ_LIMIT_V:g} <= value <= {DAQ_LIMIT_V:g} V)")
        if lo is not None and hi is not None and not lo < hi:
            raise ConfigError(f"{src}: [{t}] {klo} = {lo!r} must be below {khi} = {hi!r}")
    if not (0 < cfg["gain"] <= 100):
        raise ConfigError(f"{src}: [actuator] gain = {cfg['gain']!r} is out of range (valid: 0 < value <= 100)")
    off = cfg["input_offset_v"]
    lo_amp, hi_amp = cfg["gain"] * (cfg["dac_v_min"] + off), cfg["gain"] * (cfg["dac_v_max"] + off)
    for k in ("v_min", "v_max"):
        if not (lo_amp - 1e-9 <= cfg[k] <= hi_amp + 1e-9):
            raise ConfigError(f"{src}: [actuator] {k} = {cfg[k]!r} is beyond what the DAQ can command through "
                              f"the gain (valid: {lo_amp:g} <= value <= {hi_amp:g} V)")
    if not cfg["v_min"] < cfg["v_max"]:
        raise ConfigError(f"{src}: [actuator] v_min = {cfg['v_min']!r} must be below v_max = {cfg['v_max']!r}")
    if not (1 <= cfg["hil_port"] <= 65535):
        raise ConfigError(f"{src}: [hil] port = {cfg['hil_port']!r} is out of range (valid: 1..65535)")
    if backend == "daqmx":
        for t, k in (("actuator", "channel"), ("displacement", "channel")):
            if (t, k) not in v:
                raise ConfigError(f"{src}: [{t}] {k} is missing (the daqmx backend needs it)")
    return RigConfig(**cfg)
