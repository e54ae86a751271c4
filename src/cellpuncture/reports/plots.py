"""Plots of runs: reference and output, error, voltage."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..core.results import Run  # noqa: E402


def save_figure(fig, path: str | Path, *, dpi: int = 100) -> Path:
    """Lay the figure out, write it as PNG (creating the folder) and close it; return the path."""
    p = Path(path)
    fig.tight_layout()
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)
    plt.close(fig)
    return p


def plot_tracking(run: Run, path: str | Path, *, title: str = "") -> Path:
    """Save a three-panel PNG: reference and output [um], error [um], voltage [V]."""
    return _tracking(run.t, run["xd"], run["x"], run.error, run["u"], path, "output", title)


def plot_loop(res, path: str | Path, *, title: str = "") -> Path:
    """The same three panels for a real-time loop's run (:class:`~cellpuncture.hardware.loop.LoopResult`:
    the rig's reading against the reference, their difference, the voltage written)."""
    return _tracking(res.t, res.xd, res.y, res.y - res.xd, res.u, path, "reading", title)


def _tracking(t, xd, x, e, u, path, label: str, title: str) -> Path:
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(t, xd * 1e6, label="reference")
    ax[0].plot(t, x * 1e6, "--", label=label)
    ax[0].set_ylabel("x [um]")
    ax[0].legend(loc="best")
    ax[1].plot(t, e * 1e6)
    ax[1].set_ylabel("error [um]")
    ax[2].plot(t, u)
    ax[2].set_ylabel("u [V]")
    ax[2].set_xlabel("t [s]")
    if title:
        ax[0].set_title(title)
    return save_figure(fig, path, dpi=110)


def plot_tde_table(runs: list, spec, conditions: str, out: Path) -> list[Path]:
    """Figures of a TDE table (like Figs 5.4-5.6 and 6.4-6.6), one PNG per plant, state, delay and law.

    ``runs``: ``(plant, state source, TDE delay, hysteresis model in the law, controller, run,
    TDE error [V])``.  Rows: tracking error [um], TDE error [mV], control law and its
    sliding-mode and TDE parts [V]; one column per controller.  A delay other than 0 adds
    ``-L<delay>`` to the file name, the hysteresis model ``-hysteresis``.
    """
    paths = []
    groups = sorted({(p, d, lag, hm) for p, d, lag, hm, *_ in runs})
    for plant, dv, lag, hm in groups:
        sel = [(c, run, te) for p, d, g, h, c, run, te in runs if (p, d, g, h) == (plant, dv, lag, hm)]
        fig, ax = plt.subplots(3, len(sel), figsize=(3.2 * len(sel), 7), sharex=True, squeeze=False)
        for j, (c, run, te) in enumerate(sel):
            t = run.t
            ax[0, j].plot(t, run.error * 1e6, lw=0.6)
            ax[0, j].set_title(c)
            ax[1, j].plot(t, te * 1e3, lw=0.6)
            ax[2, j].plot(t, run["u"], "k", lw=0.8, label="u")
            ax[2, j].plot(t, run["u_smc"], ":", lw=0.8, label="sliding mode")
            ax[2, j].plot(t, run["u_tde"], "--", lw=0.8, label="TDE")
            ax[2, j].set_xlabel("t [s]")
        ax[0, 0].set_ylabel("error [um]")
        ax[1, 0].set_ylabel("TDE error [mV]")
        ax[2, 0].set_ylabel("u [V]")
        ax[2, 0].legend(loc="best", fontsize=7)
        law = ", hysteresis model in the law" if hm else ""
        fig.suptitle(f"Table {spec.table} ({conditions}, {plant}, state: {dv}, TDE delay L = {lag}{law})")
        suffix = (f"-L{lag}" if lag else "") + ("-hysteresis" if hm else "")
        paths.append(save_figure(fig, out / f"table-{spec.table}-{plant}-{dv}{suffix}.png"))
    return paths


