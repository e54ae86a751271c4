"""The oracle's way out after the tear (puncture/oracle.py): exact replays and witnessed bounds."""

import json

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.contact import embryo
from cellpuncture.puncture.campaign import CampaignSpec, puncture_one, run_campaign
from cellpuncture.puncture.oracle import _Replay, best_way_out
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
    rp = _Replay(SPEC, 0, hyb)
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
    step, tip, settle = _figures(_Replay(SPEC, 0, hyb), w.command_v, n_move, n)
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
