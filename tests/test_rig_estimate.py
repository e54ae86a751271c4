"""What a rig estimates of a puncture's harm from its laser and force alone (the chorion's deformation at the
tear, the tip past the target), against closed forms and against the simulated rig's own truth."""

import json

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.hardware.backends.sim import EmbryoRow, PunctureSimRig
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.contact import resolve_embryos
from cellpuncture.puncture.campaign import prepare_puncture
from cellpuncture.puncture.measure import SurvivalCriterion, survival_lost_to
from cellpuncture.puncture.rig_campaign import line_lost_to, row_on_rig, survival_summary
from cellpuncture.puncture.rig_estimate import ONSET_SIGMAS, needle_tip, rig_harm, simulated_harm
from cellpuncture.puncture.rig_loop import puncture_on_rig
from cellpuncture.puncture.supervisor import PunctureSettings
from cellpuncture.sim.conditions import get_conditions

HIL = get_conditions("hil")
PLANT = HIL.apply(get_plant("book-ch3-lightly-damped"))


def _events(t_contact, t_rupture):
    return [{"t_s": t_contact, "from": "approach", "to": "puncture", "reason": "contact"},
            {"t_s": t_rupture, "from": "puncture", "to": "positioning", "reason": "rupture"}]


def test_a_quasi_static_puncture_gives_back_its_deformation_and_tip():
    """A stage at 200 um/s into a chorion spring (2.5 N/mm) through the flexure (10 N/mm), the laser 1 sample
    late and the force noisy: the tip is the springs' closed form, and the deformation comes back within the
    onset's band (4 sigma over the chorion's stiffness) plus one sample's travel; after the tear the tip past
    the target is the stage's own overshoot, the flexure unloaded."""
    rng = np.random.default_rng(5)
    dt, v, k_f, k_e, surface, sigma = 1e-3, 200e-6, 1e4, 2.5e3, 14e-6, 0.05e-3
    t = np.arange(400) * dt
    x = 10e-6 + v * t
    k_tear = 250
    tip = np.where(x > surface, (k_f * x + k_e * surface) / (k_f + k_e), x)
    f = k_f * (x - tip)
    target = x[k_tear + 1] + 20e-6  # the detection a sample after the tear
    x[k_tear + 2:] = np.minimum(x[k_tear + 2:] + 30e-6, target + 0.7e-6)  # then lurches, 0.7 um past the target
    f[k_tear + 1:] = 0.0
    f_read = f + sigma * rng.standard_normal(t.size)
    laser = np.concatenate([[x[0]], x[:-1]])  # a sample late
    est = rig_harm(t, laser, f_read, _events(0.025, t[k_tear + 1]), flexure_n_per_m=k_f, laser_delay_samples=1,
                   target_depth_m=20e-6)
    truth = tip[k_tear] - surface
    assert est["force_noise_n"] == pytest.approx(sigma, rel=0.25)
    assert abs(est["deformation_m"] - truth) <= ONSET_SIGMAS * sigma / k_e + v * dt
    assert est["tip_overshoot_m"] == pytest.approx(0.7e-6, abs=4 * sigma / k_f)
    np.testing.assert_allclose(needle_tip(laser, f, k_f, 1)[:k_tear + 1], tip[:k_tear + 1], rtol=1e-12)
    # the laser's delay not undone: the stage a sample behind, the tip too
    late = needle_tip(laser, f, k_f, 0)
    assert np.max(np.abs(late[:k_tear] - tip[:k_tear])) == pytest.approx(v * dt, rel=1e-6)


def test_without_a_contact_or_a_rupture_nothing_is_estimated():
    t = np.arange(100) * 1e-3
    y, f = np.full(100, 10e-6), np.zeros(100)
    none = rig_harm(t, y, f, [], flexure_n_per_m=1e4, laser_delay_samples=1, target_depth_m=20e-6)
    assert none == {"deformation_m": None, "surface_m": None, "tip_overshoot_m": None, "force_noise_n": None}
    # a contact at once, with no quiet approach to measure the noise over: no surface, the tip still
    early = rig_harm(t, y, f, _events(0.005, 0.05), flexure_n_per_m=1e4, laser_delay_samples=1, target_depth_m=20e-6)
    assert early["deformation_m"] is None and early["tip_overshoot_m"] == 0.0


@pytest.mark.parametrize("bad, match", [(dict(flexure_n_per_m=0.0), "flexure_n_per_m = 0.0 is out of range"),
                                        (dict(laser_delay_samples=-1), "laser_delay_samples = -1 is out of range"),
                                        (dict(laser_delay_samples=1.5), "laser_delay_samples = 1.5 is out of range")])
