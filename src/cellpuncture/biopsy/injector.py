"""The micro-injector (§9.4.4): aspiration and ejection volumes, and what an aspiration does.

Volumes: P1 and P2 are the book's 20 and 45 degree turns of the screw
injector; we take 0.30 and 0.70 pL (ours: the book gives the turns, not the
volumes).  Whether an aspiration extracts the organelle, and whether the cell
survives it, is a phenomenological model (ours), logistic in the tip
diameter, the volume and the tip's miss distance from the organelle:

    P(extract) = sigmoid(e0 + e_tip (tip - tip_ref) + e_vol (V - V1) - (miss / miss_scale)^2)
    P(survive) = sigmoid(s0 - s_tip (tip - tip_ref) - s_vol (V - V1))

with larger tips and volumes extracting more often and harming more cells, as
the book reports (Figs 9.20-9.21).  ``e0`` and ``s0`` per organelle and cell
type are set so that at the book's tips (2 um for mitochondria, 6.5 um for
nuclei) and P1 the model gives Table 9.1's extraction rates and a survival
rate near 80 %: the model is fitted to the book's table, so its extraction
rates at those settings agree with the table by construction, not as
independent evidence; what the simulation adds is how the rates move with
tip, volume and alignment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import ConfigError

P1_M3 = 0.30e-15
P2_M3 = 0.70e-15
VOLUMES = {"p1": P1_M3, "p2": P2_M3}
TIP_REF_UM = {"mitochondria": 2.0, "nucleus": 6.5}
BOOK_RATES = {("nb4", "mitochondria"): 0.624, ("nb4", "nucleus"): 0.68, ("hdf", "mitochondria"): 0.58,
              ("hdf", "nucleus"): 0.72}


def _logit(p):
    return float(np.log(p / (1 - p)))


def check_tip_um(tip_um: float) -> None:
    """Raise :class:`ConfigError` for a pipette tip outside the model's 0.2-20 um."""
    if not (0.2 <= tip_um <= 20):
        raise ConfigError(f"--tip-um = {tip_um!r} is out of range (valid: 0.2 <= value <= 20 um)")


@dataclass(frozen=True)
class InjectorModel:
    """Coefficients of the aspiration model (see the module docstring)."""

    e_tip: float = 0.35      # per um of tip diameter
    e_vol: float = 1.2       # per (P2 - P1)
    miss_scale_um: float = 1.0
    s_tip: float = 0.30      # per um
    s_vol: float = 0.8       # per (P2 - P1)
    survival_ref: float = 0.80

    def probabilities(self, cell: str, organelle: str, tip_um: float, volume_m3: float,
                      miss_um: float) -> tuple[float, float]:
        """``(P(extract), P(survive))`` of one aspiration."""
        key = (cell, organelle)
        if key not in BOOK_RATES:
            raise ConfigError(f"cell/organelle {cell}/{organelle} unknown (valid: nb4, hdf x mitochondria, nucleus)")
        check_tip_um(tip_um)
        dtip = tip_um - TIP_REF_UM[organelle]
        dv = (volume_m3 - P1_M3) / (P2_M3 - P1_M3)
        # e0 so that a perfectly aligned aspiration at the reference tip and P1 gives the book's rate
        e0 = _logit(BOOK_RATES[key])
        pe = 1 / (1 + np.exp(-(e0 + self.e_tip * dtip + self.e_vol * dv - (miss_um / self.miss_scale_um) ** 2)))
        ps = 1 / (1 + np.exp(-(_logit(self.survival_ref) - self.s_tip * dtip - self.s_vol * dv)))
        return float(pe), float(ps)


class Injector:
    """The injector device: aspirate and eject volumes (simulated; a rig's would be a backend)."""

    def __init__(self):
        self.held_m3 = 0.0
        self.log: list[tuple[str, float]] = []

    def aspirate(self, volume_m3: float) -> None:
        if not (0 < volume_m3 <= 10e-15):
            raise ConfigError(f"volume = {volume_m3!r} m^3 is out of range (valid: 0 < value <= 1e-14)")
        self.held_m3 += volume_m3
        self.log.append(("aspirate", volume_m3))

    def eject(self, volume_m3: float) -> None:
        v = min(volume_m3, self.held_m3)
        self.held_m3 -= v
        self.log.append(("eject", v))
