"""Rig files (TOML): which backend, which channels, with units and limits, validated key by key.

Example (the book's rig: NI PCI-6229, a gain-12 amplifier, a Keyence laser)::

    [rig]
    name = "book-rig"
    backend = "daqmx"          # sim | hil | daqmx | ljm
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
    latency_ms = 1.0           # how far its reading lags the force's: undone by the survival estimates (default 1)

    [force]                    # optional
    channel = "Dev1/ai1"
    input_v_min = -10.0
    input_v_max = 10.0
    scale_mn_per_v = 20.0
    tare_ms = 50.0             # before each puncture, at rest: the bridge's offset, removed (0: none)
    max_tare_mn = 20.0         # an offset beyond this stops the puncture before anything moves
    flexure_n_per_mm = 10.0    # the sensor's flexure: the laws' nominal one, the drop gate's stiffness (default 10)
    needle_mass_g = 2.0        # what moves with the tip: the needle observer's and the LQ way out's (default 2)
    damping_ns_per_m = 0.18    # the flexure's damping [N s/m]: theirs too (default 0.18)

    [stage]                    # optional (daqmx): the XYZ stage's row axis (y), for a row of embryos
    drive_channel = "Dev1/ao1" # to the motor's servo amplifier, in force (current) mode
    drive_n_per_v = 4.0        # its force per volt of the DAQ output [N/V]
    drive_direction = 1        # -1 where a positive drive moves the encoder's count down
    drive_v_max = 5.0          # the DAQ output's limit [V]: the law's force limit is 20 N
    encoder_channel = "Dev1/ctr0"
    encoder_um_per_pulse = 0.02  # the scale's pitch; X4 decoding resolves a quarter of it

    [hil]                      # for backend = "hil"
    port = 47000

    [manipulator]              # optional (daqmx, ljm), instead of [stage]: a motorized manipulator
    kind = "sutter-mp285"      # on a serial port moves along the row
    port = "/dev/ttyUSB0"      # (kind = "scientifica" too; "sensapex-ump": device_id = 1, group = 0 instead)
    axis = "y"                 # which of its axes runs along the row

    [ljm]                      # for backend = "ljm" (a LabJack T7: channels "DAC0", "AIN0", ...)
    connection = "USB"         # USB | ETHERNET | WIFI | ANY
    identifier = "ANY"         # a serial number, an IP address, a device name, or ANY
    resolution_index = 1       # the inputs' (1-8, T7-Pro 1-12): higher is quieter and slower
    one_transaction = true     # the output written and the inputs read in one packet a period
    watchdog_s = 2             # silent this long, the T7 sets the amplifier's 0 V itself (0: left as is)

The ``[stage]`` table also takes the sliding law's nominal model and gains
(``mass_kg``, ``damping_ns_per_m``, ``alpha_per_s``, ``k_n``, ``phi_mm_per_s``), the
encoder's velocity filter (``velocity_filter_ms``), the move (``move_time_s``,
``settle_um``, ``timeout_s``) and its limits (``travel_mm``, ``max_following_um``,
``guard_force_mn``), each with the default of :class:`StageConfig`.

Every table and key is checked: unknown ones, wrong types, a missing
channel, and limits beyond what the hardware can do (the PCI-6229's +/-10 V
on its inputs and outputs; the T7's 0-5 V outputs and +/-10 V inputs; an
amplifier range beyond ``gain x`` the DAQ's span) are refused with a message
naming the key, the value and the range.

With ``backend = "ljm"`` (:mod:`cellpuncture.hardware.backends.ljm`) the
actuator's channel is ``DAC0`` or ``DAC1`` (0 to 5 V: an amplifier of gain 24 and
no offset gives 0-120 V), the sensors' ``AIN0`` to ``AIN13`` (single-ended, the
range the smallest of the T7's +/-10, 1, 0.1, 0.01 V that holds the span);
it has no ``[stage]`` (a row on a T7 moves on a ``[manipulator]``).

``[trips]`` (optional, any backend) sets the puncture's trip limits on this rig, keyed and in the
units of ``rig puncture``'s options (``force_limit_mn``, ``travel_limit_um``, ``past_target_limit_um``,
``puncture_timeout_s``; :data:`~cellpuncture.puncture.options.TRIP_LIMITS`), which override them;
``rig puncture`` checks them against the stage's stroke and what ``[force]`` reads once tared
(:attr:`RigConfig.force_reads_n`).

``[manipulator]`` (:mod:`cellpuncture.hardware.backends.sutter`,
:mod:`cellpuncture.hardware.backends.sensapex`, :mod:`cellpuncture.hardware.backends.scientifica`)
also takes ``direction``, ``travel_mm``, ``speed_um_per_s``, ``timeout_s`` and ``guard_force_mn``, an
MP-285 or a Scientifica its ``baud``, a uMp its ``address``, each with the default of
:class:`ManipulatorConfig`.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..core.errors import ConfigError, check_ranges
from ..puncture.options import TRIP_LIMITS

DAQ_LIMIT_V = 10.0
"""The PCI-6229's analog input and output range is +/-10 V."""
LJM_DAC_V = (0.0, 5.0)
"""The LabJack T7's DAC0 and DAC1 span [V]."""
LJM_AIN_RANGES_V = (0.01, 0.1, 1.0, 10.0)
"""The LabJack T7's analog input ranges (+/- each) [V]."""
LJM_CONNECTIONS = ("USB", "ETHERNET", "WIFI", "ANY")

