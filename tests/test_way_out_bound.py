"""What no command can do after the tear (puncture/bound.py): a bound from below, checked against
the loop, the Bouc-Wen jumps, the laws' own punctures and the oracle's witnesses."""

import json

import numpy as np
import pytest
from scipy.signal import StateSpace, dstep

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.piezo_stage import bouc_wen_jump
from cellpuncture.puncture.bound import _bound_for, bound_study, way_out_bound
from cellpuncture.puncture.campaign import CampaignSpec, run_campaign
from cellpuncture.puncture.oracle import TIP_SLACK_M, Replay, best_way_out

HIL = CampaignSpec(embryos=13, stage="mixed", mode="hybrid", conditions="hil", seed=7)
SIM = CampaignSpec(embryos=3, stage="mixed", mode="hybrid", conditions="sim", seed=7)


@pytest.fixture(scope="module")
def hil_rows():
    return run_campaign(HIL)["results"]


def test_the_linear_response_is_the_loops_own_and_time_invariant(hil_rows):
    r = hil_rows[9]
    b = _bound_for(HIL, 9, r)
    # a change at the detection's sample acts from the next one on
    assert b.g[0] == 0.0 and b.g[1] > 0.0
    # a step three samples later is the same response three samples later (the loop is time-invariant)
    rp = Replay(HIL, 9, r)
    su = rp.setup
    pk, ek = list(su.pk), list(su.ek)
    pk[8:11] = (0.0, 0.0, 0.0)
    ek[4], ek[5] = 0.0, 1.0
    import dataclasses
    rp.setup = dataclasses.replace(su, pk=tuple(pk), ek=tuple(ek))
    u0 = float(rp.u_before[-1])
    ya, _ = rp(np.array([u0]), b.g.size)
    yb, _ = rp(np.array([u0, u0, u0, u0 + 1.0]), b.g.size)
    assert np.allclose((yb - ya)[3:], b.g[:-3], rtol=0, atol=1e-6 * np.max(np.abs(b.g)))
    # and it is the continuous model's (the drag's term uses it): stage, flexure, needle, ZOH at 1 ms
    from cellpuncture.plant.catalogue import DEFAULT_PLANT, get_plant
    from cellpuncture.plant.sensors import ForceSensorParams
    st, sn = get_plant(DEFAULT_PLANT).stage, ForceSensorParams()
    m, c, ke, d = st.mass_kg, st.damping_ns_per_m, st.stiffness_n_per_m, st.d_m_per_v
    ks, cs, mn = sn.stiffness_n_per_m, sn.damping_ns_per_m, sn.needle_mass_kg
    a = np.array([[0, 1, 0, 0], [-(ke + ks) / m, -(c + cs) / m, ks / m, cs / m], [0, 0, 0, 1],
                  [ks / mn, cs / mn, -ks / mn, -cs / mn]])
    sys_d = StateSpace(a, [[0], [ke * d / m], [0], [0]], [[0, 0, 1, 0]], [[0]]).to_discrete(b.dt)
    _, (step,) = dstep(sys_d, n=b.g.size)
    assert np.max(np.abs(step[:, 0] - b.g)) < 0.02 * np.max(np.abs(b.g))


