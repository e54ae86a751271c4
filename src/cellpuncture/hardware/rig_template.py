"""A rig file to start from (``cellpuncture rig init``): every table a backend reads, each key with its
default (or, where it has none, the book rig's value), its unit and its range in a comment, and a row's
mover where one is asked for.

The text is assembled from the tables below and checked by :func:`~cellpuncture.hardware.rig.parse_rig`
before it is handed out, so a template is always a rig file that loads; its channels and scales are the
book's rig (an NI PCI-6229, a gain-12 amplifier, a Keyence laser at 10 um/V) or a LabJack T7's
equivalents, to be changed to the lab's own wiring.
"""

from __future__ import annotations

from ..core.errors import ConfigError
from .rig import BACKENDS, DEVICE_BACKENDS, MANIPULATORS, RigConfig, parse_rig

_RIG = """\
[rig]
{name_line}
{backend_line}# sim | hil | daqmx | ljm
rate_hz = 1000.0           # the loop's rate [Hz] (the puncture's supervisor runs at 1 kHz)
"""

_DAQMX = """
[actuator]                 # the piezo's amplifier, driven by the DAQ's output
channel = "Dev1/ao0"
dac_v_min = -5.0           # the DAQ output's span [V] (within +/-10 V)
dac_v_max = 5.0
gain = 12.0                # the amplifier's gain [V/V] (0 < gain <= 100)
input_offset_v = 5.0       # amplifier output = gain x (DAQ output + offset): -5..5 V -> 0..120 V
v_min = 0.0                # the amplifier's output limits [V]: no command leaves them
v_max = 120.0

[displacement]             # the displacement sensor's analog output
channel = "Dev1/ai0"
input_v_min = -10.0        # the DAQ input's span [V] (within +/-10 V)
input_v_max = 10.0
scale_um_per_v = 10.0      # the sensor's [um/V]
offset_um = 0.0
latency_ms = 1.0           # how far its reading lags the force's (rig puncture's survival estimates undo it)
"""

_DAQMX_FORCE = """
[force]                    # the strain-gauge bridge's amplified output
channel = "Dev1/ai1"
input_v_min = -10.0
input_v_max = 10.0
scale_mn_per_v = 20.0      # from `cellpuncture rig calibrate-force` (standard weights)
tare_ms = 50.0             # before each puncture, at rest: the bridge's offset removed (0: none)
max_tare_mn = 20.0         # an offset beyond this stops the puncture before anything moves
flexure_n_per_mm = 10.0    # the sensor's flexure: the laws' nominal one, the drop gate's stiffness
needle_mass_g = 2.0        # what moves with the tip (needle, holder, half the flexure): the needle observer's
damping_ns_per_m = 0.18    # the flexure's damping [N s/m]: the needle observer's and the LQ way out's
"""

_LJM = """
[actuator]                 # the piezo's amplifier, driven by the T7's DAC (0-5 V)
channel = "DAC0"           # DAC0 | DAC1
gain = 24.0                # the amplifier's gain [V/V]: 0-5 V -> 0-120 V
v_min = 0.0                # the amplifier's output limits [V]: no command leaves them
v_max = 120.0

[displacement]             # the displacement sensor's analog output (single-ended)
channel = "AIN0"           # AIN0..AIN13
input_v_min = -10.0        # its span [V]: the T7's smallest range holding it is used
input_v_max = 10.0
scale_um_per_v = 10.0      # the sensor's [um/V]
offset_um = 0.0
latency_ms = 1.0           # how far its reading lags the force's (rig puncture's survival estimates undo it)

[ljm]
connection = "USB"         # USB | ETHERNET | WIFI | ANY
identifier = "ANY"         # a serial number, an IP address, a device name, or ANY
resolution_index = 1       # the inputs' (1-8, T7-Pro 1-12): higher is quieter and slower
one_transaction = true     # the output written and the inputs read in one packet a period
watchdog_s = 2             # silent this long, the T7 sets the amplifier's 0 V itself (0: left as is)
"""

_LJM_FORCE = """
[force]                    # the strain-gauge bridge's amplified output
channel = "AIN2"
input_v_min = -1.0         # its span [V]: +/-1 V reads on the T7's finer 1 V range (default +/-10 V)
input_v_max = 1.0
scale_mn_per_v = 200.0     # from `cellpuncture rig calibrate-force` (standard weights)
tare_ms = 50.0             # before each puncture, at rest: the bridge's offset removed (0: none)
max_tare_mn = 20.0         # an offset beyond this stops the puncture before anything moves
flexure_n_per_mm = 10.0    # the sensor's flexure: the laws' nominal one, the drop gate's stiffness
needle_mass_g = 2.0        # what moves with the tip (needle, holder, half the flexure): the needle observer's
damping_ns_per_m = 0.18    # the flexure's damping [N s/m]: the needle observer's and the LQ way out's
"""

_HIL = """
[hil]                      # the emulator: `cellpuncture hil serve` on this machine
port = 47000               # its UDP port (1..65535)
"""

