"""Biopsy: camera calibration, the workflow's transitions and accuracy, the injector's trade-off, the CLI."""

import json

import numpy as np
import pytest

from cellpuncture.biopsy.campaign import run_biopsy
from cellpuncture.biopsy.injector import InjectorModel, P1_M3, P2_M3
from cellpuncture.biopsy.workflow import TRANSITIONS, BiopsySettings, Step, calibrate, extract, new_cell
from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.vision.calibrate import calibrate_camera


def test_calibration_recovers_pixel_size_and_rotation_exactly_from_clean_tracks():
    s, th = 0.2, 0.05
    c, sn = np.cos(th), np.sin(th)
    moves = np.array([[10.0, 0.0], [0.0, 10.0], [-7.0, 4.0]])
    p = [np.zeros(2)]
    for m in moves:
        p.append(p[-1] + np.array([[c, -sn], [sn, c]]) @ m / s)
    cal = calibrate_camera(moves, np.array(p))
    assert cal.pixel_um == pytest.approx(s, rel=1e-9) and cal.rotation_rad == pytest.approx(th, abs=1e-9)
    dq = cal.image_to_stage(np.array(p[1]) - np.array(p[0]))
    assert dq == pytest.approx(moves[0], abs=1e-9)
    with pytest.raises(ConfigError, match="two independent"):
        calibrate_camera(np.array([[1.0, 0.0], [2.0, 0.0]]), np.zeros((3, 2)))


def test_calibration_on_the_synthetic_microscope():
    rng = np.random.default_rng(3)
    mic = new_cell(rng, "nb4")
    cal = calibrate(mic)
    assert cal.pixel_um == pytest.approx(mic.camera.pixel_um, rel=0.02)
    assert cal.rotation_rad == pytest.approx(mic.theta, abs=0.01)


def test_one_extraction_runs_the_procedure_of_fig_9_5():
    rng = np.random.default_rng(1)
    mic = new_cell(rng, "nb4")
    r = extract(mic, calibrate(mic), BiopsySettings(), rng)
    steps = [e["to"] for e in r["events"]]
    assert steps == ["align_y", "approach_x", "aspirate", "retract", "to_store", "detect_store", "align_store",
                     "penetrate", "eject", "done"]
    assert r["events"][0]["frame"] == 0 and r["frames"][0].shape == (300, 400, 3)  # the image that decided
    assert all((Step[e["from"].upper()], Step[e["to"].upper()]) in TRANSITIONS for e in r["events"])


def test_missing_organelle_aborts_safely_after_retries():
    rng = np.random.default_rng(2)
    mic = new_cell(rng, "nb4")
    from dataclasses import replace
    cal = calibrate(mic)
    mic.scene = replace(mic.scene, show_mitochondria=False)
    r = extract(mic, cal, BiopsySettings(detection_retries=3), rng)
    assert r["events"][-1]["to"] == "aborted" and r["reason"] == "organelle not found"
    assert len(r["frames"]) == 3 and not r["extracted"]


def test_a_new_pipette_is_found_in_the_images_not_told():
    """A pipette 8 um from the default one and tilted by 0.2 rad: the workflow, which finds the tip in each
    frame it aims from, lands each organelle on the real tip as closely as with the default pipette
    (aiming at the default tip would miss by 8 um)."""
    new = {"pipette_xy_um": (15.0, 26.0), "pipette_angle_rad": -0.2}
    offset = np.hypot(15.0 - 8.0, 26.0 - 30.0)
    for kw in ({}, new):
        res = run_biopsy(cells=12, seed=4, **kw)
        miss = np.array([c["miss_um"] for c in res["cells"]])
        tip = np.array([c["tip_error_um"] for c in res["cells"]])
        assert res["summary"]["completed_rate"] == 1.0 and offset > 8.0
        assert miss.max() < 0.6 and tip.max() < 0.3 and res["summary"]["tip_error_um_p95"] == pytest.approx(
            np.percentile(tip, 95))


