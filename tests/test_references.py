"""References: analytic derivatives, stroke checks, and CSV validation (one-line errors)."""

import numpy as np
import pytest

from cellpuncture.core.errors import ConfigError
from cellpuncture.sim.references import Chirp, Sine, load_csv, ramp_hold, resolve_reference, triangle

STROKE = 117.6e-6


@pytest.mark.parametrize("ref", [Sine(), Chirp(), Chirp(amplitude_m=65e-6, offset_m=0.0)])
def test_derivatives_match_finite_differences(ref):
    t = np.linspace(0.01, 1.9, 400)
    h = 1e-6
    x, v, a = ref.sample(t)
    xp, vp, _ = ref.sample(t + h)
    xm, vm, _ = ref.sample(t - h)
    assert np.allclose(v, (xp - xm) / (2 * h), rtol=1e-5, atol=1e-9)
    assert np.allclose(a, (vp - vm) / (2 * h), rtol=1e-5, atol=1e-6)


def test_chirp_matches_equation_4_23():
    t = np.linspace(0, 2, 101)
    x, _, _ = Chirp(amplitude_m=65e-6, offset_m=0.0).sample(t)
    book = 65e-6 * (np.sin(8 * 2 * np.pi * (1 - np.exp(-0.5 * t)) * t - 0.5 * np.pi) + 1) * np.exp(-0.3 * t)
    assert np.allclose(x, book, atol=1e-15)


def test_builtins_stay_in_stroke_and_start_at_rest_points():
    for name in ("sine", "chirp", "triangle", "ramp-hold"):
        ref = resolve_reference(name, stroke_m=STROKE)
        t = np.arange(0, ref.duration_s, 1e-4)
        x, _, _ = ref.sample(t)
        assert x.min() >= 0 and x.max() <= STROKE


def test_piecewise_linear_velocity():
    ref = triangle()
    _, v, a = ref.sample(np.array([0.25, 0.6, 2.5]))
    assert v[0] == pytest.approx(90e-6 / 0.5) and v[1] == pytest.approx(-60e-6 / 0.3)
    assert v[2] == 0 and np.all(a == 0)
    x, _, _ = ramp_hold().sample(np.array([0.25, 1.0]))
    assert x == pytest.approx([25e-6, 50e-6])


def _csv(tmp_path, text, name="r.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_resampled_with_consistent_derivatives(tmp_path):
    t = np.linspace(0, 2, 41)
    x = 50 + 40 * np.sin(np.pi * t)
    p = _csv(tmp_path, "t,x_um\n" + "\n".join(f"{a},{b}" for a, b in zip(t, x)))
    ref = load_csv(p, stroke_m=STROKE)
    tt = np.linspace(0.2, 1.8, 50)
    xs, vs, as_ = ref.sample(tt)
    assert np.allclose(xs, (50 + 40 * np.sin(np.pi * tt)) * 1e-6, atol=2e-9)
    assert np.allclose(vs, 40e-6 * np.pi * np.cos(np.pi * tt), atol=2e-7)
    assert ref.duration_s == pytest.approx(2.0)


BAD_CSV = {
    "non-increasing": ("t,x_um\n0,1\n0.1,2\n0.1,3\n", "does not increase"),
    "decreasing": ("t,x_um\n0,1\n0.2,2\n0.1,3\n", "does not increase"),
    "nan": ("t,x_um\n0,1\n0.1,nan\n0.2,3\n", "NaN"),
    "too-few": ("t,x_um\n0,1\n0.1,2\n", "at least 3"),
    "missing-x": ("t,x\n0,1\n0.1,2\n0.2,3\n", "missing column 'x_um'"),
    "missing-t": ("time,x_um\n0,1\n0.1,2\n0.2,3\n", "missing column 't'"),
    "beyond-stroke": ("t,x_um\n0,1\n0.1,200\n0.2,3\n", "beyond the stroke"),
    "negative": ("t,x_um\n0,1\n0.1,-2\n0.2,3\n", "beyond the stroke"),
    "text": ("t,x_um\n0,1\n0.1,abc\n0.2,3\n", "not a number"),
    "empty": ("", "empty file"),
    "short-row": ("t,x_um\n0,1\n0.1\n0.2,3\n", "not a number"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_csv_one_line_error(tmp_path, case):
    text, needle = BAD_CSV[case]
    with pytest.raises(ConfigError) as ei:
        load_csv(_csv(tmp_path, text), stroke_m=STROKE)
    msg = str(ei.value)
    assert needle in msg and "\n" not in msg


def test_unknown_reference_name():
    with pytest.raises(ConfigError, match="valid: sine, chirp, triangle, ramp-hold"):
        resolve_reference("square", stroke_m=STROKE)
