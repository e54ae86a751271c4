"""A lab's embryos from its rig's punctures: each chorion's rupture force and stiffness against closed forms and
the simulated rig's own embryos, the embryo file they make, and the command."""

import json

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.hardware.backends.sim import EmbryoRow, PunctureSimRig
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.contact import DEFAULT_EMBRYOS, load_embryo_model, resolve_embryos
from cellpuncture.puncture.campaign import prepare_puncture
from cellpuncture.puncture.embryo_fit import Chorion, chorion_of, fit_embryos, record_chorion, trace_chorion
from cellpuncture.puncture.rig_campaign import row_on_rig
from cellpuncture.puncture.supervisor import PunctureSettings
from cellpuncture.sim.conditions import get_conditions

HIL = get_conditions("hil")
PLANT = HIL.apply(get_plant("book-ch3-lightly-damped"))


def test_a_quasi_static_loading_gives_back_the_chorions_spring():
    """The stage at 200 um/s into a 2.5 N/mm chorion through the 10 N/mm flexure, the laser a sample late, the
    force with 0.05 mN of noise: the slope within 0.5 %, the rupture force the last reading before the tear."""
    rng = np.random.default_rng(2)
    dt, v, k_f, k_e, surface = 1e-3, 200e-6, 1e4, 2.5e3, 14e-6
    t = np.arange(400) * dt
    x = 10e-6 + v * t
    tip = np.where(x > surface, (k_f * x + k_e * surface) / (k_f + k_e), x)
    f = k_f * (x - tip) + 0.05e-3 * rng.standard_normal(t.size)
    k_tear = 300
    f[k_tear + 1:] = 0.0
    laser = np.concatenate([[x[0]], x[:-1]])
    events = [{"t_s": 0.03, "reason": "contact"}, {"t_s": t[k_tear + 1], "reason": "rupture"}]
    c = chorion_of(t, laser, f, events, flexure_n_per_m=k_f, laser_delay_samples=1)
    assert c.stiffness_n_per_m == pytest.approx(k_e, rel=5e-3)
    assert c.rupture_force_n == pytest.approx(np.max(f[:k_tear + 1]), abs=1e-12)
    assert c.loading_readings > 100
    # no rupture detected, or no quiet approach: nothing measured
    assert chorion_of(t, laser, f, events[:1], flexure_n_per_m=k_f, laser_delay_samples=1) is None
    early = [{"t_s": 0.002, "reason": "contact"}, events[1]]
    assert chorion_of(t, laser, f, early, flexure_n_per_m=k_f, laser_delay_samples=1) is None


