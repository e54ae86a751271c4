"""Registered controllers by stable name, shared by the CLI, config files and reports."""

from __future__ import annotations

from numbers import Integral
from typing import Callable

from ..core.errors import ConfigError
from ..plant.catalogue import PlantConfig
from dataclasses import replace

from .base import Controller
from .feedforward import make_ff
from .fontsm import make_fontsm
from .fpid import make_fpid
from .gains import PID_DEFAULT, PISMC_DEFAULT, TDE_TUNING
from .pid import make_ff_pid, make_pid
from .pismc import make_ff_pismc, make_pismc
from .tde import DERIVATIVE_SOURCES, MAX_L, TDEOptions


def _fontsm(name: str, model_free: bool):
    def build(m: PlantConfig, conditions: str, derivatives: str, tde_delay: int, hysteresis_model: bool) -> Controller:
        t = TDE_TUNING[conditions]
        g = replace(t.fontsm, mb_scale=t.fontsm_model_free_mb_scale) if model_free else t.fontsm
        return make_fontsm(name, m, g, TDEOptions(derivatives, t.fontsm_lipschitz, 2, tde_delay,
                                                  t.measurement_delay, hysteresis_model))
    return build


def _fpid(name: str, model_free: bool):
    def build(m: PlantConfig, conditions: str, derivatives: str, tde_delay: int, hysteresis_model: bool) -> Controller:
        t = TDE_TUNING[conditions]
        g = replace(t.fpid, mb_scale=t.fpid_model_free_mb_scale) if model_free else t.fpid
        return make_fpid(name, m, g, TDEOptions(derivatives, t.fpid_lipschitz, 2, tde_delay,
                                                t.measurement_delay, hysteresis_model))
    return build


def _ch4(factory):
    return lambda m, conditions, derivatives, tde_delay, hysteresis_model: factory(m)

_REGISTRY: dict[str, tuple[str, Callable[[PlantConfig, str, str, int, bool], Controller]]] = {
    "ff": ("inverse Bouc-Wen feedforward with hysteresis observer (4.4-4.6)", _ch4(make_ff)),
    "pid": ("PID feedback (4.8)", _ch4(lambda m: make_pid(m, PID_DEFAULT))),
    "pismc": ("PI-type sliding-mode feedback (4.10-4.16)", _ch4(lambda m: make_pismc(m, PISMC_DEFAULT))),
    "ff-pid": ("feedforward + PID feedback (4.9)", _ch4(lambda m: make_ff_pid(m, PID_DEFAULT))),
    "ff-pismc": ("feedforward + PISMC feedback", _ch4(lambda m: make_ff_pismc(m, PISMC_DEFAULT))),
    "fontsm-tde": ("fractional-order NTSM + time-delay estimation (5.16)", _fontsm("fontsm-tde", False)),
    "wang": ("Wang's model-free fractional NTSM + TDE (5.39)", _fontsm("wang", True)),
    "mb-fntsm": ("model-based NTSM + TDE, integer order (5.41)", _fontsm("mb-fntsm", False)),
    "mf-fntsm": ("model-free NTSM + TDE, integer order (5.43)", _fontsm("mf-fntsm", True)),
    "fpid-tde": ("PID-type sliding surface, fast reaching law + TDE (6.5)", _fpid("fpid-tde", False)),
    "fpd-tde": ("PD-type sliding surface + TDE (FPID-TDE with KI = 0)", _fpid("fpd-tde", False)),
    "jin": ("Jin's model-free PID-type sliding mode + TDE", _fpid("jin", True)),
    "hsia": ("Hsia's model-free TDE with PID error dynamics (Jin's with beta = 0)", _fpid("hsia", True)),
}

TDE_CONTROLLERS = ("fontsm-tde", "wang", "mb-fntsm", "mf-fntsm", "fpid-tde", "fpd-tde", "jin", "hsia")
"""The chapter 5-6 controllers (time-delay estimation)."""


def available_controllers() -> dict[str, str]:
    """Registered names and one-line descriptions."""
    return {k: v[0] for k, v in _REGISTRY.items()}


def make_controller(name: str, model: PlantConfig, *, conditions: str = "sim",
                    derivatives: str = "red", tde_delay: int = 0,
                    hysteresis_model: bool = False) -> Controller:
    """Build a registered controller on a nominal model with its documented default gains.

    Parameters
    ----------
    name : str
        Registered name (:func:`available_controllers`).
    model : PlantConfig
        The controller's nominal model.
    conditions : str
        ``sim`` or ``hil``: selects the TDE controllers' tuning and the
        measurement delay they compensate (the chapter-4 gains do not change).
    derivatives : str
        State source of the TDE controllers: ``red`` (default), ``red-linear``,
        ``red-raw`` or ``exact`` (simulation only).
    tde_delay : int
        ``L`` of the TDE controllers in whole samples (0..7): 0 (default) the
        lumped term at this sample, 1 the book's (6.4) at one sampling period
        (:mod:`~cellpuncture.control.tde`).  The chapter-4 laws ignore it.
    hysteresis_model : bool
        The model-based TDE laws take the nominal model's hysteresis out of the
        lumped term and add an inverse-hysteresis feedforward of the reference's
        own step (ours; needs the ``red`` state;
        :class:`~cellpuncture.control.tde.TDEOptions`).  Off (default): the book's
        laws.  The model-free laws and chapter 4 ignore it.

    Raises
    ------
    ConfigError
        If the name, conditions, derivative source or TDE delay is not valid (the message lists the
        valid ones), or the hysteresis model is asked for without the ``red`` state.

    Examples
    --------
    >>> from cellpuncture.plant.catalogue import get_plant
    >>> ctrl = make_controller("fontsm-tde", get_plant("book-ch3"), conditions="hil")
    >>> ctrl.name, ctrl.signal_names[:4]
    ('fontsm-tde', ('s', 'lumped_hat', 'u_tde', 'u_smc'))
    >>> state = ctrl.initial_state(10e-6, 0.0, (10e-6, 0.0, 0.0))  # at 10 um, holding 0 V
    >>> u = ctrl.step(state, 10e-6, (12e-6, 0.0, 0.0), 1e-3)       # asked for 12 um [V]
    >>> 0.0 < u < 120.0
    True
    >>> make_controller("lqr", get_plant("book-ch3"))  # doctest: +NORMALIZE_WHITESPACE
    Traceback (most recent call last):
    ...
    cellpuncture.core.errors.ConfigError: controller 'lqr' is not registered (valid: ff, pid, pismc, ff-pid,
    ff-pismc, fontsm-tde, wang, mb-fntsm, mf-fntsm, fpid-tde, fpd-tde, jin, hsia)
    """
    if name not in _REGISTRY:
        raise ConfigError(f"controller {name!r} is not registered "
                          f"(valid: {', '.join(_REGISTRY)})")
    if conditions not in TDE_TUNING:
        raise ConfigError(f"conditions {conditions!r} are unknown (valid: {', '.join(TDE_TUNING)})")
    if derivatives not in DERIVATIVE_SOURCES:
        raise ConfigError(f"derivatives = {derivatives!r} is not valid "
                          f"(valid: {', '.join(DERIVATIVE_SOURCES)})")
    if isinstance(tde_delay, bool) or not isinstance(tde_delay, Integral) or not 0 <= tde_delay < MAX_L:
        raise ConfigError(f"tde_delay = {tde_delay!r} is out of range (valid: integer 0..{MAX_L - 1})")
    return _REGISTRY[name][1](model, conditions, derivatives, tde_delay, bool(hysteresis_model))
