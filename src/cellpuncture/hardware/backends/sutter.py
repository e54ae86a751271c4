"""A Sutter MP-285 manipulator on a serial port as the row's stage, beside a DAQ that drives the piezo.

``pyserial`` (optional extra ``sutter``) is imported only when a rig file has ``[manipulator]``.
The MP-285's serial protocol (binary, each command ending in a carriage return): ``s`` returns
its 32-byte status (``step_div``, its microsteps per micrometre, is the 16th field of
``<4B5H2B8H``), ``V`` + a 16-bit speed [um/s] sets the move speed, ``c`` returns the three axes'
positions in microsteps (``<3l``), ``m`` + three positions moves there and answers a lone
carriage return when it arrives, and Ctrl-C (``0x03``) stops a move; an error is answered by
one status byte and a carriage return.

A move is watched, one period of the rig at a time, as the DAQ stage's is: each period reads the
sensors and writes the piezo's held voltage (a hardware-timed output needs its sample); a needle
force that changes by more than ``guard_force_mn`` from the move's first reading, or a move not
done in its distance over its speed plus ``timeout_s``, stops it (Ctrl-C) and raises
:class:`~cellpuncture.hardware.interfaces.StageFault`; so does an error byte.  A sensor fault or
Ctrl-C during the move stops it too, then goes on up.
The row runs along one axis (``axis``, ``direction``) from where the manipulator was when the rig
opened; the other two hold there.

Tested against a scripted stand-in for the serial port that answers as the protocol above says;
nothing here has run on an MP-285.
"""

from __future__ import annotations

import struct

from ...core.errors import ConfigError
from ..interfaces import StageFault
from ..rig import ManipulatorConfig
from .device import ManipulatorStage, held_periods

STATUS = struct.Struct("<4B5H2B8H")
"""The MP-285's status packet (32 bytes); ``step_div`` is field 15."""
ERRORS = {0x1: "frame error", 0x2: "buffer overrun", 0x4: "bad command", 0x8: "move interrupted"}
"""The MP-285's error byte, by the bits of its low nibble (the manual's codes are the characters
``0``, ``1``, ``2``, ``4``, ``8``; ``0``, no bit, is a serial port overrun)."""
REPLY_TIMEOUT_S = 1.0
"""How long a status or position reply may take [s]."""


def _serial():
    try:
        import serial
    except ImportError:
        raise ConfigError("a [manipulator] needs the optional 'sutter' extra (pip install "
                          "'cellpuncture[sutter]')") from None
    return serial


def error_text(code: int) -> str:
    """The MP-285's error byte in words."""
    bits = [name for bit, name in ERRORS.items() if code & 0xF & bit] or ["serial port overrun"]
    return f"0x{code:02x} ({', '.join(bits)})"


