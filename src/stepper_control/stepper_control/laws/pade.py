"""Padé repetitive learning (16)-(18).

Position loop: Lambda(s) and M(s) = s Lambda(s) of (16) in place of
sat(q_c(t - T*)) and its derivative,

    Lambda / F_q = -mu_q beta / (1 + beta) (d_p + n_p) / q_pi,   F_q = e_omega + r_q sgn(b_c) e_iq,

strictly proper for odd m. The Tustin discretisation has a small direct
term from F_q(k) to Lambda(k), and F_q(k) depends on i_q*(k) = base +
Lambda(k) through e_iq: this algebraic loop (footnote 12) is linear and is
solved exactly for Lambda(k) at each sample rather than dropped.

Current loops: q_d_hat, q_q_hat of (17), -d_p / q_pi mu_alpha e_id and
-d_p / q_pi mu_delta e_iq.

n_p, d_p are the [m, m] Padé approximant of e^{-s T*} (18) and
q_pi = d_p - beta n_p, which must be Hurwitz.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stepper_interfaces.params import ParameterError, ParamSpec, odd_positive

from ..jit import njit
from ..learning import (
    StateSpace,
    pade_estimator,
    pade_polynomials,
    q_pi_roots,
    ss_advance,
    ss_output,
)
from .registry import LinearLaw, register_current_law, register_linear, register_position_law


def _beta_check(v):
    return None if 0.0 < v < 1.0 else "must be in (0, 1)"


def sign_check(v):
    """Refuse a sgn(b_c) other than -1 or 1."""
    return None if v in (-1, 1) else "must be -1 or 1"


PADE_COMMON = (
    ParamSpec(
        "pade_order",
        7,
        "m, order of the [m, m] Padé approximant of e^{-sT*} (positive odd)",
        1,
        99,
        check=odd_positive,
    ),
    ParamSpec(
        "beta",
        0.9,
        "beta < 1 of q_pi = d_p - beta n_p (q_pi must be Hurwitz)",
        1e-9,
        1.0 - 1e-12,
        check=_beta_check,
        tunable=True,
    ),
)


def _hurwitz(v):
    roots = q_pi_roots(v["pade_order"], v["beta"])
    if np.max(roots.real) >= 0.0:
        raise ParameterError(
            f"beta = {v['beta']!r}: q_pi is not Hurwitz for m = "
            f"{v['pade_order']} (largest real part of a root "
            f"{np.max(roots.real):.3g})"
        )


class PadePosition(NamedTuple):
    """Parameters of the position estimator (16)."""

    r_s: float  # r_q sgn(b_c) of F_q [H]
    ss: StateSpace  # Lambda (output 0) and M = s Lambda (output 1) from F_q, discretised


class PadeState(NamedTuple):
    """Estimator state(s) and scratch."""

    x: np.ndarray
    tmp: np.ndarray


@njit(cache=True)
def position_step(p, s, k, t, e_theta, e_omega, i_q, base):
    """(Lambda, M) at step k, the algebraic loop through e_iq solved; then advance."""
    rs, ss = p.r_s, p.ss
    c0, c1 = ss_output(ss, s.x, 0), ss_output(ss, s.x, 1)
    d0, d1 = ss.D[0], ss.D[1]
    lam = (c0 + d0 * (e_omega + rs * (i_q - base))) / (1.0 + d0 * rs)  # loop solved
    f_q = e_omega + rs * (i_q - base - lam)  # (12)
    m = c1 + d1 * f_q  # M = s Lambda
    ss_advance(ss, s.x, f_q, s.tmp)
    return lam, m


def _position(v, ts):
    _hurwitz(v)
    n, d, q = pade_polynomials(v["pade_order"], v["beta"])
    num = np.trim_zeros(-v["mu_q"] * v["beta"] / (1 + v["beta"]) * (d + n), "f")
    num[np.abs(num) < 1e-14 * np.max(np.abs(num))] = 0.0  # exact zeros of d_p + n_p
    ss = pade_estimator(np.trim_zeros(num, "f"), q, v["period_s"], ts, derivative=True)
    nx = len(ss.B)
    return PadePosition(v["r_q"] * v["sign_b_c"], ss), PadeState(np.zeros(nx), np.zeros(nx))


class PadeCurrent(NamedTuple):
    """Parameters of the current estimators (17)."""

    ss_d: StateSpace  # q_d_hat from e_id
    ss_q: StateSpace  # q_q_hat from e_iq


class PadeCurrentState(NamedTuple):
    """Both estimator states and scratch."""

    x_d: np.ndarray
    x_q: np.ndarray
    tmp: np.ndarray


@njit(cache=True)
def current_step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q):
    """(q_d_hat, q_q_hat) of (17) at step k, then both estimators advance."""
    qd = ss_output(p.ss_d, s.x_d, 0) + p.ss_d.D[0] * e_id
    qq = ss_output(p.ss_q, s.x_q, 0) + p.ss_q.D[0] * e_iq
    ss_advance(p.ss_d, s.x_d, e_id, s.tmp)
    ss_advance(p.ss_q, s.x_q, e_iq, s.tmp)
    return qd, qq


def _current(v, ts):
    _hurwitz(v)
    _, d, q = pade_polynomials(v["pade_order"], v["beta"])
    ss_d = pade_estimator(-v["mu_alpha"] * d, q, v["period_s"], ts)
    ss_q = pade_estimator(-v["mu_delta"] * d, q, v["period_s"], ts)
    nx = len(ss_d.B)
    return PadeCurrent(ss_d, ss_q), PadeCurrentState(np.zeros(nx), np.zeros(nx), np.zeros(nx))


register_position_law(
    "repetitive_pade",
    PADE_COMMON
    + (
        ParamSpec(
            "mu_q", 14.0, "learning gain mu_q of (17) (paper: 14)", 1e-12, 1e6, tunable=True
        ),
        ParamSpec("r_q", 3.5e-3, "r_q of F_q [H] (paper: r_q = L0)", 0.0, 1e3, tunable=True),
        ParamSpec(
            "sign_b_c",
            -1,
            "sgn(b_c), b_c = k_omega L0 - R h_p (known sign, section IV)",
            -1,
            1,
            check=sign_check,
        ),
    ),
    _position,
    PadePosition,
    position_step,
)

register_current_law(
    "repetitive_pade",
    PADE_COMMON
    + (
        ParamSpec(
            "mu_alpha",
            6.0,
            "learning gain mu_alpha of (17) [V/A] (paper: 6)",
            1e-12,
            1e6,
            tunable=True,
        ),
        ParamSpec(
            "mu_delta",
            6.0,
            "learning gain mu_delta of (17) [V/A] (paper: 6)",
            1e-12,
            1e6,
            tunable=True,
        ),
    ),
    _current,
    PadeCurrent,
    current_step,
)


def position_linear(p: PadePosition, s: PadeState) -> LinearLaw:
    """(16) from e_omega and i_q - base, its algebraic loop solved as the step solves it:
    with Lambda = C0 x + d0 F_q, F_q = e_omega + r_s (i_q - base - Lambda) and g = 1 / (1 +
    d0 r_s), F_q = g (e_omega + r_s (i_q - base)) - r_s g C0 x, which drives x and gives
    Lambda and M = s Lambda."""
    ss, rs = p.ss, p.r_s
    c0, c1, d0, d1 = ss.C[0], ss.C[1], ss.D[0], ss.D[1]
    g = 1.0 / (1.0 + d0 * rs)
    fx, fu = -rs * g * c0, g * np.array([1.0, rs])  # F_q = fx x + fu (e_omega, i_q - base)
    A = ss.A + np.outer(ss.B, fx)
    B = np.outer(ss.B, fu)
    C = np.vstack([c0 + d0 * fx, c1 + d1 * fx])
    D = np.vstack([d0 * fu, d1 * fu])
    return LinearLaw(("e_omega", "i_q_base"), (A, B, C, D))


def current_linear(p: PadeCurrent, s: PadeCurrentState) -> LinearLaw:
    """The q axis of (17) from e_iq: -mu_delta d_p / q_pi, as the step realises it."""
    ss = p.ss_q
    C = np.vstack([ss.C[0], np.zeros(len(ss.B))])
    D = np.array([[ss.D[0]], [0.0]])
    return LinearLaw(("e_iq",), (ss.A, ss.B[:, None], C, D))


register_linear(PadePosition, position_linear)
register_linear(PadeCurrent, current_linear)
