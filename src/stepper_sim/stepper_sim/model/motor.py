r"""The hybrid step motor: model (1) of the paper, its torques and back-EMF.

Model (1), written in the fixed (a, b) phase frame, where the H-bridges act and the
Hall sensors measure::

    dtheta/dt = omega
    J domega/dt = eta_q(theta) i_q + eta_d(theta) i_d - T_cog(theta)
                  - T_L(theta) - D omega
    L0 di_a/dt = u_a - R i_a - e_a,   L0 di_b/dt = u_b - R i_b - e_b

with (i_d, i_q) the Park transform of (i_a, i_b) at angle N_r theta and the
back-EMF (e_a, e_b) the inverse Park transform of (omega eta_d, omega eta_q).
Dividing the torque equation by eta_q ... gives exactly the normalised form
(1) of the paper: ``h_p = J / (i_f N_r sum j L_mj cos((1-j) N_r theta))``,
``c_p h_p^-1 J = eta_d``, and the (d, q) current equations of (1) follow from
differentiating the Park transform. With ``K_m = N_r i_f L_m1`` and
``r_j = L_mj / L_m1``::

    eta_q(theta) =  K_m sum_{j=1..n} j r_j cos((j-1) N_r theta)      (1)
    eta_d(theta) = -K_m sum_{j=2..n} j r_j sin((j-1) N_r theta)      (1)
    T_cog(theta) = sum_{j>=4} C_j sin(j N_r theta),  C_j = N_r i_f^2 j L_fj / 2

The rotor's motion (load, friction) is :mod:`stepper_sim.model.mechanics`. With
``electrical: ideal_current`` the motor is the current-fed model of the paper's refs.
[10] and [19] instead: the (d, q) currents equal the current references of the position
loop at every instant, (i_a, i_b) their inverse Park transform at the true angle, and
the electrical equations of (1) drop out (:func:`derivative_current_fed`).
"""

from __future__ import annotations

import math

import numpy as np

from stepper_control.frames import inv_park, park
from stepper_control.jit import njit
from stepper_interfaces.params import ParamSpec

from .mechanics import rotor
from .records import X

__all__ = [
    "ELECTRICAL",
    "MOTOR_PARAMS",
    "motor_fields",
    "harmonics",
    "torques",
    "derivative",
    "derivative_current_fed",
]

ELECTRICAL = ("full_order", "ideal_current")
"""The plant's electrical part: model (1) fed by the bridges' voltages, or the current-fed
model of refs. [10], [19], whose currents are the position loop's references."""


def _ratios_check(v):
    return None if len(v) >= 4 and v[0] == 1.0 else "needs n >= 4 values, the first 1.0"


MOTOR_PARAMS = (
    ParamSpec(
        "electrical",
        "full_order",
        "the electrical part: 'full_order', model (1) fed by the H-bridges' voltages (the "
        "paper's plant); 'ideal_current', the current-fed model of refs. [10], [19]: "
        "i_d = i_d*, i_q = i_q* of the position controller at every instant, turned to "
        "(a, b) at the true angle, the current controller's voltages recorded, not applied",
        choices=ELECTRICAL,
    ),
    # motor (Aerotech 310SMB3 class, NEMA 34; values of ../shared/DESIGN.md)
    ParamSpec(
        "rotor_teeth", 50, "N_r, number of rotor teeth [-]; 1.8 deg hybrid stepper", 1, 1000
    ),
    ParamSpec(
        "torque_constant_Nm_A",
        0.31,
        "K_m = N_r i_f L_m1 [N m/A]; 2.6 N m stall = sqrt(2) K_m 6 A",
        1e-6,
        100.0,
        tunable=True,
    ),
    ParamSpec(
        "flux_harmonic_ratios",
        [1.0, 0.0, 0.03, 0.0, 0.01],
        "L_mj / L_m1 for j = 1..n [-] (n >= 4; first element 1); assumed non-sinusoidal flux",
        -1.0,
        1.0,
        check=_ratios_check,
        tunable=True,
    ),
    ParamSpec(
        "cogging_torques_Nm",
        [0.08, 0.0],
        "C_j = N_r i_f^2 j L_fj / 2 for j = 4, 5, ... [N m]; detent ~3 % of stall (assumed)",
        -10.0,
        10.0,
        tunable=True,
    ),
    ParamSpec(
        "resistance_ohm",
        0.4,
        "R, phase resistance [ohm]; NEMA 34 5.5 A datasheet class",
        1e-6,
        100.0,
        tunable=True,
    ),
    ParamSpec(
        "inductance_H",
        3.5e-3,
        "L0, phase self inductance [H]; NEMA 34 5.5 A datasheet class",
        1e-6,
        1.0,
        tunable=True,
    ),
    ParamSpec(
        "rotor_inertia_kg_m2",
        1.4e-4,
        "J_rotor [kg m^2]; datasheet class",
        1e-9,
        10.0,
        tunable=True,
    ),
)
"""The motor's parameters, with unit and provenance."""


