"""Amplifier (limits, slew, DAC step) and laser sensor (resolution, range, delay)."""

import numpy as np
import pytest

from cellpuncture.plant.amplifier import AmplifierParams, amplifier_output
from cellpuncture.plant.sensors import DisplacementSensorParams, sensor_reading


def test_amplifier_limits_and_nan():
    a = AmplifierParams().kernel_args(1e-4)
    assert amplifier_output(150.0, 0.0, *a) == 120.0
    assert amplifier_output(-5.0, 0.0, *a) == 0.0
    assert amplifier_output(float("nan"), 50.0, *a) == 0.0


def test_dac_step_of_the_books_card():
    amp = AmplifierParams(dac_bits=16)
    lsb = amp.kernel_args(1e-4)[3]
    assert lsb == pytest.approx(10 / 65536 * 12)  # 1.83 mV at the piezo
    u = amplifier_output(50.0004, 0.0, *amp.kernel_args(1e-4))
    assert abs(u - 50.0004) <= lsb / 2 and u / lsb == pytest.approx(round(u / lsb))


def test_nan_command_under_a_slew_limit_falls_at_the_slew_rate():
    a = AmplifierParams(slew_v_per_s=1e4).kernel_args(1e-4)  # 1 V per step
    assert amplifier_output(float("nan"), 10.0, *a) == pytest.approx(9.0)
    assert amplifier_output(float("nan"), 0.5, *a) == 0.0


def test_slew_limit():
    a = AmplifierParams(slew_v_per_s=1e4).kernel_args(1e-4)
    assert amplifier_output(100.0, 10.0, *a) == pytest.approx(11.0)
    assert amplifier_output(0.0, 10.0, *a) == pytest.approx(9.0)


def test_sensor_resolution_and_range():
    s = DisplacementSensorParams(resolution_m=0.02e-6).kernel_args()
    y = sensor_reading(1.234567e-6, 0.0, *s)
    assert y == pytest.approx(1.24e-6, abs=1e-15)
    assert sensor_reading(5e-3, 0.0, *s) == pytest.approx(3e-3)
    assert sensor_reading(-5e-3, 0.0, *s) == pytest.approx(-3e-3)


def test_sensor_noise_scales_draws():
    s = DisplacementSensorParams(noise_m=1e-8).kernel_args()
    draws = np.random.default_rng(1).standard_normal(20000)
    ys = np.array([sensor_reading(1e-5, d, *s) for d in draws])
    assert np.std(ys) == pytest.approx(1e-8, rel=0.03)
