"""System identification from a rig's (or the simulator's) records: linear part and hysteresis."""

from .data import IdentificationData, load_data  # noqa: F401
from .frequency_response import FrequencyResponse, frequency_response  # noqa: F401
from .linear import LinearFit  # noqa: F401
