"""A Scientifica manipulator (PatchStar, MicroStar, ...) on a serial port as the row's stage, beside a DAQ
that drives the piezo.

``pyserial`` (optional extra ``scientifica``) is imported only when a rig file has ``[manipulator] kind =
"scientifica"``. The controller's protocol is ASCII, each command and each answer ending in a carriage
return, an error answered ``E,<n>``: ``scientifica`` answers ``Y519`` (its identity), ``ver`` its motion
card's version (2.x counts positions in 0.1 um and reads them with ``POS``; 3.x in 0.01 um, with ``P``),
``POS`` / ``P`` the three axes' counts separated by tabs, ``UUX`` / ``UUY`` / ``UUZ`` (2.x) an axis's
user-unit scale, ``TOP`` the top speed (2.x: um/s x 2 x the axis's scale, 1000-50000; 3.x: um/s) and
``TOP n`` sets it, ``ABS x y z`` starts a move, ``S`` answers 0 once no axis moves, ``STOP`` stops one.

Opening checks the identity, reads the version and where it is, and sets the top speed to the rig
file's ``speed_um_per_s`` along the row's axis (the speed its joystick moves at too: the one it had is put
back when the rig closes). A move is sent and watched one period of the rig at a time, as the MP-285's
is, and never waits on the serial line: each period reads the sensors, writes the piezo's held voltage
and takes whatever the controller has answered; one query is in flight at a time (``S`` until it says it
stopped, then its position), so a slow line (9600 baud: about 4 ms a query) slows the watching, not the
loop. A move that stopped more than ``ARRIVE_UM`` from its target on any axis is sent again, up to
``MAX_TRIES`` in all (a controller may say it stopped while it settles). A needle force that changes by
more than ``guard_force_mn`` from the move's first reading, a move not done in its distance over its
speed plus ``timeout_s``, an error answer or the last try short of the target stops it (``STOP``) and
raises :class:`~cellpuncture.hardware.interfaces.StageFault`; a query not answered within
``REPLY_TIMEOUT_S`` is the controller lost (:class:`~cellpuncture.hardware.interfaces.DeviceGone`). A
sensor fault, a lost DAQ or Ctrl-C during the move stops it too, then goes on up.

The row runs along one axis (``axis``, ``direction``) from where the manipulator was when the rig
opened; the other two hold there.

Tested against a stand-in for the serial port that answers as the protocol above says (both card
versions); nothing here has run on a Scientifica controller.
"""

from __future__ import annotations

from ...core.errors import ConfigError
from ..interfaces import DeviceGone, StageFault
from ..rig import ManipulatorConfig
from .device import ManipulatorStage, held_periods

IDENTITY = b"Y519"
"""What a Scientifica controller answers to ``scientifica``."""
TOP_RANGE = (1000.0, 50000.0)
"""A 2.x card's ``TOP`` (its speed in um/s x 2 x the axis's user-unit scale)."""
ARRIVE_UM = 0.5
"""A move that stopped within this of its target on every axis has arrived [um]."""
MAX_TRIES = 3
"""A move short of its target is sent again, up to this many sends in all."""
REPLY_TIMEOUT_S = 1.0
"""How long an answer may take [s]."""


def _serial():
    try:
        import serial
    except ImportError:
        raise ConfigError("a [manipulator] kind = 'scientifica' needs the optional 'scientifica' extra "
                          "(pip install 'cellpuncture[scientifica]')") from None
    return serial