_STAGE = """
[stage]                    # the XYZ stage's row axis (y) on the DAQ: a servo motor and its encoder
drive_channel = "Dev1/ao1" # to the motor's servo amplifier, in force (current) mode
drive_n_per_v = 4.0        # its force per volt of the DAQ output [N/V]
drive_direction = 1        # -1 where a positive drive moves the encoder's count down
drive_v_max = 5.0          # the DAQ output's limit [V]: the law's force limit is 20 N
encoder_channel = "Dev1/ctr0"
encoder_um_per_pulse = 0.02  # the scale's pitch; X4 decoding resolves a quarter of it
travel_mm = 25.0           # from where it was when the rig opened (0 < value <= 100 mm)
guard_force_mn = 10.0      # the needle's force change during a move that stops it [mN]
"""

_TRIPS = """
# [trips]                  # optional: the puncture's trip limits (rig puncture's options override them)
# force_limit_mn = 150.0   # the force trip [mN]: within what [force] reads once tared (rig check says)
# travel_limit_um = 112.0  # the piezo stage beyond this [um] (within its stroke)
# past_target_limit_um = 10.0  # after the rupture, the stage past the target by more than this [um]
# puncture_timeout_s = 0.5 # no rupture this long after the contact [s] (at most 10 s)
"""

_MOVE = """axis = "y"                 # its axis along the row (x | y | z); direction = -1 runs it the other way
direction = 1
speed_um_per_s = 2000.0    # its move speed (1 <= value <= 6550 um/s)
travel_mm = 25.0           # the farthest along the row from where it was when the rig opened (<= 100 mm)
timeout_s = 5.0            # a move not done this long after its distance at that speed is a fault
guard_force_mn = 10.0      # the needle's force change during a move that stops it [mN]
"""

_MANIPULATOR = {
    "sutter-mp285": """
[manipulator]              # a Sutter MP-285 on a serial port moves the row
kind = "sutter-mp285"
port = "/dev/ttyUSB0"      # COM3 on Windows
baud = 9600                # 1200 | 2400 | 4800 | 9600 | 19200, as its DIP switches say
""",
    "sensapex-ump": """
[manipulator]              # a Sensapex uMp on its network moves the row
kind = "sensapex-ump"
device_id = 1              # 1..254, on its touch screen
group = 0                  # 0..9 (A-J on its touch screen)
address = "169.254.255.255"  # where the SDK broadcasts (its default)
""",
    "scientifica": """
[manipulator]              # a Scientifica (PatchStar, MicroStar, ...) on a serial port moves the row
kind = "scientifica"
port = "/dev/ttyUSB0"      # COM4 on Windows
baud = 9600                # 9600 | 38400, as the controller is set
# (a 2.x motion card takes speeds of TOP 1000-50000: 78-3906 um/s at a PatchStar's 6.4 scale)
""",
}


def rig_template(backend: str, manipulator: str | None = None, daq_stage: bool = False, force: bool = True,
                 name: str = "my-rig") -> tuple[str, RigConfig]:
    """A commented rig file for ``backend`` and what it loads as.

    Parameters
    ----------
    backend : str
        ``sim``, ``hil``, ``daqmx`` or ``ljm``.
    manipulator : str, optional
        A row's manipulator (:data:`~cellpuncture.hardware.rig.MANIPULATORS`; a device backend only).
    daq_stage : bool
        The row on the NI DAQ's own servo stage instead (``[stage]``; ``daqmx`` only).
    force : bool
        The force bridge's channel (``[force]``; a device backend).
    name : str
        The rig's name.

    Returns
    -------
    text : str
        The rig file.
    cfg : RigConfig
        It, loaded (it has been checked as any rig file is).

    Raises
    ------
    ConfigError
        For a backend or a manipulator that is not one, or a combination a rig file cannot hold.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"backend = {backend!r} is not valid (valid: {', '.join(BACKENDS)})")
    if manipulator is not None and manipulator not in MANIPULATORS:
        raise ConfigError(f"manipulator = {manipulator!r} is not valid (valid: {', '.join(MANIPULATORS)})")
    if (manipulator is not None or daq_stage) and backend not in DEVICE_BACKENDS:
        raise ConfigError(f"a row's mover is for a device backend (backend = {backend!r} moves the row on the "
                          f"simulator's stage)")
    if daq_stage and backend != "daqmx":
        raise ConfigError(f"the DAQ's own stage is for the daqmx backend (backend = {backend!r}: a row on a T7 "
                          f"moves on a manipulator)")
    if daq_stage and manipulator is not None:
        raise ConfigError("the DAQ's own stage and a manipulator both move the row (valid: one of them)")
    if not name.strip() or '"' in name or "\\" in name or "\n" in name:
        raise ConfigError(f"name = {name!r} is not valid (valid: a name without quotes, backslashes or newlines)")
    parts = [_RIG.format(name_line=f'name = "{name}"', backend_line=f'backend = "{backend}"'.ljust(27))]
    if backend == "daqmx":
        parts += [_DAQMX, _DAQMX_FORCE if force else ""]
    elif backend == "ljm":
        parts += [_LJM, _LJM_FORCE if force else ""]
    elif backend == "hil":
        parts.append(_HIL)
    if daq_stage:
        parts.append(_STAGE)
    if manipulator is not None:
        parts += [_MANIPULATOR[manipulator], _MOVE]
    parts.append(_TRIPS)
    text = "".join(parts)
    return text, parse_rig(text, f"the {backend} template")