def test_the_fall_gain_bounds_every_bouc_wen_jump(hil_rows):
    b = _bound_for(HIL, 9, hil_rows[9])
    d, (xi1, xi2, xi3) = b.d, b.xi
    hmax = xi1 * d / (xi2 + xi3)
    rng = np.random.default_rng(3)
    for h, du in zip(rng.uniform(-hmax, hmax, 2000), rng.uniform(-3.0, 3.0, 2000)):
        hn = bouc_wen_jump(h, du, d, xi1, xi2, xi3)
        dw = d * du - (hn - h)
        # the drive moves the voltage's way, by at most d a volt
        assert dw * du >= 0.0 and abs(dw) <= d * abs(du) * (1 + 1e-12)
        if du < 0.0:
            # a fall by at most the fall gain where the jump ends (the lowest h along it)
            assert abs(dw) <= b.fall_gain(hn) * d * abs(du) * (1 + 1e-12)
    # saturated upwards after the approach: a first fall moves the drive by about 12 % of d
    assert b.h > 0.98 * hmax and 0.11 < b.fall_gain(b.h) < 0.13
    # the m-th change with steps of at most s: from any h above where m falls of s take it, a fall of
    # at most s moves the drive by at most the exact fall of s from there (between the gains where
    # that fall starts and ends: 13 % of d for the first, not the 15 % at its end)
    s = 0.5
    gains = b._gains(s)
    h_lo = b.h
    for m in range(6):
        h_next = bouc_wen_jump(h_lo, -s, d, xi1, xi2, xi3)
        assert b.fall_gain(h_lo) < gains[m] < b.fall_gain(h_next)
        for h, sigma in zip(rng.uniform(h_lo, hmax, 300), rng.uniform(0.0, s, 300)):
            dw = -d * sigma - (bouc_wen_jump(h, -sigma, d, xi1, xi2, xi3) - h)
            assert abs(dw) <= gains[m] * d * s * (1 + 1e-12)
        h_lo = h_next
    assert 0.13 < gains[0] < 0.14


@pytest.mark.parametrize("spec,i,s,j,tight", [(HIL, 9, 0.5, None, 0.99), (HIL, 12, 2.0, None, 0.99),
                                             (SIM, 1, 0.05, None, 0.999),
                                             # detected 0.45 ms after the tear, inside its 0.5 ms drop
                                             (HIL, 3, 0.5, 4, 0.97)])
def test_no_command_pulls_the_tip_back_further_than_the_bound_and_one_comes_near(spec, i, s, j, tight):
    r = run_campaign(spec)["results"][i] if spec is SIM else run_campaign(HIL)["results"][i]
    b = _bound_for(spec, i, r)
    rp = Replay(spec, i, r)
    pull, _ = b.pull_back(s)
    if j is None:  # where the bound is decided
        j = int(np.argmax((b.y_free - pull)[:b.inside(s)]))
    # the command that pulls hardest at sample j: down where the response is positive, up where not
    du = np.where(b.g[j - np.arange(j)] > 0.0, -s, s)
    y, _ = rp(float(rp.u_before[-1]) + np.cumsum(du), b.g.size, quantize=True)
    pulled = b.y_free[j] - y[j]
    assert pulled <= pull[j]
    assert pulled >= tight * pull[j]


def test_from_the_tear_the_target_moves_with_the_command_and_the_bound_holds(hil_rows):
    """Free from the tear, the target is where the command has put the stage at the detection, plus
    the depth: the command that pulls hardest at the sample that decides the bound realizes at
    least the bound there and most of its pull (90 %); with the detection at the tear's own sample the
    stage cannot have moved yet, and the bound is the closed form's with that fixed target."""
    r = hil_rows[12]
    b = _bound_for(HIL, 12, r, "tear")
    assert b.k_det == 1  # detected one sample after the tear's
    s = 0.5
    tip, _ = b.tip_lower_bound(s)
    kd = b.k_det
    least, resp, forces = b.moving(s, kd)
    j = kd + int(np.argmax(least[kd:b.inside(s)]))
    assert least[j] == pytest.approx(tip, abs=1e-12)
    du = np.where(resp[j, :j] > 0.0, -s, np.where(resp[j, :j] < 0.0, s, 0.0))
    rp = Replay(HIL, 12, r, "tear")
    y, x = rp(float(rp.u_before[-1]) + np.cumsum(du), b.g.size, quantize=True)
    realized = y[j] - x[kd] - b.depth
    assert realized >= least[j]
    free = b.y_free[j] - b.x_free[kd] - b.depth
    assert free - realized >= 0.87 * (free - least[j])  # 90 %
    # the target moves: the same command measured against the puncture's own target would not be this
    assert abs((x[kd] + b.depth) - b.target) > 0.05e-6
    # detected at the tear's own sample: no change has reached the stage, the target is fixed
    pull, _ = b.pull_back(s)
    at_tear, _, _ = b.moving(s, 0)
    assert np.allclose(at_tear, b.y_free - pull - (b.x_free[0] + b.depth), rtol=0, atol=1e-15)


