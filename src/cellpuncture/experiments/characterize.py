"""A rig's built-in test: the displacement sensor's noise and drift at rest, the stage's open-loop
gain and hysteresis, and a controller's positioning accuracy, all in the real-time loop.

Three parts, one after another on the same rig (``cellpuncture rig characterize``):

1. **Rest**: the voltage the rig holds, for ``hold_s``
   (:func:`~cellpuncture.experiments.rig.waveform_on_rig`).  A straight line fitted to the
   readings gives the drift (its slope) and the noise (the residuals' standard deviation).
2. **Hysteresis**: the identification's large sine, ``low_v..high_v`` at ``frequency_hz``, for
   ``cycles`` cycles.  On the last cycle: the span, the gain (span over the voltage span), and
   the loop's width, the largest gap between the falling and the rising branch at one voltage
   (each branch averaged in 1/40 of the voltage span), also as a percentage of the span.
3. **Positioning**: ``controller`` tracking ``reference`` (:func:`~cellpuncture.hardware.loop.run_loop`):
   the error at the start (where the sine left the stage against where the reference starts:
   after a 0-80 V sine the remanent hysteresis holds the stage 7 um up at 0 V), then the RMSE and
   the largest error after the first :data:`TRACKING_SETTLE_S`.

Each part's record is kept (an identification record for the first two, ``identify`` reads the
sine's); a part that stops safely ends the test there, with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.errors import out_of_range
from ..hardware.loop import LoopResult, LoopSettings, run_loop
from ..identification.data import IdentificationData
from ..plant.catalogue import PlantConfig
from .identification import sine_samples
from .rig import RigExperiment, waveform_on_rig

HYSTERESIS_BINS = 40
"""Voltage bins of each branch of the loop (1/40 of the span: 2 V on a 0-80 V sine)."""
TRACKING_SETTLE_S = 0.1
"""The positioning part's figures leave out its first 0.1 s (the start from where the stage is) [s]."""


@dataclass(frozen=True)
class CharacterizeSettings:
    """What the built-in test runs (SI; the CLI's options).

    Attributes
    ----------
    hold_s : float
        The rest's length [s].
    low_v, high_v, frequency_hz : float
        The large sine (the identification's: 0-80 V, 1 Hz).
    cycles : int
        Its cycles; the last one is measured.
    controller, reference : str
        The positioning part: a registered controller and a built-in reference (or a CSV).
    """

    hold_s: float = 2.0
    low_v: float = 0.0
    high_v: float = 80.0
    frequency_hz: float = 1.0
    cycles: int = 2
    controller: str = "fontsm-tde"
    reference: str = "ramp-hold"

    def validate(self) -> None:
        """Raise :class:`~cellpuncture.core.errors.ConfigError` naming the first bad field."""
        if not 0.5 <= self.hold_s <= 600.0:
            raise out_of_range("--hold-s", self.hold_s, "0.5 <= value <= 600 s")
        if isinstance(self.cycles, bool) or not isinstance(self.cycles, int) or not 2 <= self.cycles <= 100:
            raise out_of_range("--cycles", self.cycles, "integer 2..100 (the first one settles the loop)")


@dataclass
class Characterization:
    """What the built-in test measured (SI), each part's record, and how it ended."""

    rest: RigExperiment
    sine: RigExperiment | None = None
    tracking: LoopResult | None = None
    figures: dict = field(default_factory=dict)
    stop_reason: str = "completed"

    @property
    def safe_stop(self) -> bool:
        """A part ended in the loop's safe stop (the test stopped there)."""
        return self.stop_reason != "completed"

    def summary(self) -> dict:
        """The printed figures (um, V, s, us)."""
        parts = [p for p in (self.rest, self.sine) if p is not None]
        lat = [p.lateness_p99_us for p in parts]
        over = sum(p.overruns for p in parts)
        if self.tracking is not None:
            s = self.tracking.summary()
            lat.append(s["lateness_p99_us"])
            over += s["overruns"]
        return {**self.figures, "lateness_p99_us": max(lat), "overruns": over, "safe_stop": self.safe_stop,
                "stop_reason": self.stop_reason}


def rest_figures(d: IdentificationData) -> dict:
    """Mean position, drift and noise of a record at rest (um, um/s): a straight line's fit."""
    slope, icept = np.polyfit(d.t, d.x, 1)
    resid = d.x - (slope * d.t + icept)
    return {"rest_position_um": float(np.mean(d.x)) * 1e6, "drift_um_per_s": float(slope) * 1e6,
            "noise_um": float(np.std(resid)) * 1e6}


