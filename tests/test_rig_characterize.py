"""The rig's built-in test: noise and drift at rest, the open-loop loop's width against a quasi-static
Bouc-Wen loop, the positioning part, a part that stops, and the CLI."""

import json

import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.control import make_controller
from cellpuncture.core.errors import ConfigError
from cellpuncture.experiments.characterize import CharacterizeSettings, characterize
from cellpuncture.hardware.backends.sim import SimRig
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.sim.conditions import get_conditions
from cellpuncture.sim.references import resolve_reference

LIGHT = get_plant("book-ch3-lightly-damped")
HIL_PLANT = get_conditions("hil").apply(LIGHT)


class Creeping:
    """A rig whose displacement reading creeps by ``rate`` [m/s] on the rig's clock (the model has no
    creep), or goes NaN after ``nan_after`` reads."""

    def __init__(self, rig, rate=0.0, nan_after=None):
        self.rig, self.rate, self.nan_after, self.reads = rig, rate, nan_after, 0
        self.actuator, self.displacement, self.clock = rig.actuator, self, rig.clock
        self.u0 = rig.u0

    def read(self, timeout_s):
        self.reads += 1
        y, t = self.rig.displacement.read(timeout_s)
        if self.nan_after is not None and self.reads > self.nan_after:
            return float("nan"), t
        return y + self.rate * t, t

    def close(self):
        pass


