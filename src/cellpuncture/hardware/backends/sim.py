"""The in-process simulator backend: the plant models behind the capability interfaces.

Each ``read`` returns the sensor reading of the current state; each ``write``
holds the voltage and advances the plant by one period (the loop's rate is the
simulator's step), so the same loop runner and controller run against it as
against a rig, without waiting for wall-clock time unless ``realtime``.

:class:`SimRig` is the stage alone (tracking); :class:`PunctureSimRig` adds the needle on the
force sensor's flexure, an embryo and the force sensor (the puncture), advanced by the same
kernel as the simulator's puncture loop (:class:`PuncturePlant`, which the real-time emulator
runs too).
"""

from __future__ import annotations

import time
from dataclasses import replace
from functools import lru_cache
from numbers import Integral

import numpy as np

from ...core.errors import ConfigError
from ...plant.amplifier import amplifier_output
from ...plant.catalogue import PlantConfig
from ...plant.contact import EmbryoModel, EmbryoParams, check_pitch
from ...plant.piezo_stage import plant_step, rest_state, step_args
from ...plant.puncture_plant import flexure_force, puncture_plant_period
from ...plant.sensors import ForceCalibration, ForceSensorParams, calibrate, force_counts, sensor_reading
from ..interfaces import ROW_STAGE_TRAVEL_M, check_row_target


class SimClock:
    """Simulated time advanced by the rig (or wall time when real-time)."""

    def __init__(self, realtime: bool):
        self.realtime = realtime
        self.t = 0.0
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0 if self.realtime else self.t


class SimRig:
    """A simulated rig at a fixed period ``dt`` [s], starting at rest at ``x0`` [m]."""

    def __init__(self, plant: PlantConfig, dt: float, *, x0: float = 10e-6, seed: int = 0,
                 realtime: bool = False):
        self.plant = plant
        self.dt = dt
        self.args = step_args(plant.stage, dt)
        self.ak = plant.amplifier.kernel_args(dt)
        self.sk = plant.sensor.kernel_args()
        u0, h0 = rest_state(plant.stage, x0)
        self.x, self.v, self.h, self.up = x0, 0.0, h0, u0
        self.u0 = u0
        self.rng = np.random.default_rng(seed)
        self.clock = SimClock(realtime)
        self.actuator = self
        self.displacement = self
        self.v_min, self.v_max = plant.amplifier.v_min, plant.amplifier.v_max

    def read(self, timeout_s: float) -> tuple[float, float]:
        """The laser reading now [m] and the time [s]."""
        y = float(sensor_reading(self.x, self.rng.standard_normal(), *self.sk))
        return y, self.clock.now()

    def write(self, volts: float) -> None:
        """Apply ``volts`` over the next period and advance the plant."""
        u = float(amplifier_output(volts, self.up, *self.ak))
        self.x, self.v, self.h = plant_step(self.x, self.v, self.h, self.up, u, 0.0, *self.args)
        self.up = u
        self.u0 = float(volts)  # the voltage it holds now
        self.clock.t += self.dt

    def close(self) -> None:
        pass


