"""Puncture detection on a recorded force trace, offline: the supervisor's own rule on a lab's readings.

The supervisor (:mod:`~cellpuncture.puncture.supervisor`) says *contact* at the first reading
above ``switch_force_n``, and *rupture* at the first later reading below the running peak (from
the contact's reading on) by :func:`drop_threshold`, ``max(drop_abs_n, drop_frac * peak)`` (while
force control has weight, below the force law's desired force where that is below the peak:
:func:`~cellpuncture.puncture.supervisor.drop_reference`, given a record's weight and desired force);
a reading above ``force_limit_n`` first is its force trip.  :func:`detect_rupture` runs that rule,
the same compiled :func:`~cellpuncture.puncture.supervisor.drop_threshold`, over a trace: a rig's
record (``rig puncture --out``), a simulated campaign's ``campaign.h5`` (``puncture --out``: every
embryo's readings, with the simulator's tear, so that a setting's detection delay and false
detections are measured against the truth), or a ``t,f_mN`` CSV from any rig.  A NaN reading is the
supervisor's sensor-fault trip, as it is on the rig (the sensor's range is the lab's, and not
checked here).  A lab sees where a setting would have said contact and rupture
on its own data, and how the detection moves with it, before a needle moves.

Replayed on the readings a puncture was run on, it finds the supervisor's own contact and
rupture samples (tested).  With other settings it says what they would have seen up to the
first transition; after it the recorded needle followed the recorded commands, not those the
other setting would have given, so only the first detection is the other setting's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

from ..core.errors import ConfigError
from .supervisor import PunctureSettings, drop_reference, drop_threshold, retreat_leaves_fall


@nb.njit(cache=True, nogil=True)
def _scan(f, rho, fd, y, k_gate, fp2f, drop_abs, drop_frac, flim):  # pragma: no cover - compiled
    """``(contact index, rupture index, trip index, peak [N], the fall's reference [N])``, -1 where none:
    the trip is a reading above ``flim`` or NaN, before the rupture; at sample ``k`` the fall is measured from
    :func:`drop_reference` of the running peak and sample ``k - 1``'s weight and desired force (as the
    supervisor's step sees them; ``rho`` all 0: from the peak), and where ``k_gate`` [N/m] > 0 the fall
    from the peak must also exceed what the stage's retreat explains, ``k_gate`` times its retreat from
    the furthest ``y`` [m] it reached since the peak, by the same threshold (the supervisor's
    ``drop_gate``)."""
    contact = -1
    peak = 0.0
    ref = 0.0
    yfar = 0.0
    for k in range(f.size):
        fe = f[k]
        if not fe <= flim:
            return contact, -1, k, peak, ref
        if contact < 0:
            if fe > fp2f:
                contact = k
                peak = fe
                ref = fe
                yfar = y[k]
        else:
            if fe > peak:
                peak = fe
                yfar = y[k]
            elif y[k] > yfar:
                yfar = y[k]
            ref = drop_reference(peak, rho[k - 1], fd[k - 1])
            thr = drop_threshold(ref, drop_abs, drop_frac)
            if fe < ref - thr and retreat_leaves_fall(peak, fe, yfar, y[k], k_gate, thr):
                return contact, k, -1, peak, ref
    return contact, -1, -1, peak, ref


@dataclass(frozen=True)
class TraceDetection:
    """What the rule says on one trace (SI; ``None`` where it says nothing)."""

    source: str
    samples: int
    contact_s: float | None
    rupture_s: float | None
    trip_s: float | None
    trip_reason: str | None
    peak_force_n: float | None
    force_at_rupture_n: float | None
    drop_threshold_n: float | None
    recorded_rupture_s: float | None = None
    tear_s: float | None = None
    torn: bool | None = None

    def summary(self) -> dict:
        """The ``--json`` object of ``detect-rupture`` for this trace (ms, mN)."""
        def ms(v):
            return None if v is None else v * 1e3

        def mn(v):
            return None if v is None else v * 1e3

        out = {"source": self.source, "samples": self.samples, "contact_ms": ms(self.contact_s),
               "rupture_ms": ms(self.rupture_s), "trip_ms": ms(self.trip_s), "trip_reason": self.trip_reason,
               "peak_force_mN": mn(self.peak_force_n), "force_at_rupture_mN": mn(self.force_at_rupture_n),
               "drop_threshold_mN": mn(self.drop_threshold_n), "recorded_rupture_ms": ms(self.recorded_rupture_s)}
        out["rupture_minus_recorded_ms"] = (None if self.rupture_s is None or self.recorded_rupture_s is None
                                            else (self.rupture_s - self.recorded_rupture_s) * 1e3)
        if self.torn is not None:  # the simulator's truth: the delay after the tear, a detection before it
            out["tear_ms"] = ms(self.tear_s)
            out["delay_ms"] = (None if self.rupture_s is None or self.tear_s is None
                               else (self.rupture_s - self.tear_s) * 1e3)
            out["false_detection"] = self.rupture_s is not None and (not self.torn or self.rupture_s < self.tear_s)
        return out


def detect_rupture(t_s: np.ndarray, force_n: np.ndarray, settings: PunctureSettings = PunctureSettings(), *,
                   source: str = "trace", recorded_rupture_s: float | None = None,
                   tear_s: float | None = None, rho: np.ndarray | None = None,
                   fd_n: np.ndarray | None = None, y_m: np.ndarray | None = None) -> TraceDetection:
    """The supervisor's contact, rupture and force-trip rule on a trace.

    Parameters
    ----------
    t_s, force_n : ndarray
        The readings' times [s] (increasing) and forces [N], the tare removed (as the supervisor
        sees them).
    settings : PunctureSettings
        Its ``switch_force_n``, ``drop_abs_n``, ``drop_frac``, ``force_limit_n``, ``drop_gate`` and
        ``drop_gate_stiffness_n_per_m``.
    rho, fd_n : ndarray, optional
        The weight of force control [1] and the force law's desired force [N] at each sample, as a
        puncture's record has them: while force control has weight, a fall to the desired force is
        not a tear (:func:`~cellpuncture.puncture.supervisor.drop_reference`).  Without them (a
        trace from another rig) the fall is measured from the running peak, position mode's rule.
    y_m : ndarray, optional
        The stage's position [m] at each sample (the laser's): with it and ``settings.drop_gate``, a
        fall from the force's peak that the stage's retreat from its furthest since then explains
        through ``settings.drop_gate_stiffness_n_per_m`` is no tear (the supervisor's gate); without it, the
        force alone decides.
    recorded_rupture_s, tear_s : float, optional
        Where the puncture said the rupture was, and (a simulation's truth) when the chorion tore
        (negative: it never tore) [s].

    Raises
    ------
    ConfigError
        For traces of different lengths, fewer than 2 samples, or times that do not increase.
    """
    t = np.asarray(t_s, float).ravel()
    f = np.asarray(force_n, float).ravel()
    if t.size != f.size or t.size < 2:
        raise ConfigError(f"{source}: {t.size} times against {f.size} forces (valid: the same, at least 2)")
    if not np.all(np.diff(t) > 0):
        raise ConfigError(f"{source}: its times do not increase (valid: one reading a time, in order)")
    if (rho is None) != (fd_n is None):
        raise ConfigError(f"{source}: the weight and the desired force go together (valid: both or neither)")
    w = np.zeros(f.size) if rho is None else np.asarray(rho, float).ravel()
    fd = np.zeros(f.size) if fd_n is None else np.asarray(fd_n, float).ravel()
    if w.size != f.size or fd.size != f.size:
        raise ConfigError(f"{source}: {w.size} weights and {fd.size} desired forces against {f.size} forces "
                          f"(valid: one a sample)")
    k_gate = 0.0
    y = np.zeros(f.size)
    if y_m is not None and settings.drop_gate:
        y = np.asarray(y_m, float).ravel()
        if y.size != f.size:
            raise ConfigError(f"{source}: {y.size} positions against {f.size} forces (valid: one a sample)")
        k_gate = settings.drop_gate_stiffness_n_per_m
    c, r, trip, peak, ref = _scan(f, w, fd, y, k_gate, settings.switch_force_n, settings.drop_abs_n,
                                  settings.drop_frac, settings.force_limit_n)
    why = None
    if trip >= 0:
        why = "a NaN reading (the sensor-fault trip)" if np.isnan(f[trip]) else "force above its limit"
    return TraceDetection(source, int(t.size), float(t[c]) if c >= 0 else None, float(t[r]) if r >= 0 else None,
                          float(t[trip]) if trip >= 0 else None, why, float(peak) if c >= 0 else None,
                          float(f[r]) if r >= 0 else None,
                          float(drop_threshold(ref, settings.drop_abs_n, settings.drop_frac)) if r >= 0 else None,
                          recorded_rupture_s, None if tear_s is None or tear_s < 0 else float(tear_s),
                          None if tear_s is None else bool(tear_s >= 0))


def load_traces(path: str | Path) -> list[dict]:
    """The traces in a file, each ``{"source", "t" [s], "f" [N], "rho", "fd" [N], "y" [m],
    "recorded_rupture_s", "tear_s"}``: a rig's record (``.h5`` with ``signals``: its ``t``, ``f``, the
    weight ``rho``, the desired force ``fd``, the stage's ``y`` and transitions), a simulated campaign
    (``campaign.h5``: each embryo's ``t``, ``f_meas``, ``rho``, ``fd``, ``y_meas``, transitions and the
    simulator's tear) or a ``t,f_mN`` CSV (``None`` where a file does not say).

    Raises
    ------
    ConfigError
        One line for an unreadable file, a record without a force, or a CSV without the columns.
    """
    import json

    from .measure import event_time

    p = Path(path)
    if p.suffix.lower() in (".h5", ".hdf5"):
        import h5py

        from ..records import read_record

        try:
            with h5py.File(p, "r") as f:
                record = "signals" in f
            if record:  # a rig puncture's record
                sig, _, attrs = read_record(p)
                if "t" not in sig or "f" not in sig:
                    raise ConfigError(f"{p}: the record has no force (valid: a rig puncture's record, "
                                      f"signals t and f)")
                return [{"source": str(p), "t": sig["t"], "f": sig["f"], "tear_s": None, "y": sig.get("y"),
                         **({"rho": sig["rho"], "fd": sig["fd"]} if "rho" in sig and "fd" in sig else
                            {"rho": None, "fd": None}),
                         "recorded_rupture_s": event_time(attrs["config"].get("events", []), "rupture")}]
            with h5py.File(p, "r") as f:  # a simulated campaign
                names = sorted(k for k in f if k.startswith("embryo_"))
                if not names:
                    raise ConfigError(f"{p}: neither a rig puncture's record nor a campaign (valid: signals t "
                                      f"and f, or embryo_NNNNN groups)")
                out = []
                for k in names:
                    g = f[k]
                    tear = g.attrs.get("torn_at_s")
                    law = "rho" in g and "fd" in g
                    out.append({"source": f"{p}:{k}", "t": g["t"][()], "f": g["f_meas"][()],
                                "rho": g["rho"][()] if law else None, "fd": g["fd"][()] if law else None,
                                "y": g["y_meas"][()] if "y_meas" in g else None,
                                "recorded_rupture_s": event_time(json.loads(g.attrs["events"]), "rupture"),
                                "tear_s": None if tear is None else float(tear)})
                return out
        except ConfigError:  # a ValueError of ours, already one line
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise ConfigError(f"{p}: not a readable cellpuncture record ({exc})") from None
    from ..core.files import read_columns

    arr = read_columns(p, ("t", "f_mN"), min_rows=2)
    return [{"source": str(p), "t": arr[:, 0], "f": arr[:, 1] * 1e-3, "recorded_rupture_s": None, "tear_s": None,
             "rho": None, "fd": None, "y": None}]


def load_trace(path: str | Path) -> tuple[np.ndarray, np.ndarray, float | None]:
    """``(t [s], force [N], the recorded rupture [s] or None)`` of a file holding one trace (a rig's
    record or a CSV; see :func:`load_traces`)."""
    traces = load_traces(path)
    if len(traces) != 1:
        raise ConfigError(f"{path}: {len(traces)} traces (valid: one; load_traces reads a campaign's)")
    tr = traces[0]
    return tr["t"], tr["f"], tr["recorded_rupture_s"]


def trace_paths(paths: list[str]) -> list[Path]:
    """The traces named: files as they are, and a directory's rig records (``rig_puncture*.h5``), sorted.

    Raises
    ------
    ConfigError
        For a path that does not exist, or a directory with no record.
    """
    out: list[Path] = []
    for s in paths:
        p = Path(s)
        if p.is_dir():
            found = sorted(p.glob("rig_puncture*.h5"))
            if not found:
                raise ConfigError(f"{p}: no rig_puncture*.h5 in it (valid: a rig puncture's --out directory)")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise ConfigError(f"{p}: cannot read (no such file or directory)")
    return out


__all__ = ["drop_threshold", "detect_rupture", "load_trace", "load_traces", "trace_paths", "TraceDetection"]
