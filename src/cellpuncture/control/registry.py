"""Registered controllers by stable name, shared by the CLI, config files and reports."""

from __future__ import annotations

from typing import Callable

from ..core.errors import ConfigError
from ..plant.catalogue import PlantConfig
from .base import Controller
from .feedforward import make_ff
from .gains import PID_DEFAULT, PISMC_DEFAULT
from .pid import make_ff_pid, make_pid
from .pismc import make_ff_pismc, make_pismc

_REGISTRY: dict[str, tuple[str, Callable[[PlantConfig], Controller]]] = {
    "ff": ("inverse Bouc-Wen feedforward with hysteresis observer (4.4-4.6)", make_ff),
    "pid": ("PID feedback (4.8)", lambda m: make_pid(m, PID_DEFAULT)),
    "pismc": ("PI-type sliding-mode feedback (4.10-4.16)", lambda m: make_pismc(m, PISMC_DEFAULT)),
    "ff-pid": ("feedforward + PID feedback (4.9)", lambda m: make_ff_pid(m, PID_DEFAULT)),
    "ff-pismc": ("feedforward + PISMC feedback", lambda m: make_ff_pismc(m, PISMC_DEFAULT)),
}


def available_controllers() -> dict[str, str]:
    """Registered names and one-line descriptions."""
    return {k: v[0] for k, v in _REGISTRY.items()}


def make_controller(name: str, model: PlantConfig) -> Controller:
    """Build a registered controller on a nominal model with its documented default gains.

    Raises
    ------
    ConfigError
        If the name is not registered (the message lists the valid names).
    """
    try:
        return _REGISTRY[name][1](model)
    except KeyError:
        raise ConfigError(f"controller {name!r} is not registered "
                          f"(valid: {', '.join(_REGISTRY)})") from None