BACKENDS = ("sim", "hil", "daqmx", "ljm")
DEVICE_BACKENDS = ("daqmx", "ljm")
"""The backends that drive a real device (the others simulate one)."""

_SCHEMA = {
    "rig": {"name": (str, False), "backend": (str, True), "rate_hz": (float, False)},
    "actuator": {"channel": (str, False), "dac_v_min": (float, False), "dac_v_max": (float, False),
                 "gain": (float, False), "input_offset_v": (float, False), "v_min": (float, False),
                 "v_max": (float, False)},
    "displacement": {"channel": (str, False), "input_v_min": (float, False), "input_v_max": (float, False),
                     "scale_um_per_v": (float, False), "offset_um": (float, False), "latency_ms": (float, False)},
    "force": {"channel": (str, True), "input_v_min": (float, False), "input_v_max": (float, False),
              "scale_mn_per_v": (float, True), "tare_ms": (float, False), "max_tare_mn": (float, False),
              "flexure_n_per_mm": (float, False), "needle_mass_g": (float, False),
              "damping_ns_per_m": (float, False)},
    "hil": {"port": (int, False)},
    "trips": {t.key: (float, False) for t in TRIP_LIMITS},
    "manipulator": {"kind": (str, True), "port": (str, False), "baud": (int, False), "device_id": (int, False),
                    "address": (str, False), "group": (int, False), "axis": (str, False), "direction": (int, False),
                    "travel_mm": (float, False), "speed_um_per_s": (float, False), "timeout_s": (float, False),
                    "guard_force_mn": (float, False)},
    "ljm": {"connection": (str, False), "identifier": (str, False), "resolution_index": (int, False),
            "one_transaction": (bool, False), "watchdog_s": (int, False)},
    "stage": {"drive_channel": (str, True), "drive_n_per_v": (float, True), "drive_v_max": (float, False),
              "encoder_channel": (str, True), "encoder_um_per_pulse": (float, True),
              "encoder_clock": (str, False), "mass_kg": (float, False), "damping_ns_per_m": (float, False),
              "alpha_per_s": (float, False), "k_n": (float, False), "phi_mm_per_s": (float, False),
              "velocity_filter_ms": (float, False), "move_time_s": (float, False), "settle_um": (float, False),
              "timeout_s": (float, False), "travel_mm": (float, False), "max_following_um": (float, False),
              "guard_force_mn": (float, False), "drive_direction": (int, False)},
}

_STAGE_RANGES = {  # the file's key: (StageConfig's field, low, high, low included, to SI, the file's unit)
    "drive_n_per_v": ("drive_n_per_v", 0.0, 1000.0, False, 1.0, "N/V"),
    "drive_v_max": ("drive_v_max", 0.0, DAQ_LIMIT_V, False, 1.0, "V"),
    "encoder_um_per_pulse": ("encoder_m_per_pulse", 0.0, 1000.0, False, 1e-6, "um"),
    "mass_kg": ("mass_kg", 0.0, 100.0, False, 1.0, "kg"),
    "damping_ns_per_m": ("damping_ns_per_m", 0.0, 1e5, True, 1.0, "N s/m"),
    "alpha_per_s": ("alpha_per_s", 0.0, 1e4, False, 1.0, "1/s"),
    "k_n": ("k_n", 0.0, 1000.0, False, 1.0, "N"),
    "phi_mm_per_s": ("phi_m_per_s", 0.0, 1000.0, False, 1e-3, "mm/s"),
    "velocity_filter_ms": ("velocity_filter_s", 0.0, 100.0, True, 1e-3, "ms"),
    "move_time_s": ("move_time_s", 0.0, 60.0, False, 1.0, "s"),
    "settle_um": ("settle_m", 0.0, 1000.0, False, 1e-6, "um"),
    "timeout_s": ("timeout_s", 0.0, 60.0, False, 1.0, "s"),
    "travel_mm": ("travel_m", 0.0, 100.0, False, 1e-3, "mm"),
    "max_following_um": ("max_following_m", 0.0, 1e5, False, 1e-6, "um"),
    "guard_force_mn": ("guard_force_n", 0.0, 1000.0, False, 1e-3, "mN"),
}


