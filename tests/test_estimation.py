"""Estimation: Grünwald–Letnikov operators against closed forms; the RED against exact derivatives."""

from math import gamma

import numpy as np
import pytest

from cellpuncture.core.errors import ConfigError
from cellpuncture.estimation import FractionalOperator, RobustExactDifferentiator, gl_derivative, red_gains
from cellpuncture.estimation.fractional import gl_weights
from cellpuncture.reproduce.red import signal_5_19, signal_ch6

DT = 1e-4
T = np.arange(0, 1.0 + DT / 2, DT)


@pytest.mark.parametrize("q,k", [(0.5, 2), (0.9, 1), (0.1, 1), (1.9, 3), (-0.5, 1), (-0.1, 2), (-1.0, 2)])
def test_gl_matches_power_law_closed_form(q, k):
    """D^q t^k = Gamma(k+1) / Gamma(k+1-q) t^(k-q) (first order in h: 1e-4 relative here)."""
    d = gl_derivative(T ** k, DT, q)
    exact = gamma(k + 1) / gamma(k + 1 - q) * T[-1] ** (k - q)
    assert d[-1] == pytest.approx(exact, rel=1e-3)


def test_gl_order_limits():
    f = np.sin(3 * T) + T
    assert np.allclose(gl_derivative(f, DT, 0.0), f, rtol=0, atol=1e-12)  # order 0: identity
    d1 = gl_derivative(f, DT, 1.0)
    assert np.allclose(d1[1:], np.diff(f) / DT, rtol=0, atol=1e-9)  # order 1: backward difference
    i1 = gl_derivative(f, DT, -1.0)
    assert np.allclose(i1, np.cumsum(f) * DT, rtol=1e-12, atol=1e-12)  # order -1: running sum


def test_gl_weights_recursion_and_sign():
    w = gl_weights(0.9, 6)
    assert w[0] == 1.0 and w[1] == pytest.approx(-0.9)
    assert w[2] == pytest.approx(-0.9 * (1 - 1.9 / 2))
    assert np.all(w[1:] < 0)  # for 0 < q < 1 every later weight is negative
    assert np.all(gl_weights(-0.5, 50) > 0)  # an integral: all positive


def test_online_operator_equals_truncated_definition():
    f = np.sin(7 * T) * np.exp(-T)
    for q, n in [(0.9, 300), (-0.1, 64), (1.5, 1000)]:
        op = FractionalOperator(q, DT, n)
        online = op.run(f)
        offline = gl_derivative(f, DT, q, memory=n)
        assert np.max(np.abs(online - offline)) <= 1e-9 * np.max(np.abs(offline))
        op.reset()
        stepped = np.array([op.step(x) for x in f[:400]])
        assert np.allclose(stepped, online[:400], rtol=1e-12, atol=1e-12)


def test_short_memory_converges_to_full_memory():
    """Truncating the memory costs less as it grows (tail of the weights ~ N^-q)."""
    f = 1.0 + np.sin(5 * T)
    full = gl_derivative(f, DT, 0.5)
    errs = [abs(gl_derivative(f, DT, 0.5, memory=n)[-1] - full[-1]) for n in (100, 1000, 5000)]
    assert errs[0] > errs[1] > errs[2]


@pytest.mark.parametrize("kwargs", [dict(order=0.5, dt=0.0), dict(order=0.5, dt=1e-4, memory=0),
                                    dict(order=0.5, dt=1e-4, memory=2.5), dict(order=float("nan"), dt=1e-4)])
def test_fractional_operator_rejects_bad_settings(kwargs):
    with pytest.raises(ConfigError):
        FractionalOperator(**kwargs)


def test_red_gains_are_the_books_5_18():
    L = 7.0
    assert red_gains(2, L) == pytest.approx([3 * L ** (1 / 3), 1.5 * L ** 0.5, 1.1 * L])


@pytest.mark.parametrize("bad", [dict(order=0, lipschitz=1.0), dict(order=6, lipschitz=1.0),
                                 dict(order=2, lipschitz=0.0), dict(order=2, lipschitz=float("inf"))])
def test_red_rejects_bad_settings(bad):
    with pytest.raises(ConfigError):
        RobustExactDifferentiator(**bad)


def test_red_on_a_parabola_has_the_discrete_accuracy():
    """Third derivative 0 <= L: after convergence the error of f^(i) is of order L tau^(3-i)."""
    L = 100.0
    errs = {}
    for dt in (1e-3, 1e-4):
        t = np.arange(0, 3, dt)
        x = 3.0 + 2.0 * t - 4.0 * t ** 2
        z = RobustExactDifferentiator(L).fit(x, dt).estimates_
        keep = t > 1.5
        errs[dt] = [np.max(np.abs(z[keep, 0] - x[keep])), np.max(np.abs(z[keep, 1] - (2.0 - 8.0 * t[keep]))),
                    np.max(np.abs(z[keep, 2] + 8.0))]
        assert errs[dt][2] <= 2 * L * dt
        assert errs[dt][1] <= 20 * L * dt ** 2
    ratio = [errs[1e-3][i] / errs[1e-4][i] for i in range(3)]
    assert ratio[0] > 500 and ratio[1] > 30 and ratio[2] > 4


