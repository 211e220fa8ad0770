"""Position reference theta*(t): the third-order filter (20) of the paper.

    dzeta1/dt = zeta2, dzeta2/dt = zeta3,
    dzeta3/dt = -p^3 zeta1 - 3 p^2 zeta2 - 3 p zeta3 + w,   y = p^3 zeta1   (20)

i.e. (s + p)^3 with unit DC gain, p = 12 rad/s, driven by
w(t) = A sin(2 pi t / T*), A = 1.2 rad, T* = 4 s, from rest; theta* = offset
+ y with offset = pi, so that theta*(0) = pi = theta(0).

The sine is produced by a harmonic oscillator, so filter and input form one
autonomous linear system; its exact discretisation ``expm(A Ts)`` makes the
reference exact at every sample (no integration error).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from stepper_interfaces.contract import SAMPLE_TIME_S

from .jit import njit, stored

__all__ = ["ReferenceParams", "reference_params", "reference_state", "reference_step"]


class ReferenceParams(NamedTuple):
    """The reference generator's record."""

    Phi: np.ndarray  # Transition expm(A Ts) of (zeta1, zeta2, zeta3, w, dw/dt), (5, 5)
    gain: float  # p^3, the DC gain correction [rad/s^3 per rad]
    offset: float  # Added to the filter output [rad]


def reference_params(
    amplitude_rad: float,
    period_s: float,
    pole_rad_s: float,
    offset_rad: float,
    ts: float = SAMPLE_TIME_S,
) -> ReferenceParams:
    """The record of (20): input amplitude A [rad], period T* [s], triple pole p [rad/s],
    offset [rad] (the values come from the position controller's parameters)."""
    p = pole_rad_s
    Phi = np.ascontiguousarray(transition(float(p), float(period_s), float(ts)))
    return ReferenceParams(Phi, p**3, offset_rad)


@stored
def transition(pole_rad_s: float, period_s: float, ts: float) -> np.ndarray:
    """expm(A Ts) of (zeta1, zeta2, zeta3, w, dw/dt): the filter (20) and the oscillator of
    its input, triple pole p [rad/s], period T* [s], sample time Ts [s]."""
    from scipy.linalg import expm

    p, w0 = pole_rad_s, 2 * math.pi / period_s
    A = np.zeros((5, 5))
    A[0, 1] = A[1, 2] = 1.0
    A[2, :] = [-(p**3), -3 * p**2, -3 * p, 1.0, 0.0]  # (20)
    A[3, 4] = 1.0  # w'' = -w0^2 w
    A[4, 3] = -(w0**2)
    return expm(A * ts)


def reference_state(amplitude_rad: float, period_s: float) -> np.ndarray:
    """Filter at rest, w(0) = 0 and w'(0) = A w0: (zeta1, zeta2, zeta3, w, dw/dt)."""
    return np.array([0.0, 0.0, 0.0, 0.0, amplitude_rad * 2 * math.pi / period_s])


@njit(cache=True, inline="always")  # on the step's path: no call
def reference_step(p, x, tmp):
    r"""theta* and dtheta*/dt at t_k, the output of the filter (20); the state advances to t_k+1.

    .. math::

        \theta^*(t_k) = \theta_0 + p^3 \zeta_1(t_k), \quad
        \dot\theta^*(t_k) = p^3 \zeta_2(t_k), \quad
        x(t_{k+1}) = e^{A T_s} x(t_k)

    with x = (zeta1, zeta2, zeta3, w, dw/dt): the filter (20) and the harmonic
    oscillator of its input, discretised exactly.

    Parameters
    ----------
    p : ReferenceParams
        The record (:func:`reference_params`).
    x : ndarray, shape (5,)
        The state, advanced in place.
    tmp : ndarray, shape (5,)
        Scratch.

    Returns
    -------
    theta_ref : float
        theta*(t_k) [rad].
    dtheta_ref : float
        dtheta*/dt(t_k) [rad/s].

    Examples
    --------
    >>> import math
    >>> import numpy as np
    >>> p = reference_params(1.2, 4.0, 12.0, math.pi)
    >>> x = reference_state(1.2, 4.0)
    >>> reference_step(p, x, np.zeros(5)) == (math.pi, 0.0)  # from rest at theta(0) = pi
    True
    """
    out = (p.offset + p.gain * x[0], p.gain * x[1])
    for i in range(len(x)):  # exact discretisation of (20)
        acc = 0.0
        for j in range(len(x)):
            acc += p.Phi[i, j] * x[j]
        tmp[i] = acc
    for i in range(len(x)):
        x[i] = tmp[i]
    return out