class PuncturePlant:
    """The puncture's plant, period by period: the stage under the conditions, the needle on the
    force sensor's flexure and an embryo (:func:`~cellpuncture.plant.puncture_plant.puncture_plant_period`),
    the laser (with the conditions' delay) and the force sensor's ADC at its own rate.

    Parameters
    ----------
    plant : PlantConfig
        The stage, amplifier and laser under the conditions.
    dt : float
        The period [s] (the loop's, or the emulator's).
    embryo : EmbryoParams
        The embryo, its surface relative to the start ``x0``.
    sensor : ForceSensorParams
        The force sensor (flexure, needle, bridge, ADC).
    x0 : float
        The start the embryo's surface is measured from, and where the stage rests [m].
    rest_m : float, optional
        Where the stage rests instead [m] (a piezo at rest at 0 V below the start; the embryo stays
        where ``x0`` puts it).
    seed : int
        Seed of the laser's and the ADC's noise.

    Attributes (SI): ``x``, ``tip`` (stage and needle tip), ``torn_at_s`` (the chorion's tear,
    -1 while intact; the simulator's truth, which a rig cannot know), ``tip_at_tear_m`` (where the tip
    was as the chorion tore, within its sub-step; NaN while intact), ``t``.
    """

    def __init__(self, plant: PlantConfig, dt: float, embryo: EmbryoParams, *,
                 sensor: ForceSensorParams = ForceSensorParams(), x0: float = 10e-6, rest_m: float | None = None,
                 seed: int = 0):
        self.dt = float(dt)
        self.nsub = max(1, int(np.ceil(dt / 1e-5 - 1e-9)))
        self.hsub = self.dt / self.nsub
        st = plant.stage
        self.pk = step_args(st, self.hsub) + (st.mass_kg, st.damping_ns_per_m)
        self.x_start = x0
        self.load(embryo)
        self.ak = plant.amplifier.kernel_args(dt)
        self.sk = plant.sensor.kernel_args()
        self.fk = sensor.kernel_args()
        self.ks, self.cs, self.mn = sensor.stiffness_n_per_m, sensor.damping_ns_per_m, sensor.needle_mass_kg
        self.conv_period = 1.0 / min(sensor.adc_rate_hz, 1.0 / dt)
        x_rest = x0 if rest_m is None else rest_m
        u0, h0 = rest_state(st, x_rest)
        self.u0 = u0
        self.x, self.v, self.h, self.up = x_rest, 0.0, h0, u0
        self.tip, self.tip_v = x_rest, 0.0
        self.t = 0.0
        self.rng = np.random.default_rng(seed)
        self.delayed = [x_rest] * (plant.sensor.delay_samples + 1)
        self.counts = float(force_counts(0.0, 0.0, *self.fk))
        self.conv_t = 0.0
        self._next_conv = 0.0
        # its kernels loaded (or compiled) now: a first call costs ~5 ms, which a real-time loop's first
        # period would see as an overrun (the results are dropped: the kernels are pure)
        amplifier_output(u0, u0, *self.ak)
        sensor_reading(x_rest, 0.0, *self.sk)
        flexure_force(x_rest, 0.0, x_rest, 0.0, self.ks, self.cs)
        puncture_plant_period(x_rest, 0.0, h0, u0, u0, x_rest, 0.0, -1.0, 0.0, self.hsub, 1, self.pk, self.ek,
                              self.ks, self.cs, self.mn)

    def load(self, embryo: EmbryoParams | None) -> None:
        """Put ``embryo`` (its surface relative to the start) under the needle, intact; ``None``: no embryo."""
        self.embryo = embryo
        if embryo is None:  # nothing to touch: the contact's surface at infinity
            self.ek = (1.0, 0.0, 1.0, 1e-3, 0.0, float("inf"))
        else:
            self.ek = replace(embryo, surface_m=self.x_start + embryo.surface_m).kernel_args()
        self.torn_at_s = -1.0
        self.tip_at_tear_m = float("nan")

    @property
    def surface_m(self) -> float:
        """Where the embryo under the needle has its surface [m] (infinity: none)."""
        return float(self.ek[5])

    def sample(self) -> tuple[float, float, float]:
        """The readings at the start of this period: the laser [m] (delayed), the ADC's counts held
        since its last conversion, and that conversion's time [s]."""
        self.delayed.pop(0)
        self.delayed.append(float(sensor_reading(self.x, self.rng.standard_normal(), *self.sk)))
        if self.t >= self._next_conv - 1e-12:
            f = float(flexure_force(self.x, self.v, self.tip, self.tip_v, self.ks, self.cs))
            self.counts = float(force_counts(f, self.rng.standard_normal(), *self.fk))
            self.conv_t = self.t
            self._next_conv += self.conv_period
        return self.delayed[0], self.counts, self.conv_t

    def advance(self, volts: float) -> None:
        """Hold the command ``volts`` [V] through the amplifier over one period."""
        u = float(amplifier_output(volts, self.up, *self.ak))
        self.x, self.v, self.h, self.tip, self.tip_v, self.torn_at_s, tear_y, _ = puncture_plant_period(
            self.x, self.v, self.h, self.up, u, self.tip, self.tip_v, self.torn_at_s, self.t, self.hsub,
            self.nsub, self.pk, self.ek, self.ks, self.cs, self.mn)
        if tear_y == tear_y:  # (not NaN: it tore this period)
            self.tip_at_tear_m = float(tear_y)
        self.up = u
        self.t += self.dt


