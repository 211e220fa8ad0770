"""Steady-state Kalman speed filter on the encoder angle (paper ref. [21]).

The filter runs at Ts on the quantised encoder angle. Its model is a chain
of integrators driven by white noise: constant velocity (2 states: angle,
speed; white acceleration) by default, constant acceleration (3 states;
white jerk) as an option. The measurement variance is the quantisation
variance ``q^2 / 12`` (q = 2 pi / (4 ppr)); the process-noise intensity is
chosen so that the speed estimate's -3 dB bandwidth is ``bandwidth_hz``
(20 Hz in the paper). For the 2-state filter this is, in continuous time,
a 2nd-order Butterworth low-pass with that cut-off. The steady-state gain
comes from the discrete algebraic Riccati equation (scipy).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import brentq

from stepper_interfaces.contract import SAMPLE_TIME_S
from stepper_interfaces.params import ParamSpec, validate

SPEED_FILTER_PARAMS = (
    ParamSpec("model", "constant_velocity", "process model: 'constant_velocity' (2 states) or "
              "'constant_acceleration' (3 states)", choices=("constant_velocity", "constant_acceleration")),
    ParamSpec("bandwidth_hz", 20.0, "-3 dB bandwidth of the speed estimate [Hz] (paper: 20 Hz)", 0.1, 1000.0),
    ParamSpec("encoder_ppr", 1000, "encoder pulses per revolution [-]; sets the quantum 2 pi/(4 ppr)", 1, 10**7),
)


def _model(order: int, ts: float):
    """F, H and the unit-intensity discrete process noise of an integrator chain."""
    F = np.eye(order)
    for i in range(order):
        for j in range(i + 1, order):
            F[i, j] = ts ** (j - i) / math.factorial(j - i)
    H = np.zeros((1, order))
    H[0, 0] = 1.0
    # Q = int_0^T e^{A s} b b^T e^{A^T s} ds for a white input on the last state
    Q = np.empty((order, order))
    for i in range(order):
        for j in range(order):
            a, b = order - 1 - i, order - 1 - j
            Q[i, j] = ts ** (a + b + 1) / ((a + b + 1) * math.factorial(a) * math.factorial(b))
    return F, H, Q


def steady_state_gain(order: int, q: float, r: float, ts: float = SAMPLE_TIME_S) -> np.ndarray:
    """Steady-state Kalman gain K (order x 1) for process intensity q, measurement variance r."""
    F, H, Q = _model(order, ts)
    P = solve_discrete_are(F.T, H.T, q * Q, np.array([[r]]))  # prior covariance
    return P @ H.T / (H @ P @ H.T + r)


def speed_response(K: np.ndarray, f_hz, ts: float = SAMPLE_TIME_S) -> np.ndarray:
    """Frequency response omega_hat / omega of the filter at ``f_hz`` (true angle in, no noise)."""
    order = K.shape[0]
    F, H, _ = _model(order, ts)
    A = (np.eye(order) - K @ H) @ F           # x_k = A x_{k-1} + K y_k
    C = np.zeros((1, order))
    C[0, 1] = 1.0
    out = []
    for f in np.atleast_1d(f_hz):
        w = 2 * math.pi * f
        z = np.exp(1j * w * ts)
        X = np.linalg.solve(np.eye(order) - A / z, K)   # x = (I - A z^-1)^-1 K y
        out.append((C @ X)[0, 0] / (1j * w))            # divide by the true speed jw
    return np.array(out)


def bandwidth_hz(K: np.ndarray, ts: float = SAMPLE_TIME_S) -> float:
    """-3 dB frequency of the speed estimate [Hz]."""
    g = lambda f: abs(speed_response(K, f, ts)[0]) - 1 / math.sqrt(2)
    return brentq(g, 1e-3, 0.45 / ts)


class SpeedFilter:
    """The speed filter block: ``step(theta_meas) -> (theta_hat, omega_hat)``."""

    def __init__(self, config: dict | None = None, ts: float = SAMPLE_TIME_S):
        p = validate(SPEED_FILTER_PARAMS, config or {}, "speed_filter: ")
        self.p = p
        self.order = 2 if p["model"] == "constant_velocity" else 3
        quantum = 2 * math.pi / (4 * p["encoder_ppr"])
        self.r = quantum ** 2 / 12.0
        self.ts = ts
        target = p["bandwidth_hz"]
        # process intensity q for the wanted bandwidth (bandwidth grows with q);
        # the continuous-time filter has w_c^(2 order) = q / (r Ts): start there
        wc = 2 * math.pi * target
        lq0 = math.log10(wc ** (2 * self.order) * self.r * ts)
        err = lambda lq: bandwidth_hz(steady_state_gain(self.order, 10 ** lq, self.r, ts), ts) - target
        lq = brentq(err, lq0 - 2, lq0 + 2, xtol=1e-10)
        self.q = 10 ** lq
        self.K = steady_state_gain(self.order, self.q, self.r, ts)
        F, H, _ = _model(self.order, ts)
        self.F = F
        self._k = [float(v) for v in self.K[:, 0]]
        self.x = None

    def step(self, theta_meas: float) -> tuple[float, float]:
        """Filtered (angle [rad], speed [rad/s]) after the measurement at t_k."""
        if self.x is None:  # first sample: at rest where the encoder says
            self.x = [theta_meas] + [0.0] * (self.order - 1)
            return theta_meas, 0.0
        x, ts, k = self.x, self.ts, self._k
        if self.order == 2:
            p0, p1 = x[0] + ts * x[1], x[1]                  # predict
            innov = theta_meas - p0
            self.x = [p0 + k[0] * innov, p1 + k[1] * innov]  # correct
        else:
            p0 = x[0] + ts * x[1] + 0.5 * ts * ts * x[2]
            p1 = x[1] + ts * x[2]
            p2 = x[2]
            innov = theta_meas - p0
            self.x = [p0 + k[0] * innov, p1 + k[1] * innov, p2 + k[2] * innov]
        return self.x[0], self.x[1]
