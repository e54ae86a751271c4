"""The chapter 5-6 TDE controllers: contract, identities, tracking, robustness to model error."""

from dataclasses import replace

import numpy as np
import pytest

from cellpuncture.control import make_controller
from cellpuncture.control.conformance import check_controller
from cellpuncture.control.fontsm import make_fontsm
from cellpuncture.control.fpid import make_fpid
from cellpuncture.control.gains import TDE_TUNING
from cellpuncture.control.registry import TDE_CONTROLLERS
from cellpuncture.control.tde import P_MB, TDEOptions, tde_error_v, zoh2
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.catalogue import PlantConfig
from cellpuncture.plant.piezo_stage import zoh_matrices
from cellpuncture.sim.conditions import get_conditions
from cellpuncture.sim.engine import simulate
from cellpuncture.sim.references import Sine, sine_slow, triangle_slow


def _rmse_um(run):
    return float(np.sqrt(np.mean(run.error ** 2))) * 1e6


@pytest.mark.parametrize("conditions", ["sim", "hil"])
@pytest.mark.parametrize("name", TDE_CONTROLLERS)
def test_tde_controllers_conform(name, conditions, light):
    check_controller(make_controller(name, light, conditions=conditions))


@pytest.mark.parametrize("name", ["book-ch3", "book-ch3-lightly-damped"])
@pytest.mark.parametrize("dt", [1e-4, 1e-3])
def test_controllers_zoh_matches_the_plants(name, dt, light, printed):
    st = (printed if name == "book-ch3" else light).stage
    phi, gamma = zoh_matrices(st, dt)
    got = zoh2(st.mass_kg, st.damping_ns_per_m, st.stiffness_n_per_m, dt)
    assert np.allclose(got, [*phi.ravel(), *gamma], rtol=1e-9, atol=0)


def test_model_based_equals_model_free_at_the_nominal_inertia(light):
    """With L = 0 (ours: the state of this sample) and mb = m/(kd), (5.16) and (5.39) are one law.

    Only rounding separates them, which the terminal term (not Lipschitz at e = 0) slowly
    amplifies: equal to 1 uV over the first 0.2 s, and the same accuracy over the run.
    """
    ref = sine_slow()
    t = TDE_TUNING["sim"]
    runs = [simulate(make_fontsm(n, light, replace(t.fontsm, mb_scale=1.0), TDEOptions("exact")), ref,
                     light, duration_s=2.0) for n in ("fontsm-tde", "wang")]
    assert np.allclose(runs[0]["u"][:2000], runs[1]["u"][:2000], rtol=0, atol=1e-6)
    assert _rmse_um(runs[0]) == pytest.approx(_rmse_um(runs[1]), rel=0.1)


def test_at_the_books_delay_model_free_misses_the_change_of_the_model_terms(light):
    """At the book's L = 1 the model-free law's TDE error exceeds the model-based one's.

    Same gains, mb = m/(kd), exact state: the laws then differ by the one-sample change of
    ``(b x' + k x)/kd``, which the model-based law computes and the model-free one takes from
    the sample before.  On the 0.5 Hz sine that change is about ``x' dt / d`` [V] (the
    stiffness term dominates), so the extra error in quadrature is ``rms(x') dt / d``.
    """
    from cellpuncture.control.fpid import make_fpid
    from cellpuncture.control.tde import P_MB, tde_error_v

    ref, dt = sine_slow(), 1e-4
    t = TDE_TUNING["sim"]
    rms = {}
    for lag in (0, 1):
        for n in ("fpid-tde", "jin"):
            c = make_fpid(n, light, t.fpid, TDEOptions("exact", tde_delay=lag))
            run = simulate(c, ref, light, dt=dt)
            te = tde_error_v(run.signals, light, light, model_free=n == "jin", mb=float(c.params[P_MB]))
            rms[lag, n] = float(np.sqrt(np.nanmean(te[500:] ** 2)))
            if lag == 1 and n == "jin":
                v_rms = float(np.sqrt(np.mean(run["v"][500:] ** 2)))
    assert rms[0, "jin"] == pytest.approx(rms[0, "fpid-tde"], rel=0.02)  # one law
    extra = np.sqrt(rms[1, "jin"] ** 2 - rms[1, "fpid-tde"] ** 2)
    assert extra == pytest.approx(v_rms * dt / light.stage.d_m_per_v, rel=0.3)
    assert 2.0 < rms[1, "jin"] / rms[1, "fpid-tde"] < 5.0  # the book: 10 mV against 3 mV