@pytest.mark.parametrize("dt,tol", [(1e-4, (1e-8, 1e-4, 0.2)), (1e-3, (1e-5, 1e-2, 2.0))])
def test_red_on_the_books_signal_5_19(dt, tol):
    """Noise free, L = 300 >= |x'''|: errors of x, x', x'' after 0.5 s, stable at both steps."""
    t = np.arange(0, 5, dt)
    x, v, a, _ = signal_5_19(t)
    z = RobustExactDifferentiator(300.0).fit(x, dt).estimates_
    keep = t > 0.5
    for i, truth in enumerate((x, v, a)):
        assert np.max(np.abs(z[keep, i] - truth[keep])) < tol[i]


def test_red_with_noise_follows_levants_accuracy_scaling():
    """With noise eps the x'' error grows like eps^(1/3): 1000x the noise, about 10x the error."""
    t = np.arange(0, 5, 1e-4)
    x, v, a, _ = signal_ch6(t)
    rng = np.random.default_rng(3)
    n = rng.standard_normal(t.size)
    keep = t > 0.5
    errs = []
    for eps in (1e-5, 1e-2):
        z = RobustExactDifferentiator(2.4e4).fit(x + eps * n, 1e-4).estimates_
        errs.append(np.sqrt(np.mean((z[keep, 2] - a[keep]) ** 2)))
    assert 3 < errs[1] / errs[0] < 30


def test_red_order_three_estimates_the_jerk():
    t = np.arange(0, 4, 1e-4)
    x, v, a, j = signal_5_19(t)
    z = RobustExactDifferentiator(3000.0, order=3).fit(x, 1e-4).estimates_
    keep = t > 1.0
    assert z.shape == (t.size, 4)
    assert np.max(np.abs(z[keep, 2] - a[keep])) < 0.05
    assert np.max(np.abs(z[keep, 3] - j[keep])) < 0.1 * np.max(np.abs(j))


def test_red_rejects_bad_signals():
    red = RobustExactDifferentiator(1.0)
    with pytest.raises(ConfigError):
        red.fit(np.array([0.0, np.nan, 1.0]), 1e-3)
    with pytest.raises(ConfigError):
        red.fit(np.array([0.0, 1.0]), 0.0)


# --- the needle observer -------------------------------------------------------------------------

def _free_needle(k, c, m, q0, qd0, t):
    """Closed form of m q'' + c q' + k q = 0 from (q0, qd0) [m, m/s]: (q, q') at times t."""
    s = -c / (2 * m)
    w = np.sqrt(k / m - s * s)
    b = (qd0 - s * q0) / w
    q = np.exp(s * t) * (q0 * np.cos(w * t) + b * np.sin(w * t))
    qd = np.exp(s * t) * ((s * q0 + w * b) * np.cos(w * t) + (s * b - w * q0) * np.sin(w * t))
    return q, qd


@pytest.mark.parametrize("dt,conv_steps", [(1e-4, 8), (1e-3, 1)])
def test_needle_observer_is_deadbeat_and_predicts_the_free_ring(dt, conv_steps):
    from cellpuncture.estimation.needle import needle_observer_params, needle_observer_step
    k, c, m = 1e4, 0.18, 2e-3  # the default sensor's flexure and needle: 356 Hz, damping ratio 0.02
    p = needle_observer_params(m, c, k, dt, conv_steps * dt)
    n = 40 * conv_steps
    t = np.arange(n + 1) * dt
    q, qd = _free_needle(k, c, m, 8e-6, 5e-3, t)
    f = k * q + c * qd
    z = np.array([0.0, 0.0])  # a wrong start: the needle at rest, unloaded
    pred = np.empty(n)
    for i in range(n):
        pred[i] = needle_observer_step(p, z, 0.0, f[i], 1.0 if i % conv_steps == 0 else 0.0)
    # after two conversions the state is exact: every later step's mean force is the ring's
    after = 2 * conv_steps
    mean = 0.5 * (f[:-1] + f[1:])  # the trapezoid of the true force over each step
    assert np.max(np.abs(pred[after:] - mean[after:])) < 1e-9 * np.max(np.abs(f))
    assert np.max(np.abs(pred[:after] - mean[:after])) > 0.01 * np.max(np.abs(f))  # wrong before
    np.testing.assert_allclose(z, [q[-1], qd[-1]], rtol=1e-8, atol=1e-15)


def test_needle_observer_starts_exactly_from_two_readings():
    from cellpuncture.estimation.needle import needle_observer_params, needle_observer_start
    k, c, m, dt = 1e4, 0.18, 2e-3, 1e-4
    p = needle_observer_params(m, c, k, dt, 8 * dt)
    t = np.array([0.0, 7 * dt])
    q, qd = _free_needle(k, c, m, -3e-6, 12e-3, t)
    f = k * q + c * qd
    z = np.zeros(2)
    needle_observer_start(p, z, f[0], f[1], 7)
    np.testing.assert_allclose(z, [q[1], qd[1]], rtol=1e-8)
    needle_observer_start(p, z, f[0], f[1], 0)  # no interval: from the reading, at rest
    assert z[0] == pytest.approx(f[1] / k) and z[1] == 0.0


@pytest.mark.parametrize("field,value", [("mass_kg", 0.0), ("stiffness_n_per_m", -1.0), ("dt_s", float("nan")),
                                         ("damping_ns_per_m", -0.1), ("conversion_s", 0.0)])
def test_needle_observer_rejects_bad_parameters(field, value):
    from cellpuncture.estimation.needle import needle_observer_params
    kw = {"mass_kg": 2e-3, "damping_ns_per_m": 0.18, "stiffness_n_per_m": 1e4, "dt_s": 1e-4, "conversion_s": 8e-4}
    kw[field] = value
    with pytest.raises(ConfigError, match=field):
        needle_observer_params(**kw)
