"""Run results as objects: time base, signals by name with units, configuration and metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import metrics


@dataclass
class Run:
    """One closed-loop run.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample instants [s].
    signals : dict of str to ndarray
        Logged signals, each shape (n,): at least ``xd`` (reference), ``x``
        (true output), ``y`` (measured output), ``u`` (applied voltage), ``h``
        (hysteresis), plus the controller's own.
    units : dict of str to str
        Unit of each signal.
    config : dict
        The full configuration that produced the run (JSON-serialisable).
    wall_s : float
        Wall time of the compiled loop [s].
    completed : bool
        False if the run stopped early (the plant state became non-finite).
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]
    units: dict[str, str]
    config: dict = field(default_factory=dict)
    wall_s: float = 0.0
    completed: bool = True

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def steps(self) -> int:
        """Number of steps simulated."""
        return int(self.t.size)

    @property
    def error(self) -> np.ndarray:
        """Tracking error xd - x [m]."""
        return self.signals["xd"] - self.signals["x"]

    def summary(self) -> dict[str, float]:
        """RMSE [m], maximum error [m], nonlinearity [fraction] and max |u| [V]."""
        xd, x = self.signals["xd"], self.signals["x"]
        return {"rmse_m": metrics.rmse(xd, x), "max_error_m": metrics.max_error(xd, x),
                "nonlinearity": metrics.nonlinearity(xd, x),
                "u_max_v": float(np.max(np.abs(self.signals["u"])))}
