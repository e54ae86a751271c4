"""CLI: JSON shapes, records written, and one-line errors without traceback for bad input."""

import json
import subprocess
import sys

import pytest

from cellpuncture.cli import main

TRACK_KEYS = {"controller", "reference", "rmse_um", "max_error_um", "nonlinearity_pct", "u_max_v",
              "steps", "sim_wall_s"}


def _run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_track_json(capsys):
    rc, out, _ = _run(capsys, "track", "--controller", "ff-pismc", "--reference", "sine", "--json")
    assert rc == 0
    obj = json.loads(out)
    assert TRACK_KEYS <= set(obj) and obj["steps"] == 20001
    assert obj["rmse_um"] < 0.05 and obj["u_max_v"] <= 120


def test_track_out_writes_record_and_plot(capsys, tmp_path):
    rc, _, _ = _run(capsys, "track", "--controller", "pid", "--reference", "triangle", "--out",
                    str(tmp_path), "--duration", "0.5")
    assert rc == 0 and (tmp_path / "run.h5").stat().st_size > 0 and (tmp_path / "run.png").exists()


def test_track_csv_and_toml(capsys, tmp_path):
    csv = tmp_path / "r.csv"
    csv.write_text("t,x_um\n0,10\n0.5,60\n1.0,20\n1.5,40\n")
    model = tmp_path / "m.toml"
    model.write_text("[plant]\nmass_kg = 0.025\n")
    rc, out, _ = _run(capsys, "track", "--controller", "pismc", "--reference", str(csv), "--model",
                      str(model), "--json")
    assert rc == 0 and json.loads(out)["steps"] == 15001


def test_controllers_json(capsys):
    rc, out, _ = _run(capsys, "controllers", "--json")
    assert set(json.loads(out)["controllers"]) == {"ff", "pid", "pismc", "ff-pid", "ff-pismc", "fontsm-tde",
                                                   "wang", "mb-fntsm", "mf-fntsm", "fpid-tde", "fpd-tde",
                                                   "jin", "hsia"}
    rc, out, _ = _run(capsys, "controllers")
    assert rc == 0 and "(7.12) [force]" in out and "(7.24) [force]" in out  # the tag printed, not taken for markup


BAD_ARGS = {
    "unknown-controller": (["track", "--controller", "lqr", "--reference", "sine"], "not registered"),
    "unknown-reference": (["track", "--controller", "pid", "--reference", "square"], "unknown"),
    "dt-not-number": (["track", "--controller", "pid", "--reference", "sine", "--dt", "fast"], "--dt"),
    "dt-zero": (["track", "--controller", "pid", "--reference", "sine", "--dt", "0"], "dt = 0"),
    "dt-negative": (["track", "--controller", "pid", "--reference", "sine", "--dt", "-1e-4"], "valid: 0 < dt"),
    "duration-negative": (["track", "--controller", "pid", "--reference", "sine", "--duration", "-1"],
                          "duration"),
    "missing-controller": (["track", "--reference", "sine"], "Missing option '--controller'"),
    "unknown-plant": (["track", "--controller", "pid", "--reference", "sine", "--plant", "book-ch9"],
                      "not in the catalogue"),
    "missing-plant-file": (["track", "--controller", "pid", "--reference", "sine", "--plant",
                            "nope.toml"], "does not exist"),
    "missing-csv": (["track", "--controller", "pid", "--reference", "nope.csv"], "cannot read"),
    "bad-disturbance": (["track", "--controller", "pid", "--reference", "sine", "--disturbance",
                         "quake"], "disturbance 'quake'"),
    "bad-noise": (["track", "--controller", "pid", "--reference", "sine", "--noise-um", "-1"],
                  "--noise-um"),
    "unknown-command": (["fly"], "No such command"),
    "unknown-option": (["track", "--controller", "pid", "--reference", "sine", "--speed", "2"],
                       "No such option"),
    "unknown-table": (["reproduce", "table-9.9"], "No such command"),
    "unknown-conditions": (["track", "--controller", "fpid-tde", "--reference", "sine", "--conditions",
                            "lab"], "conditions 'lab' are unknown (valid: sim, hil)"),
    "unknown-derivatives": (["track", "--controller", "fpid-tde", "--reference", "sine", "--derivatives",
                             "magic"], "derivatives = 'magic' is not valid"),
    "bad-tde-delay": (["track", "--controller", "fpid-tde", "--reference", "sine", "--tde-delay", "8"],
                      "tde_delay = 8 is out of range (valid: integer 0..7)"),
    "hysteresis-model-without-its-state": (["track", "--controller", "fpd-tde", "--reference", "sine",
                                            "--derivatives", "exact", "--hysteresis-model"],
                                           "hysteresis_model needs derivatives = 'red'"),
    "reproduce-bad-conditions": (["reproduce", "table-5.1", "--conditions", "lab"], "conditions 'lab'"),
    "table-4.1-bad-conditions": (["reproduce", "table-4.1", "--conditions", "x"], "conditions 'x'"),
    "reproduce-bad-plant": (["reproduce", "table-6.2", "--plant", "book-ch9"], "not in the catalogue"),
    "tde-delay-on-a-chapter-4-law": (["track", "--controller", "pid", "--reference", "sine", "--tde-delay", "9"],
                                     "tde_delay = 9 is out of range (valid: integer 0..7)"),
    "run-rate-zero": (["run", "--controller", "pid", "--reference", "sine", "--rate", "0"],
                      "--rate = 0.0 is out of range (valid: 10 <= rate <= 20000 Hz)"),
    "run-hil-port-zero": (["run", "--controller", "pid", "--reference", "sine", "--backend", "hil", "--port", "0"],
                          "--port = 0 is out of range (valid: 1..65535)"),
    "run-hil-port-too-big": (["run", "--controller", "pid", "--reference", "sine", "--backend", "hil", "--port",
                              "70000"], "--port = 70000 is out of range"),
    "hil-serve-rate-zero": (["hil", "serve", "--rate", "0"], "--rate = 0.0 is out of range"),
    "hil-serve-port": (["hil", "serve", "--port", "0"], "--port = 0 is out of range (valid: 1..65535)"),
}
for _argv in (["track", "--controller", "pid", "--reference", "sine"], ["puncture", "--embryos", "1"],
              ["way-out", "--embryos", "1"], ["biopsy", "--cells", "1"], ["reproduce", "table-9.1"],
              ["reproduce", "red"], ["experiment", "sweep", "--out", "x.csv"], ["reproduce", "identification"],
              ["design", "optimize"], ["hil", "serve"]):
    BAD_ARGS[f"negative-seed-{'-'.join(_argv[:2])}"] = ([*_argv, "--seed", "-1"],
                                                         "--seed = -1 is out of range (valid: a whole number >= 0)")