def quasi_static_width(st, low, high, n=200_000):
    """The largest gap between the falling and rising branches of ``x = d u - h`` with the Bouc-Wen
    ``dh/du = sign(du) xi1 d - (xi2 + sign(du) xi3 sign(h)) h``, two cycles from h = 0, the second measured."""
    ph = np.linspace(0.0, 4.0 * np.pi, 2 * n + 1)
    u = low + (high - low) * 0.5 * (1.0 - np.cos(ph))
    h = np.zeros_like(u)
    for i in range(1, u.size):
        du = u[i] - u[i - 1]
        s = np.sign(du)
        h[i] = h[i - 1] + (s * st.xi1 * st.d_m_per_v - (st.xi2 + s * st.xi3 * np.sign(h[i - 1])) * h[i - 1]) * abs(du)
    x = st.d_m_per_v * u - h
    rise, fall = slice(n, n + n // 2 + 1), slice(n + n // 2, 2 * n + 1)
    grid = np.linspace(low + 1.0, high - 1.0, 500)
    xr = np.interp(grid, u[rise], x[rise])
    xf = np.interp(grid, u[fall][::-1], x[fall][::-1])
    return float(np.max(xf - xr)), float(x[n:].max() - x[n:].min())


def run(rig, settings=CharacterizeSettings()):
    ctrl = make_controller(settings.controller, LIGHT, conditions="hil")
    ref = resolve_reference(settings.reference, stroke_m=HIL_PLANT.stroke_m)
    return characterize(rig, 1000.0, HIL_PLANT, ctrl, ref, realtime=False, settings=settings)


def test_the_built_in_test_measures_the_simulated_rig():
    """Noise: the laser's 0.01 um and its 0.02 um steps, sqrt(s^2 + q^2/12); drift: none (the model has
    no creep); the loop: the quasi-static Bouc-Wen loop's width and span within 5 % (1 Hz is 1 % of the
    105 Hz resonance; the laser's 1 ms delay widens the loop by its slope, about 0.2 um)."""
    res = run(SimRig(HIL_PLANT, 1e-3))
    f = res.summary()
    sens = HIL_PLANT.sensor
    assert f["noise_um"] == pytest.approx(np.hypot(sens.noise_m, sens.resolution_m / np.sqrt(12)) * 1e6, rel=0.15)
    assert abs(f["drift_um_per_s"]) < 0.005 and f["rest_position_um"] == pytest.approx(10.0, abs=0.05)
    width, span = quasi_static_width(HIL_PLANT.stage, 0.0, 80.0)
    assert f["hysteresis_um"] == pytest.approx(width * 1e6, rel=0.05)
    assert f["span_um"] == pytest.approx(span * 1e6, rel=0.05)
    assert f["hysteresis_percent"] == pytest.approx(100 * width / span, rel=0.05)
    assert f["gain_um_per_v"] == pytest.approx(span / 80.0 * 1e6, rel=0.05)
    # the stage starts at 0 V where the sine left it, held up by the remanent hysteresis: x = -h there
    assert f["tracking_start_error_um"] == pytest.approx(res.sine.data.x[-1] * 1e6, abs=0.1)
    assert 0 < f["tracking_rmse_um"] < 0.2 and f["tracking_max_error_um"] < 1.0 and not res.safe_stop
    assert res.sine.data.n == 2001 and res.rest.data.n == 2001


def test_drift_is_the_slope_of_the_rest():
    res = run(Creeping(SimRig(HIL_PLANT, 1e-3), rate=0.5e-6))  # 0.5 um/s of creep
    assert res.summary()["drift_um_per_s"] == pytest.approx(0.5, rel=0.02)


def test_a_part_that_stops_safely_ends_the_test_with_what_it_measured():
    rig = Creeping(SimRig(HIL_PLANT, 1e-3), nan_after=2501 + 600 + 500 + 1000)  # NaN in the sine
    res = run(rig)
    s = res.summary()
    assert res.safe_stop and s["stop_reason"] == "sine: sensor returned NaN" and res.tracking is None
    assert "noise_um" in s and "hysteresis_um" not in s


def test_bad_settings_are_refused_with_nothing_written():
    rig = Creeping(SimRig(HIL_PLANT, 1e-3))
    for kw, needle in ((dict(hold_s=0.1), "--hold-s = 0.1 is out of range"),
                       (dict(cycles=1), "--cycles = 1 is out of range"),
                       (dict(high_v=200.0), "--high-v = 200.0 is out of range")):
        with pytest.raises(ConfigError, match=needle):
            run(rig, CharacterizeSettings(**kw))
    assert rig.reads == 0


def test_rig_characterize_cli(capsys, tmp_path):
    rc = main(["rig", "characterize", "--json", "--out", str(tmp_path)])
    obj = json.loads(capsys.readouterr().out)
    keys = {"noise_um", "drift_um_per_s", "span_um", "gain_um_per_v", "hysteresis_um", "hysteresis_percent",
            "tracking_rmse_um", "tracking_max_error_um", "lateness_p99_us", "overruns", "safe_stop", "stop_reason"}
    assert rc == 0 and keys <= set(obj) and len(obj["files"]) == 3
    assert (tmp_path / "sine.csv").exists() and (tmp_path / "positioning.h5").exists()
    rc = main(["identify", "hysteresis", "--data", str(tmp_path / "sine.csv"), "--json", "--linear",
               str(_linear(tmp_path))])
    assert rc == 0 and json.loads(capsys.readouterr().out)["d_m_per_v"] == pytest.approx(9.8e-7, rel=0.05)
    rc = main(["rig", "characterize", "--cycles", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "--cycles = 1 is out of range" in err and err.count("\n") == 1


def _linear(tmp_path):
    p = tmp_path / "linear.toml"
    p.write_text("[plant]\nmass_kg = 0.023\ndamping_ns_per_m = 1.6\nstiffness_n_per_m = 10000.0\n")
    return p


def test_a_reading_that_never_moves_has_no_loop():
    """A stuck sensor (the DAQ stand-in's): span 0, the width and percentage None (valid JSON), no NaN."""
    from cellpuncture.experiments.characterize import loop_figures
    from cellpuncture.identification.data import IdentificationData

    t = np.arange(2001) * 1e-3
    u = 40.0 * (1 - np.cos(2 * np.pi * t))
    f = loop_figures(IdentificationData(t, u, np.full_like(t, 50e-6)), 1000, 0.0, 80.0)
    assert f["span_um"] == 0.0 and f["hysteresis_um"] == 0.0 and f["hysteresis_percent"] is None
    json.loads(json.dumps(f), parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
