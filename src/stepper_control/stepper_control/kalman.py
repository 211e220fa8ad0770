"""Steady-state Kalman speed filter on the encoder angle (paper ref. [21]).

The filter runs at Ts on the quantised encoder angle. Its model is a chain
of n integrators driven by white noise on the last state: constant
acceleration (n = 3: angle, speed, acceleration; white jerk), the filter of
ref. [21] and the default, or constant velocity (n = 2; white acceleration).
The measurement variance is the quantisation variance r = q^2 / 12
(q = 2 pi / (4 ppr)). The steady-state gain comes from the discrete
algebraic Riccati equation (scipy), once, when the record is built.

The cut-off f_c (``bandwidth_hz``, 20 Hz in the paper) sets the process
intensity. The steady-state Kalman filter of an n-integrator chain with
white-noise intensity w on the last state and measurement noise density
r Ts has its poles on a Butterworth pattern of radius

    omega_c = (w / (r Ts))^(1 / 2n),   so   w = (2 pi f_c)^(2n) r Ts,

which is the cut-off used here: the filter's natural frequency, one
definition for both models. For n = 2 it is also the -3 dB frequency of the
speed estimate (a 2nd-order Butterworth low-pass). For n = 3 the speed
estimate follows a constant acceleration without error: its phase lag at
the reference's harmonics (0.25-1.75 Hz) is a few tenths of a millisecond
against the 2-state filter's 11 ms, at the price of a resonance (x1.7 near
f_c) that lets more quantisation noise through.

Why 80 Hz, where the paper says 20 Hz: the speed loop of (10) crosses over
near k_omega K_m / J, 13.98 Hz on the default plant, and higher on a lighter
load or a stronger motor. A 3-state filter of radius 20 Hz lags too much
there: with section VI's gains the Padé m = 7 set trips on the default plant.
The default is the cut-off of the widest load range over which every set of
the paper (and the delay-line set and the PI baseline) runs without a trip
and within 2x of its RMS of e_theta on the nominal load, in the map of load
masses against cut-offs of ``stepper robustness --filter-map``; the price is
the encoder noise let into i_q*, which the same map gives as the RMS of e_iq
at each cut-off (docs/envelope.md). The 2-state filter keeps the
paper's 20 Hz as an option (``model: constant_velocity``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from stepper_interfaces.contract import SAMPLE_TIME_S
from stepper_interfaces.params import ParamSpec

from .jit import bind, njit, stored

__all__ = [
    "SPEED_FILTER_PARAMS",
    "SpeedFilterParams",
    "SpeedFilterState",
    "speed_filter_params",
    "speed_filter_step",
    "steady_state_gain",
    "speed_response",
    "speed_filter_ss",
    "SpeedFilter",
]

SPEED_FILTER_PARAMS = (
    ParamSpec(
        "model",
        "constant_acceleration",
        "process model: 'constant_acceleration' (3 states, ref. [21]) or 'constant_velocity' "
        "(2 states)",
        choices=("constant_velocity", "constant_acceleration"),
    ),
    ParamSpec(
        "bandwidth_hz",
        80.0,
        "cut-off f_c [Hz]: radius of the filter's Butterworth pole pattern (paper: 20 Hz; "
        "80 Hz: the widest stable load range of stepper robustness --filter-map)",
        0.1,
        1000.0,
        tunable=True,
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
            F[i, j] = math.prod([ts] * (j - i)) / math.factorial(j - i)  # Ts^n / n!
    H = np.zeros((1, order))
    H[0, 0] = 1.0
    # Q = int_0^T e^{A s} b b^T e^{A^T s} ds for a white input on the last state
    Q = np.empty((order, order))
    for i in range(order):
        for j in range(order):
            a, b = order - 1 - i, order - 1 - j
            Q[i, j] = ts ** (a + b + 1) / ((a + b + 1) * math.factorial(a) * math.factorial(b))
    return F, H, Q


@stored
def steady_state_gain(order: int, q: float, r: float, ts: float = SAMPLE_TIME_S) -> np.ndarray:
    """Steady-state Kalman gain K (order x 1) for process intensity q, measurement variance r
    (kept on disk by :func:`~stepper_control.jit.stored`)."""
    from scipy.linalg import solve_discrete_are

    F, H, Q = _model(order, ts)
    P = solve_discrete_are(F.T, H.T, q * Q, np.array([[r]]))  # prior covariance
    return P @ H.T / (H @ P @ H.T + r)


def speed_response(K: np.ndarray, f_hz, ts: float = SAMPLE_TIME_S) -> np.ndarray:
    """Frequency response omega_hat / omega at ``f_hz`` [Hz] (true angle in, no noise)."""
    order = K.shape[0]
    F, H, _ = _model(order, ts)
    A = (np.eye(order) - K @ H) @ F  # x_k = A x_{k-1} + K y_k
    speed = np.zeros((1, order))  # picks the speed out of the state
    speed[0, 1] = 1.0
    out = []
    for f in np.atleast_1d(f_hz):
        w = 2 * math.pi * f
        z = np.exp(1j * w * ts)
        X = np.linalg.solve(np.eye(order) - A / z, K)  # x = (I - A z^-1)^-1 K y
        out.append((speed @ X)[0, 0] / (1j * w))  # divide by the true speed jw
    return np.array(out)


def speed_filter_ss(p: "SpeedFilterParams") -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of the filter as a discrete system at Ts, from the encoder angle to
    (theta_hat, omega_hat), from its own matrices: x_k = (I - K H) F x_{k-1} + K theta_k,
    so (theta_hat, omega_hat)_k = E (I - K H) F x_{k-1} + E K theta_k."""
    n = p.order
    F, K = p.F[:n, :n], p.K[:n].reshape(n, 1)
    H = np.zeros((1, n))
    H[0, 0] = 1.0
    A = (np.eye(n) - K @ H) @ F
    E = np.eye(n)[:2]  # picks (angle, speed) out of the state
    return A, K, E @ A, E @ K


