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

import numpy as np
from scipy.linalg import expm

from stepper_interfaces.contract import SAMPLE_TIME_S


class ReferenceGenerator:
    """``step() -> (theta*, dtheta*/dt, d2theta*/dt2)`` at t_k, then advances to t_k+1.

    Parameters
    ----------
    amplitude_rad : float
        A, amplitude of the filter input [rad].
    period_s : float
        T*, period of the reference [s].
    pole_rad_s : float
        p, triple pole of the filter [rad/s].
    offset_rad : float
        Added to the filter output [rad].
    """

    def __init__(self, amplitude_rad=1.2, period_s=4.0, pole_rad_s=12.0, offset_rad=math.pi,
                 ts: float = SAMPLE_TIME_S):
        p, w0 = pole_rad_s, 2 * math.pi / period_s
        self.gain = p ** 3
        self.offset = offset_rad
        A = np.zeros((5, 5))
        A[0, 1] = A[1, 2] = 1.0
        A[2, :] = [-p ** 3, -3 * p ** 2, -3 * p, 1.0, 0.0]   # (20)
        A[3, 4] = 1.0                                        # w'' = -w0^2 w
        A[4, 3] = -w0 ** 2
        self.Phi = expm(A * ts)
        self.x = np.array([0.0, 0.0, 0.0, 0.0, amplitude_rad * w0])  # w(0) = 0, w'(0) = A w0

    def step(self) -> tuple[float, float, float]:
        z1, z2, z3 = self.x[0], self.x[1], self.x[2]
        out = (self.offset + self.gain * z1, self.gain * z2, self.gain * z3)
        self.x = self.Phi @ self.x
        return float(out[0]), float(out[1]), float(out[2])