class SutterStage(ManipulatorStage):
    """The row's axis on a Sutter MP-285 (the :class:`~cellpuncture.hardware.interfaces.Stage` a row needs).

    Parameters
    ----------
    cfg : ManipulatorConfig
        The rig file's ``[manipulator]``.
    rig : DeviceRig
        The DAQ rig whose sensors a move watches and whose piezo holds during it.

    Attributes
    ----------
    m_per_step : float
        The controller's microstep [m] (from its ``step_div``).
    origin : list of int
        Its three axes' positions when the rig opened [microsteps].
    moves : list of dict
        Each move's ``y_m``, ``settled_s``, ``error_m`` (where it said it arrived, against the
        target) and ``max_force_change_n`` (from the move's start).
    """

    def __init__(self, cfg: ManipulatorConfig, rig):
        serial = _serial()
        self.cfg, self.rig = cfg, rig
        self.axis = "xyz".index(cfg.axis)
        try:
            self.sp = serial.Serial(cfg.port, baudrate=cfg.baud, timeout=REPLY_TIMEOUT_S)
        except Exception as exc:  # SerialException, OSError: one line
            raise ConfigError(f"manipulator: cannot open {cfg.port} ({exc})") from None
        try:
            self.sp.reset_input_buffer()
            step_div = STATUS.unpack(self._ask(b"s\r", STATUS.size))[15]
            if step_div <= 0:
                raise StageFault(f"its status says {step_div} microsteps per um")
            self.m_per_step = 1e-6 / step_div
            self._ask(b"V" + struct.pack("<H", int(round(cfg.speed_m_per_s * 1e6))) + b"\r", 0)
            self.origin = self._steps()
        except (StageFault, OSError) as exc:
            self.close()
            raise ConfigError(f"manipulator: the MP-285 on {cfg.port} does not answer as one ({exc})") from None
        self._ready()

    def readings(self) -> dict:
        """What ``rig check`` prints of it (um)."""
        return {"manipulator_um": [q * self.m_per_step * 1e6 for q in self.origin],
                "manipulator_microstep_um": self.m_per_step * 1e6}

    def _ask(self, command: bytes, n: int) -> bytes:
        """Send ``command``; its ``n``-byte answer (before the carriage return), or a fault."""
        self.sp.write(command)
        got = self.sp.read(n + 1)
        if len(got) == 2 and got[1:] == b"\r" and n != 1:
            raise StageFault(f"error {error_text(got[0])} to {command[:1]!r}")
        if len(got) != n + 1 or got[-1:] != b"\r":
            raise StageFault(f"{command[:1]!r} answered {got!r} (expected {n} bytes and a carriage return)")
        return got[:n]

    def _steps(self) -> list[int]:
        """Its three axes' positions now [microsteps]."""
        return list(struct.unpack("<3l", self._ask(b"c\r", 12)))

    def _stop(self, why: str) -> None:
        """Stop a move (Ctrl-C; best effort) and take no more moves."""
        self.enabled = False
        try:
            self.sp.write(b"\x03")
            self.sp.read(2)
        except Exception:
            pass

    def move_to(self, xyz_m) -> None:
        """Move along the row to ``(0, y, 0)`` [m] and return once the controller says it is there.

        Raises
        ------
        ConfigError
            For a target off the row or beyond the travel (nothing moved).
        StageFault
            The move failed or was stopped (too much force, too long, an error byte).
        SensorTimeout, DeviceGone, KeyboardInterrupt
            From the rig, or Ctrl-C, during the move (the move stopped).
        """
        c = self.cfg
        y, limit_s = self._move(xyz_m)
        target = list(self.origin)
        target[self.axis] += c.direction * int(round(y / self.m_per_step))
        t, peak, steps = self._watched(self._watch, target, limit_s)
        self.q = c.direction * (steps[self.axis] - self.origin[self.axis]) * self.m_per_step
        self.moves.append({"y_m": y, "settled_s": t, "error_m": self.q - y, "max_force_change_n": peak})

    def _watch(self, target: list[int], limit_s: float) -> tuple[float, float, list[int]]:
        """Send the move, then one period at a time until its answer: ``(when it came [s], the largest
        change of the needle's force from the move's start [N], where it says it arrived [microsteps])``,
        or a fault."""
        c = self.cfg
        self.sp.reset_input_buffer()
        self.sp.write(b"m" + struct.pack("<3l", *target) + b"\r")
        answer = b""
        for t, guard in held_periods(self.rig, c.guard_force_n, self._fault):
            waiting = self.sp.in_waiting
            if waiting:
                answer += self.sp.read(waiting)
                if answer == b"\r":
                    return t, guard.peak_n, self._steps()
                if answer.endswith(b"\r"):
                    self._fault(f"the manipulator's move answered error {error_text(answer[0])}")
            if t > limit_s:
                self._late(limit_s)
        raise AssertionError("unreachable")  # (held_periods never ends)

    def close(self) -> None:
        """Release the serial port (safe to call twice)."""
        sp, self.sp = getattr(self, "sp", None), None
        if sp is not None:
            try:
                sp.close()
            except Exception:
                pass
