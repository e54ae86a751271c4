"""The DAC card and voltage amplifier between the controller and the piezo."""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numba as nb
import numpy as np


@dataclass(frozen=True)
class AmplifierParams:
    """Voltage amplifier and DAC.

    Attributes
    ----------
    v_min, v_max : float
        Output limits [V] (book: 0-120 V).
    slew_v_per_s : float
        Maximum output rate [V/s]; ``inf`` disables the slew limit.
    dac_bits : int
        DAC resolution in bits; 0 disables quantisation (book's card: 16).
    dac_range_v : float
        DAC full scale is +/- this [V] (book's NI PCI-6229: 5 V).
    gain : float
        Amplifier gain [V/V] (book: 12, implied by 0-120 V out of a 10 V span).
        The DAC step referred to the amplifier output is
        ``2 dac_range_v / 2**dac_bits * gain`` (1.83 mV for the book's rig).
    """

    v_min: float = 0.0
    v_max: float = 120.0
    slew_v_per_s: float = float("inf")
    dac_bits: int = 0
    dac_range_v: float = 5.0
    gain: float = 12.0

    def as_array(self) -> np.ndarray:
        """``[v_min, v_max, slew, lsb]`` for the compiled kernel; ``lsb`` = 0 disables quantisation."""
        lsb = 0.0
        if self.dac_bits > 0:
            lsb = 2.0 * self.dac_range_v / (2 ** self.dac_bits) * self.gain
        slew = self.slew_v_per_s if np.isfinite(self.slew_v_per_s) else 1e300
        return np.array([self.v_min, self.v_max, slew, lsb], dtype=np.float64)

    def to_dict(self) -> dict:
        """Plain dictionary of the fields."""
        return asdict(self)


@nb.njit(cache=True, nogil=True)
def amplifier_output(u_cmd: float, u_last: float, a: np.ndarray, dt: float) -> float:
    """Voltage the amplifier delivers for a command, given its previous output.

    Quantisation to the DAC step (referred to the amplifier output), then the
    slew limit, then the output limits.  A NaN command gives the lower limit.

    Parameters
    ----------
    u_cmd : float
        Commanded voltage [V].
    u_last : float
        Output over the previous step [V].
    a : ndarray, shape (4,)
        From :meth:`AmplifierParams.as_array`.
    dt : float
        Step [s].
    """
    if not np.isfinite(u_cmd):
        u_cmd = a[0]
    lsb = a[3]
    u = u_cmd
    if lsb > 0.0:
        u = np.round(u / lsb) * lsb
    du_max = a[2] * dt
    if u - u_last > du_max:
        u = u_last + du_max
    elif u_last - u > du_max:
        u = u_last - du_max
    if u < a[0]:
        u = a[0]
    elif u > a[1]:
        u = a[1]
    return u
