"""The autonomous puncture: sensor, embryo, force laws, switching, detection, trips, campaigns, CLI."""

import csv
import dataclasses
import json
import time

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.control.force import P_KENV, force_between_conversions, make_force_controller
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.contact import STAGES, contact_force, draw_embryos, embryo, needle_drag_ns_per_m
from cellpuncture.plant.sensors import GRAVITY, ForceSensorParams, calibrate, force_counts
from cellpuncture.puncture.campaign import CampaignSpec, puncture_one, run_campaign, summarize
from cellpuncture.puncture.measure import event_time
from cellpuncture.puncture.stages import TRANSITIONS, Stage
from cellpuncture.puncture.supervisor import PunctureSettings, _quintic, drop_threshold, monotone_start_velocity
from cellpuncture.reproduce import force_tracking

GASTRULA = embryo("gastrula")


@pytest.fixture(scope="module")
def runs():
    return {m: puncture_one(GASTRULA, settings=PunctureSettings(mode=m)) for m in
            ("hybrid", "position", "hard-switch", "force")}


# --- sensor and embryo -------------------------------------------------------------------------

def test_force_sensor_meets_its_specification():
    p = ForceSensorParams()
    assert 0.1 / p.stiffness_n_per_m < 15e-6  # < 15 um at 100 mN
    # the body rings: lightly damped needle on the flexure
    zeta = p.damping_ns_per_m / (2 * np.sqrt(p.stiffness_n_per_m * p.needle_mass_kg))
    assert zeta < 0.05
    # 200 mN within the ADC's range at gain 128; 0.1 mN is hundreds of counts
    full = 0.5 * p.adc_vref_v / p.adc_gain
    assert p.volts_per_n * 0.2 + p.imbalance_v < full
    assert 1e-4 * p.volts_per_n / p.lsb_v > 100
    assert p.noise_n <= 0.06e-3  # about half the rated 0.1 mN resolution


def test_calibration_with_weights_recovers_the_map():
    p = ForceSensorParams()
    cal = calibrate(p, seed=3)
    assert cal.newtons_per_count == pytest.approx(p.lsb_v / p.volts_per_n, rel=1e-3)
    assert cal.offset_counts == pytest.approx(p.imbalance_v / p.lsb_v, rel=1e-3)
    f = 10e-3 * GRAVITY
    counts = force_counts(f, 0.0, *p.kernel_args())
    assert cal.force(counts) == pytest.approx(f, abs=0.1e-3)  # within the 0.1 mN resolution


def test_contact_spring_rupture_drop_and_friction():
    k, c, fr, td, cin, xe = GASTRULA.kernel_args()
    f, torn = contact_force(xe - 1e-6, 0.0, -1.0, 0.0, k, c, fr, td, cin, xe)
    assert f == 0.0 and torn == -1.0
    f, torn = contact_force(xe + 10e-6, 0.0, -1.0, 0.0, k, c, fr, td, cin, xe)
    assert f == pytest.approx(k * 10e-6) and torn == -1.0
    y_r = xe + fr / k
    f, torn = contact_force(y_r * 1.0001, 0.0, -1.0, 0.5, k, c, fr, td, cin, xe)
    assert torn == 0.5 and f == pytest.approx(fr, rel=1e-3)  # tears now
    f, _ = contact_force(y_r, 1e-3, torn, 0.5 + td, k, c, fr, td, cin, xe)
    assert f == pytest.approx(cin * 1e-3)  # membrane force gone, friction left


