"""Named parameter sets from the book, the single place where its numbers live."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..core.errors import ConfigError
from .amplifier import AmplifierParams
from .piezo_stage import PiezoStageParams
from .sensors import DisplacementSensorParams


@dataclass(frozen=True)
class PlantConfig:
    """Everything the engine needs to simulate a rig: mechanism, amplifier, sensor.

    Attributes
    ----------
    name : str
        Catalogue name or file the configuration came from.
    stage : PiezoStageParams
        The mechanism (3.1)-(3.2).
    amplifier : AmplifierParams
        DAC and voltage amplifier.
    sensor : DisplacementSensorParams
        Laser displacement sensor.
    """

    name: str
    stage: PiezoStageParams
    amplifier: AmplifierParams = field(default_factory=AmplifierParams)
    sensor: DisplacementSensorParams = field(default_factory=DisplacementSensorParams)

    @property
    def stroke_m(self) -> float:
        """Static displacement at the amplifier's upper limit with no hysteresis, d v_max [m]."""
        return self.stage.d_m_per_v * self.amplifier.v_max

    def to_dict(self) -> dict:
        """Nested dictionary in SI, for records."""
        return {"name": self.name, "plant": self.stage.to_dict(),
                "amplifier": self.amplifier.to_dict(), "sensor": self.sensor.to_dict()}


BOOK_CH3 = PiezoStageParams(
    mass_kg=2.3e-2, damping_ns_per_m=1.6e3, stiffness_n_per_m=1.0e4,
    d_m_per_v=9.8e-7, xi1=0.4588, xi2=0.0587, xi3=0.0025)
"""The identified values of ch. 3 exactly as printed (M, C, ke, d, xi1-3).

With C = 1.6e3 N s/m the damping ratio is about 53: poles near -6.25 and
-7e4 rad/s.  See :data:`BOOK_CH3_LIGHTLY_DAMPED` for why this is not the default.
"""

BOOK_CH3_LIGHTLY_DAMPED = replace(BOOK_CH3, damping_ns_per_m=1.6)
"""The ch. 3 values with C = 1.6 N s/m (the printed mantissa), damping ratio about 0.05.

The printed C = 1.6e3 N s/m on a 23 g stage is a damping ratio of about 53,
while flexure stages like this one are lightly damped (the FEM modes of ch. 2
start at 42 Hz).  It also defeats the book's own time-delay estimation: a pole
at 7e4 rad/s settles inside one 0.1 ms step, so the sampled acceleration no
longer responds to the delayed input through the mass.  A prototype of the
ch. 6 simulation tracked to 5e-5 um with any C in 0.5-160 N s/m and failed
with the printed value (EQUATIONS.md, ch. 3).  This entry resonates near
105 Hz and is the default plant and model everywhere.
"""

_CATALOGUE: dict[str, PlantConfig] = {
    "book-ch3": PlantConfig("book-ch3", BOOK_CH3),
    "book-ch3-lightly-damped": PlantConfig("book-ch3-lightly-damped", BOOK_CH3_LIGHTLY_DAMPED),
}

DEFAULT_PLANT = "book-ch3-lightly-damped"
"""Name of the default plant and nominal model."""


def catalogue_names() -> list[str]:
    """Names of the built-in plant configurations."""
    return sorted(_CATALOGUE)


def get_plant(name: str) -> PlantConfig:
    """Return a catalogue entry by name.

    Raises
    ------
    ConfigError
        If the name is unknown (the message lists the valid names).
    """
    try:
        return _CATALOGUE[name]
    except KeyError:
        raise ConfigError(
            f"plant {name!r} is not in the catalogue (valid: {', '.join(catalogue_names())}, "
            "or a path to a .toml file)") from None
