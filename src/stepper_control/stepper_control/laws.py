"""Learning laws (and their PI stand-ins) that plug into the two controllers.

A *position law* supplies the learning term of i_q* in (10) and its time
derivative, which u_q of (11) carries:

    step(t, e_theta, e_omega, e_iq) -> (estimate [A], d estimate/dt [A/s])

A *current law* supplies the learning terms of u_d and u_q in (11):

    step(t, e_id, e_iq, ctx) -> (q_d_hat [V], q_q_hat [V])

where ``ctx`` holds what an observer-based law needs (omega, i_d, i_q, the
voltages without the learning terms). Each law lists its parameters as
ParamSpec rows; the controller node declares them when the ``algorithm``
parameter selects the law. A law knows only its own gains, N_r, L0 and T*.
"""
from __future__ import annotations

from stepper_interfaces.contract import SAMPLE_TIME_S
from stepper_interfaces.params import ParamSpec


class PIPositionLaw:
    """Integral action on the speed error in place of the learning estimate.

    ``q_hat(t) = -k_i int_0^t e_omega`` -- the adaptive learning law (14) with
    the constant basis function phi_0 only and no projection, which is how the
    paper relates the learning estimate to an integral action.
    """

    PARAMS = (
        ParamSpec("ki_omega", 20.0, "integral gain on e_omega [A/rad]", 0.0, 1e6),
    )

    def __init__(self, p: dict, common: dict, ts: float = SAMPLE_TIME_S):
        self.ki = p["ki_omega"]
        self.ts = ts
        self.q = 0.0

    def step(self, t, e_theta, e_omega, e_iq):
        q = self.q
        dq = -self.ki * e_omega
        self.q = q + self.ts * dq        # forward Euler: the value at t_k uses data up to t_k-1
        return q, dq


class PICurrentLaw:
    """PI current loops: integral actions on e_id and e_iq in place of the
    learning estimates q_d_hat, q_q_hat of (11) (the current-fed scheme of [10])."""

    PARAMS = (
        ParamSpec("ki_d", 1000.0, "integral gain of the d-axis current loop [V/(A s)]", 0.0, 1e9),
        ParamSpec("ki_q", 1000.0, "integral gain of the q-axis current loop [V/(A s)]", 0.0, 1e9),
    )

    def __init__(self, p: dict, common: dict, ts: float = SAMPLE_TIME_S):
        self.ki_d, self.ki_q = p["ki_d"], p["ki_q"]
        self.ts = ts
        self.qd = self.qq = 0.0

    def step(self, t, e_id, e_iq, ctx):
        qd, qq = self.qd, self.qq
        self.qd = qd - self.ts * self.ki_d * e_id
        self.qq = qq - self.ts * self.ki_q * e_iq
        return qd, qq


POSITION_LAWS = {"pi": PIPositionLaw}
CURRENT_LAWS = {"pi": PICurrentLaw}
