"""The learning laws: Padé, projection, Fourier basis, open-loop learning, bad parameters."""
import math

import numpy as np
import pytest
from scipy.interpolate import pade

from stepper_control import laws
from stepper_control.controllers import CurrentController, PositionController
from stepper_control.learning import (FourierBasis, PadeEstimator, pade_coefficients, pade_polynomials,
                                      project, q_pi_roots, sat, phi_ramp)
from stepper_interfaces.params import ParameterError

TS = 2.5e-4


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
@pytest.mark.parametrize("m", [1, 3, 5, 7, 9])
def test_pade_coefficients_closed_form_and_scipy(m):
    ck = pade_coefficients(m)
    closed = [math.comb(m, k) * math.factorial(2 * m - k) / math.factorial(2 * m) for k in range(m + 1)]
    np.testing.assert_allclose(ck, closed, rtol=1e-15)
    # scipy's [m/m] Padé approximant of e^{-x}: numerator P_m(-x), denominator P_m(x)
    taylor = [(-1.0) ** k / math.factorial(k) for k in range(2 * m + 1)]
    p, q = pade(taylor, m, m)
    n_p, d_p, _ = pade_polynomials(m, 0.5)
    tol = 1e-6  # scipy solves an ill-conditioned system (rcond ~1e-20 at m = 9)
    np.testing.assert_allclose(p.coeffs / q.coeffs[-1], n_p / d_p[-1], rtol=tol, atol=1e-14)
    np.testing.assert_allclose(q.coeffs / q.coeffs[-1], d_p / d_p[-1], rtol=tol, atol=1e-14)


@pytest.mark.parametrize("m", [3, 7])
def test_q_pi_hurwitz_and_discrete_realisation_matches_continuous(m):
    assert np.max(q_pi_roots(m, 0.9, 4.0).real) < 0
    n_p, d_p, q = pade_polynomials(m, 0.9)
    num = np.trim_zeros(-(d_p + n_p), "f")
    num[np.abs(num) < 1e-14] = 0.0
    est = PadeEstimator(np.trim_zeros(num, "f"), q, 4.0, TS, derivative=True)
    assert np.max(np.abs(np.linalg.eigvals(est.A))) < 1.0               # stable
    harmonics = np.arange(0, m + 1) / 4.0                                 # k / T*
    harmonics[0] = 1e-3
    hd, hc = est.frequency_response(harmonics, TS), est.continuous_response(harmonics)
    np.testing.assert_allclose(np.abs(hd - hc) / np.abs(hc), 0.0, atol=0.01)
    # the delay model P(s) against e^{-s T*} = 1 at the first harmonic: better with m
    x = 2j * math.pi
    assert abs(np.polyval(n_p, x) / np.polyval(d_p, x) - 1) < (0.75 if m == 3 else 0.02)


def test_fourier_basis_is_orthonormal_over_a_period():
    b = FourierBasis(15, 4.0)
    t = np.arange(16000) * TS
    phi = np.array([b.at(x)[0] for x in t])
    np.testing.assert_allclose(phi.T @ phi / len(t), np.eye(15), atol=1e-9)
    ph, dph = b.at(0.3)
    num = (b.at(0.3 + 1e-6)[0] - b.at(0.3 - 1e-6)[0]) / 2e-6
    np.testing.assert_allclose(dph, num, rtol=1e-6, atol=1e-6)


def test_projection_keeps_the_ball_and_is_plain_inside():
    rng = np.random.default_rng(0)
    z = np.array([0.3, -0.2, 0.1])
    xi = rng.standard_normal(3)
    np.testing.assert_array_equal(project(xi, z, 0.5, 1.0), xi)        # inside the ball
    B, nu = 1.0, 0.5
    for _ in range(20000):                                             # a steady outward push
        z = z + 1e-3 * project(np.array([5.0, 3.0, -1.0]) + rng.standard_normal(3), z, nu, B)
        assert np.linalg.norm(z) <= B + nu + 1e-2
    assert np.linalg.norm(z) > B                                        # it did reach the border


def test_sat_and_phi():
    assert sat(0.5, 1.0, 0.2) == 0.5 and sat(-0.5, 1.0, 0.2) == -0.5
    assert sat(100.0, 1.0, 0.2) == pytest.approx(1.2) and sat(-100.0, 1.0, 0.2) == pytest.approx(-1.2)
    assert phi_ramp(0.0, 4.0) == 0.0 and phi_ramp(4.0, 4.0) == 1.0 and phi_ramp(2.0, 4.0) == 0.5


PERIOD, DT = 1.0, 1e-3


def disturbance(t):
    w = 2 * math.pi / PERIOD
    return 0.8 + 0.5 * math.sin(w * t) - 0.3 * math.cos(2 * w * t)


