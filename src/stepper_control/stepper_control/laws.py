"""Learning laws (and their PI stand-ins) that plug into the two controllers.

A *position law* supplies the learning term of i_q* in (10) and its time
derivative, which u_q of (11) carries:

    step(t, e_theta, e_omega, i_q, base) -> (estimate [A], d estimate/dt [A/s])

``base`` is the feedback part -k_omega e_omega - k_v e_theta of (10), so a law
that feeds back e_iq = i_q - i_q* = i_q - (base + estimate) can resolve that
algebraic loop itself (footnote 12).

A *current law* supplies the learning terms of u_d and u_q in (11):

    step(t, e_id, e_iq, ctx) -> (q_d_hat [V], q_q_hat [V])

where ``ctx`` holds what an observer-based law needs (omega, i_d, i_q, the
voltages without the learning terms). Each law lists its parameters as
ParamSpec rows; the controller node declares them when the ``algorithm``
parameter selects the law. A law knows only its own gains, N_r, L0 and T*.
"""
from __future__ import annotations

import numpy as np

from stepper_interfaces.contract import SAMPLE_TIME_S
from stepper_interfaces.params import ParamSpec, ParameterError, odd_positive

from .learning import FourierBasis, PadeEstimator, pade_polynomials, phi_ramp, project, q_pi_roots, sat


class PIPositionLaw:
    """Integral action on the speed error in place of the learning estimate.

    ``q_hat(t) = -k_i int_0^t e_omega`` -- the adaptive learning law (14) with
    the constant basis function phi_0 only and no projection, which is how the
    paper relates the learning estimate to an integral action.
    """

    PARAMS = (
        ParamSpec("ki_omega", 20.0, "integral gain on e_omega [A/rad]", 0.0, 1e6),
    )

    def __init__(self, p: dict, common: dict, ts: float = SAMPLE_TIME_S):
        self.ki = p["ki_omega"]
        self.ts = ts
        self.q = 0.0

    def step(self, t, e_theta, e_omega, i_q, base):
        q = self.q
        dq = -self.ki * e_omega
        self.q = q + self.ts * dq        # forward Euler: the value at t_k uses data up to t_k-1
        return q, dq


class PICurrentLaw:
    """PI current loops: integral actions on e_id and e_iq in place of the
    learning estimates q_d_hat, q_q_hat of (11) (the current-fed scheme of [10])."""

    PARAMS = (
        ParamSpec("ki_d", 1000.0, "integral gain of the d-axis current loop [V/(A s)]", 0.0, 1e9),
        ParamSpec("ki_q", 1000.0, "integral gain of the q-axis current loop [V/(A s)]", 0.0, 1e9),
    )

    def __init__(self, p: dict, common: dict, ts: float = SAMPLE_TIME_S):
        self.ki_d, self.ki_q = p["ki_d"], p["ki_q"]
        self.ts = ts
        self.qd = self.qq = 0.0

    def step(self, t, e_id, e_iq, ctx):
        qd, qq = self.qd, self.qq
        self.qd = qd - self.ts * self.ki_d * e_id
        self.qq = qq - self.ts * self.ki_q * e_iq
        return qd, qq


# ---------------------------------------------------------------------------
# adaptive learning: Fourier estimates (14), (15) with projection
# ---------------------------------------------------------------------------


class AdaptivePositionLaw:
    """rho_hat[N]^T Phi_N(t) in (10), adaptation law (14) with projection.

    d/dt(rho_hat^T Phi_N) = Proj[...]^T Phi_N + rho_hat^T dPhi_N/dt, from the
    adaptation law itself (no differencing). Forward Euler at Ts.
    """

    PARAMS = (
        ParamSpec("mu_q", 1.0, "learning gain mu_q of (14), SI units (paper: 1)", 1e-12, 1e6),
        ParamSpec("n_fourier", 15, "N, Fourier terms of rho_hat (positive odd; paper: 5 or 15)", 1, 999,
                  check=odd_positive),
        ParamSpec("bound_q", 5.0, "B_q, known bound on |q_c(t)| [A]", 1e-9, 1e6),
        ParamSpec("nu_q", 1.0, "nu of the projection (ball radius B_q + nu) [A]", 1e-9, 1e6),
    )

    def __init__(self, p, common, ts=SAMPLE_TIME_S):
        self.basis = FourierBasis(p["n_fourier"], common["period_s"])
        self.mu, self.B, self.nu, self.ts = p["mu_q"], p["bound_q"], p["nu_q"], ts
        self.rho = np.zeros(p["n_fourier"])                 # rho_hat(0) = 0

    def step(self, t, e_theta, e_omega, i_q, base):
        phi, dphi = self.basis.at(t)
        rho_dot = project(-self.mu * phi * e_omega, self.rho, self.nu, self.B)   # (14)
        learn = float(self.rho @ phi)
        dlearn = float(rho_dot @ phi + self.rho @ dphi)
        self.rho = self.rho + self.ts * rho_dot
        return learn, dlearn


