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
the ``algorithm`` parameter selects (:mod:`stepper_control.laws`).
"""
from __future__ import annotations

import math

from stepper_interfaces.contract import SAMPLE_TIME_S
from stepper_interfaces.params import ParamSpec, validate

from .laws import CURRENT_LAWS, POSITION_LAWS
from .reference import ReferenceGenerator

_KNOWN = ("rotor_teeth", 50, "N_r, number of rotor teeth [-] (known to the controller, section II)", 1, 1000)
_L0 = ("inductance_H", 3.5e-3, "L0, phase self inductance [H] (known to the controller, section II)", 1e-6, 1.0)

POSITION_COMMON = (
    ParamSpec("algorithm", "pi", "position law: " + ", ".join(POSITION_LAWS), choices=tuple(POSITION_LAWS)),
    ParamSpec(*_KNOWN),
    ParamSpec(*_L0),
    ParamSpec("period_s", 4.0, "T*, period of the reference [s] (paper: 4 s)", 1e-3, 1e4),
    ParamSpec("reference_amplitude_rad", 1.2, "amplitude of the input of filter (20) [rad]", 0.0, 100.0),
    ParamSpec("reference_pole_rad_s", 12.0, "triple pole of filter (20) [rad/s]", 1e-3, 1e4),
    ParamSpec("reference_offset_rad", math.pi, "offset of theta* so that theta*(0) = theta(0) [rad]", -1e6, 1e6),
    ParamSpec("k_theta", 13.0, "k_theta of (2) [1/s] (paper: 13)", 1e-9, 1e6),
    ParamSpec("k_omega", 5.0, "k_omega of (10) [A s/rad] (paper: 5)", 1e-9, 1e6),
    ParamSpec("k_v", -2.0, "k_v of (10) [A/rad] (paper: -2)", -1e6, 1e6),
)

CURRENT_COMMON = (
    ParamSpec("algorithm", "pi", "current law: " + ", ".join(CURRENT_LAWS), choices=tuple(CURRENT_LAWS)),
    ParamSpec(*_KNOWN),
    ParamSpec(*_L0),
    ParamSpec("period_s", 4.0, "T*, period of the reference [s] (paper: 4 s)", 1e-3, 1e4),
    ParamSpec("k_id", 9.0, "k_id of (11) [1/s] (paper: 9)", 1e-9, 1e6),
    ParamSpec("k_iq", 9.0, "k_iq of (11) [1/s] (paper: 9)", 1e-9, 1e6),
    ParamSpec("r_d", 3.5e-3, "r_d of (11) [H] (paper: r_d = L0)", 1e-9, 1e3),
    ParamSpec("r_q", 3.5e-3, "r_q of (11) [H] (paper: r_q = L0)", 1e-9, 1e3),
)


def specs_for(common, laws, values: dict, where: str):
    """Parameter specs of a controller: the common ones plus the selected law's."""
    algo = values.get("algorithm", common[0].default)
    common[0].validate(algo, where)
    return common + laws[algo].PARAMS


def position_specs(values: dict | None = None, where: str = "position_controller: "):
    return specs_for(POSITION_COMMON, POSITION_LAWS, values or {}, where)


def current_specs(values: dict | None = None, where: str = "current_controller: "):
    return specs_for(CURRENT_COMMON, CURRENT_LAWS, values or {}, where)


def _validated(specs_fn, config, where):
    config = config or {}
    return validate(specs_fn(config, where), config, where)


class PositionController:
    """``step(theta_meas, omega_hat, i_a, i_b) -> values of POSITION_OUTPUT_LAYOUT``.

    Holds the reference generator and the position law; call once per sample.
    """

    def __init__(self, config: dict | None = None, ts: float = SAMPLE_TIME_S, validated=False):
        where = "position_controller: "
        p = config if validated else _validated(position_specs, config, where)
        self.p = p
        self.ts = ts
        self.k = 0
        self.ref = ReferenceGenerator(p["reference_amplitude_rad"], p["period_s"],
                                      p["reference_pole_rad_s"], p["reference_offset_rad"], ts)
        self.law = POSITION_LAWS[p["algorithm"]](p, p, ts)
        self.k_theta, self.k_omega, self.k_v = p["k_theta"], p["k_omega"], p["k_v"]
        self.nr = p["rotor_teeth"]

    def step(self, theta_meas, omega_hat, i_a, i_b):
        t = self.k * self.ts
        self.k += 1
        th_ref, dth_ref, _ = self.ref.step()
        e_theta = theta_meas - th_ref                      # (3)
        omega_ref = -self.k_theta * e_theta + dth_ref      # (2)
        e_omega = omega_hat - omega_ref                    # (3)
        x = self.nr * theta_meas
        i_q = -math.sin(x) * i_a + math.cos(x) * i_b
        base = -self.k_omega * e_omega - self.k_v * e_theta
        learn, dlearn = self.law.step(t, e_theta, e_omega, i_q, base)
        i_q_ref = base + learn                             # (10)
        return (th_ref, dth_ref, theta_meas, e_theta, omega_ref, omega_hat, e_omega,
                learn, dlearn, 0.0, i_q_ref)


class CurrentController:
    """``step(theta_meas, omega_hat, i_a, i_b, i_d_ref, i_q_ref, dlearning)
    -> values of CURRENT_OUTPUT_LAYOUT`` (u_a, u_b first)."""

    def __init__(self, config: dict | None = None, ts: float = SAMPLE_TIME_S, validated=False):
        where = "current_controller: "
        p = config if validated else _validated(current_specs, config, where)
        self.p = p
        self.ts = ts
        self.k = 0
        self.nr, self.L0 = p["rotor_teeth"], p["inductance_H"]
        self.gd = p["k_id"] / p["r_d"]
        self.gq = p["k_iq"] / p["r_q"]
        self.law = CURRENT_LAWS[p["algorithm"]](p, p, ts)

    def step(self, theta_meas, omega_hat, i_a, i_b, i_d_ref, i_q_ref, dlearning):
        t = self.k * self.ts
        self.k += 1
        x = self.nr * theta_meas
        c, s = math.cos(x), math.sin(x)
        i_d = c * i_a + s * i_b                    # Park transform
        i_q = -s * i_a + c * i_b
        e_id, e_iq = i_d - i_d_ref, i_q - i_q_ref
        L0, nw = self.L0, self.nr * omega_hat
        v_d = L0 * (-nw * i_q - self.gd * e_id)                  # (11) without learning terms
        v_q = L0 * (nw * i_d - self.gq * e_iq + dlearning)
        ctx = (omega_hat, i_d, i_q, v_d, v_q)
        q_d, q_q = self.law.step(t, e_id, e_iq, ctx)
        u_d, u_q = v_d + q_d, v_q + q_q                         # (11)
        u_a = c * u_d - s * u_q                    # inverse Park transform
        u_b = s * u_d + c * u_q
        return (u_a, u_b, u_d, u_q, i_d, i_q, e_id, e_iq, q_d, q_q)