@pytest.mark.parametrize("case", sorted(BAD_ARGS))
def test_bad_cli_input_is_one_line(capsys, case):
    argv, needle = BAD_ARGS[case]
    rc, out, err = _run(capsys, *argv)
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and needle in err, err
    assert "Traceback" not in err and out == ""


OUT_COMMANDS = {
    "puncture": ["puncture", "--embryos", "1"],
    "way-out": ["way-out", "--embryos", "1"],
    "biopsy": ["biopsy", "--cells", "1"],
    "track": ["track", "--controller", "pid", "--reference", "sine"],
    "design-optimize": ["design", "optimize"],
    "reproduce-hybrid": ["reproduce", "hybrid"],
}


@pytest.mark.parametrize("cmd", sorted(OUT_COMMANDS))
def test_unwritable_out_dir_is_refused_before_the_work(capsys, tmp_path, cmd):
    """An --out under a file (or at one) is refused in one line as it is parsed: nothing is computed and then
    lost to a directory that cannot be written; the work would fail this test if it started."""
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory\n")
    for out, needle in ((blocker / "sub", "cannot write there (Not a directory)"),
                        (blocker, "is a file (valid: a directory, existing or not)")):
        rc, stdout, err = _run(capsys, *OUT_COMMANDS[cmd], "--out", str(out))
        assert rc == 2 and err.count("\n") == 1 and f"--out = '{out}'" in err and needle in err, err
        assert stdout == "" and "Traceback" not in err


def test_out_file_is_checked_before_the_experiment(capsys, tmp_path):
    rc, _, err = _run(capsys, "experiment", "sweep", "--out", str(tmp_path))
    assert rc == 2 and f"--out = '{tmp_path}' is a directory (valid: a file to write)" in err
    (tmp_path / "f.toml").write_text("")
    rc, _, err = _run(capsys, "identify", "all", "--sweep", "a.csv", "--sine", "b.csv", "--out",
                      str(tmp_path / "f.toml" / "x.toml"))
    assert rc == 2 and "is under a file" in err, err
    target = tmp_path / "new" / "deeper" / "sweep.csv"
    rc, _, _ = _run(capsys, "experiment", "sweep", "--out", str(target), "--duration", "0.05")
    assert rc == 0 and target.stat().st_size > 0 and list(target.parent.iterdir()) == [target]


def test_a_refused_command_leaves_no_out_directory_it_made(capsys, tmp_path):
    """--out is created as it is parsed; when a later option is refused (exit 2) the directories it
    made are removed while empty, and one that was there before stays."""
    made = tmp_path / "new" / "deeper"
    rc, _, err = _run(capsys, "puncture", "--embryos", "0", "--out", str(made))
    assert rc == 2 and "--embryos = 0" in err and list(tmp_path.iterdir()) == []
    rc, _, err = _run(capsys, "experiment", "sweep", "--out", str(made / "sweep.csv"), "--duration", "-1")
    assert rc == 2 and list(tmp_path.iterdir()) == [], err
    rc, _, err = _run(capsys, "rig", "puncture", "--out", str(tmp_path), "--mode", "gentle")
    assert rc == 2 and tmp_path.is_dir()  # it was there before
    (tmp_path / "keep").mkdir()
    (tmp_path / "keep" / "old.txt").write_text("x")
    rc, _, _ = _run(capsys, "rig", "puncture", "--out", str(tmp_path / "keep" / "sub"), "--stage", "x")
    assert rc == 2 and [p.name for p in (tmp_path / "keep").iterdir()] == ["old.txt"]


