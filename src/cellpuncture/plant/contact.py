"""The zebrafish embryo under the needle: chorion contact, rupture, and friction after it.

Contact is a spring-damper (8.5) once the tip passes the chorion surface ``xe``::

    fe = k (y - xe) + c y'          (y > xe, not ruptured; never pulling)

When ``fe`` reaches the rupture force the chorion tears: the membrane's force
falls to zero over ``drop_time_s`` (a sudden drop, as the book's sensor
recorded), and inside only the yolk's viscous friction ``c_in y'`` remains
(pushing only).  The needle is then past the chorion: the target depth is
measured from the surface.

The friction inside is the Stokes drag on the needle's immersed end
(:func:`needle_drag_ns_per_m`): a slender cylinder of the book's 5 um end
diameter, 60 um inside (the chorion's deformation at rupture plus the target
depth), moving along its axis through yolk of 1 Pa s (early-embryo cytoplasm
measured at about 1000x water's viscosity: Wessel et al., Biophys. J. 2015):
1.1e-4 N s/m, 1.6 uN at the lurch's 14 mm/s.  The book's sensor saw the
force fall from 92 mN "to 0" after the tear and ring about zero, which a drag
of this size reproduces.  (Until this version the default was an unsourced
2 N s/m, 28 mN at the lurch's speed: a yolk some 2e4 times more viscous.)

Per-stage defaults (``STAGES``) are ours, made self-consistent with the book:

* rupture near 92 mN for the book's embryos, which we take as gastrula;
* the blastula chorion needs about 1.3x the force of the pre-hatching one
  (Kim et al., via FIELD.md): 97.5 mN against 75 mN, pharyngula between;
* stiffness 2.5 N/mm at 92 mN, inside the 1.5-3 N/mm that the stroke budget
  of EQUATIONS.md allows: 37 um of chorion deformation at rupture, plus
  9 um of mechanism compliance and 9 um of sensor flexure, leaves room in
  the 111 um stroke for a 10 um approach gap and a 20 um target depth;
* the stiffer chorions of the later stages are thinner and tear at less
  force and deformation (stiffness scales with the rupture force here);
* embryo-to-embryo variation: lognormal, 8 % in rupture force and 10 % in
  stiffness (independent), seeded.
* contact damping 0.3 N s/m: the printed coefficient of (8.5) taken in SI.
  EQUATIONS.md reconstructs (8.5) with x in mm, which would make it 300 N s/m
  (and the stiffness 0.4 N/mm, below what the stroke allows).  Measured on 30
  mixed embryos, seed 7: at 300 N s/m hybrid mode loses every puncture
  (``not_on_target``); at 30 N s/m hybrid deforms the chorion 3 % less than
  position mode in ``sim`` (32.6 against 33.7 um), and position mode detects
  false ruptures in ``hil``; at 0.3 the two deform alike.  The chorion's damping
  is not identified by anything we have.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numba as nb
import numpy as np

from ..core.errors import ConfigError

YOLK_VISCOSITY_PA_S = 1.0
"""Dynamic viscosity of the yolk [Pa s] (early-embryo cytoplasm, about 1000x water's)."""

NEEDLE_END_RADIUS_M = 2.5e-6
"""Radius of the needle's end [m] (the book's 5 um end diameter, ch. 8)."""

NEEDLE_IMMERSED_M = 60e-6
"""Needle length inside the embryo after the tear [m] (37 um of deformation plus the 20 um target)."""


def needle_drag_ns_per_m(viscosity_pa_s: float = YOLK_VISCOSITY_PA_S, length_m: float = NEEDLE_IMMERSED_M,
                         radius_m: float = NEEDLE_END_RADIUS_M) -> float:
    """Stokes drag coefficient of a slender cylinder moving along its axis [N s/m].

    Slender-body theory (Cox, J. Fluid Mech. 1970; Batchelor 1970)::

        F / U = 2 pi mu L / (ln(2 L / a) - 1/2)

    Parameters
    ----------
    viscosity_pa_s : float
        Dynamic viscosity mu of the fluid [Pa s].
    length_m : float
        Immersed length L [m]; slender: ``L >> a``.
    radius_m : float
        Cylinder radius a [m].

    Raises
    ------
    ConfigError
        For a non-positive input or a cylinder not slender (``L < 10 a``).
    """
    for name, v in (("viscosity_pa_s", viscosity_pa_s), ("length_m", length_m), ("radius_m", radius_m)):
        if not (v > 0.0 and np.isfinite(v)):
            raise ConfigError(f"{name} = {v!r} is out of range (valid: > 0)")
    if length_m < 10.0 * radius_m:
        raise ConfigError(f"length_m = {length_m!r} is out of range (valid: >= 10 radius_m = {10 * radius_m!r}, "
                          "slender)")
    return 2.0 * np.pi * viscosity_pa_s * length_m / (np.log(2.0 * length_m / radius_m) - 0.5)


@dataclass(frozen=True)
class EmbryoParams:
    """One embryo's mechanics.

    Attributes
    ----------
    stage : str
        Developmental stage.
    stiffness_n_per_m : float
        Chorion contact stiffness [N/m].
    damping_ns_per_m : float
        Chorion contact damping [N s/m].
    rupture_force_n : float
        Force at which the chorion tears [N].
    drop_time_s : float
        Time for the membrane force to fall to zero after the tear [s].
    friction_ns_per_m : float
        Viscous friction inside, after the tear [N s/m] (default: the needle's Stokes drag in
        yolk, :func:`needle_drag_ns_per_m`).
    surface_m : float
        Chorion surface position along the needle axis, from the needle's start [m].
    """

    stage: str
    stiffness_n_per_m: float
    damping_ns_per_m: float
    rupture_force_n: float
    drop_time_s: float = 0.5e-3
    friction_ns_per_m: float = float(needle_drag_ns_per_m())
    surface_m: float = 10e-6

    @property
    def deformation_at_rupture_m(self) -> float:
        """Static chorion deformation when it tears [m]."""
        return self.rupture_force_n / self.stiffness_n_per_m

    def kernel_args(self) -> tuple[float, ...]:
        """``(k, c, f_rupture, drop_time, c_inside, xe)`` for :func:`contact_force`."""
        return (self.stiffness_n_per_m, self.damping_ns_per_m, self.rupture_force_n, self.drop_time_s,
                self.friction_ns_per_m, self.surface_m)

    def to_dict(self) -> dict:
        """Plain dictionary (SI)."""
        return asdict(self)


STAGES = {
    #             rupture [N]  stiffness [N/m]  damping [N s/m]
    "blastula": (0.0975, 2650.0, 0.3),
    "gastrula": (0.0920, 2500.0, 0.3),
    "pharyngula": (0.0830, 2250.0, 0.3),
    "prehatching": (0.0750, 2040.0, 0.3),
}
"""Mean chorion mechanics per developmental stage (see the module docstring for the choices)."""

RUPTURE_CV = 0.08
STIFFNESS_CV = 0.10


def embryo(stage: str, **overrides) -> EmbryoParams:
    """The mean embryo of a stage (keyword overrides for any field).

    Raises
    ------
    ConfigError
        For an unknown stage.
    """
    if stage not in STAGES:
        raise ConfigError(f"stage {stage!r} is unknown (valid: {', '.join(STAGES)}, mixed)")
    f, k, c = STAGES[stage]
    return replace(EmbryoParams(stage, k, c, f), **overrides)


def draw_embryos(stage: str, n: int, rng: np.random.Generator) -> list[EmbryoParams]:
    """``n`` embryos of a stage (``mixed``: stages drawn uniformly), varied embryo to embryo."""
    out = []
    names = list(STAGES)
    for _ in range(n):
        st = names[int(rng.integers(len(names)))] if stage == "mixed" else stage
        base = embryo(st)
        f = base.rupture_force_n * float(np.exp(RUPTURE_CV * rng.standard_normal()))
        k = base.stiffness_n_per_m * float(np.exp(STIFFNESS_CV * rng.standard_normal()))
        out.append(EmbryoParams(st, k, base.damping_ns_per_m, f, base.drop_time_s, base.friction_ns_per_m,
                                base.surface_m))
    return out


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def contact_force(y: float, yv: float, torn_at: float, t: float, k: float, c: float, f_rupture: float,
                  drop_time: float, c_inside: float, xe: float) -> tuple[float, float]:
    """Force of the embryo on the tip [N] (pushing back, >= 0) and the tear time (``-1`` before it).

    ``torn_at`` is the time of the tear so far (``-1.0``: intact).
    """
    if y <= xe:
        return 0.0, torn_at
    f_membrane = k * (y - xe) + c * yv
    if f_membrane < 0.0:
        f_membrane = 0.0
    if torn_at < 0.0:
        if f_membrane >= f_rupture:
            torn_at = t
        else:
            return f_membrane, torn_at
    # after the tear: the membrane force falls linearly to zero, then friction only
    frac = 1.0 - (t - torn_at) / drop_time
    if frac < 0.0:
        frac = 0.0
    f = frac * f_membrane
    fr = c_inside * yv
    if fr > 0.0:
        f += fr
    return f, torn_at