def test_yolk_drag_is_the_slender_body_stokes_drag():
    # F/U = 2 pi mu L / (ln(2L/a) - 1/2); at L = 100 a: 2 pi mu 100 a / (ln 200 - 0.5)
    a, mu = 2.5e-6, 1.0
    assert needle_drag_ns_per_m(mu, 100 * a, a) == pytest.approx(2 * np.pi * 100 * a / (np.log(200) - 0.5))
    # linear in the viscosity, and the default embryo's friction is the default needle in yolk
    assert needle_drag_ns_per_m(3.0, 60e-6, a) == pytest.approx(3 * needle_drag_ns_per_m(1.0, 60e-6, a))
    assert GASTRULA.friction_ns_per_m == pytest.approx(needle_drag_ns_per_m())
    assert 0.5e-4 < GASTRULA.friction_ns_per_m < 2e-4  # 1.1e-4 N s/m: 1.6 uN at 14 mm/s
    for bad in ({"viscosity_pa_s": 0.0}, {"length_m": -1.0}, {"radius_m": float("nan")}, {"length_m": 5e-6}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            needle_drag_ns_per_m(**bad)


def test_stage_defaults_are_consistent_with_the_book():
    assert STAGES["gastrula"][0] == pytest.approx(0.092)  # the book's 92 mN
    assert STAGES["blastula"][0] / STAGES["prehatching"][0] == pytest.approx(1.3, rel=0.01)
    st = get_plant("book-ch3-lightly-damped")
    budget = st.stroke_m - st.stage.hysteresis_bound_m
    e = GASTRULA
    need = (e.surface_m + e.deformation_at_rupture_m + e.rupture_force_n / st.stage.stiffness_n_per_m
            + e.rupture_force_n / ForceSensorParams().stiffness_n_per_m + PunctureSettings().target_depth_m)
    assert need < budget
    rng = np.random.default_rng(0)
    a, b = draw_embryos("mixed", 50, rng), draw_embryos("mixed", 50, np.random.default_rng(0))
    assert a == b and len({x.stage for x in a}) == 4


# --- force laws -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tracking():
    return force_tracking.reproduce()


@pytest.mark.parametrize("ref", ["sine", "triangle"])
def test_tde_pid_beats_pid_on_force_rmse(tracking, ref):
    rows = {r["controller"]: r for r in tracking["rows"] if r["reference"] == ref and r["baseline"]}
    assert len(rows) == 2
    assert rows["tde-pid-force"]["rmse_mN"] < 0.5 * rows["pid-force"]["rmse_mN"]
    assert rows["tde-pid-force"]["rmse_mN"] < 0.5  # mN, on 20-80 mN references


def _predict_on_a_spring(k_true, k_env, gain, n=4000, every=8):
    """A spring f = k_true y under a 100 um/s ramp, read every ``every`` steps of 0.1 ms."""
    y = 20e-6 + 100e-6 * np.arange(n) * 1e-4
    f_true = k_true * (y - 20e-6)
    fa, ya, err = 0.0, y[0], np.zeros(n)
    for k in range(n):
        fresh = 1.0 if k % every == 0 else 0.0
        f_hat, fa, ya = force_between_conversions(fa, ya, f_true[k], y[k], fresh, k_env, gain)
        err[k] = f_hat - f_true[k]
    return err, (k_true - k_env) * (y[every] - y[0])


@pytest.mark.parametrize("gain", [1.0, 0.5, 0.2])
def test_force_prediction_is_exact_with_the_true_stiffness(gain):
    err, _ = _predict_on_a_spring(2000.0, 2000.0, gain)
    assert np.max(np.abs(err)) < 1e-15


@pytest.mark.parametrize("gain", [1.0, 0.5, 0.2])
def test_force_prediction_error_with_a_wrong_stiffness_settles_at_its_closed_form(gain):
    """Steady state: (1 - g)/g of one conversion's prediction error just after a conversion,
    1/g of it just before."""
    err, delta = _predict_on_a_spring(2600.0, 2000.0, gain)
    late = err[2000:]
    # the last step before a conversion is 7/8 of the way to it
    assert np.max(np.abs(late)) == pytest.approx(abs(delta) * ((1 - gain) / gain + 7 / 8), rel=1e-6)
    assert np.abs(late[::8]).max() == pytest.approx(abs(delta) * (1 - gain) / gain, rel=1e-6, abs=1e-15)


@pytest.mark.parametrize("stiffness", [1.25e3, 5e3])
def test_force_prediction_survives_a_wrong_contact_stiffness(stiffness):
    """The prediction's K_env is nominal (2.5 N/mm contact); on half or twice that the predicted law
    still tracks, and still moves the voltage more smoothly than on the held reading."""
    block = dataclasses.replace(force_tracking.BLOCK, stiffness_n_per_m=stiffness)
    out = {}
    for pred in (True, False):
        st = PunctureSettings(mode="hard-switch", drop_abs_n=10.0, drop_frac=1.0, max_puncture_s=10.0,
                              force_limit_n=0.19, travel_limit_m=115e-6, force_prediction=pred)
        r = puncture_one(block, settings=st, seed=0, max_s=1.4,
                         force_profile=force_tracking.profile("sine", 1e-4, st.switch_force_n))
        t_c = next(e["t_s"] for e in r.events if e["reason"] == "contact")
        keep = (r.run["t"] >= t_c + force_tracking.RAMP_S) & (r.run["stage"] == 1)
        e = (r.run["fd"] - r.run["f_contact"])[keep]
        du = np.diff(r.run["u"][keep]) / r.run.dt
        out[pred] = (float(np.sqrt(np.mean(e ** 2))), float(np.sqrt(np.mean(du ** 2))))
        assert r.outcome == "unfinished" and keep.sum() > 5000  # tracked to the end, no trip
    assert out[True][0] < 0.3e-3  # N
    assert out[True][1] < 0.6 * out[False][1]


def test_force_controllers_are_registered_and_checked(light=get_plant("book-ch3-lightly-damped")):
    for name in ("tde-pid-force", "pid-force"):
        c = make_force_controller(name, light)
        s = c.initial_state(10e-6, 15.0, (10e-6, 0, 0))
        assert s.shape == (c.state_size,)
        # the predictor's stiffness slot: flexure (10 N/mm) and a 2.5 N/mm chorion in series
        assert c.params[P_KENV] == pytest.approx(1 / (1 / 1e4 + 1 / 2.5e3))
    with pytest.raises(ConfigError, match="valid: tde-pid-force, pid-force"):
        make_force_controller("lqr-force", light)


# --- the puncture -----------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["hybrid", "position", "hard-switch", "force"])
def test_every_mode_punctures_and_comes_home(runs, mode):
    r = runs[mode]
    assert r.outcome == "done"
    assert [e["to"] for e in r.events] == ["puncture", "positioning", "exit", "done"]
    assert r.metrics["peak_force_n"] == pytest.approx(GASTRULA.rupture_force_n, rel=0.03)
    assert 0 < r.metrics["detection_delay_s"] < 5e-3
    assert r.metrics["overshoot_m"] < 2e-6


def test_switch_into_force_control_is_bumpless(runs):
    """Contact to weight 1: the contact force never steps by more than 2 mN between samples."""
    m = runs["hybrid"].metrics
    assert m["switch_in_force_step_n"] < 2e-3
    rho = runs["hybrid"].run["rho"]
    k0 = int(np.argmax(rho > 0))
    k1 = k0 + int(np.argmax(rho[k0:] >= 1.0))
    assert k1 - k0 > 20 and np.max(np.abs(np.diff(rho[k0:k1 + 1]))) < 0.1  # a smooth hand-over


def test_switch_back_is_smooth_in_voltage_and_the_hard_switch_is_not(runs):
    # measured through the tear: the voltage is the controllers' alone; position mode (no switch)
    # answers the needle's lurch with larger steps than the hybrid's hand-back
    smooth, hard, pos = runs["hybrid"].metrics, runs["hard-switch"].metrics, runs["position"].metrics
    assert smooth["switch_in_voltage_step_v"] < 1.0
    assert smooth["switch_out_voltage_step_v"] < 5.0
    assert smooth["max_voltage_step_v"] < pos["max_voltage_step_v"]
    assert hard["switch_out_voltage_step_v"] > 10.0
    # the switch's own share, d(rho) (u_f - u_p), against the laws' own motion
    assert smooth["switch_in_blend_step_v"] < 0.2 and smooth["switch_out_blend_step_v"] < 3.0
    assert hard["switch_out_blend_step_v"] > 10.0 * smooth["switch_out_blend_step_v"]
    assert pos["switch_in_blend_step_v"] == 0.0 == pos["switch_out_blend_step_v"]  # no switch, no share
    r = runs["hybrid"].run
    mix = (1.0 - r["rho"]) * r["u_p"] + r["rho"] * r["u_f"]
    inside = (r["u"] > 0.5) & (r["u"] < 119.5)  # away from the amplifier's limits
    assert np.max(np.abs(mix - r["u"])[inside]) < 0.01  # the logged laws' outputs are what was mixed


def test_switch_back_does_not_step_the_force_on_the_embryo(runs):
    """Rupture detection to weight 0 (the tear itself left out): under 2 mN a sample."""
    m = runs["hybrid"].metrics
    assert m["switch_out_force_step_n"] < 2e-3
    r = runs["hybrid"].run
    k = int(np.searchsorted(r["t"], r.torn_at_s + GASTRULA.drop_time_s + 1e-3))
    # inside, the embryo holds the needle by the yolk's drag alone: micronewtons at the lurch's speed
    assert np.max(r["f_contact"][k:]) < 1e-4


@pytest.mark.parametrize("v_est", [-1e-3, 0.0, 0.3e-3, 1.0e-3, 5e-3])
def test_the_positioning_plan_never_passes_the_target(v_est):
    x0, x1, T = 66e-6, 86e-6, 0.05
    v0 = monotone_start_velocity(v_est, x0, x1, T)
    x = np.array([_quintic(x0, v0, x1, T, tau)[0] for tau in np.linspace(0.0, T, 2001)])
    assert np.all(np.diff(x) >= -1e-15) and x.max() <= x1 + 1e-15
    assert v0 == (min(v_est, 2.5 * (x1 - x0) / T) if v_est > 0 else 0.0)
    # unlimited, a lurch of 2 mm/s would pass the target by 5.7 um
    assert max(_quintic(x0, 2e-3, x1, T, tau)[0] for tau in np.linspace(0.0, T, 2001)) > x1 + 5e-6


def test_the_approach_starts_without_a_kick(runs):
    # the speed ramps up over 5 ms from rest; a step to 200 um/s kicked the command by 12 V a sample
    r = runs["hybrid"].run
    n = int(0.02 / r.dt)
    assert np.max(np.abs(np.diff(r["u"][:n]))) < 0.5
    assert np.max(np.abs(r["x"][:n] - r["xd"][:n])) < 0.02e-6


def test_position_mode_cycle_is_within_the_books_0_6_s(runs):
    assert runs["position"].metrics["puncture_time_s"] <= 0.6
    # every embryo of a mixed row, the slowest stage included (measured: 0.57 s at most over 100)
    res = run_campaign(CampaignSpec(embryos=30, stage="mixed", mode="position", seed=7))
    assert max(r["puncture_time_s"] for r in res["embryos"]) <= 0.6


@pytest.mark.parametrize("stage", ["blastula", "prehatching"])
def test_after_the_rupture_hybrid_hands_back_gently_and_lands_on_target(stage):
    # the force law holds its output from the rupture on, the positioning is planned with the
    # stage's velocity, and the position law's model fades the measured force out: before, the
    # voltage stepped by 15-34 V a sample and the plan itself passed the target
    steps = {}
    for mode in ("hybrid", "position"):
        r = puncture_one(embryo(stage), settings=PunctureSettings(mode=mode), seed=1)
        assert r.outcome == "done"
        k_det = int(np.searchsorted(r.run["t"], next(e["t_s"] for e in r.events if e["reason"] == "rupture")))
        # the plan starts where the laser sees the stage and never passes the target it set
        k_on = int(np.searchsorted(r.run["t"], next(e["t_s"] for e in r.events if e["reason"] == "on_target")))
        target = r.run["xd"][k_det] + PunctureSettings().target_depth_m
        assert np.max(r.run["xd"][k_det:k_on]) <= target + 1e-12
        # the stage does, by the needle's ring on the flexure (about 100 Hz with the stage), which
        # the yolk does not damp: about 1 um
        assert r.metrics["overshoot_m"] < 2e-6
        k = int(np.searchsorted(r.run["t"], r.run.torn_at_s))
        steps[mode] = float(np.max(np.abs(np.diff(r.run["u"][k:k + 200]))))
    assert steps["hybrid"] < 3.0 and steps["hybrid"] < steps["position"]


def test_the_needle_observer_halves_the_overshoot_where_the_step_resolves_the_ring():
    from cellpuncture.puncture.campaign import prepare_puncture
    from cellpuncture.puncture.supervisor import P_NOBS
    on = PunctureSettings(needle_observer=True)
    assert prepare_puncture(GASTRULA, on, conditions="sim").sp[P_NOBS] == 1.0
    assert prepare_puncture(GASTRULA, on, conditions="hil").sp[P_NOBS] == 0.0  # 356 Hz at 1 ms: not used
    assert prepare_puncture(GASTRULA, PunctureSettings(), conditions="sim").sp[P_NOBS] == 0.0  # off by default
    for stage in ("gastrula", "blastula"):
        r = {obs: puncture_one(embryo(stage), settings=PunctureSettings(needle_observer=obs), seed=3)
             for obs in (False, True)}
        assert r[True].outcome == "done" and r[True].metrics["switch_out_force_step_n"] < 2e-3
        assert r[True].metrics["overshoot_m"] < 0.6 * r[False].metrics["overshoot_m"]
        assert r[True].metrics["puncture_time_s"] < r[False].metrics["puncture_time_s"]


def test_a_false_rupture_detection_is_caught_on_target_and_is_a_failure():
    # a chorion 100x more viscous than the default, in position mode at 1 ms: the force drops by the
    # detector's margin before the chorion tears, and the supervisor positions as if it had punctured
    # (until stop 33 it then exited, done, and only the simulator knew it never tore); on target the
    # intact chorion still bears 58 mN, and the supervisor backs out
    r = puncture_one(embryo("gastrula", damping_ns_per_m=30.0), settings=PunctureSettings(mode="position"),
                     conditions="hil", seed=0)
    assert [e["reason"] for e in r.events] == ["contact", "rupture", "intact", "home"]
    assert r.run.torn_at_s < 0 and r.outcome == "intact" and not r.metrics["survived"]
    assert r.run["x"][-1] == pytest.approx(PunctureSettings().x_start_m, abs=1e-6)
    # the way out of the intact embryo does not push into it: no rise of the command a sample above
    # 1 V (feeding the position law's model the reading again at once rose it by 12 V, and tore it)
    k = int(np.searchsorted(r.run["t"], r.events[2]["t_s"] - 1e-12))
    assert np.max(np.diff(r.run["u"][k - 1:k + 20])) < 1.0
    s = summarize([r], CampaignSpec(embryos=1, mode="position", conditions="hil"))
    assert s["success_rate"] == 0.0 and s["outcomes"] == {"intact": 1}


def test_a_slower_hand_back_smooths_the_voltage():
    base = puncture_one(GASTRULA, settings=PunctureSettings())
    slow = puncture_one(GASTRULA, settings=PunctureSettings(handback_min_s=0.05))
    assert slow.outcome == "done"
    r = slow.run
    k = int(np.searchsorted(r["t"], next(e["t_s"] for e in slow.events if e["reason"] == "rupture")))
    d_rho = np.diff(r["rho"][k:])
    assert np.all(d_rho <= 1e-12) and np.min(d_rho) >= -r.dt / 0.05 - 1e-12  # never faster than 50 ms
    assert slow.metrics["switch_out_voltage_step_v"] < 2.0 < base.metrics["switch_out_voltage_step_v"]
    assert slow.metrics["switch_out_blend_step_v"] < base.metrics["switch_out_blend_step_v"]
    with pytest.raises(ConfigError, match="handback_min_s = 0.1 is outside"):
        PunctureSettings(handback_min_s=0.1)  # longer than the positioning move


def test_transition_table_allows_only_the_designed_moves():
    legal = {(Stage(a).name, Stage(b).name) for a, b in zip(*np.nonzero(TRANSITIONS))}
    assert ("APPROACH", "PUNCTURE") in legal and ("PUNCTURE", "APPROACH") not in legal
    assert all(b == "RETRACT" or (a, b) in {("APPROACH", "PUNCTURE"), ("PUNCTURE", "POSITIONING"),
                                             ("POSITIONING", "EXIT"), ("EXIT", "DONE"), ("RETRACT", "TRIPPED")}
               for a, b in legal)


# --- safety trips: each fault injected, each ends in a safe retract that is recorded ------------

def _trip(result, reason):
    kinds = [e["reason"] for e in result.events]
    assert reason in kinds, kinds
    i = kinds.index(reason)
    assert result.events[i]["to"] == "retract" and result.events[-1]["to"] == "tripped"
    x = result.run["x"]
    assert x[-1] == pytest.approx(PunctureSettings().x_start_m, abs=1e-6)  # back home
    assert np.all(result.run["u"] <= 120) and np.all(result.run["u"] >= 0)
    return result.events[i]["t_s"]


def test_trip_force_limit():
    tough = embryo("gastrula", rupture_force_n=1.0)
    r = puncture_one(tough, settings=PunctureSettings(force_limit_n=0.06))
    _trip(r, "force_limit")
    assert r.metrics["peak_force_n"] < 0.07


def test_trip_travel_limit():
    r = puncture_one(GASTRULA, settings=PunctureSettings(mode="position", travel_limit_m=40e-6))
    _trip(r, "travel_limit")
    assert np.max(r.run["x"]) < 41e-6


def test_trip_past_target():
    """After the rupture the stage passing the target by more than ``max_past_target_m`` is a trip:
    position mode's stage passes its target by about 1 um in ``sim``, so a 0.3 um margin trips at the
    first sample beyond it, and the retract brings the needle home; the default 10 um never trips on
    this embryo (nor on the seeded campaigns: every one done)."""
    st = PunctureSettings(mode="position", max_past_target_m=0.3e-6)
    r = puncture_one(GASTRULA, settings=st)
    t = _trip(r, "past_target")
    run = r.run
    k_det = int(np.searchsorted(run["t"], next(e["t_s"] for e in r.events if e["reason"] == "rupture") - 1e-12))
    target = run["y_meas"][k_det] + st.target_depth_m
    k = int(np.searchsorted(run["t"], t - 1e-12))
    assert run["y_meas"][k] > target + 0.3e-6 and np.all(run["y_meas"][k_det:k] <= target + 0.3e-6)
    base = puncture_one(GASTRULA, settings=PunctureSettings(mode="position"))
    assert base.outcome == "done" and 0.3e-6 < base.metrics["overshoot_m"] < 10e-6
    with pytest.raises(ConfigError, match=r"max_past_target_m = 0.0 is out of range"):
        PunctureSettings(max_past_target_m=0.0)


def test_trip_intact():
    """A false detection: force mode's fixed-rate blend at 1000 um/s lets the force overshoot its ramp,
    and pulling it back the law undershoots by more than the drop threshold, which the book's rule on
    the force alone (``drop_gate`` off) reads as the tear. The chorion never tears; settled on target
    the needle still bears tens of millinewtons, so the supervisor backs out (``intact``) instead of
    calling the puncture done, and the needle comes home."""
    st = PunctureSettings(mode="force", approach_speed_m_per_s=1e-3, drop_gate=False)
    r = puncture_one(GASTRULA, settings=st)
    _trip(r, "intact")
    assert r.run.torn_at_s < 0  # the simulator's ground truth: it never tore
    assert [e["reason"] for e in r.events] == ["contact", "rupture", "intact", "home"]
    n = int(round(st.settle_time_s / r.run.dt))

    def settled_force(res, reason):
        k = int(np.searchsorted(res.run["t"], next(e["t_s"] for e in res.events if e["reason"] == reason) - 1e-12))
        return float(np.mean(res.run["f_meas"][k - n:k]))

    assert settled_force(r, "intact") > 0.03  # the intact chorion's load, far above the 5 mN threshold
    # a torn chorion leaves about nothing on the needle on target: the same mode at its own speed
    ok = puncture_one(GASTRULA, settings=PunctureSettings(mode="force"))
    assert ok.outcome == "done" and ok.run.torn_at_s > 0
    assert abs(settled_force(ok, "on_target")) < 1e-4


def test_a_fall_the_stage_s_retreat_explains_is_not_a_tear():
    """``drop_gate``: the same pull-back (force mode at 1000 um/s) lowers the force with the stage, the law
    retreating it elastically, so the fall from the force's peak is less than the gate's stiffness (the
    flexure's) times the stage's retreat from its furthest since the peak, where the force alone falls
    past the threshold; the gate lets the chorion tear, and the tear is detected within 5 ms of it. On a
    campaign at that speed, and at 2000 um/s, every embryo is done where none was."""
    fast = dict(mode="force", approach_speed_m_per_s=1e-3)
    off = puncture_one(GASTRULA, settings=PunctureSettings(**fast, drop_gate=False))
    on = puncture_one(GASTRULA, settings=PunctureSettings(**fast))
    assert off.outcome == "intact" and off.run.torn_at_s < 0
    assert on.outcome == "done" and 0 < on.run.torn_at_s < event_time(on.events, "rupture") <= on.run.torn_at_s + 5e-3
    run = off.run
    c, d = (int(np.searchsorted(run["t"], event_time(off.events, e) - 1e-12)) for e in ("contact", "rupture"))
    k_gate = PunctureSettings().drop_gate_stiffness_n_per_m
    assert k_gate == ForceSensorParams().stiffness_n_per_m  # the flexure's
    f, y = run["f_meas"], run["y_meas"]
    peak = c + int(np.argmax(f[c:d]))
    retreat = np.max(y[peak:d + 1]) - y[d]
    thr = drop_threshold(run["fd"][d - 1], 5e-3, 0.15)
    assert f[d] < run["fd"][d - 1] - thr  # the force alone: a fall past the threshold ...
    assert f[peak] - f[d] < k_gate * retreat + thr  # ... that the stage's retreat explains
    assert retreat > 5e-6  # the stage had come back by over 5 um
    for v in (1e-3, 2e-3):
        rows = {gate: run_campaign(CampaignSpec(embryos=20, stage="mixed", mode="force", seed=3,
                                                approach_speed_m_per_s=v, drop_gate=gate), workers=1)["summary"]
                for gate in (False, True)}
        assert rows[False]["outcomes"].get("done", 0) <= 1 and not rows[False]["drop_gate"]
        assert rows[True]["outcomes"] == {"done": 20} and rows[True]["drop_gate"]


def test_the_gate_measures_the_retreat_from_the_stage_s_furthest_since_the_peak():
    """The PID force law at 2000 um/s under ``hil`` rings about its ramp: embryo 44 of seed 3's mixed row
    (a blastula of 3.1 N/mm) reached its force's peak with the stage at 28.9 um, went on to 30.4 um, and
    came back to 28.9 um with the force 6.5 mN lower. From the stage at the peak nothing of that fall is
    explained, and it read as a tear (``not_on_target``, never torn); from the furthest since, the
    retreat explains it, and the puncture is done."""
    from cellpuncture.puncture.campaign import puncture_of

    spec = CampaignSpec(embryos=50, stage="mixed", seed=3, conditions="hil", force_law="pid-force",
                        approach_speed_m_per_s=2e-3)
    r = puncture_of(spec, 44)
    assert r.outcome == "done" and 0 < r.run.torn_at_s < event_time(r.events, "rupture") <= r.run.torn_at_s + 5e-3


def test_the_gate_changes_nothing_at_a_slow_approach():
    """At 50 um/s the force tracks its ramp, and every fall the force alone reads as a tear is one: the
    gate on and off give the same punctures to the last bit (10 mixed embryos, ``force`` mode, ``hil``)."""
    runs = [run_campaign(CampaignSpec(embryos=10, stage="mixed", mode="force", seed=5, conditions="hil",
                                      approach_speed_m_per_s=50e-6, max_puncture_s=5.0, drop_gate=gate),
                         workers=1)["results"] for gate in (True, False)]
    assert all(r.outcome == "done" for r in runs[0])
    assert all(np.array_equal(a.run.log, b.run.log, equal_nan=True) for a, b in zip(*runs))


@pytest.mark.parametrize("conditions", ["sim", "hil"])
def test_the_gate_takes_the_flexure_s_stiffness_so_a_stiff_chorion_s_pull_back_is_no_tear(conditions):
    """A gastrula chorion of 3.5 N/mm (the laws' nominal 2.5), force mode at 2000 um/s: through the laws'
    nominal 2000 N/m of flexure and contact in series the gate explains too little of the pull-back, and
    the fall reads as a tear (``intact``, never torn, home); through the flexure's 1e4 N/m, which no
    chorion in series with it can exceed, it is done, detected within 5 ms of the tear. A bad stiffness
    is refused."""
    stiff = dataclasses.replace(GASTRULA, stiffness_n_per_m=3.5e3)
    fast = dict(mode="force", approach_speed_m_per_s=2e-3)
    nominal = puncture_one(stiff, settings=PunctureSettings(**fast, drop_gate_stiffness_n_per_m=2.0e3),
                           conditions=conditions)
    flexure = puncture_one(stiff, settings=PunctureSettings(**fast), conditions=conditions)
    assert nominal.outcome == "intact" and nominal.run.torn_at_s < 0
    assert flexure.outcome == "done"
    assert 0 < flexure.run.torn_at_s < event_time(flexure.events, "rupture") <= flexure.run.torn_at_s + 5e-3
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="drop_gate_stiffness_n_per_m"):
            PunctureSettings(drop_gate_stiffness_n_per_m=bad)