@dataclass(frozen=True)
class StageConfig:
    """The XYZ stage's row axis on the DAQ (SI): a force-mode servo amplifier on an analog output, a
    linear encoder on a counter, and ch. 9's sliding law (9.8) with its nominal model and gains.

    Attributes
    ----------
    drive_channel, encoder_channel : str
        The analog output to the motor's amplifier; the counter of the encoder.
    encoder_clock : str
        The counter's sample clock (the analog input's, so both sample together).
    drive_n_per_v, drive_v_max : float
        The amplifier's force per volt [N/V]; the DAQ output's limit [V].
    drive_direction : int
        1, or -1 where a positive drive moves the stage toward the encoder's negative counts (a
        wrong sign makes the loop run away: the following error's fault stops it).
    encoder_m_per_pulse : float
        The encoder's pitch [m] (X4 decoding resolves a quarter of it).
    mass_kg, damping_ns_per_m : float
        The law's nominal model ``M0``, ``B0`` (the axis is level: ``G0 = 0``).
    alpha_per_s, k_n, phi_m_per_s : float
        The sliding gains (:class:`~cellpuncture.control.stage.StageGains`), but a boundary of
        10 mm/s instead of the simulator's 2 mm/s: at 1 kHz, with the output's one-sample delay,
        2 mm/s makes the sampled loop unstable (spectral radius 1.64), 10 mm/s gives 0.95
        (:func:`~cellpuncture.control.stage.sampled_loop_radius`; a rig file whose gains give 1
        or more is refused).
    velocity_filter_s : float
        Time constant of the low-pass on the encoder's backward difference [s] (0: none).
    move_time_s, settle_m, timeout_s : float
        The quintic's duration [s]; settled means within ``settle_m`` for 20 ms (5 um: the law,
        without integral action, leaves Coulomb friction's 1.6 um per 50 mN); a fault if not settled
        ``timeout_s`` after the quintic ends.
    travel_m, max_following_m, guard_force_n : float
        The farthest the axis may go from where it was when the rig opened [m]; the largest
        tracking error during a move [m]; the largest change of the needle's force during a move
        from its reading at the move's start [N] (a bridge's offset at rest is not a collision).
    """

    drive_channel: str
    drive_n_per_v: float
    encoder_channel: str
    encoder_m_per_pulse: float
    encoder_clock: str
    drive_v_max: float = 5.0
    mass_kg: float = 0.8
    damping_ns_per_m: float = 30.0
    alpha_per_s: float = 60.0
    k_n: float = 5.0
    phi_m_per_s: float = 10e-3
    velocity_filter_s: float = 0.0
    move_time_s: float = 0.25
    settle_m: float = 5e-6
    timeout_s: float = 5.0
    travel_m: float = 25e-3
    max_following_m: float = 200e-6
    guard_force_n: float = 10e-3
    drive_direction: int = 1

    def __post_init__(self) -> None:
        check_ranges(self, {name: (lo * k, lo_in, hi * k) for name, lo, hi, lo_in, k, _ in _STAGE_RANGES.values()},
                     prefix="stage ")
        if self.drive_direction not in (1, -1) or isinstance(self.drive_direction, bool):
            raise ConfigError(f"stage drive_direction = {self.drive_direction!r} is not valid (valid: 1, -1)")

    @property
    def force_limit_n(self) -> float:
        """The law's force limit [N]: the amplifier's force at the DAQ output's limit."""
        return self.drive_n_per_v * self.drive_v_max


MANIPULATORS = ("sutter-mp285", "sensapex-ump", "scientifica")
"""The manipulators a rig file's ``[manipulator]`` may name: a Sutter MP-285 on a serial port, a Sensapex
uMp on its network (the SDK's UDP broadcast), a Scientifica (PatchStar, MicroStar, ...) on a serial port."""
MANIPULATOR_KEYS = {"sutter-mp285": ("port", "baud"),
                    "sensapex-ump": ("device_id", "address", "group"),
                    "scientifica": ("port", "baud")}