def test_bad_toml_through_the_cli(capsys, tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[plant]\nmass_kg = -2\n")
    rc, _, err = _run(capsys, "track", "--controller", "pid", "--reference", "sine", "--plant", str(p))
    assert rc == 2 and "mass_kg = -2 is out of range" in err and err.count("\n") == 1


def test_console_script_has_no_traceback():
    r = subprocess.run([sys.executable, "-m", "cellpuncture.cli", "track", "--controller", "x",
                        "--reference", "sine"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


TDE_ROW_KEYS = {"controller", "plant", "derivatives", "reference", "rmse_um", "max_error_um",
                "tde_error_max_mv", "u_max_v", "book_rmse_um", "book_max_error_um"}


@pytest.mark.parametrize("table", ["table-5.1", "table-6.2-hil"])
def test_reproduce_tde_table_json(capsys, tmp_path, table):
    rc, out, _ = _run(capsys, "reproduce", table, "--plant", "book-ch3-lightly-damped", "--json",
                      "--out", str(tmp_path))
    assert rc == 0
    obj = json.loads(out)
    assert obj["table"] == table.removeprefix("table-") and obj["conditions"] in ("sim", "hil")
    assert all(TDE_ROW_KEYS <= set(r) for r in obj["rows"]) and len(obj["rows"]) >= 8
    assert obj["checks"] and all((tmp_path / p.split("/")[-1]).exists() for p in obj["figures"])
    if table == "table-6.2-hil":
        # Jin's law at the full inertia is FPID-TDE (our L = 0), and worsens as the inertia is reduced
        sw = obj["inertia_sweep"]
        fpid = next(r["rmse_um"] for r in obj["rows"] if r["controller"] == "fpid-tde" and r["derivatives"] == "red")
        jin = [j["rmse_um"] for j in sw["jin"]]
        assert [j["mb_scale"] for j in sw["jin"]] == [1.0, 0.5, 0.3, 0.2]
        assert jin[0] == pytest.approx(fpid, rel=1e-6) and all(b > a for a, b in zip(jin, jin[1:]))
        assert sw["jin_worse_than_fpd_below"] == max(j["mb_scale"] for j in sw["jin"]
                                                     if j["rmse_um"] > sw["fpd_tde_rmse_um"])


def test_reproduce_red_json(capsys):
    rc, out, _ = _run(capsys, "reproduce", "red", "--json")
    obj = json.loads(out)
    assert rc == 0 and obj["test"] == "red" and len(obj["rows"]) == 10
    assert {"rmse_x", "rmse_v", "rmse_a", "max_x", "max_v", "max_a"} <= set(obj["rows"][0])


def test_track_hil_conditions(capsys):
    rc, out, _ = _run(capsys, "track", "--controller", "fontsm-tde", "--reference", "triangle-slow",
                      "--conditions", "hil", "--json")
    obj = json.loads(out)
    assert rc == 0 and obj["steps"] == 7201 and obj["rmse_um"] <= 0.1


def test_track_and_run_with_the_hysteresis_model(capsys):
    """``--hysteresis-model`` reaches the law from ``track`` and ``run``: FPD-TDE on the hil triangle
    is several times more accurate with it (README: 0.097 -> 0.030 um in simulation)."""
    rmse = {}
    for flag in ((), ("--hysteresis-model",)):
        rc, out, _ = _run(capsys, "track", "--controller", "fpd-tde", "--reference", "triangle-slow",
                          "--conditions", "hil", "--json", *flag)
        assert rc == 0
        rmse[flag] = json.loads(out)["rmse_um"]
    assert rmse[("--hysteresis-model",)] < 0.5 * rmse[()], rmse
    rc, out, _ = _run(capsys, "run", "--controller", "fpd-tde", "--reference", "triangle-slow",
                      "--duration", "2", "--hysteresis-model", "--json")
    obj = json.loads(out)
    assert rc == 0 and obj["stop_reason"] == "completed" and obj["rmse_um"] < 0.2, obj


def test_the_help_keeps_its_units_and_table_names(capsys):
    """Help texts are plain text: a unit in brackets ([s], [um], [kg]) and a rig file's table ([stage]) are
    printed, not read as console markup (Rich took ``[s]`` for strikethrough and dropped the others)."""
    for argv, needles in ((["track", "--help"], ("Length [s]", "Sensor noise std [um]", "TDE delay L [samples]")),
                          (["rig", "init", "--help"], ("[stage] table", "[force] table")),
                          (["identify", "linear", "--help"], ("[kg]",))):
        rc = main(argv)
        out = capsys.readouterr().out
        assert rc == 0 and all(n in " ".join(out.split()) for n in needles), (argv, out)


def test_a_group_without_its_command_prints_its_help(capsys):
    for argv, needle in (([], "rig "), (["rig"], "init ")):
        rc = main(argv)
        cap = capsys.readouterr()
        assert rc == 0 and cap.out.startswith("Usage: cellpuncture") and needle in cap.out and cap.err == "", cap
