"""The hardware-in-the-loop emulator: the plant in its own process, in real time, over UDP on loopback.

``serve`` runs the plant (and its sensor) at a fixed rate on its own clock:
every tick it applies the newest voltage it has received, advances one
period, and sends the reading to the client.  The loop therefore meets real
timing, one-way latency, and lost or late packets.  It stops by itself when
its client has sent nothing for ``idle_timeout_s`` (or says goodbye).

Packets (little-endian): command ``<qd`` = (sequence, volts), with sequence
-1 for goodbye and NaN volts for a hello that commands nothing (the emulator
streams to whoever sent it and holds its voltage); reading ``<qdd`` = (tick,
time [s], displacement [m]).  With a
row of embryos (``serve(..., row=...)``, ``hil serve --embryo STAGE``)
the emulator is a puncture rig: the needle on the force sensor's flexure and the
embryo advance with the stage (:class:`~cellpuncture.hardware.backends.sim.PuncturePlant`,
the simulator's kernel), and each reading is ``<qdddddd`` = (tick, time [s],
displacement [m], the force ADC's counts, the time of its last conversion [s], the
XYZ stage's place along the row [m], NaN while it moves, and the voltage it holds [V],
so that a client starts bumpless from a needle resting anywhere: ``serve(rest_m=...)``,
``hil serve --rest-um``).  A command with sequence
-2 moves the XYZ stage along the row to its value [m]: after the sliding
controller's settling time the embryo there is under the needle.  A command with sequence -3 asks
which force sensor the emulator runs: it answers the sender, without taking it for its client, with
:data:`SENSOR_INFO` = (-3, the :class:`~cellpuncture.plant.sensors.ForceSensorParams` fields in order
[SI]; NaN without an embryo, where it has none), and :func:`check_emulator_sensor` refuses a client
that would read its force wrong.

:class:`HilRig` is the client side behind the capability interfaces.
"""

from __future__ import annotations

import socket
import struct
import time
from numbers import Integral

import numpy as np

from ...core.errors import ConfigError, check_seed
from ...plant.amplifier import amplifier_output
from ...plant.catalogue import PlantConfig
from ...plant.piezo_stage import plant_step, rest_state, step_args
from ...plant.sensor_file import SENSOR_FIELDS, sensor_differences
from ...plant.sensors import ForceCalibration, ForceSensorParams, calibration_errors_n, sensor_reading
from ..interfaces import ROW_STAGE_TRAVEL_M, DeviceGone, SensorTimeout, check_row_target
from ..timing import wait_until
from .sim import EmbryoRow, PuncturePlant, row_move_time

CMD = struct.Struct("<qd")
MEAS = struct.Struct("<qdd")
MEAS_FORCE = struct.Struct("<qdddddd")
MOVE_SEQ = -2
"""The sequence number of a command that moves the XYZ stage (its value: the place along the row [m])."""
ASK_SENSOR_SEQ = -3
"""The sequence number of a command that asks which force sensor the emulator runs (its value: unused)."""
SENSOR_INFO = struct.Struct("<q" + "d" * len(SENSOR_FIELDS))
"""The answer: (-3, the force sensor's fields in :data:`~cellpuncture.plant.sensor_file.SENSOR_FIELDS`' order [SI],
NaN where the emulator serves no embryo)."""
SENSOR_READ_TOLERANCE_N = 1e-3
"""How far a client's counts-to-newtons map may read the emulator's force off, anywhere in its range [N]
(10 of the book's 0.1 mN resolution; a map fitted on the emulator's own sensor is within micronewtons)."""


def check_port(port: int) -> int:
    """The emulator's UDP port, checked: ``--port = 0 is out of range (valid: 1..65535)``."""
    if isinstance(port, bool) or not isinstance(port, Integral) or not 1 <= port <= 65535:
        raise ConfigError(f"--port = {port!r} is out of range (valid: 1..65535)")
    return port