"""The keys of ``[manipulator]`` that only some kinds take."""
SUTTER_BAUDS = (1200, 2400, 4800, 9600, 19200)
SCIENTIFICA_BAUDS = (9600, 38400)
"""A Scientifica controller's serial rates."""
SENSAPEX_BROADCAST = "169.254.255.255"
"""The Sensapex SDK's default broadcast address (its devices' link-local subnet)."""
SENSAPEX_GROUPS = 10
"""A Sensapex uMp is in one of ten groups (0-9: A-J on its touch screen)."""
SENSAPEX_MAX_ID = 254

_MANIPULATOR_RANGES = {  # the file's key: (field, low, high, low included, to SI, the file's unit)
    "travel_mm": ("travel_m", 0.0, 100.0, False, 1e-3, "mm"),
    "speed_um_per_s": ("speed_m_per_s", 1.0, 6550.0, True, 1e-6, "um/s"),
    "timeout_s": ("timeout_s", 0.0, 60.0, False, 1.0, "s"),
    "guard_force_mn": ("guard_force_n", 0.0, 1000.0, False, 1e-3, "mN"),
}


@dataclass(frozen=True)
class ManipulatorConfig:
    """A motorized manipulator that moves the row (SI).

    Attributes
    ----------
    kind : str
        Its controller (:data:`MANIPULATORS`: ``sutter-mp285``, ``sensapex-ump``, ``scientifica``).
    port : str
        The MP-285's or the Scientifica's serial port (``/dev/ttyUSB0``, ``COM3``).
    baud : int
        Its rate (an MP-285: :data:`SUTTER_BAUDS`, set by its DIP switches; a Scientifica:
        :data:`SCIENTIFICA_BAUDS`).
    device_id : int
        The uMp's device number (1-254, on its touch screen).
    address : str
        Where the Sensapex SDK broadcasts (:data:`SENSAPEX_BROADCAST`).
    group : int
        The uMp's group (0-9).
    axis : str
        Which of its axes (``x``, ``y``, ``z``) runs along the row.
    direction : int
        1, or -1 where the row runs toward its axis's negative counts.
    travel_m : float
        The farthest along the row it may go from where it was when the rig opened [m].
    speed_m_per_s : float
        Its move speed [m/s] (1-6550 um/s: the MP-285's ``V`` command; a uMp limits it to its own top
        speed).
    timeout_s : float
        A move not done this long after its distance at that speed is a fault [s].
    guard_force_n : float
        The largest change of the needle's force during a move from its reading at the move's start
        [N] (beyond it the move is stopped: a fault).
    """

    kind: str
    port: str = ""
    baud: int = 9600
    device_id: int = 1
    address: str = SENSAPEX_BROADCAST
    group: int = 0
    axis: str = "y"
    direction: int = 1
    travel_m: float = 25e-3
    speed_m_per_s: float = 2e-3
    timeout_s: float = 5.0
    guard_force_n: float = 10e-3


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
    force_tare_s: float = 0.05
    force_max_tare_n: float = 0.02
    force_flexure_n_per_m: float = 1.0e4  # the built-in sensor's flexure and needle (ForceSensorParams; tested)
    force_needle_mass_kg: float = 2.0e-3
    force_damping_ns_per_m: float = 0.18
    laser_latency_s: float = 1e-3  # how far the laser's reading lags the force's (the survival estimates undo it)
    hil_port: int = 47000
    stage: StageConfig | None = None
    ljm_connection: str = "USB"
    ljm_identifier: str = "ANY"
    ljm_resolution_index: int = 1
    ljm_one_transaction: bool = True
    ljm_watchdog_s: int = 2
    manipulator: ManipulatorConfig | None = None
    trip_limits: dict = field(default_factory=dict)

    @property
    def force_reads_n(self) -> float | None:
        """The largest force [N] its force channel reads once tared: the end of the input's span times
        the scale, less the largest offset a tare takes (``max_tare_mn``); None without a force channel.
        The reading saturates there, so that a force trip beyond it could never fire."""
        if not self.force_channel:
            return None
        return max(self.force_v_min * self.n_per_v, self.force_v_max * self.n_per_v) - self.force_max_tare_n

    @property
    def row_travel_m(self) -> float | None:
        """How far its row may run [m]: its stage's or manipulator's travel, None without either."""
        mover = self.stage or self.manipulator
        return mover.travel_m if mover is not None else None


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
            if not isinstance(val, typ) or (isinstance(val, bool) and typ is not bool):
                kind = {bool: "true or false", int: "an int"}.get(typ, f"a {typ.__name__}")
                raise ConfigError(f"{source}: [{tname}] {key} = {val!r} must be {kind}")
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
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror})") from None
    return parse_rig(text, str(p))