@pytest.mark.parametrize("name,derivatives,bound_um", [
    ("fontsm-tde", "exact", 1e-4), ("fontsm-tde", "red", 1e-4),
    ("fpid-tde", "exact", 2e-4), ("fpid-tde", "red", 2e-4),
    ("mb-fntsm", "red", 1e-4), ("jin", "red", 2e-4),
])
def test_tracking_in_simulation(name, derivatives, bound_um, light):
    """0.1 ms, ideal sensor, 0.5 Hz 10-100 um sine: sub-angstrom RMSE (Tables 5.1, 6.2)."""
    run = simulate(make_controller(name, light, conditions="sim", derivatives=derivatives), sine_slow(),
                   light, dt=1e-4)
    assert run.completed
    assert _rmse_um(run) < bound_um


def test_the_literal_red_on_the_measurement_fails(light):
    """The RED on the raw position (kinks of x'' at every held sample) leaves the TDE loop far off."""
    good = simulate(make_controller("fpid-tde", light), sine_slow(), light, duration_s=1.0)
    raw = simulate(make_controller("fpid-tde", light, derivatives="red-raw"), sine_slow(), light,
                   duration_s=1.0)
    assert _rmse_um(raw) > 100 * _rmse_um(good)


@pytest.mark.parametrize("name", ["fontsm-tde", "fpid-tde", "mb-fntsm"])
def test_tracking_under_hil_conditions(name, light):
    """1 ms, 0.02 um sensor with noise, 16-bit DAC, one sample of delay: at most 0.1 um RMSE."""
    cond = get_conditions("hil")
    run = simulate(make_controller(name, light, conditions="hil"), triangle_slow(), cond.apply(light),
                   dt=cond.dt_s, seed=0)
    assert run.completed
    assert _rmse_um(run) <= 0.1
    assert np.all((run["u"] >= 0) & (run["u"] <= 120))


def test_tde_error_is_small_against_the_control(light):
    """The TDE error stays a small fraction of the 0-110 V law (book: ~3 mV of 60 V)."""
    c = make_controller("fpid-tde", light)
    run = simulate(c, sine_slow(), light, dt=1e-4)
    te = tde_error_v(run.signals, light, light, model_free=False, mb=float(c.params[P_MB]))
    assert np.nanmax(np.abs(te[100:])) < 0.02
    assert run["u"].max() > 100


def _scaled(p: PlantConfig, **factors) -> PlantConfig:
    st = p.stage
    return replace(p, name="scaled", stage=replace(st, **{k: getattr(st, k) * v for k, v in factors.items()}))


ALL = ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m", "d_m_per_v", "xi1", "xi2", "xi3")
SINGLE = [{k: f} for k in ALL for f in (0.7, 1.3)] + [{k: f for k in ALL} for f in (0.7, 1.3)]
"""Each parameter off by -30 % and +30 %, and all of them together."""

CORNERS = [dict(mass_kg=a, stiffness_n_per_m=b, d_m_per_v=c) for a in (0.7, 1.3) for b in (0.7, 1.3)
           for c in (0.7, 1.3)]
"""The corners of (M, ke, d): the input gain kd/m is off by up to 2.4x, beyond the 2x that
time-delay control tolerates in theory (0 < M_nominal (kd/m)_true / kd_nominal < 2)."""


def _worst(name, conditions, light, cases, hysteresis_model=False):
    cond = get_conditions(conditions)
    ref = Sine(amplitude_m=25e-6, offset_m=40e-6, frequency_hz=0.5, duration_s=2.0)  # fits d x 0.7
    worst = 0.0
    for f in cases:
        plant = cond.apply(_scaled(light, **f))
        ctrl = make_controller(name, light, conditions=conditions, hysteresis_model=hysteresis_model)
        run = simulate(ctrl, ref, plant, dt=cond.dt_s)
        assert run.completed, f
        assert np.all(np.isfinite(run["u"])) and run["u"].min() >= 0 and run["u"].max() <= 120, f
        worst = max(worst, _rmse_um(run))
    return worst


