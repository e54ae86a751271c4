"""Plant/model TOML files: defaults, round trip, and one-line errors naming key, value and range."""

from dataclasses import replace

import pytest

from cellpuncture.core.config import plant_to_toml, resolve_plant
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.sensors import DisplacementSensorParams


def _toml(tmp_path, text, name="p.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_missing_keys_take_default_values(tmp_path, light):
    cfg = resolve_plant(_toml(tmp_path, "[plant]\nmass_kg = 0.03\n[sensor]\nresolution_um = 0.02\n"))
    assert cfg.stage.mass_kg == 0.03
    assert cfg.stage.stiffness_n_per_m == light.stage.stiffness_n_per_m
    assert cfg.sensor.resolution_m == pytest.approx(2e-8)
    assert cfg.amplifier == light.amplifier


def test_round_trip(tmp_path, printed):
    text = plant_to_toml(printed)
    cfg = resolve_plant(_toml(tmp_path, text))
    assert cfg.stage == printed.stage and cfg.amplifier == printed.amplifier
    assert cfg.sensor.delay_samples == printed.sensor.delay_samples


def test_catalogue_names_resolve(printed):
    assert resolve_plant("book-ch3").stage == printed.stage


BAD_TOML = {
    "unknown-key": ("[plant]\nmas_kg = 1\n", "unknown key 'mas_kg' in [plant]"),
    "unknown-table": ("[plnt]\nmass_kg = 1\n", "unknown table [plnt]"),
    "wrong-type": ('[plant]\nmass_kg = "heavy"\n', "mass_kg = 'heavy' has the wrong type"),
    "bool": ("[plant]\nmass_kg = true\n", "wrong type"),
    "negative-mass": ("[plant]\nmass_kg = -1.0\n", "mass_kg = -1.0 is out of range (valid: 0 < value <= 100"),
    "zero-stiffness": ("[plant]\nstiffness_n_per_m = 0\n", "stiffness_n_per_m = 0 is out of range"),
    "nan": ("[plant]\nd_m_per_v = nan\n", "d_m_per_v = nan is out of range"),
    "huge-d": ("[plant]\nd_m_per_v = 1.0\n", "valid: 0 < value <= 0.001"),
    "float-delay": ("[sensor]\ndelay_samples = 1.5\n", "delay_samples = 1.5 must be an integer"),
    "negative-delay": ("[sensor]\ndelay_samples = -1\n", "delay_samples = -1 is out of range"),
    "vmin-above-vmax": ("[amplifier]\nv_min = 130.0\n", "v_min = 130 must be below v_max = 120"),
    "dac-bits": ("[amplifier]\ndac_bits = 64\n", "dac_bits = 64 is out of range"),
    "syntax": ("[plant\nmass_kg = 1\n", "invalid TOML"),
    "not-a-table": ("plant = 3\n", "plant must be a table"),
    "negative-noise": ("[sensor]\nnoise_um = -0.1\n", "noise_um = -0.1 is out of range"),
}


@pytest.mark.parametrize("case", sorted(BAD_TOML))
def test_bad_toml_one_line_error(tmp_path, case):
    text, needle = BAD_TOML[case]
    with pytest.raises(ConfigError) as ei:
        resolve_plant(_toml(tmp_path, text))
    msg = str(ei.value)
    assert needle in msg, msg
    assert "\n" not in msg


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        resolve_plant(str(tmp_path / "nope.toml"))
    with pytest.raises(ConfigError, match="not in the catalogue"):
        resolve_plant("book-ch9")


def test_seeds_and_output_paths_are_checked_in_the_api(tmp_path, monkeypatch):
    """The checks the CLI's --seed and --out use, and the campaigns and the emulator that call them."""
    import numpy as np

    from cellpuncture.biopsy.campaign import run_biopsy
    from cellpuncture.core.errors import check_seed
    from cellpuncture.core.files import writable_dir, writable_file
    from cellpuncture.hardware.backends.hil import HilRig, check_port, serve
    from cellpuncture.puncture.campaign import CampaignSpec

    assert check_seed(0) == 0 and check_seed(np.int64(7)) == 7 and check_seed(2**80) == 2**80
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ConfigError, match=r"--seed = .* is out of range \(valid: a whole number >= 0\)"):
            check_seed(bad)
    with pytest.raises(ConfigError, match="--seed = -2"):
        CampaignSpec(embryos=1, seed=-2).validate()
    with pytest.raises(ConfigError, match="--seed = -3"):
        run_biopsy(cells=1, seed=-3)
    d = writable_dir(tmp_path / "a" / "b")
    assert d.is_dir() and list(d.iterdir()) == []  # the probe leaves nothing behind
    assert writable_file(tmp_path / "c" / "f.csv") == tmp_path / "c" / "f.csv" and (tmp_path / "c").is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        writable_dir(tmp_path / "file", "out")
    with pytest.raises(ConfigError, match="is a directory"):
        writable_file(tmp_path / "a")
    import os

    real_access = os.access  # root may write anything, so the read-only answer is the system's, patched
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p).endswith("file") else real_access(p, mode))
    with pytest.raises(ConfigError, match=r"cannot write there \(the file is read-only\)"):
        writable_file(tmp_path / "file")
    monkeypatch.undo()
    assert check_port(np.int32(47000)) == 47000
    for bad in (0, 65536, -1, 4.7e4):
        with pytest.raises(ConfigError, match=r"--port = .* is out of range \(valid: 1..65535\)"):
            check_port(bad)
    from cellpuncture.plant.catalogue import DEFAULT_PLANT
    cfg = resolve_plant(DEFAULT_PLANT)
    with pytest.raises(ConfigError, match="--port = 0"):
        HilRig(0, cfg)
    with pytest.raises(ConfigError, match="--rate = 0"):
        serve(47001, cfg, rate_hz=0.0)
    with pytest.raises(ConfigError, match="--seed = -1"):
        serve(47001, cfg, seed=-1)


@pytest.mark.parametrize("make, needle", [
    (lambda st, amp: replace(st, mass_kg=-0.023), "mass_kg = -0.023 is out of range (valid: 0 < value <= 100 kg)"),
    (lambda st, amp: replace(st, stiffness_n_per_m=float("nan")), "stiffness_n_per_m = nan is out of range"),
    (lambda st, amp: replace(st, xi2=float("inf")), "xi2 = inf is out of range (valid: 0 <= value <= 10 1/V)"),
    (lambda st, amp: replace(amp, v_min=130.0), "v_min = 130.0 V must be below v_max = 120.0 V"),
    (lambda st, amp: replace(amp, dac_bits=2.5), "dac_bits = 2.5 must be an integer"),
    (lambda st, amp: DisplacementSensorParams(noise_m=-1e-9), "noise_m = -1e-09 is out of range"),
    (lambda st, amp: DisplacementSensorParams(delay_samples=-1), "delay_samples = -1 is out of range"),
])
def test_plant_parameters_are_checked_in_the_python_api_too(make, needle):
    """What a plant file is refused, a parameter set built in Python is refused too (same ranges)."""
    p = get_plant("book-ch3")
    with pytest.raises(ConfigError) as e:
        make(p.stage, p.amplifier)
    assert needle in str(e.value)