NEVER_STEPS = {"way_out": "lq", "way_out_slew_v_per_s": 500.0, "force_slew_v_per_s": 500.0}


@pytest.mark.parametrize("cond,kw,start", [("hil", {"way_out": "lq", "way_out_slew_v_per_s": 2000.0}, "detection"),
                                           ("hil", {}, "detection"), ("hil", {}, "tear"),
                                           ("hil", NEVER_STEPS, "detection"), ("hil", NEVER_STEPS, "tear"),
                                           ("sim", {"way_out": "lq", "way_out_slew_v_per_s": 7000.0}, "detection")])
def test_every_puncture_goes_at_least_as_deep_as_the_bound_at_its_own_steps(cond, kw, start):
    """From the detection, and from the tear (the force law's own reaction to the falling reading, before
    the detection, among the command's free samples)."""
    spec = CampaignSpec(embryos=30, stage="mixed", conditions=cond, seed=7, **kw)
    res = run_campaign(spec)["results"]
    for i, r in enumerate(res):
        b = _bound_for(spec, i, r, start)
        k = int(np.searchsorted(r.run["t"], b.t0 - 1e-12))
        n = b.g.size
        s = float(np.max(np.abs(np.diff(r.run["u"][k - 1:k + n]))))
        own = float(np.max(r.run["y_tip"][k:k + n]) - b.target)
        assert own >= b.lowest_tip(s, b.inside(s))[0]


def test_the_bound_is_below_the_oracles_witness_and_near_it_where_the_lurch_passes_the_target(hil_rows):
    for i, gap in ((9, 0.05e-6), (12, 0.2e-6), (8, 0.4e-6)):
        bd = way_out_bound(HIL, i, step_bound_v=0.5, result=hil_rows[i])
        w = best_way_out(HIL, i, step_bound_v=0.5, result=hil_rows[i])
        assert w.feasible and bd.tip_lower_bound_m <= w.tip_overshoot_m + TIP_SLACK_M
        assert w.tip_overshoot_m - bd.tip_lower_bound_m < gap
        assert bd.free_peak_m > 1e-6 and bd.force_share < 1e-3
    # the least step that keeps embryo 9's tip within position mode's: the bound below the witness
    pos = run_campaign(CampaignSpec(embryos=10, stage="mixed", mode="position", conditions="hil", seed=7))
    tip = pos["results"][9].metrics["tip_overshoot_m"]
    bd = way_out_bound(HIL, 9, tip_bound_m=tip, result=hil_rows[9])
    w = best_way_out(HIL, 9, tip_bound_m=tip, result=hil_rows[9])
    assert 1.0 < bd.step_lower_bound_v <= w.largest_step_v + 1e-3


@pytest.fixture(scope="module")
def hil_study():
    spec = CampaignSpec(embryos=100, stage="mixed", conditions="hil", seed=7)
    return {s: bound_study(spec, step_bound_v=s) for s in (1.5, 2.0)}


def test_from_the_tear_position_mode_is_unbeatable_at_the_way_ins_step(hil_study):
    """Free from the tear's sample (what a law does between the tear and its detection included; its
    detection no later than hybrid's, its target where its own command put the stage then), the
    least mean tip with steps of at most 0.5 V is above position mode's (0.621 against 0.607 um),
    and so it is at the row's own largest way-in change (0.5347 V: 0.612), not at 1 V (0.49).
    From the detection, with hybrid's own push at the tear, it is above position mode's up to 1.5 V."""
    spec = CampaignSpec(embryos=100, stage="mixed", conditions="hil", seed=7)
    way_in = max(r.metrics["switch_in_voltage_step_v"] for r in run_campaign(spec)["results"])
    assert 0.53 < way_in < 0.54
    half, at_way_in, one = (bound_study(spec, step_bound_v=v, start="tear")["summary"] for v in (0.5, way_in, 1.0))
    assert half["bounded"] == 100 and half["free_from"] == "tear"
    assert half["against_unbeatable"] and half["mean_tip_lower_bound_um"] > half["mean_position_tip_um"] + 0.01
    assert at_way_in["against_unbeatable"]
    assert at_way_in["mean_tip_lower_bound_um"] > at_way_in["mean_position_tip_um"] + 0.004
    assert not one["against_unbeatable"]
    assert hil_study[1.5]["summary"]["free_from"] == "detection"
    assert half["mean_tip_lower_bound_um"] < hil_study[1.5]["summary"]["mean_tip_lower_bound_um"] + 0.3
    # with the force law slew-limited to 500 V/s up to the detection, the bound from there at 1.5 V still
    # shows position mode unbeatable (0.616 um), at 2 V no longer (0.518)
    slewed = CampaignSpec(embryos=100, stage="mixed", conditions="hil", seed=7, force_slew_v_per_s=500.0)
    one_half, two = (bound_study(slewed, step_bound_v=v)["summary"] for v in (1.5, 2.0))
    assert one_half["against_unbeatable"] and not two["against_unbeatable"]


