"""Building blocks of the learning laws (paper section IV).

* :class:`FourierBasis` -- Phi_M(t) of footnote 2, orthonormal over one period.
* :func:`project` -- the smooth projection Proj[xi, z, nu, B] of [12].
* :func:`sat`, :func:`phi_ramp` -- sat_B and phi_T* of (12)-(13).
* :func:`pade_coefficients`, :class:`PadeEstimator` -- the [m, m] Padé
  approximant of e^{-sT*} (18) and the linear repetitive estimators (16)-(17),
  realised in state space and discretised with Tustin (bilinear) in state
  space (the Tustin map of the polynomial coefficients is numerically
  unstable at Ts = 250 us for m >= 6).
"""
from __future__ import annotations

import math

import numpy as np


class FourierBasis:
    """Phi_M(t) = [1, sqrt2 sin(w t), sqrt2 cos(w t), ..., sqrt2 cos(j w t)], w = 2 pi / T*.

    Element 2j-1 is sqrt2 sin(j w t), element 2j is sqrt2 cos(j w t), j = 1..(M-1)/2
    (footnote 2). :meth:`at` returns Phi and dPhi/dt.
    """

    def __init__(self, size: int, period_s: float):
        if size < 1 or size % 2 != 1:
            raise ValueError("the basis size must be a positive odd integer")
        self.size = size
        self.w = 2 * math.pi / period_s
        self.j = np.arange(1, (size - 1) // 2 + 1)
        self._t, self._last = None, None

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if t == self._t:                  # several estimates share one basis at one sample
            return self._last
        phi = np.empty(self.size)
        dphi = np.empty(self.size)
        phi[0], dphi[0] = 1.0, 0.0
        arg = self.j * (self.w * t)
        s, c = np.sin(arg), np.cos(arg)
        jw = self.j * self.w
        r2 = math.sqrt(2.0)
        phi[1::2], phi[2::2] = r2 * s, r2 * c
        dphi[1::2], dphi[2::2] = r2 * jw * c, -r2 * jw * s
        self._t, self._last = t, (phi, dphi)
        return phi, dphi


def project(xi: np.ndarray, z: np.ndarray, nu: float, bound: float) -> np.ndarray:
    """Smooth projection of the adaptation law dz/dt = xi onto the ball |z| <= bound + nu.

    Equal to ``xi`` inside the ball |z| <= bound or when xi points inwards;
    between bound and bound + nu the outward component is removed
    progressively, all of it on the outer sphere (and more beyond it, which
    pulls a discretised estimate back inside).
    """
    n2 = float(z @ z)
    xz = float(xi @ z)
    if n2 <= bound * bound or xz <= 0.0:
        return xi
    c = (n2 - bound * bound) / (nu * nu + 2.0 * nu * bound)
    return xi - c * xz / n2 * z


def sat(q: float, bound: float, delta: float) -> float:
    """sat_B(q): C^1, odd, increasing; q on [-B, B]; tends to +/-(B + delta)."""
    a = abs(q)
    if a <= bound:
        return q
    return math.copysign(bound + delta * math.tanh((a - bound) / delta), q)


def phi_ramp(t: float, period_s: float) -> float:
    """phi_T*(t): C^1 increasing from phi(0) = phi'(0) = 0 to phi(T*) = 1, phi'(T*) = 0."""
    if t >= period_s:
        return 1.0
    if t <= 0.0:
        return 0.0
    x = t / period_s
    return x * x * (3.0 - 2.0 * x)


def pade_coefficients(m: int) -> np.ndarray:
    """Coefficients c_k of P_m(x) = sum_k C(m, k) (2m-k)! / (2m)! x^k, k = 0..m (18)."""
    return np.array([math.comb(m, k) * math.factorial(2 * m - k) / math.factorial(2 * m)
                     for k in range(m + 1)])


def pade_polynomials(m: int, beta: float):
    """(n_p, d_p, q_pi) in the normalised variable x = s T*, highest power first (numpy order)."""
    ck = pade_coefficients(m)
    d = ck[::-1].copy()                                   # d_p(x) = P_m(x)
    n = (ck * (-1.0) ** np.arange(m + 1))[::-1].copy()    # n_p(x) = P_m(-x)
    return n, d, d - beta * n                             # q_pi = d_p - beta n_p


def q_pi_roots(m: int, beta: float, period_s: float = 1.0) -> np.ndarray:
    """Roots of q_pi(s) [1/s]."""
    return np.roots(pade_polynomials(m, beta)[2]) / period_s


class PadeEstimator:
    """A discrete linear repetitive estimator: y(k) = C x(k) + D u(k), x(k+1) = A x(k) + B u(k).

    Built from a transfer function num(x)/den(x) in x = s T* (well conditioned:
    the coefficients do not depend on T*), realised in state space, balanced,
    scaled to real time and discretised with Tustin in state space. With
    ``derivative=True`` a second output is the time derivative of the first
    (M(s) = s Lambda(s), for strictly proper num/den).
    """

    def __init__(self, num, den, period_s: float, ts: float, derivative: bool = False):
        from scipy.linalg import matrix_balance       # scipy.signal is slow to import: only here
        from scipy.signal import cont2discrete, tf2ss

        A, B, C, D = tf2ss(num, den)
        _, (scale, _) = matrix_balance(A, permute=False, separate=True)
        T, Ti = np.diag(scale), np.diag(1.0 / scale)
        A, B, C = Ti @ A @ T, Ti @ B, C @ T                   # balanced realisation
        A, B = A / period_s, B / period_s                     # from x = s T* to s
        if derivative:
            if abs(D[0, 0]) > 1e-12:
                raise ValueError("the derivative output needs a strictly proper transfer function")
            C, D = np.vstack([C, C @ A]), np.vstack([D, C @ B])
        self.continuous = (A, B, C, D)
        Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), ts, method="bilinear")
        self.A, self.B, self.C, self.D = Ad, Bd[:, 0], Cd, Dd[:, 0]
        self.x = np.zeros(A.shape[0])

    def output(self, u: float) -> np.ndarray:
        """Outputs at this sample for input u (the state is not advanced)."""
        return self.C @ self.x + self.D * u

    def advance(self, u: float):
        self.x = self.A @ self.x + self.B * u

    def frequency_response(self, f_hz, ts: float) -> np.ndarray:
        """Discrete response of the first output at ``f_hz``."""
        out = []
        for f in np.atleast_1d(f_hz):
            z = np.exp(2j * math.pi * f * ts)
            X = np.linalg.solve(z * np.eye(len(self.x)) - self.A, self.B)
            out.append(self.C[0] @ X + self.D[0])
        return np.array(out)

    def continuous_response(self, f_hz) -> np.ndarray:
        A, B, C, D = self.continuous
        out = []
        for f in np.atleast_1d(f_hz):
            X = np.linalg.solve(2j * math.pi * f * np.eye(A.shape[0]) - A, B[:, 0])
            out.append(C[0] @ X + D[0, 0])
        return np.array(out)
