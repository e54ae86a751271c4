"""An identification experiment's waveform played on a rig, in the real-time loop.

The same waveform as on the simulator (:mod:`~cellpuncture.experiments.identification`)
goes through the playback "controller" and the loop runner
(:func:`~cellpuncture.hardware.loop.run_loop`), so a lab identifies its own
stage from its own rig's record with ``cellpuncture identify``.  A ramp leads
in from the voltage the rig holds to the waveform's first sample (at most
``lead_rate_v_per_s``), then the rig rests there for ``hold_s``; the record is
the waveform's part alone, time from 0 at its first sample.  A loop that stops
safely (a timeout, the device gone, Ctrl-C, overruns) keeps what it recorded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.playback import make_playback
from ..core.errors import ConfigError
from ..hardware.loop import LoopSettings, run_loop
from ..identification.data import MIN_SAMPLES, IdentificationData
from ..plant.catalogue import PlantConfig
from ..sim.references import PiecewiseLinear

LEAD_RATE_V_PER_S = 60.0
"""The lead-in ramp's fastest slope [V/s] (a 0-80 V span in 1.3 s: no step, no ring)."""
HOLD_S = 0.5
"""The rest at the waveform's first sample before it starts [s] (the stage's creep and ring settle)."""


@dataclass
class RigExperiment:
    """What a waveform on a rig recorded, and how the loop ended.

    Attributes
    ----------
    data : IdentificationData or None
        The waveform's part of the record (``None`` when the loop stopped before
        :data:`~cellpuncture.identification.data.MIN_SAMPLES` of it).
    samples, planned : int
        Samples of the waveform recorded, and planned.
    safe_stop : bool
        The loop ended in its safe stop (``stop_reason`` says why).
    stop_reason : str
        ``completed`` or the loop's reason.
    lead_s : float
        The lead-in ramp and rest before the waveform [s].
    lateness_p99_us, overruns : float, int
        The loop's timing.
    """

    data: IdentificationData | None
    samples: int
    planned: int
    safe_stop: bool
    stop_reason: str
    lead_s: float
    lateness_p99_us: float
    overruns: int

    def summary(self) -> dict:
        """The printed figures (us, V)."""
        d = self.data
        return {"samples": self.samples, "planned": self.planned, "lead_s": self.lead_s,
                "u_min_v": float(d.u.min()) if d is not None else None,
                "u_max_v": float(d.u.max()) if d is not None else None,
                "lateness_p99_us": self.lateness_p99_us, "overruns": self.overruns,
                "safe_stop": self.safe_stop, "stop_reason": self.stop_reason}


def lead_in(u_from: float, u_to: float, dt: float, *, rate_v_per_s: float = LEAD_RATE_V_PER_S,
            hold_s: float = HOLD_S) -> np.ndarray:
    """The samples [V] from the voltage held to the waveform's first: a ramp of at most
    ``rate_v_per_s``, then ``hold_s`` at ``u_to`` (each sample one period ``dt``)."""
    n_ramp = max(1, int(np.ceil(abs(u_to - u_from) / (rate_v_per_s * dt))))
    ramp = u_from + (u_to - u_from) * np.arange(1, n_ramp + 1) / n_ramp
    return np.concatenate([ramp, np.full(int(round(hold_s / dt)), u_to)])


def waveform_on_rig(u: np.ndarray, rig, rate_hz: float, model: PlantConfig, *, realtime: bool,
                    source: str = "rig") -> RigExperiment:
    """Play ``u`` [V] (one sample a period at ``rate_hz``) open loop on ``rig`` after the lead-in.

    Parameters
    ----------
    u : ndarray
        The waveform [V].
    rig : Rig
        Any backend's rig (:class:`~cellpuncture.hardware.interfaces.Rig`).
    rate_hz : float
        The loop's rate: the waveform's sample rate.
    model : PlantConfig
        Whose amplifier range the playback clamps to (the rig's range clamps too).
    realtime : bool
        Wait for the wall clock (False only for the in-process simulator).
    source : str
        The record's source (a backend's name).

    Raises
    ------
    ConfigError
        For a waveform beyond the rig's actuator range (nothing written).
    """
    u = np.asarray(u, dtype=float)
    lo, hi = rig.actuator.v_min, rig.actuator.v_max
    if not (np.all(np.isfinite(u)) and u.min() >= lo and u.max() <= hi):
        raise ConfigError(f"the waveform spans {np.nanmin(u):g}..{np.nanmax(u):g} V, beyond the rig's actuator "
                          f"(valid: {lo:g} <= u <= {hi:g} V)")
    dt = 1.0 / rate_hz
    lead = lead_in(float(getattr(rig, "u0", 0.0)), float(u[0]), dt)
    full = np.concatenate([lead, u])
    n = full.size
    T = n * dt
    res = run_loop(make_playback(model, full), rig, PiecewiseLinear((0.0, T), (0.0, 0.0), name="open loop"),
                   LoopSettings(rate_hz=rate_hz, duration_s=T, realtime=realtime))
    m = lead.size
    got = max(0, res.t.size - m)
    data = None
    if got >= MIN_SAMPLES:
        data = IdentificationData(res.t[m:] - res.t[m], res.u[m:], res.y[m:], source)
    s = res.summary()
    return RigExperiment(data, got, u.size, res.safe_stop, res.stop_reason, m * dt, s["lateness_p99_us"],
                         res.overruns)


__all__ = ["RigExperiment", "waveform_on_rig", "lead_in"]
