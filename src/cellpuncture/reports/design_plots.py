"""Plots of the PBDAM: the deformed shape and the first six modes (FEM, with the frame drawn over)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.tri import Triangulation  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from .plots import save_figure  # noqa: E402


def _nodal(res, field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertex values (x, y) of a P2 vector field on the FEM's mesh."""
    dofs = res.basis.nodal_dofs  # (2, n_vertices)
    return field[dofs[0]], field[dofs[1]]


def _draw(ax, res, field: np.ndarray, frame, frame_d: np.ndarray | None, scale: float) -> None:
    p = res.mesh.p
    ux, uy = _nodal(res, field)
    tri = Triangulation((p[0] + scale * ux) * 1e3, (p[1] + scale * uy) * 1e3, res.mesh.t.T)
    ax.tripcolor(tri, np.hypot(ux, uy), shading="gouraud", cmap="viridis")
    if frame is not None and frame_d is not None:
        nodes = frame.frame.nodes
        d = frame_d.reshape(-1, 3)
        # modes have no sign: turn the frame's to agree with the FEM's at the nearest vertices
        near = cKDTree(p.T).query(nodes)[1]
        if np.sum(ux[near] * d[:, 0] + uy[near] * d[:, 1]) < 0:
            d = -d
        fs = scale * np.max(np.hypot(ux, uy)) / max(np.max(np.hypot(d[:, 0], d[:, 1])), 1e-30)
        xy = (nodes + fs * d[:, :2]) * 1e3
        for n0, n1 in frame.frame.elements:
            ax.plot(xy[[n0, n1], 0], xy[[n0, n1], 1], "w-", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")


def plot_deformed(res, frame, frame_d: np.ndarray, path: Path) -> Path:
    """The static deformation (exaggerated), colour = |u|; the frame's deformed centrelines in white."""
    fig, ax = plt.subplots(figsize=(7, 5))
    umax = np.max(np.abs(res.displacement))
    scale = 0.05 * max(np.ptp(res.mesh.p[0]), np.ptp(res.mesh.p[1])) / umax
    _draw(ax, res, res.displacement, frame, frame_d, scale)
    ax.set_title(f"PBDAM, 5 um each side: amplification {res.amplification:.2f} (shape x{scale:.0f})")
    return save_figure(fig, path, dpi=110)


def plot_modes(res, frame, frame_f: np.ndarray, frame_shapes: np.ndarray, path: Path) -> Path:
    """The first six FEM modes with their frequencies and the frame's beside them."""
    n = min(6, res.modes.shape[1])
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    size = max(np.ptp(res.mesh.p[0]), np.ptp(res.mesh.p[1]))
    for i, ax in enumerate(axes.ravel()[:n]):
        shape = res.modes[:, i]
        ux, uy = _nodal(res, shape)
        scale = 0.08 * size / max(np.max(np.hypot(ux, uy)), 1e-30)
        fd = frame_shapes[:, i] if i < frame_shapes.shape[1] else None
        _draw(ax, res, shape, frame, fd, scale)
        ff = f", frame {frame_f[i]:.0f} Hz" if i < len(frame_f) else ""
        ax.set_title(f"mode {i + 1}: FEM {res.frequencies[i]:.0f} Hz{ff}", fontsize=9)
    return save_figure(fig, path, dpi=110)


def plot_pareto(front: list[dict], model: str, path: Path) -> Path:
    """Natural frequency against amplification along the front, with the check model's figures."""
    pts = [p for p in front if p["feasible"]]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([p["amplification"] for p in pts], [p["natural_frequency_hz"] for p in pts], "o-", label=f"model {model}")
    ax.plot([p["check_amplification"] for p in pts], [p["check_frequency_hz"] for p in pts], "s--",
            label=f"same designs, {pts[0]['check_model'] if pts else ''}")
    ax.set_xlabel("amplification")
    ax.set_ylabel("natural frequency [Hz]")
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    return save_figure(fig, path, dpi=110)
