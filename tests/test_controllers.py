"""Controllers: the conformance contract, and closed-loop behaviour against closed forms."""

from dataclasses import replace

import numpy as np
import pytest

from cellpuncture.control import available_controllers, make_controller
from cellpuncture.control.conformance import check_controller
from cellpuncture.control.gains import PID_DEFAULT, PISMC_DEFAULT, DESIGN_BANDWIDTH_HZ
from cellpuncture.core.errors import ConfigError
from cellpuncture.plant.catalogue import PlantConfig
from cellpuncture.sim.engine import simulate
from cellpuncture.sim.references import Sine, ramp_hold


@pytest.mark.parametrize("name", sorted(available_controllers()))
def test_every_registered_controller_conforms(name, light):
    check_controller(make_controller(name, light))


def test_unknown_controller():
    with pytest.raises(ConfigError, match="valid: ff, pid"):
        make_controller("lqr", None)


def test_pid_gains_place_a_triple_pole(light):
    s = light.stage
    m, c, k, d = s.mass_kg, s.damping_ns_per_m, s.stiffness_n_per_m, s.d_m_per_v
    g = PID_DEFAULT
    poles = np.roots([m, c + k * d * g.kd, k * (1 + d * g.kp), k * d * g.ki])
    assert np.allclose(poles, -2 * np.pi * DESIGN_BANDWIDTH_HZ, rtol=1e-3)
    mb, cb = m / (k * d), c / (k * d)
    sp = np.roots([mb, cb + PISMC_DEFAULT.kp, PISMC_DEFAULT.ki])
    assert np.allclose(sp, -2 * np.pi * DESIGN_BANDWIDTH_HZ, rtol=1e-3)
    assert PISMC_DEFAULT.kr >= s.xi1 / (s.xi2 + s.xi3)  # Kr >= |E| with E the hysteresis h/d


def test_feedforward_is_exact_without_hysteresis(light):
    """With xi = 0 the inverse model (4.4) is the exact inverse: only the ZOH lag remains."""
    lin = PlantConfig("linear", replace(light.stage, xi1=0.0, xi2=0.0, xi3=0.0))
    ref = Sine()
    run = simulate(make_controller("ff", lin), ref, lin, dt=1e-4)
    # a held input lags by half a step: error ~ |v| dt / 2 at most
    vmax = ref.amplitude_m * 2 * np.pi * ref.frequency_hz
    assert run.summary()["max_error_m"] < 1.5 * vmax * 1e-4, run.summary()


def test_feedforward_error_is_hysteresis_sized(light):
    """The book's observer runs on u_d, so FF keeps an error below the hysteresis bound."""
    run = simulate(make_controller("ff", light), Sine(), light)
    s = run.summary()
    assert 0.2e-6 < s["max_error_m"] < light.stage.hysteresis_bound_m


@pytest.mark.parametrize("name", ["pid", "pismc", "ff-pid", "ff-pismc"])
def test_feedback_holds_a_ramp_hold_with_zero_steady_error(name, light):
    run = simulate(make_controller(name, light), ramp_hold(), light)
    e = run.error
    assert abs(e[-1]) < 1e-10, e[-1]
    assert run.completed


@pytest.mark.parametrize("name", ["pid", "pismc", "ff-pid", "ff-pismc"])
def test_feedback_rejects_model_mismatch(name, light):
    """Nominal model 30 % off in mass, stiffness and d: still tracks, voltage in range."""
    wrong = PlantConfig("wrong", replace(light.stage, mass_kg=light.stage.mass_kg * 1.3,
                                         stiffness_n_per_m=light.stage.stiffness_n_per_m * 0.7,
                                         d_m_per_v=light.stage.d_m_per_v * 1.3))
    run = simulate(make_controller(name, wrong), Sine(), light, model=wrong)
    s = run.summary()
    assert s["rmse_m"] < 1e-6 and 0 <= run["u"].min() and run["u"].max() <= 120


def test_voltage_never_leaves_the_amplifier_range(light):
    """A reference at the top of the stroke saturates; the applied voltage stays in 0-120 V."""
    ref = Sine(amplitude_m=55e-6, offset_m=60e-6)
    for name in available_controllers():
        run = simulate(make_controller(name, light), ref, light)
        assert run["u"].min() >= 0.0 and run["u"].max() <= 120.0


