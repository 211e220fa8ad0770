"""Adaptive learning: the Fourier estimates (14), (15) with projection.

Position loop: rho_hat[N]^T Phi_N(t) in (10) with the adaptation law (14),

    d rho_hat / dt = Proj[-mu_q Phi_N e_omega, rho_hat, nu_q, B_q],

and its time derivative Proj[...]^T Phi_N + rho_hat^T dPhi_N/dt for (11),
from the adaptation law itself (no differencing).

Current loops: alpha_hat[M_d]^T Phi, delta_hat[M_q]^T Phi of (11), with the
current observer (i_d_hat, i_q_hat) and the adaptation laws (15). Forward
Euler at Ts.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from stepper_interfaces.params import ParamSpec, odd_positive

from ..jit import njit
from ..learning import fourier_basis, project
from .registry import (
    LinearLaw,
    register_current_law,
    register_linear,
    register_position_law,
    terms_ss,
)


class AdaptivePosition(NamedTuple):
    """Parameters of the adaptation law (14)."""

    mu_q: float  # Learning gain mu_q [SI]
    w: float  # Fundamental 2 pi / T* of the basis [rad/s]
    bound_q: float  # B_q, known bound on |q_c(t)| [A]
    nu_q: float  # nu of the projection (ball radius B_q + nu) [A]
    ts: float  # Sample time [s]


class AdaptivePositionState(NamedTuple):
    """rho_hat and the scratch of one step."""

    rho: np.ndarray
    work: np.ndarray  # Scratch (4, N): Phi_N, dPhi_N/dt, xi, d rho_hat/dt, rows in turn


def _work(n: int) -> np.ndarray:
    """The scratch of one basis of n terms: its rows (Phi, dPhi/dt, xi, the projected xi).
    One array, not four: every array a compiled call takes is unboxed on every call."""
    return np.zeros((4, n))


@njit(cache=True)
def position_step(p, s, k, t, e_theta, e_omega, i_q, base):
    """(rho_hat^T Phi_N, d/dt of it) at step k, then rho_hat advanced by (14)."""
    rho, w = s.rho, s.work
    phi, dphi, xi, rdot = w[0], w[1], w[2], w[3]
    n = len(rho)
    fourier_basis(t, p.w, phi, dphi)
    for i in range(n):
        xi[i] = -p.mu_q * phi[i] * e_omega  # (14)
    project(xi, rho, p.nu_q, p.bound_q, rdot)
    learn = 0.0
    dl1 = 0.0
    dl2 = 0.0
    for i in range(n):
        learn += rho[i] * phi[i]
        dl1 += rdot[i] * phi[i]
        dl2 += rho[i] * dphi[i]
    for i in range(n):
        rho[i] = rho[i] + p.ts * rdot[i]
    return learn, dl1 + dl2


def _position(v, ts):
    n = v["n_fourier"]
    rec = AdaptivePosition(v["mu_q"], 2 * math.pi / v["period_s"], v["bound_q"], v["nu_q"], ts)
    return rec, AdaptivePositionState(np.zeros(n), _work(n))


class AdaptiveCurrent(NamedTuple):
    """Parameters of the adaptation laws (15) and the current observer."""

    mu_alpha: float  # Learning gain mu_alpha
    mu_delta: float  # Learning gain mu_delta
    bound_qd: float  # B_qd, known bound on |q_d(t)| [V]
    bound_qq: float  # B_qq, known bound on |q_q(t)| [V]
    nu_alpha: float  # nu of the projection of alpha_hat [V]
    nu_delta: float  # nu of the projection of delta_hat [V]
    k_ed: float  # Observer gain k_ed [1/s]
    k_eq: float  # Observer gain k_eq [1/s]
    w: float  # Fundamental 2 pi / T* of the bases [rad/s]
    N_r: float  # Rotor teeth [-]
    L0: float  # Phase inductance [H]
    ts: float  # Sample time [s]


class AdaptiveCurrentState(NamedTuple):
    """alpha_hat, delta_hat, the observer currents (i_d_hat, i_q_hat) and scratch."""

    alpha: np.ndarray
    delta: np.ndarray
    i_hat: np.ndarray
    work_d: np.ndarray  # Scratch (4, M_d): Phi, dPhi/dt, xi_d, d alpha_hat/dt
    work_q: np.ndarray  # Scratch (4, M_q): Phi, dPhi/dt, xi_q, d delta_hat/dt


@njit(cache=True)
def current_step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q):
    """(q_d_hat, q_q_hat) at step k, then the observer and (15) advanced."""
    alpha, delta, wd, wq = s.alpha, s.delta, s.work_d, s.work_q
    phd, xi_d, dalpha = wd[0], wd[2], wd[3]
    phq, xi_q, ddelta = wq[0], wq[2], wq[3]
    md, mq = len(alpha), len(delta)
    L0, nw = p.L0, p.N_r * omega
    fourier_basis(t, p.w, phd, wd[1])
    fourier_basis(t, p.w, phq, wq[1])
    qd = 0.0
    for i in range(md):
        qd += alpha[i] * phd[i]
    qq = 0.0
    for i in range(mq):
        qq += delta[i] * phq[i]
    e_ed, e_eq = i_d - s.i_hat[0], i_q - s.i_hat[1]
    u_d, u_q = v_d + qd, v_q + qq
    did = nw * i_q + u_d / L0 - qd / L0 + p.k_ed * e_ed  # observer (15)
    diq = -nw * i_d + u_q / L0 - qq / L0 + p.k_eq * e_eq
    for i in range(md):
        xi_d[i] = -p.mu_alpha * phd[i] / L0 * e_ed  # (15)
    for i in range(mq):
        xi_q[i] = -p.mu_delta * phq[i] / L0 * e_eq
    project(xi_d, alpha, p.nu_alpha, p.bound_qd, dalpha)
    project(xi_q, delta, p.nu_delta, p.bound_qq, ddelta)
    s.i_hat[0] += p.ts * did
    s.i_hat[1] += p.ts * diq
    for i in range(md):
        alpha[i] = alpha[i] + p.ts * dalpha[i]
    for i in range(mq):
        delta[i] = delta[i] + p.ts * ddelta[i]
    return qd, qq


def _current(v, ts):
    md, mq = v["m_d"], v["m_q"]
    rec = AdaptiveCurrent(
        v["mu_alpha"],
        v["mu_delta"],
        v["bound_qd"],
        v["bound_qq"],
        v["nu_alpha"],
        v["nu_delta"],
        v["k_ed"],
        v["k_eq"],
        2 * math.pi / v["period_s"],
        float(v["rotor_teeth"]),
        v["inductance_H"],
        ts,
    )
    z = np.zeros
    return rec, AdaptiveCurrentState(z(md), z(mq), z(2), _work(md), _work(mq))


CURRENT_BOUNDS = (
    ParamSpec("bound_qd", 10.0, "B_qd, known bound on |q_d(t)| [V]", 1e-9, 1e6, tunable=True),
    ParamSpec("bound_qq", 10.0, "B_qq, known bound on |q_q(t)| [V]", 1e-9, 1e6, tunable=True),
)
"""The bounds of the current-loop estimates, shared with the delay-line law."""

register_position_law(
    "adaptive_learning",
    (
        ParamSpec(
            "mu_q",
            1.0,
            "learning gain mu_q of (14), SI units (paper: 1)",
            1e-12,
            1e6,
            tunable=True,
        ),
        ParamSpec(
            "n_fourier",
            15,
            "N, Fourier terms of rho_hat (positive odd; paper: 5 or 15)",
            1,
            999,
            check=odd_positive,
        ),
        ParamSpec("bound_q", 5.0, "B_q, known bound on |q_c(t)| [A]", 1e-9, 1e6, tunable=True),
        ParamSpec(
            "nu_q", 1.0, "nu of the projection (ball radius B_q + nu) [A]", 1e-9, 1e6, tunable=True
        ),
    ),
    _position,
    AdaptivePosition,
    position_step,
)

register_current_law(
    "adaptive_learning",
    (
        ParamSpec(
            "mu_alpha",
            0.6,
            "learning gain mu_alpha of (15) (paper: 0.6)",
            1e-12,
            1e6,
            tunable=True,
        ),
        ParamSpec(
            "mu_delta",
            0.6,
            "learning gain mu_delta of (15) (paper: 0.6)",
            1e-12,
            1e6,
            tunable=True,
        ),
        ParamSpec(
            "m_d", 15, "M_d, Fourier terms of alpha_hat (positive odd)", 1, 999, check=odd_positive
        ),
        ParamSpec(
            "m_q", 15, "M_q, Fourier terms of delta_hat (positive odd)", 1, 999, check=odd_positive
        ),
    )
    + CURRENT_BOUNDS
    + (
        ParamSpec(
            "nu_alpha", 1.0, "nu of the projection of alpha_hat [V]", 1e-9, 1e6, tunable=True
        ),
        ParamSpec(
            "nu_delta", 1.0, "nu of the projection of delta_hat [V]", 1e-9, 1e6, tunable=True
        ),
        ParamSpec("k_ed", 1000.0, "observer gain k_ed [1/s]", 1e-9, 7000.0, tunable=True),
        ParamSpec("k_eq", 1000.0, "observer gain k_eq [1/s]", 1e-9, 7000.0, tunable=True),
    ),
    _current,
    AdaptiveCurrent,
    current_step,
)


def _bank(mu: float, w: float, ts: float, h_max: int):
    """The Fourier estimate of (14) or (15) from its error, with the projection inactive:
    the estimate rho_hat^T Phi_N advances by -Ts mu Phi_N(t_k) e_k, so with the orthonormal
    basis of :func:`~stepper_control.learning.fourier_basis` it is e through the kernel
    -mu Ts (1 + 2 sum_h cos(h w Ts n)), n >= 1:

        Q(z) = -mu Ts [1 / (z - 1) + 2 sum_h (z cos W_h - 1) / (z^2 - 2 z cos W_h + 1)],

    W_h = h w Ts, h = 1 .. h_max: an internal model with poles on the unit circle at DC
    and at each harmonic h / T*. Its derivative (rho_dot^T Phi + rho^T dPhi/dt):
    -mu (1 + 2 h_max) + 2 mu Ts sum_h h w z sin W_h / (z^2 - 2 z cos W_h + 1). Each as a
    list of terms (num, den) whose sum it is."""
    k = -mu * ts
    q = [([k], [1.0, -1.0])]
    dq = [([-mu * (1 + 2 * h_max)], [1.0])]
    for h in range(1, h_max + 1):
        W = h * w * ts
        den = [1.0, -2.0 * math.cos(W), 1.0]
        q.append(([2.0 * k * math.cos(W), -2.0 * k], den))
        dq.append(([2.0 * mu * ts * h * w * math.sin(W), 0.0], den))
    return q, dq


def position_linear(p: AdaptivePosition, s: AdaptivePositionState) -> LinearLaw:
    """(14) from e_omega (:func:`_bank` with mu_q)."""
    return LinearLaw(("e_omega",), terms_ss(*_bank(p.mu_q, p.w, p.ts, (len(s.rho) - 1) // 2)))


def current_linear(p: AdaptiveCurrent, s: AdaptiveCurrentState) -> LinearLaw:
    """The q axis of (15) from i_q and v_q: the observer, with u_q - q_q_hat = v_q and its
    cross term N_r omega i_d left out (i_d held at 0),

        i_q_hat(k + 1) = i_q_hat(k) + Ts (v_q / L0 + k_eq (i_q - i_q_hat)),

    so that its error e_eq = i_q - i_q_hat = ((z - 1) i_q - Ts v_q / L0) / (z - 1 + Ts k_eq),
    in series with the Fourier estimate of delta_hat (:func:`_bank` with mu_delta / L0).
    The learning reads the observer's error, not e_iq: the (z - 1) of e_eq cancels the
    estimate's pole at DC, so that, unlike an integral action, it holds no constant."""
    a, b, cb, db = terms_ss(*_bank(p.mu_delta / p.L0, p.w, p.ts, (len(s.delta) - 1) // 2))
    g = 1.0 - p.ts * p.k_eq  # the observer's pole
    n = len(a)
    # state (bank, i_q_hat); inputs (i_q, v_q); e_eq = i_q - i_q_hat
    A = np.zeros((n + 1, n + 1))
    A[:n, :n], A[:n, n], A[n, n] = a, -b[:, 0], g
    B = np.zeros((n + 1, 2))
    B[:n, 0], B[n, 0], B[n, 1] = b[:, 0], p.ts * p.k_eq, p.ts / p.L0
    zero = np.zeros((1, n + 1))  # a current law gives no derivative
    Cq = np.vstack([np.hstack([cb[:1], -db[:1]]), zero])
    Dq = np.vstack([np.hstack([db[:1], [[0.0]]]), zero[:, :2]])
    return LinearLaw(("i_q", "v_q"), (A, B, Cq, Dq))


register_linear(AdaptivePosition, position_linear)
register_linear(AdaptiveCurrent, current_linear)