def test_bad_estimator_arguments_are_refused(bad, match):
    from cellpuncture.core.errors import ConfigError

    args = {"flexure_n_per_m": 1e4, "laser_delay_samples": 1, **bad}
    with pytest.raises(ConfigError, match=match):
        needle_tip(np.zeros(3), np.zeros(3), args["flexure_n_per_m"], args["laser_delay_samples"])


def _row(mode, n, cond="hil", seed=7):
    """``n`` embryos of a mixed seeded row, each on a fresh simulated rig: the rig puncture, and the
    simulator's truth of it."""
    c = get_conditions(cond)
    plant = c.apply(get_plant("book-ch3-lightly-damped"))
    st = PunctureSettings(mode=mode)
    row = EmbryoRow(resolve_embryos(None), "mixed", seed=seed)
    out = []
    for i in range(n):
        emb = row.at(i * 1.5e-3)
        rig = PunctureSimRig(plant, c.dt_s, emb, x0=st.x_start_m, seed=100 + i)
        res = puncture_on_rig(rig, prepare_puncture(emb, st, conditions=cond, seed=100 + i), realtime=False,
                              target_depth_m=st.target_depth_m)
        out.append((res, simulated_harm(rig, res)))
    return out


@pytest.mark.parametrize("mode", ["hybrid", "position"])
def test_on_the_simulated_rig_the_estimates_are_the_simulators_figures(mode):
    """At 1 ms (the rig's loop), 8 embryos of a mixed row: the estimated deformation and tip past the target
    within 0.5 um of what the simulator knows (measured: 0.39 / 0.21 um at most), the same survival; and the
    laser's delay must be undone: without it, the hybrid hand-back's lurch (5 um a sample) is missed."""
    worst_late = 0.0
    for res, truth in _row(mode, 8):
        s = res.summary()
        assert res.outcome == "done" and res.laser_delay_samples == HIL.delay_samples == 1
        assert s["deformation_um"] == pytest.approx(truth["deformation_m"] * 1e6, abs=0.5)
        assert s["tip_overshoot_um"] == pytest.approx(truth["tip_overshoot_m"] * 1e6, abs=0.5)
        assert line_lost_to(s) == survival_lost_to("done", truth["deformation_m"], truth["tip_overshoot_m"])
        late = rig_harm(res["t"], res["y"], res["f"], res.events, flexure_n_per_m=res.flexure_n_per_m,
                        laser_delay_samples=0, target_depth_m=res.target_depth_m)
        worst_late = max(worst_late, abs(late["tip_overshoot_m"] - truth["tip_overshoot_m"]) * 1e6)
    if mode == "hybrid":
        assert worst_late > 0.5, worst_late  # (measured: 1.0 um)


@pytest.mark.slow
def test_at_a_tenth_of_a_millisecond_the_estimates_hold_too():
    """The same at the simulator's 0.1 ms step (the force still converted at 1280 Hz): 4 embryos."""
    for res, truth in _row("hybrid", 4, cond="sim"):
        s = res.summary()
        assert s["deformation_um"] == pytest.approx(truth["deformation_m"] * 1e6, abs=0.5)
        assert s["tip_overshoot_um"] == pytest.approx(truth["tip_overshoot_m"] * 1e6, abs=0.5)


def test_a_rows_survival_is_judged_from_its_lines_estimates():
    """A row's survival: by the criterion, over the lines that carry the estimates (a line written before
    them is not judged; one whose figure could not be estimated is lost to it, as in a campaign)."""
    lines = [{"outcome": "done", "deformation_um": 30.0, "tip_overshoot_um": 1.0},
             {"outcome": "done", "deformation_um": 50.0, "tip_overshoot_um": 1.0},
             {"outcome": "done", "deformation_um": 30.0, "tip_overshoot_um": 6.0},
             {"outcome": "force_limit", "deformation_um": None, "tip_overshoot_um": None},
             {"outcome": "done", "deformation_um": None, "tip_overshoot_um": 0.0},
             {"outcome": "done"}]  # a resumed row's line from before the estimates
    s = survival_summary(lines)
    assert s["survival_judged"] == 5 and s["survival_rate"] == pytest.approx(1 / 5)
    assert s["survival_lost_to"] == {"outcome": 1, "deformation": 2, "tip_overshoot": 1}
    lab = survival_summary(lines, SurvivalCriterion(deformation_m=60e-6, tip_overshoot_m=10e-6))
    assert lab["survival_rate"] == pytest.approx(3 / 5) and lab["survival_deformation_um"] == pytest.approx(60.0)
    assert survival_summary([{"outcome": "done"}])["survival_rate"] is None