def test_trip_sensor_fault():
    n = 20000
    fault = np.zeros(n)
    fault[1200:] = 1.0  # the force reading becomes NaN at 0.12 s
    t = _trip(puncture_one(GASTRULA, force_fault=fault), "sensor_fault")
    assert t == pytest.approx(0.12, abs=1e-3)


def test_trip_watchdog():
    n = 20000
    late = np.zeros(n)
    late[900] = 1.0  # one overrun at 90 ms
    t = _trip(puncture_one(GASTRULA, late=late), "watchdog")
    assert t == pytest.approx(0.09, abs=1e-4)


def test_trip_no_rupture():
    tough = embryo("gastrula", rupture_force_n=1.0)
    _trip(puncture_one(tough, settings=PunctureSettings(max_puncture_s=0.1, force_limit_n=0.19)), "no_rupture")


def test_trip_no_contact():
    far = embryo("gastrula", surface_m=80e-6)
    _trip(puncture_one(far), "no_contact")


# --- detection over seeded noisy trials and campaigns ------------------------------------------

@pytest.fixture(scope="module")
def campaigns():
    out = {}
    for mode in ("hybrid", "position"):
        t0 = time.perf_counter()
        out[mode] = run_campaign(CampaignSpec(embryos=100, mode=mode, stage="mixed", seed=7))
        out[mode]["wall_s"] = time.perf_counter() - t0
    return out


def test_rupture_detected_within_5_ms_without_false_detection(campaigns):
    for mode, res in campaigns.items():
        ok = 0
        for r in res["results"]:
            det = next((e["t_s"] for e in r.events if e["reason"] == "rupture"), None)
            assert det is not None and r.run.torn_at_s >= 0 and det >= r.run.torn_at_s, (mode, r.events)
            ok += (det - r.run.torn_at_s) <= 5e-3
        assert ok >= 0.99 * len(res["results"]), mode


def test_campaign_speed_and_throughput(campaigns):
    for mode, res in campaigns.items():
        assert res["wall_s"] < 60
        assert res["summary"]["embryos_per_min"] >= 15
        assert res["summary"]["success_rate"] >= 0.99


def test_campaigns_are_seeded():
    a = run_campaign(CampaignSpec(embryos=4, seed=11))
    b = run_campaign(CampaignSpec(embryos=4, seed=11), workers=1)
    assert a["summary"] == b["summary"] and a["embryos"] == b["embryos"]  # any number of threads
    with pytest.raises(ConfigError, match=r"--workers = 0 is out of range \(valid: 1\.\.1024\)"):
        run_campaign(CampaignSpec(embryos=4, seed=11), workers=0)


# --- CLI ----------------------------------------------------------------------------------------

def _run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_puncture_cli_json_and_files(capsys, tmp_path):
    rc, out, _ = _run(capsys, "puncture", "--embryos", "3", "--json", "--out", str(tmp_path))
    obj = json.loads(out)
    keys = {"embryos", "success_rate", "survival_rate", "mean_cycle_s", "embryos_per_min", "mean_peak_force_mN",
            "mean_deformation_um", "mean_overshoot_um", "max_switch_force_step_mN", "detection_delay_ms_p95",
            "max_switch_voltage_step_V"}
    assert rc == 0 and keys <= set(obj) and obj["embryos"] == 3
    for f in ("embryos.csv", "campaign.h5", "puncture.png"):
        assert (tmp_path / f).stat().st_size > 0


def test_puncture_cli_force_law_reaches_the_supervisor(capsys):
    runs = {}
    for law in ("tde-pid-force", "pid-force"):
        rc, out, _ = _run(capsys, "puncture", "--embryos", "2", "--force-law", law, "--json")
        runs[law] = json.loads(out)
        assert rc == 0 and runs[law]["force_law"] == law and runs[law]["success_rate"] == 1.0
    # a different law makes a different puncture: the peak force differs
    assert runs["tde-pid-force"]["mean_peak_force_mN"] != runs["pid-force"]["mean_peak_force_mN"]


def test_puncture_cli_needle_observer_reaches_the_supervisor(capsys):
    runs = {}
    for flag in ("--needle-observer", "--no-needle-observer"):
        rc, out, _ = _run(capsys, "puncture", "--embryos", "2", flag, "--json")
        runs[flag] = json.loads(out)
        assert rc == 0 and runs[flag]["needle_observer"] == (flag == "--needle-observer")
    assert runs["--needle-observer"]["mean_overshoot_um"] < runs["--no-needle-observer"]["mean_overshoot_um"]


@pytest.mark.parametrize("argv,needle", [
    (["puncture", "--embryos", "0"], "--embryos = 0"),
    (["puncture", "--stage", "larva"], "stage 'larva' is unknown"),
    (["puncture", "--mode", "magic"], "--mode = 'magic'"),
    (["puncture", "--force-law", "pd"], "--force-law = 'pd' is not valid (valid: tde-pid-force, pid-force)"),
    (["puncture", "--conditions", "lab"], "conditions 'lab'"),
    (["puncture", "--embryos", "2", "--scheduler", "tcp://127.0.0.1:1"], "cannot connect"),
    (["puncture", "--embryos", "2", "--workers", "0"], "--workers = 0 is out of range (valid: 1..1024)"),
    (["puncture", "--pitch-mm", "60"], "--pitch-mm = 60.0 is out of range (valid: 0 < value <= 50 mm)"),
    (["puncture", "--plant", "bench"], "plant 'bench' is not in the catalogue (valid: book-ch3, "),
    (["puncture", "--plant", "no/such.toml"], "plant file 'no/such.toml' does not exist"),
    (["puncture", "--stage-speed-mm-s", "0"], "--stage-speed-mm-s = 0 mm/s is out of range (valid: 0.01..1000 mm/s)"),
    (["puncture", "--stage-speed-mm-s", "nan"], "--stage-speed-mm-s = nan mm/s is out of range"),
    (["puncture", "--stage-speed-mm-s", "1", "--pitch-mm", "50"],
     "--stage-speed-mm-s = 1 mm/s is too slow for a 50 mm pitch: the move would take 93.75 s "
     "(valid: at least 1.5625 mm/s, a 60 s move)"),
    (["puncture", "--force-limit-mn", "300"], "--force-limit-mn = 300 mN is out of range (valid: 5 < value <= 200 "
                                              "mN, above the switch force, within the force sensor's rated range)"),
    (["puncture", "--force-limit-mn", "5"], "--force-limit-mn = 5 mN is out of range (valid: 5 < value <= 200 mN"),
    (["puncture", "--travel-limit-um", "200"], "--travel-limit-um = 200 um is out of range (valid: 10 < value <= "
                                               "117.6 um, beyond the needle's start, within the stroke)"),
    (["puncture", "--travel-limit-um", "nan"], "--travel-limit-um = nan um is out of range"),
    (["puncture", "--past-target-limit-um", "0"], "--past-target-limit-um = 0 um is out of range (valid: 0 < value "
                                                  "<= 100 um"),
    (["puncture", "--puncture-timeout-s", "12"], "--puncture-timeout-s = 12 s is out of range (valid: 0 < value "
                                                 "<= 10 s, from the contact, at most 10 s)"),
])
def test_puncture_cli_errors(capsys, argv, needle):
    rc, out, err = _run(capsys, *argv)
    assert rc == 2 and needle in err and err.count("\n") == 1 and out == ""


