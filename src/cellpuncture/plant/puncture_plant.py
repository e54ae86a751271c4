"""The puncture's plant over one control period: the stage, and the needle on the force sensor's
flexure pushed back by the embryo, advanced together with the voltage held.

The one kernel both the simulator's puncture loop (:mod:`~cellpuncture.sim.puncture`) and the
rigs that emulate a puncture (the in-process :class:`~cellpuncture.hardware.backends.sim.PunctureSimRig`
and the real-time emulator of :mod:`~cellpuncture.hardware.backends.hil`) advance, so that all three
are the same physics.  Stage and needle advance in ``nsub`` sub-steps (at most 10 us each) so that
the stiff flexure and contact are resolved at any control step; the hysteresis jumps once per
period (the exact-ZOH stage of :func:`~cellpuncture.plant.piezo_stage.plant_step`).

Arguments (SI): ``pk`` is :func:`~cellpuncture.plant.piezo_stage.step_args` at the sub-step plus
``(mass, damping)`` of the stage; ``ek`` the embryo's
:meth:`~cellpuncture.plant.contact.EmbryoParams.kernel_args`; ``ks, cs, mn`` the flexure's
stiffness [N/m], damping [N s/m] and the needle's mass [kg].
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .contact import contact_force
from .piezo_stage import plant_step


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def flexure_force(x: float, v: float, yt: float, ytv: float, ks: float, cs: float) -> float:
    """Force of the flexure on the needle [N] (what the strain gauges measure), stage at ``x, v``, tip
    at ``yt, ytv``."""
    return ks * (x - yt) + cs * (v - ytv)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def puncture_plant_period(x, v, h, up, u, yt, ytv, torn, t, hsub, nsub, pk, ek, ks, cs, mn):
    """Advance stage and needle over one period from time ``t`` [s] with the amplifier output ``u`` [V] held.

    ``up`` is the amplifier output of the previous period (the stage's hysteresis input), ``torn``
    the time of the chorion's tear (``-1``: intact).  Returns ``(x, v, h, yt, ytv, torn,
    tear_y, tear_v)``: the new state, and where and how fast the tip was when the chorion tore
    within this period (NaN when it did not).
    """
    p00, p01, p10, p11, g0, g1, ke, d, xi1, xi2, xi3, mass, damping = pk
    kc, cc, frup, tdrop, cin, xe = ek
    tear_y = np.nan
    tear_v = np.nan
    ulast = up
    for j in range(nsub):
        f_flex = ks * (x - yt) + cs * (v - ytv)
        x, v, h = plant_step(x, v, h, ulast, u, -f_flex, p00, p01, p10, p11, g0, g1, ke, d, xi1, xi2, xi3)
        ulast = u
        was_torn = torn >= 0.0
        fe, torn = contact_force(yt, ytv, torn, t + (j + 1) * hsub, kc, cc, frup, tdrop, cin, xe)
        if torn >= 0.0 and not was_torn:
            tear_y, tear_v = yt, ytv  # the tip where, and how fast, the chorion tore
        ytv += (f_flex - fe) / mn * hsub
        yt += ytv * hsub
    return x, v, h, yt, ytv, torn, tear_y, tear_v
