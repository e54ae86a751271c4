"""The oracle's way out after the tear (puncture/oracle.py): exact replays and witnessed bounds."""

import dataclasses
import json

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.contact import embryo
from cellpuncture.puncture.campaign import CampaignSpec, puncture_one, run_campaign
from cellpuncture.puncture.oracle import Replay, best_way_out
from cellpuncture.puncture.supervisor import PunctureSettings

# embryo 0 of the mixed row of seed 7 under `hil`: hybrid steps the voltage by 5.9 V a 1 ms sample
# on the way out, position mode's tip passes the target by 0.93 um
SPEC = CampaignSpec(embryos=1, stage="mixed", mode="hybrid", conditions="hil", seed=7)


@pytest.fixture(scope="module")
def row():
    hyb = run_campaign(SPEC)["results"][0]
    pos = run_campaign(CampaignSpec(embryos=1, stage="mixed", mode="position", conditions="hil", seed=7))["results"][0]
    return hyb, pos, best_way_out(SPEC, 0, step_bound_v=0.5, result=hyb)


def _figures(rp, command, n_move, n):
    y, x = rp(command, n, quantize=True)
    step = np.max(np.abs(np.diff(np.concatenate([[rp.u_before[-1]], command]))))
    return step, max(0.0, y.max() - rp.target), np.max(np.abs(x[n_move:] - rp.target))


def test_a_replay_of_the_puncture_own_command_is_the_puncture(row):
    hyb, _, _ = row
    rp = Replay(SPEC, 0, hyb)
    n = rp.own.size - 1
    y, x = rp(rp.own, n, quantize=True)
    # open loop, the sensors' noise never reaches the plant: the same plant, to the last bit
    assert np.array_equal(y, hyb.run["y_tip"][rp.kd:rp.kd + n])
    assert np.array_equal(x, hyb.run["x"][rp.kd:rp.kd + n])


def test_the_oracle_way_out_meets_its_step_bound_nearer_the_target_than_position_mode(row):
    hyb, pos, w = row
    s = PunctureSettings()
    n_move, n = w.command_v.size, w.tip_m.size
    assert n_move == round(s.position_time_s / 1e-3) and n == n_move + round(2 * s.settle_time_s / 1e-3)
    # the figures are the replay's: a fresh replay of the command found gives them again
    step, tip, settle = _figures(Replay(SPEC, 0, hyb), w.command_v, n_move, n)
    assert (step, tip, settle) == pytest.approx((w.largest_step_v, w.tip_overshoot_m, w.settle_error_m), abs=1e-12)
    assert w.feasible and step <= 0.5 + 1e-3 and settle <= s.settle_tol_m
    assert np.all((w.command_v >= 0.0) & (w.command_v <= 120.0))
    # a witness that the way out need not step on this embryo: at most 0.5 V a 1 ms sample (the
    # size of the way in's), with the tip nearer the target than position mode's and the stage on
    # target by the positioning time, where hybrid's own controllers step by 5.9 V
    assert w.own_step_v == pytest.approx(hyb.metrics["max_voltage_step_v"], abs=1e-9) and w.own_step_v > 5.0
    assert tip < 0.5 * pos.metrics["tip_overshoot_m"]
    assert pos.metrics["tip_overshoot_m"] > 0.8e-6


def test_the_least_step_for_position_mode_tip_is_below_the_modes_own(row):
    hyb, pos, _ = row
    w = best_way_out(SPEC, 0, tip_bound_m=pos.metrics["tip_overshoot_m"], result=hyb)
    assert w.problem == "least_step" and w.feasible
    assert w.tip_overshoot_m <= pos.metrics["tip_overshoot_m"] + 1e-9
    assert w.largest_step_v < 0.1 * min(hyb.metrics["max_voltage_step_v"], pos.metrics["max_voltage_step_v"])


def test_from_the_tear_the_oracle_is_free_earlier_and_does_at_least_as_well(row):
    hyb, _, w = row
    t = best_way_out(SPEC, 0, step_bound_v=0.5, result=hyb, start="tear")
    # free from the first sample at or after the tear: one or two samples before the detection
    assert t.start == "tear" and hyb.run.torn_at_s <= t.start_s < w.start_s
    assert hyb.run.torn_at_s > t.start_s - 1e-3
    assert t.feasible and t.largest_step_v <= 0.5 + 1e-3
    # a search with more freedom, started from the same hold: no worse here (a local optimum)
    assert t.tip_overshoot_m <= w.tip_overshoot_m + 5e-9