def test_a_campaign_on_a_lab_s_own_plant_file_and_pitch_from_the_cli(capsys, tmp_path):
    """``--plant FILE`` and ``--pitch-mm``: the default stage written as a plant file punctures the same
    row to the last bit; the widest pitch, 50 mm, lengthens each cycle by the ch. 9 stage's longer move
    (its quintic takes 0.25 s whatever the distance; 50 mm settles 10 ms later) and by nothing else; the
    record holds the plant as a plant file (read back, the same stage)."""
    from cellpuncture.core.config import plant_to_toml, resolve_plant
    from cellpuncture.plant.catalogue import DEFAULT_PLANT
    from cellpuncture.puncture.stage_move import stage_move_time

    plant = tmp_path / "lab.toml"
    plant.write_text(plant_to_toml(get_plant(DEFAULT_PLANT)))
    rc, out, _ = _run(capsys, "puncture", "--embryos", "2", "--json")
    base = json.loads(out)
    rc2, out, _ = _run(capsys, "puncture", "--embryos", "2", "--json", "--plant", str(plant), "--pitch-mm", "50",
                       "--out", str(tmp_path / "o"))
    lab = json.loads(out)
    assert rc == rc2 == 0 and lab["plant"] == str(plant) and lab["pitch_mm"] == 50.0 and base["pitch_mm"] == 1.5
    same = ("success_rate", "mean_peak_force_mN", "mean_deformation_um", "mean_overshoot_um",
            "max_switch_voltage_step_V", "detection_delay_ms_p95", "outcomes")
    assert {k: lab[k] for k in same} == {k: base[k] for k in same}
    longer = stage_move_time(50e-3) - stage_move_time(1.5e-3)
    assert longer > 0.005 and lab["mean_cycle_s"] - base["mean_cycle_s"] == pytest.approx(longer, abs=1e-12)
    import h5py

    with h5py.File(tmp_path / "o" / "campaign.h5") as f:
        (tmp_path / "back.toml").write_text(f.attrs["plant"])
    assert resolve_plant(str(tmp_path / "back.toml")).stage == get_plant(DEFAULT_PLANT).stage


def test_a_stage_s_top_speed_stretches_the_move_between_embryos_and_nothing_else(capsys):
    """``--stage-speed-mm-s``: the quintic between embryos takes ``15/8 pitch / v`` where the 0.25 s
    one would pass the top speed ``v``, so its peak speed is ``v`` (closed form, sampled); the stage
    follows it and settles 20 ms after it ends; a fast stage is not slowed; the row's cycle grows by
    exactly the longer move and nothing else changes (2 mm/s at 1.5 mm: 1.41 s, about 32 embryos a
    minute against about 80)."""
    from cellpuncture.control.stage import quintic
    from cellpuncture.puncture.stage_move import QUINTIC_S, move_duration, stage_move_time

    v = 2e-3
    T = move_duration(1.5e-3, v)
    assert T == pytest.approx(15 / 8 * 1.5e-3 / v) and T > QUINTIC_S
    peak = max(quintic(1.5e-3, T, t)[1] for t in np.linspace(0.0, T, 20001))
    assert peak == pytest.approx(v, rel=1e-6) and peak <= v * (1 + 1e-9)
    assert move_duration(1.5e-3, 0.1) == move_duration(1.5e-3) == QUINTIC_S  # 11.25 mm/s is within 100
    assert stage_move_time(1.5e-3, v) == pytest.approx(T + 0.02, abs=2e-3)
    rc, out, _ = _run(capsys, "puncture", "--embryos", "2", "--json")
    base = json.loads(out)
    rc2, out, _ = _run(capsys, "puncture", "--embryos", "2", "--json", "--stage-speed-mm-s", "2")
    slow = json.loads(out)
    assert rc == rc2 == 0 and base["stage_speed_mm_per_s"] is None and slow["stage_speed_mm_per_s"] == 2.0
    assert slow["stage_move_s"] == stage_move_time(1.5e-3, v) and base["stage_move_s"] == stage_move_time(1.5e-3)
    assert slow["mean_cycle_s"] - base["mean_cycle_s"] == pytest.approx(slow["stage_move_s"] - base["stage_move_s"],
                                                                         abs=1e-12)
    same = ("success_rate", "mean_peak_force_mN", "mean_deformation_um", "mean_overshoot_um", "outcomes")
    assert {k: slow[k] for k in same} == {k: base[k] for k in same}
    assert 30 < slow["embryos_per_min"] < 34 and base["embryos_per_min"] > 75


def test_a_campaign_s_trip_limits_from_the_cli(capsys):
    """``--force-limit-mn``, ``--travel-limit-um``, ``--past-target-limit-um`` and ``--puncture-timeout-s``
    set the supervisor's trips for the whole row: each set just inside what the default row reaches (its
    peak force, its stage at the rupture, position mode's stage past the target, the time from contact to
    rupture) trips every embryo, with a safe retract home; set just outside, the row is the default row
    to the last bit.  The summary reports the limits in force."""
    from cellpuncture.puncture.measure import event_time

    res = run_campaign(CampaignSpec(embryos=3, mode="position"), workers=1)
    assert res["summary"]["outcomes"] == {"done": 3}
    defaults = PunctureSettings()
    assert {k: res["summary"][k] for k in ("force_limit_mN", "travel_limit_um", "past_target_limit_um",
                                           "puncture_timeout_s")} == pytest.approx(
        {"force_limit_mN": defaults.force_limit_n * 1e3, "travel_limit_um": defaults.travel_limit_m * 1e6,
         "past_target_limit_um": defaults.max_past_target_m * 1e6, "puncture_timeout_s": defaults.max_puncture_s})
    rs = res["results"]
    peak = [float(np.max(r.run["f_meas"])) for r in rs]
    x_rup = [float(np.interp(event_time(r.events, "rupture"), r.run["t"], r.run["y_meas"])) for r in rs]
    past = [r.metrics["overshoot_m"] for r in rs]
    took = [event_time(r.events, "rupture") - event_time(r.events, "contact") for r in rs]
    cases = {"force_limit": ("--force-limit-mn", min(peak) * 1e3 - 1.0, max(peak) * 1e3 + 1.0),
             "travel_limit": ("--travel-limit-um", min(x_rup) * 1e6 - 1.0, 111.0),
             "past_target": ("--past-target-limit-um", min(past) * 1e6 / 2, 10.0),
             "no_rupture": ("--puncture-timeout-s", min(took) / 2, max(took) + 0.05)}
    keep = ("success_rate", "mean_peak_force_mN", "mean_deformation_um", "mean_overshoot_um", "mean_cycle_s",
            "detection_delay_ms_p95", "outcomes")
    for reason, (option, inside, outside) in cases.items():
        rc, out, _ = _run(capsys, "puncture", "--embryos", "3", "--mode", "position", "--json", option, f"{inside:.6g}")
        tripped = json.loads(out)
        assert rc == 0 and tripped["outcomes"] == {reason: 3}, (option, inside, tripped["outcomes"])
        rc, out, _ = _run(capsys, "puncture", "--embryos", "3", "--mode", "position", "--json", option,
                          f"{outside:.6g}")
        free = json.loads(out)
        assert rc == 0 and {k: free[k] for k in keep} == {k: res["summary"][k] for k in keep}, option
    spec = CampaignSpec(embryos=3, mode="position", force_limit_n=min(peak) - 1e-3)
    for r in run_campaign(spec, workers=1)["results"]:
        t = _trip(r, "force_limit")  # the first reading above the limit, then home
        k = int(np.searchsorted(r.run["t"], t - 1e-12))
        assert r.run["f_meas"][k] > spec.force_limit_n and np.all(r.run["f_meas"][:k] <= spec.force_limit_n)


def test_the_setting_options_help_states_the_settings_defaults_and_ranges():
    """The options' help (written without importing the supervisor, for a quick CLI) says the defaults
    and the bounds the checks apply."""
    from cellpuncture.cli_common import setting_options
    from cellpuncture.plant.sensors import ForceSensorParams
    from cellpuncture.puncture.options import PUNCTURE_TIMEOUT_MAX_S

    helps = {k: o.help for k, o in setting_options().items()}
    st = PunctureSettings()
    assert f"(default {st.force_limit_n * 1e3:g}; at most the sensor's {ForceSensorParams().range_n * 1e3:g})" \
        in helps["force_limit_mn"]
    assert f"(default {st.travel_limit_m * 1e6:g}; within the stroke)" in helps["travel_limit_um"]
    assert f"(default {st.max_past_target_m * 1e6:g})" in helps["past_target_limit_um"]
    assert f"(default {st.max_puncture_s:g}; at most {PUNCTURE_TIMEOUT_MAX_S:g})" in helps["puncture_timeout_s"]
    assert f"(default {st.target_depth_m * 1e6:g}; " in helps["target_depth_um"]
    assert f"(default {st.approach_speed_m_per_s * 1e6:g}; 10 to 2000; " in helps["approach_speed_um_s"]


def test_a_campaign_s_target_depth_and_approach_speed_from_the_cli(capsys):
    """``--target-depth-um`` moves the target: the stage settles that far past where the rupture was
    detected (within the settling tolerance); ``--approach-speed-um-s`` is the stage's speed on its way
    to the surface; the summary reports both; the stroke budget (``embryos --target-depth-um``) adds
    the depth to what a puncture needs.  Each is refused out of its range."""
    from cellpuncture.puncture.measure import event_time

    spec = CampaignSpec(embryos=2, target_depth_m=30e-6, approach_speed_m_per_s=400e-6)
    res = run_campaign(spec, workers=1)
    s = res["summary"]
    assert s["outcomes"] == {"done": 2} and s["target_depth_um"] == 30.0 and s["approach_speed_um_per_s"] == 400.0
    for r in res["results"]:
        t, y = r.run["t"], r.run["y_meas"]
        k_det = int(np.searchsorted(t, event_time(r.events, "rupture") - 1e-12))
        k_on = int(np.searchsorted(t, event_time(r.events, "on_target") - 1e-12))
        assert y[k_on] - y[k_det] == pytest.approx(30e-6, abs=0.25e-6)
        t_c = event_time(r.events, "contact")
        a, b = np.searchsorted(t, [0.02, t_c - 0.005])  # the approach at speed, before the surface
        v = np.polyfit(t[a:b], r.run["x"][a:b], 1)[0]
        assert v == pytest.approx(400e-6, rel=0.01)
    rc, out, _ = _run(capsys, "puncture", "--embryos", "2", "--json", "--target-depth-um", "30",
                      "--approach-speed-um-s", "400")
    assert rc == 0 and {k: v for k, v in json.loads(out).items() if k != "files"} == s
    base = run_campaign(CampaignSpec(embryos=2), workers=1)["results"][0]
    assert event_time(res["results"][0].events, "contact") < 0.6 * event_time(base.events, "contact")
    rc, out, _ = _run(capsys, "embryos", "--json")
    rc2, out2, _ = _run(capsys, "embryos", "--json", "--target-depth-um", "35")
    a, b = json.loads(out), json.loads(out2)
    assert rc == rc2 == 0 and a["target_depth_um"] == 20.0 and b["target_depth_um"] == 35.0
    assert [r2["stroke_needed_um"] - r1["stroke_needed_um"] for r1, r2 in zip(a["stages"], b["stages"])] == \
        pytest.approx([15.0] * len(a["stages"]))
    for argv, needle in ((("puncture", "--target-depth-um", "150"), "--target-depth-um = 150 um is out of range "
                                                                    "(valid: 0 < value <= 100 um"),
                         (("puncture", "--approach-speed-um-s", "5000"), "--approach-speed-um-s = 5000 um/s is out "
                                                                         "of range (valid: 10 <= value <= 2000 um/s"),
                         (("puncture", "--approach-speed-um-s", "5"), "--approach-speed-um-s = 5 um/s is out "
                                                                      "of range (valid: 10 <= value <= 2000 um/s"),
                         (("embryos", "--target-depth-um", "nan"), "--target-depth-um = nan um is out of range")):
        rc, out, err = _run(capsys, *argv)
        assert rc == 2 and needle in err and out == "" and err.count("\n") == 1, err


