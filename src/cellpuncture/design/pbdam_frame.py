"""The whole PBDAM as a 2D beam frame (:mod:`cellpuncture.design.frame`): statics and modes.

Parts, from :func:`cellpuncture.design.layout.layout`:

* each link is six beams along its centreline: two per hinge (``t``), two for
  the rigid beam (``c``), so the hinges bend along their whole length;
* each input block is a vertical beam on its centreline, ``block_width`` deep;
  each platform a vertical beam on ``x = 0``, ``platform_width`` deep; short
  stiff, massless arms carry them to the faces the links meet;
* the bolted platform's bottom node is clamped; the piezo is a pair of equal
  and opposite forces on the blocks' centrelines at ``y = 0`` (statics) and
  absent (modes), as in the book's FEA.

Amplification is the needle platform's drop over the piezo's extension,
input stiffness the piezo force over that extension.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frame import Frame
from .layout import layout
from .pbdam import PBDAMGeometry

_ARM_RHO = 1e-6  # arms inside blocks and platforms carry (almost) no mass of their own: the beams already do


@dataclass
class PBDAMFrame:
    """The assembled frame and the nodes that matter."""

    frame: Frame
    output_node: int
    contact_nodes: tuple[int, int]  # right, left
    hinge_elements: np.ndarray


def build_frame(g: PBDAMGeometry) -> PBDAMFrame:
    """Assemble the frame model of ``g`` (see the module docstring)."""
    lay = layout(g)
    nodes: list[tuple[float, float]] = []
    index: dict[tuple[float, float], int] = {}

    def node(x: float, y: float) -> int:
        key = (round(x, 12), round(y, 12))
        if key not in index:
            index[key] = len(nodes)
            nodes.append((x, y))
        return index[key]

    els, E, A, I, rho, half = [], [], [], [], [], []

    def beam(n0: int, n1: int, depth: float, density: float = g.rho) -> int:
        els.append((n0, n1))
        E.append(g.E)
        A.append(g.w * depth)
        I.append(g.w * depth ** 3 / 12)
        rho.append(density)
        half.append(depth / 2)
        return len(els) - 1

    def chain(points: list[int], depth: float, density: float = g.rho) -> list[int]:
        return [beam(p, q, depth, density) for p, q in zip(points[:-1], points[1:])]

    hinges = []
    # platforms: vertical beams on x = 0 with arms to the link ends
    pw = g.platform_width
    for sy in (1, -1):
        ys = sorted({sy * lay.platform_y0, sy * lay.platform_y1, *(sy * y for y in lay.y_platform)})
        chain([node(0.0, y) for y in ys], pw)
        for y in lay.y_platform:
            for sx in (1, -1):
                beam(node(0.0, sy * y), node(sx * pw / 2, sy * y), pw, _ARM_RHO)
    # blocks: vertical beams on their centrelines with arms to the face
    xc = lay.x_in + g.block_width / 2
    face_y = sorted({0.0, *lay.y_block, *(-y for y in lay.y_block)})
    for sx in (1, -1):
        ys = sorted({-lay.block_half_height, lay.block_half_height, *face_y})
        chain([node(sx * xc, y) for y in ys], g.block_width)
        for y in (*lay.y_block, *(-y for y in lay.y_block)):
            beam(node(sx * xc, y), node(sx * lay.x_in, y), g.block_width, _ARM_RHO)
    # links: hinge (2 beams), rigid (2), hinge (2)
    s_h = [0.0, g.a / 2, g.a]
    s_r = [g.a, g.a + g.b / 2, g.a + g.b]
    s_h2 = [g.a + g.b, g.a + g.b + g.a / 2, g.l]
    for link in lay.links():
        p0, p1 = np.array(link.platform_end), np.array(link.block_end)
        e = (p1 - p0) / g.l  # the link's straight centreline, platform to block
        pts = {s: node(*(p0 + s * e)) for s in (*s_h, *s_r[1:], *s_h2[1:])}
        hinges += chain([pts[s] for s in s_h], g.t)
        chain([pts[s] for s in s_r], g.c)
        hinges += chain([pts[s] for s in s_h2], g.t)
    bottom = index[(round(0.0, 12), round(-lay.platform_y1, 12))]
    point_masses = {}
    out = index[(0.0, round(lay.platform_y1, 12))]
    if g.output_mass > 0:
        point_masses[out] = g.output_mass
    frame = Frame(np.array(nodes), np.array(els), np.array(E), np.array(A), np.array(I), np.array(rho),
                  np.array(half), G=g.E / (2 * (1 + g.nu)), fixed=[3 * bottom, 3 * bottom + 1, 3 * bottom + 2],
                  point_masses=point_masses)
    right = index[(round(xc, 12), 0.0)]
    left = index[(round(-xc, 12), 0.0)]
    return PBDAMFrame(frame, out, (right, left), np.array(hinges))


@dataclass(frozen=True)
class FrameStatics:
    """Static results for a given input per side."""

    amplification: float
    input_stiffness: float
    max_hinge_stress: float
    displacements: np.ndarray


def frame_statics(g: PBDAMGeometry, dx: float = 10e-6, model: PBDAMFrame | None = None) -> FrameStatics:
    """Amplification, input stiffness [N/m] and largest hinge stress [Pa] at ``dx`` per side [m]."""
    m = build_frame(g) if model is None else model
    right, left = m.contact_nodes
    d = m.frame.solve({3 * right: 1.0, 3 * left: -1.0})  # a 1 N piezo force
    q = d[3 * right] - d[3 * left]
    scale = 2 * dx / q
    d = d * scale
    amp = -d[3 * m.output_node + 1] / (2 * dx)
    k_in = 1.0 / q
    stress = float(m.frame.stresses(d)[m.hinge_elements].max())
    return FrameStatics(float(amp), float(k_in), stress, d)


def frame_modes(g: PBDAMGeometry, n: int = 6, model: PBDAMFrame | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` lowest natural frequencies [Hz] (piezo out) and mode shapes."""
    m = build_frame(g) if model is None else model
    return m.frame.modes(n)
