"""One puncture, and a campaign of many embryos in a row.

:func:`puncture_one` builds the loop of :mod:`~cellpuncture.sim.puncture` for
one embryo (plant under the conditions, FONTSM-TDE and the chosen force law
on the nominal model, the supervisor with its settings, the force sensor
calibrated with weights) and measures it.  :func:`run_campaign` punctures a
row, moving the XYZ stage one pitch between embryos, across the cores.

Each puncture is measured by :mod:`~cellpuncture.puncture.measure` (outcome, forces,
deformation, overshoot, switching steps, the survival criterion); the cycle adds the stage's
move to the next embryo.  :mod:`~cellpuncture.puncture.compare` runs one seeded row in several
modes and pairs the embryos.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..control import make_controller
from ..control.base import Controller
from ..control.force import force_gains_for_bandwidth, make_force_controller
from ..control.way_out import lq_way_out_params
from ..core.config import plant_to_toml, resolve_plant
from ..core.errors import ConfigError, check_seed
from ..core.stats import rate_ci
from ..core.parallel import thread_count
from ..estimation.needle import needle_observer_params
from ..plant.catalogue import DEFAULT_PLANT, PlantConfig
from ..plant.contact import EmbryoModel, EmbryoParams, check_pitch, resolve_embryos
from ..plant.piezo_stage import rest_state, step_args
from ..plant.sensor_file import force_sensor_to_toml, resolve_force_sensor
from ..plant.sensors import ForceSensorParams, calibrate, force_counts
from ..sim.conditions import get_conditions
from ..sim.puncture import PunctureRun, run_loop
from .measure import SURVIVAL_CRITERIA, SurvivalCriterion, measure
from .options import OPTIONS, check_options, options_summary
from .stages import decode_events
from .stage_move import move_duration, stage_move_time
from .supervisor import N_STATE, S_TSTAGE, S_UF, S_ULAST, PunctureSettings, puncture_task

MAX_TASK_S = 2.0
"""The shortest a simulated puncture's task may run [s] (:func:`task_length_s`; its noise is drawn
for that many steps, so that the seeded figures do not depend on a setting that does not bind)."""


def task_length_s(settings: PunctureSettings) -> float:
    """The longest a puncture with these settings can run before it ends or its last trip's retract is
    home, and at least :data:`MAX_TASK_S` [s]: the approach to the no-contact trip, the no-rupture
    timeout, the positioning to its trip, the retract (or the way out) and the 0.3 s check of home,
    with 0.1 s to spare.  The default settings' is 1.5 s, so :data:`MAX_TASK_S`; a slow approach or a
    long timeout lengthens it (10 um/s and a 10 s timeout: 16.2 s).

    Examples
    --------
    >>> task_length_s(PunctureSettings())
    2.0
    >>> round(task_length_s(PunctureSettings(approach_speed_m_per_s=20e-6, max_puncture_s=3.0)), 3)
    6.495
    """
    st = settings
    approach = st.approach_ramp_s + (st.max_contact_travel_m - st.x_start_m) / st.approach_speed_m_per_s
    after = st.position_time_s + 0.2 + max(st.exit_time_s, st.retract_time_s) + st.settle_time_s + 0.3
    return max(MAX_TASK_S, approach + st.max_puncture_s + after + 0.1)


@dataclass
class PunctureResult:
    """One embryo's puncture."""

    embryo: EmbryoParams
    outcome: str
    metrics: dict
    events: list
    run: PunctureRun = field(repr=False)
    plant: PlantConfig = field(repr=False)
    """The piezo stage it ran on (nominal, before the conditions), as resolved: a replay of this
    puncture (:class:`~cellpuncture.puncture.oracle.Replay`) builds its loop on it, not on a file."""
    sensor: ForceSensorParams = field(default=ForceSensorParams(), repr=False)
    """The force sensor it ran with (a replay's too)."""

    def row(self) -> dict:
        """The per-embryo CSV row (um, mN, ms, s)."""
        m = self.metrics
        return {"stage": self.embryo.stage, "outcome": self.outcome, "survived": m["survived"],
                "lost_to": "+".join(m["lost_to"]),
                "rupture_force_mN": self.embryo.rupture_force_n * 1e3, "peak_force_mN": m["peak_force_n"] * 1e3,
                "rupture_time_s": m["rupture_time_s"], "detection_delay_ms": _scaled(m["detection_delay_s"], 1e3),
                "deformation_um": _scaled(m["deformation_m"], 1e6),
                "speed_at_rupture_um_per_s": _scaled(m["speed_at_rupture_m_per_s"], 1e6),
                "overshoot_um": _scaled(m["overshoot_m"], 1e6),
                "tip_overshoot_um": _scaled(m["tip_overshoot_m"], 1e6),
                "max_switch_force_step_mN": m["max_switch_force_step_n"] * 1e3,
                "max_voltage_step_v": m["max_voltage_step_v"],
                "switch_share_step_v": max(m["switch_in_blend_step_v"], m["switch_out_blend_step_v"]),
                "way_out_step_v": m["way_out_voltage_step_v"], "way_in_step_v": m["way_in_voltage_step_v"],
                "after_tear_step_v": m["after_tear_voltage_step_v"],
                "puncture_time_s": m["puncture_time_s"], "cycle_s": m["cycle_s"]}


