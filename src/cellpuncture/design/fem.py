"""Plane-stress finite-element check of the PBDAM with scikit-fem (quadratic triangles).

The continuum is the layout of :mod:`cellpuncture.design.layout`, meshed
here as structured patches that share their edges node for node: each input
block and platform a rectangle whose grid lines pass through every hinge
edge and the piezo contact, each link three sheared patches (hinge, rigid
beam in three bands, hinge) whose vertical ends meet those faces.  Each quad
is split into two triangles; the field is quadratic (``ElementTriP2``), the
out-of-plane width ``w`` the thickness.

Boundary conditions follow the book's FEA: the bolted platform's bottom edge
is clamped; the piezo imposes ``u_x = +/- dx`` on each block's contact edge
(``|y| <= piezo_height / 2``, free to slide in y: a ball contact).  The piezo
force is the reaction on those degrees of freedom; the amplification is the
needle platform's mean drop on its top edge over ``2 dx``.  Modes: the same
clamp, piezo out.

The hinges meet the blocks at sharp re-entrant corners, where the elastic
stress is singular, so the largest stress grows slowly with refinement.  We
report it at the quadrature points (never a corner) and say so; the hinge
stress proper is read away from the corners.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import eigsh
from scipy.spatial import cKDTree
from skfem import Basis, BilinearForm, ElementTriP2, ElementVector, MeshTri, asm, condense, solve
from skfem.helpers import dot
from skfem.models.elasticity import lame_parameters, linear_elasticity

from .layout import layout
from .pbdam import PBDAMGeometry


def _axis(breaks: list[float], fine: set[int], n_fine: int, h: float) -> np.ndarray:
    """Grid coordinates through sorted ``breaks``: ``n_fine`` cells in the intervals listed in ``fine``, else ~``h``."""
    pts = [breaks[0]]
    for i, (u0, u1) in enumerate(zip(breaks[:-1], breaks[1:])):
        n = n_fine if i in fine else max(1, int(np.ceil((u1 - u0) / h - 1e-9)))
        pts.extend(np.linspace(u0, u1, n + 1)[1:])
    return np.array(pts)


def _tensor(xs: np.ndarray, ys: np.ndarray, mapping) -> tuple[np.ndarray, np.ndarray]:
    """Nodes ``mapping(u, v)`` of a tensor grid and its triangles (two per cell)."""
    U, V = np.meshgrid(xs, ys, indexing="ij")
    X, Y = mapping(U, V)
    nu, nv = len(xs), len(ys)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tri = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return np.column_stack([X.ravel(), Y.ravel()]), tri


def _intervals_with(breaks: list[float], spans: list[tuple[float, float]]) -> set[int]:
    """Indices of the intervals of ``breaks`` that are one of ``spans``."""
    out = set()
    for lo, hi in spans:
        i = int(np.argmin(np.abs(np.array(breaks) - lo)))
        if np.isclose(breaks[i + 1], hi, rtol=0, atol=1e-12):
            out.add(i)
    return out


def mesh_pbdam(g: PBDAMGeometry, refine: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Nodes [m] (n, 2) and triangles (m, 3) of the mechanism; ``refine`` scales every subdivision.

    Base subdivision: 2 triangles' rows across a hinge, 8 cells along it,
    1 mm cells in the blocks, platforms and rigid beams (each times ``refine``).
    """
    lay = layout(g)
    s_a, c_a = np.sin(g.alpha), np.cos(g.alpha)
    ht, hc = lay.half_thickness
    nt, na, h = 2 * refine, 8 * refine, 1e-3 / refine
    parts = []
    # input blocks
    hinge_spans = [(y - ht, y + ht) for y in (*lay.y_block, *(-y for y in lay.y_block))]
    hp = g.piezo_height / 2
    yb = sorted({-lay.block_half_height, lay.block_half_height, -hp, hp, *(v for sp in hinge_spans for v in sp)})
    ys = _axis(yb, _intervals_with(yb, hinge_spans), nt, h)
    for sx in (1, -1):
        xs = _axis([lay.x_in, lay.x_in + g.block_width], set(), 0, h)
        parts.append(_tensor(sx * xs, ys, lambda u, v: (u, v)))
    # platforms
    for sy in (1, -1):
        spans = [(sy * y - ht, sy * y + ht) for y in lay.y_platform]
        yp = sorted({sy * lay.platform_y0, sy * lay.platform_y1, *(v for sp in spans for v in sp)})
        ys_p = _axis(yp, _intervals_with(yp, spans), nt, h)
        xs = _axis([-g.platform_width / 2, g.platform_width / 2], set(), 0, h)
        parts.append(_tensor(xs, ys_p, lambda u, v: (u, v)))
    # links: (s along, n vertical offset) -> x = x0 + sx s cos(alpha), y = y0 - sy s sin(alpha) + n
    n_hinge = np.linspace(-ht, ht, nt + 1)
    n_side = max(1, int(np.ceil((hc - ht) / h)))
    n_rigid = np.concatenate([np.linspace(-hc, -ht, n_side + 1)[:-1], n_hinge, np.linspace(ht, hc, n_side + 1)[1:]])
    s_h1 = np.linspace(0.0, g.a, na + 1)
    s_r = np.linspace(g.a, g.a + g.b, max(2, int(np.ceil(g.b / h))) + 1)
    s_h2 = np.linspace(g.a + g.b, g.l, na + 1)
    for link in lay.links():
        x0, y0 = link.platform_end

        def mapping(s, n, x0=x0, y0=y0, sx=link.sx, sy=link.sy):
            return x0 + sx * s * c_a, y0 - sy * s * s_a + n

        for ss, nn in ((s_h1, n_hinge), (s_r, n_rigid), (s_h2, n_hinge)):
            parts.append(_tensor(ss, nn, mapping))
    # merge coincident nodes
    offsets = np.cumsum([0] + [p.shape[0] for p, _ in parts])
    pts = np.concatenate([p for p, _ in parts])
    tris = np.concatenate([t + o for (_, t), o in zip(parts, offsets[:-1])])
    pairs = cKDTree(pts).query_pairs(1e-9, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
    _, label = connected_components(graph, directed=False)  # one label (0, 1, ...) per physical node
    _, first = np.unique(label, return_index=True)
    return pts[first], label[tris]


@dataclass(frozen=True)
class FEMResult:
    """What the finite-element model says about a geometry."""

    amplification: float
    input_stiffness: float
    max_stress: float
    frequencies: np.ndarray
    n_elements: int
    n_dofs: int
    mesh: MeshTri
    displacement: np.ndarray
    modes: np.ndarray
    basis: Basis


def _assemble(g: PBDAMGeometry, refine: int):
    p, t = mesh_pbdam(g, refine)
    mesh = MeshTri(np.ascontiguousarray(p.T), np.ascontiguousarray(t.T))
    basis = Basis(mesh, ElementVector(ElementTriP2()), intorder=4)
    lam, mu = lame_parameters(g.E, g.nu)
    lam_ps = 2 * lam * mu / (lam + 2 * mu)  # plane stress
    K = g.w * asm(linear_elasticity(lam_ps, mu), basis)

    @BilinearForm
    def mass(u, v, w):
        return dot(u, v)

    M = g.rho * g.w * asm(mass, basis)
    return mesh, basis, K, M, lam_ps, mu


def fem_analysis(g: PBDAMGeometry, *, refine: int = 1, dx: float = 10e-6, n_modes: int = 6) -> FEMResult:
    """Statics at ``dx`` per side [m] and the ``n_modes`` lowest modes of the continuum."""
    lay = layout(g)
    mesh, basis, K, M, lam_ps, mu = _assemble(g, refine)
    tol = 1e-9
    clamp = basis.get_dofs(lambda x: np.abs(x[1] + lay.platform_y1) < tol).all()
    hp = g.piezo_height / 2 + tol
    right = basis.get_dofs(lambda x: (np.abs(x[0] - lay.x_in) < tol) & (np.abs(x[1]) <= hp)).all("u^1")
    left = basis.get_dofs(lambda x: (np.abs(x[0] + lay.x_in) < tol) & (np.abs(x[1]) <= hp)).all("u^1")
    top = basis.get_dofs(lambda x: np.abs(x[1] - lay.platform_y1) < tol).nodal["u^2"]
    u = np.zeros(basis.N)
    u[right], u[left] = dx, -dx
    fixed = np.concatenate([clamp, right, left])
    u = solve(*condense(K, np.zeros(basis.N), x=u, D=fixed))
    force = float((K @ u)[right].sum())
    amp = -float(u[top].mean()) / (2 * dx)
    # von Mises stress at the quadrature points (plane stress)
    grad = basis.interpolate(u).grad
    exx, eyy = grad[0, 0], grad[1, 1]
    exy = 0.5 * (grad[0, 1] + grad[1, 0])
    sxx = 2 * mu * exx + lam_ps * (exx + eyy)
    syy = 2 * mu * eyy + lam_ps * (exx + eyy)
    sxy = 2 * mu * exy
    vm = np.sqrt(sxx ** 2 - sxx * syy + syy ** 2 + 3 * sxy ** 2)
    # modes: clamp only, piezo out
    free = np.setdiff1d(np.arange(basis.N), clamp)
    Kf, Mf = K[free][:, free], M[free][:, free]
    w2, vecs = eigsh(Kf, k=n_modes, M=Mf, sigma=0.0, which="LM")
    order = np.argsort(w2)
    shapes = np.zeros((basis.N, n_modes))
    shapes[free] = vecs[:, order]
    freqs = np.sqrt(np.clip(w2[order], 0, None)) / (2 * np.pi)
    return FEMResult(amp, force / (2 * dx), float(vm.max()), freqs, mesh.t.shape[1], basis.N, mesh, u, shapes,
                     basis)