def parse_rig(text: str, src: str = "rig file") -> RigConfig:
    """Validate a rig file's text (``src`` names it in the messages).

    Raises
    ------
    ConfigError
        One line naming the table, key, value and valid range.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{src}: not valid TOML ({exc})") from None
    if "rig" not in data:
        raise ConfigError(f"{src}: [rig] is missing")
    v = _get(data, src)

    def g(t, k, default):
        return v.get((t, k), default)

    backend = g("rig", "backend", "sim")
    if backend not in BACKENDS:
        raise ConfigError(f"{src}: [rig] backend = {backend!r} is not valid (valid: {', '.join(BACKENDS)})")
    rate = g("rig", "rate_hz", 1000.0)
    if not (10.0 <= rate <= 20000.0):
        raise ConfigError(f"{src}: [rig] rate_hz = {rate!r} is out of range (valid: 10 <= value <= 20000)")
    cfg = dict(name=g("rig", "name", Path(src).stem), backend=backend, rate_hz=rate,
               ao_channel=g("actuator", "channel", None), dac_v_min=g("actuator", "dac_v_min", -5.0),
               dac_v_max=g("actuator", "dac_v_max", 5.0), gain=g("actuator", "gain", 12.0),
               input_offset_v=g("actuator", "input_offset_v", 5.0),
               v_min=g("actuator", "v_min", 0.0), v_max=g("actuator", "v_max", 120.0),
               ai_channel=g("displacement", "channel", None), ai_v_min=g("displacement", "input_v_min", -10.0),
               ai_v_max=g("displacement", "input_v_max", 10.0),
               m_per_v=g("displacement", "scale_um_per_v", 10.0) * 1e-6,
               offset_m=g("displacement", "offset_um", 0.0) * 1e-6,
               laser_latency_s=g("displacement", "latency_ms", RigConfig.laser_latency_s * 1e3) * 1e-3,
               force_channel=g("force", "channel", None), force_v_min=g("force", "input_v_min", -10.0),
               force_v_max=g("force", "input_v_max", 10.0), n_per_v=g("force", "scale_mn_per_v", 0.0) * 1e-3,
               force_tare_s=g("force", "tare_ms", 50.0) * 1e-3, force_max_tare_n=g("force", "max_tare_mn", 20.0) * 1e-3,
               force_flexure_n_per_m=g("force", "flexure_n_per_mm", RigConfig.force_flexure_n_per_m * 1e-3) * 1e3,
               force_needle_mass_kg=g("force", "needle_mass_g", RigConfig.force_needle_mass_kg * 1e3) * 1e-3,
               force_damping_ns_per_m=g("force", "damping_ns_per_m", RigConfig.force_damping_ns_per_m),
               hil_port=g("hil", "port", 47000))
    if backend == "ljm":  # the T7's output span, unless the file narrows it
        for k, default in zip(("dac_v_min", "dac_v_max"), LJM_DAC_V):
            cfg[k] = g("actuator", k, default)
        cfg["input_offset_v"] = g("actuator", "input_offset_v", 0.0)
        cfg["gain"] = g("actuator", "gain", 24.0)
        cfg.update(_ljm(v, src))
    for t, klo, khi in (("actuator", "dac_v_min", "dac_v_max"), ("displacement", "input_v_min", "input_v_max"),
                        ("force", "input_v_min", "input_v_max")):
        lo, hi = v.get((t, klo)), v.get((t, khi))
        span, what = (LJM_DAC_V, "the T7's DAC") if backend == "ljm" and t == "actuator" else \
            ((-DAQ_LIMIT_V, DAQ_LIMIT_V), "the T7's inputs" if backend == "ljm" else "the DAQ")
        for k, val in ((klo, lo), (khi, hi)):
            if val is not None and not (span[0] <= val <= span[1]):
                raise ConfigError(f"{src}: [{t}] {k} = {val!r} is beyond {what} "
                                  f"(valid: {span[0]:g} <= value <= {span[1]:g} V)")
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
    for k, lo, lo_in, hi, unit in (("tare_ms", 0.0, True, 1000.0, "ms"), ("max_tare_mn", 0.0, False, 200.0, "mN"),
                                   *_sensor_ranges()):
        if ("force", k) in v:
            _in_range(src, "force", k, v[("force", k)], lo, lo_in, hi, unit)
    if ("displacement", "latency_ms") in v:
        _in_range(src, "displacement", "latency_ms", v[("displacement", "latency_ms")], 0.0, True, 1000.0, "ms")
    cfg["trip_limits"] = _trips(v, src)
    if not (1 <= cfg["hil_port"] <= 65535):
        raise ConfigError(f"{src}: [hil] port = {cfg['hil_port']!r} is out of range (valid: 1..65535)")
    if backend in DEVICE_BACKENDS:
        for t, k in (("actuator", "channel"), ("displacement", "channel")):
            if (t, k) not in v:
                raise ConfigError(f"{src}: [{t}] {k} is missing (the {backend} backend needs it)")
    if backend == "ljm":
        _ljm_channels(cfg, src)
    elif "ljm" in data:
        raise ConfigError(f"{src}: [ljm] is for the ljm backend (backend = {backend!r})")
    if "manipulator" in data:
        if backend not in DEVICE_BACKENDS:
            raise ConfigError(f"{src}: [manipulator] is for a device backend (backend = {backend!r}: its stage is "
                              f"the simulator's)")
        if "stage" in data:
            raise ConfigError(f"{src}: [stage] and [manipulator] both move the row (valid: one of them)")
        cfg["manipulator"] = _manipulator(v, src)
    if "stage" in data:
        if backend == "ljm":
            raise ConfigError(f"{src}: [stage] is not driven by the ljm backend (the T7's outputs span 0-5 V; a "
                              f"servo amplifier's force needs both signs): a row needs a [manipulator], or the "
                              f"daqmx backend's stage")
        if backend != "daqmx":
            raise ConfigError(f"{src}: [stage] is for the daqmx backend (backend = {backend!r}: its stage is "
                              f"the simulator's)")
        cfg["stage"] = _stage(v, src, cfg["ai_channel"], cfg["ao_channel"], rate)
    return RigConfig(**cfg)


def _trips(v: dict, src: str) -> dict[str, float]:
    """The ``[trips]`` table given, ``settings field: value`` [SI], each positive and at most its
    :attr:`~cellpuncture.puncture.options.SettingOption.most` (its range against the stage and the bridge
    is checked where a puncture starts: ``rig puncture``)."""
    out = {}
    for t in TRIP_LIMITS:
        if ("trips", t.key) in v:
            out[t.field] = _in_range(src, "trips", t.key, v[("trips", t.key)], 0.0, False, t.most * t.scale,
                                     t.unit) / t.scale
    return out


def _manipulator(v: dict, src: str) -> ManipulatorConfig:
    """The ``[manipulator]`` table, each key checked, in SI."""
    kind = v[("manipulator", "kind")]
    if kind not in MANIPULATORS:
        raise ConfigError(f"{src}: [manipulator] kind = {kind!r} is not valid (valid: {', '.join(MANIPULATORS)})")
    for key in dict.fromkeys(k for keys in MANIPULATOR_KEYS.values() for k in keys):  # each once, in order
        if key not in MANIPULATOR_KEYS[kind] and ("manipulator", key) in v:
            kinds = " or ".join(repr(k) for k, ks in MANIPULATOR_KEYS.items() if key in ks)
            raise ConfigError(f"{src}: [manipulator] {key} is for kind = {kinds} (this one is {kind!r}: "
                              f"valid keys {', '.join(MANIPULATOR_KEYS[kind])})")
    si: dict = {}
    for key, (name, lo, hi, lo_in, scale, unit) in _MANIPULATOR_RANGES.items():
        if ("manipulator", key) in v:
            si[name] = _in_range(src, "manipulator", key, v[("manipulator", key)], lo, lo_in, hi, unit) * scale
    axis = v.get(("manipulator", "axis"), "y")
    if axis not in ("x", "y", "z"):
        raise ConfigError(f"{src}: [manipulator] axis = {axis!r} is not valid (valid: x, y, z)")
    direction = v.get(("manipulator", "direction"), 1)
    if direction not in (1, -1):
        raise ConfigError(f"{src}: [manipulator] direction = {direction!r} is not valid (valid: 1, -1)")
    si.update(kind=kind, axis=axis, direction=direction)
    if kind == "sensapex-ump":
        return ManipulatorConfig(**si, **_sensapex(v, src))
    return ManipulatorConfig(**si, **_serial_port(v, src, kind, SUTTER_BAUDS if kind == "sutter-mp285"
                                                  else SCIENTIFICA_BAUDS))


def _serial_port(v: dict, src: str, kind: str, bauds: tuple[int, ...]) -> dict:
    """A serial manipulator's port and rate (one of ``bauds``)."""
    if ("manipulator", "port") not in v:
        raise ConfigError(f"{src}: [manipulator] port is missing (kind = {kind!r} needs its serial port)")
    port = v[("manipulator", "port")].strip()
    if not port:
        raise ConfigError(f"{src}: [manipulator] port = '' is empty (valid: a serial port, e.g. /dev/ttyUSB0)")
    baud = v.get(("manipulator", "baud"), 9600)
    if baud not in bauds:
        raise ConfigError(f"{src}: [manipulator] baud = {baud!r} is not valid "
                          f"(valid: {', '.join(map(str, bauds))})")
    return {"port": port, "baud": baud}


