"""A rig puncture's files: its HDF5 record (the log with units, the lead-in's periods first, the
transitions, the summary) and its figure, from the puncture or from the record afterwards."""

from __future__ import annotations

from pathlib import Path

from ..core.errors import ConfigError
from .rig_loop import LOG, LOG_UNITS, RigPuncture


def write_rig_record(res: RigPuncture, path: str | Path, config: dict) -> Path:
    """The HDF5 record of a puncture on a rig: the log with units (the lead-in's periods first, at
    ``t`` < 0 with ``stage`` -1), the transitions and the summary."""
    from ..records import Recorder

    rec = Recorder(path, LOG[1:], LOG_UNITS[1:], {**config, "events": res.events})
    rows = res.record_log
    rec.append({name: rows[:, j] for j, name in enumerate(LOG)})
    rec.close(summary=res.summary())
    return Path(path)


def _title(config: dict, outcome: str) -> str:
    embryo = f", embryo {config['embryo']}" if "embryo" in config else ""
    return f"{config.get('backend', 'a')} rig, {config.get('mode', '?')} mode{embryo}: {outcome}"


def _estimates(sig: dict, events: list, flexure_n_per_mm: float | None, laser_delay_samples: int | None):
    """The needle's tip per sample and the chorion's surface [m] as the rig estimates them
    (:mod:`~cellpuncture.puncture.rig_estimate`; ``(None, None)`` without the flexure)."""
    from .rig_estimate import needle_tip, rig_harm

    if flexure_n_per_mm is None:
        return None, None
    k, d = flexure_n_per_mm * 1e3, int(laser_delay_samples or 0)
    t, y, f = sig["t"], sig["y"], sig["f"]
    on = t >= 0.0  # the approach on (a lead-in's periods first)
    surface = rig_harm(t[on], y[on], f[on], events or [], flexure_n_per_m=k, laser_delay_samples=d,
                       target_depth_m=0.0)["surface_m"]
    return needle_tip(y, f, k, d), surface


def write_rig_figure(res: RigPuncture, path: str | Path, config: dict) -> Path:
    """The PNG of a puncture on a rig (:func:`~cellpuncture.reports.plots.plot_rig_puncture`), its lead-in
    included, with the needle's tip and the chorion's surface as the rig estimates them."""
    from ..reports.plots import plot_rig_puncture

    rows = res.record_log
    sig = {name: rows[:, j] for j, name in enumerate(LOG)}
    s = res.harm()
    tip, surface = _estimates(sig, res.events, s["flexure_N_per_mm"], s["laser_delay_samples"])
    return plot_rig_puncture(sig, path, title=_title(config, res.outcome), events=res.events, tip=tip,
                             surface_m=surface)


def plot_rig_record(path: str | Path, png: str | Path | None = None) -> Path:
    """The PNG of a rig puncture's record (``rig_puncture*.h5``; ``png`` defaults to beside it).

    Raises
    ------
    ConfigError
        One line for a file that is missing or is not a rig puncture's record.
    """
    import json

    import h5py

    from ..records import read_record
    from ..reports.plots import plot_rig_puncture

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: cannot read (no such file)")
    valid = "valid: a record of 'rig puncture --out'"
    try:
        with h5py.File(p, "r") as f:
            missing = [name for name in LOG[:8] if name not in f.get("signals", {})]
        sig, _, attrs = read_record(p) if not missing else ({}, {}, {})
        summary = json.loads(attrs.get("summary", "{}"))
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(f"{p}: not a rig puncture's record ({exc}; {valid})") from None
    if missing:
        raise ConfigError(f"{p}: not a rig puncture's record (no signals {', '.join(missing)}; {valid})")
    config = attrs["config"]
    tip, surface = _estimates(sig, config.get("events"), summary.get("flexure_N_per_mm"),
                              summary.get("laser_delay_samples"))
    return plot_rig_puncture(sig, p.with_suffix(".png") if png is None else Path(png),
                             title=_title(config, summary.get("outcome", "not ended")), events=config.get("events"),
                             tip=tip, surface_m=surface)