def _largest(rows: list[dict], key: str) -> float | None:
    """The largest of the rows' ``key`` where they have one (``None``: none has)."""
    return max((r[key] for r in rows if r[key] is not None), default=None)


def _scaled(v: float | None, scale: float) -> float | None:
    """``v * scale`` (a unit at the edge), ``None`` kept."""
    return None if v is None else v * scale


@dataclass
class PunctureSetup:
    """Everything one puncture's loop needs: the supervisor's and both laws' parameters and states,
    the plant's, sensor's and embryo's kernel arguments (SI), built by :func:`prepare_puncture`."""

    sp: np.ndarray
    ss: np.ndarray
    position: Controller
    ps: np.ndarray
    force: Controller
    fs: np.ndarray
    xs: np.ndarray
    pk: tuple
    ak: tuple
    sk: tuple
    fk: tuple
    ek: tuple
    dt: float
    noise_m: float
    delay: int

    @property
    def flexure_n_per_m(self) -> float:
        """The force sensor's flexure stiffness [N/m] (``fk`` holds it after the ADC's five arguments)."""
        return float(self.fk[5])


def prepare_puncture(emb: EmbryoParams, settings: PunctureSettings = PunctureSettings(), *,
                     plant: str | PlantConfig = DEFAULT_PLANT, conditions: str = "sim",
                     sensor: ForceSensorParams = ForceSensorParams(), seed: int = 0) -> PunctureSetup:
    """Build the supervisor, both laws and the simulated rig for one puncture, at rest at the start.

    Parameters
    ----------
    emb : EmbryoParams
        The embryo (its surface relative to the needle's start position).
    settings : PunctureSettings
        The supervisor's settings.
    plant : str or PlantConfig
        Catalogue entry or plant file of the piezo stage, or the stage itself (also the laws' nominal
        model).
    conditions : str
        ``sim`` or ``hil``: the step, the sensor and DAC, the I/O delay, the laws' tuning.
    sensor : ForceSensorParams
        The force sensor (calibrated with standard weights, seeded; its flexure is also the force
        laws' nominal one). The drop gate's stiffness is the settings' own
        (:attr:`PunctureSettings.drop_gate_stiffness_n_per_m`; :meth:`CampaignSpec.settings` sets it
        to the sensor's flexure).
    seed : int
        Seed of the calibration's noise.

    Raises
    ------
    ConfigError
        For a force limit beyond the sensor's rated range or a travel limit beyond the stroke
        (neither could trip), an unknown plant or conditions.

    Returns
    -------
    PunctureSetup
        The arguments of :func:`~cellpuncture.sim.puncture.run_loop` (SI), which
        :func:`puncture_one` runs, and a benchmark or a rig loop can call
        :func:`~cellpuncture.puncture.supervisor.puncture_task` with.
    """
    cond = get_conditions(conditions)
    model = resolve_plant(plant)
    true = cond.apply(model)
    if slew_winds_up(settings.way_out, settings.way_out_slew_v_per_s, cond.dt_s):
        raise ConfigError(f"way_out_slew_v_per_s = {settings.way_out_slew_v_per_s!r} V/s limits way_out "
                          f"{settings.way_out!r} only at a step of 1 ms or longer (valid: conditions 'hil', or way_out "
                          f"'lq'; at {cond.dt_s:g} s it winds the position law up)")
    if settings.force_limit_n > sensor.reads_n:
        raise ConfigError(f"force_limit_n = {settings.force_limit_n!r} N is beyond what the force sensor reads "
                          f"(valid: <= {sensor.reads_n:.6g} N, its rated range or its ADC's full scale, the less)")
    if settings.travel_limit_m > true.stroke_m:
        raise ConfigError(f"travel_limit_m = {settings.travel_limit_m!r} m is beyond the stroke of the plant "
                          f"{model.name!r}, where it could never trip (valid: <= d v_max = {true.stroke_m:.6g} m)")
    dt = cond.dt_s
    cal = calibrate(sensor, seed=seed)
    x0 = settings.x_start_m
    u0, h0 = rest_state(true.stage, x0)
    pos = make_controller("fontsm-tde", model, conditions=cond.name)
    gains = force_gains_for_bandwidth(model, flexure_stiffness_n_per_m=sensor.stiffness_n_per_m)
    frc = make_force_controller(settings.force_law, model, gains, measurement_delay=cond.delay_samples)
    ref0 = (x0, 0.0, 0.0)  # the approach starts from rest (PunctureSettings.approach_ramp_s)
    ps, fs = pos.initial_state(x0, u0, ref0), frc.initial_state(x0, u0, ref0)
    ss = np.zeros(N_STATE)
    ss[S_ULAST] = u0
    ss[S_TSTAGE] = 0.0
    ss[S_UF] = u0  # the force law's held output starts at the rest voltage
    counts0 = float(force_counts(0.0, 0.0, *sensor.kernel_args()))
    xs = np.array([x0, 0.0, h0, u0, u0, x0, 0.0, -1.0, counts0, np.nan, np.nan])
    nsub = max(1, int(np.ceil(dt / 1e-5 - 1e-9)))
    pk = step_args(true.stage, dt / nsub) + (true.stage.mass_kg, true.stage.damping_ns_per_m)
    period = 1.0 / min(sensor.adc_rate_hz, 1.0 / dt)
    fk = sensor.kernel_args() + (sensor.stiffness_n_per_m, sensor.needle_mass_kg, sensor.damping_ns_per_m, period)
    ek = replace(emb, surface_m=x0 + emb.surface_m).kernel_args()
    # the needle observer where the step resolves the needle's ring (PunctureSettings.needle_observer)
    resolves = np.sqrt(sensor.stiffness_n_per_m / sensor.needle_mass_kg) * dt < 1.0
    needle = (needle_observer_params(sensor.needle_mass_kg, sensor.damping_ns_per_m, sensor.stiffness_n_per_m,
                                     dt, period) if resolves else None)
    way_out = None
    if settings.way_out == "lq":
        st = model.stage
        way_out = lq_way_out_params(st.mass_kg, st.damping_ns_per_m, st.stiffness_n_per_m, st.d_m_per_v,
                                    sensor.stiffness_n_per_m, sensor.damping_ns_per_m, sensor.needle_mass_kg, dt,
                                    cond.delay_samples, position_scale_m=settings.way_out_position_scale_m,
                                    step_scale_v=settings.way_out_rate_scale_v_per_s * dt,
                                    laser_noise_m=true.sensor.noise_m,
                                    max_step_v=(float("inf") if settings.way_out_slew_v_per_s is None
                                                else settings.way_out_slew_v_per_s * dt))
    sp = settings.params(cal, period, needle, way_out, range_n=sensor.range_n)
    return PunctureSetup(sp, ss, pos, ps, frc, fs, xs, pk, true.amplifier.kernel_args(dt), true.sensor.kernel_args(),
                         fk, ek, dt, true.sensor.noise_m, true.sensor.delay_samples)


