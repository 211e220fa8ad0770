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


@njit(cache=True, inline="always")  # on the step's path: no call
def fourier_basis(t, w, phi, dphi):
    r"""Phi_M(t) and dPhi_M/dt into ``phi``, ``dphi``: the Fourier basis of footnote 2.

    .. math:: \Phi_M = [1, \sqrt2 \sin(w t), \sqrt2 \cos(w t), \ldots,
              \sqrt2 \sin(j w t), \sqrt2 \cos(j w t)], \quad w = 2\pi / T^*

    Element 2j-1 is sqrt2 sin(j w t), element 2j is sqrt2 cos(j w t), j = 1..(M-1)/2:
    orthonormal over one period. The harmonics come from sin(w t), cos(w t) by the
    angle-addition formulas: two trigonometric calls for any M, and as accurate as
    sin(j w t) in double precision.

    Parameters
    ----------
    t : float
        Time [s].
    w : float
        Fundamental 2 pi / T* [rad/s].
    phi, dphi : ndarray, shape (M,), M odd
        Out: Phi_M(t) [-] and its time derivative [1/s].

    Examples
    --------
    >>> import numpy as np
    >>> phi, dphi = np.zeros(5), np.zeros(5)
    >>> fourier_basis(1.0, np.pi / 2, phi, dphi)  # t = T*/4
    >>> np.round(phi / np.sqrt(2), 12).tolist()
    [0.707106781187, 1.0, 0.0, 0.0, -1.0]
    """
    phi[0], dphi[0] = 1.0, 0.0
    r2 = math.sqrt(2.0)
    s1, c1 = math.sin(w * t), math.cos(w * t)
    s, co = s1, c1
    for j in range(1, (len(phi) - 1) // 2 + 1):
        phi[2 * j - 1], phi[2 * j] = r2 * s, r2 * co
        dphi[2 * j - 1], dphi[2 * j] = r2 * (j * w) * co, -r2 * (j * w) * s
        s, co = s * c1 + co * s1, co * c1 - s * s1  # sin, cos of (j + 1) w t: angle addition


@njit(cache=True, inline="always")  # on the step's path: no call
def project(xi, z, nu, bound, out):
    r"""Smooth projection of the adaptation law dz/dt = xi onto the ball |z| <= bound + nu.

    .. math::

        \mathrm{Proj}[\xi, z] = \begin{cases}
        \xi & |z| \le B \text{ or } \xi^T z \le 0 \\
        \xi - \frac{|z|^2 - B^2}{\nu^2 + 2 \nu B} \frac{\xi^T z}{|z|^2} z & \text{else}
        \end{cases}

    the smooth projection of [12]: between B and B + nu the outward component is removed
    progressively, all of it on the outer sphere (and more beyond it, which pulls a
    discretised estimate back inside).

    Parameters
    ----------
    xi : ndarray, shape (n,)
        The unprojected rate of the estimate, in the estimate's unit per second.
    z : ndarray, shape (n,)
        The estimate.
    nu : float
        Width of the boundary layer, in the estimate's unit.
    bound : float
        B, the bound of the estimate's norm, in the estimate's unit.
    out : ndarray, shape (n,)
        Out: the projected rate.

    Examples
    --------
    >>> import numpy as np
    >>> out = np.zeros(2)
    >>> project(np.array([1.0, 0.0]), np.array([2.0, 0.0]), 1.0, 1.0, out)  # on the outer sphere
    >>> out.tolist()
    [0.0, 0.0]
    """
    n2 = 0.0
    xz = 0.0
    for i in range(len(z)):
        n2 += z[i] * z[i]
        xz += xi[i] * z[i]
    if n2 <= bound * bound or xz <= 0.0:
        for i in range(len(z)):
            out[i] = xi[i]
    else:
        c = (n2 - bound * bound) / (nu * nu + 2.0 * nu * bound)
        for i in range(len(z)):
            out[i] = xi[i] - c * xz / n2 * z[i]


@njit(cache=True, inline="always")  # on the step's path: no call
def sat(q, bound, delta):
    r"""sat_B(q) of (12): C^1, odd, increasing; q itself on [-B, B]; tends to +/-(B + delta).

    .. math:: \mathrm{sat}_B(q) = \begin{cases} q & |q| \le B \\
              \mathrm{sgn}(q) (B + \delta \tanh((|q| - B) / \delta)) & \text{else} \end{cases}

    Parameters
    ----------
    q : float
        The value to saturate, in its own unit.
    bound : float
        B, in the unit of q.
    delta : float
        Width of the soft region beyond B, in the unit of q.

    Returns
    -------
    float
        sat_B(q), in the unit of q.

    Examples
    --------
    >>> sat(0.5, 1.0, 0.1), round(sat(-100.0, 1.0, 0.1), 12)
    (0.5, -1.1)
    """
    a = abs(q)
    if a <= bound:
        return q
    return math.copysign(bound + delta * math.tanh((a - bound) / delta), q)


@njit(cache=True, inline="always")  # on the step's path: no call
def phi_ramp(t, period_s):
    r"""phi_T*(t) of (12): C^1, from phi(0) = phi'(0) = 0 to phi(T*) = 1, phi'(T*) = 0.

    .. math:: \phi_{T^*}(t) = 3 (t / T^*)^2 - 2 (t / T^*)^3, \quad 0 \le t \le T^*

    Parameters
    ----------
    t : float
        Time [s].
    period_s : float
        T* [s].

    Returns
    -------
    float
        phi_T*(t) [-]: 0 before t = 0, 1 after T*.

    Examples
    --------
    >>> phi_ramp(-1.0, 4.0), phi_ramp(2.0, 4.0), phi_ramp(5.0, 4.0)
    (0.0, 0.5, 1.0)
    """
    if t >= period_s:
        return 1.0
    if t <= 0.0:
        return 0.0
    x = t / period_s
    return x * x * (3.0 - 2.0 * x)


@njit(cache=True, inline="always")  # on the step's path: no call
def delayed(buf, j, half_width, bound, delta):
    r"""sat_B of the stored sample of step ``j`` (zero before t = 0), step j in slot j mod len.

    .. math:: \mathrm{sat}_B\Big(\frac{1}{2w + 1} \sum_{i = j - w}^{j + w} q(i)\Big),
              \quad q(i) = 0 \text{ for } i < 0

    With ``half_width`` w > 0 the stored samples are read through a centred moving
    average over 2w + 1 samples around step j (zero phase, and all of them already in the
    past at j = k - T*/Ts): the low-pass "Q filter" of practical repetitive control.
    w = 0 is the paper's scheme, (12)-(13).

    Parameters
    ----------
    buf : ndarray, shape (N,)
        One period of stored samples, step i in slot i mod N, in the estimate's unit.
    j : int
        The step to read.
    half_width : int
        w, half the width of the moving average [samples].
    bound, delta : float
        B and delta of :func:`sat`, in the estimate's unit.

    Returns
    -------
    float
        The saturated delayed sample.

    Examples
    --------
    >>> import numpy as np
    >>> buf = np.array([1.0, 2.0, 3.0, 4.0])
    >>> [delayed(buf, j, w, 10.0, 1.0) for j, w in ((5, 0), (5, 1), (-1, 0))]
    [2.0, 2.0, 0.0]
    >>> delayed(buf, 5, 3, 10.0, 1.0) == (3 + 4 + 1 + 2 + 3 + 4 + 1) / 7  # wider than buf
    True
    """
    if j + half_width < 0:
        return 0.0
    size = len(buf)
    if half_width == 0:
        return sat(buf[j % size], bound, delta)
    lo = max(j - half_width, 0)
    left, i = j + half_width + 1 - lo, lo % size
    s = 0.0
    while left > 0:  # buf[k % size] for k = lo..j + w in order, a run to the buffer's end
        take = min(left, size - i)  # at a time: no modulo a sample
        for k in range(i, i + take):
            s += buf[k]
        left, i = left - take, 0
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


@njit(cache=True, inline="always")  # on the step's path: no call
def ss_output(ss, x, row):
    r"""Row ``row`` of C x: an output of a discrete estimator without its direct term.

    .. math:: y_r(k) = C_r x(k)

    Parameters
    ----------
    ss : StateSpace
        The estimator.
    x : ndarray, shape (n,)
        Its state.
    row : int
        The output.

    Returns
    -------
    float
        C[row] x, in the output's unit.

    Examples
    --------
    >>> import numpy as np
    >>> ss = StateSpace(np.eye(2), np.ones(2), np.array([[1.0, 2.0]]), np.zeros(1))
    >>> ss_output(ss, np.array([3.0, 4.0]), 0)
    11.0
    """
    s = 0.0
    for i in range(len(x)):
        s += ss.C[row, i] * x[i]
    return s


@njit(cache=True, inline="always")  # on the step's path: no call
def ss_advance(ss, x, u, tmp):
    r"""One step of a discrete estimator's state.

    .. math:: x(k + 1) = A x(k) + B u(k)

    Parameters
    ----------
    ss : StateSpace
        The estimator.
    x : ndarray, shape (n,)
        Its state, advanced in place.
    u : float
        The input at step k.
    tmp : ndarray, shape (n,)
        Scratch.

    Examples
    --------
    >>> import numpy as np
    >>> ss = StateSpace(np.array([[0.5, 0.0], [1.0, 1.0]]), np.array([1.0, 0.0]),
    ...                 np.zeros((1, 2)), np.zeros(1))
    >>> x = np.array([2.0, 3.0])
    >>> ss_advance(ss, x, 1.0, np.zeros(2))
    >>> x.tolist()
    [2.0, 5.0]
    """
    for i in range(len(x)):
        s = 0.0
        for j in range(len(x)):
            s += ss.A[i, j] * x[j]
        tmp[i] = s + ss.B[i] * u
    for i in range(len(x)):
        x[i] = tmp[i]