CURRENT_BOUNDS = (
    ParamSpec("bound_qd", 10.0, "B_qd, known bound on |q_d(t)| [V]", 1e-9, 1e6),
    ParamSpec("bound_qq", 10.0, "B_qq, known bound on |q_q(t)| [V]", 1e-9, 1e6),
)


class AdaptiveCurrentLaw:
    """alpha_hat[M_d]^T Phi, delta_hat[M_q]^T Phi of (11), with the current observer
    (i_d_hat, i_q_hat) and the adaptation laws (15). Forward Euler at Ts."""

    PARAMS = (
        ParamSpec("mu_alpha", 0.6, "learning gain mu_alpha of (15) (paper: 0.6)", 1e-12, 1e6),
        ParamSpec("mu_delta", 0.6, "learning gain mu_delta of (15) (paper: 0.6)", 1e-12, 1e6),
        ParamSpec("m_d", 15, "M_d, Fourier terms of alpha_hat (positive odd)", 1, 999, check=odd_positive),
        ParamSpec("m_q", 15, "M_q, Fourier terms of delta_hat (positive odd)", 1, 999, check=odd_positive),
    ) + CURRENT_BOUNDS + (
        ParamSpec("nu_alpha", 1.0, "nu of the projection of alpha_hat [V]", 1e-9, 1e6),
        ParamSpec("nu_delta", 1.0, "nu of the projection of delta_hat [V]", 1e-9, 1e6),
        ParamSpec("k_ed", 1000.0, "observer gain k_ed [1/s]", 1e-9, 7000.0),
        ParamSpec("k_eq", 1000.0, "observer gain k_eq [1/s]", 1e-9, 7000.0),
    )

    def __init__(self, p, common, ts=SAMPLE_TIME_S):
        T = common["period_s"]
        self.bd = FourierBasis(p["m_d"], T)
        self.bq = self.bd if p["m_q"] == p["m_d"] else FourierBasis(p["m_q"], T)
        self.p, self.ts = p, ts
        self.nr, self.L0 = common["rotor_teeth"], common["inductance_H"]
        self.alpha, self.delta = np.zeros(p["m_d"]), np.zeros(p["m_q"])
        self.id_hat = self.iq_hat = 0.0

    def step(self, t, e_id, e_iq, ctx):
        omega, i_d, i_q, v_d, v_q = ctx
        p, L0, nw = self.p, self.L0, self.nr * omega
        phd, phq = self.bd.at(t)[0], self.bq.at(t)[0]
        qd, qq = float(self.alpha @ phd), float(self.delta @ phq)
        e_ed, e_eq = i_d - self.id_hat, i_q - self.iq_hat
        u_d, u_q = v_d + qd, v_q + qq
        did = nw * i_q + u_d / L0 - qd / L0 + p["k_ed"] * e_ed               # observer (15)
        diq = -nw * i_d + u_q / L0 - qq / L0 + p["k_eq"] * e_eq
        da = project(-p["mu_alpha"] * phd / L0 * e_ed, self.alpha, p["nu_alpha"], p["bound_qd"])
        dd = project(-p["mu_delta"] * phq / L0 * e_eq, self.delta, p["nu_delta"], p["bound_qq"])
        ts = self.ts
        self.id_hat += ts * did
        self.iq_hat += ts * diq
        self.alpha = self.alpha + ts * da
        self.delta = self.delta + ts * dd
        return qd, qq


# ---------------------------------------------------------------------------
# Padé repetitive learning (16)-(18)
# ---------------------------------------------------------------------------
def _beta_check(v):
    return None if 0.0 < v < 1.0 else "must be in (0, 1)"


def _sign_check(v):
    return None if v in (-1, 1) else "must be -1 or 1"


PADE_COMMON = (
    ParamSpec("pade_order", 7, "m, order of the [m, m] Padé approximant of e^{-sT*} (positive odd)",
              1, 99, check=odd_positive),
    ParamSpec("beta", 0.9, "beta < 1 of q_pi = d_p - beta n_p (q_pi must be Hurwitz)", 1e-9, 1.0 - 1e-12,
              check=_beta_check),
)