def loop_figures(d: IdentificationData, period_samples: int, low_v: float, high_v: float) -> dict:
    """Span, gain and hysteresis of the last cycle (``period_samples`` long) of a large sine (um, V;
    the width and percentage None where the record has no loop: a reading that never moved)."""
    u, x = d.u[-period_samples - 1:], d.x[-period_samples - 1:]
    du = np.diff(u)
    um, xm = 0.5 * (u[1:] + u[:-1]), 0.5 * (x[1:] + x[:-1])
    edges = np.linspace(low_v, high_v, HYSTERESIS_BINS + 1)
    idx = np.clip(np.digitize(um, edges) - 1, 0, HYSTERESIS_BINS - 1)
    gap = []
    for b in range(HYSTERESIS_BINS):
        up, down = (idx == b) & (du > 0), (idx == b) & (du < 0)
        if up.any() and down.any():
            gap.append(float(np.mean(xm[down]) - np.mean(xm[up])))
    span = float(np.max(x) - np.min(x))
    width = max(gap, key=abs) if gap else None
    return {"span_um": span * 1e6, "gain_um_per_v": span / (high_v - low_v) * 1e6,
            "hysteresis_um": width * 1e6 if width is not None else None,
            "hysteresis_percent": 100.0 * width / span if width is not None and span > 0 else None}


def tracking_figures(res: LoopResult) -> dict:
    """The positioning part's start error, and its RMSE and largest error after
    :data:`TRACKING_SETTLE_S` (um; None where nothing was recorded)."""
    e = res.y - res.xd
    late = e[res.t >= TRACKING_SETTLE_S]
    late = late[np.isfinite(late)]
    return {"tracking_start_error_um": float(e[0]) * 1e6 if e.size else None,
            "tracking_rmse_um": float(np.sqrt(np.mean(late ** 2))) * 1e6 if late.size else None,
            "tracking_max_error_um": float(np.max(np.abs(late))) * 1e6 if late.size else None}


def characterize(rig, rate_hz: float, model: PlantConfig, controller, reference, *, realtime: bool,
                 settings: CharacterizeSettings = CharacterizeSettings(), source: str = "rig") -> Characterization:
    """Run the built-in test on ``rig`` at ``rate_hz``.

    Parameters
    ----------
    rig : Rig
        Any backend's rig.
    rate_hz : float
        The loop's rate.
    model : PlantConfig
        The amplifier range the playback clamps to.
    controller : Controller
        The positioning part's controller (built for the rig's conditions).
    reference : Reference
        What it tracks.
    realtime : bool
        Wait for the wall clock (False only for the in-process simulator).
    settings : CharacterizeSettings
        What the test runs.
    source : str
        The records' source (a backend's name).

    Raises
    ------
    ConfigError
        For settings out of range, or a sine beyond the rig's actuator (nothing written).
    """
    settings.validate()
    dt = 1.0 / rate_hz
    sine_u = sine_samples(v_min=rig.actuator.v_min, v_max=rig.actuator.v_max, low_v=settings.low_v,
                          high_v=settings.high_v, frequency_hz=settings.frequency_hz,
                          duration_s=settings.cycles / settings.frequency_hz, dt=dt)
    period = int(round(1.0 / (settings.frequency_hz * dt)))
    held = float(getattr(rig, "u0", 0.0))
    rest = waveform_on_rig(np.full(int(round(settings.hold_s / dt)) + 1, held), rig, rate_hz, model,
                           realtime=realtime, source=source)
    out = Characterization(rest)
    if rest.data is not None:
        out.figures.update(rest_figures(rest.data))
    if rest.safe_stop:
        out.stop_reason = f"rest: {rest.stop_reason}"
        return out
    out.sine = waveform_on_rig(sine_u, rig, rate_hz, model, realtime=realtime, source=source)
    if out.sine.safe_stop:
        out.stop_reason = f"sine: {out.sine.stop_reason}"
        return out
    out.figures.update(loop_figures(out.sine.data, period, settings.low_v, settings.high_v))
    dur = float(reference.duration_s)
    out.tracking = run_loop(controller, rig, reference, LoopSettings(rate_hz=rate_hz, duration_s=dur,
                                                                      realtime=realtime))
    out.figures.update(tracking_figures(out.tracking))
    if out.tracking.safe_stop:
        out.stop_reason = f"positioning: {out.tracking.stop_reason}"
    return out


__all__ = ["CharacterizeSettings", "Characterization", "characterize", "rest_figures", "loop_figures",
           "tracking_figures"]
