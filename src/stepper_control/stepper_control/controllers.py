"""Position/learning controller and current controller blocks (paper section IV).

Position loop, (2), (3), (10)::

    e_theta = theta - theta*,  omega* = -k_theta e_theta + dtheta*/dt
    e_omega = omega_hat - omega*
    i_q* = -k_omega e_omega - k_v e_theta + learning term,   i_d* = 0

Current loop, (11), at the measured angle N_r theta::

    u_d = L0 [-N_r omega i_q - (k_id / r_d) e_id] + q_d_hat
    u_q = L0 [ N_r omega i_d - (k_iq / r_q) e_iq + d/dt learning term] + q_q_hat

then the inverse Park transform gives the phase voltages (u_a, u_b).

The learning term, its derivative and (q_d_hat, q_q_hat) come from the law
the ``algorithm`` parameter selects (:mod:`stepper_control.laws`). Each
controller is a record (:class:`PositionParams`, :class:`CurrentParams`,
built once from validated parameters), a state record and a compiled step
function; :class:`PositionController` and :class:`CurrentController` hold
the three together for a node.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from stepper_interfaces.contract import (
    CURRENT_OUTPUT_LAYOUT,
    POSITION_OUTPUT_LAYOUT,
    SAMPLE_TIME_S,
)
from stepper_interfaces.params import ParamSpec

from .frames import inv_park, park
from .jit import bind, njit
from .laws import (
    CURRENT_LAWS,
    POSITION_LAWS,
    compiled_for,
    current_law_step,
    import_law_modules,
    position_law_step,
)
from .reference import ReferenceParams, reference_params, reference_state, reference_step

__all__ = [
    "POSITION_COMMON",
    "EXCITATION_POINTS",
    "CURRENT_COMMON",
    "position_specs",
    "current_specs",
    "PositionParams",
    "PositionState",
    "position_params",
    "position_step",
    "CurrentParams",
    "CurrentState",
    "current_params",
    "current_step",
    "PositionController",
    "CurrentController",
    "PO",
    "CO",
]

_KNOWN = (
    "rotor_teeth",
    50,
    "N_r, number of rotor teeth [-] (known to the controller, section II)",
    1,
    1000,
)
_L0 = (
    "inductance_H",
    3.5e-3,
    "L0, phase self inductance [H] (known to the controller, section II)",
    1e-6,
    1.0,
)
_PERIOD = ("period_s", 4.0, "T*, period of the reference [s] (paper: 4 s)", 1e-3, 1e4)
_MODULES = (
    "law_modules",
    [""],
    "Python modules imported before the law is chosen, each "
    "registering laws of its own (stepper_control.laws); none by default",
)


def _below_nyquist(f: float):
    """Refuse a frequency at or above the Nyquist frequency 1 / (2 Ts)."""
    nyquist = 0.5 / SAMPLE_TIME_S
    return None if f < nyquist else f"must be below the Nyquist frequency {nyquist:g} Hz"


EXCITATION_POINTS = {"off": 0, "i_q_ref": 1, "omega_ref": 2, "u_q": 3}
"""The break points a controller's excitation may be added at, by the code its record
holds: none, i_q* of (10) and omega* of (2) in the position controller, u_q of (11) in
the current controller."""


def _excitation(points: tuple, unit: str) -> tuple:
    """The parameters of a controller's excitation: a sine of amplitude A and frequency f
    added at one of ``points``, A sin(2 pi f k Ts) at step k (the sine-stream input of a
    frequency-response measurement, ``stepper loops --measure``); off by default."""
    return (
        ParamSpec(
            "excitation",
            "off",
            "where a sine is added (a frequency-response measurement): off, or "
            + ", ".join(points),
            choices=("off",) + points,
            tunable=True,
        ),
        ParamSpec(
            "excitation_amplitude",
            0.1,
            f"amplitude A of the sine [{unit}]",
            1e-9,
            1e3,
            tunable=True,
        ),
        ParamSpec(
            "excitation_frequency_hz",
            10.0,
            "frequency f of the sine [Hz], below the Nyquist frequency 2 kHz",
            1e-3,
            2000.0,
            check=_below_nyquist,
            tunable=True,
        ),
    )


POSITION_COMMON = (
    ParamSpec("algorithm", "pi", "position law (stepper_control.laws)"),
    ParamSpec(*_MODULES),
    ParamSpec(*_KNOWN),
    ParamSpec(*_L0),
    ParamSpec(*_PERIOD),
    ParamSpec(
        "reference_amplitude_rad", 1.2, "amplitude of the input of filter (20) [rad]", 0.0, 100.0
    ),
    ParamSpec("reference_pole_rad_s", 12.0, "triple pole of filter (20) [rad/s]", 1e-3, 1e4),
    ParamSpec(
        "reference_offset_rad",
        math.pi,
        "offset of theta* so that theta*(0) = theta(0) [rad]",
        -1e6,
        1e6,
    ),
    ParamSpec("k_theta", 13.0, "k_theta of (2) [1/s] (paper: 13)", 1e-9, 1e6, tunable=True),
    ParamSpec("k_omega", 5.0, "k_omega of (10) [A s/rad] (paper: 5)", 1e-9, 1e6, tunable=True),
    ParamSpec("k_v", -2.0, "k_v of (10) [A/rad] (paper: -2)", -1e6, 1e6, tunable=True),
) + _excitation(("i_q_ref", "omega_ref"), "A at i_q*, rad/s at omega*")

CURRENT_COMMON = (
    ParamSpec("algorithm", "pi", "current law (stepper_control.laws)"),
    ParamSpec(*_MODULES),
    ParamSpec(*_KNOWN),
    ParamSpec(*_L0),
    ParamSpec(*_PERIOD),
    ParamSpec("k_id", 9.0, "k_id of (11) [1/s] (paper: 9)", 1e-9, 1e6, tunable=True),
    ParamSpec("k_iq", 9.0, "k_iq of (11) [1/s] (paper: 9)", 1e-9, 1e6, tunable=True),
    ParamSpec("r_d", 3.5e-3, "r_d of (11) [H] (paper: r_d = L0)", 1e-9, 1e3, tunable=True),
    ParamSpec("r_q", 3.5e-3, "r_q of (11) [H] (paper: r_q = L0)", 1e-9, 1e3, tunable=True),
) + _excitation(("u_q",), "V")

PO = POSITION_OUTPUT_LAYOUT.slot
"""The slot of each value of the position controller's output row."""
CO = CURRENT_OUTPUT_LAYOUT.slot
"""The slot of each value of the current controller's output row."""


