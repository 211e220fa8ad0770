"""Delay-line (infinite-memory) repetitive learning (12)-(13).

Position loop: sat_Bq(q_c(t - T*)) in (10), with the stored period updated
by (12), q_c(t) = sat_Bq(q_c(t - T*)) - mu_q phi_T*(t) F_q(t); its time
derivative for (11) by a central difference of the stored samples around
t - T* (both already in the past).

Current loops: q_d_hat, q_q_hat of (13): sat(q(t - T*)) - mu phi_T*(t) e(t).

One period of samples is stored, step j in slot j mod (n + w + 2), with an
optional centred moving average over 2 w + 1 samples (the "Q filter",
:func:`stepper_control.learning.delayed`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stepper_interfaces.params import ParameterError, ParamSpec

from ..jit import njit
from ..learning import delayed, phi_ramp
from .adaptive import CURRENT_BOUNDS
from .pade import sign_check
from .registry import LinearLaw, register_current_law, register_linear, register_position_law


class DelayPosition(NamedTuple):
    """Parameters of (12)."""

    mu_q: float  # Learning gain mu_q
    bound_q: float  # B_q of sat_B [A]
    delta_s: float  # delta_s of sat_B [A]
    r_s: float  # r_q sgn(b_c) of F_q [H]
    period_s: float  # T* [s]
    half_width: int  # Q-filter half width w [samples]
    n: int  # Samples per period, T* / Ts
    ts: float  # Sample time [s]


class DelayState(NamedTuple):
    """The stored period(s)."""

    line: np.ndarray


@njit(cache=True)
def position_step(p, s, k, t, e_theta, e_omega, i_q, base):
    """(sat q_c(t - T*), its derivative) at step k; stores q_c(t) of (12)."""
    w, n, buf = p.half_width, p.n, s.line
    learn = delayed(buf, k - n, w, p.bound_q, p.delta_s)
    dlearn = (
        delayed(buf, k - n + 1, w, p.bound_q, p.delta_s)
        - delayed(buf, k - n - 1, w, p.bound_q, p.delta_s)
    ) / (2 * p.ts)
    f_q = e_omega + p.r_s * (i_q - base - learn)  # (12)
    buf[k % len(buf)] = learn - p.mu_q * phi_ramp(t, p.period_s) * f_q  # (12)
    return learn, dlearn


def _samples(v, ts):
    n = max(2, round(v["period_s"] / ts))
    w = v["q_filter_half_width"]
    if w > n - 2:
        raise ParameterError(
            f"q_filter_half_width = {w!r}: must be shorter than one period ({n - 2} samples)"
        )
    return n, w


def _position(v, ts):
    n, w = _samples(v, ts)
    rec = DelayPosition(
        v["mu_q"], v["bound_q"], v["delta_s"], v["r_q"] * v["sign_b_c"], v["period_s"], w, n, ts
    )
    return rec, DelayState(np.zeros(n + w + 2))


class DelayCurrent(NamedTuple):
    """Parameters of (13)."""

    mu_alpha: float  # Learning gain mu_alpha [V/A]
    mu_delta: float  # Learning gain mu_delta [V/A]
    bound_qd: float  # B_qd [V]
    bound_qq: float  # B_qq [V]
    delta_s: float  # delta_s of sat_B [V]
    half_width: int  # Q-filter half width w [samples]
    period_s: float  # T* [s]
    n: int  # Samples per period


class DelayCurrentState(NamedTuple):
    """The stored periods of q_d and q_q."""

    line_d: np.ndarray
    line_q: np.ndarray


@njit(cache=True)
def current_step(p, s, k, t, e_id, e_iq, omega, i_d, i_q, v_d, v_q):
    """(q_d_hat, q_q_hat) of (13) at step k, each stored for the next period."""
    w, n, ramp = p.half_width, p.n, phi_ramp(t, p.period_s)
    qd = delayed(s.line_d, k - n, w, p.bound_qd, p.delta_s) - p.mu_alpha * ramp * e_id  # (13)
    s.line_d[k % len(s.line_d)] = qd
    qq = delayed(s.line_q, k - n, w, p.bound_qq, p.delta_s) - p.mu_delta * ramp * e_iq
    s.line_q[k % len(s.line_q)] = qq
    return qd, qq


def _current(v, ts):
    n, w = _samples(v, ts)
    rec = DelayCurrent(
        v["mu_alpha"],
        v["mu_delta"],
        v["bound_qd"],
        v["bound_qq"],
        v["delta_s"],
        w,
        v["period_s"],
        n,
    )
    return rec, DelayCurrentState(np.zeros(n + w + 2), np.zeros(n + w + 2))


Q_FILTER = ParamSpec(
    "q_filter_half_width",
    0,
    "half width w of the centred moving average "
    "(2w + 1 samples) applied to the stored period [samples]; 0: none, "
    "as the paper",
    0,
    4000,
)

register_position_law(
    "repetitive_delay",
    (
        ParamSpec("mu_q", 3.0, "learning gain mu_q of (12)", 1e-12, 1e6, tunable=True),
        ParamSpec("bound_q", 5.0, "B_q, known bound on |q_c(t)| [A]", 1e-9, 1e6, tunable=True),
        ParamSpec("delta_s", 0.5, "delta_s of sat_B [A]", 1e-9, 1e6, tunable=True),
        ParamSpec("r_q", 3.5e-3, "r_q of F_q [H] (paper: r_q = L0)", 0.0, 1e3, tunable=True),
        ParamSpec(
            "sign_b_c",
            -1,
            "sgn(b_c), b_c = k_omega L0 - R h_p (known sign)",
            -1,
            1,
            check=sign_check,
        ),
        Q_FILTER,
    ),
    _position,
    DelayPosition,
    position_step,
)

register_current_law(
    "repetitive_delay",
    (
        ParamSpec(
            "mu_alpha", 3.0, "learning gain mu_alpha of (13) [V/A]", 1e-12, 1e6, tunable=True
        ),
        ParamSpec(
            "mu_delta", 3.0, "learning gain mu_delta of (13) [V/A]", 1e-12, 1e6, tunable=True
        ),
    )
    + CURRENT_BOUNDS
    + (ParamSpec("delta_s", 1.0, "delta_s of sat_B [V]", 1e-9, 1e6, tunable=True), Q_FILTER),
    _current,
    DelayCurrent,
    current_step,
)


def stored_period(z, n: int, half_width: int) -> np.ndarray:
    """The stored period read back, z^-n Qf(z), at the points ``z`` of the unit circle:
    one period of n samples (n = 0: Qf alone), through the centred moving average of
    2 w + 1 samples, whose response is real, Qf = (1 + 2 sum_{i=1}^{w} cos(i theta)) /
    (2 w + 1), theta = arg z."""
    theta = np.angle(np.asarray(z, complex))
    qf = np.ones_like(theta)
    for i in range(1, half_width + 1):
        qf += 2.0 * np.cos(i * theta)
    return np.exp(-1j * n * theta) * qf / (2 * half_width + 1)


def position_linear(p: DelayPosition, s: DelayState) -> LinearLaw:
    """(12) from e_omega and i_q - base, with the saturation inactive and phi_T* = 1 (after
    the first period): the stored q_c = learn - mu_q F_q and learn = z^-n Qf q_c, so learn =
    K F_q with K = -mu_q z^-n Qf / (1 - z^-n Qf); F_q = e_omega + r_s (i_q - base - learn)
    closes on learn, learn = K / (1 + r_s K) (e_omega + r_s (i_q - base)); the derivative is
    the central difference (z - 1/z) / (2 Ts). A frequency response only: its n = T*/Ts
    states are too many to realise."""

    def response(z):
        z = np.asarray(z, complex)
        d = stored_period(z, p.n, p.half_width)
        k = -p.mu_q * d / (1.0 - d)
        learn = k / (1.0 + p.r_s * k)
        rate = (z - 1.0 / z) / (2.0 * p.ts)
        return np.stack(
            [
                np.stack([learn, learn * p.r_s], -1),
                np.stack([learn, learn * p.r_s], -1) * rate[:, None],
            ],
            1,
        )

    def period_gain(z, rest):
        """|Qf (1 - mu_q M)|: c = z^-n Qf (1 - mu_q M) c from one period to the next, where
        M = F_q / learn through the rest of the graph, m its response from (learn, its
        derivative) to (e_omega, i_q - base) (``rest``)."""
        z = np.asarray(z, complex)
        d = (z - 1.0 / z) / (2.0 * p.ts)
        v = rest[:, :, 0] + rest[:, :, 1] * d[:, None]  # (e_omega, i_q - base) per unit learn
        gain = v[:, 0] + p.r_s * v[:, 1] - p.r_s
        return np.abs(stored_period(z, 0, p.half_width) * (1.0 - p.mu_q * gain))

    return LinearLaw(("e_omega", "i_q_base"), response=response, period_gain=period_gain)


def current_linear(p: DelayCurrent, s: DelayCurrentState) -> LinearLaw:
    """The q axis of (13) from e_iq, saturation inactive and phi_T* = 1: q_q = z^-n Qf q_q -
    mu_delta e_iq, so q_q / e_iq = -mu_delta / (1 - z^-n Qf) (with its direct term). A
    frequency response only."""

    def response(z):
        z = np.asarray(z, complex)
        q = -p.mu_delta / (1.0 - stored_period(z, p.n, p.half_width))
        return np.stack([q, np.zeros_like(q)], 1)[:, :, None]

    def period_gain(z, rest):
        """|Qf / (1 + mu_delta M)|: c = z^-n Qf c / (1 + mu_delta M) from one period to the
        next, M = e_iq / q_q through the rest of the graph (``rest``)."""
        gain = rest[:, 0, 0]
        return np.abs(stored_period(z, 0, p.half_width) / (1.0 + p.mu_delta * gain))

    return LinearLaw(("e_iq",), response=response, period_gain=period_gain)


register_linear(DelayPosition, position_linear)
register_linear(DelayCurrent, current_linear)
