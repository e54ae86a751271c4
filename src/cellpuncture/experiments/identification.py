"""Identification experiments: a small swept sine and a large sine, played open loop.

``cellpuncture experiment sweep`` and ``experiment sine`` call these; the
waveform goes through :mod:`~cellpuncture.control.playback` and the one
engine, so the amplifier, DAC and sensor models apply; on a rig the same
waveform goes through the real-time loop (:mod:`~cellpuncture.experiments.rig`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..control.playback import make_playback
from ..core.config import resolve_plant
from ..core.errors import out_of_range
from ..identification.data import IdentificationData
from ..plant.catalogue import DEFAULT_PLANT, PlantConfig
from ..plant.piezo_stage import bouc_wen_jump
from ..sim.engine import prepare
from ..sim.references import PiecewiseLinear

DEFAULT_NOISE_M = 0.02e-6
"""Sensor noise of the simulated experiments (1 sigma) unless told otherwise [m]."""


def sweep_waveform(t: np.ndarray, *, amplitude_v: float = 5.0, offset_v: float = 60.0,
                   f0_hz: float = 1.0, f1_hz: float = 1000.0) -> np.ndarray:
    """Exponential swept sine from ``f0_hz`` to ``f1_hz`` over ``t`` [V], starting at the offset."""
    T = float(t[-1])
    k = np.log(f1_hz / f0_hz)
    return offset_v + amplitude_v * np.sin(2 * np.pi * f0_hz * T / k * (np.exp(t / T * k) - 1.0))


def sine_waveform(t: np.ndarray, *, low_v: float = 0.0, high_v: float = 80.0,
                  frequency_hz: float = 1.0) -> np.ndarray:
    """``low + (high - low)(1 - cos 2 pi f t)/2`` [V]: starts at ``low`` at rest."""
    return low_v + (high_v - low_v) * 0.5 * (1.0 - np.cos(2 * np.pi * frequency_hz * t))


def run_waveform(u: np.ndarray, plant: PlantConfig, dt: float, *, seed: int = 0) -> IdentificationData:
    """Play ``u`` [V] open loop from rest at ``u[0]`` (reached by a slow ramp); return the record."""
    st = plant.stage
    u0 = float(u[0])
    x0 = st.d_m_per_v * u0 - bouc_wen_jump(0.0, u0, st.d_m_per_v, st.xi1, st.xi2, st.xi3)
    T = (u.size - 1) * dt
    ref = PiecewiseLinear((0.0, T), (x0, x0), name="rest")
    sim = prepare(make_playback(plant, u), ref, plant, dt=dt, seed=seed)
    run = sim.run()
    return IdentificationData(run.t, run["u"], run["y"], "simulated")


def _check(name, value, lo, hi, unit):
    if not (np.isfinite(value) and lo <= value <= hi):
        raise out_of_range(name, value, f"{lo:g} <= value <= {hi:g} {unit}")


def _plant(plant: str | PlantConfig, noise_um: float | None) -> PlantConfig:
    cfg = resolve_plant(plant) if isinstance(plant, str) else plant
    noise = DEFAULT_NOISE_M if noise_um is None else noise_um * 1e-6
    _check("--noise-um", noise * 1e6, 0.0, 10.0, "um")
    return replace(cfg, sensor=replace(cfg.sensor, noise_m=noise))


def _time_grid(dt: float, duration_s: float) -> np.ndarray:
    """The sample instants [s] of an experiment, after checking its step and duration."""
    _check("--dt", dt, 1e-6, 1e-2, "s")
    _check("--duration", duration_s, 100 * dt, 3600.0, "s")
    return np.arange(int(round(duration_s / dt)) + 1) * dt


def sweep_samples(*, v_min: float, v_max: float, amplitude_v: float = 5.0, offset_v: float = 60.0,
                  f0_hz: float = 1.0, f1_hz: float | None = None, duration_s: float = 10.0,
                  dt: float = 1e-4) -> np.ndarray:
    """The swept sine's samples [V], one every ``dt``, checked against an actuator range ``v_min..v_max``.

    ``f1_hz`` defaults to 1000 Hz, or 0.4 of the sample rate where that is lower (400 Hz at 1 kHz).

    Raises
    ------
    ConfigError
        For settings out of range (named in the message).
    """
    t = _time_grid(dt, duration_s)
    f1_hz = min(1000.0, 0.4 / dt) if f1_hz is None else f1_hz
    _check("--f0", f0_hz, 1e-3, 0.5 / dt, "Hz")
    _check("--f1", f1_hz, f0_hz * 1.0001, 0.5 / dt, "Hz")
    _check("--amplitude-v", amplitude_v, 1e-3, 60.0, "V")
    lo, hi = v_min + amplitude_v, v_max - amplitude_v
    if not (lo <= offset_v <= hi):
        raise out_of_range("--offset-v", offset_v, f"{lo:g} <= value <= {hi:g} V for a "
                           f"{amplitude_v:g} V amplitude in {v_min:g}..{v_max:g} V")
    return sweep_waveform(t, amplitude_v=amplitude_v, offset_v=offset_v, f0_hz=f0_hz, f1_hz=f1_hz)


def sine_samples(*, v_min: float, v_max: float, low_v: float = 0.0, high_v: float = 80.0,
                 frequency_hz: float = 1.0, duration_s: float = 5.0, dt: float = 1e-4) -> np.ndarray:
    """The large sine's samples [V], one every ``dt``, checked against an actuator range ``v_min..v_max``.

    Raises
    ------
    ConfigError
        For settings out of range (named in the message).
    """
    t = _time_grid(dt, duration_s)
    _check("--frequency-hz", frequency_hz, 1e-3, 0.1 / dt, "Hz")
    _check("--low-v", low_v, v_min, v_max, "V")
    _check("--high-v", high_v, low_v + 1e-3, v_max, "V")
    return sine_waveform(t, low_v=low_v, high_v=high_v, frequency_hz=frequency_hz)


def sweep_experiment(*, plant: str | PlantConfig = DEFAULT_PLANT, amplitude_v: float = 5.0,
                     offset_v: float = 60.0, f0_hz: float = 1.0, f1_hz: float | None = None,
                     duration_s: float = 10.0, dt: float = 1e-4, noise_um: float | None = None,
                     seed: int = 0) -> IdentificationData:
    """The small-signal swept sine (linear identification) on the simulator (:func:`sweep_samples`).

    Raises
    ------
    ConfigError
        For settings out of range (named in the message).
    """
    cfg = _plant(plant, noise_um)
    u = sweep_samples(v_min=cfg.amplifier.v_min, v_max=cfg.amplifier.v_max, amplitude_v=amplitude_v,
                      offset_v=offset_v, f0_hz=f0_hz, f1_hz=f1_hz, duration_s=duration_s, dt=dt)
    return run_waveform(u, cfg, dt, seed=seed)


def sine_experiment(*, plant: str | PlantConfig = DEFAULT_PLANT, low_v: float = 0.0, high_v: float = 80.0,
                    frequency_hz: float = 1.0, duration_s: float = 5.0, dt: float = 1e-4,
                    noise_um: float | None = None, seed: int = 0) -> IdentificationData:
    """The large sine (hysteresis identification, book: 0-80 V, 1 Hz) on the simulator
    (:func:`sine_samples`).

    Raises
    ------
    ConfigError
        For settings out of range (named in the message).
    """
    cfg = _plant(plant, noise_um)
    u = sine_samples(v_min=cfg.amplifier.v_min, v_max=cfg.amplifier.v_max, low_v=low_v, high_v=high_v,
                     frequency_hz=frequency_hz, duration_s=duration_s, dt=dt)
    return run_waveform(u, cfg, dt, seed=seed)


__all__ = ["sweep_experiment", "sine_experiment", "run_waveform", "sweep_waveform", "sine_waveform", "sweep_samples",
           "sine_samples"]