class EmbryoRow:
    """A row of embryos at a pitch along y, drawn as a campaign draws them (the same embryos as
    ``cellpuncture puncture --stage STAGE --seed SEED``), one at a time as the stage reaches them.

    Parameters
    ----------
    model : EmbryoModel
        The embryos to draw from (:func:`~cellpuncture.plant.contact.resolve_embryos`).
    stage : str
        A stage of the model, or ``mixed``.
    seed : int
        The row's seed.
    pitch_m : float
        Between two embryos [m].
    field : str
        What named the stage, for the error (an option such as ``--stage``).
    first : int
        The row's embryo under the needle at y = 0 (a row resumed there; 0: its first).

    Raises
    ------
    ConfigError
        For a stage the model does not have, a pitch or a first embryo out of range.
    """

    def __init__(self, model: EmbryoModel, stage: str, *, seed: int = 0, pitch_m: float = 1.5e-3,
                 field: str = "stage", first: int = 0):
        if stage != "mixed" and stage not in model.stages:
            raise ConfigError(f"{field} = {stage!r} is not a stage (valid: {', '.join(model.stages)}, mixed)")
        if isinstance(first, bool) or not isinstance(first, Integral) or not 0 <= first <= 100_000:
            raise ConfigError(f"--first-embryo = {first!r} is out of range (valid: 0..100000)")
        self.model, self.stage, self.pitch_m = model, stage, float(check_pitch(pitch_m))
        self.first = int(first)
        self._rng = np.random.default_rng(seed)
        self._drawn: list[EmbryoParams] = []

    def at(self, y_m: float) -> EmbryoParams | None:
        """The embryo under the needle with the stage at ``y_m`` [m]: the row's ``first + round(y / pitch)``-th,
        or ``None`` between two (more than 1 um off a place of the row) or before the first."""
        k = int(round(y_m / self.pitch_m))
        if k < 0 or abs(y_m - k * self.pitch_m) > 1e-6:
            return None
        i = self.first + k
        while len(self._drawn) <= i:
            self._drawn += self.model.draw(self.stage, 1, self._rng)
        return self._drawn[i]


@lru_cache(maxsize=64)
def row_move_time(distance_m: float) -> float:
    """The XYZ stage's settling time for a move of ``distance_m`` along the row [s] (ch. 9's sliding
    controller, :func:`~cellpuncture.sim.xyz.simulate_move`); 0 for no move."""
    from ...sim.xyz import simulate_move

    return 0.0 if distance_m == 0.0 else simulate_move(abs(distance_m))


class _RowStage:
    """The simulated XYZ stage under a puncture rig: moves along the row, taking the sliding
    controller's settling time, during which the piezo holds its last command; then the embryo
    there is under the needle."""

    travel_m = ROW_STAGE_TRAVEL_M

    def __init__(self, rig: "PunctureSimRig", row: EmbryoRow | None):
        self.rig, self.row, self.y = rig, row, 0.0

    def move_to(self, xyz_m) -> None:
        y = check_row_target(xyz_m)
        periods = int(round(row_move_time(y - self.y) / self.rig.plant.dt))
        for _ in range(periods):
            self.rig.write(self.rig.u0)
        self.y = y
        self.rig.plant.load(None if self.row is None else self.row.at(y))
        self.rig._truth.clear()  # (the last embryo's)

    def position(self) -> tuple[float, float, float]:
        return 0.0, self.y, 0.0


