"""The parallel bridge-type displacement amplifier (PBDAM) of ch. 2: geometry and models 1 and 2.

Conventions (where factor-of-2 errors live):

* one *quarter* is one link: flexible hinge (length ``a``, thickness ``t``),
  rigid beam (``b``, thickness ``c``), flexible hinge (``a``, ``t``), of length
  ``l = 2a + b`` between an input block and the output platform, inclined at
  ``alpha`` to the input (x) axis;
* ``dx`` is the input displacement of *one side* (each piezo side moves its
  block by ``dx``), ``dy`` the output's; the amplification ``dy / dx`` is the
  same for a quarter, a half and the whole mechanism;
* ``Fx`` is the force on one quarter along x; the whole mechanism has four
  quarters per bridge and two bridges in parallel (the book's 16 hinges: two
  per link, eight links), so the input stiffness seen by the piezo (both sides
  pushed apart by ``2 dx``) is ``k_in = n_parallel k_quarter / 2`` with
  ``n_parallel = 4`` links per side.

Model 1 (rigid links, revolute hinges, large displacement, (2.1)-(2.4))::

    dy = l sin(alpha) - sqrt(l^2 sin^2(alpha) - dx^2 - 2 l dx cos(alpha))

with the small-signal limit ``dy/dx -> cot(alpha)``.

Model 2 (each hinge a rotational spring ``Kr`` and the link a tensile spring
``Kt``; virtual work, small displacement).  Derived here, since the book's
closed forms are not legible: the quarter's force ``Fx`` has a component
``Fx cos(alpha)`` along the link, stretching it by ``dl = Fx cos(alpha)/Kt``,
and ``Fx sin(alpha)`` across it, turning it by ``theta = Fx l sin(alpha)/(2 Kr)``
against its two hinges.  The link's end then moves by ``l theta`` across the
link and ``dl`` along it, so::

    dx = Fx [l^2 sin^2(alpha) / (2 Kr) + cos^2(alpha) / Kt]
    dy = Fx [l^2 sin(alpha) cos(alpha) / (2 Kr) - sin(alpha) cos(alpha) / Kt]
    C2 = dy / dx,   k_quarter = Fx / dx

and ``Kt -> inf`` gives ``C2 -> cot(alpha)``, model 1's small-signal ratio.
(The book's (2.11) keeps only the rotation's part of ``dy``; with our
geometry the stretch term lowers the amplification by a few per cent.)
Leaf hinges: ``Kr = E w t^3 / (12 a)`` per hinge; the link's tensile
stiffness is its two hinges and its rigid beam in series.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..core.errors import ConfigError


@dataclass(frozen=True)
class PBDAMGeometry:
    """The amplifier's geometry (metres, radians) and material.

    Attributes
    ----------
    a, b, c, t : float
        Flexible-hinge length, rigid-beam length, rigid-beam thickness, hinge
        thickness [m] (book's optimum: 3.13, 6.46, 4.35, 0.29 mm).
    w : float
        Out-of-plane width [m] (not given by the book; ours 8 mm).
    alpha : float
        Link inclination to the input axis [rad] (not given; ours 6 degrees).
    E, rho, nu : float
        Young's modulus [Pa], density [kg/m^3], Poisson ratio (book's resin: 1.5 GPa, 905, 0.41).
    """

    a: float = 3.1252e-3
    b: float = 6.4608e-3
    c: float = 4.3552e-3
    t: float = 0.2905e-3
    w: float = 8e-3
    alpha: float = np.deg2rad(6.0)
    E: float = 1.5e9
    rho: float = 905.0
    nu: float = 0.41

    def __post_init__(self):
        for name in ("a", "b", "c", "t", "w", "E", "rho"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"geometry: {name} = {v!r} is out of range (valid: > 0)")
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
    def hinge_kr(self) -> float:
        """Rotational stiffness of one leaf hinge ``E w t^3 / (12 a)`` [N m/rad]."""
        return self.E * self.w * self.t ** 3 / (12 * self.a)

    @property
    def link_kt(self) -> float:
        """Tensile stiffness of one link: two hinges and the rigid beam in series [N/m]."""
        return 1.0 / (2 * self.a / (self.E * self.w * self.t) + self.b / (self.E * self.w * self.c))

    def to_dict(self) -> dict:
        return asdict(self)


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


def model2(g: PBDAMGeometry, *, kr: float | None = None, kt: float | None = None) -> tuple[float, float]:
    """``(C2, k_quarter [N/m])`` of model 2 (see the module docstring); ``kr``, ``kt`` override the hinges'."""
    l, s, c = g.l, np.sin(g.alpha), np.cos(g.alpha)
    kr = g.hinge_kr if kr is None else kr
    kt = g.link_kt if kt is None else kt
    dx = l * l * s * s / (2 * kr) + c * c / kt
    dy = l * l * s * c / (2 * kr) - s * c / kt
    return float(dy / dx), float(1.0 / dx)


def input_stiffness(k_quarter: float, *, links_per_side: int = 4) -> float:
    """Stiffness the piezo sees [N/m]: ``links_per_side`` quarters per side, both sides in series."""
    return links_per_side * k_quarter / 2