def per_period_rms(e):
    n = round(PERIOD / DT)
    return [float(np.sqrt(np.mean(e[i:i + n] ** 2))) for i in range(0, len(e), n)]


POSITION_CASES = {
    "adaptive_learning": dict(mu_q=50.0, n_fourier=5, bound_q=5.0, nu_q=1.0),
    "repetitive_pade": dict(pade_order=7, beta=0.99, mu_q=3.0, r_q=0.0, sign_b_c=1),
    "repetitive_delay": dict(mu_q=3.0, bound_q=5.0, delta_s=0.5, r_q=0.0, sign_b_c=1, q_filter_half_width=0),
}


@pytest.mark.parametrize("algo", sorted(POSITION_CASES))
def test_position_estimator_learns_a_periodic_signal(algo):
    """de/dt = -5 e + d(t) + estimate: the estimate learns -d(t)."""
    law = laws.POSITION_LAWS[algo](POSITION_CASES[algo], {"period_s": PERIOD}, DT)
    e, es = 0.0, []
    for k in range(12000):
        t = k * DT
        learn, _ = law.step(t, 0.0, e, 0.0, 0.0)
        e += DT * (-5.0 * e + disturbance(t) + learn)
        es.append(e)
    r = per_period_rms(np.array(es))
    assert r[9] < r[0] / 10, r


CURRENT_CASES = {
    "adaptive_learning": dict(mu_alpha=2.0, mu_delta=2.0, m_d=5, m_q=5, bound_qd=10.0, bound_qq=10.0,
                              nu_alpha=1.0, nu_delta=1.0, k_ed=200.0, k_eq=200.0),
    "repetitive_pade": dict(pade_order=7, beta=0.99, mu_alpha=40.0, mu_delta=40.0),
    "repetitive_delay": dict(mu_alpha=3.0, mu_delta=3.0, bound_qd=10.0, bound_qq=10.0, delta_s=1.0,
                             q_filter_half_width=0),
}


@pytest.mark.parametrize("algo", sorted(CURRENT_CASES))
def test_current_estimator_learns_a_periodic_voltage(algo):
    """L0 di/dt = -R i + v + q_hat - d(t), v = -k i: q_hat learns d(t)."""
    L0, R, k = 3.5e-3, 0.4, 9.0
    law = laws.CURRENT_LAWS[algo](CURRENT_CASES[algo], {"period_s": PERIOD, "rotor_teeth": 50,
                                                          "inductance_H": L0}, DT / 10)
    i, es = 0.0, []
    for n in range(120000):
        t = n * DT / 10
        v = -k * i
        qd, _ = law.step(t, i, 0.0, (0.0, i, 0.0, v, 0.0))
        i += DT / 10 * (-R * i + v + qd - disturbance(t)) / L0
        if n % 10 == 0:
            es.append(i)
    r = per_period_rms(np.array(es))
    assert r[9] < r[0] / 10, r


@pytest.mark.parametrize("key, value, word", [
    ("algorithm", "magic", "algorithm"),
    ("pade_order", 4, "positive odd"),
    ("beta", 1.0, "beta"),
    ("beta", 0.0, "beta"),
    ("mu_q", -1.0, "mu_q"),
    ("period_s", 0.0, "period_s"),
])
def test_bad_pade_parameters_are_refused(key, value, word):
    p = {"algorithm": "repetitive_pade", key: value}
    with pytest.raises(ParameterError) as e:
        PositionController(p)
    assert word in str(e.value) and repr(value) in str(e.value)


def test_bad_adaptive_parameters_are_refused():
    with pytest.raises(ParameterError, match="n_fourier = 4"):
        PositionController({"algorithm": "adaptive_learning", "n_fourier": 4})
    with pytest.raises(ParameterError, match="m_q = 0"):
        CurrentController({"algorithm": "adaptive_learning", "m_q": 0})
    with pytest.raises(ParameterError, match="bound_qd"):
        CurrentController({"algorithm": "adaptive_learning", "bound_qd": -1.0})
    with pytest.raises(ParameterError, match="unknown parameter 'mu_q'"):
        CurrentController({"algorithm": "pi", "mu_q": 1.0})


def test_delay_line_q_filter_is_a_centred_average_of_past_samples():
    line = laws._DelayLine(period_s=1.0, ts=0.01, bound=100.0, delta=1.0, half_width=2)
    for k in range(150):
        line.push(float(k))
    # at step 150 the delayed sample is step 50: mean of steps 48..52
    assert line.delayed(line.k - line.n) == pytest.approx(50.0)
    with pytest.raises(ValueError):
        laws._DelayLine(period_s=1.0, ts=0.01, bound=1.0, delta=1.0, half_width=99)