def _specs(common, laws, values: dict, where: str):
    import_law_modules(common[1].validate(values.get("law_modules", [""]), where), where)
    algo = values.get("algorithm", common[0].default)
    spec = ParamSpec(
        common[0].name,
        common[0].default,
        common[0].description + ": " + ", ".join(laws),
        choices=tuple(laws),
    )
    spec.validate(algo, where)
    return (spec,) + common[1:] + laws[algo].params


def position_specs(values: dict | None = None, where: str = "position_controller: "):
    """Parameter specs of the position controller: the common ones and the selected law's."""
    return _specs(POSITION_COMMON, POSITION_LAWS, values or {}, where)


def current_specs(values: dict | None = None, where: str = "current_controller: "):
    """Parameter specs of the current controller: the common ones and the selected law's."""
    return _specs(CURRENT_COMMON, CURRENT_LAWS, values or {}, where)


class PositionParams(NamedTuple):
    """The position controller's record."""

    ts: float  # Sample time [s]
    N_r: float  # Rotor teeth [-]
    k_theta: float  # k_theta of (2) [1/s]
    k_omega: float  # k_omega of (10) [A s/rad]
    k_v: float  # k_v of (10) [A/rad]
    reference: ReferenceParams  # The reference filter (20)
    law: Any  # The selected law's record
    exc: int  # Where the excitation is added (EXCITATION_POINTS): 0 off
    exc_amp: float  # Its amplitude [A at i_q*, rad/s at omega*]
    exc_w: float  # Its angular frequency [rad/s]


