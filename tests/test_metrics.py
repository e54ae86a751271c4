"""Metrics against closed forms."""

import numpy as np
import pytest

from cellpuncture.core.metrics import max_error, nonlinearity, rmse, settling_time


def test_rmse_and_max_of_a_sine_error():
    t = np.linspace(0, 1, 100001)
    xd = np.zeros_like(t)
    x = 2e-6 * np.sin(2 * np.pi * 5 * t)
    assert rmse(xd, x) == pytest.approx(2e-6 / np.sqrt(2), rel=1e-4)
    assert max_error(xd, x) == pytest.approx(2e-6, rel=1e-6)


def test_nonlinearity_ignores_gain_and_offset():
    xd = np.linspace(0, 100e-6, 1001)
    assert nonlinearity(xd, 0.97 * xd + 3e-6) == pytest.approx(0.0, abs=1e-12)
    # a bow of height b on a straight line: the LS line sits between, deviation known in closed form
    s = np.linspace(-1, 1, 20001)
    xd = 50e-6 * (s + 1)
    x = xd + 1e-6 * s ** 2
    # LS fit of s^2 on s is its mean 1/3: max deviation max(|1 - 1/3|, |0 - 1/3|) = 2/3 um
    assert nonlinearity(xd, x) == pytest.approx((2 / 3) * 1e-6 / 100e-6, rel=1e-3)


def test_settling_time_of_a_decaying_exponential():
    t = np.arange(0, 2, 1e-4)
    e = np.where(t >= 1.0, 1e-5 * np.exp(-(t - 1.0) / 0.01), 0.0)
    # 2 % band: exp(-ts/tau) = 0.02 -> ts = tau ln 50
    assert settling_time(t, e, 1.0) == pytest.approx(0.01 * np.log(50), abs=2e-4)
    assert settling_time(t, np.where(t >= 1.0, 1e-5, 0.0), 1.0) == np.inf