def test_a_row_on_the_simulated_rig_reports_survival_with_n():
    st = PunctureSettings(mode="hybrid")
    row = EmbryoRow(resolve_embryos(None), "mixed", seed=7)
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=st.x_start_m, seed=7, row=row)
    setup = prepare_puncture(row.at(0.0), st, conditions="hil", seed=7)
    res = row_on_rig(rig, setup, embryos=4, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    s = res.summary()
    assert s["survival_judged"] == 4 and s["survival_rate"] is not None and len(s["survival_rate_ci95"]) == 2
    assert s["mean_deformation_um"] == pytest.approx(np.mean([r["deformation_um"] for r in res.rows()]))
    assert all(25.0 < r["deformation_um"] < 60.0 for r in res.rows())


def test_rig_puncture_prints_the_estimates_beside_the_simulators_truth(capsys):
    """``rig puncture --json`` on the sim backend: the estimates, the judgement, and what only the simulator
    knows beside them; a lab's criterion changes the judgement, not the figures; a bad one is refused."""
    assert main(["rig", "puncture", "--seed", "3", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["deformation_um"] == pytest.approx(s["simulated_deformation_um"], abs=0.5)
    assert s["tip_overshoot_um"] == pytest.approx(s["simulated_tip_overshoot_um"], abs=0.5)
    assert s["survived"] is (s["deformation_um"] <= 45.0 and s["tip_overshoot_um"] <= 5.0)
    assert main(["rig", "puncture", "--seed", "3", "--json", "--survival-deformation-um",
                 f"{s['deformation_um'] + 1:.3f}"]) == 0
    lab = json.loads(capsys.readouterr().out)
    assert lab["deformation_um"] == s["deformation_um"] and lab["survived"] is (s["tip_overshoot_um"] <= 5.0)
    assert main(["rig", "puncture", "--survival-tip-um", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--survival-tip-um = -1 um is out of range" in err and "Traceback" not in err


def test_the_figure_draws_the_estimated_tip_and_surface_from_the_record_as_from_the_puncture(tmp_path):
    """The record keeps what the estimates took (flexure, laser delay), so its figure's tip and surface are the
    puncture's own: the same arrays from the record as from the log, the surface the estimate's."""
    from cellpuncture.puncture.rig_record import _estimates, plot_rig_record, write_rig_figure, write_rig_record
    from cellpuncture.records import read_record
    from cellpuncture.puncture.rig_loop import LOG

    (res, _), = _row("hybrid", 1)
    rec = write_rig_record(res, tmp_path / "p.h5", {"backend": "sim"})
    rows = res.record_log
    live = _estimates({n: rows[:, j] for j, n in enumerate(LOG)}, res.events, res.flexure_n_per_m * 1e-3, 1)
    sig, _, attrs = read_record(rec)
    summary = json.loads(attrs["summary"])
    back = _estimates(sig, attrs["config"]["events"], summary["flexure_N_per_mm"], summary["laser_delay_samples"])
    np.testing.assert_array_equal(live[0], back[0])
    on = rows[:, 0] >= 0
    harm = rig_harm(rows[on, 0], rows[on, 1], rows[on, 2], res.events, flexure_n_per_m=res.flexure_n_per_m,
                    laser_delay_samples=1, target_depth_m=0.0)
    assert live[1] == back[1] == harm["surface_m"] and 10e-6 < live[1] < 40e-6
    assert write_rig_figure(res, tmp_path / "p.png", {}).stat().st_size > 10_000
    assert plot_rig_record(rec).stat().st_size > 10_000


def test_a_row_on_a_rig_notes_the_embryos_its_estimates_lose_to_the_tip(capsys):
    """Hybrid's blended way out at a 10 um target at 1 ms: the rig's own estimates lose the row to the tip,
    and the row says so under its table, as a campaign does (at the default 20 um, no note)."""
    assert main(["rig", "puncture", "--embryos", "3", "--stage", "mixed", "--seed", "7",
                 "--target-depth-um", "10"]) == 0
    out = capsys.readouterr().out
    assert "note (estimated from the laser and the force): hybrid mode: 3 of the 3 done" in " ".join(out.split())
    assert main(["rig", "puncture", "--embryos", "3", "--stage", "mixed", "--seed", "7"]) == 0
    assert "note" not in capsys.readouterr().out
