"""A Sensapex uMp manipulator on its network as the row's stage, beside a DAQ that drives the piezo.

``sensapex``, Sensapex's Python wrapper of its SDK (optional extra ``sensapex``; it brings the SDK's
``libum``), is imported only when a rig file has ``[manipulator] kind = "sensapex-ump"``. The SDK
talks to the uMp over UDP (the broadcast ``address``, the uMp's ``group``) and keeps one connection a
process (``UMP.get_ump``); positions are in micrometres, a move is ``goto_pos`` (the wrapper retries
it until it is within its threshold, then says it finished, or why it was interrupted).

The connection is opened without the wrapper's polling thread: a move is watched one period of the
rig at a time, as the MP-285's and the DAQ stage's are, and each period reads the uMp's queued status
packets (``UMP.recv_all``, which also moves the wrapper's move on) on the loop's own thread, so no
second Python thread competes with the real-time loop. Each period reads the sensors and writes the
piezo's held voltage; a needle force that changes by more than ``guard_force_mn`` from the move's
first reading, or a move not done in its distance over its speed plus ``timeout_s``, stops it
(``stop``) and raises :class:`~cellpuncture.hardware.interfaces.StageFault`; so does a move the
wrapper ends as interrupted (a target the uMp refuses, or not reached after its retries). A sensor
fault, a lost DAQ or Ctrl-C during the move stops it too, then goes on up; a uMp that stops
answering is :class:`~cellpuncture.hardware.interfaces.DeviceGone`.

The row runs along one axis (``axis``, ``direction``) from where the uMp was when the rig opened; its
other axes hold there (a fourth, the diagonal ``d`` axis of a uMp-4, is not moved).

Tested against a stand-in for ``libum`` behind the real wrapper, and with the real wrapper and its
``libum`` on a network with no uMp; nothing here has run on a uMp.
"""

from __future__ import annotations

import sys
import warnings

from ...core.errors import ConfigError
from ..rig import ManipulatorConfig
from .device import ManipulatorStage, held_periods

READ_TIMEOUT_MS = 200
"""How old a position the SDK may return from its cache before it asks the uMp [ms]."""


def _sensapex():
    try:
        import sensapex
    except ImportError:
        raise ConfigError("a [manipulator] kind = 'sensapex-ump' needs the optional 'sensapex' extra "
                          "(pip install 'cellpuncture[sensapex]')") from None
    return sensapex


def _line(exc: BaseException) -> str:
    """An SDK error in one line."""
    text = " ".join(str(a) for a in exc.args) if exc.args else type(exc).__name__
    return " ".join(text.split())