@pytest.mark.parametrize("conditions", ["sim", "hil"])
@pytest.mark.parametrize("name", TDE_CONTROLLERS)
def test_tde_controllers_survive_30_percent_model_error(name, conditions, light):
    """True plant off by +/-30 % in each parameter and in all at once: tracks, within 0-120 V.

    Bound: 0.5 um, or twice the controller's own error on the exact model where that is
    larger (Hsia's, without a reaching term, has 0.44 um under hil conditions).
    """
    nominal = _worst(name, conditions, light, [{}])
    worst = _worst(name, conditions, light, SINGLE)
    assert worst < max(0.5, 2 * nominal), (worst, nominal)


@pytest.mark.parametrize("conditions", ["sim", "hil"])
@pytest.mark.parametrize("name", TDE_CONTROLLERS)
def test_tde_controllers_stay_bounded_at_the_corners(name, conditions, light):
    """At the corners of (M, ke, d) +/-30 % nothing diverges and the voltage stays in range."""
    assert _worst(name, conditions, light, CORNERS) < 10.0


MODEL_BASED = ("fontsm-tde", "mb-fntsm", "fpid-tde", "fpd-tde")


@pytest.mark.parametrize("conditions", ["sim", "hil"])
@pytest.mark.parametrize("name", MODEL_BASED)
def test_the_hysteresis_model_in_the_law_survives_30_percent_model_error(name, conditions, light):
    """With the nominal hysteresis in the law (its feedforward inverted on the nominal model,
    which is now wrong by 30 % in each parameter, the hysteresis' included): the same
    bounds as the book's laws, and nothing diverges at the corners of (M, ke, d)."""
    nominal = _worst(name, conditions, light, [{}], hysteresis_model=True)
    worst = _worst(name, conditions, light, SINGLE, hysteresis_model=True)
    assert worst < max(0.5, 2 * nominal), (worst, nominal)
    assert _worst(name, conditions, light, CORNERS, hysteresis_model=True) < 10.0


def test_bad_tde_options_are_refused(light):
    with pytest.raises(ConfigError, match="derivatives"):
        make_controller("fpid-tde", light, derivatives="magic")
    with pytest.raises(ConfigError, match="conditions"):
        make_controller("fpid-tde", light, conditions="lab")
    for bad in (dict(tde_delay=-1), dict(tde_delay=8), dict(measurement_delay=5), dict(red_order=4),
                dict(lipschitz=-1.0)):
        with pytest.raises(ConfigError):
            make_fpid("fpid-tde", light, TDE_TUNING["sim"].fpid, TDEOptions(**bad))


@pytest.mark.parametrize("h_volts", [-7.4, -3.0, 0.0, 2.0, 7.4])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_hysteresis_slope_is_the_bouc_wen_share_of_a_small_step(light, h_volts, sign):
    """``(dh/du)/d`` from the closed form against the exact Bouc-Wen jump of a 1 mV step."""
    from cellpuncture.control.tde import hysteresis_slope
    from cellpuncture.plant.piezo_stage import bouc_wen_jump

    st = light.stage
    h = h_volts * st.d_m_per_v
    du = sign * 1e-3
    numeric = (bouc_wen_jump(h, du, st.d_m_per_v, st.xi1, st.xi2, st.xi3) - h) / (st.d_m_per_v * du)
    g = hysteresis_slope(h, du, st.d_m_per_v, st.xi1, st.xi2, st.xi3)
    assert g == pytest.approx(numeric, abs=1e-4)
    # just after a reversal from saturation the hysteresis takes 88 % of a step; at saturation, none
    h_sat = st.xi1 / (st.xi2 + st.xi3) * st.d_m_per_v
    assert hysteresis_slope(-h_sat, 1e-3, st.d_m_per_v, st.xi1, st.xi2, st.xi3) == pytest.approx(
        st.xi1 + (st.xi2 - st.xi3) * st.xi1 / (st.xi2 + st.xi3))
    assert 0.87 < hysteresis_slope(-h_sat, 1e-3, st.d_m_per_v, st.xi1, st.xi2, st.xi3) < 0.89
    assert hysteresis_slope(h_sat, 1e-3, st.d_m_per_v, st.xi1, st.xi2, st.xi3) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name,ratio", [("fpid-tde", 0.3), ("fontsm-tde", 0.8)])