def _sensapex(v: dict, src: str) -> dict:
    """A uMp's device number and group, and the SDK's broadcast address."""
    dev = v.get(("manipulator", "device_id"), 1)
    if not 1 <= dev <= SENSAPEX_MAX_ID:
        raise ConfigError(f"{src}: [manipulator] device_id = {dev!r} is out of range (valid: 1..{SENSAPEX_MAX_ID})")
    group = v.get(("manipulator", "group"), 0)
    if not 0 <= group < SENSAPEX_GROUPS:
        raise ConfigError(f"{src}: [manipulator] group = {group!r} is out of range "
                          f"(valid: 0..{SENSAPEX_GROUPS - 1})")
    address = v.get(("manipulator", "address"), SENSAPEX_BROADCAST).strip()
    parts = address.split(".")
    if len(parts) != 4 or not all(p.isdigit() and int(p) <= 255 for p in parts):
        raise ConfigError(f"{src}: [manipulator] address = {address!r} is not valid (valid: an IPv4 broadcast "
                          f"address, e.g. {SENSAPEX_BROADCAST})")
    return {"device_id": dev, "address": address, "group": group}


def _ljm(v: dict, src: str) -> dict:
    """The ``[ljm]`` table: how to open the T7, its inputs' resolution, one packet a period or two."""
    conn = v.get(("ljm", "connection"), "USB").upper()
    if conn not in LJM_CONNECTIONS:
        raise ConfigError(f"{src}: [ljm] connection = {conn!r} is not valid (valid: {', '.join(LJM_CONNECTIONS)})")
    res = v.get(("ljm", "resolution_index"), 1)
    if not 1 <= res <= 12:
        raise ConfigError(f"{src}: [ljm] resolution_index = {res!r} is out of range (valid: 1..8 on a T7, "
                          f"1..12 on a T7-Pro)")
    ident = v.get(("ljm", "identifier"), "ANY")
    if not ident.strip():
        raise ConfigError(f"{src}: [ljm] identifier = {ident!r} is empty (valid: a serial number, an IP "
                          f"address, a device name, or ANY)")
    dog = v.get(("ljm", "watchdog_s"), 2)
    if not 0 <= dog <= 3600:
        raise ConfigError(f"{src}: [ljm] watchdog_s = {dog!r} is out of range (valid: 0..3600 s; 0 leaves the "
                          f"T7's watchdog as it is)")
    return {"ljm_connection": conn, "ljm_identifier": ident.strip(), "ljm_resolution_index": res,
            "ljm_one_transaction": v.get(("ljm", "one_transaction"), True), "ljm_watchdog_s": dog}


