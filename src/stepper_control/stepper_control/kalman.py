"""Steady-state Kalman speed filter on the encoder angle (paper ref. [21]).

The filter runs at Ts on the quantised encoder angle. Its model is a chain
of integrators driven by white noise: constant velocity (2 states: angle,
speed; white acceleration) or constant acceleration (3 states; white jerk).
The measurement variance is the quantisation variance ``q^2 / 12``
(q = 2 pi / (4 ppr)); the process-noise intensity is chosen so that the
speed estimate's -3 dB bandwidth is ``bandwidth_hz`` (20 Hz in the paper).
For the 2-state filter this is, in continuous time, a 2nd-order Butterworth
low-pass with that cut-off. The steady-state gain comes from the discrete
algebraic Riccati equation (scipy), once, when the record is built.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import brentq

from stepper_interfaces.contract import SAMPLE_TIME_S
from stepper_interfaces.params import ParamSpec

from .jit import bind, njit

__all__ = [
    "SPEED_FILTER_PARAMS",
    "SpeedFilterParams",
    "SpeedFilterState",
    "speed_filter_params",
    "speed_filter_step",
    "steady_state_gain",
    "speed_response",
    "bandwidth_hz",
    "SpeedFilter",
]

SPEED_FILTER_PARAMS = (
    ParamSpec(
        "model",
        "constant_velocity",
        "process model: 'constant_velocity' (2 states) or 'constant_acceleration' (3 states)",
        choices=("constant_velocity", "constant_acceleration"),
    ),
    ParamSpec(
        "bandwidth_hz",
        20.0,
        "-3 dB bandwidth of the speed estimate [Hz] (paper: 20 Hz)",
        0.1,
        1000.0,
    ),
    ParamSpec(
        "encoder_ppr",
        1000,
        "encoder pulses per revolution [-]; sets the quantum 2 pi/(4 ppr)",
        1,
        10**7,
    ),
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
    """Frequency response omega_hat / omega at ``f_hz`` [Hz] (true angle in, no noise)."""
    order = K.shape[0]
    F, H, _ = _model(order, ts)
    A = (np.eye(order) - K @ H) @ F  # x_k = A x_{k-1} + K y_k
    C = np.zeros((1, order))
    C[0, 1] = 1.0
    out = []
    for f in np.atleast_1d(f_hz):
        w = 2 * math.pi * f
        z = np.exp(1j * w * ts)
        X = np.linalg.solve(np.eye(order) - A / z, K)  # x = (I - A z^-1)^-1 K y
        out.append((C @ X)[0, 0] / (1j * w))  # divide by the true speed jw
    return np.array(out)


def bandwidth_hz(K: np.ndarray, ts: float = SAMPLE_TIME_S) -> float:
    """-3 dB frequency of the speed estimate [Hz]."""
    return brentq(lambda f: abs(speed_response(K, f, ts)[0]) - 1 / math.sqrt(2), 1e-3, 0.45 / ts)


class SpeedFilterParams(NamedTuple):
    """The filter's record."""

    K: np.ndarray
    """Steady-state Kalman gain, 3 values (the third 0 for the 2-state model) [-, 1/s, 1/s^2]."""
    order: int  # Number of states, 2 or 3
    ts: float  # Sample time [s]


class SpeedFilterState(NamedTuple):
    """(angle [rad], speed [rad/s], acceleration [rad/s^2]) and a started flag."""

    x: np.ndarray
    started: np.ndarray


def speed_filter_params(v: dict, ts: float = SAMPLE_TIME_S) -> SpeedFilterParams:
    """The record from validated :data:`SPEED_FILTER_PARAMS` values ``v``.

    The process intensity q gives the wanted bandwidth (it grows with q); the
    continuous-time filter has w_c^(2 order) = q / (r Ts), the start of the search.
    """
    order = 2 if v["model"] == "constant_velocity" else 3
    quantum = 2 * math.pi / (4 * v["encoder_ppr"])
    r = quantum**2 / 12.0
    target = v["bandwidth_hz"]
    lq0 = math.log10((2 * math.pi * target) ** (2 * order) * r * ts)

    def err(lq):
        return bandwidth_hz(steady_state_gain(order, 10**lq, r, ts), ts) - target

    lq = brentq(err, lq0 - 2, lq0 + 2, xtol=1e-10)
    K = np.zeros(3)
    K[:order] = steady_state_gain(order, 10**lq, r, ts)[:, 0]
    return SpeedFilterParams(K, order, ts)


def speed_filter_state() -> SpeedFilterState:
    """A filter that has seen no sample yet."""
    return SpeedFilterState(np.zeros(3), np.zeros(1))


@njit(cache=True)
def speed_filter_step(p, s, theta_meas):
    """Filtered (angle [rad], speed [rad/s]) after the measurement ``theta_meas`` [rad] at t_k."""
    x, K, ts = s.x, p.K, p.ts
    if s.started[0] == 0.0:  # first sample: at rest where the encoder says
        x[0], x[1], x[2], s.started[0] = theta_meas, 0.0, 0.0, 1.0
    elif p.order == 2:
        p0, p1 = x[0] + ts * x[1], x[1]  # predict
        inn = theta_meas - p0
        x[0], x[1] = p0 + K[0] * inn, p1 + K[1] * inn  # correct
    else:
        p0 = x[0] + ts * x[1] + 0.5 * ts * ts * x[2]
        p1 = x[1] + ts * x[2]
        p2 = x[2]
        inn = theta_meas - p0
        x[0], x[1], x[2] = p0 + K[0] * inn, p1 + K[1] * inn, p2 + K[2] * inn
    return x[0], x[1]


class SpeedFilter:
    """The filter with its state: ``step(theta_meas) -> (theta_hat, omega_hat)``.

    Parameters
    ----------
    values : dict
        Validated :data:`SPEED_FILTER_PARAMS` values.
    ts : float
        Sample time [s].
    """

    def __init__(self, values: dict, ts: float = SAMPLE_TIME_S):
        self.p, self.s = speed_filter_params(values, ts), speed_filter_state()
        self._step = bind(speed_filter_step, self.p, self.s, 0.0)

    def step(self, theta_meas: float) -> tuple[float, float]:
        """Filtered (angle [rad], speed [rad/s]) after the measurement at t_k."""
        return self._step(self.p, self.s, theta_meas)
