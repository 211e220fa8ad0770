"""The Kalman speed filter: 20 Hz bandwidth, measured by a sweep of the block."""

import math

import numpy as np
import pytest

from stepper_control.kalman import SpeedFilter as _SpeedFilter
from stepper_control.kalman import bandwidth_hz, speed_response
from stepper_sim.config import validate_section


def SpeedFilter(values=None):
    return _SpeedFilter(validate_section("speed_filter", values))


def swept_gain(filt, f_hz, amp=0.05, periods=12):
    """|omega_hat| / |omega| of the block driven by theta = pi + amp sin(2 pi f t)."""
    ts = filt.p.ts
    n = int(periods / f_hz / ts)
    t = np.arange(n) * ts
    theta = math.pi + amp * np.sin(2 * math.pi * f_hz * t)
    w_hat = np.array([filt.step(th)[1] for th in theta])
    tail = slice(n // 2, n)  # steady state: last half
    ref = np.exp(-2j * math.pi * f_hz * t[tail])
    est = 2 * np.mean(w_hat[tail] * ref)  # complex amplitude at f
    return abs(est) / (amp * 2 * math.pi * f_hz)


@pytest.mark.parametrize("model", ["constant_velocity", "constant_acceleration"])
def test_bandwidth_is_20_hz(model):
    f = SpeedFilter({"model": model})
    assert bandwidth_hz(f.p.K[: f.p.order, None]) == pytest.approx(20.0, rel=0.10)
    assert swept_gain(SpeedFilter({"model": model}), 20.0) == pytest.approx(
        1 / math.sqrt(2), rel=0.10
    )


def test_two_state_filter_is_a_20_hz_butterworth():
    f = SpeedFilter()
    for fr in (2.0, 10.0, 40.0):
        butter = 1 / math.sqrt(1 + (fr / 20.0) ** 4)
        assert swept_gain(SpeedFilter(), fr) == pytest.approx(butter, rel=0.05)
        assert abs(speed_response(f.p.K[:2, None], fr)[0]) == pytest.approx(butter, rel=0.05)


def test_constant_speed_is_estimated_without_bias():
    f = SpeedFilter()
    q = 2 * math.pi / 4000
    for k in range(8000):  # 2 rad/s through the quantiser
        th = math.pi + 2.0 * k * f.p.ts
        _, w = f.step(math.floor(th / q) * q)
    assert w == pytest.approx(2.0, rel=0.02)