def _ljm_channels(cfg: dict, src: str) -> None:
    """The T7's channel names: the actuator on ``DAC0``/``DAC1``, the sensors on ``AIN0``-``AIN13``, no
    two inputs on one channel."""
    if cfg["ao_channel"] not in ("DAC0", "DAC1"):
        raise ConfigError(f"{src}: [actuator] channel = {cfg['ao_channel']!r} is not a T7 output "
                          f"(valid: DAC0, DAC1)")
    ains = [f"AIN{i}" for i in range(14)]
    for t, key in (("displacement", "ai_channel"), ("force", "force_channel")):
        ch = cfg[key]
        if ch is not None and ch not in ains:
            raise ConfigError(f"{src}: [{t}] channel = {ch!r} is not a T7 input (valid: AIN0..AIN13)")
    if cfg["force_channel"] == cfg["ai_channel"]:
        raise ConfigError(f"{src}: [force] channel = {cfg['force_channel']!r} is the displacement's too "
                          f"(valid: another AIN)")


def ljm_ain_range(v_min: float, v_max: float) -> float:
    """The smallest T7 input range (+/- [V]) that holds ``v_min..v_max``."""
    need = max(abs(v_min), abs(v_max))
    return next(r for r in LJM_AIN_RANGES_V if need <= r + 1e-12)


