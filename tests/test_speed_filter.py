"""The Kalman speed filter: its gain, its cut-off, its response and its lag."""

import math

import numpy as np
import pytest

from stepper_control.kalman import SpeedFilter as _SpeedFilter
from stepper_control.kalman import speed_filter_params, speed_response
from stepper_sim.config import validate_section

TS = 2.5e-4
R = (2 * math.pi / 4000) ** 2 / 12  # quantisation variance of the 1000 ppr encoder [rad^2]
MODELS = {"constant_velocity": 2, "constant_acceleration": 3}
FREQS = np.array([0.25, 0.5, 1.0, 1.75, 3.0, 5.0, 10.0, 15.0, 20.0])


def SpeedFilter(**values):
    return _SpeedFilter(validate_section("speed_filter", values))


def gain(f):
    """The filter's Kalman gain as a column (order x 1)."""
    return f.p.K[: f.p.order, None]


def swept(filt, f_hz, amp=0.05, periods=12):
    """Complex omega_hat / omega of the block driven by theta = pi + amp sin(2 pi f t)."""
    n = int(periods / f_hz / TS)
    t = np.arange(n) * TS
    theta = math.pi + amp * np.sin(2 * math.pi * f_hz * t)
    w_hat = np.array([filt.step(th)[1] for th in theta])
    tail = slice(n // 2, n)  # steady state: last half, whole periods of f
    m = (n - n // 2) // round(1 / f_hz / TS) * round(1 / f_hz / TS)
    tail = slice(n - m, n)
    est = 2 * np.mean(w_hat[tail] * np.exp(-2j * math.pi * f_hz * t[tail]))
    # the true speed is amp w cos(w t) = Re(amp w e^{jwt}): its phasor is amp w
    return est / (amp * 2 * math.pi * f_hz)


def group_delay(K, f, df=1e-4):
    """-d(phase)/d(omega) of the speed response [s]."""
    up, down = speed_response(K, f + df)[0], speed_response(K, f - df)[0]
    return -(np.angle(up) - np.angle(down)) / (2 * math.pi * 2 * df)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_gain_is_the_fixed_point_of_the_riccati_recursion(model):
    """K against the Kalman recursion iterated to convergence (no scipy Riccati solver):
    white noise w = (2 pi f_c)^(2n) r Ts on the n-th derivative, variance r on the angle."""
    n, fc = MODELS[model], 20.0
    f = SpeedFilter(model=model, bandwidth_hz=fc)
    F = np.array(
        [
            [TS ** (j - i) / math.factorial(j - i) if j >= i else 0.0 for j in range(n)]
            for i in range(n)
        ]
    )
    # process noise: integral over one sample of the white input on the last state
    Q = (
        np.array(
            [
                [
                    TS ** (2 * n - 1 - i - j)
                    / ((2 * n - 1 - i - j) * math.factorial(n - 1 - i) * math.factorial(n - 1 - j))
                    for j in range(n)
                ]
                for i in range(n)
            ]
        )
        * (2 * math.pi * fc) ** (2 * n)
        * R
        * TS
    )
    H = np.zeros((1, n))
    H[0, 0] = 1.0
    P = np.eye(n)
    for _ in range(200000):
        K = P @ H.T / (H @ P @ H.T + R)
        P_next = F @ (P - K @ H @ P) @ F.T + Q
        if np.allclose(P_next, P, rtol=1e-13, atol=0):
            break
        P = P_next
    np.testing.assert_allclose(gain(f)[:, 0], (P @ H.T / (H @ P @ H.T + R))[:, 0], rtol=1e-6)


@pytest.mark.parametrize("model", sorted(MODELS))
@pytest.mark.parametrize("fc", [20.0, 40.0])
def test_cut_off_is_the_radius_of_a_butterworth_pole_pattern(model, fc):
    """The filter's poles, mapped to s = ln(z) / Ts, lie on a circle of radius 2 pi f_c at
    the angles of an n-th order Butterworth pattern (the definition of the cut-off)."""
    n = MODELS[model]
    p = speed_filter_params({"model": model, "bandwidth_hz": fc, "encoder_ppr": 1000})
    K = p.K[:n, None]
    F = np.array(
        [
            [TS ** (j - i) / math.factorial(j - i) if j >= i else 0.0 for j in range(n)]
            for i in range(n)
        ]
    )
    H = np.eye(1, n)
    s = np.log(np.linalg.eigvals((np.eye(n) - K @ H) @ F).astype(complex)) / TS
    np.testing.assert_allclose(np.abs(s), 2 * math.pi * fc, rtol=0.02)
    butterworth = np.exp(1j * math.pi * (2 * np.arange(n) + n + 1) / (2 * n))  # left half plane
    np.testing.assert_allclose(
        np.sort_complex(s / np.abs(s)), np.sort_complex(butterworth), atol=0.02
    )


def test_two_state_filter_is_a_butterworth_low_pass_at_its_cut_off():
    """For n = 2 the radius is also the -3 dB frequency of the speed estimate:
    |H| = 1 / sqrt(1 + (f / f_c)^4)."""
    f = SpeedFilter(model="constant_velocity", bandwidth_hz=20.0)
    butter = 1 / np.sqrt(1 + (FREQS / 20.0) ** 4)
    np.testing.assert_allclose(np.abs(speed_response(gain(f), FREQS)), butter, rtol=0.02)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_the_block_has_the_response_of_its_transfer_function(model):
    """Magnitude and phase from 0.25 to 20 Hz: a sweep of the block itself against
    (I - A z^-1)^-1 K from its matrices."""
    tf = speed_response(gain(SpeedFilter(model=model)), FREQS)
    sw = np.array([swept(SpeedFilter(model=model), fr) for fr in FREQS])
    np.testing.assert_allclose(np.abs(sw), np.abs(tf), rtol=2e-3)
    np.testing.assert_allclose(np.angle(sw), np.angle(tf), atol=2e-3)


def test_three_state_filter_lags_a_fifth_of_the_two_state_filter_or_less():
    """Group delay at the reference's harmonics (0.25-1.75 Hz), both at the same cut-off."""
    ca = gain(SpeedFilter(model="constant_acceleration", bandwidth_hz=20.0))
    cv = gain(SpeedFilter(model="constant_velocity", bandwidth_hz=20.0))
    for fr in (0.25, 0.5, 1.0, 1.75):
        assert group_delay(cv, fr) == pytest.approx(11.2e-3, rel=0.02)
        assert 0.0 < group_delay(ca, fr) <= group_delay(cv, fr) / 5
    default = gain(SpeedFilter())  # the sets' filter (the default cut-off)
    assert max(group_delay(default, fr) for fr in (0.25, 1.0, 1.75)) < 0.1e-3


def test_constant_acceleration_is_followed_without_error():
    """theta = pi + a t^2 / 2: the 3-state estimate of omega = a t has no steady-state error;
    the 2-state estimate lags by a constant a sqrt(2) / omega_c."""
    a = 3.0
    t = np.arange(8000) * TS
    theta = math.pi + 0.5 * a * t**2
    ca = SpeedFilter(model="constant_acceleration", bandwidth_hz=20.0)
    cv = SpeedFilter(model="constant_velocity", bandwidth_hz=20.0)
    e_ca = np.array([ca.step(th)[1] for th in theta]) - a * t
    e_cv = np.array([cv.step(th)[1] for th in theta]) - a * t
    assert np.max(np.abs(e_ca[-2000:])) < 1e-9 * a
    # a 2nd-order Butterworth tracker lags a ramp by sqrt(2) / omega_c
    assert np.mean(e_cv[-2000:]) == pytest.approx(-a * math.sqrt(2) / (2 * math.pi * 20), rel=0.05)


def test_constant_speed_through_the_quantiser_is_estimated_without_bias():
    f = SpeedFilter()
    q = 2 * math.pi / 4000
    w = [f.step(math.floor((math.pi + 2.0 * k * TS) / q) * q)[1] for k in range(8000)]
    assert np.mean(w[-4000:]) == pytest.approx(2.0, rel=1e-3)


@pytest.mark.parametrize("model", sorted(MODELS))
def test_a_motor_at_rest_is_estimated_at_rest_from_the_first_sample(model):
    """The filter starts where the encoder says, at zero speed and acceleration: a constant
    angle gives exactly that angle and zero speed at every step, the first included."""
    f = SpeedFilter(model=model)
    out = np.array([f.step(1.2345) for _ in range(2000)])
    assert np.all(out[:, 0] == 1.2345) and np.all(out[:, 1] == 0.0)