def _pismc_textbook(p, s, y, xd, vd, ad, dt, bias):
    """PISMC (4.10)-(4.16) step written as the book writes it (the kernel evaluates it rearranged)."""
    from cellpuncture.control.base import N_MODEL

    lam, kp, ki, kr, phi = p[N_MODEL:N_MODEL + 5]
    kd_ = p[2] * p[3]
    a = dt / (p[9] + dt)
    v = s[2] + a * ((y - s[1]) / dt - s[2])
    e, de = xd - y, vd - v
    sl = de + lam * e
    tau_m = p[0] / kd_ * (ad + lam * de) + p[1] / kd_ * (vd + lam * e) + y / p[3]
    sat = min(1.0, max(-1.0, sl / phi))
    i_new = s[0] + sl * dt
    u = bias + tau_m + kp * sl + ki * i_new + kr * sat
    if (u > p[8] and sl > 0) or (u < p[7] and sl < 0):
        u = bias + tau_m + kp * sl + ki * s[0] + kr * sat
        i_new = s[0]
    return min(p[8], max(p[7], u)), np.array([i_new, y, v]), (sl, tau_m)


@pytest.mark.parametrize("filter_s", [0.0, 2e-4])
def test_pismc_kernel_is_the_textbook_law_rearranged(light, filter_s):
    from cellpuncture.control.pismc import make_pismc

    c = make_pismc(light, replace(PISMC_DEFAULT, velocity_filter_s=filter_s))
    rng = np.random.default_rng(4)
    dt, saturated = 1e-4, 0
    for _ in range(400):
        s = np.array([rng.normal(0, 1e-5), rng.uniform(0, 100e-6), rng.normal(0, 1e-3)])
        y, xd = rng.uniform(0, 100e-6), rng.uniform(0, 100e-6)
        vd, ad = rng.normal(0, 1e-3), rng.normal(0, 0.1)
        u_ref, s_ref, (sl, tau_m) = _pismc_textbook(c.params, s.copy(), y, xd, vd, ad, dt, 0.0)
        sig = np.zeros(3)
        u = c.step(s, y, (xd, vd, ad), dt, sig)
        saturated += u_ref in (c.params[7], c.params[8])
        assert u == pytest.approx(u_ref, rel=1e-9, abs=1e-9)
        assert np.allclose(s, s_ref, rtol=1e-9, atol=1e-18)
        assert sig[0] == pytest.approx(sl, rel=1e-9, abs=1e-12) and sig[1] == pytest.approx(tau_m, rel=1e-9)
    assert 0 < saturated < 400  # both the linear and the anti-windup branches were exercised


def test_a_state_of_the_wrong_size_or_type_is_refused_not_read_past_its_end():
    """The compiled kernels have no bounds checks; Controller.step refuses what they would overrun."""
    from cellpuncture.control import make_controller
    from cellpuncture.core.errors import ConfigError
    from cellpuncture.plant.catalogue import get_plant

    c = make_controller("fpid-tde", get_plant("book-ch3"), conditions="hil")
    st = c.initial_state(10e-6, 0.0, (10e-6, 0.0, 0.0))
    ref = (10e-6, 0.0, 0.0)
    for bad in (np.zeros(3), st.astype(np.float32), list(st), st.astype(">f8")):
        with pytest.raises(ConfigError, match=rf"fpid-tde: the state must be a float64 array of {c.state_size} values"):
            c.step(bad, 10e-6, ref, 1e-3)
    with pytest.raises(ConfigError, match=r"signals must be a float64 array of at least 7 values, not float64 array "
                                          r"of shape \(2,\)"):
        c.step(st, 10e-6, ref, 1e-3, np.zeros(2))
    with pytest.raises(ConfigError, match="truth must be a float64 array of 3 values, not list"):
        c.step(st, 10e-6, ref, 1e-3, None, [0.0, 0.0, 0.0])
    assert 0.0 <= c.step(st, 10e-6, ref, 1e-3, np.zeros(7), np.full(3, np.nan)) <= 120.0
