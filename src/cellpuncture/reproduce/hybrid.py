"""Chapter 8: the adaptive weight factor through a puncture, hybrid against the baselines.

One gastrula embryo (the book's 92 mN) punctured in each mode on the same
seed; for each: the switching times (contact, rupture detected, weight back
at 0), the rupture force and detection delay, the largest force and voltage
steps through the switch in and the switch out (the tear itself excluded),
deformation and overshoot.  Figures (``--out``): weight factor, measured
and desired force, and stage against time for the hybrid run (Figs 8.4-8.8).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plant.contact import embryo
from ..puncture.campaign import puncture_one
from ..puncture.supervisor import MODES, PunctureSettings


def reproduce(*, conditions: str = "sim", seed: int = 0, out: str | Path | None = None) -> dict:
    """Run every mode on the mean gastrula; return ``{"test": "hybrid", "rows": [...]}``."""
    emb = embryo("gastrula")
    rows, hybrid_run = [], None
    for mode in MODES:
        r = puncture_one(emb, settings=PunctureSettings(mode=mode), conditions=conditions, seed=seed)
        m = r.metrics
        ev = {e["reason"]: e["t_s"] for e in r.events}
        rho = r.run["rho"]
        t = r.run["t"]
        k_det = np.searchsorted(t, ev.get("rupture", t[-1]))
        back = np.nonzero(rho[k_det:] <= 1e-3)[0]
        rows.append({"mode": mode, "outcome": r.outcome, "contact_s": ev.get("contact"),
                     "rupture_detected_s": ev.get("rupture"),
                     "weight_back_at_0_s": float(t[k_det + back[0]]) if back.size else None,
                     "rupture_force_mN": emb.rupture_force_n * 1e3, "peak_force_mN": m["peak_force_n"] * 1e3,
                     "detection_delay_ms": None if m["detection_delay_s"] is None else m["detection_delay_s"] * 1e3,
                     "switch_in_force_step_mN": m["switch_in_force_step_n"] * 1e3,
                     "switch_out_force_step_mN": m["switch_out_force_step_n"] * 1e3,
                     "switch_in_voltage_step_v": m["switch_in_voltage_step_v"],
                     "switch_out_voltage_step_v": m["switch_out_voltage_step_v"],
                     "deformation_um": None if m["deformation_m"] is None else m["deformation_m"] * 1e6,
                     "overshoot_um": None if m["overshoot_m"] is None else m["overshoot_m"] * 1e6,
                     "tip_overshoot_um": None if m["tip_overshoot_m"] is None else m["tip_overshoot_m"] * 1e6,
                     "puncture_time_s": m["puncture_time_s"]})
        if mode == "hybrid":
            hybrid_run = r
    res = {"test": "hybrid", "conditions": conditions, "embryo": emb.to_dict(), "rows": rows}
    if out is not None:
        from ..reports.plots import plot_puncture
        res["figures"] = [str(plot_puncture(hybrid_run, Path(out) / "hybrid.png", title="hybrid puncture"))]
    return res