def plot_red(t, truth, est, path: Path, *, title: str = "") -> Path:
    """Differentiator test figure (like Fig. 5.2): estimates against truth, and their errors."""
    fig, ax = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    for i, name in enumerate(("x", "x'", "x''")):
        ax[i, 0].plot(t, truth[i], "k", lw=0.8, label="true")
        ax[i, 0].plot(t, est[:, i], "--", lw=0.8, label="RED")
        ax[i, 0].set_ylabel(name)
        ax[i, 1].plot(t, est[:, i] - truth[i], lw=0.6)
        ax[i, 1].set_ylabel(f"error of {name}")
    ax[0, 0].legend(loc="best", fontsize=7)
    ax[2, 0].set_xlabel("t [s]")
    ax[2, 1].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def plot_bode(lin, path: Path, *, title: str = "") -> Path:
    """Bode plot of the measured response (coherent and not) against the fitted model, and the coherence."""
    import numpy as np

    frf = lin.frf_
    f = frf.f_hz
    hm = lin.model_response(f)
    use = lin.used_
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].loglog(f[~use], np.abs(frf.h[~use]), ".", color="0.75", ms=2, label="data (low coherence)")
    ax[0].loglog(f[use], np.abs(frf.h[use]), ".", ms=3, label="data")
    ax[0].loglog(f, np.abs(hm), "k", lw=1, label="fit")
    ax[0].set_ylabel("|X/U| [m/V]")
    ax[0].legend(loc="best", fontsize=7)
    ax[1].semilogx(f[use], np.degrees(np.unwrap(np.angle(frf.h[use]))), ".", ms=3)
    ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(hm))), "k", lw=1)
    ax[1].set_ylabel("phase [deg]")
    ax[2].semilogx(f, frf.coherence, lw=0.8)
    ax[2].set_ylabel("coherence")
    ax[2].set_xlabel("f [Hz]")
    if title:
        ax[0].set_title(title)
    return save_figure(fig, path)


