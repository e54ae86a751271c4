"""Plots of runs: reference and output, error, voltage."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..core.results import Run  # noqa: E402


def plot_tracking(run: Run, path: str | Path, *, title: str = "") -> Path:
    """Save a three-panel PNG: reference and output [um], error [um], voltage [V]."""
    t = run.t
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(t, run["xd"] * 1e6, label="reference")
    ax[0].plot(t, run["x"] * 1e6, "--", label="output")
    ax[0].set_ylabel("x [um]")
    ax[0].legend(loc="best")
    ax[1].plot(t, run.error * 1e6)
    ax[1].set_ylabel("error [um]")
    ax[2].plot(t, run["u"])
    ax[2].set_ylabel("u [V]")
    ax[2].set_xlabel("t [s]")
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