def puncture_one(emb: EmbryoParams, *, settings: PunctureSettings = PunctureSettings(),
                 plant: str | PlantConfig = DEFAULT_PLANT, conditions: str = "sim",
                 sensor: ForceSensorParams = ForceSensorParams(), seed: int = 0, late=None, force_fault=None,
                 move_s: float = 0.0, max_s: float = MAX_TASK_S, force_profile=None,
                 survival: SurvivalCriterion = SurvivalCriterion()) -> PunctureResult:
    """Puncture one embryo on the simulator.

    Parameters
    ----------
    emb : EmbryoParams
        The embryo.
    settings : PunctureSettings
        The supervisor's settings.
    plant : str or PlantConfig
        Catalogue entry or plant file of the piezo stage, or the stage itself.
    conditions : str
        ``sim`` or ``hil``.
    sensor : ForceSensorParams
        The force sensor.
    seed : int
        Seed of the calibration and of every noise.
    late, force_fault : array_like or None
        Fault injection, one value per control step from the start: a non-zero ``late[k]``
        says step ``k`` overran its deadline, a non-zero ``force_fault[k]`` makes that step's
        force reading NaN.  A shorter array injects nothing after its end.
    move_s : float
        The XYZ stage's move before this embryo [s], added to the cycle time.
    max_s : float
        The longest the task may run [s] (0 < max_s <= 600).
    force_profile : array_like or None
        Replaces the puncture's force ramp by a desired force per step from the contact on
        [N] (force-tracking studies).
    survival : SurvivalCriterion
        What a done puncture may do to its embryo and the embryo survive (the metrics' ``survived``
        and ``lost_to``).

    Returns
    -------
    PunctureResult
        Outcome, metrics (SI), the recorded transitions and the run's log.

    Raises
    ------
    ConfigError
        For bad settings, sensor, plant or conditions, a seed below 0, ``max_s`` or ``move_s`` out
        of range, or a fault array that is not one-dimensional.
    """
    check_seed(seed)
    if not 0.0 < max_s <= 600.0:
        raise ConfigError(f"max_s = {max_s!r} s is out of range (valid: 0 < max_s <= 600 s)")
    if not 0.0 <= move_s <= 3600.0:
        raise ConfigError(f"move_s = {move_s!r} s is out of range (valid: 0 <= move_s <= 3600 s)")
    model = resolve_plant(plant)
    su = prepare_puncture(emb, settings, plant=model, conditions=conditions, sensor=sensor, seed=seed)
    n = int(round(max_s / su.dt))
    run = run_loop(puncture_task, su.sp, su.ss, su.position.params, su.ps, su.force.params, su.fs, su.xs, su.pk,
                   su.ak, su.sk, su.fk, su.ek, n=n, dt=su.dt, seed=seed, noise_m=su.noise_m, delay=su.delay,
                   late=late, fault=force_fault, force_profile=force_profile)
    events = decode_events(run.events)
    outcome, metrics = measure(run, emb, events, x_start_m=settings.x_start_m,
                               target_depth_m=settings.target_depth_m, blend_out=settings.way_out == "blend",
                               survival=survival)
    metrics["cycle_s"] = metrics["puncture_time_s"] + move_s
    return PunctureResult(emb, outcome, metrics, events, run, model, sensor)


