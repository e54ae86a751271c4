"""FPID-TDE (6.2)-(6.5) and the three chapter-6 rivals: FPD-TDE, Jin's, Hsia's.

With ``e = xd - x`` (chapter 6's sign)::

    s     = e' + KP e + KI int(e)                                  (6.2)
    a_cmd = xd'' + KP e' + KI e + beta sig(s)^rho                  (u0 + fast reaching term)
    u     = (m a_cmd + b x' + k x - m dP_hat) / kd                 (6.5, model-based)
    u     = mb a_cmd + N_hat                                       (Jin's, model-free)

so that ``e'' + KP e' + KI e + beta sig(s)^rho = -(TDE error)`` (6.6).  FPD-TDE
is ``KI = 0``; Hsia's is Jin's with ``beta = 0``.  The integral stops while the
output is saturated and the error would drive it further.
See :mod:`~cellpuncture.control.tde` for the TDE and the state estimate.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..plant.catalogue import PlantConfig
from .base import Controller, clamp
from .gains import FPIDGains
from .tde import (P_OWN, S_OWN, TDE_SIGNALS, TDEOptions, init_model_free, record_output, sig_power,
                  tde_initial_state, tde_law, tde_params, tde_signals, tde_state)

# own parameters at p[P_OWN:]: beta, rho, KP, KI, model_free
# own state at s[S_OWN:]: int(e)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def fpid_kernel(p, s, y, tr, xd, vd, ad, dt, sig):
    """One step of the FPID family."""
    xh, vh, ah = tde_state(p, s, y, tr, dt)
    q = P_OWN
    beta = p[q]
    rho = p[q + 1]
    kp = p[q + 2]
    ki = p[q + 3]
    model_free = p[q + 4] == 1.0
    e = xd - xh
    de = vd - vh
    i_new = s[S_OWN] + e * dt
    sl = de + kp * e + ki * i_new
    a_cmd = ad + kp * de + ki * e + beta * sig_power(sl, rho)
    est, u_tde, u_smc = tde_law(p, s, a_cmd, xh, vh, ah, vd, dt, model_free)
    u = u_tde + u_smc
    if not ((u > p[8] and e > 0.0) or (u < p[7] and e < 0.0)):
        s[S_OWN] = i_new  # (held while saturated in the direction of the error)
    u = clamp(u, p[7], p[8])
    record_output(s, u)
    tde_signals(sig, sl, est, u_tde, u_smc, xh, vh, ah)
    return u


VARIANTS = {
    # name: (model_free, integral, reaching term)
    "fpid-tde": (False, True, True),
    "fpd-tde": (False, False, True),
    "jin": (True, True, True),
    "hsia": (True, True, False),
}


def make_fpid(name: str, model: PlantConfig, gains: FPIDGains,
              options: TDEOptions = TDEOptions()) -> Controller:
    """Build one of :data:`VARIANTS` on a nominal model (``ki`` is zeroed for FPD-TDE, ``beta`` for Hsia's)."""
    model_free, integral, reaching = VARIANTS[name]
    mb = gains.mb_scale * model.stage.mass_kg / (model.stage.stiffness_n_per_m * model.stage.d_m_per_v)
    own = [gains.beta if reaching else 0.0, gains.rho, gains.kp, gains.ki if integral else 0.0,
           1.0 if model_free else 0.0]
    params = np.concatenate([tde_params(model, options, mb), own])

    def init(p, x0, u0, ref0):
        s = tde_initial_state(p, np.zeros(1), x0, u0)
        if model_free:
            init_model_free(s, u0)
        return s

    units = ("m/s", "V" if model_free else "m/s^2", "V", "V", "m", "m/s", "m/s^2")
    return Controller(name, fpid_kernel, params, S_OWN + 1, TDE_SIGNALS, units, init)
