r"""The rotor's motion: the single-link load, viscous, Coulomb and Stribeck friction.

The mechanical equation of model (1), with the torque of the motor (electromagnetic
torque less cogging, :func:`stepper_sim.model.motor.torques`) as its input::

    dtheta/dt = omega
    J domega/dt = T_m - T_L(theta) - T_f - D omega,     T_L(theta) = m g l sin(theta)

J is the rotor's inertia plus the link's: a thin bar of the paper's 21 cm with a ball at
its end (masses assumed, see ``config/motor.yaml``); theta = pi is the link vertical.
T_f is the friction of bearings and seal, with stick at rest (Karnopp's model), 0 on the
default plant as in the paper's model (1).
"""

from __future__ import annotations

import math

from stepper_control.jit import njit
from stepper_interfaces.params import ParamSpec

from .records import AUX, X

__all__ = ["G", "MECHANICS_PARAMS", "load_inertia", "mechanics_fields", "friction"]

G = 9.80665
"""Standard gravity [m/s^2]."""


def _tunable(name, default, text, lo=0.0, hi=10.0):
    return ParamSpec(name, default, text, lo, hi, tunable=True)


MECHANICS_PARAMS = (
    _tunable("viscous_friction_Nm_s_rad", 2e-3, "D, viscous friction [N m s/rad] (assumed)"),
    _tunable(
        "coulomb_friction_Nm",
        0.0,
        "T_C, Coulomb friction of bearings and seal [N m] (0: none; bench class 0.02, "
        "about 1 % of stall)",
    ),
    _tunable(
        "stribeck_friction_Nm",
        0.0,
        "T_S, static friction above Coulomb at rest: breakaway at T_C + T_S [N m] (0: none)",
    ),
    _tunable(
        "stribeck_speed_rad_s",
        0.05,
        "omega_S, Stribeck speed: T_S exp(-(omega/omega_S)^2) [rad/s]",
        1e-6,
        100.0,
    ),
    _tunable(
        "stick_band_rad_s",
        1e-3,
        "|omega| below which the rotor sticks while the torque is below breakaway [rad/s] "
        "(Karnopp's band)",
        1e-9,
        1.0,
    ),
    # single-link load: 21 cm bar with a brass ball at the end
    _tunable(
        "bar_mass_kg",
        0.165,
        "mass of the 21 cm link bar [kg]: steel 20 x 5 mm (assumed, see config/motor.yaml)",
        0.0,
        100.0,
    ),
    _tunable("bar_length_m", 0.21, "length of the link bar [m] (paper section VI)"),
    _tunable(
        "ball_mass_kg", 0.285, "mass of the brass ball [kg]: 40 mm diameter (assumed)", 0.0, 100.0
    ),
    _tunable(
        "ball_arm_m", 0.23, "distance of the ball centre from the shaft [m]: bar + ball radius"
    ),
)
"""The load's and the friction's parameters, with unit and provenance."""


def load_inertia(v: dict) -> float:
    """J of the thin bar and the point-mass ball [kg m^2]."""
    return (
        v["bar_mass_kg"] * v["bar_length_m"] ** 2 / 3.0 + v["ball_mass_kg"] * v["ball_arm_m"] ** 2
    )


def mechanics_fields(v: dict) -> dict:
    """The fields of :class:`~stepper_sim.model.records.PlantParams` of the rotor's motion,
    from validated values ``v`` (the rotor's inertia is the motor's parameter)."""
    mgl = G * (v["bar_mass_kg"] * v["bar_length_m"] / 2.0 + v["ball_mass_kg"] * v["ball_arm_m"])
    return dict(
        J=v["rotor_inertia_kg_m2"] + load_inertia(v),
        mgl=mgl,
        D=v["viscous_friction_Nm_s_rad"],
        T_c=v["coulomb_friction_Nm"],
        T_s=v["stribeck_friction_Nm"],
        T_brk=v["coulomb_friction_Nm"] + v["stribeck_friction_Nm"],
        w_s=v["stribeck_speed_rad_s"],
        w_band=v["stick_band_rad_s"],
    )


@njit(cache=True, inline="always")  # on the step's path: no call
def friction(p, omega, t_ext, stuck):
    r"""The friction torque [N m] on the rotor, Coulomb and Stribeck, at speed ``omega``
    [rad/s] under the torque ``t_ext`` [N m] of everything else (viscous D omega apart).

    .. math::

        T_f = \mathrm{sign}(\omega) \left(T_C + T_S e^{-(\omega/\omega_S)^2}\right),
        \quad \omega \ne 0; \qquad
        T_f = \mathrm{clip}(T_{ext}, \pm (T_C + T_S)), \quad \omega = 0 \text{ or stuck}

    At rest (or ``stuck``, see :data:`~stepper_sim.model.records.AUX`) it balances
    ``t_ext`` up to the breakaway torque T_C + T_S, so that the rotor stays at rest below
    it (Karnopp's model): no sign that flips from step to step, no chattering.

    Parameters
    ----------
    p : PlantParams
        The record.
    omega : float
        The rotor's speed [rad/s].
    t_ext : float
        The torque of the motor and the load on the rotor [N m].
    stuck : float
        1.0 while static friction holds the rotor, else 0.0.

    Examples
    --------
    >>> from stepper_sim.model.plant import plant_at_start
    >>> p, _ = plant_at_start({"coulomb_friction_Nm": 0.02, "stribeck_friction_Nm": 0.01})
    >>> friction(p, 0.0, 0.025, 0.0), friction(p, 0.0, 0.5, 1.0), friction(p, -1.0, 0.0, 0.0)
    (0.025, 0.03, -0.02)
    """
    if stuck != 0.0 or omega == 0.0:
        return max(-p.T_brk, min(p.T_brk, t_ext))
    return math.copysign(p.T_c + p.T_s * math.exp(-((omega / p.w_s) ** 2)), omega)


@njit(cache=True, inline="always")  # on the step's path: no call
def rotor(p, x, t_motor, out, stuck):
    """d theta/dt and d omega/dt of (1) into ``out`` (slots :data:`X`), for the motor's
    torque ``t_motor`` = T_e - T_cog [N m] at state ``x``."""
    omega = x[X.omega_rad_s]
    t_ext = t_motor - p.mgl * math.sin(x[X.theta_rad])  # T_L = m g l sin(theta)
    t_f = friction(p, omega, t_ext, stuck) if p.T_brk != 0.0 else 0.0
    out[X.theta_rad] = omega
    out[X.omega_rad_s] = (t_ext - t_f - p.D * omega) / p.J  # (1)


@njit(cache=True)
def stick_or_slip(p, x, aux, w0, stuck, t_motor):
    """After an integration step from speed ``w0`` [rad/s] to ``x``: the rotor sticks
    (omega set to 0) when the step ends within the stick band or crosses omega = 0 while
    the torque on it is below breakaway, and breaks away when it is above (Karnopp);
    ``stuck`` is the step's start value of ``aux[AUX.stuck]``, ``t_motor`` the motor's
    torque at ``x`` [N m]."""
    w1 = x[X.omega_rad_s]
    t_ext = t_motor - p.mgl * math.sin(x[X.theta_rad])
    if abs(t_ext) > p.T_brk:
        aux[AUX.stuck] = 0.0
    elif stuck != 0.0 or w0 * w1 < 0.0 or abs(w1) < p.w_band:
        aux[AUX.stuck] = 1.0
        x[X.omega_rad_s] = 0.0
