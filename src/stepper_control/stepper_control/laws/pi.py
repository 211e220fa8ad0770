"""PI stand-ins for the learning estimates: the baseline of both loops.

Position loop: an integral action on the speed error in place of the
learning estimate, ``q_hat(t) = -k_i int_0^t e_omega`` -- the adaptive law
(14) with the constant basis function phi_0 only and no projection, which is
how the paper relates the learning estimate to an integral action.

Current loops: integral actions on e_id and e_iq in place of q_d_hat, q_q_hat
of (11) (the current-fed scheme of [10]). Forward Euler at Ts: the value at
t_k uses data up to t_k-1.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stepper_interfaces.params import ParamSpec

from ..jit import njit
from .registry import (
    LinearLaw,
    register_current_law,
    register_linear,
    register_position_law,
    terms_ss,
)


class PIPosition(NamedTuple):
    """Parameters of the integral action of the position loop."""

    ki_omega: float  # Integral gain on e_omega [A/rad]
    ts: float  # Sample time [s]


class PIState(NamedTuple):
    """The integrals (one for the position loop; d, q for the current loops)."""

    q: np.ndarray


@njit(cache=True)
def position_step(p, s, k, t, e_theta, e_omega, i_q, base):
    """(q_hat, dq_hat/dt) at step k: dq/dt = -k_i e_omega."""
    q = s.q[0]
    dq = -p.ki_omega * e_omega
    s.q[0] = q + p.ts * dq
    return q, dq


class PICurrent(NamedTuple):
    """Parameters of the integral actions of the current loops."""

    ki_d: float  # Integral gain of the d-axis loop [V/(A s)]
    ki_q: float  # Integral gain of the q-axis loop [V/(A s)]
    ts: float  # Sample time [s]


@njit(cache=True)
def current_step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q):
    """(q_d_hat, q_q_hat) at step k: the integrals of -k_i e."""
    qd, qq = s.q[0], s.q[1]
    s.q[0] = qd - p.ts * p.ki_d * e_id
    s.q[1] = qq - p.ts * p.ki_q * e_iq
    return qd, qq


register_position_law(
    "pi",
    (ParamSpec("ki_omega", 20.0, "integral gain on e_omega [A/rad]", 0.0, 1e6, tunable=True),),
    lambda v, ts: (PIPosition(v["ki_omega"], ts), PIState(np.zeros(1))),
    PIPosition,
    position_step,
)

register_current_law(
    "pi",
    (
        ParamSpec(
            "ki_d",
            1000.0,
            "integral gain of the d-axis current loop [V/(A s)]",
            0.0,
            1e9,
            tunable=True,
        ),
        ParamSpec(
            "ki_q",
            1000.0,
            "integral gain of the q-axis current loop [V/(A s)]",
            0.0,
            1e9,
            tunable=True,
        ),
    ),
    lambda v, ts: (PICurrent(v["ki_d"], v["ki_q"], ts), PIState(np.zeros(2))),
    PICurrent,
    current_step,
)


def position_linear(p: PIPosition, s: PIState) -> LinearLaw:
    """The integral action from e_omega: q_k = q_{k-1} - Ts k_i e_{k-1}, so q / e_omega =
    -k_i Ts / (z - 1); its derivative -k_i e_omega, a gain."""
    q, dq = [([-p.ki_omega * p.ts], [1.0, -1.0])], [([-p.ki_omega], [1.0])]
    return LinearLaw(("e_omega",), terms_ss(q, dq))


def current_linear(p: PICurrent, s: PIState) -> LinearLaw:
    """The q-axis integral action from e_iq: q_q / e_iq = -k_iq Ts / (z - 1)."""
    return LinearLaw(("e_iq",), terms_ss([([-p.ki_q * p.ts], [1.0, -1.0])], []))


register_linear(PIPosition, position_linear)
register_linear(PICurrent, current_linear)