def _rig_row(stage, n, mode="hybrid", seed=11):
    st = PunctureSettings(mode=mode)
    row = EmbryoRow(resolve_embryos(None), stage, seed=seed)
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=st.x_start_m, seed=seed, row=row)
    setup = prepare_puncture(row.at(0.0), st, conditions="hil", seed=seed)
    res = row_on_rig(rig, setup, embryos=n, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    return res, [row.at(i * 1.5e-3) for i in range(n)]


@pytest.mark.parametrize("mode", ["hybrid", "position"])
def test_on_the_simulated_rig_each_chorion_is_its_embryos(mode):
    """12 gastrulas of a seeded row at 1 ms: each stiffness within 0.5 % of the embryo's (measured: 0.06 %),
    each rupture force within the force's rise over the last sample below it (up to 0.45 mN at the
    puncture's rate; measured: 0.44), and the fitted file's medians and spreads those of the embryos drawn."""
    res, embryos = _rig_row("gastrula", 12, mode)
    cs = [chorion_of(p["t"], p["y"], p["f"], p.events, flexure_n_per_m=p.flexure_n_per_m,
                     laser_delay_samples=p.laser_delay_samples) for p in res.punctures]
    for c, e in zip(cs, embryos):
        assert c.stiffness_n_per_m == pytest.approx(e.stiffness_n_per_m, rel=5e-3)
        assert -1.0e-3 <= c.rupture_force_n - e.rupture_force_n <= 0.3e-3
        assert c.deformation_m == pytest.approx(e.deformation_at_rupture_m, abs=0.6e-6)
    m = fit_embryos({"gastrula": cs}, DEFAULT_EMBRYOS)
    lf = np.log([e.rupture_force_n for e in embryos])
    lk = np.log([e.stiffness_n_per_m for e in embryos])
    f, k, c = m.stages["gastrula"]
    assert f == pytest.approx(np.exp(lf.mean()), rel=5e-3) and k == pytest.approx(np.exp(lk.mean()), rel=5e-3)
    assert m.rupture_cv == pytest.approx(lf.std(ddof=1), abs=0.01)
    assert m.stiffness_cv == pytest.approx(lk.std(ddof=1), abs=0.01)
    assert c == DEFAULT_EMBRYOS.stages["gastrula"][2] and m.stages["blastula"] == DEFAULT_EMBRYOS.stages["blastula"]


def test_the_spreads_are_pooled_over_the_stages_and_small_or_mixed_stages_are_refused():
    def ch(f, k):
        return Chorion(f, k, 30e-6, 50)

    a = [ch(0.09, 2500.0), ch(0.10, 2600.0), ch(0.11, 2400.0)]
    b = [ch(0.07, 2000.0), ch(0.08, 2100.0), ch(0.075, 2200.0), ch(0.072, 2050.0)]
    m = fit_embryos({"early": a, "late": b}, DEFAULT_EMBRYOS)
    dev = [np.log(c.rupture_force_n) - np.mean(np.log([x.rupture_force_n for x in s])) for s in (a, b) for c in s]
    assert m.rupture_cv == pytest.approx(np.sqrt(np.sum(np.square(dev)) / (7 - 2)), rel=1e-12)
    assert m.stages["early"][0] == pytest.approx(np.exp(np.mean(np.log([0.09, 0.10, 0.11]))), rel=1e-12)
    assert m.stages["late"][2] == 0.3 and "gastrula" in m.stages  # a new stage's damping, the built-in kept
    with pytest.raises(ConfigError, match="stage 'early': 2 punctures that tore and were measured"):
        fit_embryos({"early": a[:2]}, DEFAULT_EMBRYOS)
    with pytest.raises(ConfigError, match="'mixed' is reserved"):
        fit_embryos({"mixed": a}, DEFAULT_EMBRYOS)


def test_identify_embryos_writes_the_file_a_campaign_then_draws_from(tmp_path, capsys):
    """A rig row's --out, fitted: the file loads, a campaign punctures from it, and its gastrula is the row's
    embryos; a record's flexure is its own unless one is given (a softer one reads a stiffer chorion)."""
    row_dir = tmp_path / "row"
    assert main(["rig", "puncture", "--embryos", "4", "--stage", "gastrula", "--seed", "4", "--out", str(row_dir),
                 "--json"]) == 0
    capsys.readouterr()
    out = tmp_path / "mine.toml"
    assert main(["identify", "embryos", "--row", f"gastrula={row_dir}", "--out", str(out), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["stages"]["gastrula"]["embryos"] == 4 and obj["embryo_file"] == str(out)
    row = EmbryoRow(resolve_embryos(None), "gastrula", seed=4)
    truth = np.exp(np.mean(np.log([row.at(i * 1.5e-3).stiffness_n_per_m for i in range(4)])))
    assert obj["stages"]["gastrula"]["stiffness_n_per_mm"] * 1e3 == pytest.approx(truth, rel=5e-3)
    model = load_embryo_model(out)
    assert model.stages["gastrula"][1] == pytest.approx(truth, rel=5e-3)
    assert model.stages["blastula"] == DEFAULT_EMBRYOS.stages["blastula"]
    assert main(["puncture", "--embryo-file", str(out), "--stage", "gastrula", "--embryos", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["success_rate"] == 1.0
    first = sorted(row_dir.glob("rig_puncture_*.h5"))[0]
    own, soft = record_chorion(first), record_chorion(first, flexure_n_per_m=5e3)
    assert soft.stiffness_n_per_m > own.stiffness_n_per_m * 1.2


@pytest.mark.parametrize("args, message", [
    (["--row", "gastrula"], "--row = 'gastrula' is not STAGE=PATH"),
    (["--row", "a.b=x"], "--row = 'a.b=x' is not STAGE=PATH"),
    (["--row", "gastrula=ROW", "--flexure-n-per-mm", "0"], "--flexure-n-per-mm = 0.0 is out of range"),
    (["--row", "gastrula=ROW", "--laser-delay-samples", "-1"], "--laser-delay-samples = -1 is out of range"),
    (["--row", "gastrula=NOWHERE"], "none: cannot read (no such file or directory)"),
])
def test_identify_embryos_refuses_bad_input_in_one_line(tmp_path, capsys, args, message):
    row_dir = tmp_path / "row"
    if any("ROW" in a for a in args):
        assert main(["rig", "puncture", "--embryos", "2", "--seed", "4", "--out", str(row_dir), "--json"]) == 0
        capsys.readouterr()
    args = [a.replace("ROW", str(row_dir)).replace("NOWHERE", str(tmp_path / "none")) for a in args]
    assert main(["identify", "embryos", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_simulated_rows_records_are_fitted_only_as_their_own_stage(tmp_path, capsys):
    """A sim-backend row's records say its --stage: labelled as another, or a mixed row as one stage, refused."""
    row_dir = tmp_path / "row"
    assert main(["rig", "puncture", "--embryos", "3", "--stage", "mixed", "--seed", "4", "--out", str(row_dir),
                 "--json"]) == 0
    capsys.readouterr()
    assert main(["identify", "embryos", "--row", f"gastrula={row_dir}"]) == 2
    err = capsys.readouterr().err
    assert "its row was punctured as --stage mixed (a simulated row), not gastrula" in err
    assert "a mixed row holds every stage" in err


def test_too_few_punctures_for_a_stage_is_refused(tmp_path, capsys):
    row_dir = tmp_path / "row"
    assert main(["rig", "puncture", "--embryos", "2", "--seed", "4", "--out", str(row_dir), "--json"]) == 0
    capsys.readouterr()
    assert main(["identify", "embryos", "--row", f"gastrula={row_dir}"]) == 2
    assert "stage 'gastrula': 2 punctures that tore and were measured (valid: at least 3" in capsys.readouterr().err


def test_a_trace_from_any_rig_gives_the_same_chorion_as_the_record(tmp_path, capsys):
    """A CSV of t, f_mN, y_um per puncture (another rig's, its force 2 mN off zero): the supervisor's own rule
    finds the contact and the rupture, the approach's median tares it, and the chorion is the record's (the
    stiffness to 1e-4, the rupture force to the tare's 0.05 mN); three such traces fit from the command."""
    res, embryos = _rig_row("gastrula", 3, mode="position")
    paths = []
    for i, p in enumerate(res.punctures):
        path = tmp_path / f"trace{i}.csv"
        np.savetxt(path, np.column_stack([p["t"], p["f"] * 1e3 + 2.0, p["y"] * 1e6]), delimiter=",",
                   header="t,f_mN,y_um", comments="")
        paths.append(path)
        rec = chorion_of(p["t"], p["y"], p["f"], p.events, flexure_n_per_m=1e4, laser_delay_samples=1)
        tr = trace_chorion(path, flexure_n_per_m=1e4, laser_delay_samples=1)
        assert tr.stiffness_n_per_m == pytest.approx(rec.stiffness_n_per_m, rel=1e-4)
        assert tr.rupture_force_n == pytest.approx(rec.rupture_force_n, abs=0.05e-3)
        assert tr.stiffness_n_per_m == pytest.approx(embryos[i].stiffness_n_per_m, rel=5e-3)
    args = [a for path in paths for a in ("--row", f"gastrula={path}")]
    assert main(["identify", "embryos", *args, "--laser-delay-samples", "1", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["stages"]["gastrula"]["embryos"] == 3
    k = np.exp(np.mean(np.log([e.stiffness_n_per_m for e in embryos])))
    assert obj["stages"]["gastrula"]["stiffness_n_per_mm"] * 1e3 == pytest.approx(k, rel=5e-3)
    bare = tmp_path / "bare.csv"
    bare.write_text("t,f_mN\n0,0\n0.001,0\n")
    assert main(["identify", "embryos", "--row", f"gastrula={bare}"]) == 2
    err = capsys.readouterr().err
    assert "y_um" in err and len(err.strip().splitlines()) == 1


def test_a_fit_beyond_an_embryo_files_ranges_is_not_written(tmp_path, capsys):
    """Traces of a chorion stiffer than an embryo file allows (a needle pressed on glass: 150 N/mm): refused in
    one line naming the key, and no file left."""
    paths = []
    for i in range(3):
        t = np.arange(300) * 1e-3
        x = 10e-6 + 200e-6 * t
        k_e, k_f, surface = 150e3 * (1 + 0.01 * i), 1e4, 14e-6
        tip = np.where(x > surface, (k_f * x + k_e * surface) / (k_f + k_e), x)
        f = k_f * (x - tip)
        f[75:] = 0.0  # a tear at 75 ms, near 100 mN
        f += 0.02e-3 * np.random.default_rng(i).standard_normal(t.size)
        path = tmp_path / f"glass{i}.csv"
        np.savetxt(path, np.column_stack([t, f * 1e3, x * 1e6]), delimiter=",", header="t,f_mN,y_um", comments="")
        paths.append(path)
    out = tmp_path / "glass.toml"
    args = [a for p in paths for a in ("--row", f"glass={p}")]
    assert main(["identify", "embryos", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "the fitted embryos are not a valid embryo file, not written" in err and "stiffness_n_per_mm" in err
    assert not out.exists() and len(err.strip().splitlines()) == 1