class SensapexStage(ManipulatorStage):
    """The row's axis on a Sensapex uMp (the :class:`~cellpuncture.hardware.interfaces.Stage` a row needs).

    Parameters
    ----------
    cfg : ManipulatorConfig
        The rig file's ``[manipulator]`` (``kind = "sensapex-ump"``).
    rig : DeviceRig
        The DAQ rig whose sensors a move watches and whose piezo holds during it.

    Attributes
    ----------
    origin : list of float
        Its axes' positions when the rig opened [m].
    sdk_version : str
        The SDK's version (``libum``'s).
    moves : list of dict
        Each move's ``y_m``, ``settled_s``, ``error_m`` (where it said it arrived, against the
        target) and ``max_force_change_n`` (from the move's start).
    """

    def __init__(self, cfg: ManipulatorConfig, rig):
        sensapex = _sensapex()
        self.cfg, self.rig = cfg, rig
        self.axis = "xyz".index(cfg.axis)
        self._lost_errors = (sensapex.UMError, OSError)
        where = f"the Sensapex SDK on {cfg.address} (group {cfg.group})"
        try:
            self.ump = sensapex.UMP.get_ump(address=cfg.address.encode(), group=cfg.group, start_poller=False)
        except Exception as exc:  # a libum it cannot load, of a version it does not take, or no socket
            raise ConfigError(f"manipulator: cannot open {where} ({_line(exc)})") from None
        opened = getattr(self.ump, "broadcast_address", cfg.address)
        if opened != cfg.address:
            raise ConfigError(f"manipulator: the Sensapex SDK is already open on {opened} in this process "
                              f"(one connection a process; this rig file names {cfg.address})")
        try:
            found = self.ump.list_devices()
            if cfg.device_id not in found:
                raise ConfigError(f"manipulator: no uMp {cfg.device_id} answers {where} (found: "
                                  f"{', '.join(map(str, found)) or 'none'})")
            self.dev = self.ump.get_device(cfg.device_id)
            self._log = self.ump.get_logger(cfg.device_id)
            origin_um = self._pos_um()
            self.sdk_version = self.ump.sdk_version().decode(errors="replace")
        except self._lost_errors as exc:
            raise ConfigError(f"manipulator: uMp {cfg.device_id} on {where} does not answer ({_line(exc)})") from None
        if self.axis >= len(origin_um):
            raise ConfigError(f"manipulator: uMp {cfg.device_id} has {len(origin_um)} axes (axis = {cfg.axis!r} "
                              f"is not one of them)")
        self._origin_um = origin_um
        self.origin = [p * 1e-6 for p in origin_um]
        self._ready()

    def _pos_um(self) -> list[float]:
        """Its axes' positions now [um] (the SDK's retry's warning kept off the console: a failure raises)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return list(self.dev.get_pos(timeout=READ_TIMEOUT_MS))

    def readings(self) -> dict:
        """What ``rig check`` prints of it (um)."""
        return {"manipulator_um": list(self._origin_um), "manipulator_device": self.cfg.device_id,
                "manipulator_sdk": self.sdk_version}

    def _stop(self, why: str) -> None:
        """Stop a move (best effort) and take no more moves."""
        self.enabled = False
        try:
            self.dev.stop(why)
        except Exception:
            pass

    def move_to(self, xyz_m) -> None:
        """Move along the row to ``(0, y, 0)`` [m] and return once the wrapper says it is there.

        Raises
        ------
        ConfigError
            For a target off the row or beyond the travel (nothing moved).
        StageFault
            The move failed or was stopped (too much force, too long, refused or not reached).
        SensorTimeout, DeviceGone, KeyboardInterrupt
            From the rig or the uMp, or Ctrl-C, during the move (the move stopped).
        """
        c = self.cfg
        y, limit_s = self._move(xyz_m)
        target = list(self._origin_um)
        target[self.axis] += c.direction * y * 1e6
        t, peak, arrived_um = self._watched(self._watch, target, limit_s)
        self.q = c.direction * (arrived_um - self._origin_um[self.axis]) * 1e-6
        self.moves.append({"y_m": y, "settled_s": t, "error_m": self.q - y, "max_force_change_n": peak})

    def _receive(self) -> None:
        """Read the uMp's queued packets (``recv_all``: the wrapper moves its move on, reading positions
        and sending retries). An error the wrapper meets there it would log with its traceback, hand to
        ``sys.excepthook`` and let go, leaving the move neither finished nor given up (each later period
        meeting it again, a traceback each time): it is raised here instead, once, quietly. An SDK error
        is the uMp lost (DeviceGone, from :meth:`_watched`); any other stops the move (StageFault)."""
        caught: list[BaseException] = []
        hook, disabled = sys.excepthook, self._log.disabled
        sys.excepthook = lambda typ, exc, tb: caught.append(exc)
        self._log.disabled = True
        try:
            with warnings.catch_warnings():  # (the wrapper's warning of each retried read: a failure raises)
                warnings.simplefilter("ignore")
                self.ump.recv_all()
        finally:
            sys.excepthook, self._log.disabled = hook, disabled
        if caught:
            if isinstance(caught[0], self._lost_errors):
                raise caught[0]
            self._fault(f"the Sensapex wrapper failed on the move ({type(caught[0]).__name__}: {_line(caught[0])})")

    def _lost_line(self, exc: BaseException) -> str:
        return f"manipulator: uMp {self.cfg.device_id} lost ({_line(exc)})"

    def _watch(self, target_um: list[float], limit_s: float) -> tuple[float, float, float]:
        """Send the move, then one period at a time until the wrapper says it finished: ``(when [s], the
        largest change of the needle's force from the move's start [N], where it says the row's axis
        arrived [um])``, or a fault."""
        c = self.cfg
        req = self.dev.goto_pos(target_um, c.speed_m_per_s * 1e6, simultaneous=True, linear=False)
        for t, guard in held_periods(self.rig, c.guard_force_n, self._fault):
            if not req.finished:  # (one refused as it was sent is finished already, its reason kept)
                self._receive()  # the uMp's status packets: the wrapper moves its move on
            if req.finished:
                if req.interrupted:
                    why = " ".join(str(req.interrupt_reason).split())
                    self._fault(f"the manipulator's move was interrupted: {why}")
                return t, guard.peak_n, self._pos_um()[self.axis]
            if t > limit_s:
                self._pos_um()  # a uMp that stopped answering is lost (DeviceGone), not slow
                self._late(limit_s)
        raise AssertionError("unreachable")  # (held_periods never ends)

    def close(self) -> None:
        """Let the uMp go (safe to call twice). The SDK's connection stays open for the process (the
        wrapper's one connection; it closes it at exit), so another rig of this process can use it."""
        self.dev = None