def test_a_new_objective_is_measured_by_the_calibration_not_told():
    """A 0.1 and a 0.3 um/px objective (the same field in 4x and 0.44x the pixels), the workflow told the
    old 0.2: the calibration finds the pixel within 1 %, and every cell completes, aligned within 0.05 um
    and within 0.6 um of the tip."""
    for px in (0.1, 0.3):
        res = run_biopsy(cells=3, seed=4, pixel_um=px)
        s = res["summary"]
        assert s["completed_rate"] == 1.0 and s["align_error_x_um_p95"] < 0.05 and s["align_error_y_um_p95"] < 0.05
        for c in res["cells"]:
            assert c["pixel_um_calibrated"] == pytest.approx(px, rel=0.01) and c["miss_um"] < 0.6
    with pytest.raises(ConfigError, match=r"--pixel-um = 0\.4 is out of range \(valid: 0\.1 <= value <= 0\.3 um\)"):
        run_biopsy(cells=1, pixel_um=0.4)


def test_no_pipette_in_view_aborts_before_any_move():
    from dataclasses import replace

    rng = np.random.default_rng(2)
    mic = new_cell(rng, "nb4")
    cal = calibrate(mic)
    mic.scene = replace(mic.scene, show_pipette=False)
    q0 = mic.q.copy()
    r = extract(mic, cal, BiopsySettings(detection_retries=3), rng)
    assert r["events"][-1]["to"] == "aborted" and r["reason"] == "pipette tip not found"
    assert len(r["frames"]) == 3 and [e["to"] for e in r["events"]] == ["aborted"] and np.all(mic.q == q0)


@pytest.fixture(scope="module")
def campaign():
    return run_biopsy(cells=40, seed=4)


def test_alignment_within_0_05_um_and_5_s(campaign):
    rows = campaign["cells"]
    ax = np.array([r["align_error_x_um"] for r in rows])
    ay = np.array([r["align_error_y_um"] for r in rows])
    assert np.mean(ax < 0.05) >= 0.95 and np.mean(ay < 0.05) >= 0.95
    for r in rows:
        t_align = next(e["t_s"] for e in r["events"] if e["to"] == "aspirate")
        assert t_align < 5.0
    assert campaign["summary"]["detection_error_um_p95"] < 0.5


def test_injector_trade_off_larger_tips_extract_more_and_harm_more():
    m = InjectorModel()
    pe = [m.probabilities("nb4", "mitochondria", tip, P1_M3, 0.2)[0] for tip in (1.0, 2.0, 3.0)]
    ps = [m.probabilities("nb4", "mitochondria", tip, P1_M3, 0.2)[1] for tip in (1.0, 2.0, 3.0)]
    assert pe[0] < pe[1] < pe[2] and ps[0] > ps[1] > ps[2]
    assert m.probabilities("nb4", "nucleus", 6.5, P2_M3, 0)[0] > m.probabilities("nb4", "nucleus", 6.5, P1_M3, 0)[0]
    # missing the organelle by more than the model's scale costs extraction
    assert m.probabilities("hdf", "nucleus", 6.5, P1_M3, 2.0)[0] < 0.5 * m.probabilities("hdf", "nucleus", 6.5,
                                                                                          P1_M3, 0.0)[0]


def test_tip_trade_off_in_campaigns():
    small = run_biopsy(cells=40, tip_um=1.0, seed=9)["summary"]
    large = run_biopsy(cells=40, tip_um=3.0, seed=9)["summary"]
    assert large["extraction_rate"] > small["extraction_rate"]
    assert large["survival_rate"] < small["survival_rate"]


def test_biopsy_cli(capsys, tmp_path):
    rc = main(["biopsy", "--cells", "3", "--workers", "1", "--json", "--out", str(tmp_path),
               "--pipette-xy-um", "14,27", "--pipette-angle-deg", "10"])
    obj = json.loads(capsys.readouterr().out)
    keys = {"cells", "extraction_rate", "survival_rate", "mean_time_s", "align_error_x_um_p95",
            "align_error_y_um_p95", "tip_error_um_p95"}
    assert rc == 0 and keys <= set(obj) and (tmp_path / "cells.csv").exists() and obj["tip_error_um_p95"] < 0.3
    lo, hi = obj["survival_rate_ci95"]
    assert lo <= obj["survival_rate"] <= hi and obj["extraction_rate_ci95"][0] <= obj["extraction_rate"]
    assert "tip_error_um" in (tmp_path / "cells.csv").read_text().splitlines()[0].split(",")
    for argv, needle in ((["biopsy", "--cell", "hela"], "--cell = 'hela'"),
                         (["biopsy", "--organelle", "golgi"], "--organelle = 'golgi'"),
                         (["biopsy", "--cells", "4", "--tip-um", "50"], "--tip-um = 50.0"),
                         (["biopsy", "--workers", "0"], "--workers = 0 is out of range (valid: 1..1024)"),
                         (["biopsy", "--pipette-xy-um", "8"], "--pipette-xy-um = '8' is not two numbers"),
                         (["biopsy", "--pipette-xy-um", "8,x"], "--pipette-xy-um = '8,x' is not two numbers"),
                         (["biopsy", "--pipette-angle-deg", "20"], "--pipette-angle-deg = 20 is out of range"),
                         (["biopsy", "--pixel-um", "0.5"], "--pixel-um = 0.5 is out of range (valid: 0.1 <= value")):
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and err.count("\n") == 1