class _Reading:
    """One of a rig's sensors: ``read`` returns what the rig sampled this period."""

    def __init__(self, rig, index: int):
        self.rig, self.index = rig, index

    def read(self, timeout_s: float) -> tuple[float, float]:
        return self.rig._sampled()[self.index]


class PunctureSimRig:
    """A simulated puncture rig: actuator, laser and force sensor on :class:`PuncturePlant`.

    ``force.read`` returns newtons through the rig's own calibration with standard weights
    (``calibration``, by default :func:`~cellpuncture.plant.sensors.calibrate` of the sensor with
    ``seed``) and the time of the ADC's last conversion, so a reader sees when it is new.  Read
    the displacement, then the force, once a period, then write: each write advances one period.

    Parameters are those of :class:`PuncturePlant`, ``realtime`` (the clock: wall time, or
    simulated time advanced by each write), and ``row``: with an :class:`EmbryoRow` (``embryo``
    then ``None``, the row's first is under the needle) the rig's ``stage`` (the XYZ stage,
    :class:`~cellpuncture.hardware.interfaces.Stage`) moves along the row to the next.
    ``u0`` is the voltage the rig holds (the rest voltage at ``x0``, or at ``rest_m``, then the last
    written).
    """

    def __init__(self, plant: PlantConfig, dt: float, embryo: EmbryoParams | None = None, *,
                 sensor: ForceSensorParams = ForceSensorParams(), x0: float = 10e-6, rest_m: float | None = None,
                 seed: int = 0, calibration: ForceCalibration | None = None, realtime: bool = False,
                 row: EmbryoRow | None = None):
        if (embryo is None) == (row is None):
            raise ConfigError("a puncture rig takes an embryo or a row of them (one of the two)")
        self.plant = PuncturePlant(plant, dt, embryo if row is None else row.at(0.0), sensor=sensor, x0=x0,
                                   rest_m=rest_m, seed=seed)
        self.stage = _RowStage(self, row)
        self.calibration = calibration if calibration is not None else calibrate(sensor, seed=seed)
        self.u0 = self.plant.u0
        self.v_min, self.v_max = plant.amplifier.v_min, plant.amplifier.v_max
        self.clock = SimClock(realtime)
        self.actuator = self
        self.displacement = _Reading(self, 0)
        self.force = _Reading(self, 1)
        self._sample = None
        self._truth: dict[float, tuple[float, float]] = {}

    def _sampled(self):
        if self._sample is None:
            y, counts, conv_t = self.plant.sample()
            t = self.clock.now()
            self._sample = ((y, t), (float(self.calibration.force(counts)), conv_t))
            self._truth[t] = (self.plant.x, self.plant.tip)
        return self._sample

    def truth(self, t_reading) -> tuple[np.ndarray, np.ndarray]:
        """The stage and the needle's tip [m] the simulator had as it sampled at the rig clock's times
        ``t_reading`` (a rig log's laser timestamps), since the embryo under the needle came there; NaN
        at a time it did not sample. What only a simulator knows (a rig estimates it:
        :mod:`~cellpuncture.puncture.rig_estimate`)."""
        nan = (float("nan"), float("nan"))
        xt = np.array([self._truth.get(float(t), nan) for t in np.atleast_1d(t_reading)], float).reshape(-1, 2)
        return xt[:, 0], xt[:, 1]

    def write(self, volts: float) -> None:
        """Apply ``volts`` over the next period and advance the plant (sampled first if not yet)."""
        self._sampled()
        self.plant.advance(volts)
        self.u0 = float(volts)
        self.clock.t += self.plant.dt
        self._sample = None

    def close(self) -> None:
        pass