def motor_fields(v: dict) -> dict:
    """The fields of :class:`~stepper_sim.model.records.PlantParams` of the motor, from
    validated values ``v``."""
    km = v["torque_constant_Nm_A"]
    return dict(
        N_r=float(v["rotor_teeth"]),
        eta=np.array([km * j * r for j, r in enumerate(v["flux_harmonic_ratios"], start=1)]),
        cog=np.array(v["cogging_torques_Nm"], dtype=np.float64),
        R=v["resistance_ohm"],
        L0=v["inductance_H"],
        ideal=v["electrical"] == "ideal_current",
    )


def harmonics(p) -> int:
    """How many harmonics of N_r theta the flux and cogging terms need."""
    return max(len(p.eta), 4 + len(p.cog))


@njit(cache=True, inline="always")  # on the step's path: no call
def torques(p, x, cs, ss):
    r"""The torque functions of (1), the Park currents and the motor's torque at ``x``.

    .. math::

        \eta_q = K_m \sum_j j r_j \cos((j-1) N_r \theta), \quad
        \eta_d = -K_m \sum_{j \ge 2} j r_j \sin((j-1) N_r \theta),

        T_m = \eta_q i_q + \eta_d i_d - \sum_{j \ge 4} C_j \sin(j N_r \theta)   \qquad (1)

    Parameters
    ----------
    p : PlantParams
        The record.
    x : ndarray, shape (4,)
        The state, slots X: theta [rad], omega [rad/s], i_a, i_b [A].
    cs, ss : ndarray, shape (n + 1,)
        Out: cos(j N_r theta), sin(j N_r theta), j = 0..n.

    Returns
    -------
    eta_q, eta_d : float
        [N m/A].
    i_d, i_q : float
        The Park transform of (i_a, i_b) at N_r theta [A].
    t_m : float
        T_e - T_cog [N m].

    Examples
    --------
    >>> from stepper_sim.model.plant import plant_at_start
    >>> p, s = plant_at_start()  # the default plant: K_m = 0.31 N m/A, 3 % of L_m3
    >>> h = np.zeros(len(p.eta) + len(p.cog) + 5)
    >>> eta_q = torques(p, s.x, h, h.copy())[0]  # at theta = pi, cos(j N_r pi) = 1
    >>> round(eta_q, 6) == round(0.31 * (1 + 3 * 0.03 + 5 * 0.01), 6)
    True
    """
    theta, i_a, i_b = x[X.theta_rad], x[X.i_a_A], x[X.i_b_A]
    a = p.N_r * theta
    c1, s1 = math.cos(a), math.sin(a)
    cs[0], ss[0], cs[1], ss[1] = 1.0, 0.0, c1, s1
    for j in range(2, len(cs)):  # Chebyshev recurrence of the harmonics
        cs[j] = cs[j - 1] * c1 - ss[j - 1] * s1
        ss[j] = ss[j - 1] * c1 + cs[j - 1] * s1
    eta_q = 0.0
    for j in range(len(p.eta)):
        eta_q += p.eta[j] * cs[j]  # eta_q (1), cos((j-1) N_r theta)
    eta_d = 0.0
    for j in range(1, len(p.eta)):
        eta_d -= p.eta[j] * ss[j]  # eta_d (1), sin((j-1) N_r theta)
    t_cog = 0.0
    for j in range(len(p.cog)):
        t_cog += p.cog[j] * ss[j + 4]  # cogging, sin(j N_r theta), j >= 4
    i_d, i_q = park(c1, s1, i_a, i_b)
    torque = eta_q * i_q + eta_d * i_d
    return eta_q, eta_d, i_d, i_q, torque - t_cog


@njit(cache=True, inline="always")  # on the step's path: no call
def _rotor(p, x, cs, ss, out, stuck):
    """d theta/dt and d omega/dt of (1) into ``out``; (eta_q, eta_d) at theta."""
    eta_q, eta_d, _, _, t_m = torques(p, x, cs, ss)
    rotor(p, x, t_m, out, stuck)
    return eta_q, eta_d