@dataclass(frozen=True)
class CampaignSpec:
    """A row of embryos.

    Attributes
    ----------
    embryos : int
        How many.
    stage : str
        Developmental stage, or ``mixed``.
    mode : str
        Supervisor mode (``hybrid``, ``position``, ``force``, ``hard-switch``).
    conditions : str
        ``sim`` or ``hil``.
    pitch_m : float
        Spacing of the row [m] (the XYZ stage moves this between embryos).
    seed : int
        Seed of the embryos' properties and of every noise.
    plant : str
        Catalogue entry or plant file (TOML, as ``identify all --out`` writes one) of the piezo stage,
        also the laws' nominal model: the file is read once, where the campaign starts, and the
        stage it holds goes to the workers (a Dask cluster's need not see the file).
    force_law : str
        ``tde-pid-force`` (on the force predicted between conversions) or ``pid-force``
        (the book's baseline, on the held reading).
    needle_observer : bool
        After the rupture, feed the position law the needle's ring predicted by the needle
        observer (:attr:`PunctureSettings.needle_observer`; used at 0.1 ms, not at 1 ms).
    unload_held_force : bool
        After the rupture, unload the force law's held output by the released load's worth
        (:attr:`PunctureSettings.unload_held_force`).
    way_out : str
        After the rupture: ``blend`` (the book's hand-back, (8.1)) or ``lq`` (the LQ way out,
        :attr:`PunctureSettings.way_out`).
    way_out_slew_v_per_s : float or None
        The way out's slew limit [V/s] (:attr:`PunctureSettings.way_out_slew_v_per_s`: the LQ way out's
        within its law, any other's from the detection until on target); ``None``: none.
    embryo_file : str or None
        An embryo file (:func:`~cellpuncture.plant.contact.load_embryo_model`: chorion mechanics
        per stage and their variation); ``None``: the built-in embryos.
    force_slew_v_per_s : float or None
        The force law's slew limit [V/s] (:attr:`PunctureSettings.force_slew_v_per_s`); ``None``:
        none.
    stage_speed_m_per_s : float or None
        The XYZ stage's top speed [m/s]: the move between embryos is stretched so that its peak
        speed does not pass it (:func:`~cellpuncture.puncture.stage_move.move_duration`); ``None``:
        the ch. 9 stage's 0.25 s quintic at any pitch.
    force_limit_n, travel_limit_m, max_past_target_m, max_puncture_s : float or None
        The supervisor's trip limits (:mod:`~cellpuncture.puncture.options`): the force [N], the
        stage's travel [m], the margin past the target [m] and the time from the contact to the
        rupture [s]; ``None``: :class:`PunctureSettings`' default.
    target_depth_m, approach_speed_m_per_s : float or None
        The task's target past the rupture [m] and its approach speed [m/s]; ``None``: the
        settings' default.
    idle_reference : str
        While the force law alone has the command, the idle position law's reference
        (:attr:`PunctureSettings.idle_reference`): ``never-ahead``, ``approach`` or ``stage``.
    drop_gate : bool
        A fall the stage's position explains is no tear (:attr:`PunctureSettings.drop_gate`);
        ``False``: the book's rule on the force alone.
    way_out_rate_v_per_s : float or None
        The LQ way out's cost: a voltage change at this rate costs as much as 1 um of position
        error [V/s] (:attr:`PunctureSettings.way_out_rate_scale_v_per_s`; larger brakes harder);
        ``None``: the settings' 250 V/s.
    way_out_plan : str
        The LQ way out's plan to the target (:attr:`PunctureSettings.way_out_plan`): ``stage``
        (from where the stage is) or ``rest`` (from where the released stage would come to rest).
    sensor_file : str or None
        A force sensor file (:func:`~cellpuncture.plant.sensor_file.load_force_sensor`: a lab's own
        flexure, bridge and ADC), read once where the campaign starts; ``None``: the built-in sensor.
        Its flexure is the force laws' nominal one and the drop gate's stiffness.
    survival_deformation_m, survival_tip_overshoot_m : float or None
        The survival criterion (:class:`~cellpuncture.puncture.measure.SurvivalCriterion`): the most
        the chorion may deform at the tear and the tip go past the target [m]; ``None``: ours (45 um,
        5 um).
    """

    embryos: int = 20
    stage: str = "gastrula"
    mode: str = "hybrid"
    conditions: str = "sim"
    pitch_m: float = 1.5e-3
    seed: int = 0
    plant: str = DEFAULT_PLANT
    force_law: str = "tde-pid-force"
    needle_observer: bool = False
    unload_held_force: bool = False
    way_out: str = "blend"
    way_out_slew_v_per_s: float | None = None
    embryo_file: str | None = None
    force_slew_v_per_s: float | None = None
    stage_speed_m_per_s: float | None = None
    force_limit_n: float | None = None
    travel_limit_m: float | None = None
    max_past_target_m: float | None = None
    max_puncture_s: float | None = None
    target_depth_m: float | None = None
    approach_speed_m_per_s: float | None = None
    idle_reference: str = "never-ahead"
    drop_gate: bool = True
    way_out_rate_v_per_s: float | None = None
    way_out_plan: str = "stage"
    sensor_file: str | None = None
    survival_deformation_m: float | None = None
    survival_tip_overshoot_m: float | None = None

    def embryo_seed(self, index: int) -> int:
        """The seed of embryo ``index``'s puncture (its noise and its sensor's calibration)."""
        return self.seed * 100_003 + index

    def settings(self, sensor: ForceSensorParams | None = None) -> PunctureSettings:
        """The supervisor's settings for this campaign, with ``sensor`` (default: the spec's own,
        :meth:`sensor`) the drop gate's stiffness."""
        sensor = self.sensor() if sensor is None else sensor
        return PunctureSettings(mode=self.mode, force_law=self.force_law, needle_observer=bool(self.needle_observer),
                                drop_gate_stiffness_n_per_m=sensor.stiffness_n_per_m,
                                unload_held_force=bool(self.unload_held_force), way_out=self.way_out,
                                way_out_slew_v_per_s=self.way_out_slew_v_per_s,
                                force_slew_v_per_s=self.force_slew_v_per_s, idle_reference=self.idle_reference,
                                drop_gate=bool(self.drop_gate), way_out_plan=self.way_out_plan,
                                **({} if self.way_out_rate_v_per_s is None
                                   else {"way_out_rate_scale_v_per_s": self.way_out_rate_v_per_s}),
                                **{k: v for k, v in self.options().items() if v is not None})

    def options(self) -> dict[str, float | None]:
        """The trip limits and task settings this spec sets (:data:`~cellpuncture.puncture.options.OPTIONS`),
        ``field: value`` [SI] (``None``: the settings' default)."""
        return {t.field: getattr(self, t.field) for t in OPTIONS}

    def survival(self) -> SurvivalCriterion:
        """The survival criterion: ours, with the fields this spec gives (checked)."""
        given = {"deformation_m": self.survival_deformation_m, "tip_overshoot_m": self.survival_tip_overshoot_m}
        return SurvivalCriterion(**{k: v for k, v in given.items() if v is not None})

    def sensor(self) -> ForceSensorParams:
        """The force sensor: the built-in one, or the sensor file's (read here)."""
        return resolve_force_sensor(self.sensor_file)

    def validate(self) -> EmbryoModel:
        """Raise :class:`ConfigError` naming the first invalid field; return the embryos to draw
        from (the built-in ones or the embryo file's, read once here)."""
        return self.resolve()[0]

    def resolve(self) -> tuple[EmbryoModel, PlantConfig, ForceSensorParams]:
        """:meth:`validate`, returning the embryos to draw from, the piezo stage and the force
        sensor, each file read once here."""
        self._check_counts()
        plant = resolve_plant(self.plant)
        model = resolve_embryos(self.embryo_file)
        sensor = self.sensor()
        self._check_with(model, plant, sensor)
        return model, plant, sensor

    def check_resolved(self, resolved: tuple[EmbryoModel, PlantConfig, ForceSensorParams]) -> None:
        """:meth:`validate` against what a :meth:`resolve` of this spec's files returned (read nothing)."""
        self._check_counts()
        self._check_with(*resolved)

    def _check_counts(self) -> None:
        if not (1 <= int(self.embryos) <= 1_000_000):
            raise ConfigError(f"--embryos = {self.embryos!r} is out of range (valid: 1..1000000)")
        check_seed(self.seed)

    def _check_with(self, model: EmbryoModel, plant: PlantConfig, sensor: ForceSensorParams) -> None:
        """The checks that need the files' contents (the embryos, the stage, the sensor)."""
        self.survival()
        if self.stage != "mixed":
            model.embryo(self.stage)
        from .supervisor import MODES
        if self.mode not in MODES:
            raise ConfigError(f"--mode = {self.mode!r} is not valid (valid: {', '.join(MODES)})")
        from .supervisor import FORCE_LAWS
        if self.force_law not in FORCE_LAWS:
            raise ConfigError(f"--force-law = {self.force_law!r} is not valid (valid: {', '.join(FORCE_LAWS)})")
        check_way_out(self.way_out, self.way_out_slew_v_per_s, self.force_slew_v_per_s, self.way_out_rate_v_per_s,
                      self.way_out_plan, dt_s=get_conditions(self.conditions).dt_s)
        check_idle_reference(self.idle_reference)
        check_pitch(self.pitch_m)
        move_duration(self.pitch_m, self.stage_speed_m_per_s)
        check_options(self.options(), stroke_m=get_conditions(self.conditions).apply(plant).stroke_m,
                      sensor_range_n=sensor.reads_n, sensor=sensor_words(self.sensor_file))


