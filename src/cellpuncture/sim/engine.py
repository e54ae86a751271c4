"""The one fixed-step, sample-and-hold closed loop, compiled.

Per step ``k`` (instant ``t_k = k dt``)::

    y_k   = sensor(x_k) delayed by whole samples
    u_cmd = controller(y_k, xd_k, vd_k, ad_k)
    u_k   = amplifier(u_cmd)                     (DAC, slew, limits)
    plant held over [t_k, t_k+1) with u_k + disturbance voltage and force

The whole loop runs inside one ``numba`` function (specialised per controller
kernel); Python only prepares arrays and, when recording, hands over chunks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numba as nb
import numpy as np

from .. import __version__
from ..control.base import Controller
from ..core.errors import ConfigError
from ..core.results import Run
from ..plant.amplifier import amplifier_output
from ..plant.catalogue import PlantConfig
from ..plant.piezo_stage import plant_step, rest_state, step_args
from ..plant.sensors import sensor_reading
from .references import Reference, check_within_stroke


def _loop_source(kernel, inline: bool, quantize_sensor: bool, quantize_dac: bool, delayed: bool):
    """The closed loop compiled for one controller kernel and one set of plant options.

    The sensor's quantisation, the DAC's and the transport delay are chosen
    when the loop is compiled: a runtime ``if`` on them becomes a select that
    keeps a division and a rounding on the loop's critical path even when they
    are off (measured in ``benchmarks/engine.py``).  With ``inline`` the kernel
    is compiled into the loop rather than called (see :class:`Controller`).
    """
    if inline:
        kernel = nb.njit(nogil=True, error_model="numpy", inline="always")(kernel.py_func)
    # Not cached on disk: numba's cache cannot key a closure over a compiled
    # function, so the loop is compiled once per kernel and options per process
    # (0.5-1.5 s), and :meth:`Simulation.advance` keeps that compile out of the wall time.
    @nb.njit(nogil=True, error_model="numpy")
    def closed_loop(cp, cs, xs, pk, ak, sk, dbuf, dpos, xd, vd, ad, du, fd, noise, dt,
                    lx, lv, ly, lu, lh, lsig):
        """Run ``xd.size`` steps of the closed loop in place; return the number completed.

        Parameters
        ----------
        cp, cs : ndarray
            Controller parameters and state (state mutated).
        xs : ndarray, shape (6,)
            ``[x, x', h, u_piezo_last, u_amplifier_last, f_d_last]`` (mutated at the end).
        pk : tuple
            Plant constants, :func:`~cellpuncture.plant.piezo_stage.step_args`, then ``M, C``.
        ak : tuple
            Amplifier constants, :meth:`~cellpuncture.plant.amplifier.AmplifierParams.kernel_args`.
        sk : tuple
            Sensor constants, :meth:`~cellpuncture.plant.sensors.DisplacementSensorParams.kernel_args`.
        dbuf : ndarray
            Ring buffer of sensor readings, length ``delay + 1`` (mutated).
        dpos : ndarray of int64, shape (1,)
            Write position in ``dbuf`` (mutated).
        xd, vd, ad : ndarray, shape (n,)
            Reference samples [m, m/s, m/s^2].
        du, fd : ndarray, shape (n,)
            Disturbance voltage [V] and force [N].
        noise : ndarray, shape (n,)
            Standard-normal draws for the sensor.
        dt : float
            Step [s].
        lx, lv, ly, lu, lh : ndarray, shape (n,)
            Logs of true x and x', measured y, applied u, hysteresis h.
        lsig : ndarray, shape (n, nsig)
            Log of the controller's internal signals.
        """
        p00, p01, p10, p11, g0, g1, ke, d, xi1, xi2, xi3, mass, damping = pk
        v_min, v_max, du_max, lsb = ak
        res, sd, rng_ = sk
        if not quantize_sensor:
            res = 0.0
        if not quantize_dac:
            lsb = 0.0
        x, v, h, up, ua, fp = xs[0], xs[1], xs[2], xs[3], xs[4], xs[5]
        n = xd.size
        nb_ = dbuf.size
        p = dpos[0]
        sig = np.zeros(lsig.shape[1])
        tr = np.empty(3)
        inv_m = 1.0 / mass
        done = n
        for k in range(n):
            if not np.isfinite(x):
                done = k
                break
            if delayed:
                dbuf[p] = sensor_reading(x, noise[k], res, sd, rng_)
                p += 1
                if p == nb_:
                    p = 0
                y = dbuf[p]  # oldest entry = reading of `delay` samples ago
            else:
                y = sensor_reading(x, noise[k], res, sd, rng_)
            tr[0] = x
            tr[1] = v
            tr[2] = (ke * (d * up - h) + fp - damping * v - ke * x) * inv_m  # under the held input
            u = amplifier_output(kernel(cp, cs, y, tr, xd[k], vd[k], ad[k], dt, sig), ua, v_min, v_max,
                                 du_max, lsb)
            ua = u
            lx[k] = x
            lv[k] = v
            ly[k] = y
            lu[k] = u
            lh[k] = h
            for j in range(sig.size):
                lsig[k, j] = sig[j]
            u_p = u + du[k]
            x, v, h = plant_step(x, v, h, up, u_p, fd[k], p00, p01, p10, p11, g0, g1, ke, d, xi1, xi2,
                                 xi3)
            up = u_p
            fp = fd[k]
        dpos[0] = p
        xs[0], xs[1], xs[2], xs[3], xs[4], xs[5] = x, v, h, up, ua, fp
        return done

    return closed_loop


_LOOPS: dict = {}


def closed_loop_for(kernel, *, inline: bool = False, quantize_sensor: bool, quantize_dac: bool,
                    delayed: bool):
    """The compiled closed loop for a controller kernel and the plant's options (built once per process).

    Parameters
    ----------
    kernel : numba dispatcher
        Controller step ``kernel(p, s, y, tr, xd, vd, ad, dt, sig) -> u``.
    inline : bool
        Compile the kernel into the loop instead of calling it.
    quantize_sensor, quantize_dac : bool
        Whether the sensor's resolution and the DAC's step apply.
    delayed : bool
        Whether the sensor reading is delayed by whole samples (a ring buffer).
    """
    key = (kernel, bool(inline), bool(quantize_sensor), bool(quantize_dac), bool(delayed))
    loop = _LOOPS.get(key)
    if loop is None:
        loop = _LOOPS[key] = _loop_source(*key)
    return loop


@dataclass
class Simulation:
    """A prepared closed loop: plant, controller, reference and disturbance on a time grid.

    Build with :func:`prepare`; advance with :meth:`advance` (in chunks, for
    recording) or run to the end with :meth:`run`.
    """

    controller: Controller
    plant: PlantConfig
    reference: Reference
    dt: float
    t: np.ndarray
    xd: np.ndarray
    vd: np.ndarray
    ad: np.ndarray
    du: np.ndarray
    fd: np.ndarray
    noise: np.ndarray
    config: dict
    _state: dict
    _logs: dict
    k: int = 0
    completed: bool = True
    wall_s: float = 0.0

    @property
    def n(self) -> int:
        """Total number of steps."""
        return int(self.t.size)

    @property
    def signal_names(self) -> tuple[str, ...]:
        """Names of all logged signals, in record order."""
        return ("xd", "x", "v", "y", "u", "h") + self.controller.signal_names

    @property
    def signal_units(self) -> tuple[str, ...]:
        """Units of :attr:`signal_names`."""
        return ("m", "m", "m/s", "m", "V", "m") + self.controller.signal_units

    def advance(self, steps: int) -> dict[str, np.ndarray]:
        """Run up to ``steps`` more steps; return the new samples of every signal."""
        a, b = self.k, min(self.k + steps, self.n)
        if a == 0:
            self._compile()
        t0 = time.perf_counter()
        done = self._loop(a, b)
        self.wall_s += time.perf_counter() - t0
        self.k = a + done
        if done < b - a:
            self.completed = False
        return self._chunk(a, a + done)

    def _loop(self, a: int, b: int) -> int:
        """Run steps ``a`` to ``b`` of the compiled loop; return how many completed."""
        st, lg = self._state, self._logs
        return st["loop"](self.controller.params, st["cs"], st["xs"],
                          st["pk"], st["ak"], st["sk"], st["dbuf"], st["dpos"],
                          self.xd[a:b], self.vd[a:b], self.ad[a:b], self.du[a:b], self.fd[a:b],
                          self.noise[a:b], self.dt,
                          lg["x"][a:b], lg["v"][a:b], lg["y"][a:b], lg["u"][a:b], lg["h"][a:b],
                          lg["sig"][a:b])

    def _compile(self) -> None:
        """Compile the loop for this controller kernel (a zero-step call), outside the timing."""
        self._loop(self.k, self.k)

    def _chunk(self, a: int, b: int) -> dict[str, np.ndarray]:
        lg = self._logs
        out = {"t": self.t[a:b], "xd": self.xd[a:b], "x": lg["x"][a:b], "v": lg["v"][a:b],
               "y": lg["y"][a:b],
               "u": lg["u"][a:b], "h": lg["h"][a:b]}
        for j, name in enumerate(self.controller.signal_names):
            out[name] = lg["sig"][a:b, j]
        return out

    @property
    def finished(self) -> bool:
        """Whether every step has run (or the run stopped early)."""
        return self.k >= self.n or not self.completed

    def result(self) -> Run:
        """The :class:`~cellpuncture.core.results.Run` of the steps run so far."""
        ch = self._chunk(0, self.k)
        t = ch.pop("t")
        return Run(t=t, signals=ch, units=dict(zip(self.signal_names, self.signal_units)),
                   config=self.config, wall_s=self.wall_s, completed=self.completed)

    def run(self, *, chunk_steps: int | None = None, on_chunk: Callable | None = None) -> Run:
        """Run to the end; ``on_chunk(samples)`` is called after each chunk (e.g. a recorder)."""
        step = chunk_steps or self.n
        while not self.finished:
            ch = self.advance(step)
            if on_chunk is not None:
                on_chunk(ch)
        return self.result()


def prepare(controller: Controller, reference: Reference, plant: PlantConfig, *, dt: float = 1e-4,
            duration_s: float | None = None, disturbance=None, seed: int = 0,
            model: PlantConfig | None = None) -> Simulation:
    """Set up a closed loop.

    The stage starts at rest at the reference's first point, reached by a slow
    ramp from 0 V (see :func:`~cellpuncture.plant.piezo_stage.rest_state`), and
    the controller starts bumplessly from the voltage that holds it there.

    Parameters
    ----------
    controller : Controller
        A registered controller, built on its nominal model.
    reference : Reference
        The trajectory; it must stay within the stroke ``[0, d v_max]``.
    plant : PlantConfig
        The true plant.
    dt : float
        Step [s], in (0, 0.1].
    duration_s : float, optional
        Length [s]; defaults to the reference's own.
    disturbance : optional
        An object with ``voltage(t)`` [V] and ``force(t)`` [N], or None.
    seed : int
        Seed of the sensor noise.
    model : PlantConfig, optional
        The controller's nominal model (recorded in the configuration only).

    Raises
    ------
    ConfigError
        For a non-positive step or duration, or a reference beyond the stroke.
    """
    if not (0 < dt <= 0.1):
        raise ConfigError(f"dt = {dt!r} s is out of range (valid: 0 < dt <= 0.1 s)")
    duration = reference.duration_s if duration_s is None else duration_s
    if not (0 < duration <= 1e5):
        raise ConfigError(f"duration = {duration!r} s is out of range (valid: 0 < duration <= 1e5 s)")
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    xd, vd, ad = (np.ascontiguousarray(a, dtype=np.float64) for a in reference.sample(t))
    check_within_stroke(reference, t, xd, plant.stroke_m)
    du = np.zeros(n) if disturbance is None else np.ascontiguousarray(disturbance.voltage(t), float)
    fd = np.zeros(n) if disturbance is None else np.ascontiguousarray(disturbance.force(t), float)
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(n) if plant.sensor.noise_m > 0 else np.zeros(n)

    u0, h0 = rest_state(plant.stage, float(xd[0]))
    x0 = float(xd[0])
    delay = plant.sensor.delay_samples
    sk = plant.sensor.kernel_args()
    y0 = float(sensor_reading(x0, 0.0, *sk))
    cs = controller.initial_state(y0, u0, (float(xd[0]), float(vd[0]), float(ad[0])))
    state = {
        "cs": cs, "xs": np.array([x0, 0.0, h0, u0, u0, 0.0]),
        "pk": step_args(plant.stage, dt) + (plant.stage.mass_kg, plant.stage.damping_ns_per_m),
        "ak": plant.amplifier.kernel_args(dt), "sk": sk,
        "dbuf": np.full(delay + 1, y0), "dpos": np.zeros(1, dtype=np.int64),
        "loop": closed_loop_for(controller.kernel, inline=controller.inline,
                                quantize_sensor=plant.sensor.resolution_m > 0,
                                quantize_dac=plant.amplifier.kernel_args(dt)[3] > 0, delayed=delay > 0),
    }
    nsig = max(len(controller.signal_names), 1)
    logs = {"x": np.full(n, np.nan), "v": np.full(n, np.nan), "y": np.full(n, np.nan),
            "u": np.full(n, np.nan),
            "h": np.full(n, np.nan), "sig": np.full((n, nsig), np.nan)}
    config = {
        "package": "cellpuncture", "version": __version__, "seed": seed, "dt_s": dt,
        "duration_s": duration, "steps": n, "controller": controller.name,
        "controller_params": controller.params.tolist(),
        "plant": plant.to_dict(), "model": (model.to_dict() if model is not None else None),
        "reference": reference.to_dict(),
        "disturbance": (disturbance.to_dict() if disturbance is not None else None),
        "initial": {"x0_m": x0, "u0_v": u0, "h0_m": h0},
    }
    return Simulation(controller, plant, reference, dt, t, xd, vd, ad, du, fd, noise, config,
                      state, logs)


def simulate(controller: Controller, reference: Reference, plant: PlantConfig, **options) -> Run:
    """Prepare and run a closed loop to the end (keyword options as :func:`prepare`).

    Examples
    --------
    FF+PISMC on the book's 1 Hz sine at 0.1 ms (Table 4.1's setting):

    >>> from cellpuncture.control import make_controller
    >>> from cellpuncture.plant.catalogue import get_plant
    >>> from cellpuncture.sim.references import Sine
    >>> plant = get_plant("book-ch3-lightly-damped")
    >>> run = simulate(make_controller("ff-pismc", plant), Sine(), plant, dt=1e-4, seed=0)
    >>> s = run.summary()
    >>> bool(s["rmse_m"] < 0.05e-6), bool(0.0 <= run["u"].min() and run["u"].max() <= 120.0)
    (True, True)
    """
    return prepare(controller, reference, plant, **options).run()
