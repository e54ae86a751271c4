"""The identification procedures behind ``cellpuncture identify``: linear, hysteresis, all.

``identify_all`` is the book's procedure made to report what the data
determine: the linear part from the swept sine (mass weighed), the hysteresis
by particle swarm on the large sine, then the whole model refined in the time
domain on both records (which removes the bias that the hysteresis's minor
loops put into the small-signal fit).  Values the data do not determine are
``None``, with a note saying why; a plant file is written only when every
value is determined.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core.config import plant_to_toml, resolve_plant
from ..core.errors import ConfigError
from ..plant.catalogue import DEFAULT_PLANT, PlantConfig, get_plant
from ..plant.piezo_stage import PiezoStageParams
from .data import IdentificationData
from .hysteresis import HysteresisFit, refine
from .linear import DETERMINED_REL_STD, LinearFit

KEYS = ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m", "d_m_per_v", "xi1", "xi2", "xi3")


@dataclass
class IdentificationResult:
    """What an identification found.

    Attributes
    ----------
    values : dict
        Each of :data:`KEYS` identified by the command: its value, or ``None`` if not determined.
    std : dict
        Standard uncertainties of the determined values.
    notes : list of str
        What the data do not determine, in words.
    rmse_m, max_error_m : float or None
        The identified model against the large-sine record.
    extra : dict
        Other figures (natural frequency, damping ratio, C/ke, small-signal gain,
        swarm convergence...).
    linear, hysteresis : optional
        The estimators, for plots.
    """

    values: dict
    std: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    rmse_m: float | None = None
    max_error_m: float | None = None
    extra: dict = field(default_factory=dict)
    linear: LinearFit | None = None
    hysteresis: HysteresisFit | None = None
    x_model: np.ndarray | None = None

    @property
    def not_determined(self) -> list[str]:
        """Names of the values the data do not determine."""
        return [k for k, v in self.values.items() if v is None]

    def summary(self) -> dict:
        """The ``--json`` object (SI keys as named; RMSE and maximum error in um)."""
        out = dict(self.values)
        if self.rmse_m is not None:
            out["rmse_um"] = self.rmse_m * 1e6
            out["max_error_um"] = self.max_error_m * 1e6
        out["std"] = self.std
        out["not_determined"] = self.not_determined
        out["notes"] = self.notes
        out.update(self.extra)
        return out

    def plant(self, base: PlantConfig | None = None, *, name: str = "identified") -> PlantConfig:
        """The identified plant (amplifier and sensor from ``base``).

        Raises
        ------
        ConfigError
            If a value of the plant is not determined.
        """
        missing = [k for k in KEYS if self.values.get(k) is None]
        if missing:
            raise ConfigError(f"not writing a plant file: {', '.join(missing)} not determined by the data "
                              f"({'; '.join(self.notes) or 'see the notes'})")
        base = base or get_plant(DEFAULT_PLANT)
        stage = PiezoStageParams(**{k: float(self.values[k]) for k in KEYS})
        return replace(base, name=name, stage=stage)

    def write_toml(self, path: str | Path, base: PlantConfig | None = None) -> Path:
        """Write the identified plant as a plant file ``track --model`` accepts (nothing on failure)."""
        text = plant_to_toml(self.plant(base))
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("# identified by cellpuncture identify\n" + text, encoding="utf-8")
        return p


def identify_linear(data: IdentificationData, *, mass_kg: float | None = None) -> IdentificationResult:
    """The linear part from a swept sine (``identify linear``)."""
    lin = LinearFit(mass_kg=mass_kg).fit(data)
    vals = {"mass_kg": lin.value("mass_kg"), "damping_ns_per_m": lin.value("damping_ns_per_m"),
            "stiffness_n_per_m": lin.value("stiffness_n_per_m")}
    std = {k: lin.std_[k] for k, v in vals.items() if v is not None}
    extra = {"natural_frequency_hz": lin.natural_frequency_hz_, "damping_ratio": lin.damping_ratio_,
             "small_signal_gain_m_per_v": lin.value("gain_m_per_v"),
             "time_constant_s": lin.value("time_constant_s"), "poles_hz": lin.poles_hz_,
             "delay_samples": lin.delay_samples_, "rms_relative_residual": lin.rms_relative_residual_}
    if vals["damping_ns_per_m"] is None or vals["stiffness_n_per_m"] is None:
        if lin.mass_kg is not None:  # the second pole is not resolved: neither are these
            extra["natural_frequency_hz"] = extra["damping_ratio"] = None
    return IdentificationResult(vals, std, list(lin.notes_), extra=extra, linear=lin)


def linear_from_plant(spec: str) -> tuple[float, float, float]:
    """``(M, C, ke)`` of a plant file or catalogue name (the ``--linear`` of ``identify hysteresis``)."""
    st = resolve_plant(spec).stage
    return st.mass_kg, st.damping_ns_per_m, st.stiffness_n_per_m


def identify_hysteresis(data: IdentificationData, mass_kg: float, damping_ns_per_m: float,
                        stiffness_n_per_m: float, *, seed: int = 0) -> IdentificationResult:
    """``d, xi1, xi2, xi3`` from a large sine, the linear part given (``identify hysteresis``)."""
    hy = HysteresisFit(mass_kg, damping_ns_per_m, stiffness_n_per_m, seed=seed).fit(data)
    start = {"mass_kg": mass_kg, "damping_ns_per_m": damping_ns_per_m, "stiffness_n_per_m": stiffness_n_per_m,
             "d_m_per_v": hy.d_m_per_v_, "xi1": hy.xi1_, "xi2": hy.xi2_, "xi3": hy.xi3_}
    j = refine([data], start, free=("d_m_per_v", "xi1", "xi2", "xi3"))
    return _finish({k: j.values[k] for k in ("d_m_per_v", "xi1", "xi2", "xi3")}, j.std, [], hy, data,
                   {**start, **j.values})


def _finish(vals, std, notes, hy, sine, full) -> IdentificationResult:
    from .simulate import model_response

    xm = model_response(sine.u, sine.dt, full["mass_kg"], full["damping_ns_per_m"], full["stiffness_n_per_m"],
                        full["d_m_per_v"], full["xi1"], full["xi2"], full["xi3"])
    xm = xm + float(np.mean(sine.x - xm))
    e = sine.x - xm
    for k in list(vals):
        if k in std and vals[k] is not None and k != "xi3":
            if std[k] > DETERMINED_REL_STD * abs(vals[k]):
                notes.append(f"{k} is not determined (relative uncertainty {std[k] / abs(vals[k]):.0%})")
                vals[k] = None
    extra = {"converged_generation": hy.converged_generation_, "generations": int(hy.history_.size - 1),
             "swarm_rmse_um": hy.rmse_m_ * 1e6}
    return IdentificationResult(vals, {k: v for k, v in std.items() if vals.get(k) is not None}, notes,
                                float(np.sqrt(np.mean(e ** 2))), float(np.max(np.abs(e))), extra,
                                hysteresis=hy, x_model=xm)


def identify_all(sweep: IdentificationData, sine: IdentificationData, *, mass_kg: float | None,
                 seed: int = 0) -> IdentificationResult:
    """The whole procedure (``identify all``): linear, swarm, joint refinement on both records.

    Without the weighed mass, M, C and ke cannot be told apart (they scale
    together, in the time domain as in the frequency domain): they are
    reported as not determined, with the natural frequency and damping ratio,
    and ``d`` and the hysteresis are still identified.
    """
    lin = LinearFit(mass_kg=mass_kg).fit(sweep)
    hy = HysteresisFit(lin.mass_kg_, lin.damping_ns_per_m_, lin.stiffness_n_per_m_, seed=seed).fit(sine)
    start = {"mass_kg": lin.mass_kg_, "damping_ns_per_m": lin.damping_ns_per_m_,
             "stiffness_n_per_m": lin.stiffness_n_per_m_, "d_m_per_v": hy.d_m_per_v_,
             "xi1": hy.xi1_, "xi2": hy.xi2_, "xi3": hy.xi3_}
    separable = lin.determined_["damping_ns_per_m"] and lin.determined_["stiffness_n_per_m"]
    notes = [n for n in lin.notes_ if not n.startswith("the gain is")]
    if mass_kg is None:
        free = ("damping_ns_per_m", "stiffness_n_per_m", "d_m_per_v", "xi1", "xi2", "xi3")
    elif separable:
        free = ("damping_ns_per_m", "stiffness_n_per_m", "d_m_per_v", "xi1", "xi2", "xi3")
    else:
        # the fast pole is not in the data: hold ke and fit C, which sets C/ke
        free = ("damping_ns_per_m", "d_m_per_v", "xi1", "xi2", "xi3")
        notes = [n for n in notes if "slow pole" not in n]
    j = refine([sweep, sine], start, free=free)
    vals = {k: j.values[k] for k in KEYS}
    std = dict(j.std)
    std["mass_kg"] = 0.0
    if mass_kg is None:
        for k in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m"):
            vals[k] = None
            std.pop(k, None)
    res = _finish(vals, std, notes, hy, sine, j.values)
    res.linear = lin
    jv = j.values
    res.extra.update({"natural_frequency_hz": float(np.sqrt(jv["stiffness_n_per_m"] / jv["mass_kg"]) / (2 * np.pi)),
                      "damping_ratio": float(jv["damping_ns_per_m"]
                                             / (2 * np.sqrt(jv["stiffness_n_per_m"] * jv["mass_kg"]))),
                      "sweep_rmse_um": j.rmse_m[0] * 1e6,
                      "linear_fit_damping_ns_per_m": lin.damping_ns_per_m_})
    if mass_kg is not None and not separable:
        tau = j.values["damping_ns_per_m"] / j.values["stiffness_n_per_m"]
        res.values["damping_ns_per_m"] = None
        res.values["stiffness_n_per_m"] = None
        res.std.pop("damping_ns_per_m", None)
        res.extra["time_constant_s"] = tau
        for k in ("natural_frequency_hz", "damping_ratio"):  # from the unresolved second pole
            res.extra[k] = None
        res.notes.append(f"the time-domain fit determines C/ke = {tau:.4g} s (the slow pole), "
                         "not C and ke separately")
    return res