def test_under_hil_no_command_with_steps_of_1_5_v_beats_position_modes_mean_tip(hil_study):
    one, two = hil_study[1.5]["summary"], hil_study[2.0]["summary"]
    # every embryo bounded, the six detected inside the tear's drop included
    assert one["bounded"] == 100
    # with steps of at most 1.5 V a sample every command's mean tip is past position mode's (0.66 >
    # 0.61 um); at 2 V the bound no longer says so (0.56 um)
    assert one["against_unbeatable"] and one["mean_tip_lower_bound_um"] > one["mean_position_tip_um"]
    assert not two["against_unbeatable"]
    assert one["mean_tip_lower_bound_um"] > two["mean_tip_lower_bound_um"]
    # the hard quarter: keeping the tip within position mode's takes more than 1 V on 28 embryos
    assert one["step_lower_bound_over_1_v"] >= 25 and one["median_step_lower_bound_v"] == 0.0


def test_way_out_bound_rejects_what_it_cannot_bound(hil_rows):
    with pytest.raises(ConfigError, match="give exactly one of step_bound_v and tip_bound_m"):
        way_out_bound(HIL, 0, result=hil_rows[0])
    with pytest.raises(ConfigError, match=r"step bound = 0.0 V is out of range \(valid: 0 < step <= 120 V\)"):
        way_out_bound(HIL, 0, step_bound_v=0.0, result=hil_rows[0])
    with pytest.raises(ConfigError, match=r"tip bound = -1e-06 m is out of range \(valid: 0..1e-4 m\)"):
        way_out_bound(HIL, 0, tip_bound_m=-1e-6, result=hil_rows[0])
    with pytest.raises(ConfigError, match="--against = 'nope' is not valid"):
        bound_study(HIL, against="nope")


def test_the_bound_refuses_a_hysteresis_whose_fall_gain_grows_with_h(tmp_path):
    """With xi3 > xi2 a fall's gain grows with h > 0 and the bound's argument fails: every row says so."""
    import dataclasses

    from cellpuncture.core.config import plant_to_toml
    from cellpuncture.plant.catalogue import DEFAULT_PLANT, get_plant
    cfg = get_plant(DEFAULT_PLANT)
    cfg = dataclasses.replace(cfg, stage=dataclasses.replace(cfg.stage, xi2=0.002, xi3=0.0587))
    path = tmp_path / "plant.toml"
    path.write_text(plant_to_toml(cfg))
    spec = CampaignSpec(embryos=2, stage="mixed", conditions="hil", seed=7, plant=str(path))
    with pytest.raises(ConfigError, match=r"xi3 = 0.0587 > xi2 = 0.002: a fall's gain does not fall with h"):
        bound_study(spec, step_bound_v=0.5)