def test_at_a_tenth_of_a_millisecond_the_oracle_way_out_is_piecewise_linear_and_removes_the_ring():
    spec = CampaignSpec(embryos=1, stage="mixed", mode="hybrid", conditions="sim", seed=7)
    hyb = run_campaign(spec)["results"][0]
    w = best_way_out(spec, 0, step_bound_v=0.076, result=hyb)
    # knots every 1 ms: ten equal steps a segment, each at most 0.076 V (0.76 V a millisecond)
    seg = np.diff(np.concatenate([[w.command_v[0] - (w.command_v[1] - w.command_v[0])], w.command_v]))
    assert np.allclose(seg.reshape(-1, 10)[:, 1:], seg.reshape(-1, 10)[:, 1:2], atol=1e-9)
    assert w.feasible and w.largest_step_v <= 0.076 + 1e-9
    # the stage's 105 Hz ring after the release is what carries hybrid's tip past the target in
    # `sim` (README); the oracle's command leaves the tip within a tenth of it
    assert hyb.metrics["tip_overshoot_m"] > 1e-6 and w.tip_overshoot_m < 0.1 * hyb.metrics["tip_overshoot_m"]


@pytest.mark.parametrize("kwargs,needle", [
    ({}, "exactly one"),
    ({"step_bound_v": 0.5, "tip_bound_m": 1e-6}, "exactly one"),
    ({"step_bound_v": 0.0}, "step bound = 0.0 V is out of range"),
    ({"tip_bound_m": -1e-6}, "tip bound = -1e-06 m is out of range"),
    ({"step_bound_v": 0.5, "knot_s": 0.0}, "knot spacing = 0.0 s is out of range"),
    ({"step_bound_v": 0.5, "start": "now"}, "--from = 'now' is not valid"),
])
def test_best_way_out_rejects_bad_bounds(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        best_way_out(SPEC, 0, **kwargs)


def test_best_way_out_names_a_puncture_with_no_rupture():
    with pytest.raises(ConfigError, match="embryo index = 3 is out of range"):
        best_way_out(SPEC, 3, step_bound_v=0.5)
    tough = puncture_one(embryo("gastrula", rupture_force_n=1.0), settings=PunctureSettings(force_limit_n=0.06))
    with pytest.raises(ConfigError, match="no rupture was detected"):
        best_way_out(SPEC, 0, step_bound_v=0.5, result=tough)


def test_way_out_cli(capsys, tmp_path, row):
    _, _, w = row
    assert main(["way-out", "--embryos", "1", "--seed", "7", "--json", "--out", str(tmp_path)]) == 0
    res = json.loads(capsys.readouterr().out)
    r = res["rows"][0]
    assert r["oracle_tip_um"] == pytest.approx(w.tip_overshoot_m * 1e6, abs=1e-9) and r["oracle_tip_feasible"]
    s = res["summary"]
    assert s["embryos"] == 1 and s["oracle_at_most_as_far"] == 1 and s["step_bound_v"] == 0.5
    assert s["mean_position_tip_um"] > s["mean_oracle_tip_um"]
    assert (tmp_path / "way_out.csv").read_text().startswith("embryo,")
    assert (tmp_path / "way_out.png").stat().st_size > 1000


@pytest.mark.parametrize("argv,needle", [
    (["--step-v", "0"], "--step-v = 0.0 is out of range"),
    (["--against", "nope"], "--against = 'nope' is not valid"),
    (["--mode", "nope"], "--mode = 'nope' is not valid"),
    (["--embryos", "0"], "--embryos = 0 is out of range"),
    (["--from", "now"], "--from = 'now' is not valid"),
])
def test_way_out_cli_errors(capsys, argv, needle):
    assert main(["way-out", *argv]) != 0
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


# --- the LQ way out (control/way_out.py) --------------------------------------------------------

def _lq(dt=1e-4, delay=0, **kw):
    from cellpuncture.control import way_out as W
    from cellpuncture.plant.catalogue import DEFAULT_PLANT, get_plant
    from cellpuncture.plant.sensors import ForceSensorParams
    st, sn = get_plant(DEFAULT_PLANT).stage, ForceSensorParams()
    return W, W.lq_way_out_params(st.mass_kg, st.damping_ns_per_m, st.stiffness_n_per_m, st.d_m_per_v,
                                  sn.stiffness_n_per_m, sn.damping_ns_per_m, sn.needle_mass_kg, dt, delay,
                                  step_scale_v=250.0 * dt, **kw)


@pytest.mark.parametrize("dt,delay", [(1e-4, 0), (1e-3, 1)])
def test_lq_way_out_observer_and_regulator_are_stable(dt, delay):
    W, lp = _lq(dt, delay)
    a = lp[W.L_A:W.L_B].reshape(W.NX, W.NX)
    b, gain, k = lp[W.L_B:W.L_L], lp[W.L_L:W.L_K], lp[W.L_K:W.L_DUMAX]
    c = np.zeros(W.NX)
    c[int(lp[W.L_H])] = 1.0
    assert int(lp[W.L_H]) == (5 if delay else 0)
    # the observer's error, corrected then predicted: e <- A (I - L c) e
    assert np.max(np.abs(np.linalg.eigvals(a @ (np.eye(W.NX) - np.outer(gain, c))))) < 1.0
    # the regulator on (x, x', q, q', u) with du = -K z: the open loop has the flexure's lightly damped pair
    az = np.zeros((5, 5))
    az[:4, :4], az[:4, 4], az[4, 4] = a[:4, :4], b[:4], 1.0
    bz = np.concatenate([b[:4], [1.0]])
    assert np.max(np.abs(np.linalg.eigvals(az))) >= 1.0 - 1e-9
    assert np.max(np.abs(np.linalg.eigvals(az - np.outer(bz, k)))) < 1.0


def test_lq_way_out_kernels_are_the_observer_and_the_law_they_describe():
    W, lp = _lq()
    ls = np.zeros(W.N_STATE)
    st_d, st_ke, ks = lp[W.L_D], lp[W.L_KE], lp[W.L_KS]
    W.lq_way_out_start(lp, ls, 60e-6, 1e-3, 0.02, 0.09, 80.0)
    # the needle's deflection from the flexure's reading; the offset balances the released load
    assert ls[2] == pytest.approx(60e-6 - 0.02 / ks) and ls[6] == 80.0
    assert st_ke * (st_d * (80.0 + ls[4]) - 60e-6) == pytest.approx(0.09)
    a = lp[W.L_A:W.L_B].reshape(W.NX, W.NX)
    xi = ls[:W.NX].copy()
    xi += lp[W.L_L:W.L_K] * (60.2e-6 - xi[0])
    z = np.array([xi[0] - 70e-6, xi[1] - 1e-4, xi[2] - 70e-6, xi[3] - 1e-4, 80.0 - (70e-6 / st_d - xi[4])])
    u = 80.0 - lp[W.L_K:W.L_DUMAX] @ z
    u_k = W.lq_way_out_step(lp, ls, 60.2e-6, 70e-6, 1e-4, 0.0, 120.0)
    assert u_k == pytest.approx(u, rel=1e-12)
    assert np.allclose(ls[:W.NX], a @ xi + lp[W.L_B:W.L_L] * u, rtol=1e-12, atol=1e-18)
    # within the amplifier's range whatever the error
    assert W.lq_way_out_step(lp, ls, 0.0, 110e-6, 0.0, 0.0, 120.0) <= 120.0
    assert lp[W.L_DUMAX] == np.inf  # no slew limit unless asked for


def test_the_lq_way_out_slew_limit_bounds_each_change_and_the_observer_predicts_with_it():
    W, free = _lq()
    _, lp = _lq(max_step_v=0.05)
    assert lp[W.L_DUMAX] == 0.05 and np.array_equal(lp[:W.L_DUMAX], free[:W.L_DUMAX])
    a, b = lp[W.L_A:W.L_B].reshape(W.NX, W.NX), lp[W.L_B:W.L_L]
    ls, ls_free = np.zeros(W.N_STATE), np.zeros(W.N_STATE)
    for s in (ls, ls_free):
        W.lq_way_out_start(lp, s, 60e-6, 1e-3, 0.02, 0.09, 80.0)
    # far from its reference the free law moves by ten times the limit; the limited one by exactly its step,
    # either way, and its observer predicts with the command it gave
    for xr, sign in ((90e-6, 1.0), (30e-6, -1.0)):
        u0 = ls[6]
        xi = ls[:W.NX] + lp[W.L_L:W.L_K] * (60e-6 - ls[0])
        u = W.lq_way_out_step(lp, ls, 60e-6, xr, 0.0, 0.0, 120.0)
        assert u == pytest.approx(u0 + sign * 0.05, abs=1e-12)
        assert np.allclose(ls[:W.NX], a @ xi + b * u, rtol=1e-12, atol=1e-18)
    u_free = W.lq_way_out_step(free, ls_free, 60e-6, 90e-6, 0.0, 0.0, 120.0)
    assert abs(u_free - 80.0) > 10 * 0.05
    with pytest.raises(ConfigError, match="max_step_v = 0.0 is out of range"):
        _lq(max_step_v=0.0)
    with pytest.raises(ConfigError, match=r"way_out_slew_v_per_s = -1.0 V/s is out of range"):
        PunctureSettings(way_out="lq", way_out_slew_v_per_s=-1.0)
    # another way out takes the limit too (a clamp from the detection until on target), at a 1 ms step only
    from cellpuncture.plant.contact import embryo
    from cellpuncture.puncture.campaign import prepare_puncture
    from cellpuncture.puncture.supervisor import P_OSLEW
    blend = PunctureSettings(way_out_slew_v_per_s=1000.0)
    assert prepare_puncture(embryo("gastrula"), blend, conditions="hil").sp[P_OSLEW] == 1000.0
    assert prepare_puncture(embryo("gastrula"), PunctureSettings(), conditions="hil").sp[P_OSLEW] == 0.0
    with pytest.raises(ConfigError, match="limits way_out 'blend' only at a step of 1 ms or longer"):
        prepare_puncture(embryo("gastrula"), blend, conditions="sim")


def test_lq_way_out_rejects_what_it_cannot_model():
    from cellpuncture.control import way_out as W
    with pytest.raises(ConfigError, match="delay = 2 samples is not supported"):
        W.lq_way_out_params(0.02, 1.0, 1e7, 1e-6, 1e4, 0.1, 2e-3, 1e-3, 2)
    with pytest.raises(ConfigError, match="step_scale_v = 0.0 is out of range"):
        W.lq_way_out_params(0.02, 1.0, 1e7, 1e-6, 1e4, 0.1, 2e-3, 1e-3, 1, step_scale_v=0.0)
    with pytest.raises(ConfigError, match="way_out 'nope' is not one of blend, lq"):
        PunctureSettings(way_out="nope")


@pytest.fixture(scope="module")
def lq_rows():
    out = {}
    for cond in ("sim", "hil"):
        spec = CampaignSpec(embryos=100, stage="mixed", mode="hybrid", conditions=cond, seed=7)
        out[cond] = {w: run_campaign(dataclasses.replace(spec, way_out=w)) for w in ("lq", "blend")}
        out[cond]["position"] = run_campaign(dataclasses.replace(spec, mode="position"))
        out[cond]["slew"] = run_campaign(dataclasses.replace(spec, way_out="lq", way_out_slew_v_per_s=SLEW[cond]))
    return out


# the slew limits measured (README): 0.7 V a 0.1 ms sample, 2 V a 1 ms one
SLEW = {"sim": 7000.0, "hil": 2000.0}


@pytest.mark.parametrize("cond", ["sim", "hil"])
def test_the_lq_way_out_steps_less_and_overshoots_no_more_than_position_mode(lq_rows, cond):
    from cellpuncture.puncture.compare import paired_difference
    r = lq_rows[cond]
    col = {k: [e for e in v["embryos"]] for k, v in r.items()}

    def figs(k, key):
        return [e[key] for e in col[k]]

    lq, blend, pos = r["lq"]["summary"], r["blend"]["summary"], r["position"]["summary"]
    # no embryo lost that another way out keeps, every puncture on target, the same tear
    assert lq["success_rate"] == 1.0 and lq["survival_rate"] >= pos["survival_rate"]
    assert lq["mean_deformation_um"] == pytest.approx(blend["mean_deformation_um"], abs=1e-9)
    # the whole way out, from the detection until on target: a fraction of the book's hand-back's
    # and of position mode's steps (sim: 1.21 against 4.4 and 24 V a 0.1 ms sample; hil: 4.5
    # against 6.9 and 31 V a 1 ms sample)
    assert lq["max_way_out_voltage_step_V"] < (0.3 if cond == "sim" else 0.7) * blend["max_way_out_voltage_step_V"]
    assert lq["max_way_out_voltage_step_V"] < 0.2 * pos["max_way_out_voltage_step_V"]
    # the stage's and the tip's overshoot resolved below position mode's (the tip: 0.55 against 1.59
    # um in sim, 0.22 against 0.61 in hil; with the plan from where the released stage would come to
    # rest, until stop 34, 1.02 and 0.63, the latter not resolved from position mode's)
    st = paired_difference(figs("lq", "overshoot_um"), figs("position", "overshoot_um"))
    tip = paired_difference(figs("lq", "tip_overshoot_um"), figs("position", "tip_overshoot_um"))
    assert st["verdict"] == "less"
    assert tip["verdict"] == "less"
    # and the cycle shorter: on target sooner
    assert lq["mean_cycle_s"] < min(blend["mean_cycle_s"], pos["mean_cycle_s"])
    # the switch in is the book's, unchanged
    assert lq["max_switch_force_step_mN"] == pytest.approx(blend["max_switch_force_step_mN"], abs=1e-9)


@pytest.mark.parametrize("cond", ["sim", "hil"])
def test_the_slew_limited_lq_way_out_keeps_its_overshoots_within_its_limit(lq_rows, cond):
    from cellpuncture.puncture.compare import paired_difference
    r = lq_rows[cond]
    slew, free, pos = (r[k]["summary"] for k in ("slew", "lq", "position"))
    limit = SLEW[cond] * (1e-4 if cond == "sim" else 1e-3)
    lsb = 0.0 if cond == "sim" else 10.0 / 2 ** 16 * 12.0  # the DAC's step at the amplifier
    # the whole way out within the limit (the DAC rounds), where the free law steps by 0.94 / 4.5 V
    assert slew["max_way_out_voltage_step_V"] <= limit + lsb + 1e-12
    assert free["max_way_out_voltage_step_V"] > 1.3 * limit
    assert slew["way_out_slew_V_per_s"] == SLEW[cond] and free["way_out_slew_V_per_s"] is None
    # in sim, from the detection on, below the way in's largest change over the row (embryo by embryo,
    # below its own on about half of them: the medians are 0.53 and 0.51 V a sample); but not from the
    # tear on: in the tear's samples before the detection the force law pushes by 1.64 V (see
    # test_with_both_laws_slew_limited_the_voltage_never_steps_in_sim)
    if cond == "sim":
        way_in = max(x.metrics["switch_in_voltage_step_v"] for x in r["slew"]["results"])
        assert slew["max_way_out_voltage_step_V"] < way_in
        assert slew["max_way_in_voltage_step_V"] == pytest.approx(way_in, abs=1e-9)
        assert slew["max_after_tear_voltage_step_V"] > 2.0 * way_in
    # at that price no embryo more lost, the stage's overshoot below position mode's, the tip's
    # below it in sim and not resolved from it in hil (as the free law's)
    assert slew["success_rate"] == 1.0 and slew["survival_rate"] >= pos["survival_rate"]

    def figs(k, key):
        return [e[key] for e in r[k]["embryos"]]
    st = paired_difference(figs("slew", "overshoot_um"), figs("position", "overshoot_um"))
    tip = paired_difference(figs("slew", "tip_overshoot_um"), figs("position", "tip_overshoot_um"))
    assert st["verdict"] == "less"
    assert tip["verdict"] == ("less" if cond == "sim" else "not resolved")


def test_with_both_laws_slew_limited_the_voltage_never_steps_in_sim(lq_rows):
    """In ``sim`` the LQ way out's 7000 V/s alone leaves the force law's push in the tear's samples before
    the detection (1.64 V a 0.1 ms sample, twice the way in's largest); with the force law limited to
    the same 0.7 V a sample, no change from the tear until on target exceeds the largest of the whole way
    in (the task's start to the tear: 0.757 V), and the tip still passes the target by less than
    position mode's, resolved (0.66 against 1.59 um), with no embryo more lost: the issue's two targets
    met together at 0.1 ms."""
    from cellpuncture.puncture.compare import paired_difference

    r = lq_rows["sim"]
    spec = CampaignSpec(embryos=100, stage="mixed", mode="hybrid", conditions="sim", seed=7, way_out="lq",
                        way_out_slew_v_per_s=7000.0, force_slew_v_per_s=7000.0)
    both = run_campaign(spec)
    s, pos = both["summary"], r["position"]["summary"]
    assert s["max_after_tear_voltage_step_V"] <= s["max_way_in_voltage_step_V"]
    assert s["max_after_tear_voltage_step_V"] <= 0.7 + 1e-9 < s["max_way_in_voltage_step_V"] < 0.8
    assert pos["max_after_tear_voltage_step_V"] > 20.0 and pos["max_way_in_voltage_step_V"] < 0.8
    for e in both["embryos"]:  # each embryo's own figures, as the summary's
        assert e["after_tear_step_v"] <= s["max_after_tear_voltage_step_V"] and e["way_in_step_v"] > 0.0
    tip = paired_difference([e["tip_overshoot_um"] for e in both["embryos"]],
                            [e["tip_overshoot_um"] for e in r["position"]["embryos"]])
    assert tip["verdict"] == "less" and s["mean_tip_overshoot_um"] < 0.5 * pos["mean_tip_overshoot_um"]
    assert s["success_rate"] == 1.0 and s["survival_rate"] >= pos["survival_rate"]


@pytest.fixture(scope="module")
def never_steps():
    """The mixed row of seed 7 under `hil` with the LQ way out slew-limited to 0.5 V a 1 ms sample, without
    and with the force law slew-limited alike."""
    spec = CampaignSpec(embryos=100, stage="mixed", mode="hybrid", conditions="hil", seed=7, way_out="lq",
                        way_out_slew_v_per_s=500.0)
    return run_campaign(spec), run_campaign(dataclasses.replace(spec, force_slew_v_per_s=500.0))


def _largest_step(res, start="contact", end="on_target"):
    """The largest voltage change from the sample of ``start`` to that of ``end`` [V]."""
    from cellpuncture.puncture.measure import event_time

    t, u = res.run["t"], res.run["u"]
    k0 = int(np.searchsorted(t, event_time(res.events, start) - 1e-12))
    k1 = int(np.searchsorted(t, event_time(res.events, end) - 1e-12)) + 1
    return float(np.max(np.abs(np.diff(u[k0:k1]))))


def test_with_both_laws_slew_limited_the_voltage_never_steps_under_hil(never_steps):
    """With the LQ way out alone limited, the force law still pushes by 1.55 V in the tear's 1 ms sample
    (the reading falls before the detection); with its output limited too, no change from the contact
    until on target is larger than the largest of the way in (the contact until the weight is at 1) over
    the row: "the voltage never steps" met alone at 1 ms.  The price is the tip (README): deeper than
    position mode's, as the bound from the detection says it must be."""
    lq_only, both = never_steps
    lsb = 10.0 / 2 ** 16 * 12.0  # the DAC's step at the amplifier
    way_in = max(r.metrics["switch_in_voltage_step_v"] for r in both["results"])
    assert 0.5 < way_in < 0.55
    assert max(_largest_step(r) for r in lq_only["results"]) > 1.5
    steps = [_largest_step(r) for r in both["results"]]
    assert max(steps) <= way_in and max(_largest_step(r, "rupture") for r in both["results"]) <= 0.5 + lsb
    s = both["summary"]
    assert s["force_slew_V_per_s"] == 500.0 and lq_only["summary"]["force_slew_V_per_s"] is None
    assert s["success_rate"] == 1.0 and s["max_switch_voltage_step_V"] <= way_in
    # the summary's own measure says the same: from the tear on, no change above the whole way in's
    assert s["max_after_tear_voltage_step_V"] <= s["max_way_in_voltage_step_V"] == pytest.approx(way_in, abs=1e-9)
    assert lq_only["summary"]["max_after_tear_voltage_step_V"] > 1.5
    # each force law output within its limit, every sample (the log's u_f)
    for r in both["results"]:
        assert np.max(np.abs(np.diff(r.run["u_f"]))) <= 0.5 + 1e-9
    # the tear is the same (the limit does not bite on the force ramp): the same deformation to 1 nm
    assert s["mean_deformation_um"] == pytest.approx(lq_only["summary"]["mean_deformation_um"], abs=1e-3)


def test_a_force_slew_too_slow_for_the_ramp_never_tears_and_retracts():
    """At 100 V/s (0.1 V a 1 ms sample) the force law cannot follow the puncture's force ramp: no rupture
    within the watchdog's 0.5 s, and the supervisor retracts home."""
    r = puncture_one(embryo("gastrula"), settings=PunctureSettings(force_slew_v_per_s=100.0), conditions="hil")
    assert r.outcome == "no_rupture"
    assert [(e["to"], e["reason"]) for e in r.events][-2:] == [("retract", "no_rupture"), ("tripped", "home")]
    assert np.max(np.abs(np.diff(r.run["u_f"]))) <= 0.1 + 1e-9
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match=r"force_slew_v_per_s = .* V/s is out of range \(valid: 0 < slew < inf, "):
            PunctureSettings(force_slew_v_per_s=bad)
    assert main(["puncture", "--embryos", "2", "--force-slew", "0"]) == 2