SLEW_MIN_STEP_S = 1e-3
"""A way out other than the LQ one is slew-limited only at a control step this long or longer [s]: at
0.1 ms a limit winds the position law up (stop 38: 100 embryos of seed 7 in hybrid mode at 7000 V/s,
96 past the target; position mode at 20 000 V/s, 63), where at 1 ms every limit measured kept every
embryo done."""


def slew_winds_up(way_out: str, way_out_slew_v_per_s: float | None, dt_s: float) -> bool:
    """Whether a way out's slew limit is one refused at this control step (:data:`SLEW_MIN_STEP_S`): any
    limit but the LQ way out's, at a step shorter than 1 ms."""
    return way_out != "lq" and way_out_slew_v_per_s is not None and dt_s < SLEW_MIN_STEP_S * (1 - 1e-9)


def check_way_out(way_out: str, way_out_slew_v_per_s: float | None, force_slew_v_per_s: float | None,
                  way_out_rate_v_per_s: float | None = None, way_out_plan: str = "stage",
                  dt_s: float | None = None) -> None:
    """The way out, the two slew limits and the LQ way out's rate scale and plan as the CLI names them
    (``--way-out``, ``--way-out-slew``, ``--force-slew``, ``--way-out-rate`` [V/s], ``--way-out-plan``),
    checked: an unknown way out or plan, a limit or scale that is not positive and finite, or the LQ
    way out's scale or other plan without the LQ way out is refused naming the option, its value and
    what is valid (the way out's slew limit applies to any way out:
    :attr:`~cellpuncture.puncture.supervisor.PunctureSettings.way_out_slew_v_per_s`)."""
    from .supervisor import WAY_OUT_PLANS, WAY_OUTS
    if way_out not in WAY_OUTS:
        raise ConfigError(f"--way-out = {way_out!r} is not valid (valid: {', '.join(WAY_OUTS)})")
    for option, value, word, what in (("--way-out-slew", way_out_slew_v_per_s, "slew", None),
                                      ("--force-slew", force_slew_v_per_s, "slew", None),
                                      ("--way-out-rate", way_out_rate_v_per_s, "rate", "is the LQ way out's cost")):
        if value is None:
            continue
        if not 0.0 < value < float("inf"):
            raise ConfigError(f"{option} = {value!r} V/s is out of range (valid: 0 < {word} < inf)")
        if what is not None and way_out != "lq":
            raise ConfigError(f"{option} = {value!r} V/s {what} (valid: with --way-out lq, not {way_out!r})")
    if dt_s is not None and slew_winds_up(way_out, way_out_slew_v_per_s, dt_s):
        raise ConfigError(f"--way-out-slew = {way_out_slew_v_per_s!r} V/s with --way-out {way_out} is for a 1 ms "
                          f"loop: at the {dt_s * 1e3:g} ms step it winds the position law up (README, shallow "
                          f"targets; valid: --conditions hil, or --way-out lq)")
    if way_out_plan not in WAY_OUT_PLANS:
        raise ConfigError(f"--way-out-plan = {way_out_plan!r} is not valid (valid: {', '.join(WAY_OUT_PLANS)})")
    if way_out_plan != "stage" and way_out != "lq":
        raise ConfigError(f"--way-out-plan = {way_out_plan!r} is the LQ way out's plan (valid: with --way-out lq, "
                          f"not {way_out!r})")