def test_the_summary_counts_what_each_lost_embryo_failed_and_the_cli_points_to_the_table(capsys, tmp_path):
    """``survival_lost_to`` counts the embryos each survival criterion lost (the row's ``lost_to``), one
    embryo under each it failed: at a 10 um target under ``hil`` the default blend's tip goes past the
    target (README, *Choosing the settings*: survival 6 % on seed 7's 100) and the table's text says so
    with a note; at 20 um no tip is lost and no note is printed."""
    from cellpuncture.puncture.measure import SURVIVAL_CRITERIA, SURVIVAL_DEFORMATION_M, SURVIVAL_OVERSHOOT_M

    rc, out, _ = _run(capsys, "puncture", "--embryos", "12", "--stage", "mixed", "--seed", "7", "--conditions",
                      "hil", "--target-depth-um", "10", "--json", "--out", str(tmp_path))
    s = json.loads(out)
    lost = s["survival_lost_to"]
    assert rc == 0 and set(lost) == set(SURVIVAL_CRITERIA) and lost["tip_overshoot"] >= 9
    rows = list(csv.DictReader(open(tmp_path / "embryos.csv")))
    assert lost["outcome"] == sum(r["outcome"] != "done" for r in rows) == 12 - s["outcomes"]["done"]
    done = [r for r in rows if r["outcome"] == "done"]
    assert lost["tip_overshoot"] == sum(float(r["tip_overshoot_um"]) > SURVIVAL_OVERSHOOT_M * 1e6 for r in done)
    assert lost["deformation"] == sum(float(r["deformation_um"]) > SURVIVAL_DEFORMATION_M * 1e6 for r in done)
    for r in rows:  # an embryo survived exactly when it lost to no criterion
        assert (r["survived"] == "True") == (r["lost_to"] == "")
        assert set(filter(None, r["lost_to"].split("+"))) <= set(SURVIVAL_CRITERIA)
    assert s["survival_rate"] == pytest.approx(sum(r["lost_to"] == "" for r in rows) / 12)
    rc, out, _ = _run(capsys, "puncture", "--embryos", "12", "--stage", "mixed", "--seed", "7", "--conditions",
                      "hil", "--target-depth-um", "10")
    text = " ".join(out.split())
    assert rc == 0 and (f"note: hybrid mode: {lost['tip_overshoot']} of the {s['outcomes']['done']} done embryos "
                        f"lost to the tip's overshoot (more than 5 um past the 10 um target") in text
    assert "'Choosing the settings'" in text
    rc, out, _ = _run(capsys, "puncture", "--embryos", "12", "--stage", "mixed", "--seed", "7", "--conditions", "hil")
    assert rc == 0 and "survival_lost_to" in out and "note:" not in out


def test_a_lab_s_own_survival_criterion(capsys, tmp_path):
    """``--survival-deformation-um`` / ``--survival-tip-um``: the same punctures judged by another
    criterion, each embryo survived exactly where its own deformation and tip are within it; the summary
    names the criterion; out of range refused in one line."""
    from cellpuncture.puncture.measure import SurvivalCriterion

    argv = ("puncture", "--embryos", "12", "--stage", "mixed", "--seed", "7", "--conditions", "hil",
            "--target-depth-um", "10", "--json")
    rc, out, _ = _run(capsys, *argv, "--out", str(tmp_path / "ours"))
    ours = json.loads(out)
    assert rc == 0 and (ours["survival_deformation_um"], ours["survival_tip_um"]) == (45.0, 5.0)
    rc, out, _ = _run(capsys, *argv, "--survival-tip-um", "10", "--survival-deformation-um", "40", "--out",
                      str(tmp_path / "lab"))
    lab = json.loads(out)
    assert rc == 0 and (lab["survival_deformation_um"], lab["survival_tip_um"]) == (40.0, 10.0)
    a = list(csv.DictReader(open(tmp_path / "ours" / "embryos.csv")))
    b = list(csv.DictReader(open(tmp_path / "lab" / "embryos.csv")))
    assert [r["tip_overshoot_um"] for r in a] == [r["tip_overshoot_um"] for r in b]  # the same punctures
    want = [r["outcome"] == "done" and float(r["deformation_um"]) <= 40 and float(r["tip_overshoot_um"]) <= 10
            for r in a]
    assert [r["survived"] == "True" for r in b] == want and any(want)
    assert lab["survival_rate"] == pytest.approx(sum(want) / 12) and lab["survival_rate"] > ours["survival_rate"]
    for opt, value, needle in (("--survival-tip-um", "-1", "--survival-tip-um = -1 um is out of range (valid: 0 <= "
                                                          "value <= 100 um)"),
                               ("--survival-deformation-um", "0", "--survival-deformation-um = 0 um is out of range "
                                                                  "(valid: 0 < value <= 600 um)"),
                               ("--survival-tip-um", "nan", "--survival-tip-um = nan um is out of range")):
        rc, out, err = _run(capsys, "puncture", "--embryos", "1", opt, value)
        assert rc == 2 and needle in err and out == "" and err.count("\n") == 1, err
    with pytest.raises(ConfigError, match="--survival-deformation-um = 700 um"):
        SurvivalCriterion(deformation_m=700e-6)


def test_a_slow_approach_gets_a_task_long_enough_for_its_timeout(capsys):
    """A simulated puncture's task runs as long as its settings can need (``task_length_s``: the approach
    to the no-contact trip, the timeout, the positioning, the retract, the check of home), never less than
    the 2 s its noise is drawn for at the defaults, so no seeded figure moves.  In position mode a 20 um/s
    approach punctures at 20 um/s, which takes longer than 1 s for a tough chorion: with a 5 s timeout
    every embryo is done, where the default 0.5 s ends each in the no-rupture retract."""
    from cellpuncture.puncture.campaign import MAX_TASK_S, task_length_s

    st = PunctureSettings()
    assert task_length_s(st) == MAX_TASK_S == 2.0
    slow = PunctureSettings(approach_speed_m_per_s=20e-6, max_puncture_s=5.0)
    closed = (st.approach_ramp_s + (st.max_contact_travel_m - st.x_start_m) / 20e-6 + 5.0 + st.position_time_s
              + 0.2 + max(st.exit_time_s, st.retract_time_s) + st.settle_time_s + 0.3 + 0.1)
    assert task_length_s(slow) == pytest.approx(closed, abs=1e-12) and task_length_s(slow) > 8.0
    argv = ("puncture", "--embryos", "3", "--stage", "blastula", "--mode", "position", "--approach-speed-um-s", "20",
            "--json")
    rc, out, _ = _run(capsys, *argv, "--puncture-timeout-s", "5")
    s = json.loads(out)
    assert rc == 0 and s["outcomes"] == {"done": 3} and s["mean_cycle_s"] > 2.0 + 0.27, s
    rc, out, _ = _run(capsys, *argv)
    assert rc == 0 and json.loads(out)["outcomes"] == {"no_rupture": 3}


def test_a_campaign_reads_its_plant_file_once_and_a_replay_not_at_all(tmp_path, monkeypatch):
    """The file is read where the campaign starts (its check and its run share the one read); each
    result carries the stage it ran on, and a replay of it (the oracle's and the bound's) runs on that
    stage without reading the file again: its own command replayed is that puncture to the last bit."""
    from cellpuncture.core import config
    from cellpuncture.core.config import plant_to_toml
    from cellpuncture.plant.catalogue import DEFAULT_PLANT
    from cellpuncture.puncture.oracle import Replay

    path = tmp_path / "lab.toml"
    path.write_text(plant_to_toml(get_plant(DEFAULT_PLANT)))
    reads = []
    load = config.load_toml
    monkeypatch.setattr(config, "load_toml", lambda p: reads.append(str(p)) or load(p))
    spec = CampaignSpec(embryos=2, stage="gastrula", conditions="hil", seed=3, plant=str(path))
    res = run_campaign(spec, workers=1)
    assert reads == [str(path)] and res["plant"].stage == get_plant(DEFAULT_PLANT).stage
    r = res["results"][1]
    assert r.plant is res["plant"]
    rp = Replay(spec, 1, r)
    n = rp.own.size - 1
    y, x = rp(rp.own, n, quantize=True)
    assert reads == [str(path)]  # the replay built its loop on the result's stage
    assert np.array_equal(y, r.run["y_tip"][rp.kd:rp.kd + n]) and np.array_equal(x, r.run["x"][rp.kd:rp.kd + n])


def test_the_book_s_printed_plant_cannot_bring_the_needle_home_in_time():
    """On ``book-ch3`` (the damping as printed, C = 1.6 kN s/m) the puncture tears and reaches its target,
    but the way home ends short (``not_home``, a safe end): the exit's quintic back over ~76 um in 80 ms
    would need C v_peak / (ke d) ~ 290 V at its peak speed against the damping alone, and the amplifier
    gives 0..120 V, so the law sits at 0 V and the spring pulls the needle back at the damping's pace.  The
    default (lightly damped) plant comes home."""
    st = get_plant("book-ch3").stage
    settings = PunctureSettings()
    res = puncture_one(embryo("gastrula"), plant="book-ch3", seed=0)
    reasons = [e["reason"] for e in res.events]
    assert reasons == ["contact", "rupture", "on_target", "not_home"] and res.outcome == "not_home"
    t, y, u, stage = (res.run.log[:, i] for i in (0, 3, 7, 9))
    exit_at = [e["t_s"] for e in res.events if e["to"] == "exit"][0]
    depth = float(y[np.searchsorted(t, exit_at)] - settings.x_start_m)
    v_peak = 1.875 * depth / settings.exit_time_s  # the quintic's peak speed
    assert st.damping_ns_per_m * v_peak / (st.stiffness_n_per_m * st.d_m_per_v) > 2 * 120.0
    way_back = (t > exit_at + 0.03) & (stage == float(Stage.EXIT))
    assert way_back.sum() > 2000 and np.all(u[way_back] == 0.0)  # at the amplifier's floor
    assert y[way_back][-1] - settings.x_start_m > 1e-6  # more than 1 um short
    assert puncture_one(embryo("gastrula"), seed=0).outcome == "done"


