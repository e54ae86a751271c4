"""A 2D Euler-Bernoulli beam-frame solver: statics and modes (the start of the ch. 2 design tools).

Each element is a straight prismatic beam between two nodes with three
degrees of freedom per node (u, v, theta): axial stiffness ``E A / L``,
bending ``E I``, and the consistent mass matrix (axial and bending parts).
Assembly, supports (fixed degrees of freedom), a static solve ``K d = f`` and
the generalised eigenproblem ``K phi = w^2 M phi`` (lowest modes first) are
vectorised with numpy/scipy, fast enough to sit inside an optimiser.
Element stresses: axial ``N / A`` plus bending ``M c / I`` at both ends.
SI throughout.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.linalg import eigh
from scipy.sparse.linalg import MatrixRankWarning, spsolve

from ..core.errors import ConfigError

SHEAR_FACTOR = 5.0 / 6.0  # Timoshenko's shear coefficient of a rectangular section


@dataclass
class Frame:
    """Nodes, elements, supports and loads of a plane frame.

    Attributes
    ----------
    nodes : ndarray, shape (n, 2)
        Coordinates [m].
    elements : ndarray of int, shape (e, 2)
        Node indices of each beam.
    E, A, I, rho : ndarray, shape (e,)
        Young's modulus [Pa], area [m^2], second moment [m^4], density [kg/m^3].
    half_depth : ndarray, shape (e,)
        Distance from the neutral axis to the outer fibre [m] (for stresses).
    fixed : list of int
        Fixed global degrees of freedom (3 per node: u, v, theta).
    point_masses : dict
        Node index -> lumped mass [kg] (blocks, output platform).
    G : ndarray, shape (e,), optional
        Shear modulus [Pa]: Timoshenko bending stiffness with the rectangle's
        shear factor 5/6 (deep beams); ``None`` is Euler-Bernoulli.
    """

    nodes: np.ndarray
    elements: np.ndarray
    E: np.ndarray
    A: np.ndarray
    I: np.ndarray
    rho: np.ndarray
    half_depth: np.ndarray
    fixed: list = field(default_factory=list)
    point_masses: dict = field(default_factory=dict)
    G: np.ndarray | None = None

    def __post_init__(self):
        self.nodes = np.asarray(self.nodes, float)
        self.elements = np.asarray(self.elements, int)
        n_e = self.elements.shape[0]
        for name in ("E", "A", "I", "rho", "half_depth"):
            v = np.broadcast_to(np.asarray(getattr(self, name), float), (n_e,)).copy()
            if not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ConfigError(f"frame: {name} must be positive and finite for every element")
            setattr(self, name, v)
        if self.G is not None:
            self.G = np.broadcast_to(np.asarray(self.G, float), (n_e,)).copy()
            if not np.all(np.isfinite(self.G)) or np.any(self.G <= 0):
                raise ConfigError("frame: G must be positive and finite for every element")
        lengths = self.lengths
        if np.any(lengths <= 0):
            raise ConfigError("frame: an element has zero length")

    @property
    def ndof(self) -> int:
        return 3 * self.nodes.shape[0]

    @property
    def lengths(self) -> np.ndarray:
        d = self.nodes[self.elements[:, 1]] - self.nodes[self.elements[:, 0]]
        return np.hypot(d[:, 0], d[:, 1])

    def _transforms(self):
        d = self.nodes[self.elements[:, 1]] - self.nodes[self.elements[:, 0]]
        L = np.hypot(d[:, 0], d[:, 1])
        c, s = d[:, 0] / L, d[:, 1] / L
        T = np.zeros((len(L), 6, 6))
        for k in (0, 3):
            T[:, k, k] = c
            T[:, k, k + 1] = s
            T[:, k + 1, k] = -s
            T[:, k + 1, k + 1] = c
            T[:, k + 2, k + 2] = 1.0
        return L, T

    def _local_stiffness(self, L):
        E, A, I = self.E, self.A, self.I
        k = np.zeros((len(L), 6, 6))
        ea, ei = E * A / L, E * I
        k[:, 0, 0] = k[:, 3, 3] = ea
        k[:, 0, 3] = k[:, 3, 0] = -ea
        # Timoshenko's shear parameter (0: Euler-Bernoulli)
        phi = np.zeros_like(L) if self.G is None else 12 * ei / (SHEAR_FACTOR * self.G * A * L ** 2)
        one, four, two = np.ones_like(L), 4 + phi, 2 - phi
        b = np.array([[12 * one, 6 * one, -12 * one, 6 * one], [6 * one, four, -6 * one, two],
                      [-12 * one, -6 * one, 12 * one, -6 * one], [6 * one, two, -6 * one, four]]) / (1 + phi)
        idx = [1, 2, 4, 5]  # v1, theta1, v2, theta2; theta rows and columns carry a factor L
        for a, ia in enumerate(idx):
            for bb, ib in enumerate(idx):
                k[:, ia, ib] = b[a, bb] * ei * L ** ((a % 2) + (bb % 2)) / L ** 3
        return k

    def _local_mass(self, L):
        idx = [1, 2, 4, 5]
        m = np.zeros((len(L), 6, 6))
        mt = self.rho * self.A * L
        m[:, 0, 0] = m[:, 3, 3] = mt / 3
        m[:, 0, 3] = m[:, 3, 0] = mt / 6
        mb = np.array([[156, 22, 54, -13], [22, 4, 13, -3], [54, 13, 156, -22], [-13, -3, -22, 4]], float)
        for a, ia in enumerate(idx):
            for bb, ib in enumerate(idx):
                m[:, ia, ib] = mt / 420 * mb[a, bb] * L ** ((a % 2) + (bb % 2))
        return m

    def _element_matrices(self, mass: bool = True):
        L, T = self._transforms()
        Tt = np.swapaxes(T, 1, 2)
        kg = Tt @ self._local_stiffness(L) @ T
        mg = Tt @ self._local_mass(L) @ T if mass else None
        dofs = np.concatenate([3 * self.elements[:, [0]] + np.arange(3), 3 * self.elements[:, [1]] + np.arange(3)],
                              axis=1)
        rows = np.repeat(dofs[:, :, None], 6, axis=2).ravel()
        cols = np.repeat(dofs[:, None, :], 6, axis=1).ravel()
        return rows, cols, kg.ravel(), None if mg is None else mg.ravel()

    def stiffness(self) -> sparse.csc_matrix:
        """Global stiffness matrix (sparse, before supports)."""
        rows, cols, kv, _ = self._element_matrices(mass=False)
        return sparse.csc_matrix((kv, (rows, cols)), shape=(self.ndof, self.ndof))

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Global stiffness and consistent mass matrices (dense, before supports)."""
        rows, cols, kv, mv = self._element_matrices()
        shape = (self.ndof, self.ndof)
        K = sparse.coo_matrix((kv, (rows, cols)), shape=shape).toarray()
        M = sparse.coo_matrix((mv, (rows, cols)), shape=shape).toarray()
        for node, mass in self.point_masses.items():
            M[3 * node, 3 * node] += mass
            M[3 * node + 1, 3 * node + 1] += mass
        return K, M

    def _free(self):
        free = np.ones(self.ndof, bool)
        free[list(self.fixed)] = False
        return free

    def solve(self, loads: dict) -> np.ndarray:
        """Static displacements for ``{dof: force or moment}``; all dofs [m, rad].

        Raises
        ------
        ConfigError
            If the supports leave the frame a mechanism (singular stiffness).
        """
        K = self.stiffness()
        f = np.zeros(self.ndof)
        for dof, val in loads.items():
            f[dof] += val
        free = np.flatnonzero(self._free())
        d = np.zeros(self.ndof)
        with warnings.catch_warnings():
            warnings.simplefilter("error", MatrixRankWarning)
            try:
                d[free] = spsolve(K[free][:, free], f[free])
            except MatrixRankWarning:
                raise ConfigError("frame: the supports leave a mechanism (singular stiffness)") from None
        if not np.all(np.isfinite(d)):
            raise ConfigError("frame: the supports leave a mechanism (singular stiffness)")
        return d

    def _free_matrices(self):
        K, M = self.matrices()
        free = self._free()
        return K[np.ix_(free, free)], M[np.ix_(free, free)], free

    def frequencies(self, n: int = 1) -> np.ndarray:
        """The ``n`` lowest natural frequencies [Hz], without the shapes (cheaper)."""
        Kf, Mf, _ = self._free_matrices()
        w2 = eigh(Kf, Mf, subset_by_index=[0, n - 1], eigvals_only=True)
        return np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi)

    def modes(self, n: int = 6) -> tuple[np.ndarray, np.ndarray]:
        """The ``n`` lowest natural frequencies [Hz] and mode shapes (columns over all dofs)."""
        Kf, Mf, free = self._free_matrices()
        w2, v = eigh(Kf, Mf, subset_by_index=[0, n - 1])
        shapes = np.zeros((self.ndof, n))
        shapes[free] = v
        return np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi), shapes

    def stresses(self, d: np.ndarray) -> np.ndarray:
        """Largest |normal stress| in each element (axial plus bending at the ends) [Pa]."""
        L, T = self._transforms()
        kl = self._local_stiffness(L)
        dofs = np.concatenate([3 * self.elements[:, [0]] + np.arange(3), 3 * self.elements[:, [1]] + np.arange(3)],
                              axis=1)
        de = np.einsum("eij,ej->ei", T, d[dofs])
        fl = np.einsum("eij,ej->ei", kl, de)  # local end forces: N1, V1, M1, N2, V2, M2
        axial = np.abs(fl[:, 0]) / self.A
        bend = np.maximum(np.abs(fl[:, 2]), np.abs(fl[:, 5])) * self.half_depth / self.I
        return axial + bend


def cantilever(length: float, n_el: int, *, E: float, b: float, h: float, rho: float) -> Frame:
    """A cantilever along x, clamped at x = 0, of rectangular section ``b x h`` (for tests and checks)."""
    x = np.linspace(0.0, length, n_el + 1)
    nodes = np.column_stack([x, np.zeros_like(x)])
    els = np.column_stack([np.arange(n_el), np.arange(1, n_el + 1)])
    return Frame(nodes, els, E, b * h, b * h ** 3 / 12, rho, h / 2, fixed=[0, 1, 2])