class ScientificaStage(ManipulatorStage):
    """The row's axis on a Scientifica manipulator (the :class:`~cellpuncture.hardware.interfaces.Stage` a
    row needs).

    Parameters
    ----------
    cfg : ManipulatorConfig
        The rig file's ``[manipulator]`` (``kind = "scientifica"``).
    rig : DeviceRig
        The DAQ rig whose sensors a move watches and whose piezo holds during it.

    Attributes
    ----------
    version : str
        Its motion card's version (``ver``).
    m_per_count : float
        Its position count [m] (0.1 um on a 2.x card, 0.01 um on a 3.x).
    origin : list of int
        Its three axes' positions when the rig opened [counts].
    moves : list of dict
        Each move's ``y_m``, ``settled_s``, ``error_m`` (where it said it arrived, against the target),
        ``tries`` and ``max_force_change_n`` (from the move's start).
    """

    def __init__(self, cfg: ManipulatorConfig, rig):
        serial = _serial()
        self.cfg, self.rig = cfg, rig
        self.axis = "xyz".index(cfg.axis)
        self._top0 = None
        try:
            self.sp = serial.Serial(cfg.port, baudrate=cfg.baud, timeout=REPLY_TIMEOUT_S)
        except Exception as exc:  # SerialException, OSError: one line
            raise ConfigError(f"manipulator: cannot open {cfg.port} ({exc})") from None
        try:
            self.sp.reset_input_buffer()
            ident = self._ask(b"scientifica")
            if ident != IDENTITY:
                raise StageFault(f"b'scientifica' answered {ident!r}, not {IDENTITY!r}")
            self.version = self._ask(b"ver").decode(errors="replace")
            try:
                major = float(self.version)
            except ValueError:
                raise StageFault(f"b'ver' answered {self.version!r}, not a version") from None
            v3 = major >= 3.0
            self.m_per_count = 1e-8 if v3 else 1e-7
            self._pos_command = b"P" if v3 else b"POS"
            self.origin = self._counts()
            top = cfg.speed_m_per_s * 1e6
            if not v3:
                uu = b"UU" + cfg.axis.upper().encode()
                scale = abs(self._number(uu))
                top *= 2.0 * scale
                if not TOP_RANGE[0] <= top <= TOP_RANGE[1]:
                    lo, hi = (t / (2.0 * scale) for t in TOP_RANGE)
                    raise ConfigError(f"manipulator: speed_um_per_s = {cfg.speed_m_per_s * 1e6:g} is out of range "
                                      f"for this Scientifica's {cfg.axis} axis (valid: {lo:.0f} <= value <= "
                                      f"{hi:.0f} um/s: TOP {TOP_RANGE[0]:.0f}-{TOP_RANGE[1]:.0f} at {uu.decode()} "
                                      f"= {scale:g})")
            top0 = self._ask(b"TOP")
            self._ask(b"TOP %d" % round(top))
            self._top0 = top0
        except ConfigError:
            self.close()
            raise
        except (StageFault, OSError) as exc:
            self.close()
            raise ConfigError(f"manipulator: the Scientifica on {cfg.port} does not answer as one ({exc})") from None
        self._ready()

    def readings(self) -> dict:
        """What ``rig check`` prints of it (um)."""
        return {"manipulator_um": [q * self.m_per_count * 1e6 for q in self.origin],
                "manipulator_count_um": self.m_per_count * 1e6, "manipulator_version": self.version}

    def _ask(self, command: bytes) -> bytes:
        """Send ``command``; its answer (before the carriage return), or a fault."""
        self.sp.write(command + b"\r")
        got = self.sp.read_until(b"\r")
        if not got.endswith(b"\r"):
            raise StageFault(f"{command!r} answered {got!r} (expected a line ending in a carriage return)")
        if got.startswith(b"E,"):
            raise StageFault(f"error {got[2:-1].decode(errors='replace')} to {command!r}")
        return got[:-1]

    def _number(self, command: bytes) -> float:
        got = self._ask(command)
        try:
            return float(got)
        except ValueError:
            raise StageFault(f"{command!r} answered {got!r}, not a number") from None

    def _parse_counts(self, line: bytes) -> list[int]:
        parts = line.split(b"\t")
        try:
            counts = [int(p) for p in parts]
        except ValueError:
            counts = []
        if len(counts) != 3:
            raise StageFault(f"{self._pos_command!r} answered {line!r} (expected three counts separated by tabs)")
        return counts

    def _counts(self) -> list[int]:
        """Its three axes' positions now [counts]."""
        return self._parse_counts(self._ask(self._pos_command))

    def _stop(self, why: str) -> None:
        """Stop a move (``STOP``; best effort) and take no more moves."""
        self.enabled = False
        try:
            self.sp.reset_input_buffer()
            self.sp.write(b"STOP\r")
            self.sp.read_until(b"\r")
        except Exception:
            pass

    def move_to(self, xyz_m) -> None:
        """Move along the row to ``(0, y, 0)`` [m] and return once the controller says it is there.

        Raises
        ------
        ConfigError
            For a target off the row or beyond the travel (nothing moved).
        StageFault
            The move failed or was stopped (too much force, too long, an error answer, short of the
            target after its tries).
        SensorTimeout, DeviceGone, KeyboardInterrupt
            From the rig or the controller, or Ctrl-C, during the move (the move stopped).
        """
        c = self.cfg
        y, limit_s = self._move(xyz_m)
        target = list(self.origin)
        target[self.axis] += c.direction * int(round(y / self.m_per_count))
        t, peak, counts, tries = self._watched(self._watch, target, limit_s)
        self.q = c.direction * (counts[self.axis] - self.origin[self.axis]) * self.m_per_count
        self.moves.append({"y_m": y, "settled_s": t, "error_m": self.q - y, "tries": tries,
                           "max_force_change_n": peak})

    def _watch(self, target: list[int], limit_s: float) -> tuple[float, float, list[int], int]:
        """Send the move, then one period at a time until it has arrived: ``(when [s], the largest change
        of the needle's force from the move's start [N], where it arrived [counts], sends)``, or a fault."""
        c = self.cfg
        move = b"ABS %d %d %d" % tuple(target)
        arrive = ARRIVE_UM * 1e-6 / self.m_per_count
        self.sp.reset_input_buffer()
        self.sp.write(move + b"\r")
        asked, asked_at, tries, answer = b"ABS", 0.0, 1, b""
        for t, guard in held_periods(self.rig, c.guard_force_n, self._fault):
            waiting = self.sp.in_waiting
            if waiting:
                answer += self.sp.read(waiting)
            if b"\r" in answer:  # the one query in flight answered: the next one sent
                line, answer = answer.split(b"\r", 1)
                if line.startswith(b"E,"):
                    self._fault(f"the manipulator answered error {line[2:].decode(errors='replace')} to "
                                f"{asked.decode()}")
                if asked == b"ABS":
                    asked = b"S"
                elif asked == b"S":
                    if not line.strip().isdigit():
                        self._fault(f"the manipulator answered {line!r} to S (expected a number: 0 once stopped)")
                    asked = b"S" if int(line) != 0 else self._pos_command
                else:
                    counts = self._parse_counts(line)  # (garbled: a fault, the move stopped)
                    off = max(abs(a - b) for a, b in zip(counts, target))
                    if off <= arrive:
                        return t, guard.peak_n, counts, tries
                    if tries >= MAX_TRIES:
                        self._fault(f"the manipulator stopped {off * self.m_per_count * 1e6:.2f} um from its "
                                    f"target after {tries} tries (within {ARRIVE_UM:g} um is there)")
                    tries += 1
                    asked = b"ABS"
                self.sp.write((move if asked == b"ABS" else asked) + b"\r")
                asked_at = t
            elif t - asked_at > REPLY_TIMEOUT_S:
                raise DeviceGone(f"manipulator: the Scientifica on {c.port} stopped answering (nothing to "
                                 f"{asked.decode()} in {REPLY_TIMEOUT_S:g} s)")
            if t > limit_s:
                self._late(limit_s)
        raise AssertionError("unreachable")  # (held_periods never ends)

    def close(self) -> None:
        """Put its top speed back (best effort) and release the serial port (safe to call twice)."""
        sp = getattr(self, "sp", None)
        if sp is None:
            return
        if self._top0 is not None:
            try:
                sp.reset_input_buffer()
                self._ask(b"TOP " + self._top0)
            except Exception:
                pass
        self.sp = None
        try:
            sp.close()
        except Exception:
            pass
