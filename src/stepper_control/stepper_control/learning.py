"""Building blocks of the learning laws (paper section IV).

* :func:`fourier_basis` -- Phi_M(t) of footnote 2, orthonormal over one period.
* :func:`project` -- the smooth projection Proj[xi, z, nu, B] of [12].
* :func:`sat`, :func:`phi_ramp` -- sat_B and phi_T* of (12)-(13).
* :func:`delayed` -- sat_B of a stored period of samples, read at t - T*.
* :func:`pade_polynomials`, :func:`pade_estimator` -- the [m, m] Padé
  approximant of e^{-sT*} (18) and the linear repetitive estimators (16)-(17),
  realised in state space and discretised with Tustin (bilinear) **in state
  space**: the Tustin map of the polynomial coefficients is numerically
  unstable at Ts = 250 us for m >= 6. :func:`ss_output` and
  :func:`ss_advance` step such an estimator.

The step functions are compiled with numba (:mod:`stepper_control.jit`);
the builders (``pade_*``) run once, in plain Python, with scipy.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .jit import njit

__all__ = [
    "fourier_basis",
    "project",
    "sat",
    "phi_ramp",
    "delayed",
    "pade_coefficients",
    "pade_polynomials",
    "q_pi_roots",
    "StateSpace",
    "pade_estimator",
    "ss_output",
    "ss_advance",
]


@njit(cache=True)
def fourier_basis(t, w, phi, dphi):
    r"""Phi_M(t) and dPhi_M/dt into ``phi``, ``dphi`` (length M, odd), footnote 2.

    .. math:: \Phi_M = [1, \sqrt2 \sin(w t), \sqrt2 \cos(w t), \ldots,
              \sqrt2 \sin(j w t), \sqrt2 \cos(j w t)], \quad w = 2\pi / T^*

    Element 2j-1 is sqrt2 sin(j w t), element 2j is sqrt2 cos(j w t), j = 1..(M-1)/2.
    ``t`` [s], ``w`` [rad/s]. The harmonics come from sin(w t), cos(w t) by the angle-addition
    formulas: two trigonometric calls for any M, and no less accurate than sin(j w t) in
    double precision (against extended precision over 36 s: 3.5e-14 for M = 15, 2.5e-12 for
    M = 999; sin(j w t) itself: 6.7e-14 and 4.8e-12).
    """
    phi[0], dphi[0] = 1.0, 0.0
    r2 = math.sqrt(2.0)
    s1, c1 = math.sin(w * t), math.cos(w * t)
    s, co = s1, c1
    for j in range(1, (len(phi) - 1) // 2 + 1):
        phi[2 * j - 1], phi[2 * j] = r2 * s, r2 * co
        dphi[2 * j - 1], dphi[2 * j] = r2 * (j * w) * co, -r2 * (j * w) * s
        s, co = s * c1 + co * s1, co * c1 - s * s1  # sin, cos of (j + 1) w t: angle addition


@njit(cache=True)
def project(xi, z, nu, bound, out):
    """Smooth projection of the adaptation law dz/dt = xi onto the ball |z| <= bound + nu.

    Writes into ``out``: ``xi`` inside the ball |z| <= bound or when xi points
    inwards; between bound and bound + nu the outward component is removed
    progressively, all of it on the outer sphere (and more beyond it, which
    pulls a discretised estimate back inside).
    """
    n2 = 0.0
    xz = 0.0
    for i in range(len(z)):
        n2 += z[i] * z[i]
        xz += xi[i] * z[i]
    if n2 <= bound * bound or xz <= 0.0:
        out[:] = xi
    else:
        c = (n2 - bound * bound) / (nu * nu + 2.0 * nu * bound)
        for i in range(len(z)):
            out[i] = xi[i] - c * xz / n2 * z[i]


@njit(cache=True)
def sat(q, bound, delta):
    """sat_B(q) of (12): C^1, odd, increasing; q on [-B, B]; tends to +/-(B + delta)."""
    a = abs(q)
    if a <= bound:
        return q
    return math.copysign(bound + delta * math.tanh((a - bound) / delta), q)


@njit(cache=True)
def phi_ramp(t, period_s):
    """phi_T*(t) of (12): C^1, from phi(0) = phi'(0) = 0 to phi(T*) = 1, phi'(T*) = 0."""
    if t >= period_s:
        return 1.0
    if t <= 0.0:
        return 0.0
    x = t / period_s
    return x * x * (3.0 - 2.0 * x)


@njit(cache=True)
def delayed(buf, j, half_width, bound, delta):
    """sat_B of the stored sample of step ``j`` (zero before t = 0), step j in slot j mod len.

    With ``half_width`` w > 0 the stored samples are read through a centred
    moving average over 2w + 1 samples around step j (zero phase, and all of
    them already in the past at j = k - T*/Ts): the low-pass "Q filter" of
    practical repetitive control. w = 0 is the paper's scheme.
    """
    if j + half_width < 0:
        return 0.0
    size = len(buf)
    if half_width == 0:
        return sat(buf[j % size], bound, delta)
    s = 0.0
    for i in range(j - half_width, j + half_width + 1):
        if i >= 0:
            s += buf[i % size]
    return sat(s / (2 * half_width + 1), bound, delta)


def pade_coefficients(m: int) -> np.ndarray:
    """Coefficients c_k of P_m(x) = sum_k C(m, k) (2m-k)! / (2m)! x^k, k = 0..m (18)."""
    return np.array(
        [math.comb(m, k) * math.factorial(2 * m - k) / math.factorial(2 * m) for k in range(m + 1)]
    )


def pade_polynomials(m: int, beta: float):
    """(n_p, d_p, q_pi) in the normalised variable x = s T*, highest power first (numpy order).

    d_p(x) = P_m(x), n_p(x) = P_m(-x) (18), q_pi = d_p - beta n_p.
    """
    ck = pade_coefficients(m)
    d = ck[::-1].copy()
    n = (ck * (-1.0) ** np.arange(m + 1))[::-1].copy()
    return n, d, d - beta * n


def q_pi_roots(m: int, beta: float, period_s: float = 1.0) -> np.ndarray:
    """Roots of q_pi(s) [1/s] for the period ``period_s`` [s]."""
    return np.roots(pade_polynomials(m, beta)[2]) / period_s


class StateSpace(NamedTuple):
    """A discrete linear estimator y(k) = C x(k) + D u(k), x(k+1) = A x(k) + B u(k)."""

    A: np.ndarray  # State transition, (n, n)
    B: np.ndarray  # Input vector, (n,)
    C: np.ndarray  # Output rows, (outputs, n)
    D: np.ndarray  # Direct terms, (outputs,)


def pade_estimator(num, den, period_s: float, ts: float, derivative: bool = False) -> StateSpace:
    """The Tustin discretisation of num(x)/den(x), x = s T*, realised in state space.

    The coefficients in x do not depend on T* (well conditioned); the
    realisation is balanced, scaled to real time (s = x / T*) and discretised
    with Tustin in state space at ``ts`` [s]. With ``derivative`` a second
    output is the time derivative of the first (M(s) = s Lambda(s) of (16),
    for a strictly proper num/den).
    """
    from scipy.linalg import matrix_balance
    from scipy.signal import cont2discrete, tf2ss  # slow to import: only when a law is built

    A, B, C, D = tf2ss(num, den)
    _, (scale, _) = matrix_balance(A, permute=False, separate=True)
    T, Ti = np.diag(scale), np.diag(1.0 / scale)
    A, B, C = Ti @ A @ T, Ti @ B, C @ T
    A, B = A / period_s, B / period_s
    if derivative:
        if abs(D[0, 0]) > 1e-12:
            raise ValueError("the derivative output needs a strictly proper transfer function")
        C, D = np.vstack([C, C @ A]), np.vstack([D, C @ B])
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), ts, method="bilinear")
    return StateSpace(
        np.ascontiguousarray(Ad),
        np.ascontiguousarray(Bd[:, 0]),
        np.ascontiguousarray(Cd),
        np.ascontiguousarray(Dd[:, 0]),
    )


@njit(cache=True)
def ss_output(ss, x, row):
    """Row ``row`` of C x (the output without its direct term)."""
    s = 0.0
    for i in range(len(x)):
        s += ss.C[row, i] * x[i]
    return s


@njit(cache=True)
def ss_advance(ss, x, u, tmp):
    """x <- A x + B u (``tmp``: scratch of len(x))."""
    for i in range(len(x)):
        s = 0.0
        for j in range(len(x)):
            s += ss.A[i, j] * x[j]
        tmp[i] = s + ss.B[i] * u
    x[:] = tmp
