"""The learning laws: Padé, projection, Fourier basis, open-loop learning, bad parameters."""

import math

import numpy as np
import pytest
from scipy.interpolate import pade

from stepper_control.laws import CURRENT_LAWS, POSITION_LAWS
from stepper_control.learning import (
    delayed,
    fourier_basis,
    pade_coefficients,
    pade_polynomials,
    phi_ramp,
    project,
    q_pi_roots,
    sat,
)
from stepper_interfaces.params import ParameterError
from stepper_sim.config import validate_section

TS = 2.5e-4


def position_law(algo, ts=TS, **values):
    """A position law's (record, state, step) built by the controller's own path."""
    v = validate_section("position_controller", {"algorithm": algo, **values})
    rec, state = POSITION_LAWS[algo].build(v, ts)
    return rec, state, POSITION_LAWS[algo].step


def current_law(algo, ts=TS, **values):
    """A current law's (record, state, step) built by the controller's own path."""
    v = validate_section("current_controller", {"algorithm": algo, **values})
    rec, state = CURRENT_LAWS[algo].build(v, ts)
    return rec, state, CURRENT_LAWS[algo].step


def response(ss, f_hz, ts, row=0):
    """Discrete frequency response of output ``row`` of a StateSpace at ``f_hz``."""
    out = []
    for f in np.atleast_1d(f_hz):
        z = np.exp(2j * math.pi * f * ts)
        X = np.linalg.solve(z * np.eye(len(ss.B)) - ss.A, ss.B)
        out.append(ss.C[row] @ X + ss.D[row])
    return np.array(out)


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
@pytest.mark.parametrize("m", [1, 3, 5, 7, 9])
def test_pade_coefficients_closed_form_and_scipy(m):
    ck = pade_coefficients(m)
    closed = [
        math.comb(m, k) * math.factorial(2 * m - k) / math.factorial(2 * m) for k in range(m + 1)
    ]
    np.testing.assert_allclose(ck, closed, rtol=1e-15)
    # scipy's [m/m] Padé approximant of e^{-x}: numerator P_m(-x), denominator P_m(x)
    taylor = [(-1.0) ** k / math.factorial(k) for k in range(2 * m + 1)]
    p, q = pade(taylor, m, m)
    n_p, d_p, _ = pade_polynomials(m, 0.5)
    tol = 1e-6  # scipy solves an ill-conditioned system (rcond ~1e-20 at m = 9)
    np.testing.assert_allclose(p.coeffs / q.coeffs[-1], n_p / d_p[-1], rtol=tol, atol=1e-14)
    np.testing.assert_allclose(q.coeffs / q.coeffs[-1], d_p / d_p[-1], rtol=tol, atol=1e-14)


@pytest.mark.parametrize("m", [3, 7])
def test_pade_position_law_is_the_tustin_image_of_16(m):
    """The production law's Lambda / F_q against -mu beta/(1 + beta) (d_p + n_p)/q_pi (16) at
    x = j w T*, and its second output against M = s Lambda, at the harmonics k/T* the law must
    learn, to 1e-5: Tustin's error there is ~(w Ts)^2/12 < 1e-6; a ZOH or Euler map would be
    ~w Ts / 2 ~ 1e-3 off."""
    T, beta, mu = 4.0, 0.9, 14.0
    rec, _, _ = position_law("repetitive_pade", pade_order=m, beta=beta, mu_q=mu, period_s=T)
    assert np.max(q_pi_roots(m, beta, T).real) < 0
    assert np.max(np.abs(np.linalg.eigvals(rec.ss.A))) < 1.0  # stable
    n_p, d_p, q = pade_polynomials(m, beta)
    f = np.array([0.01, 0.25, 0.5, 1.0, 1.75, m / T])
    x = 2j * math.pi * f * T
    lam = -mu * beta / (1 + beta) * (np.polyval(d_p, x) + np.polyval(n_p, x)) / np.polyval(q, x)
    np.testing.assert_allclose(response(rec.ss, f, TS, 0), lam, rtol=1e-5)
    np.testing.assert_allclose(response(rec.ss, f, TS, 1), 2j * math.pi * f * lam, rtol=1e-5)
    # the delay model P(s) against e^{-s T*} = 1 at the first harmonic: better with m
    assert abs(np.polyval(n_p, 2j * math.pi) / np.polyval(d_p, 2j * math.pi) - 1) < (
        0.75 if m == 3 else 0.02
    )


