"""Plant: exact Bouc-Wen jumps, exact ZOH, convergence to a fine continuous reference."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.piezo_stage import (bouc_wen_jump, derivatives, plant_step, rest_state,
                                            step_args, zoh_matrices)

BW = get_plant("book-ch3").stage


def _dh_du(h0, du, p=BW):
    """Reference: integrate dh/du = xi1 d - (xi2 sgn(du) + xi3 sgn(h)) h numerically."""
    sig = np.sign(du)

    def f(_, h):
        return [sig * (p.xi1 * p.d_m_per_v - (p.xi2 * sig + p.xi3 * np.sign(h[0])) * h[0])]

    sol = solve_ivp(f, (0, abs(du)), [h0], rtol=1e-12, atol=1e-16, max_step=0.05)
    return sol.y[0, -1]


@pytest.mark.parametrize("h0,du", [(0.0, 10.0), (0.0, -10.0), (3e-6, 25.0), (-3e-6, 25.0),
                                   (5e-6, -40.0), (-7e-6, 80.0), (2e-6, 0.3)])
def test_bouc_wen_jump_matches_numerical_integration(h0, du):
    p = BW
    h = bouc_wen_jump(h0, du, p.d_m_per_v, p.xi1, p.xi2, p.xi3)
    ref = _dh_du(h0, du)
    assert h == pytest.approx(ref, abs=1e-13), (h, ref)


@pytest.mark.parametrize("h0", [0.0, 4e-6, -4e-6, 7.3e-6, -7.3e-6])
@pytest.mark.parametrize("du", [1e-4, -1e-4, 5e-3, -5e-3, 0.05, -0.05])
def test_bouc_wen_small_jump_series_equals_closed_form(h0, du):
    """The per-sample fast path (series in z = k|du|) equals the exponential closed form."""
    p = BW
    h = bouc_wen_jump(h0, du, p.d_m_per_v, p.xi1, p.xi2, p.xi3)
    sig = np.sign(du)
    sh = sig if h0 == 0.0 else np.sign(h0)
    k = p.xi2 + sig * p.xi3 * sh
    a = sig * p.xi1 * p.d_m_per_v
    exact = h0 + (a - k * h0) * -np.expm1(-k * abs(du)) / k
    assert h - h0 == pytest.approx(exact - h0, rel=1e-12, abs=1e-22)


def test_bouc_wen_saturates_at_its_bound():
    p = BW
    h = bouc_wen_jump(0.0, 1000.0, p.d_m_per_v, p.xi1, p.xi2, p.xi3)
    assert h == pytest.approx(p.hysteresis_bound_m, rel=1e-9)
    assert p.hysteresis_bound_m == pytest.approx(7.35e-6, rel=0.01)  # "about 7 um" (EQUATIONS.md ch. 8)


def test_bouc_wen_jumps_compose():
    """Two half jumps equal one whole jump (exactness of the event-wise update)."""
    p = BW
    args = (p.d_m_per_v, p.xi1, p.xi2, p.xi3)
    for h0, du in [(-4e-6, 30.0), (4e-6, -30.0), (0.0, 12.0)]:
        one = bouc_wen_jump(h0, du, *args)
        two = bouc_wen_jump(bouc_wen_jump(h0, du / 2, *args), du / 2, *args)
        assert one == pytest.approx(two, abs=1e-15)


@pytest.mark.parametrize("name", ["book-ch3", "book-ch3-lightly-damped"])
def test_zoh_static_gain_and_poles(name):
    p = get_plant(name).stage
    phi, gamma = zoh_matrices(p, 1e-4)
    # steady state of x = phi x + gamma w is x = w / ke
    xs = np.linalg.solve(np.eye(2) - phi, gamma)
    assert xs[0] == pytest.approx(1 / p.stiffness_n_per_m, rel=1e-9)
    assert xs[1] == pytest.approx(0.0, abs=1e-12)
    ev = np.log(np.linalg.eigvals(phi).astype(complex)) / 1e-4
    ct = np.roots([p.mass_kg, p.damping_ns_per_m, p.stiffness_n_per_m])
    assert sorted(ev.real) == pytest.approx(sorted(ct.real), rel=1e-6)


def test_catalogue_poles_as_documented(printed, light):
    ct = np.sort(np.roots([printed.stage.mass_kg, printed.stage.damping_ns_per_m,
                           printed.stage.stiffness_n_per_m]).real)
    assert ct[1] == pytest.approx(-6.25, rel=0.01) and ct[0] == pytest.approx(-6.96e4, rel=0.01)
    assert light.stage.natural_frequency_hz == pytest.approx(105, abs=1)
    assert light.stage.damping_ratio == pytest.approx(0.052, abs=0.002)


def _drive(t):
    return 60 - 50 * np.cos(2 * np.pi * 2 * t), 50 * 2 * np.pi * 2 * np.sin(2 * np.pi * 2 * t)


def _continuous_reference(p, t_end):
    def f(t, z):
        u, ud = _drive(t)
        return derivatives(z, u, ud, 0.0, p)

    return solve_ivp(f, (0, t_end), [0.0, 0.0, 0.0], method="Radau", rtol=1e-10, atol=1e-14,
                     dense_output=True, max_step=1e-4)


def _stepped(p, dt, t_end):
    args = step_args(p, dt)
    n = int(round(t_end / dt))
    # x = x' = h = 0 with the drive's start value u(0) = 10 V already applied, as in the reference
    x, v, h, ul = 0.0, 0.0, 0.0, _drive(0.0)[0]
    out = np.empty(n + 1)
    out[0] = x
    for k in range(n):
        # hold the voltage of the middle of the step: a ZOH of the smooth drive without its
        # half-sample lag, so that the comparison isolates the plant's discretisation
        u, _ = _drive((k + 0.5) * dt)
        x, v, h = plant_step(x, v, h, ul, u, 0.0, *args)
        ul = u
        out[k + 1] = x
    return np.arange(n + 1) * dt, out


@pytest.mark.parametrize("name", ["book-ch3", "book-ch3-lightly-damped"])
def test_discretisation_converges_to_fine_continuous_reference(name):
    """At 1 ms and 0.1 ms the stepped plant approaches a Radau solution with a smooth drive."""
    p = get_plant(name).stage
    t_end = 0.5
    ref = _continuous_reference(p, t_end)
    errs = {}
    for dt in (1e-3, 1e-4, 1e-5):
        t, x = _stepped(p, dt, t_end)
        errs[dt] = np.max(np.abs(x - ref.sol(t)[0]))
    amp = np.max(np.abs(ref.sol(np.linspace(0, t_end, 500))[0]))
    assert errs[1e-3] < 0.01 * amp, (errs, amp)
    assert errs[1e-4] < 1e-3 * amp, (errs, amp)
    assert errs[1e-4] < errs[1e-3] / 5 and errs[1e-5] < errs[1e-4] / 5, errs


def test_rest_state_on_virgin_curve(light):
    p = light.stage
    u0, h0 = rest_state(p, 10e-6)
    assert p.d_m_per_v * u0 - h0 == pytest.approx(10e-6, rel=1e-9)
    assert 0 < h0 < p.hysteresis_bound_m
    assert rest_state(p, 0.0) == (0.0, 0.0)