def test_way_out_lower_bound_cli(capsys, tmp_path):
    argv = ["way-out", "--lower-bound", "--embryos", "13", "--seed", "7", "--step-v", "0.5"]
    assert main([*argv, "--json", "--out", str(tmp_path)]) == 0
    obj = json.loads(capsys.readouterr().out)
    s = obj["summary"]
    assert s["bounded"] == 13 and s["conditions"] == "hil" and s["step_bound_v"] == 0.5
    assert obj["rows"][9]["tip_lower_bound_um"] == pytest.approx(3.56, abs=0.01)
    assert (tmp_path / "way_out_bound.csv").exists()
    assert main([*argv]) == 0
    text = capsys.readouterr().out
    assert "against_unbeatable" in text and "not bounded" not in text
    assert main([*argv, "--from", "tear", "--json"]) == 0
    tear = json.loads(capsys.readouterr().out)
    assert tear["summary"]["free_from"] == "tear" and tear["summary"]["bounded"] == 13
    # free a sample or two earlier, no embryo's bound is above its bound from the detection
    assert all(a["tip_lower_bound_um"] <= b["tip_lower_bound_um"] + 1e-9 for a, b in zip(tear["rows"], obj["rows"]))
    assert main([*argv, "--from", "later"]) == 2
    err = capsys.readouterr().err
    assert "--from = 'later' is not valid (valid: detection, tear)" in err and "Traceback" not in err


def test_the_bound_moves_with_the_target_depth_and_holds_at_the_modes_own_steps(capsys):
    """From the detection the way in is the depth's no matter, so a target 10 um nearer puts every
    embryo's bound (where it is not 0) 10 um further past it; no puncture beats the bound at its own
    steps, and at 10 um under ``hil`` hybrid's way out is far from the best its own steps allow."""
    argv = ["way-out", "--lower-bound", "--embryos", "13", "--seed", "7", "--json"]
    assert main(argv) == 0
    deep = json.loads(capsys.readouterr().out)
    assert main([*argv, "--target-depth-um", "10"]) == 0
    shallow = json.loads(capsys.readouterr().out)
    assert deep["summary"]["target_depth_um"] == 20.0 and shallow["summary"]["target_depth_um"] == 10.0
    moved = 0
    for a, b in zip(deep["rows"], shallow["rows"]):
        if a["tip_lower_bound_um"] > 0.0:
            assert b["tip_lower_bound_um"] == pytest.approx(a["tip_lower_bound_um"] + 10.0, abs=1e-6)
            moved += 1
        else:
            assert b["tip_lower_bound_um"] <= 10.0 + 1e-6
        for r in (a, b):
            assert r["own_step_tip_lower_bound_um"] <= r["hybrid_tip_um"] + TIP_SLACK_M * 1e6
            assert r["own_step_tip_lower_bound_um"] <= r["tip_lower_bound_um"] or r["hybrid_step_v"] > 0.5
    assert moved >= 3
    s = shallow["summary"]
    # hybrid 8.1 um past a 10 um target; with its own steps no command can do better than 5.0 um on
    # average, and with steps of 0.5 V none better than 9.2 um (position mode: 0.94 um, with 14 V steps)
    assert s["mean_hybrid_tip_um"] > s["mean_own_step_tip_lower_bound_um"] + 2.0
    assert s["mean_tip_lower_bound_um"] > s["mean_hybrid_tip_um"] > 5.0 * s["mean_position_tip_um"]
    assert main([*argv, "--target-depth-um", "0"]) == 2
    err = capsys.readouterr().err
    assert "--target-depth-um = 0 um is out of range (valid: 0 < value <= 100 um" in err and "Traceback" not in err


def test_the_oracle_studies_the_depth_and_the_speed_it_is_given(capsys):
    argv = ["way-out", "--embryos", "1", "--seed", "7", "--target-depth-um", "10", "--approach-speed-um-s", "400"]
    assert main([*argv, "--json"]) == 0
    s = json.loads(capsys.readouterr().out)["summary"]
    assert s["target_depth_um"] == 10.0 and s["approach_speed_um_per_s"] == 400.0
    # a 10 um target is nearer than the lurch: the oracle's 0.5 V steps leave the tip well past it, and
    # keeping it within position mode's is not met (the table says so)
    assert s["mean_oracle_tip_um"] > 5.0 and s["oracle_step_feasible"] == 0 and 0 <= s["oracle_tip_feasible"] <= 1
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "target 10 um" in text and text.count("(not") == 2 - s["oracle_tip_feasible"]  # (the cells wrap)