def check_idle_reference(idle_reference: str) -> None:
    """``--idle-reference`` checked: one that is not in
    :data:`~cellpuncture.puncture.supervisor.IDLE_REFERENCES` is refused naming the option, its value
    and what is valid."""
    from .supervisor import IDLE_REFERENCES
    if idle_reference not in IDLE_REFERENCES:
        raise ConfigError(f"--idle-reference = {idle_reference!r} is not valid (valid: "
                          f"{', '.join(IDLE_REFERENCES)})")


def sensor_words(sensor_file: str | None) -> str:
    """The force sensor as a range error names it (the built-in one, or a sensor file's)."""
    return ("the force sensor's rated range" if sensor_file is None else
            f"what sensor file {sensor_file!r} reads: its range_mN, or its ADC's full scale where less")


def _embryo_task(spec: CampaignSpec, plant: PlantConfig, sensor: ForceSensorParams, emb: EmbryoParams, i: int,
                 move: float) -> PunctureResult:
    """One embryo of a campaign on ``plant`` with ``sensor`` (the spec's, resolved; a plain function, so
    that Dask workers can run it)."""
    settings = spec.settings(sensor)
    return puncture_one(emb, settings=settings, plant=plant, conditions=spec.conditions, sensor=sensor,
                        seed=spec.embryo_seed(i), move_s=move, max_s=task_length_s(settings),
                        survival=spec.survival())


