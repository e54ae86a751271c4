"""The parallel bridge-type displacement amplifier (PBDAM) of ch. 2: geometry and the analytical models.

Conventions (where factor-of-2 errors live):

* one *quarter* is one link: flexible hinge (length ``a``, thickness ``t``),
  rigid beam (``b``, thickness ``c``), flexible hinge (``a``, ``t``), of length
  ``l = 2a + b`` between an input block and an output platform, inclined at
  ``alpha`` to the input (x) axis;
* ``dx`` is the input displacement of *one side* (the piezo pushes each input
  block out by ``dx``; its own extension is ``q = 2 dx``), ``dy`` the quarter's
  output (a platform's motion relative to the input blocks).  With the bottom
  platform bolted down the needle platform moves ``2 dy`` for ``q = 2 dx``, so
  the amplification ``A = dy/dx = 2dy/q`` is the same for a quarter, a half
  and the whole mechanism (the book's 89.9 um for 5 um a side is ``A = 8.99``);
* ``Fx`` is the force on one link along x.  Each input block carries
  ``links_per_side = 4`` links (a parallel pair up, a pair down: the book's 16
  hinges), so the piezo force is ``F = 4 Fx`` and the input stiffness the
  piezo sees, ``k_in = F / q``, is ``4 k_quarter / 2 = 2 k_quarter``.

Every model reduces a link to two end-to-end stiffnesses, along it
(``k_par``) and across it (``k_perp``, ends guided: neither the block nor the
platform turns), and :func:`quarter` turns those into ``(A, k_quarter)``.
The block is free to slide in y against the link (the piezo's ball contact
is frictionless), so the link's end force has no y part.  Resolving the end's
relative displacement along and across the link then gives::

    A = sin(alpha) cos(alpha) (k_par - k_perp) / (k_par sin^2(alpha) + k_perp cos^2(alpha))
    k_quarter = k_par k_perp / (k_par sin^2(alpha) + k_perp cos^2(alpha))

and ``k_par -> inf`` gives ``A -> cot(alpha)``.

Model 1 (rigid links, revolute hinges, large displacement, (2.1)-(2.4))::

    dy = l sin(alpha) - sqrt(l^2 sin^2(alpha) - dx^2 - 2 l dx cos(alpha))

with the small-signal limit ``dy/dx -> cot(alpha)``.

Model 2 (each hinge a rotational spring ``Kr = E w t^3 / (12 a)`` at its
centre, as the book's §2.3.1 puts the pivot, and the link a tensile spring
``Kt``; virtual work, small displacement).  Derived here, since the book's
closed forms are not legible: the pivots are ``l_p = a + b`` apart, a
transverse end offset ``d`` turns the link by ``d / l_p`` against two hinges,
so ``k_perp = 2 Kr / l_p^2``; ``k_par = Kt``, the two hinges and the rigid
beam in series.  ``Kt -> inf`` gives ``cot(alpha)``.  (The book's (2.11)
keeps only the rotation's part of ``dy``; the stretch term lowers the
amplification by a few per cent.)

Model 3 (variable-section beam chain, Euler-Bernoulli, (2.15)-(2.31)): the
link is a guided beam of three prismatic segments (``E w t^3/12``,
``E w c^3/12``, ``E w t^3/12``).  Clamped at one end and loaded by a
transverse force ``V`` and a moment ``M`` at the other, its tip deflection
and slope are ``[I2 I1; I1 I0] [V; M]`` with ``Ik = int (l - s)^k / EI(s) ds``;
the guided end (slope 0) gives ``k_perp = 1 / (I2 - I1^2 / I0)`` and a
hinge-root moment ``V l / 2``.  ``k_par`` as model 2.  For a uniform beam
this is the textbook ``12 EI / l^3``.

Both models can add the give of the supports at the hinge roots
(:func:`root_stiffness`, on by default): a thin strip built into a block is
not perfectly clamped, and without it the stiffness is 11-15 % above the
finite-element model's; the book's models leave it out.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from ..core.errors import ConfigError

LINKS_PER_SIDE = 4


@dataclass(frozen=True)
class PBDAMGeometry:
    """The amplifier's complete geometry (metres, radians), material and output mass.

    The book gives the hinge (``a, b, c, t``) and the material; every other
    dimension is ours (``not given``), chosen for a compact layout around a
    3 x 3 mm piezo stack, and documented in the README.

    Attributes
    ----------
    a, b, c, t : float
        Flexible-hinge length, rigid-beam length, rigid-beam thickness, hinge
        thickness [m] (book's optimum: 3.13, 6.46, 4.35, 0.29 mm).
    w : float
        Out-of-plane width [m] (not given; ours 8 mm).
    alpha : float
        Link inclination to the input axis [rad] (not given; ours 6 degrees,
        whose rigid-link ratio ``cot(alpha) = 9.5`` sits just above the book's 8.99).
    link_gap : float
        Clear gap between the rigid beams of a parallel link pair [m] (ours 1 mm).
    block_width : float
        Input block's size along x [m] (ours 4 mm).
    piezo_height : float
        Piezo stack's size along y, the contact on each block [m] (ours 3 mm).
    clearance : float
        Clear gap between the piezo and the links or platforms [m] (ours 0.3 mm).
    platform_width : float
        Output platform's size along x [m] (ours 4 mm).
    margin : float
        Material beyond the outermost hinge on blocks and platforms [m] (ours 0.5 mm).
    output_mass : float
        Mass carried by the needle platform (needle holder) [kg] (ours 0).
    E, rho, nu : float
        Young's modulus [Pa], density [kg/m^3], Poisson ratio (book's resin: 1.5 GPa, 905, 0.41).
    yield_strength : float
        Allowable stress of the printed resin [Pa] (not given; ours 30 MPa,
        a polypropylene's yield).
    """

    a: float = 3.13e-3
    b: float = 6.46e-3
    c: float = 4.35e-3
    t: float = 0.29e-3
    w: float = 8e-3
    alpha: float = float(np.deg2rad(6.0))
    link_gap: float = 1e-3
    block_width: float = 4e-3
    piezo_height: float = 3e-3
    clearance: float = 0.3e-3
    platform_width: float = 4e-3
    margin: float = 0.5e-3
    output_mass: float = 0.0
    E: float = 1.5e9
    rho: float = 905.0
    nu: float = 0.41
    yield_strength: float = 30e6

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ConfigError(f"geometry: {f.name} = {v!r} is not a finite number")
        if not self.link_gap > 0:
            raise ConfigError(f"geometry: link_gap = {self.link_gap!r} m: the parallel links would intersect "
                              "(valid: > 0)")
        for name in ("a", "b", "c", "t", "w", "block_width", "piezo_height", "clearance",
                     "platform_width", "margin", "E", "rho", "yield_strength"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"geometry: {name} = {getattr(self, name)!r} is out of range (valid: > 0)")
        if not self.output_mass >= 0:
            raise ConfigError(f"geometry: output_mass = {self.output_mass!r} is out of range (valid: >= 0)")
        if not (0 < self.alpha < np.pi / 4):
            raise ConfigError(f"geometry: alpha = {self.alpha!r} rad is out of range (valid: 0 < alpha < pi/4)")
        if not self.t < self.c:
            raise ConfigError(f"geometry: t = {self.t!r} m must be thinner than the rigid beam c = {self.c!r} m")
        if not (0 <= self.nu < 0.5):
            raise ConfigError(f"geometry: nu = {self.nu!r} is out of range (valid: 0 <= nu < 0.5)")

    @property
    def l(self) -> float:
        """Link length ``2a + b`` [m]."""
        return 2 * self.a + self.b

    @property
    def pivot_length(self) -> float:
        """Distance between the two hinge centres ``a + b`` [m] (model 2's rigid link)."""
        return self.a + self.b

    @property
    def hinge_kr(self) -> float:
        """Rotational stiffness of one leaf hinge ``E w t^3 / (12 a)`` [N m/rad]."""
        return self.E * self.w * self.t ** 3 / (12 * self.a)

    @property
    def link_kt(self) -> float:
        """Tensile stiffness of one link: two hinges and the rigid beam in series [N/m]."""
        return 1.0 / (2 * self.a / (self.E * self.w * self.t) + self.b / (self.E * self.w * self.c))

    @property
    def link_mass(self) -> float:
        """Mass of one link [kg]."""
        return self.rho * self.w * (2 * self.a * self.t + self.b * self.c)

    def to_dict(self) -> dict:
        return asdict(self)


def quarter(k_par: float, k_perp: float, alpha: float) -> tuple[float, float]:
    """``(A, k_quarter [N/m])`` of a link with end stiffnesses along and across it (module docstring)."""
    s, c = np.sin(alpha), np.cos(alpha)
    if np.isinf(k_par):  # links rigid in tension
        return float(c / s), float(k_perp / (s * s))
    den = k_par * s * s + k_perp * c * c
    return float(s * c * (k_par - k_perp) / den), float(k_par * k_perp / den)


def input_stiffness(k_quarter: float, *, links_per_side: int = LINKS_PER_SIDE) -> float:
    """Stiffness the piezo sees, force over its own extension ``2 dx`` [N/m]."""
    return links_per_side * k_quarter / 2


def model1(g: PBDAMGeometry, dx: float) -> float:
    """Output displacement [m] for an input ``dx`` [m] per side, rigid links (2.4).

    Raises
    ------
    ConfigError
        If ``dx`` is beyond what the link can reach (the square root's argument negative).
    """
    l, s, c = g.l, np.sin(g.alpha), np.cos(g.alpha)
    disc = l * l * s * s - dx * dx - 2 * l * dx * c
    if disc < 0:
        raise ConfigError(f"dx = {dx!r} m is beyond the link's reach (the links would flip)")
    # rationalised: l s - sqrt(l^2 s^2 - q) = q / (l s + sqrt(...)), free of cancellation at small dx
    return float((dx * dx + 2 * l * dx * c) / (l * s + np.sqrt(disc)))


def model1_ratio(g: PBDAMGeometry, dx: float = 1e-9) -> float:
    """``dy/dx`` of model 1 (small-signal by default: ``cot(alpha)``)."""
    return model1(g, dx) / dx


def root_stiffness(g: PBDAMGeometry) -> float:
    """Rotational stiffness of one hinge root, the support's own give ``pi E w t^2 / 16.67`` [N m/rad].

    O'Donnell's root rotation of a strip built into an elastic support of the
    same material (plane stress): a moment ``M`` turns the root by
    ``16.67 M / (pi E w t^2)``, as if the hinge were ``0.44 t`` longer at each
    end.  Every hinge has two roots (block or platform, rigid beam).
    """
    return np.pi * g.E * g.w * g.t ** 2 / 16.67


def hinge_kr_effective(g: PBDAMGeometry, root_compliance: bool = True) -> float:
    """A hinge's rotational stiffness with (or without) its two roots in series [N m/rad]."""
    if not root_compliance:
        return g.hinge_kr
    return 1.0 / (1.0 / g.hinge_kr + 2.0 / root_stiffness(g))


def model2(g: PBDAMGeometry, *, kr: float | None = None, kt: float | None = None,
           root_compliance: bool = True) -> tuple[float, float]:
    """``(A, k_quarter [N/m])`` of model 2; ``kr``, ``kt`` override the hinges' own.

    ``root_compliance`` adds the two roots of :func:`root_stiffness` in series
    with each hinge (the book's model leaves them out); an explicit ``kr`` is used as given.
    """
    kr = hinge_kr_effective(g, root_compliance) if kr is None else kr
    kt = g.link_kt if kt is None else kt
    return quarter(kt, hinge_pair_perp_stiffness(g, kr), g.alpha)


def hinge_pair_perp_stiffness(g: PBDAMGeometry, kr: float) -> float:
    """Transverse stiffness of a rigid link turning on two hinges of stiffness ``kr`` at its pivots [N/m]."""
    return 2 * kr / g.pivot_length ** 2


def _chain_integrals(g: PBDAMGeometry, root_compliance: bool) -> tuple[float, float, float]:
    """``I0, I1, I2 = int (l - s)^k / EI(s) ds`` over the hinge-rigid-hinge chain (with root springs)."""
    ei_h = g.E * g.w * g.t ** 3 / 12
    ei_r = g.E * g.w * g.c ** 3 / 12
    l = g.l
    bounds = ((0.0, g.a, ei_h), (g.a, g.a + g.b, ei_r), (g.a + g.b, l, ei_h))
    out = []
    for k in (0, 1, 2):
        # int_s0^s1 (l - s)^k ds = ((l - s0)^(k+1) - (l - s1)^(k+1)) / (k + 1)
        v = sum(((l - s0) ** (k + 1) - (l - s1) ** (k + 1)) / ((k + 1) * ei) for s0, s1, ei in bounds)
        if root_compliance:  # point rotational springs at the four hinge roots
            v += sum((l - si) ** k for si in (0.0, g.a, g.a + g.b, l)) / root_stiffness(g)
        out.append(v)
    return out[0], out[1], out[2]


def link_perp_stiffness(g: PBDAMGeometry, *, root_compliance: bool = True) -> float:
    """Model 3's guided transverse stiffness of one link [N/m]."""
    i0, i1, i2 = _chain_integrals(g, root_compliance)
    return 1.0 / (i2 - i1 * i1 / i0)


def model3(g: PBDAMGeometry, *, root_compliance: bool = True) -> tuple[float, float]:
    """``(A, k_quarter [N/m])`` of model 3, the variable-section beam chain (with or without root springs)."""
    return quarter(g.link_kt, link_perp_stiffness(g, root_compliance=root_compliance), g.alpha)


def link_end_loads(g: PBDAMGeometry, dx: float, k_perp: float, *, lever: float | None = None,
                   k_par: float | None = None) -> tuple[float, float]:
    """Axial force [N] and largest hinge moment [N m] in a link for an input ``dx`` per side.

    The link's end moves ``d_perp = dx (sin(alpha) + A cos(alpha))`` across
    it, so the transverse force is ``V = k_perp d_perp``; the block's y
    balance gives the axial force ``N = V cot(alpha)``; the end moment is
    ``V lever / 2`` (antisymmetric bending; ``lever`` is ``l`` for the beam
    chain, ``l_p`` for hinges at their centres).
    """
    k_par = g.link_kt if k_par is None else k_par
    lever = g.l if lever is None else lever
    amp, _ = quarter(k_par, k_perp, g.alpha)
    s, c = np.sin(g.alpha), np.cos(g.alpha)
    v = k_perp * dx * (s + amp * c)
    return float(v * c / s), float(v * lever / 2)


def hinge_stress(g: PBDAMGeometry, dx: float, k_perp: float, *, lever: float | None = None,
                 k_par: float | None = None) -> float:
    """Largest normal stress in a hinge [Pa]: bending ``6 M / (w t^2)`` plus axial ``N / (w t)``."""
    n, m = link_end_loads(g, dx, k_perp, lever=lever, k_par=k_par)
    return abs(n) / (g.w * g.t) + 6 * abs(m) / (g.w * g.t ** 2)


def lagrange_mass(g: PBDAMGeometry, amplification: float) -> float:
    """Equivalent mass ``M`` of the working mode in the coordinate ``q = 2 dx`` [kg] ((2.33)-(2.37), ours).

    Bottom platform fixed: each input block moves ``(q/2, A q/2)``, the needle
    platform ``(0, A q)``; a lower link's centre moves ``(q/4, A q/4)``, an
    upper one's ``(q/4, 3 A q/4)``, and each link turns by ``d_perp / l_p``.
    """
    from .layout import layout

    lay = layout(g)
    A = amplification
    s, c = np.sin(g.alpha), np.cos(g.alpha)
    m1, m2, m3 = lay.block_mass, g.link_mass, lay.platform_mass + g.output_mass
    n_half = LINKS_PER_SIDE // 2  # links per side going up (and down)
    trans = 2 * m1 * (1 + A * A) / 4 + m3 * A * A
    trans += 2 * n_half * m2 * ((1 + A * A) / 16 + (1 + 9 * A * A) / 16)
    j_link = m2 * g.l ** 2 / 12
    omega_per_q = (s + A * c) / (2 * g.pivot_length)
    rot = 2 * LINKS_PER_SIDE * j_link * omega_per_q ** 2
    return float(trans + rot)


def lagrange_frequency(g: PBDAMGeometry, amplification: float, k_in: float) -> float:
    """Working-mode natural frequency ``sqrt(k_in / M) / 2 pi`` [Hz] ((2.36)-(2.39), ours).

    ``k_in`` is the static model's input stiffness (the potential energy
    ``k_in q^2 / 2``), which for model 2 reduces to the book's (2.38) form
    ``K ~ A^2 Kr / l^2`` up to its factor, which is not legible.
    """
    return float(np.sqrt(k_in / lagrange_mass(g, amplification)) / (2 * np.pi))