def _pade_hurwitz(p):
    roots = q_pi_roots(p["pade_order"], p["beta"])
    if np.max(roots.real) >= 0.0:
        raise ParameterError(f"beta = {p['beta']!r}: q_pi is not Hurwitz for m = {p['pade_order']} "
                             f"(largest real part of a root {np.max(roots.real):.3g})")


class PadePositionLaw:
    """Lambda(s), M(s) = s Lambda(s) of (16) in place of sat(q_c(t - T*)) and its derivative.

    Lambda / F_q = -mu_q beta / (1 + beta) (d_p + n_p) / q_pi, strictly proper for
    odd m; F_q = e_omega + r_q sgn(b_c) e_iq (12). The Tustin discretisation has a
    small direct term from F_q(k) to Lambda(k), and F_q(k) depends on
    i_q*(k) = base + Lambda(k) through e_iq: this algebraic loop (footnote 12) is
    linear, and is solved exactly for Lambda(k) at each sample rather than dropped.
    """

    PARAMS = PADE_COMMON + (
        ParamSpec("mu_q", 14.0, "learning gain mu_q of (17) (paper: 14)", 1e-12, 1e6),
        ParamSpec("r_q", 3.5e-3, "r_q of F_q [H] (paper: r_q = L0)", 0.0, 1e3),
        ParamSpec("sign_b_c", -1, "sgn(b_c), b_c = k_omega L0 - R h_p (known sign, section IV)", -1, 1,
                  check=_sign_check),
    )

    def __init__(self, p, common, ts=SAMPLE_TIME_S):
        _pade_hurwitz(p)
        n, d, q = pade_polynomials(p["pade_order"], p["beta"])
        num = np.trim_zeros(-p["mu_q"] * p["beta"] / (1 + p["beta"]) * (d + n), "f")
        num[np.abs(num) < 1e-14 * np.max(np.abs(num))] = 0.0
        num = np.trim_zeros(num, "f")
        self.est = PadeEstimator(num, q, common["period_s"], ts, derivative=True)
        self.rs = p["r_q"] * p["sign_b_c"]

    def step(self, t, e_theta, e_omega, i_q, base):
        est, rs = self.est, self.rs
        c = est.C @ est.x
        d0, d1 = est.D
        lam = (c[0] + d0 * (e_omega + rs * (i_q - base))) / (1.0 + d0 * rs)   # loop solved
        f_q = e_omega + rs * (i_q - base - lam)                                # (12)
        m = c[1] + d1 * f_q                                                     # M = s Lambda
        est.advance(f_q)
        return float(lam), float(m)


class PadeCurrentLaw:
    """q_d_hat, q_q_hat of (17): -d_p / q_pi mu_alpha e_id and -d_p / q_pi mu_delta e_iq."""

    PARAMS = PADE_COMMON + (
        ParamSpec("mu_alpha", 6.0, "learning gain mu_alpha of (17) [V/A] (paper: 6)", 1e-12, 1e6),
        ParamSpec("mu_delta", 6.0, "learning gain mu_delta of (17) [V/A] (paper: 6)", 1e-12, 1e6),
    )

    def __init__(self, p, common, ts=SAMPLE_TIME_S):
        _pade_hurwitz(p)
        _, d, q = pade_polynomials(p["pade_order"], p["beta"])
        T = common["period_s"]
        self.ed = PadeEstimator(-p["mu_alpha"] * d, q, T, ts)
        self.eq = PadeEstimator(-p["mu_delta"] * d, q, T, ts)

    def step(self, t, e_id, e_iq, ctx):
        qd = float(self.ed.output(e_id)[0])
        qq = float(self.eq.output(e_iq)[0])
        self.ed.advance(e_id)
        self.eq.advance(e_iq)
        return qd, qq


# ---------------------------------------------------------------------------
# delay-line (infinite-memory) repetitive learning (12)-(13)
# ---------------------------------------------------------------------------
class _DelayLine:
    """q(t) = sat_B(q(t - T*)) - mu phi_T*(t) input(t), one period of samples stored.

    With ``half_width`` w > 0 the stored samples are read through a centred
    moving average over 2w + 1 samples around t - T* (zero phase, and all of
    them already in the past): the low-pass "Q filter" of practical repetitive
    control, which keeps sample-rate noise from being re-learnt every period.
    w = 0 is the paper's scheme.
    """

    def __init__(self, period_s, ts, bound, delta, half_width=0):
        self.n = max(2, round(period_s / ts))
        self.w = int(half_width)
        if self.w > self.n - 2:
            raise ValueError("the Q-filter half width must be shorter than one period")
        self.size = self.n + self.w + 2
        self.buf = np.zeros(self.size)        # step j lives in slot j mod size
        self.k = 0
        self.bound, self.delta, self.ts, self.period = bound, delta, ts, period_s

    def delayed(self, j):
        """sat_B of the (filtered) stored q at step j, zero before t = 0."""
        if j + self.w < 0:
            return 0.0
        if self.w == 0:
            q = self.buf[j % self.size]
        else:
            idx = np.arange(j - self.w, j + self.w + 1)
            vals = np.where(idx >= 0, self.buf[idx % self.size], 0.0)
            q = float(vals.mean())
        return sat(q, self.bound, self.delta)

    def push(self, value):
        self.buf[self.k % self.size] = value
        self.k += 1


