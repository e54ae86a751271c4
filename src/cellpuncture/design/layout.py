"""Where every part of the PBDAM sits: one layout shared by the frame and the finite-element models.

The plane is x (input, the piezo's axis) and y (output, the needle's axis),
origin at the mechanism's centre.  A piezo stack of height ``piezo_height``
spans the gap between the two input blocks' inner faces at ``x = +/- x_in``.
The needle platform sits above the piezo, the bolted-down platform below it,
each ``platform_width`` wide.  Each quarter has a parallel pair of links from
a block's inner face to a platform's side face, rising toward the platform at
``alpha``; the pair's centrelines are ``(c + link_gap) / cos(alpha)`` apart
vertically.  Hinge ends are cut parallel to the faces they meet (vertical),
and a link's vertical section is its thickness over ``cos(alpha)``, so its
perpendicular thickness is exactly ``t`` (hinges) or ``c`` (rigid beam).
The lower link of a pair clears the piezo by ``clearance`` at its lowest point.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .pbdam import PBDAMGeometry


@dataclass(frozen=True)
class Link:
    """One link: its platform end, its block end (centreline points on the faces) and quadrant signs."""

    platform_end: tuple[float, float]
    block_end: tuple[float, float]
    sx: int
    sy: int


@dataclass(frozen=True)
class Layout:
    """Positions [m] and masses [kg] of the PBDAM's parts (upper-right quarter; the rest by symmetry).

    Attributes
    ----------
    x_in : float
        Input blocks' inner faces at ``+/- x_in``.
    y_block : tuple of float
        Link centrelines on the block face (lower, upper link of the upper pair).
    y_platform : tuple of float
        Link centrelines on the platform face.
    platform_y0, platform_y1 : float
        Needle platform's bottom and top (the bolted platform is the mirror image).
    block_half_height : float
        Blocks span ``-block_half_height .. block_half_height``.
    """

    geometry: PBDAMGeometry
    x_in: float
    y_block: tuple[float, float]
    y_platform: tuple[float, float]
    platform_y0: float
    platform_y1: float
    block_half_height: float

    @property
    def block_mass(self) -> float:
        g = self.geometry
        return g.rho * g.w * g.block_width * 2 * self.block_half_height

    @property
    def platform_mass(self) -> float:
        g = self.geometry
        return g.rho * g.w * g.platform_width * (self.platform_y1 - self.platform_y0)

    @property
    def half_thickness(self) -> tuple[float, float]:
        """Vertical half-sections of a hinge and of a rigid beam [m]."""
        g = self.geometry
        ca = np.cos(g.alpha)
        return g.t / (2 * ca), g.c / (2 * ca)

    def links(self) -> list[Link]:
        """The eight links, upper-right first."""
        g = self.geometry
        out = []
        for sy in (1, -1):
            for sx in (1, -1):
                for yp, yb in zip(self.y_platform, self.y_block):
                    out.append(Link((sx * g.platform_width / 2, sy * yp), (sx * self.x_in, sy * yb), sx, sy))
        return out

    @property
    def extent(self) -> tuple[float, float]:
        """Overall width and height [m]."""
        g = self.geometry
        return 2 * (self.x_in + g.block_width), 2 * max(self.platform_y1, self.block_half_height)


@lru_cache(maxsize=256)
def layout(g: PBDAMGeometry) -> Layout:
    """Lay the mechanism out (see the module docstring).

    The geometry's own checks (``link_gap > 0``, ``t < c``) are what keep
    the parts apart: the piezo clearance is built in.
    """
    s, ca = np.sin(g.alpha), np.cos(g.alpha)
    ht, hc = g.t / (2 * ca), g.c / (2 * ca)
    x_in = g.platform_width / 2 + g.l * ca
    floor = g.piezo_height / 2 + g.clearance
    # lowest points of the lower link: its hinge edge at the block, its rigid beam's corner a from the block
    yb1 = floor + max(ht, hc - g.a * s)
    pitch = (g.c + g.link_gap) / ca
    y_block = (yb1, yb1 + pitch)
    y_platform = (yb1 + g.l * s, yb1 + pitch + g.l * s)
    platform_y0 = floor
    platform_y1 = y_platform[1] + ht + g.margin
    block_half = y_block[1] + ht + g.margin
    return Layout(g, float(x_in), tuple(map(float, y_block)), tuple(map(float, y_platform)),
                  float(platform_y0), float(platform_y1), float(block_half))