@pytest.mark.slow
def test_campaign_on_a_local_dask_cluster_gives_the_same_results(tmp_path, monkeypatch):
    """The same summary on a Dask cluster as here, on a plant file that only this process can see (a
    relative path from a directory the workers were not started in): the file is read here, and the
    workers get the stage it holds."""
    import os

    from dask.distributed import Client, LocalCluster

    from cellpuncture.core.config import plant_to_toml

    (tmp_path / "workers").mkdir()
    (tmp_path / "here").mkdir()
    (tmp_path / "here" / "lab.toml").write_text(plant_to_toml(get_plant("book-ch3-lightly-damped")))
    monkeypatch.chdir(tmp_path / "workers")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        monkeypatch.chdir(tmp_path / "here")
        with Client(cluster) as client:  # the workers look for lab.toml elsewhere
            assert set(client.run(os.getcwd).values()) == {str(tmp_path / "workers")}
        spec = CampaignSpec(embryos=6, stage="mixed", seed=5, plant="lab.toml")
        local = run_campaign(spec)["summary"]
        remote = run_campaign(spec, scheduler=cluster.scheduler_address)["summary"]
    assert remote == local and local["plant"] == "lab.toml" and local["success_rate"] == 1.0


def test_force_tracking_reports_the_effort_ratios_by_each_measure(tracking):
    for ref in ("sine", "triangle"):
        q = tracking[f"{ref}_ratios"]
        rows = {(r["controller"], r["force_between_conversions"]): r for r in tracking["rows"]
                if r["reference"] == ref}
        tde, pid = rows["tde-pid-force", "predicted"], rows["pid-force", "held"]
        assert tde["baseline"] and pid["baseline"] and not rows["tde-pid-force", "held"]["baseline"]
        assert q["effort_amplitude"] == pytest.approx(tde["u_amplitude_v"] / pid["u_amplitude_v"])
        # the physics sets the voltage: amplitude and charge moved within 5 % for every variant
        for r in rows.values():
            assert abs(r["u_amplitude_v"] / pid["u_amplitude_v"] - 1) < 0.05
            assert abs(r["effort_mean_abs_v_per_s"] / pid["effort_mean_abs_v_per_s"] - 1) < 0.05
        assert 20 < pid["u_amplitude_v"] < 30  # V: a +/-30 mN swing needs about +/-25 V here
        # on the held reading the voltage steps at every conversion: about 3x the RMS rate of a
        # smooth 25 V, 1 Hz swing (111 V/s); on the predicted force TDE-PID stays near it
        assert pid["effort_rms_v_per_s"] > 250 and tde["effort_rms_v_per_s"] < 130
        assert q["effort_rate"] < 0.5
        # the ablation: the gain is the prediction's, not the law's
        held = rows["tde-pid-force", "held"]["effort_rms_v_per_s"]
        assert abs(held / pid["effort_rms_v_per_s"] - 1) < 0.1
        assert rows["pid-force", "predicted"]["effort_rms_v_per_s"] < 130


def test_puncture_settings_reject_bad_values():
    with pytest.raises(ConfigError, match=r"force_observer_gain = 0 is outside \(0, 1\]"):
        PunctureSettings(force_observer_gain=0)
    with pytest.raises(ConfigError, match="force_law 'pd' is not one of"):
        PunctureSettings(force_law="pd")
    assert PunctureSettings().predicts_force() and not PunctureSettings(force_law="pid-force").predicts_force()


NUMERIC_SETTINGS = ("x_start_m", "approach_speed_m_per_s", "switch_force_n", "weight_gain", "blend_rate_per_s",
                    "force_rate_n_per_s", "drop_abs_n", "drop_frac", "target_depth_m", "position_time_s",
                    "exit_time_s", "retract_time_s", "force_limit_n", "travel_limit_m", "max_puncture_s",
                    "max_contact_travel_m", "settle_tol_m", "settle_time_s", "force_feed_fade_s", "approach_ramp_s")


@pytest.mark.parametrize("name", NUMERIC_SETTINGS)
def test_no_setting_can_switch_a_check_off(name):
    """A NaN limit would never trip (every comparison with it is false), an infinite or negative one
    neither: each numeric setting is refused NaN, infinite and negative, naming itself, its value
    and its range with the unit of its name."""
    for bad in (float("nan"), float("inf"), -1.0):
        with pytest.raises(ConfigError, match=rf"^{name} = {bad!r} is out of range \(valid: 0 <=? value <= "):
            PunctureSettings(**{name: bad})
    unit = {"_m": " m)", "_s": " s)", "_n": " N)", "_m_per_s": " m/s)", "_n_per_s": " N/s)", "_per_s": " 1/s)"}
    suffix = max((k for k in unit if name.endswith(k)), key=len, default=None)
    with pytest.raises(ConfigError) as e:
        PunctureSettings(**{name: -1.0})
    assert str(e.value).endswith(unit[suffix] if suffix else ")"), str(e.value)


def test_limits_that_could_never_trip_are_refused():
    """A force limit beyond the sensor's rated range, or a travel limit beyond the stroke, is never
    reached by a reading: refused before the run, as are a switch threshold at or above the force limit and
    a start at or beyond the travel limit; a limit inside them runs."""
    gastrula = embryo("gastrula")
    with pytest.raises(ConfigError, match=r"force_limit_n = 0.5 N is beyond what the force sensor reads "
                                          r"\(valid: <= 0.2 N, its rated range or its ADC's full scale, the less\)"):
        puncture_one(gastrula, settings=PunctureSettings(force_limit_n=0.5))
    clips = ForceSensorParams(adc_gain=256.0)  # its ADC clips at 122.6 mN, below the rated 200
    with pytest.raises(ConfigError, match=r"force_limit_n = 0.15 N is beyond what the force sensor reads "
                                          r"\(valid: <= 0.122636 N"):
        puncture_one(gastrula, settings=PunctureSettings(), sensor=clips)
    with pytest.raises(ConfigError, match=r"travel_limit_m = 0.0002 m is beyond the stroke of the plant "
                       r"'book-ch3-lightly-damped', where it could never trip \(valid: <= d v_max = 0.0001176 m\)"):
        puncture_one(gastrula, settings=PunctureSettings(travel_limit_m=200e-6))
    with pytest.raises(ConfigError, match=r"switch_force_n = 0.2 N is not below force_limit_n = 0.15 N"):
        PunctureSettings(switch_force_n=0.2)
    with pytest.raises(ConfigError, match=r"x_start_m = 0.00012 m is not below travel_limit_m"):
        PunctureSettings(x_start_m=120e-6)
    assert puncture_one(gastrula, settings=PunctureSettings(force_limit_n=0.2, travel_limit_m=115e-6)).outcome == "done"


def test_an_embryo_out_of_physics_is_refused():
    for name, bad in (("rupture_force_n", -1.0), ("stiffness_n_per_m", float("nan")), ("stiffness_n_per_m", 0.0),
                      ("drop_time_s", 0.0), ("surface_m", -1e-6), ("damping_ns_per_m", float("inf"))):
        with pytest.raises(ConfigError, match=rf"^embryo {name} = {bad!r} is out of range \(valid: "):
            embryo("gastrula", **{name: bad})


# --- one seeded row in several modes ---------------------------------------------------------------

def test_paired_difference_against_closed_forms():
    from cellpuncture.puncture.compare import paired_difference

    b = [1.0, 2.0, 3.0, 4.0]
    d = paired_difference([x - 0.5 for x in b], b)  # a constant shift: no scatter, resolved
    assert d["n"] == 4 and d["mean_diff"] == pytest.approx(-0.5) and d["ci"] == pytest.approx([-0.5, -0.5])
    assert d["verdict"] == "less" and d["relative"] == pytest.approx(-0.5 / 2.5)
    # the interval is Student's: mean +- t(0.975, n - 1) s / sqrt(n)
    a = [1.0, 3.0, 2.0, 6.0, 4.0]
    diffs = np.array(a) - 2.0
    half = 2.7764451051977987 * diffs.std(ddof=1) / np.sqrt(5)
    d = paired_difference(a, [2.0] * 5)
    assert d["ci"] == pytest.approx([diffs.mean() - half, diffs.mean() + half])
    assert d["ci"][0] < 0.0 < d["ci"][1] and d["verdict"] == "not resolved"  # mean 1.2 +- 2.39
    # embryos missing a figure in either mode drop out of the pairs
    d = paired_difference([1.0, None, 3.0], [0.0, 1.0, None])
    assert d["n"] == 1 and d["mean_diff"] == 1.0 and d["ci"] is None and d["verdict"] == "not resolved"
    with pytest.raises(ConfigError, match="the same embryos"):
        paired_difference([1.0], [1.0, 2.0])


def test_deformation_at_the_tear_is_the_closed_form_of_the_contact_model(runs):
    """(8.5) tears where k d + c v reaches the rupture force: d = (f_rupture - c v) / k, to within
    one plant sub-step of travel (10 us)."""
    e = GASTRULA
    for mode, r in runs.items():
        v = r.metrics["speed_at_rupture_m_per_s"]
        assert 100e-6 < v < 300e-6, mode
        d_closed = (e.rupture_force_n - e.damping_ns_per_m * v) / e.stiffness_n_per_m
        assert d_closed <= r.metrics["deformation_m"] <= d_closed + v * 1e-5 + 1e-12, mode
        # and the peak force is the rupture force, to within a sub-step's rise (not the last
        # logged sample before the tear)
        assert e.rupture_force_n <= r.metrics["peak_force_n"] <= e.rupture_force_n + 1e-5, mode


@pytest.mark.parametrize("conditions", ["sim", "hil"])
def test_hybrid_deforms_less_than_position_by_what_its_speed_at_the_tear_predicts(conditions):
    from cellpuncture.puncture.compare import compare_modes

    res = compare_modes(CampaignSpec(embryos=8, stage="gastrula", seed=3, conditions=conditions), ["position"])
    p = res["paired"]["position"]
    # the force law indents faster at the tear than the position law, whose stage speed the
    # flexure and the chorion share; by (8.5) that is a few nanometres less deformation
    assert p["speed_at_rupture_um_per_s"]["verdict"] == "more"
    d = p["deformation_um"]
    assert d["verdict"] == "less" and -0.02 < d["mean_diff"] < 0.0
    assert d["mean_diff"] == pytest.approx(d["predicted_from_speeds"], rel=0.2)
    assert set(res["summaries"]) == {"hybrid", "position"}
    assert all(s["success_rate"] == 1.0 for s in res["summaries"].values())
    # position mode has no switch, so no switch's share of the voltage; hybrid has some
    share = p["switch_share_step_v"]
    assert share["mean_b"] == 0.0 and share["mean_a"] > 0.0 and share["verdict"] == "more"
    # the yes/no outcomes pair too: each mode's rate is its summary's, each summary's interval Wilson's
    from cellpuncture.core.stats import rate_ci

    for k, rate in (("done", "success_rate"), ("survived", "survival_rate")):
        o = res["paired_outcomes"]["position"][k]
        assert o["n"] == 8 and o["rate_a"] == res["summaries"]["hybrid"][rate]
        assert o["rate_b"] == res["summaries"]["position"][rate]
        assert (o["only_a"] == o["only_b"] == 0) == (o["verdict"] == "not resolved" and o["p_value"] == 1.0)
    for s in res["summaries"].values():
        lo, hi = s["success_rate_ci95"]
        assert [lo, hi] == rate_ci(round(s["success_rate"] * 8), 8) and lo <= s["success_rate"] <= hi


def test_puncture_cli_compare(capsys, tmp_path):
    rc, out, _ = _run(capsys, "puncture", "--embryos", "3", "--compare", "position", "--json", "--out", str(tmp_path))
    obj = json.loads(out)
    assert rc == 0 and obj["mode"] == "hybrid" and set(obj["summaries"]) == {"hybrid", "position"}
    assert obj["paired"]["position"]["deformation_um"]["n"] == 3
    for m in ("hybrid", "position"):
        assert (tmp_path / m / "embryos.csv").stat().st_size > 0
    assert obj["paired_outcomes"]["position"]["survived"]["n"] == 3
    rc, out, _ = _run(capsys, "puncture", "--embryos", "3", "--compare", "position")
    assert rc == 0 and "hybrid minus position" in out and "predicts" in out and "McNemar's exact p" in out