def plot_hysteresis_fit(data, x_model, history, out: Path, *, prefix: str = "") -> list[Path]:
    """Figs 3.2-3.4: swarm convergence, model against data (time and voltage-displacement), error."""
    import numpy as np

    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(np.arange(history.size), history * 1e6, "o-", ms=3)
    ax.set_xlabel("generation")
    ax.set_ylabel("best RMSE [um]")
    ax.set_yscale("log")
    ax.set_title("particle swarm convergence (Fig. 3.2)")
    paths.append(save_figure(fig, out / f"{prefix}pso-convergence.png"))
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(data.t, data.x * 1e6, lw=0.8, label="measured")
    ax[0].plot(data.t, x_model * 1e6, "--", lw=0.8, label="model")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("x [um]")
    ax[0].legend(loc="best", fontsize=7)
    ax[1].plot(data.u, data.x * 1e6, lw=0.8, label="measured")
    ax[1].plot(data.u, x_model * 1e6, "--", lw=0.8, label="model")
    ax[1].set_xlabel("u [V]")
    ax[1].set_ylabel("x [um]")
    fig.suptitle("model against data (Fig. 3.3)")
    paths.append(save_figure(fig, out / f"{prefix}hysteresis-fit.png"))
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(data.t, (data.x - x_model) * 1e6, lw=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("error [um]")
    ax.set_title("model error (Fig. 3.4)")
    paths.append(save_figure(fig, out / f"{prefix}hysteresis-error.png"))
    return paths


def plot_force_tracking(runs, path: Path) -> Path:
    """Desired and contact force, and the voltage, for each reference and law (Figs 7.x)."""
    refs = sorted({r[0] for r in runs})
    fig, ax = plt.subplots(2, len(refs), figsize=(6 * len(refs), 6), squeeze=False, sharex="col")
    for j, ref in enumerate(refs):
        for rr, law, run, keep in runs:
            if rr != ref:
                continue
            if law == "tde-pid-force":
                ax[0, j].plot(run["t"], run["fd"] * 1e3, "k", lw=0.8, label="desired")
            ax[0, j].plot(run["t"], run["f_contact"] * 1e3, lw=0.8, label=law)
            ax[1, j].plot(run["t"], run["u"], lw=0.8, label=law)
        ax[0, j].set_title(f"{ref} force reference")
        ax[0, j].set_ylabel("force [mN]")
        ax[1, j].set_ylabel("u [V]")
        ax[1, j].set_xlabel("t [s]")
        ax[0, j].legend(loc="best", fontsize=7)
    return save_figure(fig, path)


def plot_puncture(result, path: Path, *, title: str = "") -> Path:
    """One puncture: force (measured, contact, desired), position and reference, weight factor, stage."""
    run = result.run
    t = run["t"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    ax[0].plot(t, run["f_meas"] * 1e3, lw=0.7, label="measured")
    ax[0].plot(t, run["f_contact"] * 1e3, lw=0.7, label="contact (true)")
    ax[0].plot(t, run["fd"] * 1e3, "k--", lw=0.7, label="desired")
    ax[0].set_ylabel("force [mN]")
    ax[0].legend(loc="best", fontsize=7)
    ax[1].plot(t, run["x"] * 1e6, lw=0.8, label="stage")
    ax[1].plot(t, run["y_tip"] * 1e6, lw=0.8, label="needle tip")
    ax[1].plot(t, run["xd"] * 1e6, "k--", lw=0.6, label="reference")
    ax[1].set_ylabel("x [um]")
    ax[1].legend(loc="best", fontsize=7)
    ax[2].plot(t, run["rho"], lw=0.8)
    ax[2].set_ylabel("weight rho")
    ax[3].step(t, run["stage"], where="post", lw=0.8)
    ax[3].set_yticks(range(7))
    ax[3].set_yticklabels(["approach", "puncture", "positioning", "exit", "done", "retract", "tripped"], fontsize=7)
    ax[3].set_xlabel("t [s]")
    if title:
        ax[0].set_title(title)
    return save_figure(fig, path)


RIG_STAGES = ("lead-in", "approach", "puncture", "positioning", "exit", "done", "retract", "tripped")
"""The stage axis of :func:`plot_rig_puncture`, from -1 (the lead-in) up."""


def plot_rig_puncture(sig: dict, path: str | Path, *, title: str = "", events: list | None = None,
                      tip: np.ndarray | None = None, surface_m: float | None = None) -> Path:
    """One puncture on a rig, from its log or its record (SI: ``t``, ``y``, ``xd``, ``f``, ``fd``, ``u``,
    ``rho``, ``stage``; a lead-in at ``t`` < 0): force, laser and reference (and the needle's tip and the
    chorion's surface as the rig estimates them, where given: ``tip`` per sample, ``surface_m``), voltage,
    weight factor, stage, each transition a dotted line (``events``: the record's ``{"t_s", "to"}``)."""
    t = sig["t"]
    fig, ax = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    ax[0].plot(t, sig["f"] * 1e3, lw=0.7, label="measured")
    ax[0].plot(t, sig["fd"] * 1e3, "k--", lw=0.7, label="desired")
    ax[0].set_ylabel("force [mN]")
    ax[1].plot(t, sig["y"] * 1e6, lw=0.8, label="laser")
    ax[1].plot(t, sig["xd"] * 1e6, "k--", lw=0.6, label="reference")
    if tip is not None:
        ax[1].plot(t, tip * 1e6, lw=0.6, label="tip (estimated)")
    if surface_m is not None:
        ax[1].axhline(surface_m * 1e6, color="0.4", lw=0.5, ls="--", label="chorion surface (estimated)")
    ax[1].set_ylabel("x [um]")
    ax[2].plot(t, sig["u"], lw=0.8)
    ax[2].set_ylabel("u [V]")
    ax[3].plot(t, sig["rho"], lw=0.8)
    ax[3].set_ylabel("weight rho")
    ax[4].step(t, sig["stage"], where="post", lw=0.8)
    ax[4].set_yticks(range(-1, len(RIG_STAGES) - 1))
    ax[4].set_yticklabels(RIG_STAGES, fontsize=7)
    ax[4].set_xlabel("t [s]")
    for e in events or []:
        for a in ax:
            a.axvline(e["t_s"], color="0.6", lw=0.5, ls=":")
    for a in ax[:2]:
        a.legend(loc="best", fontsize=7)
    if title:
        ax[0].set_title(title)
    return save_figure(fig, path)


def plot_weight_study(study: dict, series: dict, out: Path) -> list[Path]:
    """Figs 8.4-8.5: the noisy contact force and each law's weight factor; the whole course
    (``weight.png``) and around the threshold crossing (``weight_zoom.png``)."""
    t = series["t"]
    paths = []
    for name, window in (("weight.png", None), ("weight_zoom.png", (study["t_cross_s"] - 0.02,
                                                                     study["t_cross_s"] + 0.03))):
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        ax[0].plot(t, series["f"] * 1e3, lw=0.4, label="contact force (noisy)")
        ax[0].plot(t, series["f_clean"] * 1e3, "k", lw=0.8, label="without noise")
        ax[0].axhline(study["threshold_mN"], color="r", ls="--", lw=0.8, label="threshold fp2f")
        ax[0].set_ylabel("force [mN]")
        ax[0].legend(loc="best", fontsize=7)
        for law, label in (("hybrid", "adaptive (8.4)"), ("hard-switch", "hard switch"),
                           ("force", "fixed-rate blend")):
            ax[1].plot(t, series[law], lw=0.8, label=label)
        ax[1].set_ylabel("weight rho")
        ax[1].set_xlabel("t [s]")
        ax[1].legend(loc="best", fontsize=7)
        if window is not None:
            ax[1].set_xlim(*window)
            ax[0].set_ylim(-5.0, 3.0 * study["threshold_mN"])
        ax[0].set_title(f"weight factor under a noisy contact force ({study['noise_mN']:.3g} mN noise)")
        paths.append(save_figure(fig, Path(out) / name))
    return paths
