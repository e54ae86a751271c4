"""The NI-DAQmx backend: analog output to the amplifier, analog inputs for the laser and the force bridge.

``nidaqmx`` (optional extra ``hardware``) is imported only when this backend
is chosen.  Both tasks run hardware-timed single point at the rig's rate, the
mode NI recommends for control loops: each ``write``/``read`` is one sample
of the hardware clock, and a late one is reported by the driver.  Channel
names, spans and scales come from the rig file.  The call sequence is tested
against a scripted stand-in for the ``nidaqmx`` task API; tests against a
real device run only with ``pytest --daq-device NAME``.
"""

from __future__ import annotations

import time

from ...core.errors import ConfigError
from ..interfaces import DeviceGone, SensorTimeout
from ..rig import RigConfig


def _nidaqmx():
    """The ``nidaqmx`` module and its ``AcquisitionType``, imported on first use."""
    try:
        import nidaqmx
        from nidaqmx.constants import AcquisitionType
    except ImportError:
        raise ConfigError("the daqmx backend needs the optional 'hardware' extra "
                          "(pip install 'cellpuncture[hardware]') and NI-DAQmx") from None
    return nidaqmx, AcquisitionType


class _Clock:
    def now(self) -> float:
        return time.perf_counter()


class DaqmxRig:
    """Actuator and sensors on an NI DAQ, configured from a rig file."""

    def __init__(self, cfg: RigConfig):
        nidaqmx, AcquisitionType = _nidaqmx()
        self.cfg = cfg
        self.v_min, self.v_max = cfg.v_min, cfg.v_max
        self.actuator = self
        self.displacement = self
        self.clock = _Clock()
        self.u0 = 0.0
        self.ao = nidaqmx.Task()
        self.ai = nidaqmx.Task()
        try:
            self.ao.ao_channels.add_ao_voltage_chan(cfg.ao_channel, min_val=cfg.dac_v_min, max_val=cfg.dac_v_max)
            self.ai.ai_channels.add_ai_voltage_chan(cfg.ai_channel, min_val=cfg.ai_v_min, max_val=cfg.ai_v_max)
            if cfg.force_channel:
                self.ai.ai_channels.add_ai_voltage_chan(cfg.force_channel, min_val=cfg.force_v_min,
                                                        max_val=cfg.force_v_max)
            for task in (self.ao, self.ai):
                task.timing.cfg_samp_clk_timing(cfg.rate_hz, sample_mode=AcquisitionType.HW_TIMED_SINGLE_POINT)
            self.ao.start()
            self.ai.start()
        except Exception as exc:  # the driver's own errors: report one line, release the tasks
            self.close()
            raise ConfigError(f"daqmx: cannot set up the tasks ({exc})") from None
        self.force_n = float("nan")
        self._t_force = float("nan")
        self.force = _DaqForce(self) if cfg.force_channel else None

    def write(self, volts: float) -> None:
        """Command the amplifier: ``volts / gain - input_offset`` at the DAQ output; ``u0`` is then the
        voltage the rig holds."""
        try:
            self.ao.write(float(volts) / self.cfg.gain - self.cfg.input_offset_v)
        except Exception as exc:
            raise DeviceGone(f"daqmx write failed ({exc})") from None
        self.u0 = float(volts)

    def read(self, timeout_s: float) -> tuple[float, float]:
        """One sample of the inputs: the displacement [m] (the force, if wired, kept in ``force_n``)."""
        try:
            val = self.ai.read(timeout=timeout_s)
        except Exception as exc:
            raise SensorTimeout(f"daqmx read failed ({exc})") from None
        if isinstance(val, (list, tuple)):
            volts, force_v = float(val[0]), (float(val[1]) if len(val) > 1 else float("nan"))
        else:
            volts, force_v = float(val), float("nan")
        self.force_n = force_v * self.cfg.n_per_v
        self._t_force = self.clock.now()
        return volts * self.cfg.m_per_v + self.cfg.offset_m, self._t_force

    def close(self) -> None:
        """Output to 0 V, stop and release both tasks (safe to call twice)."""
        for task, zero in ((getattr(self, "ao", None), True), (getattr(self, "ai", None), False)):
            if task is None:
                continue
            try:
                if zero:  # the amplifier at 0 V
                    task.write(-self.cfg.input_offset_v)
                task.stop()
            except Exception:
                pass
            try:
                task.close()
            except Exception:
                pass
        self.ao = self.ai = None


class _DaqForce:
    """The force bridge's channel: the force [N] of the sample the displacement's read took, and its time."""

    def __init__(self, rig: DaqmxRig):
        self.rig = rig

    def read(self, timeout_s: float) -> tuple[float, float]:
        return self.rig.force_n, self.rig._t_force