def puncture_of(spec: CampaignSpec, index: int) -> PunctureResult:
    """Embryo ``index`` of the campaign ``spec`` punctured alone, as the campaign punctures it (the
    same embryo, plant and seeds; no stage move in its cycle)."""
    model, plant, sensor = spec.resolve()
    emb = model.draw(spec.stage, spec.embryos, np.random.default_rng(spec.seed))[index]
    return _embryo_task(spec, plant, sensor, emb, index, 0.0)


def run_campaign(spec: CampaignSpec, *, workers: int | None = None, scheduler: str | None = None,
                 resolved: tuple[EmbryoModel, PlantConfig, ForceSensorParams] | None = None) -> dict:
    """Puncture the row; return ``{"summary": ..., "embryos": [rows], "results": [...], "plant": ...,
    "sensor": ...}`` (``plant``: the :class:`~cellpuncture.plant.catalogue.PlantConfig` it ran on,
    ``sensor``: the :class:`~cellpuncture.plant.sensors.ForceSensorParams`).

    ``resolved``: what ``spec.resolve()`` returned (the embryos, the stage and the sensor, its files
    read once), for a study that runs several campaigns of one spec: each then runs on what was read
    once, not on a file read again (which might have changed between them).

    Embryos run across this machine's cores (threads: the compiled loop
    releases the GIL), or, with ``scheduler`` (a Dask scheduler address; the
    optional ``distributed`` extra), across a Dask cluster, with the same
    seeds and therefore the same results.

    Raises
    ------
    ConfigError
        For an invalid spec, ``workers`` outside 1..1024, a missing ``distributed`` extra or an
        unreachable scheduler.

    Examples
    --------
    >>> res = run_campaign(CampaignSpec(embryos=3, stage="gastrula", seed=0))
    >>> res["summary"]["success_rate"], res["summary"]["embryos_per_min"] >= 15
    (1.0, True)
    >>> [(e["from"], e["to"], e["reason"]) for e in res["results"][0].events]  # doctest: +NORMALIZE_WHITESPACE
    [('approach', 'puncture', 'contact'), ('puncture', 'positioning', 'rupture'),
     ('positioning', 'exit', 'on_target'), ('exit', 'done', 'home')]
    """
    # each file read once: the workers get the stage, not its file
    if resolved is None:
        resolved = spec.resolve()
    else:
        spec.check_resolved(resolved)
    model, plant, sensor = resolved
    n = thread_count(workers, spec.embryos)  # checked before any embryo, whichever runs them
    embryos = model.draw(spec.stage, spec.embryos, np.random.default_rng(spec.seed))
    move = stage_move_time(spec.pitch_m, spec.stage_speed_m_per_s)
    if scheduler is not None:
        results = _run_on_dask(spec, plant, sensor, embryos, move, scheduler)
    else:
        puncture_one(embryos[0], settings=spec.settings(sensor), plant=plant, sensor=sensor,
                     conditions=spec.conditions, seed=0, max_s=0.01)  # compile once, outside the threads
        with ThreadPoolExecutor(max_workers=n) as pool:
            results = list(pool.map(lambda i: _embryo_task(spec, plant, sensor, embryos[i], i, move),
                                    range(spec.embryos)))
    return {"summary": summarize(results, spec), "embryos": [r.row() for r in results], "results": results,
            "plant": plant, "sensor": sensor}


def _run_on_dask(spec, plant, sensor, embryos, move, scheduler):
    try:
        from dask.distributed import Client
    except ImportError:
        raise ConfigError("--scheduler needs the optional 'distributed' extra "
                          "(pip install 'cellpuncture[distributed]')") from None
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"--scheduler {scheduler!r}: cannot connect ({exc})") from None
    try:
        futures = client.map(_embryo_task, [spec] * len(embryos), [plant] * len(embryos), [sensor] * len(embryos),
                             embryos, range(len(embryos)), [move] * len(embryos), pure=False)
        return client.gather(futures)
    finally:
        client.close()