def test_pade_current_law_is_the_tustin_image_of_17():
    T, beta, mu = 4.0, 0.9, 6.0
    rec, _, _ = current_law(
        "repetitive_pade", pade_order=7, beta=beta, mu_alpha=mu, mu_delta=2 * mu, period_s=T
    )
    _, d_p, q = pade_polynomials(7, beta)
    f = np.array([0.25, 1.0, 1.75])
    x = 2j * math.pi * f * T
    np.testing.assert_allclose(
        response(rec.ss_d, f, TS), -mu * np.polyval(d_p, x) / np.polyval(q, x), rtol=1e-5
    )
    np.testing.assert_allclose(
        response(rec.ss_q, f, TS), -2 * mu * np.polyval(d_p, x) / np.polyval(q, x), rtol=1e-5
    )


def basis(t, size=15, period=4.0):
    phi, dphi = np.zeros(size), np.zeros(size)
    fourier_basis(t, 2 * math.pi / period, phi, dphi)
    return phi, dphi


def test_fourier_basis_is_orthonormal_over_a_period():
    t = np.arange(16000) * TS
    phi = np.array([basis(x)[0] for x in t])
    np.testing.assert_allclose(phi.T @ phi / len(t), np.eye(15), atol=1e-9)
    assert basis(0.3)[0][3] == pytest.approx(math.sqrt(2) * math.sin(2 * 2 * math.pi / 4 * 0.3))
    num = (basis(0.3 + 1e-6)[0] - basis(0.3 - 1e-6)[0]) / 2e-6
    np.testing.assert_allclose(basis(0.3)[1], num, rtol=1e-6, atol=1e-6)