def test_abort_after_the_approach_retracts_the_tip():
    rng = np.random.default_rng(5)
    mic = new_cell(rng, "nb4")
    cal = calibrate(mic)
    from dataclasses import replace
    mic.scene = replace(mic.scene, store_xy_um=(200.0, 200.0))  # the store is not where it should be
    q0 = mic.q.copy()
    r = extract(mic, cal, BiopsySettings(), rng)
    assert r["events"][-1]["to"] == "aborted" and r["reason"] == "store not found"
    assert r["retracted"] and mic.q[0] == pytest.approx(q0[0], abs=0.01)


def test_cells_are_their_own_seeds_so_threads_change_nothing():
    one = run_biopsy(cells=6, seed=2, workers=1)
    two = run_biopsy(cells=6, seed=2, workers=2)
    assert one == two
    # cell i is the same cell in a longer campaign and at another tip (paired campaigns)
    longer = run_biopsy(cells=8, seed=2, workers=2)["cells"]
    assert longer[:6] == one["cells"]
    other_tip = run_biopsy(cells=6, seed=2, tip_um=3.0)["cells"]
    assert [c["pixel_um_calibrated"] for c in other_tip] == [c["pixel_um_calibrated"] for c in one["cells"]]
    assert run_biopsy(cells=6, seed=3)["cells"] != one["cells"]
    with pytest.raises(ConfigError, match=r"--workers = 0 is out of range \(valid: 1\.\.1024\)"):
        run_biopsy(cells=2, workers=0)


def test_a_bad_tip_is_refused_before_any_cell(monkeypatch):
    from cellpuncture.biopsy import campaign

    calls = []
    monkeypatch.setattr(campaign, "_one_cell", lambda *a: calls.append(a))
    with pytest.raises(ConfigError, match=r"--tip-um = 50\.0 is out of range \(valid: 0\.2 <= value <= 20 um\)"):
        campaign.run_biopsy(cells=50, tip_um=50.0)
    assert calls == []


def test_biopsy_settings_refuse_what_would_disable_a_watchdog():
    """A NaN move timeout would never fire; a negative retry count, a bad tip or an unknown cell is refused too."""
    for kw, needle in ((dict(move_timeout_s=float("nan")), r"move_timeout_s = nan is out of range \(valid: 0 < value"),
                       (dict(move_timeout_s=0.0), "move_timeout_s = 0.0 is out of range"),
                       (dict(detection_retries=-1),
                        r"detection_retries = -1 is out of range \(valid: integer 0\.\.100\)"),
                       (dict(tip_um=0.1), r"--tip-um = 0\.1 is out of range"),
                       (dict(cell="hela"), "cell = 'hela' is not valid"),
                       (dict(organelle="golgi"), "organelle = 'golgi' is not valid"),
                       (dict(theta_rad=float("inf")), "theta_rad = inf is out of range"),
                       (dict(store_offset_um=-5.0), "store_offset_um = -5.0 is out of range"),
                       (dict(pipette_xy_um=(30.0, 30.0)), r"--pipette-xy-um = 30,30 is out of range \(valid: 5 <= x"),
                       (dict(pipette_xy_um=(8.0, float("nan"))), "--pipette-xy-um = 8,nan is out of range"),
                       (dict(pipette_angle_rad=0.5), r"--pipette-angle-deg = 28\.6479 is out of range")):
        with pytest.raises(ConfigError, match=needle):
            BiopsySettings(**kw)
    assert BiopsySettings(organelle="nucleus", cell="hdf", tip_um=6.5, detection_retries=0).cell == "hdf"