def test_puncture_cli_way_out_reaches_the_supervisor(capsys):
    assert main(["puncture", "--embryos", "2", "--way-out", "lq", "--conditions", "hil", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["way_out"] == "lq" and s["max_way_out_voltage_step_V"] < 5.0
    assert main(["puncture", "--embryos", "2", "--way-out", "nope"]) != 0
    err = capsys.readouterr().err
    assert "--way-out = 'nope' is not valid (valid: blend, lq)" in err and "Traceback" not in err
    assert main(["puncture", "--embryos", "2", "--way-out", "lq", "--way-out-slew", "1000", "--conditions", "hil",
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["way_out_slew_V_per_s"] == 1000.0 and s["max_way_out_voltage_step_V"] <= 1.0 + 0.002
    for argv, msg in ((["--way-out-slew", "1000"], "--way-out-slew = 1000.0 V/s with --way-out blend is for a 1 ms "
                                                   "loop: at the 0.1 ms step it winds the position law up"),
                      (["--way-out", "lq", "--way-out-slew", "-5"], "--way-out-slew = -5.0 V/s is out of range "
                                                                    "(valid: 0 < slew < inf)")):
        assert main(["puncture", "--embryos", "2", *argv]) != 0
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err


def test_a_larger_rate_scale_brakes_the_lq_way_out_for_a_shallow_target_at_a_tenth_of_a_millisecond(capsys):
    """A 10 um target is nearer than where the released stage comes to rest on most embryos. The LQ
    way out at its default 250 V/s lets the release run; at 10^4 V/s (1 V a 0.1 ms sample for 1 um
    off the plan) it brakes, and overshoots less than position mode with steps of less than half its
    largest. At 1 ms (``hil``) the harder law does not: it overshoots more than twice as far as
    position mode (README)."""
    spec = CampaignSpec(embryos=20, stage="mixed", seed=3, target_depth_m=10e-6)
    gentle, hard, pos = (run_campaign(dataclasses.replace(spec, **kw))["summary"]
                         for kw in ({"way_out": "lq"}, {"way_out": "lq", "way_out_rate_v_per_s": 1e4},
                                    {"mode": "position"}))
    assert gentle["way_out_rate_V_per_s"] == 250.0 and hard["way_out_rate_V_per_s"] == 1e4
    assert pos["way_out_rate_V_per_s"] is None
    assert hard["success_rate"] == 1.0 and hard["survival_rate"] >= pos["survival_rate"] > gentle["survival_rate"]
    assert hard["mean_tip_overshoot_um"] < pos["mean_tip_overshoot_um"] < 0.25 * gentle["mean_tip_overshoot_um"]
    assert hard["max_way_out_voltage_step_V"] < 0.5 * pos["max_way_out_voltage_step_V"]
    hil = dataclasses.replace(spec, conditions="hil")
    hard_hil, pos_hil = (run_campaign(dataclasses.replace(hil, **kw))["summary"]
                         for kw in ({"way_out": "lq", "way_out_rate_v_per_s": 1e4}, {"mode": "position"}))
    assert hard_hil["mean_tip_overshoot_um"] > 2.0 * pos_hil["mean_tip_overshoot_um"]
    # from the CLI, and refused where it means nothing or is no scale
    argv = ["puncture", "--embryos", "2", "--stage", "mixed", "--seed", "3", "--target-depth-um", "10"]
    assert main([*argv, "--way-out", "lq", "--way-out-rate", "10000", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["way_out_rate_V_per_s"] == 1e4
    for bad, msg in ((["--way-out-rate", "10000"], "--way-out-rate = 10000.0 V/s is the LQ way out's cost (valid: "
                                                   "with --way-out lq, not 'blend')"),
                     (["--way-out", "lq", "--way-out-rate", "inf"], "--way-out-rate = inf V/s is out of range "
                                                                    "(valid: 0 < rate < inf)")):
        assert main([*argv, *bad]) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err
    with pytest.raises(ConfigError, match=r"are out of range \(valid: 0 < scale < inf\)"):
        PunctureSettings(way_out="lq", way_out_rate_scale_v_per_s=float("inf"))


def test_the_lq_way_outs_plan_starts_where_the_stage_is_and_beats_the_plan_from_rest(capsys):
    """The plan from where the stage is (the default) starts at the laser's reading at the detection; the
    plan from where the released stage would come to rest (``rest``, until stop 34) starts ahead of it by
    the load's worth on the mechanism, at most the target. On 30 ``hil`` embryos the first puts the tip
    nearer the target with about the same largest step; at a 10 um target in ``sim`` with a hard cost,
    far nearer."""
    from cellpuncture.puncture.campaign import puncture_of
    spec = CampaignSpec(embryos=30, stage="mixed", conditions="hil", seed=7, way_out="lq")
    rest = dataclasses.replace(spec, way_out_plan="rest")
    for sp, ahead in ((spec, False), (rest, True)):
        r = puncture_of(sp, 1)
        kd = int(np.argmax(r.run["stage"] >= 2))  # the detection's sample: the plan's start
        gap = r.run["xd"][kd] - r.run["y_meas"][kd]
        target = r.metrics["target_m"]
        if ahead:
            assert 5e-6 < gap and r.run["xd"][kd] <= target + 1e-12
        else:
            assert abs(gap) < 1e-12
    a, b = (run_campaign(s)["summary"] for s in (spec, rest))
    assert a["way_out_plan"] == "stage" and b["way_out_plan"] == "rest"
    assert a["success_rate"] == b["success_rate"] == 1.0
    assert a["mean_tip_overshoot_um"] < b["mean_tip_overshoot_um"] - 0.2
    # the largest step of the whole way out a little larger on these 30 (4.4 against 3.7 V; on 100,
    # 4.50 against 4.51)
    assert a["max_way_out_voltage_step_V"] < 1.25 * b["max_way_out_voltage_step_V"]
    shallow = CampaignSpec(embryos=20, stage="mixed", seed=3, target_depth_m=10e-6, way_out="lq",
                           way_out_rate_v_per_s=5000.0)
    a, b = (run_campaign(s)["summary"] for s in (shallow, dataclasses.replace(shallow, way_out_plan="rest")))
    assert a["mean_tip_overshoot_um"] < 0.25 * b["mean_tip_overshoot_um"]
    with pytest.raises(ConfigError, match="way_out_plan 'rest' is the LQ way out's, not way_out 'blend''s"):
        PunctureSettings(way_out_plan="rest")
    for argv, msg in ((["--way-out-plan", "rest"], "--way-out-plan = 'rest' is the LQ way out's plan (valid: with "
                                                   "--way-out lq, not 'blend')"),
                      (["--way-out", "lq", "--way-out-plan", "ahead"], "--way-out-plan = 'ahead' is not valid "
                                                                       "(valid: stage, rest)")):
        assert main(["puncture", "--embryos", "2", *argv]) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err


@pytest.mark.parametrize("fault", ["sensor_fault", "watchdog"])
def test_a_trip_while_the_lq_way_out_has_the_command_retracts_home(fault):
    s = PunctureSettings(way_out="lq")
    g = embryo("gastrula")
    ok = puncture_one(g, settings=s)
    det = next(e["t_s"] for e in ok.events if e["reason"] == "rupture")
    k = int(round((det + 0.01) / 1e-4))  # 10 ms into the LQ's positioning
    arr = np.zeros(20000)
    arr[k:] = 1.0
    r = puncture_one(g, settings=s, **({"force_fault": arr} if fault == "sensor_fault" else {"late": arr}))
    kinds = [e["reason"] for e in r.events]
    i = kinds.index(fault)
    assert r.events[i]["from"] == "positioning" and r.events[i]["to"] == "retract"
    assert r.events[i]["t_s"] == pytest.approx(k * 1e-4, abs=1e-9) and r.events[-1]["to"] == "tripped"
    assert r.run["x"][-1] == pytest.approx(s.x_start_m, abs=1e-6)
    assert np.all(r.run["u"] <= 120) and np.all(r.run["u"] >= 0)


@pytest.mark.slow
def test_a_slew_limited_hard_switch_brakes_a_shallow_target_at_1_ms_with_half_position_modes_steps(capsys):
    """At a 10 um target under ``hil`` (100 embryos of seed 7), the hard switch with its command limited to
    15 V a sample from the detection until on target: no change above 15 V where position mode's reach 32 V,
    the tip nearer the target than position mode's (0.46 against 0.92 um, the paired interval below 0), every
    embryo done and survival no lower; without the limit it steps by 36 V."""
    assert main(["puncture", "--embryos", "100", "--stage", "mixed", "--seed", "7", "--conditions", "hil",
                 "--target-depth-um", "10", "--mode", "hard-switch", "--way-out-slew", "15000", "--compare",
                 "position", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    mine, pos = d["summaries"]["hard-switch"], d["summaries"]["position"]
    assert mine["max_way_out_voltage_step_V"] <= 15.0 + 0.004 < 30.0 < pos["max_way_out_voltage_step_V"]  # (the DAC)
    tip = d["paired"]["position"]["tip_overshoot_um"]
    assert tip["verdict"] == "less" and tip["ci"][1] < 0.0, tip
    assert mine["outcomes"] == {"done": 100} and mine["survival_rate"] >= pos["survival_rate"]


def test_the_way_out_slew_limit_on_the_blend_holds_and_changes_nothing_before_the_detection():
    """Hybrid's blend at 1 ms with a 2 V a sample limit: each change from the detection until on target within
    it (the unlimited blend steps by 5 V there), and the command before the detection the unlimited one's."""
    from cellpuncture.plant.contact import embryo
    from cellpuncture.puncture.campaign import puncture_one
    from cellpuncture.puncture.measure import event_time

    free = puncture_one(embryo("gastrula"), settings=PunctureSettings(), conditions="hil", seed=3)
    lim = puncture_one(embryo("gastrula"), settings=PunctureSettings(way_out_slew_v_per_s=2000.0), conditions="hil",
                       seed=3)
    assert free.outcome == lim.outcome == "done"
    det, on = event_time(lim.events, "rupture"), event_time(lim.events, "on_target")
    t = lim.run["t"]
    k0, k1 = int(np.searchsorted(t, det - 1e-12)) - 1, int(np.searchsorted(t, on - 1e-12))
    assert np.max(np.abs(np.diff(lim.run["u"][k0:k1 + 1]))) <= 2.0 + 0.004  # (and the 16-bit DAC's 1.8 mV step)
    assert np.max(np.abs(np.diff(free.run["u"][k0:k1 + 1]))) > 4.0
    np.testing.assert_array_equal(lim.run["u"][:k0 + 1], free.run["u"][:k0 + 1])