def check_rate_hz(rate_hz: float) -> float:
    """A real-time rate, checked (the loop runner's and the emulator's):
    ``--rate = 0.0 is out of range (valid: 10 <= rate <= 20000 Hz)``."""
    if not 10.0 <= rate_hz <= 20000.0:
        raise ConfigError(f"--rate = {rate_hz!r} is out of range (valid: 10 <= rate <= 20000 Hz)")
    return rate_hz


def serve(port: int, plant: PlantConfig, *, rate_hz: float = 1000.0, x0: float = 10e-6, seed: int = 0,
          idle_timeout_s: float = 1.0, max_s: float = 3600.0, ready=None,
          row: EmbryoRow | None = None, sensor: ForceSensorParams = ForceSensorParams(),
          rest_m: float | None = None) -> dict:
    """Run the emulator until the client goes away; return counts of what happened.

    With ``row`` (an :class:`~cellpuncture.hardware.backends.sim.EmbryoRow`, its first embryo under the
    needle; surfaces relative to ``x0``) the emulator is a puncture rig: the needle on the force sensor's
    flexure (``sensor``) and the embryo advance with the stage, each reading carries the force
    ADC's counts (:data:`MEAS_FORCE`), and the XYZ stage moves along the row on command
    (:data:`MOVE_SEQ`).  The returned counts then include ``tears_s``: when each embryo's chorion
    tore, in the order they were under the needle, on the emulator's clock (the clock of its
    packets' times) [s], -1 where it did not; which only the emulator knows.  ``rest_m`` rests that
    needle there instead of at ``x0`` [m] (a piezo at rest at 0 V: 0; the embryos stay where ``x0``
    puts them); each reading says the voltage the emulator holds.

    Raises
    ------
    ConfigError
        For a port, rate, seed or rest out of range, or a rest without a row (before the socket is
        opened).
    """
    check_port(port)
    check_rate_hz(rate_hz)
    seed = check_seed(seed)
    if rest_m is not None:
        if row is None:
            raise ConfigError("--rest-um rests a puncture rig's needle (valid: with --embryo STAGE)")
        if not 0.0 <= rest_m <= plant.stroke_m:
            raise ConfigError(f"--rest-um = {rest_m * 1e6:g} is out of range (valid: 0 <= value <= "
                              f"{plant.stroke_m * 1e6:.4g} um, the stroke)")
    dt = 1.0 / rate_hz
    args = step_args(plant.stage, dt)
    ak = plant.amplifier.kernel_args(dt)
    sk = plant.sensor.kernel_args()
    u0, h0 = rest_state(plant.stage, x0)
    x, v, h, up, u_new = x0, 0.0, h0, u0, u0
    rng = np.random.default_rng(seed)
    # load (or compile) the kernels before announcing ready: their first call costs tens of
    # milliseconds, which the client's first read would see as a sensor timeout
    plant_step(x, v, h, up, float(amplifier_output(u_new, up, *ak)), 0.0, *args)
    sensor_reading(x, 0.0, *sk)
    needle = None
    if row is not None:
        needle = PuncturePlant(plant, dt, row.at(0.0), sensor=sensor, x0=x0, rest_m=rest_m, seed=seed)
        u_new = needle.u0
        row_move_time(row.pitch_m)  # warm too: compiling the stage's move mid-run would stall the ticks
        needle.sample()  # the readings of the first period
    stage_y, target_y, arrive = 0.0, 0.0, -1  # the XYZ stage along the row; arrive: its tick (-1: not moving)
    info = SENSOR_INFO.pack(ASK_SENSOR_SEQ, *([float(getattr(sensor, f)) for f in SENSOR_FIELDS] if row is not None
                                              else [float("nan")] * len(SENSOR_FIELDS)))
    tears: list[float] = []
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.setblocking(False)
    if ready is not None:
        ready()
    client = None
    last_heard = time.perf_counter()
    t0 = time.perf_counter()
    tick = 0
    received = stale = 0
    last_seq = -1

    def counts(reason):
        out = {"ticks": tick, "received": received, "stale": stale, "reason": reason}
        if needle is not None:
            out["tears_s"] = tears + ([needle.torn_at_s] if needle.embryo is not None else [])
        return out

    try:
        while True:
            wait_until(t0 + tick * dt, 0.3e-3)
            while True:  # drain: the newest command wins
                try:
                    data, addr = sock.recvfrom(64)
                except BlockingIOError:
                    break
                seq, volts = CMD.unpack(data[:CMD.size])
                if seq == ASK_SENSOR_SEQ:  # answered to whoever asks; the asker is not taken for the client
                    try:
                        sock.sendto(info, addr)
                    except OSError:
                        pass
                    continue
                if seq == MOVE_SEQ and needle is not None:
                    client, last_heard = addr, time.perf_counter()
                    if arrive < 0 and volts != stage_y:  # (a move commanded during a move is not taken)
                        if needle.embryo is not None:
                            tears.append(needle.torn_at_s)
                        needle.load(None)  # the dish moves away from under the needle
                        target_y, arrive = volts, tick + int(round(row_move_time(volts - stage_y) / dt))
                        stage_y = float("nan")
                    continue
                if seq < 0:
                    return counts("goodbye")
                client, last_heard = addr, time.perf_counter()
                received += 1
                if seq <= last_seq:
                    stale += 1
                elif volts == volts:  # (NaN: a hello, which commands nothing)
                    last_seq, u_new = seq, volts
                else:
                    last_seq = seq
            now = time.perf_counter()
            if client is not None and now - last_heard > idle_timeout_s:
                return counts("client gone")
            if now - t0 > max_s:
                return counts("time limit")
            if needle is None:
                u = float(amplifier_output(u_new, up, *ak))
                x, v, h = plant_step(x, v, h, up, u, 0.0, *args)
                up = u
                packet = MEAS.pack(tick, tick * dt, float(sensor_reading(x, rng.standard_normal(), *sk)))
            else:
                if arrive >= 0 and tick >= arrive:  # the stage has settled: this embryo is under the needle
                    stage_y, arrive = target_y, -1
                    needle.load(row.at(stage_y))
                needle.advance(u_new)
                y, c, t_conv = needle.sample()
                packet = MEAS_FORCE.pack(tick, tick * dt, y, c, t_conv, stage_y, u_new)
            if client is not None:
                try:
                    sock.sendto(packet, client)
                except OSError:
                    pass
            tick += 1
    finally:
        sock.close()