class PositionState(NamedTuple):
    """Step count, reference state (and its scratch), the law's state."""

    k: np.ndarray
    reference: np.ndarray
    tmp: np.ndarray
    law: Any


def _excitation_of(v: dict) -> tuple:
    """(code, amplitude, angular frequency [rad/s]) of validated excitation values."""
    w = 2.0 * math.pi * v["excitation_frequency_hz"]
    return EXCITATION_POINTS[v["excitation"]], float(v["excitation_amplitude"]), w


def position_params(v: dict, ts: float = SAMPLE_TIME_S) -> tuple[PositionParams, PositionState]:
    """The record and a fresh state from validated :func:`position_specs` values ``v``."""
    law, law_state = POSITION_LAWS[v["algorithm"]].build(v, ts)
    ref = reference_params(
        v["reference_amplitude_rad"],
        v["period_s"],
        v["reference_pole_rad_s"],
        v["reference_offset_rad"],
        ts,
    )
    rec = PositionParams(
        ts,
        float(v["rotor_teeth"]),
        v["k_theta"],
        v["k_omega"],
        v["k_v"],
        ref,
        law,
        *_excitation_of(v),
    )
    x = reference_state(v["reference_amplitude_rad"], v["period_s"])
    return rec, PositionState(np.zeros(1, np.int64), x, np.zeros(len(x)), law_state)


@njit(cache=True)
def position_step(p, s, theta_meas, omega_hat, i_a, i_b, out):
    r"""One sample of the position loop into ``out``, the values of POSITION_OUTPUT_LAYOUT.

    .. math::

        e_\theta = \theta - \theta^*, \quad \omega^* = -k_\theta e_\theta + \dot\theta^*,
        \quad e_\omega = \hat\omega - \omega^*                        \quad (2), (3)

        i_q^* = -k_\omega e_\omega - k_v e_\theta + \hat q, \qquad i_d^* = 0   \quad (10)

    with theta* from the reference filter (20) and the learning term q_hat (and its
    derivative) from the position law of the record.

    Parameters
    ----------
    p : PositionParams
        The record (:func:`position_params`).
    s : PositionState
        The state, advanced in place.
    theta_meas : float
        Encoder angle at t_k [rad].
    omega_hat : float
        Speed estimate at t_k [rad/s].
    i_a, i_b : float
        Measured phase currents at t_k [A].
    out : ndarray, shape (11,)
        Out: the values of POSITION_OUTPUT_LAYOUT, by their slots :data:`PO`.

    Examples
    --------
    At rest at theta(0) = pi, with the PI law, everything is zero:

    >>> import math
    >>> from stepper_interfaces.params import validate
    >>> p, s = position_params(validate(position_specs(), {}, ""))
    >>> out = np.zeros(len(PO))
    >>> position_step(p, s, math.pi, 0.0, 0.0, 0.0, out)
    >>> out[[PO.e_theta_rad, PO.i_q_ref_A]].tolist()
    [0.0, 0.0]
    """
    k = s.k[0]
    s.k[0] = k + 1
    t = k * p.ts
    th_ref, dth_ref = reference_step(p.reference, s.reference, s.tmp)
    e_theta = theta_meas - th_ref  # (3)
    omega_ref = -p.k_theta * e_theta + dth_ref  # (2)
    if p.exc == 2:  # the excitation at omega*
        omega_ref += p.exc_amp * math.sin(p.exc_w * t)
    e_omega = omega_hat - omega_ref  # (3)
    x = p.N_r * theta_meas
    _, i_q = park(math.cos(x), math.sin(x), i_a, i_b)
    base = -p.k_omega * e_omega - p.k_v * e_theta
    learn, dlearn = position_law_step(p.law, s.law, k, t, e_theta, e_omega, i_q, base)
    out[PO.theta_ref_rad], out[PO.dtheta_ref_rad_s] = th_ref, dth_ref
    out[PO.theta_meas_rad], out[PO.e_theta_rad] = theta_meas, e_theta
    out[PO.omega_ref_rad_s], out[PO.omega_hat_rad_s] = omega_ref, omega_hat
    out[PO.e_omega_rad_s], out[PO.learning_A], out[PO.dlearning_A_s] = e_omega, learn, dlearn
    i_q_ref = base + learn  # i_q* of (10)
    if p.exc == 1:  # the excitation at i_q*, after the law (which reads its own i_q*)
        i_q_ref += p.exc_amp * math.sin(p.exc_w * t)
    out[PO.i_d_ref_A], out[PO.i_q_ref_A] = 0.0, i_q_ref  # i_d* = 0


