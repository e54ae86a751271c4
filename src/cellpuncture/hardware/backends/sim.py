"""The in-process simulator backend: the plant models behind the capability interfaces.

Each ``read`` returns the sensor reading of the current state; each ``write``
holds the voltage and advances the plant by one period (the loop's rate is the
simulator's step), so the same loop runner and controller run against it as
against a rig, without waiting for wall-clock time unless ``realtime``.
"""

from __future__ import annotations

import time

import numpy as np

from ...plant.amplifier import amplifier_output
from ...plant.catalogue import PlantConfig
from ...plant.piezo_stage import plant_step, rest_state, step_args
from ...plant.sensors import sensor_reading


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
        self.faults: dict = {}

    def read(self, timeout_s: float) -> tuple[float, float]:
        """The laser reading now [m] and the time [s]."""
        y = float(sensor_reading(self.x, self.rng.standard_normal(), *self.sk))
        return y, self.clock.now()

    def write(self, volts: float) -> None:
        """Apply ``volts`` over the next period and advance the plant."""
        u = float(amplifier_output(volts, self.up, *self.ak))
        self.x, self.v, self.h = plant_step(self.x, self.v, self.h, self.up, u, 0.0, *self.args)
        self.up = u
        self.clock.t += self.dt

    def close(self) -> None:
        pass