_Q_FILTER = ParamSpec("q_filter_half_width", 0, "half width w of the centred moving average "
                      "(2w + 1 samples) applied to the stored period [samples]; 0: none, as the paper", 0, 4000)


class DelayPositionLaw:
    """sat_Bq(q_c(t - T*)) in (10), (12), and its time derivative in (11) by a central
    difference of the stored samples around t - T* (both already in the past)."""

    PARAMS = (
        ParamSpec("mu_q", 3.0, "learning gain mu_q of (12)", 1e-12, 1e6),
        ParamSpec("bound_q", 5.0, "B_q, known bound on |q_c(t)| [A]", 1e-9, 1e6),
        ParamSpec("delta_s", 0.5, "delta_s of sat_B [A]", 1e-9, 1e6),
        ParamSpec("r_q", 3.5e-3, "r_q of F_q [H] (paper: r_q = L0)", 0.0, 1e3),
        ParamSpec("sign_b_c", -1, "sgn(b_c), b_c = k_omega L0 - R h_p (known sign)", -1, 1, check=_sign_check),
        _Q_FILTER,
    )

    def __init__(self, p, common, ts=SAMPLE_TIME_S):
        self.line = _DelayLine(common["period_s"], ts, p["bound_q"], p["delta_s"], p["q_filter_half_width"])
        self.mu, self.rs, self.ts = p["mu_q"], p["r_q"] * p["sign_b_c"], ts

    def step(self, t, e_theta, e_omega, i_q, base):
        ln, k = self.line, self.line.k
        learn = ln.delayed(k - ln.n)
        dlearn = (ln.delayed(k - ln.n + 1) - ln.delayed(k - ln.n - 1)) / (2 * self.ts)
        f_q = e_omega + self.rs * (i_q - base - learn)                    # (12)
        ln.push(learn - self.mu * phi_ramp(t, ln.period) * f_q)           # (12)
        return learn, dlearn


class DelayCurrentLaw:
    """q_d_hat, q_q_hat of (13): sat(q(t - T*)) - mu phi_T*(t) e(t)."""

    PARAMS = (
        ParamSpec("mu_alpha", 3.0, "learning gain mu_alpha of (13) [V/A]", 1e-12, 1e6),
        ParamSpec("mu_delta", 3.0, "learning gain mu_delta of (13) [V/A]", 1e-12, 1e6),
    ) + CURRENT_BOUNDS + (
        ParamSpec("delta_s", 1.0, "delta_s of sat_B [V]", 1e-9, 1e6),
        _Q_FILTER,
    )

    def __init__(self, p, common, ts=SAMPLE_TIME_S):
        T, w = common["period_s"], p["q_filter_half_width"]
        self.d = _DelayLine(T, ts, p["bound_qd"], p["delta_s"], w)
        self.q = _DelayLine(T, ts, p["bound_qq"], p["delta_s"], w)
        self.mu_a, self.mu_d = p["mu_alpha"], p["mu_delta"]

    def step(self, t, e_id, e_iq, ctx):
        out = []
        for line, mu, e in ((self.d, self.mu_a, e_id), (self.q, self.mu_d, e_iq)):
            v = line.delayed(line.k - line.n) - mu * phi_ramp(t, line.period) * e   # (13)
            line.push(v)
            out.append(v)
        return out[0], out[1]


POSITION_LAWS = {"pi": PIPositionLaw, "adaptive_learning": AdaptivePositionLaw,
                 "repetitive_pade": PadePositionLaw, "repetitive_delay": DelayPositionLaw}
"""The ``algorithm`` values of ``position_controller``."""
CURRENT_LAWS = {"pi": PICurrentLaw, "adaptive_learning": AdaptiveCurrentLaw,
                "repetitive_pade": PadeCurrentLaw, "repetitive_delay": DelayCurrentLaw}
"""The ``algorithm`` values of ``current_controller``."""