@pytest.mark.parametrize("value,needle", [
    ("hybrid", "is the campaign's own --mode"),
    ("bogus", "--compare mode 'bogus' is not valid"),
    (",", "--compare is empty"),
    ("position,position", "repeats a mode"),
])
def test_puncture_cli_compare_errors(capsys, value, needle):
    rc, out, err = _run(capsys, "puncture", "--embryos", "2", "--compare", value)
    assert rc == 2 and needle in err and err.count("\n") == 1 and out == ""


def test_reproduce_hybrid_cli(capsys, tmp_path):
    rc, out, _ = _run(capsys, "reproduce", "hybrid", "--json", "--out", str(tmp_path))
    obj = json.loads(out)
    rows = {r["mode"]: r for r in obj["rows"]}
    assert rc == 0 and set(rows) == {"hybrid", "position", "force", "hard-switch"}
    assert all(r["outcome"] == "done" for r in rows.values())
    # one embryo, four modes: the same tear (to within the tear speed's share, (8.5)), and the
    # hybrid's hand-back moves the voltage less than position mode's answer to the lurch
    assert max(r["deformation_um"] for r in rows.values()) - min(r["deformation_um"] for r in rows.values()) < 0.02
    assert rows["hybrid"]["switch_out_voltage_step_v"] < rows["position"]["switch_out_voltage_step_v"]
    assert rows["hybrid"]["switch_in_force_step_mN"] < 2.0 and rows["hybrid"]["switch_out_force_step_mN"] < 2.0
    assert (tmp_path / "hybrid.png").stat().st_size > 0
    rc, out, _ = _run(capsys, "reproduce", "hybrid")
    assert rc == 0 and "tip_overshoot_um" in out and "hard-switch" in out and "Figs 8.4-8.5" in out
    assert [s["noise_mN"] for s in obj["weight_study"]] == pytest.approx([0.0513, 2.0], rel=0.01)
    assert all((tmp_path / f).stat().st_size > 0 for f in ("weight.png", "weight_zoom.png"))


def test_idle_tracking_keeps_the_idle_position_law_on_the_applied_voltage():
    on = {m: puncture_one(GASTRULA, settings=PunctureSettings(mode=m, idle_reference="stage"))
          for m in ("hybrid", "hard-switch")}
    off_hard = puncture_one(GASTRULA, settings=PunctureSettings(mode="hard-switch", idle_reference="approach"))
    for m, r in on.items():
        assert r.outcome == "done", m
        run = r.run
        k = int(np.searchsorted(run["t"], run.torn_at_s)) - 1  # the last sample before the tear
        assert abs(run["u_p"][k] - run["u_f"][k]) < 1.0, m  # the idle law agrees with the one in charge
    k = int(np.searchsorted(off_hard.run["t"], off_hard.run.torn_at_s)) - 1
    assert off_hard.run["u_f"][k] - off_hard.run["u_p"][k] > 20.0  # a stale approach reference: tens of volts
    # so the hard switch back no longer jumps between the two laws' outputs
    assert on["hard-switch"].metrics["switch_out_blend_step_v"] < 0.1 * off_hard.metrics["switch_out_blend_step_v"]


@pytest.mark.parametrize("speed", [1e-3, 2e-3])
def test_the_idle_reference_never_ahead_of_the_stage_lets_a_fast_approach_puncture_under_hil(speed):
    runs = {ir: puncture_one(GASTRULA, settings=PunctureSettings(approach_speed_m_per_s=speed, idle_reference=ir),
                             conditions="hil", seed=3) for ir in ("approach", "never-ahead")}
    lead = {}
    for ir, r in runs.items():
        run = r.run
        k = int(np.searchsorted(run["t"], run.torn_at_s)) - 1  # the last sample before the tear
        lead[ir] = run["xd"][k] - run["y_meas"][k]
    # run on at the approach speed through ~0.18 s of force control, the reference leads the stage
    # by the approach's travel less the stage's (about 0.14 mm at 1 mm/s, 0.30 mm at 2 mm/s) ...
    assert lead["approach"] > 0.1 * speed
    # ... and the idle law releases that stored push at the tear: the tip passes the target by 8 um
    # at 1 mm/s, and at 2 mm/s the stage passes the 10 um margin (a safe retract, no puncture)
    if speed < 1.5e-3:
        assert runs["approach"].outcome == "done" and runs["approach"].metrics["tip_overshoot_m"] > 5e-6
    else:
        assert runs["approach"].outcome == "past_target"
        assert [e["reason"] for e in runs["approach"].events][-2:] == ["past_target", "home"]
    # held back to the stage, it is within a micrometre of it at the tear, and the tip within 2 um
    # of the target, as at the default 200 um/s
    assert abs(lead["never-ahead"]) < 1e-6
    assert runs["never-ahead"].outcome == "done" and runs["never-ahead"].metrics["tip_overshoot_m"] < 2e-6
    # while the force law has the command, the approach's own reference was never left ahead of the
    # stage beyond a step's travel and the estimate's error (the first full-weight sample aside)
    run = runs["never-ahead"].run
    full = np.flatnonzero((run["stage"] == 1) & (run["rho"] >= 1.0))[2:]
    assert np.max(run["xd"][full] - run["y_meas"][full]) < 1e-6


def test_the_idle_reference_is_checked_and_reported():
    with pytest.raises(ConfigError, match="idle_reference 'ahead' is not one of approach, stage, never-ahead"):
        PunctureSettings(idle_reference="ahead")
    with pytest.raises(ConfigError, match="--idle-reference = 'ahead' is not valid"):
        CampaignSpec(idle_reference="ahead").validate()
    spec = CampaignSpec(embryos=2, stage="gastrula", idle_reference="approach")
    assert spec.settings().idle_reference == "approach"
    assert summarize([puncture_one(GASTRULA)], CampaignSpec(embryos=1))["idle_reference"] == "never-ahead"


def test_puncture_cli_idle_reference(capsys):
    argv = ["puncture", "--embryos", "2", "--conditions", "hil", "--approach-speed-um-s", "2000", "--json"]
    rc, out, _ = _run(capsys, *argv, "--idle-reference", "approach")
    s = json.loads(out)
    assert rc == 0 and s["idle_reference"] == "approach" and s["outcomes"] == {"past_target": 2}
    rc, out, _ = _run(capsys, *argv)
    s = json.loads(out)
    assert rc == 0 and s["idle_reference"] == "never-ahead" and s["outcomes"] == {"done": 2}
    rc, out, _ = _run(capsys, "puncture", "--embryos", "2", "--mode", "force", "--approach-speed-um-s", "1000",
                      "--no-drop-gate", "--json")
    s = json.loads(out)
    assert rc == 0 and s["drop_gate"] is False and s["outcomes"] == {"intact": 2}
    rc, out, err = _run(capsys, *argv, "--idle-reference", "ahead")
    assert rc == 2 and out == "" and "--idle-reference = 'ahead' is not valid (valid: approach, stage, " in err
    assert "Traceback" not in err


def test_unloading_the_held_force_output_lowers_it_by_the_released_load():
    from cellpuncture.puncture.campaign import prepare_puncture

    s = PunctureSettings(unload_held_force=True)
    r = puncture_one(GASTRULA, settings=s)
    assert r.outcome == "done"
    run = r.run
    k = int(np.searchsorted(run["t"], next(e["t_s"] for e in r.events if e["reason"] == "rupture")))
    fp = prepare_puncture(GASTRULA, s).force.params
    held = run["u_f"][k - 1]  # the force law's last output, held from the detection on
    released = np.max(run["f_meas"][:k]) / (fp[2] * fp[3])  # the running peak's worth by its model
    assert 8.0 < released < 11.0  # about 9 V at the gastrula's 92 mN
    n_fade = int(round(s.force_feed_fade_s / run.dt))
    ramp = held - np.minimum(np.arange(2 * n_fade) / n_fade, 1.0) * released
    assert run["u_f"][k:k + 2 * n_fade] == pytest.approx(ramp, abs=1e-9)  # linear over the fade, then held
    # before a rupture nothing changes: a force trip in force control retracts exactly as without
    tough = embryo("gastrula", rupture_force_n=1.0)
    trip = [puncture_one(tough, settings=PunctureSettings(force_limit_n=0.06, unload_held_force=on))
            for on in (False, True)]
    assert "force_limit" in [e["reason"] for e in trip[1].events]
    assert np.array_equal(trip[0].run["u"], trip[1].run["u"])
    # and position mode, whose weight is 0, is the same puncture
    pos = [puncture_one(GASTRULA, settings=PunctureSettings(mode="position", unload_held_force=on))
           for on in (False, True)]
    assert np.array_equal(pos[0].run["u"], pos[1].run["u"])


def test_unloading_the_held_force_output_keeps_the_tip_nearer_the_target_than_position_mode_at_1ms(capsys):
    from cellpuncture.puncture.compare import paired_difference

    def campaign(mode, unload):
        spec = CampaignSpec(embryos=100, stage="mixed", mode=mode, conditions="hil", seed=7, unload_held_force=unload)
        return run_campaign(spec)["embryos"]

    held, unloaded, position = campaign("hybrid", False), campaign("hybrid", True), campaign("position", False)
    tip = {k: np.array([e["tip_overshoot_um"] for e in v])
           for k, v in (("held", held), ("unloaded", unloaded), ("position", position))}
    # the held voltage that made the rupture force carries some needles past the target during the
    # lurch (at 1 ms the weight hands back in five samples); unloaded, hybrid's tip stays nearer the
    # target, and nearer than position mode's, resolved over the paired embryos
    assert paired_difference(list(tip["unloaded"]), list(tip["held"]))["verdict"] == "less"
    d = paired_difference(list(tip["unloaded"]), list(tip["position"]))
    assert d["verdict"] == "less" and d["ci"][1] < -0.1
    assert tip["unloaded"].max() < 0.5 * tip["held"].max()
    # the price: the voltage moves more a sample on the way out (still far less than position mode's)
    step = {k: max(e["max_voltage_step_v"] for e in v) for k, v in (("held", held), ("unloaded", unloaded),
                                                                    ("position", position))}
    assert step["held"] < step["unloaded"] < 0.5 * step["position"]
    rc, out, _ = _run(capsys, "puncture", "--embryos", "2", "--conditions", "hil", "--unload-held-force", "--json")
    assert rc == 0 and json.loads(out)["unload_held_force"] is True


# --- the weight laws on their own (Figs 8.4-8.5) --------------------------------------------------

@pytest.mark.parametrize("conditions", ["sim", "hil"])
def test_weight_law_84_meets_its_closed_forms_without_noise(conditions):
    from cellpuncture.reproduce.hybrid import weight_study

    st = weight_study(conditions=conditions, noise_n=0.0)
    s, dt = PunctureSettings(), st["dt_s"]
    w = st["laws"]["hybrid"]
    # on a ramp of slope r the integral of kf (fe - fp2f) reaches rho after sqrt(2 rho / (kf r))
    # (measured at 0.99)
    assert w["engaged_after_s"] == pytest.approx(np.sqrt(2.0 * 0.99 / (s.weight_gain * 0.1)), abs=2 * dt)
    # after the tear: at 1 until the falling force passes the threshold, then kf fp2f a second
    drop = 0.5e-3 * (1.0 - s.switch_force_n / 0.092)
    assert w["released_after_s"] == pytest.approx(drop + 1.0 / (s.weight_gain * s.switch_force_n), abs=2 * dt)
    assert w["max_step"] == pytest.approx(s.weight_gain * s.switch_force_n * dt, rel=0.05)  # the way back
    # the fixed-rate blend takes 1 / rate (to 0.99: 0.99 / rate); the hard switch one sample
    b = st["laws"]["force"]
    assert b["engaged_after_s"] == pytest.approx(0.99 / s.blend_rate_per_s, abs=2 * dt)
    assert st["laws"]["hard-switch"]["engaged_after_s"] == 0.0
    assert all(v["false_engagements"] == 0 and v["crossings_of_half"] == 2 for v in st["laws"].values())