def write_campaign(res: dict, spec: CampaignSpec, out) -> list[str]:
    """Write ``embryos.csv`` (one row per embryo), ``campaign.h5`` (every log with units, the
    spec, the plant as a plant file, the embryo and the transitions) and ``puncture.png`` (the first
    embryo); return the paths."""
    import csv
    import json
    from pathlib import Path

    import h5py

    from .. import __version__
    from ..reports.plots import plot_puncture
    from ..sim.puncture import LOG, LOG_UNITS

    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    rows = res["embryos"]
    with open(o / "embryos.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=["index", *rows[0].keys()])
        w.writeheader()
        for i, r in enumerate(rows):
            w.writerow({"index": i, **r})
    with h5py.File(o / "campaign.h5", "w") as f:
        f.attrs["package"] = "cellpuncture"
        f.attrs["version"] = __version__
        f.attrs["spec"] = json.dumps(asdict(spec))
        f.attrs["plant"] = plant_to_toml(res["plant"])  # the stage it ran on, as a plant file
        f.attrs["sensor"] = force_sensor_to_toml(res["sensor"])  # the force sensor, as a sensor file
        f.attrs["summary"] = json.dumps(res["summary"])
        for i, r in enumerate(res["results"]):
            g = f.create_group(f"embryo_{i:05d}")
            g.attrs["embryo"] = json.dumps(r.embryo.to_dict())
            g.attrs["events"] = json.dumps(r.events)
            g.attrs["outcome"] = r.outcome
            g.attrs["torn_at_s"] = float(r.run.torn_at_s)  # the simulator's truth (-1: never)
            for j, (name, unit) in enumerate(zip(LOG, LOG_UNITS)):
                d = g.create_dataset(name, data=r.run.log[:, j], compression="gzip")
                d.attrs["unit"] = unit
    png = plot_puncture(res["results"][0], o / "puncture.png", title=f"embryo 0 ({spec.mode})")
    return [str(o / "embryos.csv"), str(o / "campaign.h5"), str(png)]


def summarize(results: list[PunctureResult], spec: CampaignSpec) -> dict:
    """The campaign summary (the ``--json`` keys of ``cellpuncture puncture``)."""
    rows = [r.row() for r in results]
    ok = [r for r in rows if r["outcome"] == "done"]
    settings = spec.settings(results[0].sensor)  # the sensor they ran with (its file not read again)
    survival = spec.survival()
    cyc = np.array([r["cycle_s"] for r in rows])
    delays = np.array([r["detection_delay_ms"] for r in rows if r["detection_delay_ms"] is not None])

    def mean(key):
        v = [r[key] for r in ok if r[key] is not None]
        return float(np.mean(v)) if v else None

    return {"embryos": len(rows), "mode": spec.mode, "force_law": spec.force_law,
            "needle_observer": bool(spec.needle_observer), "unload_held_force": bool(spec.unload_held_force),
            "way_out": spec.way_out, "way_out_slew_V_per_s": spec.way_out_slew_v_per_s,
            "way_out_rate_V_per_s": settings.way_out_rate_scale_v_per_s if spec.way_out == "lq" else None,
            "way_out_plan": spec.way_out_plan if spec.way_out == "lq" else None,
            "force_slew_V_per_s": spec.force_slew_v_per_s, "idle_reference": spec.idle_reference,
            "drop_gate": bool(spec.drop_gate),
            "stage": spec.stage, "embryo_file": spec.embryo_file, "sensor_file": spec.sensor_file,
            "conditions": spec.conditions, "plant": spec.plant, "pitch_mm": spec.pitch_m * 1e3,
            "stage_speed_mm_per_s": _scaled(spec.stage_speed_m_per_s, 1e3),
            "stage_move_s": stage_move_time(spec.pitch_m, spec.stage_speed_m_per_s),
            **options_summary(settings),
            **survival.summary(),
            "success_rate": len(ok) / len(rows), "survival_rate": sum(r["survived"] for r in rows) / len(rows),
            "success_rate_ci95": rate_ci(len(ok), len(rows)),
            "survival_rate_ci95": rate_ci(sum(bool(r["survived"]) for r in rows), len(rows)),
            "survival_lost_to": {c: sum(c in r.metrics["lost_to"] for r in results) for c in SURVIVAL_CRITERIA},
            "mean_cycle_s": float(cyc.mean()), "embryos_per_min": 60.0 / float(cyc.mean()),
            "mean_peak_force_mN": mean("peak_force_mN"), "mean_deformation_um": mean("deformation_um"),
            "mean_overshoot_um": mean("overshoot_um"), "mean_tip_overshoot_um": mean("tip_overshoot_um"),
            "max_switch_force_step_mN": float(max(r["max_switch_force_step_mN"] for r in rows)),
            "max_switch_voltage_step_V": float(max(r["max_voltage_step_v"] for r in rows)),
            "max_way_out_voltage_step_V": _largest(rows, "way_out_step_v"),
            "max_way_in_voltage_step_V": _largest(rows, "way_in_step_v"),
            "max_after_tear_voltage_step_V": _largest(rows, "after_tear_step_v"),
            "detection_delay_ms_p95": float(np.percentile(delays, 95)) if delays.size else None,
            "outcomes": {o: sum(r["outcome"] == o for r in rows) for o in sorted({r["outcome"] for r in rows})}}


__all__ = ["puncture_one", "puncture_of", "run_campaign", "write_campaign", "CampaignSpec", "PunctureResult",
           "summarize", "check_way_out", "check_idle_reference", "sensor_words"]