def test_fourier_basis_keeps_double_precision_at_high_harmonics_and_late_times():
    """The angle-addition recurrence against sin(j w t), cos(j w t) in extended precision
    (of the same double w and t), M = 999 over 36 s: the error stays at the level of the
    rounding of w t itself."""
    w, size = 2 * math.pi / 4.0, 999
    j = np.arange(1, (size - 1) // 2 + 1, dtype=np.longdouble)
    worst = 0.0
    for t in np.linspace(0.0, 36.0, 97):
        phi, dphi = basis(t, size)
        arg = j * (np.longdouble(w) * np.longdouble(t))
        r2 = np.sqrt(np.longdouble(2))
        worst = max(worst, float(np.abs(phi[1::2] - r2 * np.sin(arg)).max()))
        worst = max(worst, float(np.abs(phi[2::2] - r2 * np.cos(arg)).max()))
        np.testing.assert_allclose(dphi[1::2], (j * w * r2 * np.cos(arg)).astype(float), atol=1e-7)
    assert phi[0] == 1.0 and dphi[0] == 0.0
    assert worst < 1e-11


def test_projection_keeps_the_ball_and_is_plain_inside():
    rng = np.random.default_rng(0)
    z = np.array([0.3, -0.2, 0.1])
    xi = rng.standard_normal(3)

    def proj(xi, z, nu, bound):
        out = np.zeros(len(z))
        project(xi, z, nu, bound, out)
        return out

    np.testing.assert_array_equal(proj(xi, z, 0.5, 1.0), xi)  # inside the ball
    B, nu = 1.0, 0.5
    for _ in range(20000):  # a steady outward push
        z = z + 1e-3 * proj(np.array([5.0, 3.0, -1.0]) + rng.standard_normal(3), z, nu, B)
        assert np.linalg.norm(z) <= B + nu + 1e-2
    assert np.linalg.norm(z) > B  # it did reach the border


def test_projection_removes_the_outward_part_in_proportion_up_to_the_outer_sphere():
    """Between |z| = B and B + nu the outward component of xi is scaled by 1 - c with
    c = (|z|^2 - B^2) / ((B + nu)^2 - B^2): none of it is left on the outer sphere."""
    B, nu = 2.0, 0.5
    xi = np.array([2.0, -1.0, 0.5])
    for r in (2.1, 2.25, 2.5):
        z = r * np.array([0.6, -0.8, 0.0])  # xi . z > 0: outward
        out = np.zeros(3)
        project(xi, z, nu, B, out)
        c = (r * r - B * B) / ((B + nu) ** 2 - B * B)
        radial = xi @ z / (z @ z) * z
        np.testing.assert_allclose(out, xi - c * radial, rtol=1e-12, atol=1e-15)
    assert abs(out @ z) < 1e-12  # on the outer sphere: tangent


def test_sat_and_phi():
    x = 0.25  # phi_T*(t) = x^2 (3 - 2x), x = t / T*, on (0, T*)
    assert phi_ramp(1.0, 4.0) == pytest.approx(x * x * (3 - 2 * x), rel=1e-15)
    assert phi_ramp(-1.0, 4.0) == 0.0 and phi_ramp(5.0, 4.0) == 1.0
    assert sat(0.5, 1.0, 0.2) == 0.5 and sat(-0.5, 1.0, 0.2) == -0.5
    assert sat(100.0, 1.0, 0.2) == pytest.approx(1.2) and sat(-100.0, 1.0, 0.2) == pytest.approx(
        -1.2
    )
    assert phi_ramp(0.0, 4.0) == 0.0 and phi_ramp(4.0, 4.0) == 1.0 and phi_ramp(2.0, 4.0) == 0.5


PERIOD, DT = 1.0, 1e-3


def disturbance(t):
    w = 2 * math.pi / PERIOD
    return 0.8 + 0.5 * math.sin(w * t) - 0.3 * math.cos(2 * w * t)


def per_period_rms(e):
    n = round(PERIOD / DT)
    return [float(np.sqrt(np.mean(e[i : i + n] ** 2))) for i in range(0, len(e), n)]


POSITION_CASES = {
    "adaptive_learning": dict(mu_q=50.0, n_fourier=5, bound_q=5.0, nu_q=1.0),
    "repetitive_pade": dict(pade_order=7, beta=0.99, mu_q=3.0, r_q=0.0, sign_b_c=1),
    "repetitive_delay": dict(
        mu_q=3.0, bound_q=5.0, delta_s=0.5, r_q=0.0, sign_b_c=1, q_filter_half_width=0
    ),
}


@pytest.mark.parametrize("algo", sorted(POSITION_CASES))
def test_position_estimator_learns_a_periodic_signal(algo):
    """de/dt = -5 e + d(t) + estimate: the estimate learns -d(t)."""
    rec, st, step = position_law(algo, DT, period_s=PERIOD, **POSITION_CASES[algo])
    e, es = 0.0, []
    for k in range(12000):
        t = k * DT
        learn, _ = step(rec, st, k, t, 0.0, e, 0.0, 0.0)
        e += DT * (-5.0 * e + disturbance(t) + learn)
        es.append(e)
    r = per_period_rms(np.array(es))
    assert r[9] < r[0] / 10, r


CURRENT_CASES = {
    "adaptive_learning": dict(
        mu_alpha=2.0,
        mu_delta=2.0,
        m_d=5,
        m_q=5,
        bound_qd=10.0,
        bound_qq=10.0,
        nu_alpha=1.0,
        nu_delta=1.0,
        k_ed=200.0,
        k_eq=200.0,
    ),
    "repetitive_pade": dict(pade_order=7, beta=0.99, mu_alpha=40.0, mu_delta=40.0),
    "repetitive_delay": dict(
        mu_alpha=3.0,
        mu_delta=3.0,
        bound_qd=10.0,
        bound_qq=10.0,
        delta_s=1.0,
        q_filter_half_width=0,
    ),
}


@pytest.mark.parametrize("algo", sorted(CURRENT_CASES))
def test_current_estimator_learns_a_periodic_voltage(algo):
    """L0 di/dt = -R i + v + q_hat - d(t), v = -k i: q_hat learns d(t)."""
    L0, R, k = 3.5e-3, 0.4, 9.0
    rec, st, step = current_law(
        algo, DT / 10, period_s=PERIOD, inductance_H=L0, **CURRENT_CASES[algo]
    )
    i, es = 0.0, []
    for n in range(120000):
        t = n * DT / 10
        v = -k * i
        qd, _ = step(rec, st, n, t, i, 0.0, 0.0, i, 0.0, v, 0.0)
        i += DT / 10 * (-R * i + v + qd - disturbance(t)) / L0
        if n % 10 == 0:
            es.append(i)
    r = per_period_rms(np.array(es))
    assert r[9] < r[0] / 10, r


@pytest.mark.parametrize(
    "key, value, word",
    [
        ("algorithm", "magic", "algorithm"),
        ("pade_order", 4, "positive odd"),
        ("beta", 1.0, "beta"),
        ("beta", 0.0, "beta"),
        ("mu_q", -1.0, "mu_q"),
        ("period_s", 0.0, "period_s"),
    ],
)
def test_bad_pade_parameters_are_refused(key, value, word):
    p = {"algorithm": "repetitive_pade", key: value}
    with pytest.raises(ParameterError) as e:
        validate_section("position_controller", p)
    assert word in str(e.value) and repr(value) in str(e.value)


def test_bad_adaptive_parameters_are_refused():
    with pytest.raises(ParameterError, match="n_fourier = 4"):
        position_law("adaptive_learning", n_fourier=4)
    with pytest.raises(ParameterError, match="m_q = 0"):
        current_law("adaptive_learning", m_q=0)
    with pytest.raises(ParameterError, match="bound_qd"):
        current_law("adaptive_learning", bound_qd=-1.0)
    with pytest.raises(ParameterError, match="unknown parameter 'mu_q'"):
        current_law("pi", mu_q=1.0)


LAW_DEFAULTS = {
    ("position_controller", "adaptive_learning"): {"mu_q": 1.0, "n_fourier": 15},
    ("current_controller", "adaptive_learning"): {"mu_alpha": 0.6, "mu_delta": 0.6}
    | {"k_ed": 1000.0, "k_eq": 1000.0, "bound_qd": 10.0, "bound_qq": 10.0},
    ("position_controller", "repetitive_pade"): {"mu_q": 14.0, "r_q": 3.5e-3, "sign_b_c": -1},
    ("current_controller", "repetitive_pade"): {"mu_alpha": 6.0, "mu_delta": 6.0},
    ("position_controller", "repetitive_delay"): {"mu_q": 3.0, "bound_q": 5.0, "delta_s": 0.5},
    ("current_controller", "repetitive_delay"): {"mu_alpha": 3.0, "mu_delta": 3.0},
}
"""The defaults: the paper's gains where section VI gives them, r_q = L0, and the observer
gains, bounds and delay-line gains chosen here."""


@pytest.mark.parametrize("node, algo", sorted(LAW_DEFAULTS))
def test_the_learning_laws_defaults_and_their_positive_gains(node, algo):
    v = validate_section(node, {"algorithm": algo})
    want = LAW_DEFAULTS[node, algo]
    assert {k: v[k] for k in want} == want
    for name in want:
        if name in ("sign_b_c", "n_fourier", "r_q"):
            continue
        for bad in (0.0, -1.0):
            with pytest.raises(ParameterError, match=name):
                validate_section(node, {"algorithm": algo, name: bad})
        assert validate_section(node, {"algorithm": algo, name: 1e-3})[name] == 1e-3  # small


def test_delay_line_q_filter_is_a_centred_average_of_past_samples():
    rec, st, _ = position_law(
        "repetitive_delay", 0.01, period_s=1.0, q_filter_half_width=2, bound_q=100.0
    )
    assert rec.n == 100 and len(st.line) == 104
    for k in range(150):
        st.line[k % len(st.line)] = float(k)
    # at step 150 the delayed sample is step 50: mean of steps 48..52
    assert delayed(st.line, 150 - rec.n, rec.half_width, 100.0, 1.0) == pytest.approx(50.0)
    assert delayed(st.line, -3, 2, 100.0, 1.0) == 0.0  # nothing before t = 0
    with pytest.raises(ParameterError, match=r"= 99: must be shorter than one period \(98 "):
        position_law("repetitive_delay", 0.01, period_s=1.0, q_filter_half_width=99)
    assert position_law("repetitive_delay", 0.01, period_s=1.0, q_filter_half_width=98)[0].n == 100


def _basis(t, m, w=2 * math.pi / 4.0):
    """Phi_M(t), dPhi_M/dt of footnote 2: [1, sqrt2 sin(j w t), sqrt2 cos(j w t), ...]."""
    j = np.repeat(np.arange(1, (m - 1) // 2 + 1), 2)
    sin = np.arange(m - 1) % 2 == 0
    r2 = math.sqrt(2.0)
    phi = np.where(sin, r2 * np.sin(j * w * t), r2 * np.cos(j * w * t))
    dphi = np.where(sin, r2 * j * w * np.cos(j * w * t), -r2 * j * w * np.sin(j * w * t))
    return np.r_[1.0, phi], np.r_[0.0, dphi]


def test_the_adaptive_laws_step_14_and_15_inside_their_balls():
    """Three steps of each law from an estimate inside its ball (no projection), against
    (14): d rho/dt = -mu_q Phi e_omega, output rho^T Phi and d/dt (rho^T Phi); and (15) with
    the observer: di_hat/dt = [N w i_q + (u_d - q_d)/L0 + k_ed e_ed, -N w i_d + (u_q - q_q)/L0
    + k_eq e_eq], d alpha/dt = -mu_alpha Phi e_ed / L0, d delta/dt = -mu_delta Phi e_eq / L0."""
    rng = np.random.default_rng(5)
    vp = validate_section(
        "position_controller", {"algorithm": "adaptive_learning", "n_fourier": 5, "mu_q": 3.0}
    )
    pl = POSITION_LAWS["adaptive_learning"]
    p, s = pl.build(vp, TS)
    rho = rng.uniform(-0.5, 0.5, 5)  # |rho| < B_q = 5
    s.rho[:] = rho
    for k in range(3):
        t, e_w = 0.37 + k * TS, 0.2 - 0.05 * k
        phi, dphi = _basis(t, 5)
        rdot = -3.0 * phi * e_w
        out = pl.step(p, s, k, t, 0.0, e_w, 0.0, 0.0)
        assert out == pytest.approx((rho @ phi, rdot @ phi + rho @ dphi), rel=1e-12)
        rho = rho + TS * rdot
        np.testing.assert_allclose(s.rho, rho, rtol=1e-13)

    vc = validate_section(
        "current_controller",
        {"algorithm": "adaptive_learning", "m_d": 5, "m_q": 3, "mu_alpha": 0.4, "mu_delta": 0.7}
        | {"k_ed": 800.0, "k_eq": 1200.0},
    )
    cl = CURRENT_LAWS["adaptive_learning"]
    p, s = cl.build(vc, TS)
    alpha, delta, i_hat = rng.uniform(-1, 1, 5), rng.uniform(-1, 1, 3), np.array([0.3, -0.2])
    s.alpha[:], s.delta[:], s.i_hat[:] = alpha, delta, i_hat
    L0, N = 3.5e-3, 50
    for k in range(3):
        t, w, i_d, i_q, v_d, v_q = 1.1 + k * TS, 0.8, 0.25 + 0.1 * k, -0.4, 1.5, -2.0
        pd, pq = _basis(t, 5)[0], _basis(t, 3)[0]
        q_d, q_q = alpha @ pd, delta @ pq
        out = cl.step(p, s, k, t, 0.0, 0.0, w, i_d, i_q, v_d, v_q)
        assert out == pytest.approx((q_d, q_q), rel=1e-12)
        e_ed, e_eq = i_d - i_hat[0], i_q - i_hat[1]
        di = [
            N * w * i_q + (v_d + q_d - q_d) / L0 + 800.0 * e_ed,
            -N * w * i_d + (v_q + q_q - q_q) / L0 + 1200.0 * e_eq,
        ]
        alpha = alpha - TS * 0.4 * pd * e_ed / L0
        delta = delta - TS * 0.7 * pq * e_eq / L0
        i_hat = i_hat + TS * np.array(di)
        np.testing.assert_allclose(s.alpha, alpha, rtol=1e-12)
        np.testing.assert_allclose(s.delta, delta, rtol=1e-12)
        np.testing.assert_allclose(s.i_hat, i_hat, rtol=1e-12)
        assert np.linalg.norm(alpha) < 10.0 and np.linalg.norm(delta) < 10.0  # inside B_q*
    phi, dphi = np.zeros(7), np.zeros(7)
    fourier_basis(0.9, 2 * math.pi / 4.0, phi, dphi)
    np.testing.assert_allclose((phi, dphi), _basis(0.9, 7), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("sign", [1, -1])
def test_the_pade_laws_solve_their_algebraic_loop_and_step_their_state(sign):
    """Position law (16): Lambda(k) = C0 x + D0 F_q with F_q = e_omega + r_q sgn(b_c) (i_q -
    base - Lambda(k)) -- the loop through e_iq of footnote 12 holds exactly -- M(k) = C1 x +
    D1 F_q, x <- A x + B F_q. Current laws (17): q = C x + D e, each axis its own state."""
    rng = np.random.default_rng(11)
    vp = validate_section(
        "position_controller",
        {"algorithm": "repetitive_pade", "pade_order": 3, "r_q": 0.02, "sign_b_c": sign},
    )
    pl = POSITION_LAWS["repetitive_pade"]
    p, s = pl.build(vp, TS)
    assert p.r_s == 0.02 * sign
    ss = p.ss
    s.x[:] = x = rng.normal(size=len(s.x))
    e_w, i_q, base = 0.3, -0.7, 0.2
    lam, m = pl.step(p, s, 0, 0.0, 0.0, e_w, i_q, base)
    f_q = e_w + 0.02 * sign * (i_q - base - lam)
    assert ss.D[0] != 0.0  # the loop is there to solve
    assert lam == pytest.approx(ss.C[0] @ x + ss.D[0] * f_q, rel=1e-12)
    assert m == pytest.approx(ss.C[1] @ x + ss.D[1] * f_q, rel=1e-12)
    np.testing.assert_allclose(s.x, ss.A @ x + ss.B * f_q, rtol=1e-12)

    vc = validate_section("current_controller", {"algorithm": "repetitive_pade", "pade_order": 3})
    cl = CURRENT_LAWS["repetitive_pade"]
    p, s = cl.build(vc, TS)
    s.x_d[:] = xd = rng.normal(size=len(s.x_d))
    s.x_q[:] = xq = rng.normal(size=len(s.x_q))
    e_id, e_iq = 0.4, -0.9
    qd, qq = cl.step(p, s, 0, 0.0, e_id, e_iq, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert p.ss_q.D[0] != 0.0
    assert qd == pytest.approx(p.ss_d.C[0] @ xd + p.ss_d.D[0] * e_id, rel=1e-12)
    assert qq == pytest.approx(p.ss_q.C[0] @ xq + p.ss_q.D[0] * e_iq, rel=1e-12)
    np.testing.assert_allclose(s.x_d, p.ss_d.A @ xd + p.ss_d.B * e_id, rtol=1e-12)
    np.testing.assert_allclose(s.x_q, p.ss_q.A @ xq + p.ss_q.B * e_iq, rtol=1e-12)


def test_the_delay_line_laws_12_and_13_over_three_periods():
    """With T* = 10 Ts: q_c(k) = sat(q_c(k - n)) - mu_q phi_T*(t_k) F_q(k), F_q = e_omega +
    r_q sgn(b_c) (i_q - base - sat(q_c(k - n))), output sat(q_c(k - n)) and the central
    difference of the stored samples; (13) likewise per current axis. Zero before t = 0."""
    vp = validate_section(
        "position_controller",
        {"algorithm": "repetitive_delay", "period_s": 10 * TS, "mu_q": 2.0, "r_q": 0.05}
        | {"bound_q": 0.3, "delta_s": 0.1},
    )
    vc = validate_section(
        "current_controller",
        {"algorithm": "repetitive_delay", "period_s": 10 * TS, "mu_alpha": 1.5, "mu_delta": 2.5}
        | {"bound_qd": 0.4, "bound_qq": 0.2, "delta_s": 0.05},
    )
    pl, cl = POSITION_LAWS["repetitive_delay"], CURRENT_LAWS["repetitive_delay"]
    (p, s), (pc, sc) = pl.build(vp, TS), cl.build(vc, TS)
    n, rs, T = 10, -0.05, 10 * TS
    qc, qd, qq = {}, {}, {}
    old = lambda q, j, b, d: sat(q[j], b, d) if j >= 0 else 0.0  # noqa: E731
    for k in range(3 * n):
        t = k * TS
        e_w, i_q, base = math.sin(0.7 * k), 0.1 * math.cos(k), 0.05
        learn = old(qc, k - n, 0.3, 0.1)
        dlearn = (old(qc, k - n + 1, 0.3, 0.1) - old(qc, k - n - 1, 0.3, 0.1)) / (2 * TS)
        qc[k] = learn - 2.0 * phi_ramp(t, T) * (e_w + rs * (i_q - base - learn))
        assert pl.step(p, s, k, t, 0.0, e_w, i_q, base) == pytest.approx(
            (learn, dlearn), rel=1e-12, abs=1e-15
        )
        e_id, e_iq = 0.3 * math.cos(0.9 * k), -0.2 * math.sin(1.3 * k)
        qd[k] = old(qd, k - n, 0.4, 0.05) - 1.5 * phi_ramp(t, T) * e_id
        qq[k] = old(qq, k - n, 0.2, 0.05) - 2.5 * phi_ramp(t, T) * e_iq
        assert cl.step(pc, sc, k, t, e_id, e_iq, 0.0, 0.0, 0.0, 0.0, 0.0) == pytest.approx(
            (qd[k], qq[k]), rel=1e-12, abs=1e-15
        )
    assert max(abs(v) for v in qc.values()) > 0.3  # the saturation did act