class SpeedFilterParams(NamedTuple):
    """The filter's record."""

    K: np.ndarray
    """Steady-state Kalman gain, 3 values (the third 0 for the 2-state model) [-, 1/s, 1/s^2]."""
    F: np.ndarray
    """State transition of the integrator chain over Ts, 3 x 3 (upper triangular; the model
    the gain was solved for, padded with the identity for the 2-state model)."""
    order: int  # Number of states, 2 or 3
    ts: float  # Sample time [s]


class SpeedFilterState(NamedTuple):
    """(angle [rad], speed [rad/s], acceleration [rad/s^2]) and a started flag."""

    x: np.ndarray
    started: np.ndarray


def speed_filter_params(v: dict, ts: float = SAMPLE_TIME_S) -> SpeedFilterParams:
    """The record from validated :data:`SPEED_FILTER_PARAMS` values ``v``.

    Process intensity w = (2 pi f_c)^(2n) r Ts: the Butterworth radius f_c of the
    module docstring.
    """
    order = 2 if v["model"] == "constant_velocity" else 3
    quantum = 2 * math.pi / (4 * v["encoder_ppr"])
    r = quantum**2 / 12.0
    w = (2 * math.pi * v["bandwidth_hz"]) ** (2 * order) * r * ts
    K = np.zeros(3)
    K[:order] = steady_state_gain(order, w, r, ts)[:, 0]
    F = np.eye(3)
    F[:order, :order] = _model(order, ts)[0]
    return SpeedFilterParams(K, F, order, ts)


def speed_filter_state() -> SpeedFilterState:
    """A filter that has seen no sample yet."""
    return SpeedFilterState(np.zeros(3), np.zeros(1))


@njit(cache=True, inline="always")  # on the step's path: no call
def speed_filter_step(p, s, theta_meas):
    r"""One sample of the steady-state Kalman filter on the encoder angle.

    .. math::

        \hat x_{k|k-1} = F \hat x_{k-1}, \qquad
        \hat x_k = \hat x_{k|k-1} + K (\theta_k - H \hat x_{k|k-1})

    with F the integrator chain over Ts (:attr:`SpeedFilterParams.F`), H = [1, 0, 0] and
    K the steady-state gain. The first sample sets the state at rest at the measured angle.

    Parameters
    ----------
    p : SpeedFilterParams
        The filter's record.
    s : SpeedFilterState
        Its state, updated in place.
    theta_meas : float
        The encoder angle at t_k [rad].

    Returns
    -------
    theta_hat : float
        Filtered angle [rad].
    omega_hat : float
        Speed estimate [rad/s].

    Examples
    --------
    A rotor turning at 2 rad/s, seen by an ideal encoder, is followed without error:

    >>> f = SpeedFilter({"model": "constant_acceleration", "bandwidth_hz": 40.0,
    ...                  "encoder_ppr": 1000})
    >>> for k in range(4000):
    ...     theta_hat, omega_hat = f.step(2.0 * k * SAMPLE_TIME_S)
    >>> round(omega_hat, 9)
    2.0
    """
    x, K, F, n = s.x, p.K, p.F, p.order
    if s.started[0] == 0.0:  # first sample: at rest where the encoder says
        x[0], x[1], x[2], s.started[0] = theta_meas, 0.0, 0.0, 1.0
        return x[0], x[1]
    for i in range(n):  # predict, in place: F is upper triangular, row i reads x[i:]
        acc = x[i]
        for j in range(i + 1, n):
            acc += F[i, j] * x[j]
        x[i] = acc
    inn = theta_meas - x[0]
    for i in range(n):  # correct
        x[i] += K[i] * inn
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

    def retune(self, values: dict):
        """The function that puts the filter of ``values`` in place of this one, its state
        kept: a change on a running filter."""
        p = speed_filter_params(values, self.p.ts)
        return lambda: setattr(self, "p", p)

    def step(self, theta_meas: float) -> tuple[float, float]:
        """Filtered (angle [rad], speed [rad/s]) after the measurement at t_k."""
        return self._step(self.p, self.s, theta_meas)