class CurrentParams(NamedTuple):
    """The current controller's record."""

    ts: float  # Sample time [s]
    N_r: float  # Rotor teeth [-]
    L0: float  # Phase inductance [H]
    k_id: float  # k_id of (11) [1/s]
    k_iq: float  # k_iq of (11) [1/s]
    r_d: float  # r_d of (11) [H]
    r_q: float  # r_q of (11) [H]
    law: Any  # The selected law's record
    exc: int  # Where the excitation is added (EXCITATION_POINTS): 0 off, 3 u_q
    exc_amp: float  # Its amplitude [V]
    exc_w: float  # Its angular frequency [rad/s]


class CurrentState(NamedTuple):
    """Step count and the law's state."""

    k: np.ndarray
    law: Any


def current_params(v: dict, ts: float = SAMPLE_TIME_S) -> tuple[CurrentParams, CurrentState]:
    """The record and a fresh state from validated :func:`current_specs` values ``v``."""
    law, law_state = CURRENT_LAWS[v["algorithm"]].build(v, ts)
    rec = CurrentParams(
        ts,
        float(v["rotor_teeth"]),
        v["inductance_H"],
        v["k_id"],
        v["k_iq"],
        v["r_d"],
        v["r_q"],
        law,
        *_excitation_of(v),
    )
    return rec, CurrentState(np.zeros(1, np.int64), law_state)


@njit(cache=True)
def current_step(p, s, theta_meas, omega_hat, i_a, i_b, i_d_ref, i_q_ref, dlearning, out):
    r"""One sample of the current loops into ``out``, the values of CURRENT_OUTPUT_LAYOUT.

    .. math::

        u_d = L_0 [-N_r \hat\omega i_q - (k_{id} / r_d) e_{id}] + \hat q_d

        u_q = L_0 [N_r \hat\omega i_d - (k_{iq} / r_q) e_{iq} + \dot{\hat q}] + \hat q_q
        \qquad (11)

    at the measured electrical angle N_r theta, with (i_d, i_q) the Park transform of
    the measured currents, e = i - i*, (q_d_hat, q_q_hat) from the current law of the
    record; the inverse Park transform gives the phase voltages (u_a, u_b).

    Parameters
    ----------
    p : CurrentParams
        The record (:func:`current_params`).
    s : CurrentState
        The state, advanced in place.
    theta_meas, omega_hat, i_a, i_b : float
        The measurements at t_k, as for :func:`position_step`: encoder angle [rad],
        speed estimate [rad/s], phase currents [A].
    i_d_ref, i_q_ref : float
        i_d*, i_q* of (10) [A].
    dlearning : float
        Time derivative of the position law's learning term [A/s].
    out : ndarray, shape (12,)
        Out: the values of CURRENT_OUTPUT_LAYOUT, by their slots :data:`CO`, the
        references the loops were given last (what a current-fed plant applies).

    Examples
    --------
    At rest, a q-axis current error of -1 A asks for u_q = L0 k_iq / r_q = 9 V; at
    N_r theta = 0 that is phase b:

    >>> from stepper_interfaces.params import validate
    >>> p, s = current_params(validate(current_specs(), {}, ""))
    >>> out = np.zeros(len(CO))
    >>> current_step(p, s, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, out)
    >>> out[[CO.u_q_V, CO.u_b_V, CO.u_a_V]].round(12).tolist()
    [9.0, 9.0, 0.0]
    """
    k = s.k[0]
    s.k[0] = k + 1
    x = p.N_r * theta_meas
    c, sn = math.cos(x), math.sin(x)
    i_d, i_q = park(c, sn, i_a, i_b)
    e_id, e_iq = i_d - i_d_ref, i_q - i_q_ref
    L0, nw = p.L0, p.N_r * omega_hat
    v_d = L0 * (-nw * i_q - p.k_id / p.r_d * e_id)  # (11) without learning terms
    v_q = L0 * (nw * i_d - p.k_iq / p.r_q * e_iq + dlearning)
    q_d, q_q = current_law_step(
        p.law, s.law, k, k * p.ts, e_id, e_iq, omega_hat, i_d, i_q, v_d, v_q
    )
    u_d, u_q = v_d + q_d, v_q + q_q  # (11)
    if p.exc == 3:  # the excitation at u_q, after the law (which reads v_q without it)
        u_q += p.exc_amp * math.sin(p.exc_w * k * p.ts)
    out[CO.u_a_V], out[CO.u_b_V] = inv_park(c, sn, u_d, u_q)
    out[CO.u_d_V], out[CO.u_q_V], out[CO.i_d_A], out[CO.i_q_A] = u_d, u_q, i_d, i_q
    out[CO.e_id_A], out[CO.e_iq_A], out[CO.q_d_hat_V], out[CO.q_q_hat_V] = e_id, e_iq, q_d, q_q
    out[CO.i_d_ref_A], out[CO.i_q_ref_A] = i_d_ref, i_q_ref


