"""Hysteresis identification by particle swarm optimisation (ch. 3), and the joint refinement.

:class:`ParticleSwarm` is our own vectorised, seeded PSO (Clerc's constriction
coefficients, positions clipped to the bounds).  :class:`HysteresisFit` uses
it on ``(xi1, xi2, xi3)`` with the book's cost, the RMSE between the measured
and the modelled displacement on a large sine (book: 0-80 V, 1 Hz), the linear
part fixed from :class:`~cellpuncture.identification.linear.LinearFit`.  ``d``
and the sensor's zero offset enter the response linearly, so each particle's
best ``d`` and offset are solved exactly rather than searched.

:func:`refine` then fits the whole model in the time domain to the sweep and
the sine together (``C, ke, d, xi1..3``): the small-signal fit of the linear
part alone is biased by the hysteresis's minor loops (measured on the
simulated rig: ``C`` 8 % low), which the full model does not suffer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ..core.errors import ConfigError
from .data import IdentificationData
from .simulate import model_response, swarm_costs, unit_response

XI_BOUNDS = np.array([[0.0, 0.95], [0.0, 0.5], [-0.2, 0.5]])
"""Search bounds of (xi1, xi2, xi3) [1, 1/V, 1/V]; xi2 + xi3 > 0 is also required (bounded loops)."""


@dataclass
class ParticleSwarm:
    """Minimise a vectorised cost over a box.

    Parameters
    ----------
    bounds : ndarray, shape (n_dim, 2)
        Lower and upper bounds.
    n_particles : int
        Swarm size.
    max_generations : int
        Largest number of generations.
    tol : float
        Stop when the best cost improved by less than this fraction over ``patience`` generations.
    patience : int
        See ``tol``.
    seed : int
        Seed of every random draw.

    Attributes (after :meth:`minimize`)
    -----------------------------------
    best_ : ndarray
        Best position.
    best_cost_ : float
        Its cost.
    history_ : ndarray
        Best cost after each generation (generation 0: the initial swarm).
    """

    bounds: np.ndarray
    n_particles: int = 30
    max_generations: int = 40
    tol: float = 1e-4
    patience: int = 8
    seed: int = 0
    w: float = 0.7298
    c1: float = 1.49618
    c2: float = 1.49618

    def minimize(self, cost) -> "ParticleSwarm":
        """Run; ``cost(positions (n, dim)) -> costs (n,)``. Returns ``self``."""
        rng = np.random.default_rng(self.seed)
        lo, hi = self.bounds[:, 0], self.bounds[:, 1]
        dim = lo.size
        x = lo + rng.random((self.n_particles, dim)) * (hi - lo)
        v = (rng.random((self.n_particles, dim)) - 0.5) * (hi - lo) * 0.2
        fx = cost(x)
        pbest, pcost = x.copy(), fx.copy()
        g = int(np.argmin(pcost))
        hist = [pcost[g]]
        for _ in range(self.max_generations):
            r1, r2 = rng.random((2, self.n_particles, dim))
            v = self.w * v + self.c1 * r1 * (pbest - x) + self.c2 * r2 * (pbest[g] - x)
            x = np.clip(x + v, lo, hi)
            fx = cost(x)
            better = fx < pcost
            pbest[better], pcost[better] = x[better], fx[better]
            g = int(np.argmin(pcost))
            hist.append(pcost[g])
            if len(hist) > self.patience and hist[-1 - self.patience] - hist[-1] <= self.tol * hist[-1]:
                break
        self.best_, self.best_cost_, self.history_ = pbest[g].copy(), float(pcost[g]), np.array(hist)
        return self


@dataclass
class HysteresisFit:
    """Estimator of ``d, xi1, xi2, xi3`` from a large-sine record, the linear part given.

    Parameters
    ----------
    mass_kg, damping_ns_per_m, stiffness_n_per_m : float
        The linear part (from the swept sine).
    seed : int
        Seed of the swarm.
    n_particles, max_generations : int
        Swarm settings.

    Attributes (after :meth:`fit`)
    ------------------------------
    d_m_per_v_, xi1_, xi2_, xi3_ : float
        The fitted values.
    offset_m_ : float
        Sensor zero offset fitted with them [m].
    history_ : ndarray
        Best RMSE [m] per generation (Fig. 3.2).
    converged_generation_ : int
        First generation whose best cost is within 1 % of the final one.
    x_model_ : ndarray
        The model's displacement on the record [m] (Figs 3.3, 3.4).
    rmse_m_, max_error_m_ : float
        Of the model against the record.
    """

    mass_kg: float
    damping_ns_per_m: float
    stiffness_n_per_m: float
    seed: int = 0
    n_particles: int = 30
    max_generations: int = 40
    history_: np.ndarray = field(default=None, init=False, repr=False)

    def fit(self, data: IdentificationData) -> "HysteresisFit":
        """Run the swarm on the record; return ``self``."""
        for name in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m"):
            v = getattr(self, name)
            if not (v is not None and np.isfinite(v) and v > 0):
                raise ConfigError(f"[plant] {name} = {v!r} is out of range (valid: > 0); the hysteresis "
                                  "fit needs the linear part")
        u = np.ascontiguousarray(data.u, dtype=float)
        x = np.ascontiguousarray(data.x, dtype=float)
        dt = data.dt
        m, c, k = self.mass_kg, self.damping_ns_per_m, self.stiffness_n_per_m

        def cost(pos):
            n = pos.shape[0]
            out, dd, bb = np.empty(n), np.empty(n), np.empty(n)
            swarm_costs(u, x, dt, m, c, k, np.ascontiguousarray(pos), out, dd, bb)
            out[pos[:, 1] + pos[:, 2] <= 0] = np.inf  # unbounded loops
            out[dd <= 0] = np.inf
            return out

        pso = ParticleSwarm(XI_BOUNDS, self.n_particles, self.max_generations, seed=self.seed).minimize(cost)
        self.history_ = pso.history_
        final = pso.history_[-1]
        self.converged_generation_ = int(np.nonzero(pso.history_ <= 1.01 * final)[0][0])
        xi = pso.best_
        out, dd, bb = np.empty(1), np.empty(1), np.empty(1)
        swarm_costs(u, x, dt, m, c, k, xi[None, :].copy(), out, dd, bb)
        self.xi1_, self.xi2_, self.xi3_ = (float(v) for v in xi)
        self.d_m_per_v_, self.offset_m_ = float(dd[0]), float(bb[0])
        self._finish(data)
        return self

    def _finish(self, data):
        self.x_model_ = model_response(data.u, data.dt, self.mass_kg, self.damping_ns_per_m,
                                       self.stiffness_n_per_m, self.d_m_per_v_, self.xi1_, self.xi2_,
                                       self.xi3_, self.offset_m_)
        e = data.x - self.x_model_
        self.rmse_m_ = float(np.sqrt(np.mean(e ** 2)))
        self.max_error_m_ = float(np.max(np.abs(e)))


@dataclass
class JointFit:
    """Result of :func:`refine`: the whole model fitted to both records.

    Attributes
    ----------
    values : dict
        ``mass_kg, damping_ns_per_m, stiffness_n_per_m, d_m_per_v, xi1, xi2, xi3``.
    std : dict
        Standard uncertainties of the refined ones (from the Jacobian).
    rmse_m : list of float
        RMSE on each record after refinement [m].
    """

    values: dict
    std: dict
    rmse_m: list


def refine(records: list[IdentificationData], start: dict, *,
           free: tuple[str, ...] = ("damping_ns_per_m", "stiffness_n_per_m", "d_m_per_v", "xi1", "xi2",
                                    "xi3")) -> JointFit:
    """Least squares on the records at once over the ``free`` parameters (the rest held at ``start``).

    Each record gets its own sensor offset (its mean residual is removed).
    Residuals are scaled by each record's RMS motion so that all weigh alike.
    Positive parameters are fitted in logarithms (starting at 1e-3 at least,
    so that a swarm result on a bound does not pin them), ``xi3`` linearly.
    """
    names = list(free)
    recs = [(np.ascontiguousarray(r.u, float), np.ascontiguousarray(r.x, float), r.dt) for r in records]
    scales = [max(float(np.std(r[1])), 1e-12) for r in recs]
    base = dict(start)
    # positive parameters in logarithms; xi3 (either sign) linearly, on the scale of xi2
    lin_scale = {n: max(abs(base.get("xi2", 0.05)), 1e-3) for n in names if n == "xi3"}

    def unpack(q):
        vals = dict(base)
        for i, n in enumerate(names):
            vals[n] = q[i] * lin_scale[n] if n in lin_scale else np.exp(q[i])
        return vals

    def resid(q):
        vals = unpack(q)
        out = []
        for (u, x, dt), sc in zip(recs, scales):
            z = np.empty(u.size)
            unit_response(u, dt, vals["mass_kg"], vals["damping_ns_per_m"], vals["stiffness_n_per_m"],
                          vals["xi1"], vals["xi2"], vals["xi3"], z)
            r = x - vals["d_m_per_v"] * z
            r = r - r.mean()
            out.append(r / sc)
        return np.concatenate(out)

    floor = {"xi1": 1e-3, "xi2": 1e-3}
    q0 = np.array([base[n] / lin_scale[n] if n in lin_scale else np.log(max(abs(base[n]), floor.get(n, 1e-300)))
                   for n in names])
    sol = least_squares(resid, q0, method="trf", x_scale=1.0, diff_step=1e-4, max_nfev=200)
    vals = unpack(sol.x)
    n, p = sol.fun.size, sol.x.size
    s2 = 2 * sol.cost / max(n - p, 1)
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * s2
    rel = np.sqrt(np.clip(np.diag(cov), 0, None))
    std = {nm: float(rel[i] * (lin_scale[nm] if nm in lin_scale else abs(vals[nm])))
           for i, nm in enumerate(names)}
    r = resid(sol.x)
    rmse, i = [], 0
    for (u, _, _), sc in zip(recs, scales):
        rmse.append(float(np.sqrt(np.mean(r[i:i + u.size] ** 2)) * sc))
        i += u.size
    return JointFit({k: float(v) for k, v in vals.items()}, std, rmse)