def test_weight_law_84_rides_out_noise_that_makes_the_hard_switch_chatter():
    from cellpuncture.reproduce.hybrid import weight_study

    st = weight_study(conditions="sim", noise_n=2e-3, seed=1)
    a, h = st["laws"]["hybrid"], st["laws"]["hard-switch"]
    assert st["noise_crossings"] > 50  # the reading crosses the threshold over and over
    assert a["false_engagements"] == 0 and a["crossings_of_half"] == 2 and a["max_rho_before_crossing"] < 0.1
    assert h["false_engagements"] > 10 and h["crossings_of_half"] > 50 and h["max_step"] == 1.0
    # the noise averages out in the integral: (8.4) engages as it would without noise, to a few ms
    assert a["engaged_after_s"] == pytest.approx(np.sqrt(2.0 / (PunctureSettings().weight_gain * 0.1)), abs=3e-3)
    with pytest.raises(ConfigError, match="noise_n"):
        weight_study(noise_n=-1.0)


def test_measure_helpers_on_synthetic_records():
    from cellpuncture.puncture.measure import largest_change, outcome_of, switch_windows

    done = [{"t_s": 0.1, "from": "approach", "to": "puncture", "reason": "contact"},
            {"t_s": 0.3, "from": "exit", "to": "done", "reason": "exited"}]
    assert outcome_of(done, 0.2) == "done" and outcome_of(done, -1.0) == "not_torn"
    astray = done[:1] + [{"t_s": 0.6, "from": "exit", "to": "done", "reason": "not_home"}]
    assert outcome_of(astray, 0.2) == "not_home"
    tripped = [{"t_s": 0.1, "from": "puncture", "to": "retract", "reason": "force_limit"},
               {"t_s": 0.2, "from": "retract", "to": "tripped", "reason": "home"}]
    assert outcome_of(tripped, -1.0) == "force_limit" and outcome_of([], -1.0) == "unfinished"
    # a change counts only between two samples both inside the window
    change = np.array([9.0, 1.0, 2.0, 9.0])
    w = np.array([False, True, True, True, False])
    assert largest_change(change, w) == 2.0 and largest_change(change, np.zeros(5, bool)) == 0.0
    # the hand-over windows: contact to weight 1, detection to weight 0, 5 samples either side
    t = np.arange(40) * 1e-3
    rho = np.zeros(40)
    rho[10:15] = np.linspace(0.2, 1.0, 5)
    rho[15:30] = 1.0
    rho[30:33] = [0.6, 0.3, 0.0]
    w_in, w_out = switch_windows(t, rho, t[10], t[30])
    assert np.flatnonzero(w_in).tolist() == list(range(5, 20))
    assert np.flatnonzero(w_out).tolist() == list(range(25, 38))


# --- embryo files ----------------------------------------------------------------------------------

def test_embryo_file_round_trips_and_reproduces_the_built_in_campaign(tmp_path):
    from cellpuncture.plant.contact import DEFAULT_EMBRYOS, load_embryo_model

    f = tmp_path / "embryos.toml"
    f.write_text(DEFAULT_EMBRYOS.to_toml())
    m = load_embryo_model(f)
    assert m.stages == DEFAULT_EMBRYOS.stages and dataclasses.replace(m, source="built-in") == DEFAULT_EMBRYOS
    a = run_campaign(CampaignSpec(embryos=4, stage="mixed", seed=3))["summary"]
    b = run_campaign(CampaignSpec(embryos=4, stage="mixed", seed=3, embryo_file=str(f)))["summary"]
    assert b.pop("embryo_file") == str(f) and a.pop("embryo_file") is None and a == b


def test_an_embryo_file_with_its_own_stage(tmp_path):
    from cellpuncture.plant.contact import load_embryo_model

    f = tmp_path / "line.toml"
    f.write_text("[stage.my-line]\nrupture_force_mN = 60\nstiffness_n_per_mm = 1.5\n"
                 "[stage.gastrula]\nrupture_force_mN = 80\n[variation]\nrupture_cv = 0.0\nstiffness_cv = 0.0\n")
    m = load_embryo_model(f)
    assert list(m.stages) == ["my-line", "gastrula"]
    assert m.stages["my-line"] == (0.06, 1500.0, 0.3) and m.stages["gastrula"] == (0.08, 2500.0, 0.3)
    res = run_campaign(CampaignSpec(embryos=2, stage="my-line", seed=1, embryo_file=str(f)))
    assert res["summary"]["success_rate"] == 1.0
    for r in res["results"]:  # no spread: every embryo tears at the file's 60 mN, near 40 um deep
        assert r.metrics["peak_force_n"] == pytest.approx(0.06, abs=1e-5)
        v = r.metrics["speed_at_rupture_m_per_s"]
        assert r.metrics["deformation_m"] == pytest.approx((0.06 - 0.3 * v) / 1500.0, abs=v * 1e-5 + 1e-12)
    with pytest.raises(ConfigError, match="stage 'blastula' is unknown"):
        CampaignSpec(stage="blastula", embryo_file=str(f)).validate()


def test_an_embryo_beyond_the_stroke_is_flagged_and_fails_safe(tmp_path):
    from cellpuncture.plant.contact import load_embryo_model
    from cellpuncture.puncture.stroke import stroke_budget

    f = tmp_path / "tough.toml"
    f.write_text("[stage.tough]\nrupture_force_mN = 140\nstiffness_n_per_mm = 1.0\n")
    tough = load_embryo_model(f).embryo("tough")
    b = stroke_budget(tough)
    assert not b["fits"] and b["stroke_needed_um"] > b["stroke_um"]
    assert stroke_budget(GASTRULA)["fits"]
    r = puncture_one(tough)
    assert r.outcome not in ("done", "unfinished") and [e["to"] for e in r.events][-2:] == ["retract", "tripped"]
    assert abs(r.run["x"][-1] - PunctureSettings().x_start_m) < 1e-6  # back home


@pytest.mark.parametrize("text,needle", [
    ("[stage.x]\nstiffness_n_per_mm = 2\n", "[stage.x] needs rupture_force_mN"),
    ("[stage.gastrula]\nrupture_force_mN = -3\n", "[stage.gastrula] rupture_force_mN = -3 is out of range"),
    ("[stage.gastrula]\nforce = 3\n", "unknown key 'force' in [stage.gastrula]"),
    ("[stages]\n", "unknown table [stages]"),
    ("[stage.mixed]\nrupture_force_mN = 50\nstiffness_n_per_mm = 2\n", "'mixed' is reserved"),
    ("[variation]\nrupture_cv = 2\n", "[variation] rupture_cv = 2 is out of range"),
    ("[common]\nsurface_um = 'far'\n", "[common] surface_um = 'far' has the wrong type"),
])
def test_embryo_file_errors(tmp_path, capsys, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    rc, out, err = _run(capsys, "puncture", "--embryos", "2", "--embryo-file", str(f))
    assert rc == 2 and needle in err and err.count("\n") == 1 and out == ""


def test_embryos_cli(capsys, tmp_path):
    rc, out, _ = _run(capsys, "embryos", "--json")
    obj = json.loads(out)
    assert rc == 0 and [r["stage"] for r in obj["stages"]] == list(STAGES) and all(r["fits"] for r in obj["stages"])
    rc, out, _ = _run(capsys, "embryos", "--template")
    f = tmp_path / "t.toml"
    f.write_text(out)
    rc, out, _ = _run(capsys, "embryos", "--embryo-file", str(f))
    assert rc == 0 and "prehatching" in out and "fits" in out
    rc, out, err = _run(capsys, "embryos", "--embryo-file", str(tmp_path / "none.toml"))
    assert rc == 2 and "does not exist" in err


def test_embryos_cli_on_a_lab_s_own_stage(capsys, tmp_path):
    """``embryos --plant``: a stage of half the book's d strokes d v_max less its hysteresis at 0 V, 56 um,
    and no stage's embryo fits it (each needs 82-86 um); a campaign on it is refused before any embryo: the
    default travel limit, 112 um, could never trip on it, and the message says which option to give."""
    from cellpuncture.core.config import resolve_plant

    f = tmp_path / "short.toml"
    f.write_text("[plant]\nd_m_per_v = 4.9e-7\n")
    rc, out, _ = _run(capsys, "embryos", "--plant", str(f), "--json")
    obj = json.loads(out)
    cfg = resolve_plant(str(f))
    have = (cfg.stage.d_m_per_v * cfg.amplifier.v_max - cfg.stage.hysteresis_bound_m) * 1e6
    assert rc == 0 and obj["plant"] == str(f) and 50 < have < 60
    assert all(r["stroke_um"] == pytest.approx(have, rel=1e-12) and not r["fits"] for r in obj["stages"])
    assert all(80 < r["stroke_needed_um"] < 90 for r in obj["stages"])
    rc, out, err = _run(capsys, "puncture", "--embryos", "2", "--plant", str(f))
    stroke = cfg.stroke_m * 1e6
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert (f"--travel-limit-um's default, 112 um, is out of range (valid: 10 < value <= {stroke:.6g} um, beyond the "
            f"needle's start, within the stroke): give --travel-limit-um") in err


def test_a_force_sensor_out_of_range_is_refused():
    """A NaN rated range would switch the sensor-fault check off (the reading is never beyond it), a zero
    conversion rate would divide by zero: each field is checked, naming itself, its value and its unit."""
    for kw, needle in ((dict(range_n=float("nan")),
                        r"force sensor range_n = nan is out of range \(valid: 0 < value <= 10 N\)"),
                       (dict(adc_rate_hz=0.0), r"adc_rate_hz = 0.0 is out of range \(valid: 0 < value <= 1e\+06 Hz\)"),
                       (dict(needle_mass_kg=-1.0),
                        r"needle_mass_kg = -1.0 is out of range \(valid: 0 < value <= 1 kg\)"),
                       (dict(noise_v=float("inf")), r"noise_v = inf is out of range \(valid: 0 <= value <= 1 V\)"),
                       (dict(adc_bits=4), r"adc_bits = 4 is out of range \(valid: integer 8\.\.32\)")):
        with pytest.raises(ConfigError, match=needle):
            ForceSensorParams(**kw)
    assert ForceSensorParams(imbalance_v=-2e-4, adc_rate_hz=640.0).adc_rate_hz == 640.0


def test_fault_arrays_shorter_than_the_run_inject_nothing_after_their_end():
    """The compiled loop reads one flag a step: a short array is padded (no fault after it) rather than read
    past its end, a 2-D one refused; the trip still comes where the array puts it."""
    late = np.zeros(1000)
    late[900] = 1.0  # 1000 steps of a 20000-step run
    assert _trip(puncture_one(GASTRULA, late=late), "watchdog") == pytest.approx(0.09, abs=1e-4)
    assert puncture_one(GASTRULA, late=np.zeros(10), force_fault=np.zeros(10)).outcome == "done"
    with pytest.raises(ConfigError, match=r"force_fault has shape \(2, 5\) \(valid: one value per step"):
        puncture_one(GASTRULA, force_fault=np.zeros((2, 5)))
    for kw, needle in ((dict(max_s=0.0), "max_s = 0.0 s is out of range"), (dict(max_s=float("nan")), "max_s = nan"),
                       (dict(move_s=-1.0), "move_s = -1.0 s is out of range"), (dict(seed=-1), "--seed = -1")):
        with pytest.raises(ConfigError, match=needle):
            puncture_one(GASTRULA, **kw)
