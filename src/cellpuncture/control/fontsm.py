"""FONTSM-TDE (5.12)-(5.16) and the three chapter-5 rivals: Wang's, MB-FNTSM, MF-FNTSM.

With ``e = x - xd`` (the book's sign in chapter 5) and ``g = sig(e)^alpha``::

    s     = e' + p D^(lam-1) g                                      (5.12)
    a_cmd = xd'' - p D^lam g - k1 s - k2 sig(s)^beta                (so that s' = -k1 s - k2 sig(s)^beta)
    u     = (m a_cmd + b x' + k x) / kd - (m/kd) dP_hat             (5.16, model-based)
    u     = mb a_cmd + N_hat                                        (5.39, model-free, Wang's)

The orders: the manifold carries ``D^(lam-1)`` (for ``lam = 0.9`` a
fractional *integral* of order 0.1) and the law ``D^lam``.  This is how the
book's (5.12) and (5.14) read in the extracted text (``pD^(lam-1)`` in the
manifold, ``pD^lam`` in the law), and the integer-order rivals are its
``lam = 1`` limit.  ``EQUATIONS.md`` restores them as ``D^lam`` and
``D^(lam+1)``; measured on the default plant (exact derivatives, 0.1 ms), that
reading saturates the amplifier for every ``p >= 1`` and reaches only 0.03 um
RMSE at ``p = 0.01``, worse than its own integer-order special case, so it is
not used.  ``D^lam g`` is computed as ``D^(lam-1)`` of
``g' = alpha |e|^(alpha-1) e'`` (the composition rule, exact because
``g(0) = 0`` at a bumpless start) rather than by differencing ``g``, whose
steps near ``e = 0`` the difference would amplify.  Both are Grünwald–Letnikov
operators over a short memory.  MB-FNTSM and MF-FNTSM drop the fractional
operator: ``s = e' + p g`` and the law's term is ``p g'`` (``|e|`` floored at
``e_floor`` to keep ``g'`` finite at ``e = 0``).

Signs: the book prints ``k1 = -2e4, k2 = -0.05``; with its law written as
``... + m (k1 s + k2 sig(s)^beta)`` those give the reaching law above with
positive ``k1, k2`` here.  See :mod:`~cellpuncture.control.tde` for the TDE.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..estimation.fractional import gl_push, gl_sum, gl_weights
from ..plant.catalogue import PlantConfig
from .base import Controller, clamp
from .gains import FONTSMGains
from .tde import (P_OWN, S_OWN, TDE_SIGNALS, TDEOptions, init_model_free, record_output, sig_power,
                  tde_initial_state, tde_law, tde_params, tde_signals, tde_state)

# own parameters at p[P_OWN:]: alpha, beta, lam, p, k1, k2, e_floor, model_free, N, w_lam[N]
# own state at s[S_OWN:]: ring position, ring of g (N), ring of g' (N)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def fontsm_kernel(p, s, y, tr, xd, vd, ad, dt, sig):
    """One step of the FONTSM family (model-based or model-free, fractional or not)."""
    xh, vh, ah = tde_state(p, s, y, tr, dt)
    q = P_OWN
    alpha = p[q]
    beta = p[q + 1]
    lam = p[q + 2]
    pg = p[q + 3]
    k1 = p[q + 4]
    k2 = p[q + 5]
    e_floor = p[q + 6]
    model_free = p[q + 7] == 1.0
    nmem = int(p[q + 8])
    e = xh - xd
    de = vh - vd
    g = sig_power(e, alpha)
    ae = abs(e)
    if ae < e_floor:
        ae = e_floor
    g_dot = alpha * ae ** (alpha - 1.0) * de
    if nmem > 0:
        pos = gl_push(s, S_OWN + 1, nmem, s[S_OWN], g)
        gl_push(s, S_OWN + 1 + nmem, nmem, s[S_OWN], g_dot)
        s[S_OWN] = pos
        scale = dt ** (1.0 - lam)
        d_lam = gl_sum(s, S_OWN + 1, nmem, pos, p, q + 9) * scale
        d_lam1 = gl_sum(s, S_OWN + 1 + nmem, nmem, pos, p, q + 9) * scale
    else:
        d_lam = g
        d_lam1 = g_dot
    sl = de + pg * d_lam
    a_cmd = ad - pg * d_lam1 - k1 * sl - k2 * sig_power(sl, beta)
    est, u_tde, u_smc = tde_law(p, s, a_cmd, xh, vh, ah, vd, dt, model_free)
    u = clamp(u_tde + u_smc, p[7], p[8])
    record_output(s, u)
    tde_signals(sig, sl, est, u_tde, u_smc, xh, vh, ah)
    return u


VARIANTS = {
    # name: (model_free, fractional)
    "fontsm-tde": (False, True),
    "wang": (True, True),
    "mb-fntsm": (False, False),
    "mf-fntsm": (True, False),
}


def make_fontsm(name: str, model: PlantConfig, gains: FONTSMGains,
                options: TDEOptions = TDEOptions()) -> Controller:
    """Build one of :data:`VARIANTS` on a nominal model.

    Parameters
    ----------
    name : str
        ``fontsm-tde``, ``wang``, ``mb-fntsm`` or ``mf-fntsm``.
    model : PlantConfig
        Nominal model (m, b, k, d and the amplifier limits).
    gains : FONTSMGains
        Gains (the fractional order and memory are ignored by the integer-order variants).
    options : TDEOptions
        State source and TDE settings.
    """
    model_free, fractional = VARIANTS[name]
    mb = gains.mb_scale * model.stage.mass_kg / (model.stage.stiffness_n_per_m * model.stage.d_m_per_v)
    nmem = gains.memory if fractional else 0
    own = [gains.alpha, gains.beta, gains.lam if fractional else 0.0, gains.p, gains.k1, gains.k2,
           gains.e_floor_m, 1.0 if model_free else 0.0, float(nmem)]
    w = gl_weights(gains.lam - 1.0, nmem) if fractional else np.zeros(0)
    params = np.concatenate([tde_params(model, options, mb), own, w])

    def init(p, x0, u0, ref0):
        s = tde_initial_state(p, np.concatenate([[float(nmem - 1)], np.zeros(2 * nmem)]), x0, u0)
        if model_free:
            init_model_free(s, u0)
        return s

    units = ("m/s", "V" if model_free else "m/s^2", "V", "V", "m", "m/s", "m/s^2")
    return Controller(name, fontsm_kernel, params, S_OWN + 1 + 2 * nmem, TDE_SIGNALS, units, init)
