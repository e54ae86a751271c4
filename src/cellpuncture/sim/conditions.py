"""Named simulation conditions: the book's simulations (``sim``) and its semi-physical rig (``hil``).

A preset is a documented configuration, not a code path: a step and the
sensor and amplifier fields it sets on the true plant, plus the measurement
delay the controllers are told about.  Every ``track`` and ``reproduce``
command takes ``--conditions``.

========  ========  =============================  ===========  ======  =====
preset    step      sensor                         DAC          range   delay
========  ========  =============================  ===========  ======  =====
sim       0.1 ms    ideal (no resolution, noise)   ideal        0-120V  0
hil       1 ms      0.02 um resolution, 0.01 um    16 bit,      0-120V  1
                    noise (1 sigma)                +/-5 V x 12          sample
========  ========  =============================  ===========  ======  =====

``hil`` is the book's xPC Target rig of §5.5 and §6.4: NI PCI-6229 (16-bit,
+/-5 V) into a gain-12 amplifier, a Keyence LK-H020 laser sensor (0.02 um
resolution), a 1 ms loop, and one sample between the stage's motion and the
controller seeing it (conversion plus transport).  The sensor noise is ours
(the book gives none): half the resolution, one sigma.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from ..core.errors import ConfigError
from ..plant.catalogue import PlantConfig


@dataclass(frozen=True)
class Conditions:
    """A named preset of step, sensor and amplifier.

    Attributes
    ----------
    name : str
        ``sim`` or ``hil``.
    dt_s : float
        Control and simulation step [s].
    resolution_m, noise_m : float
        Sensor quantisation step and noise standard deviation [m].
    delay_samples : int
        Whole samples between the stage and the measurement the controller gets.
    dac_bits : int
        DAC resolution (0: ideal).
    description : str
        One line for reports.
    """

    name: str
    dt_s: float
    resolution_m: float
    noise_m: float
    delay_samples: int
    dac_bits: int
    description: str

    def apply(self, plant: PlantConfig) -> PlantConfig:
        """The true plant under these conditions (its sensor and DAC replaced)."""
        sensor = replace(plant.sensor, resolution_m=self.resolution_m, noise_m=self.noise_m,
                         delay_samples=self.delay_samples)
        amp = replace(plant.amplifier, dac_bits=self.dac_bits)
        return replace(plant, sensor=sensor, amplifier=amp)

    def to_dict(self) -> dict:
        """Plain dictionary (SI)."""
        return asdict(self)


PRESETS = {
    "sim": Conditions("sim", 1e-4, 0.0, 0.0, 0, 0,
                      "simulation: 0.1 ms step, ideal sensor and DAC, no I/O delay"),
    "hil": Conditions("hil", 1e-3, 0.02e-6, 0.01e-6, 1, 16,
                      "semi-physical rig: 1 ms step, 0.02 um sensor with noise, 16-bit DAC, "
                      "one sample of I/O delay"),
}


def get_conditions(name: str) -> Conditions:
    """A preset by name.

    Raises
    ------
    ConfigError
        For an unknown name (the message lists the valid ones).
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"conditions {name!r} are unknown (valid: {', '.join(PRESETS)})") from None