def _sensor_ranges() -> tuple[tuple[str, float, bool, float, str], ...]:
    """The ``[force]`` keys that describe the sensor's flexure and needle, with the force sensor's own valid
    ranges (:class:`~cellpuncture.plant.sensors.ForceSensorParams`) in a sensor file's units (its
    ``[flexure]`` keys: the same quantities, ``flexure_n_per_mm`` there ``stiffness_n_per_mm``)."""
    from ..plant.sensor_file import _KEYS, _to_file  # (here: importing this module imports no kernels)
    from ..plant.sensors import _FORCE_SENSOR_RANGES

    out = []
    for key, file_key in (("flexure_n_per_mm", "stiffness_n_per_mm"), ("needle_mass_g", "needle_mass_g"),
                          ("damping_ns_per_m", "damping_ns_per_m")):
        name, scale, unit, _ = _KEYS["flexure"][file_key]
        lo, lo_in, hi = _FORCE_SENSOR_RANGES[name]
        out.append((key, _to_file(lo, scale), lo_in, _to_file(hi, scale), unit))
    return tuple(out)


def _in_range(src: str, table: str, key: str, val: float, lo: float, lo_in: bool, hi: float, unit: str) -> float:
    """``val`` of ``[table] key``, refused in one line unless ``lo < val`` (``<=`` with ``lo_in``) and
    ``val <= hi`` (NaN fails)."""
    if not ((lo <= val if lo_in else lo < val) and val <= hi):
        raise ConfigError(f"{src}: [{table}] {key} = {val!r} is out of range "
                          f"(valid: {lo:g} {'<=' if lo_in else '<'} value <= {hi:g} {unit})")
    return val


def _stage(v: dict, src: str, ai_channel: str, ao_channel: str, rate_hz: float) -> StageConfig:
    """The ``[stage]`` table, each number checked against its range, in SI (a key left out takes
    :class:`StageConfig`'s default); the drive on the actuator's device; the law's sampled loop
    stable at the rig's rate."""
    si = {}
    for key, (name, lo, hi, lo_in, scale, unit) in _STAGE_RANGES.items():
        if ("stage", key) in v:
            si[name] = _in_range(src, "stage", key, v[("stage", key)], lo, lo_in, hi, unit) * scale
    drive = v[("stage", "drive_channel")]
    device = ao_channel.split("/")[0]
    if drive.split("/")[0] != device or drive == ao_channel:
        raise ConfigError(f"{src}: [stage] drive_channel = {drive!r} must be another output of the actuator's "
                          f"device {device!r} (the two share one output task and its clock)")
    direction = v.get(("stage", "drive_direction"), 1)
    if direction not in (1, -1):
        raise ConfigError(f"{src}: [stage] drive_direction = {direction!r} is not valid (valid: 1, -1)")
    si["drive_direction"] = direction
    clock = v.get(("stage", "encoder_clock"), "/" + ai_channel.split("/")[0] + "/ai/SampleClock")
    st = StageConfig(drive_channel=drive, encoder_channel=v[("stage", "encoder_channel")], encoder_clock=clock, **si)
    check_stage_loop(st, rate_hz, f"{src}: [stage]")
    return st


def check_stage_loop(st: StageConfig, rate_hz: float, where: str = "stage") -> None:
    """Refuse stage gains whose sampled loop is unstable at ``rate_hz``
    (:func:`~cellpuncture.control.stage.sampled_loop_radius` of 1 or more, with the nominal model and
    the output's one-sample delay), naming the radius and the two gains that set it."""
    from ..control.stage import StageGains, sampled_loop_radius

    radius = sampled_loop_radius(st.mass_kg, st.damping_ns_per_m, StageGains(st.alpha_per_s, st.k_n, st.phi_m_per_s),
                                 1.0 / rate_hz, velocity_filter_s=st.velocity_filter_s)
    if not radius < 1.0:
        raise ConfigError(f"{where} the sliding law is unstable sampled at {rate_hz:g} Hz (spectral radius "
                          f"{radius:.3f}, valid: < 1, with the nominal model and the output's one-sample delay): "
                          f"raise phi_mm_per_s = {st.phi_m_per_s * 1e3:g} or lower k_n = {st.k_n:g}")