@njit(cache=True, inline="always")  # on the step's path: no call
def derivative(p, x, u_a, u_b, cs, ss, out, r_ohm, stuck):
    r"""dx/dt of model (1) into ``out``, for phase voltages applied at the terminals.

    .. math::

        \dot\theta = \omega, \quad
        J \dot\omega = \eta_q i_q + \eta_d i_d - T_{cog} - m g l \sin\theta - T_f - D \omega,

        L_0 \dot i_a = u_a - R i_a - e_a, \quad L_0 \dot i_b = u_b - R i_b - e_b   \qquad (1)

    with (i_d, i_q) the Park transform of (i_a, i_b) at N_r theta, (e_a, e_b) the
    inverse Park transform of (omega eta_d, omega eta_q) and T_f the Coulomb and Stribeck
    friction (:func:`~stepper_sim.model.mechanics.friction`, 0 when both are 0: model (1)
    as the paper writes it).

    Parameters
    ----------
    p : PlantParams
        The record.
    x : ndarray, shape (4,)
        The state, slots :data:`~stepper_sim.model.records.X`: theta [rad], omega
        [rad/s], i_a, i_b [A].
    u_a, u_b : float
        Phase voltages [V].
    cs, ss : ndarray, shape (n + 1,)
        Scratch for cos(j N_r theta), sin(j N_r theta), j = 0..n.
    out : ndarray, shape (4,)
        Out: dx/dt, slots X ([rad/s], [rad/s^2], [A/s], [A/s]).
    r_ohm : float
        The phase resistance R at the winding's temperature [ohm].
    stuck : float
        1.0 while static friction holds the rotor (``AUX``), else 0.0.

    Returns
    -------
    eta_q, eta_d : float
        The torque functions of (1) at theta [N m/A].

    Examples
    --------
    >>> from stepper_sim.model.plant import plant_at_start
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> dx, h = np.zeros(4), np.zeros(len(p.eta) + len(p.cog) + 5)
    >>> _ = derivative(p, s.x, 1.0, 0.0, h, h.copy(), dx, p.R, 0.0)
    >>> round(float(dx[X.i_a_A]) * p.L0, 12)  # at rest, no current: L0 di_a/dt = u_a
    1.0
    """
    omega, i_a, i_b = x[X.omega_rad_s], x[X.i_a_A], x[X.i_b_A]
    eta_q, eta_d = _rotor(p, x, cs, ss, out, stuck)
    c1, s1 = cs[1], ss[1]
    e_a, e_b = inv_park(c1, s1, omega * eta_d, omega * eta_q)  # back-EMF
    inv_l = 1.0 / p.L0
    out[X.i_a_A] = (u_a - r_ohm * i_a - e_a) * inv_l  # (1)
    out[X.i_b_A] = (u_b - r_ohm * i_b - e_b) * inv_l
    return eta_q, eta_d


@njit(cache=True)
def current_fed(p, x, i_d_ref, i_q_ref):
    """Put the phase currents of the current-fed plant into ``x``: (i_d, i_q) = (i_d*, i_q*)
    turned to (a, b) at the true angle N_r theta (inverse Park)."""
    a = p.N_r * x[X.theta_rad]
    x[X.i_a_A], x[X.i_b_A] = inv_park(math.cos(a), math.sin(a), i_d_ref, i_q_ref)


@njit(cache=True)
def derivative_current_fed(p, x, i_d_ref, i_q_ref, cs, ss, out, stuck):
    r"""dx/dt of the current-fed model of refs. [10], [19] into ``out``: the mechanics of
    (1) with the currents of the references, which the electrical part follows exactly.

    .. math::

        i_d = i_d^*, \quad i_q = i_q^*, \quad
        J \dot\omega = \eta_q i_q^* + \eta_d i_d^* - T_{cog} - m g l \sin\theta - T_f
        - D \omega

    The phase currents in ``x`` are set to those of the references at its angle
    (:func:`current_fed`); their derivatives are 0 (RK4 then keeps them, and the plant's
    step sets them again at the interval's end).

    Parameters
    ----------
    p, x, cs, ss, out, stuck
        As for :func:`derivative`.
    i_d_ref, i_q_ref : float
        The position loop's current references i_d*, i_q* [A], in place of the voltages.

    Examples
    --------
    >>> from stepper_sim.model.plant import plant_at_start
    >>> p, s = plant_at_start({"electrical": "ideal_current"})  # at rest at theta = pi
    >>> dx, h = np.zeros(4), np.zeros(len(p.eta) + len(p.cog) + 5)
    >>> _ = derivative_current_fed(p, s.x, 0.0, 2.0, h, h.copy(), dx, 0.0)
    >>> bool(abs(s.x[X.i_b_A] - 2.0) < 1e-12), float(dx[X.i_a_A]), float(dx[X.i_b_A])
    (True, 0.0, 0.0)
    """
    current_fed(p, x, i_d_ref, i_q_ref)
    eta_q, eta_d = _rotor(p, x, cs, ss, out, stuck)
    out[X.i_a_A] = 0.0
    out[X.i_b_A] = 0.0
    return eta_q, eta_d