def test_the_hysteresis_model_takes_the_hysteresis_out_of_the_tde_error(name, ratio, light):
    """On the exact model (sim, the sine), the law with the nominal hysteresis out of the lumped
    term leaves a smaller TDE error than the book's law, and tracks better (measured: FPID-TDE
    2.2 -> 0.11 mV RMS; FONTSM-TDE 2.3 -> 1.5 mV, whose reaching law's own small steps, left as
    the book's, keep the hysteresis' share of them in the TDE error)."""
    runs = {}
    for hm in (False, True):
        c = make_controller(name, light, hysteresis_model=hm)
        run = simulate(c, sine_slow(), light, dt=1e-4)
        te = tde_error_v(run.signals, light, light, model_free=False, mb=float(c.params[P_MB]))
        runs[hm] = (float(np.sqrt(np.nanmean(te[500:] ** 2))), _rmse_um(run))
    assert runs[True][0] < ratio * runs[False][0], runs
    assert runs[True][1] < runs[False][1], runs


def test_the_hysteresis_feedforward_is_the_exact_inverse_of_the_references_step(light):
    """The law's hysteresis term: the step ``inc`` it adds solves ``inc - (h(inc) - h)/d =
    vd dt / d`` with the exact Bouc-Wen jump, so the hysteresis model driven by it moves
    ``u - h/d`` by the reference's step, just after a reversal (88 % share) as at saturation."""
    from cellpuncture.control.tde import S_M, _tde_law_hysteresis
    from cellpuncture.plant.piezo_stage import bouc_wen_jump

    st = light.stage
    d = st.d_m_per_v
    c = make_controller("fpd-tde", light, hysteresis_model=True)
    h_sat = st.xi1 / (st.xi2 + st.xi3) * d
    for h0, vd in ((-h_sat, 50e-6), (h_sat, 50e-6), (h_sat, -50e-6), (0.0, -20e-6)):
        s = c.init(c.params, 40e-6, 40.0, 40e-6).copy()
        s[S_M + 13] = h0
        est, u_tde, u_smc = _tde_law_hysteresis(c.params, s, 0.0, 40e-6, 0.0, 0.0, vd, 1e-3, 40.0)
        # the law's output less the book's (the hysteresis held at h0) is inc - vd dt / d
        inc_extra = (u_tde + u_smc) - _book_output_with(c.params, s, h0)
        dur = vd * 1e-3 / d
        inc = dur + inc_extra
        assert inc - (bouc_wen_jump(h0, inc, d, st.xi1, st.xi2, st.xi3) - h0) / d == pytest.approx(
            dur, rel=1e-6)


def _book_output_with(p, s, h0):
    """The book's model-based output (5.16) from the residual the law just stored, h at h0."""
    from cellpuncture.control.tde import P_L, S_TDE

    m, k, d = p[0], p[2], p[3]
    r_hat = s[S_TDE + int(p[P_L])]
    return (k * 40e-6 - m * r_hat) / (k * d) + h0 / d  # (a_cmd = x' = 0, x = 40 um)


def test_the_hysteresis_model_needs_the_model_state(light):
    with pytest.raises(ConfigError, match="hysteresis_model needs derivatives"):
        make_controller("fpid-tde", light, derivatives="exact", hysteresis_model=True)
    # the model-free laws have no model to put it in: the same law
    a = make_controller("jin", light, hysteresis_model=True)
    b = make_controller("jin", light)
    ra, rb = (simulate(c, sine_slow(), light, duration_s=0.5) for c in (a, b))
    assert np.array_equal(ra["u"], rb["u"])


def test_corner_split_separates_the_corners_from_the_ramps():
    from cellpuncture.reproduce.tde_tables import corner_split
    from cellpuncture.sim.references import sine_slow, triangle_slow

    ref = triangle_slow()
    t = np.arange(0.0, ref.duration_s, 1e-3)
    inner = np.asarray(ref.times_s[1:-1])
    e = np.where(np.min(np.abs(t[:, None] - inner[None, :]), axis=1) < 0.05, 2e-7, 1e-8)
    corner, ramp = corner_split(t, e, ref)
    # half of each 0.2 s corner window carries 2e-7 m, the rest 1e-8 m; mid-ramp only 1e-8 m
    assert corner == pytest.approx(np.sqrt(0.5 * (2e-7) ** 2 + 0.5 * (1e-8) ** 2), rel=0.02)
    assert ramp == pytest.approx(1e-8)
    assert corner_split(t, e, sine_slow()) is None