class PositionController:
    """The position controller with its state, for a node.

    ``step(theta_meas, omega_hat, i_a, i_b)`` returns the values of
    POSITION_OUTPUT_LAYOUT. ``values``: validated :func:`position_specs` values.
    """

    def __init__(self, values: dict, ts: float = SAMPLE_TIME_S):
        self.p, self.s = position_params(values, ts)
        self.out = np.zeros(len(PO))
        step = compiled_for(position_step, self.p.law)
        self._step = bind(step, self.p, self.s, 0.0, 0.0, 0.0, 0.0, self.out)

    def retune(self, values: dict):
        """The function that puts the controller of ``values`` in place of this one, its
        state kept: a change on a running controller."""
        p = position_params(values, self.p.ts)[0]
        return lambda: setattr(self, "p", p)

    def step(self, theta_meas, omega_hat, i_a, i_b) -> tuple:
        """The output values of one sample (call once per sample, in order)."""
        self._step(self.p, self.s, theta_meas, omega_hat, i_a, i_b, self.out)
        return tuple(self.out.tolist())


class CurrentController:
    """The current controller with its state, for a node.

    ``step(theta_meas, omega_hat, i_a, i_b, i_d_ref, i_q_ref, dlearning)``
    returns the values of CURRENT_OUTPUT_LAYOUT (u_a, u_b first).
    ``values``: validated :func:`current_specs` values.
    """

    def __init__(self, values: dict, ts: float = SAMPLE_TIME_S):
        self.p, self.s = current_params(values, ts)
        self.out = np.zeros(len(CO))
        step = compiled_for(current_step, self.p.law)
        self._step = bind(step, self.p, self.s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self.out)

    def retune(self, values: dict):
        """The function that puts the controller of ``values`` in place of this one, its
        state kept: a change on a running controller."""
        p = current_params(values, self.p.ts)[0]
        return lambda: setattr(self, "p", p)

    def step(self, theta_meas, omega_hat, i_a, i_b, i_d_ref, i_q_ref, dlearning) -> tuple:
        """The output values of one sample (call once per sample, in order)."""
        self._step(
            self.p, self.s, theta_meas, omega_hat, i_a, i_b, i_d_ref, i_q_ref, dlearning, self.out
        )
        return tuple(self.out.tolist())