def emulator_sensor(port: int, timeout_s: float = 1.0) -> ForceSensorParams | None:
    """Ask the emulator at ``port`` which force sensor it runs (``None``: it serves no embryo, so it has none).

    The question goes from a socket of its own, so the emulator does not take the asker for its client.

    Raises
    ------
    SensorTimeout
        When no answer comes within ``timeout_s``.
    DeviceGone
        When nothing listens at the port.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.connect(("127.0.0.1", check_port(port)))
        sock.send(CMD.pack(ASK_SENSOR_SEQ, 0.0))
        end = time.perf_counter() + timeout_s
        while True:  # (only the answer comes to this socket; anything else is passed over)
            left = end - time.perf_counter()
            if left <= 0.0:
                raise socket.timeout
            sock.settimeout(left)
            data = sock.recv(SENSOR_INFO.size + 8)
            if len(data) == SENSOR_INFO.size and SENSOR_INFO.unpack(data)[0] == ASK_SENSOR_SEQ:
                break
    except socket.timeout:
        raise SensorTimeout(f"the emulator at port {port} did not say which force sensor it runs within "
                            f"{timeout_s * 1e3:.0f} ms") from None
    except OSError as exc:
        raise DeviceGone(f"the emulator at port {port} is gone ({exc})") from None
    finally:
        sock.close()
    values = dict(zip(SENSOR_FIELDS, SENSOR_INFO.unpack(data)[1:]))
    if values["adc_bits"] != values["adc_bits"]:
        return None
    values["adc_bits"] = int(values["adc_bits"])
    return ForceSensorParams(**values)


def check_emulator_sensor(port: int, calibration: ForceCalibration, sensor: ForceSensorParams | None = None, *,
                          words: str = "the client's", timeout_s: float = 1.0) -> ForceSensorParams:
    """The emulator's force sensor, where a client with ``calibration`` (and ``sensor``, its model of it)
    reads it right; else a one-line error, before anything moves.

    The client's map must read the emulator's force within :data:`SENSOR_READ_TOLERANCE_N` over its
    range (:func:`~cellpuncture.plant.sensors.calibration_errors_n`): a force trip read through another
    bridge's map fires at another force.  Given ``sensor`` (the model the client's laws and drop gate
    take their flexure from, ``words`` naming it), every key of the two must agree too
    (:func:`~cellpuncture.plant.sensor_file.sensor_differences`).

    Raises
    ------
    ConfigError
        Where the emulator serves no embryo, or runs another sensor (naming what differs).
    """
    emulated = emulator_sensor(port, timeout_s)
    if emulated is None:
        raise ConfigError(f"the emulator at port {port} serves no embryo, so it has no force sensor (valid: start it "
                          f"with 'cellpuncture hil serve --embryo STAGE')")
    problems = []
    force, read = max(calibration_errors_n(calibration, emulated), key=lambda fr: abs(fr[1] - fr[0]))
    if abs(read - force) > SENSOR_READ_TOLERANCE_N:
        problems.append(f"the client's calibration reads its {force * 1e3:.4g} mN as {read * 1e3:.4g} mN")
    if sensor is not None:
        problems += [f"{key} = {e:.6g} against {words} {c:.6g}" for key, e, c in sensor_differences(emulated, sensor)]
    if problems:
        raise ConfigError(f"the emulator at port {port} runs another force sensor: {'; '.join(problems)} (valid: "
                          f"the emulator's sensor, within {SENSOR_READ_TOLERANCE_N * 1e3:g} mN; give the client the "
                          f"file 'hil serve --sensor-file' was given: --sensor-file; 'cellpuncture sensor --port "
                          f"{port} --template' writes the emulator's)")
    return emulated


class _Clock:
    def now(self) -> float:
        return time.perf_counter()


FRESH_WAIT = 0.45
"""How long a read waits (spinning), as a fraction of the emulator's period, for a reading that is
just due when none has come since the last read.  The emulator and the loop run at one rate on
two clocks of one machine, so their ticks often coincide: without the wait the loop, at random,
sees a reading twice and then skips one.  Measured (fontsm-tde on the slow triangle, 1 kHz, 2000
periods, on one jittery day; in-process simulation 0.059 um): without it 170-510 readings repeated
and RMSE 0.11-0.33 um over nine runs; waiting 0.2 ms, 35-400 and 0.065-0.20 um over nine; 0.45 of
the period, 65-255 and 0.072-0.146 um over twelve."""


class HilRig:
    """The client of :func:`serve`, behind the capability interfaces.

    Parameters
    ----------
    port : int
        The emulator's UDP port on 127.0.0.1.
    plant : PlantConfig
        The emulated rig (its rest voltage at ``x0``, and the amplifier's range).
    x0 : float
        Where the emulator starts at rest [m] (a puncture emulator's packets say the voltage it
        holds, which is ``u0`` from the first read on until the first command: its needle may rest
        elsewhere, ``hil serve --rest-um``).
    fresh_wait : float
        :data:`FRESH_WAIT`, a fraction of the emulator's period (learned from its packets' tick and
        time); 0: return the newest reading at once.
    force_calibration : ForceCalibration, optional
        The counts-to-newtons map of the emulator's force sensor (an emulator serving an embryo);
        with it the rig has a ``force`` sensor, whose ``read`` gives the newest packet's force [N]
        and the time of its conversion (read the displacement first: both come in one packet),
        and a ``stage``, the emulator's XYZ stage along the row
        (:class:`~cellpuncture.hardware.interfaces.Stage`).  The first read checks that the map reads the
        emulator's sensor (:meth:`check_sensor`), unless it was checked before.
    sensor : ForceSensorParams, optional
        The client's model of the emulator's force sensor (the one its calibration was fitted on): with
        it the check also refuses an emulator whose sensor differs in any key.

    The hello (a command of NaN volts, which commands nothing; the emulator then streams) goes with
    the first read, so that compiling a controller between opening the rig and the loop's start
    cannot make the emulator give up on a silent client.
    """

    def __init__(self, port: int, plant: PlantConfig, *, x0: float = 10e-6, fresh_wait: float = FRESH_WAIT,
                 force_calibration: ForceCalibration | None = None, sensor: ForceSensorParams | None = None):
        if not 0.0 <= fresh_wait < 1.0:  # checked before the socket is opened
            raise ConfigError(f"fresh_wait = {fresh_wait!r} is out of range (valid: 0 <= fraction of the period < 1)")
        self.fresh_wait = float(fresh_wait)
        self.addr = ("127.0.0.1", check_port(port))
        self.u0 = rest_state(plant.stage, x0)[0]  # the emulator starts at rest there (a puncture one says)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(self.addr)
        self.seq = 0
        self._period = 0.0  # the emulator's, from its packets (0: not known yet)
        self.v_min, self.v_max = plant.amplifier.v_min, plant.amplifier.v_max
        self.actuator = self
        self.displacement = self
        self.clock = _Clock()
        self.lost = 0
        self.stale = 0
        self._latest = None
        self._fresh_at = 0.0
        self._last_tick = -1
        self._said_hello = False  # at the first read: the emulator gives up on a client silent for 1 s
        self._commanded = False  # a voltage written (u0 is then it, not the emulator's)
        self._force = None  # (counts, conversion time) of the newest packet that had them
        self._stage_y = float("nan")  # the XYZ stage's place along the row in the newest packet
        self.calibration = force_calibration
        self.sensor = sensor
        self.emulated_sensor: ForceSensorParams | None = None  # what the emulator said it runs (once checked)
        self.force = None if force_calibration is None else _HilForce(self)
        self.stage = None if force_calibration is None else _HilStage(self)

    def check_sensor(self, words: str = "the client's", timeout_s: float = 1.0) -> ForceSensorParams:
        """Check, once, that this client reads the emulator's force sensor right
        (:func:`check_emulator_sensor`; ``words`` names the client's sensor in its error); return it."""
        if self.emulated_sensor is None:
            self.emulated_sensor = check_emulator_sensor(self.addr[1], self.calibration, self.sensor, words=words,
                                                         timeout_s=timeout_s)
        return self.emulated_sensor

    def write(self, volts: float) -> None:
        """Send a voltage command (not acknowledged: UDP); ``u0`` is then the voltage the rig holds."""
        try:
            self.sock.send(CMD.pack(self.seq, float(volts)))
        except OSError as exc:
            raise DeviceGone(f"the emulator at {self.addr[1]} is gone ({exc})") from None
        self.seq += 1
        self.u0 = float(volts)
        self._commanded = True

    def read(self, timeout_s: float) -> tuple[float, float]:
        """The newest reading the emulator has sent (the sensor runs on its own clock).

        The first read says hello and waits for the first packet.  After that it
        returns the newest packet received so far, or, when none has come since
        the last read, waits up to ``fresh_wait`` of the emulator's period for
        one that is just due before returning the last again.

        Raises :class:`SensorTimeout` when the newest is older than
        ``timeout_s``, :class:`DeviceGone` when the emulator's port is closed, and at the first read of
        a client with a force calibration, :class:`ConfigError` where it would read the emulator's
        force wrong (:meth:`check_sensor`).
        """
        if not self._said_hello:  # hello: the emulator streams to whoever sent it
            if self.calibration is not None:
                self.check_sensor()
            try:
                self.sock.send(CMD.pack(self.seq, float("nan")))
            except OSError as exc:
                raise DeviceGone(f"the emulator at {self.addr[1]} is gone ({exc})") from None
            self.seq += 1
            self._said_hello = True
        data = None
        self.sock.setblocking(False)
        while True:  # drain to the newest
            try:
                data = self.sock.recv(64)
            except BlockingIOError:
                break
            except OSError as exc:  # connection refused: the emulator is gone
                raise DeviceGone(f"the emulator at port {self.addr[1]} is gone ({exc})") from None
        if data is None and self._latest is not None and self.fresh_wait * self._period > 0.0:
            # nothing new since the last read: the emulator's tick may be just due (its clock and
            # the loop's run at one rate, so they often coincide); wait a little for it rather
            # than take the same reading twice and the next two at once
            end = time.perf_counter() + self.fresh_wait * self._period  # spun: a socket timeout waits whole ms
            while data is None and time.perf_counter() < end:
                try:
                    data = self.sock.recv(64)
                except BlockingIOError:
                    pass
                except OSError as exc:
                    raise DeviceGone(f"the emulator at port {self.addr[1]} is gone ({exc})") from None
        now = time.perf_counter()
        if data is None and self._latest is None:
            self.sock.settimeout(timeout_s)
            try:
                data = self.sock.recv(64)
            except socket.timeout:
                raise SensorTimeout(f"no reading from the emulator within {timeout_s * 1e3:.1f} ms") from None
            except OSError as exc:
                raise DeviceGone(f"the emulator at port {self.addr[1]} is gone ({exc})") from None
        if data is not None:
            tick, t, y = MEAS.unpack(data[:MEAS.size])
            if len(data) >= MEAS_FORCE.size:
                *self._force, self._stage_y, held = MEAS_FORCE.unpack(data[:MEAS_FORCE.size])[3:]
                if not self._commanded:  # what the emulator holds, until this client commands
                    self.u0 = held
            if tick > 0:
                self._period = t / tick
            if self._last_tick >= 0 and tick > self._last_tick + 1:
                self.lost += tick - self._last_tick - 1
            self._last_tick = tick
            self._latest = (y, t)
            self._fresh_at = now
        elif now - self._fresh_at > timeout_s:
            raise SensorTimeout(f"no reading from the emulator for {(now - self._fresh_at) * 1e3:.1f} ms")
        else:
            self.stale += 1
        return self._latest

    def force_reading(self) -> tuple[float, float]:
        """The newest packet's force [N] and the time of its conversion [s]."""
        if self._force is None:
            raise SensorTimeout("the emulator sends no force reading (start it with an embryo: "
                                "hil serve --embryo STAGE)")
        c, t_conv = self._force
        return float(self.calibration.force(c)), t_conv

    def close(self) -> None:
        try:
            self.sock.send(CMD.pack(-1, 0.0))
        except OSError:
            pass
        self.sock.close()


class _HilForce:
    """The emulator's force sensor, from the packet the displacement's read took."""

    def __init__(self, rig: HilRig):
        self.rig = rig

    def read(self, timeout_s: float) -> tuple[float, float]:
        return self.rig.force_reading()


class _HilStage:
    """The emulator's XYZ stage along the row: ``move_to`` commands the move and waits (reading,
    re-sending the held voltage so that the emulator keeps its client) until the packets say it
    has settled there."""

    travel_m = ROW_STAGE_TRAVEL_M

    def __init__(self, rig: HilRig, timeout_s: float = 10.0):
        self.rig, self.timeout_s = rig, timeout_s

    def move_to(self, xyz_m) -> None:
        y = check_row_target(xyz_m)
        rig = self.rig
        try:
            rig.sock.send(CMD.pack(MOVE_SEQ, y))
        except OSError as exc:
            raise DeviceGone(f"the emulator at {rig.addr[1]} is gone ({exc})") from None
        end = time.perf_counter() + self.timeout_s
        next_hold = time.perf_counter() + 0.1
        rig.read(1.0)
        while not rig._stage_y == y:
            if time.perf_counter() > end:
                raise DeviceGone(f"the emulator's stage did not reach y = {y * 1e3:g} mm within {self.timeout_s:g} s")
            if time.perf_counter() > next_hold:
                rig.write(rig.u0)
                next_hold += 0.1
            time.sleep(1e-4)
            rig.read(1.0)

    def position(self) -> tuple[float, float, float]:
        return 0.0, self.rig._stage_y, 0.0
