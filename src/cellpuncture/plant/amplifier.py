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

    def __post_init__(self) -> None:
        """Refuse a field out of the plant file's ``[amplifier]`` range, and ``v_min >= v_max``."""
        from ..core.config import SCHEMA, check_key
        from ..core.errors import ConfigError

        for name, key in SCHEMA["amplifier"].items():
            check_key(key, name, getattr(self, name))
        if not self.v_min < self.v_max:
            raise ConfigError(f"v_min = {self.v_min!r} V must be below v_max = {self.v_max!r} V")

    def kernel_args(self, dt: float) -> tuple[float, float, float, float]:
        """``(v_min, v_max, du_max, lsb)`` for :func:`amplifier_output` at step ``dt`` [s].

        ``du_max`` is the slew limit over one step (huge when disabled) and
        ``lsb`` the DAC step at the output (0 when quantisation is off).
        """
        lsb = 0.0
        if self.dac_bits > 0:
            lsb = 2.0 * self.dac_range_v / (2 ** self.dac_bits) * self.gain
        du_max = self.slew_v_per_s * dt if np.isfinite(self.slew_v_per_s) else 1e300
        return float(self.v_min), float(self.v_max), float(du_max), float(lsb)

    def to_dict(self) -> dict:
        """Plain dictionary of the fields."""
        return asdict(self)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _slew_and_limit(u: float, u_last: float, v_min: float, v_max: float, du_max: float) -> float:
    """The slew limit from ``u_last``, then the output limits (a NaN passes both unchanged)."""
    if u - u_last > du_max:
        u = u_last + du_max
    elif u_last - u > du_max:
        u = u_last - du_max
    if u < v_min:
        u = v_min
    elif u > v_max:
        u = v_max
    return u


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def amplifier_output(u_cmd: float, u_last: float, v_min: float, v_max: float, du_max: float,
                     lsb: float) -> float:
    """Voltage the amplifier delivers for a command, given its previous output.

    Quantisation to the DAC step (referred to the amplifier output), then the
    slew limit, then the output limits.  A NaN command gives the lower limit.

    Parameters
    ----------
    u_cmd : float
        Commanded voltage [V].
    u_last : float
        Output over the previous step [V].
    v_min, v_max : float
        Output limits [V].
    du_max : float
        Largest change in one step [V] (slew rate times step).
    lsb : float
        DAC step at the output [V]; 0 for none.
    """
    u = u_cmd
    if lsb > 0.0:
        u = np.round(u / lsb) * lsb
    u = _slew_and_limit(u, u_last, v_min, v_max, du_max)
    if u != u:
        # NaN (it passed every comparison): the lower limit, slew-limited. Tested last, as a
        # branch, so that it is not a select on the loop's critical path.
        u = _slew_and_limit(v_min, u_last, v_min, v_max, du_max)
    return u
