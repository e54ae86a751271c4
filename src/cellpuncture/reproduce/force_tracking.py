"""Chapter 7: force tracking with TDE-PID against PID, on a sine and a triangle force reference.

The needle is brought into contact with an elastic block (2.5 N/mm like a chorion, no
rupture) and, from the contact on, the force law alone (weight factor 1)
tracks the desired force.  References (ours; the book's reconstructed
``100 + 100 sin`` mN reaches the sensor's 200 mN range): a 1 Hz sine
50 +/- 30 mN and a 1 Hz triangle 20-80 mN, each reached by a 0.2 s ramp from
the contact force, 2.2 s in all.  Reported: force RMSE and maximum error
after the ramp, and the control effort by three measures: the RMS of the
voltage's rate of change [V/s] (the RMS current into the piezo's capacitance,
which heats the amplifier), its mean absolute rate [V/s] (the charge moved,
which a linear amplifier draws from its supply), and the book's own measure,
the amplitude of the control law [V].

Each law runs as the book's (TDE-PID on the force predicted between the
sensor's conversions from the laser displacement, PID at the sensor's rate on
the held reading; see ``PunctureSettings.force_prediction``) and, as an
ablation, the other way round, so that what the prediction does is separated
from what the law does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plant.contact import EmbryoParams
from ..puncture.campaign import puncture_one
from ..puncture.supervisor import PunctureSettings

RAMP_S = 0.2
TRACK_S = 2.0
BLOCK = EmbryoParams("block", 2.5e3, 0.3, 10.0, surface_m=10e-6)
LAWS = ("tde-pid-force", "pid-force")
VARIANTS = (("tde-pid-force", True), ("pid-force", False), ("tde-pid-force", False), ("pid-force", True))
"""(law, force predicted between conversions): the book's two first, then the ablation."""
EFFORT_NOTE = ("Both laws must apply the voltage that makes the force, so the amplitude and the mean absolute "
               "rate (the charge moved) cannot differ much: they agree within a few per cent, and the book's "
               "smaller TDE-PID amplitude (Fig. 7.4) is not reproduced. What differs is how the voltage gets "
               "there: on the held reading a law steps the voltage at every conversion (1280 a second); "
               "TDE-PID, run every control step on the force predicted from the laser displacement, "
               "moves it smoothly, which lowers the RMS rate (the RMS current into the piezo). The ablation "
               "rows show how much of that is the prediction rather than the law.")


def profile(name: str, dt: float, f0: float) -> np.ndarray:
    """The desired force per step [N] from the contact: a ramp from ``f0``, then the reference."""
    t = np.arange(int(round((RAMP_S + TRACK_S) / dt)) + 2) * dt
    if name == "sine":
        ref = 0.050 + 0.030 * np.sin(2 * np.pi * 1.0 * (t - RAMP_S))
        start = 0.050
    else:
        ph = ((t - RAMP_S) * 1.0) % 1.0
        ref = 0.020 + 0.060 * np.where(ph < 0.5, 2 * ph, 2 - 2 * ph)
        start = 0.020
    ramp = f0 + (start - f0) * np.clip(t / RAMP_S, 0, 1)
    return np.where(t < RAMP_S, ramp, ref)


def reproduce(*, conditions: str = "sim", seed: int = 0, out: str | Path | None = None) -> dict:
    """Run both laws on both references, as the book's and swapped; return ``{"test": "force-tracking", ...}``.

    ``rows``: one per reference and :data:`VARIANTS` entry (``controller``,
    ``force_between_conversions``: ``predicted`` or ``held``, ``baseline``: whether it is one of the
    book's two), with ``rmse_mN, max_error_mN, effort_rms_v_per_s, effort_mean_abs_v_per_s,
    u_rms_step_v, u_amplitude_v``.  ``{ref}_ratios``: the book's TDE-PID over the book's PID.
    """
    from ..sim.conditions import get_conditions
    dt = get_conditions(conditions).dt_s
    rows, runs = [], []
    for ref in ("sine", "triangle"):
        for law, predicted in VARIANTS:
            st = PunctureSettings(mode="hard-switch", force_law=law, drop_abs_n=10.0, drop_frac=1.0,
                                  max_puncture_s=10.0, force_limit_n=0.19, travel_limit_m=115e-6,
                                  force_prediction=predicted)
            r = puncture_one(BLOCK, settings=st, conditions=conditions, seed=seed,
                             max_s=0.2 + RAMP_S + TRACK_S, force_profile=profile(ref, dt, st.switch_force_n))
            run = r.run
            t_c = next(e["t_s"] for e in r.events if e["reason"] == "contact")
            keep = (run["t"] >= t_c + RAMP_S) & (run["stage"] == 1)
            e = (run["fd"] - run["f_contact"])[keep]
            du = np.diff(run["u"][keep])
            book = predicted == PunctureSettings(force_law=law).predicts_force()  # the law's default
            rows.append({"reference": ref, "controller": law,
                         "force_between_conversions": "predicted" if predicted else "held", "baseline": book,
                         "rmse_mN": float(np.sqrt(np.mean(e ** 2))) * 1e3,
                         "max_error_mN": float(np.max(np.abs(e))) * 1e3,
                         "effort_rms_v_per_s": float(np.sqrt(np.mean((du / run.dt) ** 2))),
                         "effort_mean_abs_v_per_s": float(np.mean(np.abs(du))) / run.dt,
                         "u_rms_step_v": float(np.sqrt(np.mean(du ** 2))),
                         "u_amplitude_v": float(np.ptp(run["u"][keep]) / 2), "outcome": r.outcome,
                         "samples": int(keep.sum())})
            if book:
                runs.append((ref, law, run, keep))
    res = {"test": "force-tracking", "conditions": conditions, "object": BLOCK.to_dict(), "rows": rows,
           "note": EFFORT_NOTE}
    for ref in ("sine", "triangle"):
        a, b = (next(r for r in rows if r["reference"] == ref and r["controller"] == c and r["baseline"])
                for c in LAWS)
        res[f"{ref}_tde_pid_better_rmse"] = a["rmse_mN"] < b["rmse_mN"]
        res[f"{ref}_tde_pid_less_effort"] = a["effort_rms_v_per_s"] < b["effort_rms_v_per_s"]
        res[f"{ref}_ratios"] = {"rmse": a["rmse_mN"] / b["rmse_mN"],
                                "effort_rate": a["effort_rms_v_per_s"] / b["effort_rms_v_per_s"],
                                "effort_mean_abs_rate": a["effort_mean_abs_v_per_s"] / b["effort_mean_abs_v_per_s"],
                                "effort_amplitude": a["u_amplitude_v"] / b["u_amplitude_v"]}
    if out is not None:
        from ..reports.plots import plot_force_tracking
        res["figures"] = [str(plot_force_tracking(runs, Path(out) / "force-tracking.png"))]
    return res
