"""Full-order voltage-fed hybrid step motor with drive, sensors and load.

The motor is model (1) of the paper, written in the fixed (a, b) phase
frame, where the H-bridges act and the Hall sensors measure::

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
    T_L(theta)   = m g l sin(theta)

The block is a record (:class:`PlantParams`, built once by
:func:`plant_params` from the validated :data:`PLANT_PARAMS`), a state
(:class:`PlantState`) and compiled functions: :func:`plant_measure` (sensors
at t_k), :func:`plant_true_state`, :func:`plant_advance` (H-bridges, then
RK4 of (1) over [t_k, t_k+1)) and :func:`plant_fault` (the drive's
protection); :func:`plant_sample` calls the last two and the first two in turn, one
sample in one call. :class:`MotorPlant` holds them together for the node; the
engine calls them inside its loop. Every parameter has its unit and
provenance in :data:`PLANT_PARAMS` and in ``config/motor.yaml``; the sensor
noise is seeded (:class:`SensorNoise`).

With ``electrical: ideal_current`` the plant is the current-fed model of the
paper's refs. [10] and [19] instead: the (d, q) currents equal the current
references of the position loop at every instant, (i_a, i_b) their inverse
Park transform at the true angle, and the electrical equations of (1), the
bridges and the voltages drop out (:func:`derivative_current_fed`); the
mechanics, cogging, flux harmonics, load and sensors are the same.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from stepper_control.frames import inv_park, park
from stepper_control.jit import bind, njit
from stepper_interfaces.contract import SAMPLE_TIME_S, TRUE_STATE_LAYOUT, slots
from stepper_interfaces.params import ParamSpec

from ..errors import PlantTrip

__all__ = [
    "G",
    "PLANT_PARAMS",
    "PlantParams",
    "PlantState",
    "plant_params",
    "plant_state",
    "plant_at_start",
    "derivative",
    "derivative_current_fed",
    "plant_measure",
    "plant_true_state",
    "plant_sample",
    "plant_advance",
    "plant_fault",
    "FAULTS",
    "trip_of",
    "SensorNoise",
    "MotorPlant",
    "NOISE",
    "SENSORS",
    "SAMPLED",
]

X = slots("PlantStateVector", ["theta_rad", "omega_rad_s", "i_a_A", "i_b_A"])
"""The slots of the state vector x of (1) and of its derivative."""
TS = TRUE_STATE_LAYOUT.slot
NOISE = slots("HallNoise", ["i_a_A", "i_b_A"])
"""The slots of a sample of the Hall channels' noise (:class:`SensorNoise`)."""
SENSORS = slots("Sensors", ["theta_rad", "i_a_A", "i_b_A"])
"""What the sensors read at t_k: the encoder angle and the two Hall currents."""
SAMPLED = slots("Sampled", SENSORS._fields + tuple("true_" + f for f in TS._fields))
"""The row of :func:`plant_sample`: the :data:`SENSORS` values, then the true state (its
names prefixed ``true_``)."""

G = 9.80665
"""Standard gravity [m/s^2]."""


def _per_phase(v):
    return None if len(v) == 2 else "needs 2 values (phase a, phase b)"


def _ratios_check(v):
    return None if len(v) >= 4 and v[0] == 1.0 else "needs n >= 4 values, the first 1.0"


ELECTRICAL = ("full_order", "ideal_current")
"""The plant's electrical part: model (1) fed by the bridges' voltages, or the current-fed
model of refs. [10], [19], whose currents are the position loop's references."""

PLANT_PARAMS = (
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
    ParamSpec(
        "viscous_friction_Nm_s_rad",
        2e-3,
        "D, viscous friction [N m s/rad] (assumed)",
        0.0,
        10.0,
        tunable=True,
    ),
    ParamSpec(
        "coulomb_friction_Nm",
        0.0,
        "T_C, Coulomb friction of bearings and seal [N m] (0: none; bench class 0.02, "
        "about 1 % of stall)",
        0.0,
        10.0,
        tunable=True,
    ),
    ParamSpec(
        "stribeck_friction_Nm",
        0.0,
        "T_S, static friction above Coulomb at rest: breakaway at T_C + T_S [N m] (0: none)",
        0.0,
        10.0,
        tunable=True,
    ),
    ParamSpec(
        "stribeck_speed_rad_s",
        0.05,
        "omega_S, Stribeck speed: T_S exp(-(omega/omega_S)^2) [rad/s]",
        1e-6,
        100.0,
        tunable=True,
    ),
    ParamSpec(
        "stick_band_rad_s",
        1e-3,
        "|omega| below which the rotor sticks while the torque is below breakaway [rad/s] "
        "(Karnopp's band)",
        1e-9,
        1.0,
        tunable=True,
    ),
    ParamSpec(
        "resistance_temp_coeff_1_K",
        0.0,
        "alpha of R(T) = R (1 + alpha dT) [1/K] (0: R constant; copper 0.00393)",
        0.0,
        0.1,
        tunable=True,
    ),
    ParamSpec(
        "thermal_resistance_K_W",
        1.5,
        "R_th, winding to ambient [K/W]: dT = R_th P_cu at steady state (NEMA 34 class)",
        1e-3,
        100.0,
        tunable=True,
    ),
    ParamSpec(
        "thermal_time_constant_s",
        900.0,
        "tau_th = R_th C_th of the winding temperature [s] (NEMA 34 class, 10-20 min)",
        1e-3,
        1e6,
        tunable=True,
    ),
    # single-link load: 21 cm bar with a brass ball at the end
    ParamSpec(
        "bar_mass_kg",
        0.165,
        "mass of the 21 cm link bar [kg]: steel 20 x 5 mm (assumed, see config/motor.yaml)",
        0.0,
        100.0,
        tunable=True,
    ),
    ParamSpec(
        "bar_length_m",
        0.21,
        "length of the link bar [m] (paper section VI)",
        0.0,
        10.0,
        tunable=True,
    ),
    ParamSpec(
        "ball_mass_kg",
        0.285,
        "mass of the brass ball [kg]: 40 mm diameter (assumed)",
        0.0,
        100.0,
        tunable=True,
    ),
    ParamSpec(
        "ball_arm_m",
        0.23,
        "distance of the ball centre from the shaft [m]: bar + ball radius",
        0.0,
        10.0,
        tunable=True,
    ),
    # drive: two H-bridges on the bench supply
    ParamSpec(
        "bus_voltage_V",
        80.0,
        "DC bus voltage [V] (paper: GEN-300-11 set to 80 V)",
        0.0,
        1000.0,
        tunable=True,
    ),
    ParamSpec(
        "supply_current_limit_A",
        10.0,
        "bench supply current limit [A] (paper: 10 A)",
        1e-3,
        1000.0,
        tunable=True,
    ),
    ParamSpec(
        "pwm_mode",
        "averaged",
        "H-bridge model: 'averaged' duty cycle or 'switched' 4 kHz unipolar PWM",
        choices=("averaged", "switched"),
    ),
    ParamSpec(
        "dead_time_s",
        0.0,
        "t_d, H-bridge dead-time per switching edge [s] (0: none; gate-driver datasheet "
        "class 1-2 us)",
        0.0,
        2e-5,
        tunable=True,
    ),
    ParamSpec(
        "dead_time_compensation",
        False,
        "the drive adds 2 t_d / Ts sign(i) to each duty cycle, as real drives do",
        tunable=True,
    ),
    ParamSpec(
        "computation_delay_samples",
        0,
        "0: voltages of step k applied over "
        "[t_k, t_k+1); 1: over [t_k+1, t_k+2), like a DSP that writes the PWM registers "
        "one sample late",
        0,
        1,
    ),
    # sensors
    ParamSpec(
        "encoder_ppr",
        1000,
        "encoder pulses per revolution [-] (paper: 1000 ppr, x4 decoding)",
        1,
        10**7,
    ),
    ParamSpec(
        "encoder_eccentricity_rad",
        0.0,
        "once-per-revolution angle error e sin(theta + phase) of an eccentric disc [rad] "
        "(0: none; 1000 ppr modular encoder class 1e-3, about 3 arc-min)",
        0.0,
        0.1,
    ),
    ParamSpec(
        "encoder_eccentricity_phase_rad", 0.0, "phase of the eccentricity error [rad]", -10.0, 10.0
    ),
    ParamSpec(
        "encoder_line_error_rad",
        0.0,
        "standard deviation of each line's position error, drawn once per plant from the "
        "seed [rad] (0: none; class 2e-4, 3 % of a line pitch)",
        0.0,
        0.01,
    ),
    ParamSpec(
        "current_noise_std_A",
        0.005,
        "Hall sensor white noise, standard deviation [A] (0: ideal)",
        0.0,
        10.0,
    ),
    ParamSpec(
        "current_offset_A",
        [0.0, 0.0],
        "Hall sensor offsets of phases a, b [A]",
        -10.0,
        10.0,
        check=_per_phase,
        tunable=True,
    ),
    ParamSpec(
        "current_gain_error",
        [0.0, 0.0],
        "relative gain errors of the Hall channels a, b [-] (0: none; class +/-0.01)",
        -0.5,
        0.5,
        check=_per_phase,
        tunable=True,
    ),
    ParamSpec(
        "current_offset_drift_A",
        [0.0, 0.0],
        "offset drift of the Hall channels a, b as they warm up, reached with the drift "
        "time constant [A] (0: none; class +/-0.02)",
        -10.0,
        10.0,
        check=_per_phase,
        tunable=True,
    ),
    ParamSpec(
        "current_offset_drift_time_s",
        60.0,
        "time constant of the offset drift [s]",
        1e-3,
        1e6,
        tunable=True,
    ),
    ParamSpec(
        "current_adc_bits",
        12,
        "ADC resolution of the current channels [bit] (0: not quantised)",
        0,
        24,
    ),
    ParamSpec(
        "current_sensor_range_A",
        10.0,
        "full-scale range of the current channels, +/- [A]",
        1e-3,
        1000.0,
    ),
    ParamSpec("seed", 1, "seed of the sensor noise generator [-]", 0, 2**31 - 1),
    # drive protection (trips like a real drive)
    ParamSpec(
        "trip_current_A",
        12.0,
        "phase current trip level of the drive [A] (2x rated 6 A, assumed)",
        1e-3,
        1e308,
        tunable=True,
    ),
    ParamSpec(
        "trip_speed_rad_s",
        60.0,
        "overspeed trip level [rad/s] (~570 rpm, assumed)",
        1e-3,
        1e308,
        tunable=True,
    ),
    # integration and initial state
    ParamSpec(
        "substeps",
        1,
        "RK4 steps per sample Ts [-] (justified by tests/test_plant.py::test_convergence*)",
        1,
        1000,
    ),
    ParamSpec(
        "initial_theta_rad", math.pi, "theta(0) [rad] (paper: pi, link vertical)", -1e6, 1e6
    ),
    ParamSpec("initial_omega_rad_s", 0.0, "omega(0) [rad/s] (paper: at rest)", -1e6, 1e6),
)


class PlantParams(NamedTuple):
    """The plant's record: every constant the equations read, by name, in SI units."""

    N_r: float  # Rotor teeth [-]
    eta: np.ndarray  # K_m j r_j for j = 1..n, the coefficients of eta_q and eta_d in (1) [N m/A]
    cog: np.ndarray  # C_j for j = 4, 5, ... [N m]
    R: float  # Phase resistance [ohm]
    L0: float  # Phase inductance [H]
    J: float  # Rotor plus load inertia [kg m^2]
    mgl: float  # m g l of the load torque T_L = m g l sin(theta) [N m]
    D: float  # Viscous friction [N m s/rad]
    V_bus: float  # DC bus voltage [V]
    I_supply: float  # Supply current limit [A]
    switched: bool  # Switched 4 kHz PWM (else the averaged bridge)
    delay: int  # Computation delay [samples], 0 or 1
    substeps: int  # RK4 steps per sample
    counts_per_rad: float  # Encoder counts per radian, 4 ppr / (2 pi)
    adc_lsb: float  # Current ADC step [A] (0: not quantised)
    sensor_range: float  # Current channel full scale, +/- [A]
    offset_a: float  # Hall offset of phase a [A]
    offset_b: float  # Hall offset of phase b [A]
    trip_current: float  # Phase current trip level [A]
    trip_speed: float  # Overspeed trip level [rad/s]
    T_c: float  # Coulomb friction [N m]
    T_s: float  # Static friction above Coulomb [N m]
    T_brk: float  # Breakaway torque T_c + T_s [N m]
    w_s: float  # Stribeck speed [rad/s]
    w_band: float  # Stick band [rad/s]
    alpha: float  # Temperature coefficient of R [1/K]
    R_th: float  # Thermal resistance [K/W]
    th_decay: float  # exp(-Ts / tau_th) [-]
    dead: float  # Dead-time duty error 2 t_d / Ts [-]
    dead_comp: bool  # The drive compensates the dead-time
    ecc: float  # Encoder eccentricity error amplitude [rad]
    ecc_phase: float  # Its phase [rad]
    line_err: np.ndarray  # Each encoder line's position error [rad] (empty: none)
    lines_per_rad: float  # Encoder lines per radian, ppr / (2 pi)
    gain_a: float  # Relative gain error of Hall channel a [-]
    gain_b: float  # Relative gain error of Hall channel b [-]
    drift_a: float  # Offset drift of channel a [A]
    drift_b: float  # Offset drift of channel b [A]
    tau_drift: float  # Time constant of the offset drift [s]
    ideal: bool  # Current-fed: the currents are the references, not model (1)'s
    ts: float  # Sample time [s]


AUX = slots("PlantAux", ["t_s", "dT_K", "stuck"])
"""The slow states of :attr:`PlantState.aux`: time since the start [s], winding temperature
rise [K], and 1.0 while the rotor sticks (static friction holds it), else 0.0."""


class PlantState(NamedTuple):
    """The plant's state, updated in place."""

    x: np.ndarray  # (theta [rad], omega [rad/s], i_a [A], i_b [A]), slots X
    u: np.ndarray  # Phase voltages applied over the last interval (u_a, u_b) [V]
    bus: np.ndarray
    """Last interval's (bus current [A], bus voltage [V], saturated, current-limited)."""
    pending: np.ndarray
    """The command held back by the computation delay: (u_a, u_b) [V], or (i_d*, i_q*) [A]
    of a current-fed plant."""
    work: np.ndarray  # Scratch: harmonics, RK4 slopes and stage state
    aux: np.ndarray  # Slow states, slots AUX: time [s], temperature rise [K], stuck


def load_inertia(v: dict) -> float:
    """J of the thin bar and the point-mass ball [kg m^2]."""
    return (
        v["bar_mass_kg"] * v["bar_length_m"] ** 2 / 3.0 + v["ball_mass_kg"] * v["ball_arm_m"] ** 2
    )


def plant_params(v: dict, ts: float = SAMPLE_TIME_S) -> PlantParams:
    """The record from validated :data:`PLANT_PARAMS` values ``v``."""
    km = v["torque_constant_Nm_A"]
    bits = v["current_adc_bits"]
    rng = v["current_sensor_range_A"]
    mgl = G * (v["bar_mass_kg"] * v["bar_length_m"] / 2.0 + v["ball_mass_kg"] * v["ball_arm_m"])
    return PlantParams(
        N_r=float(v["rotor_teeth"]),
        eta=np.array([km * j * r for j, r in enumerate(v["flux_harmonic_ratios"], start=1)]),
        cog=np.array(v["cogging_torques_Nm"], dtype=np.float64),
        R=v["resistance_ohm"],
        L0=v["inductance_H"],
        J=v["rotor_inertia_kg_m2"] + load_inertia(v),
        mgl=mgl,
        D=v["viscous_friction_Nm_s_rad"],
        V_bus=v["bus_voltage_V"],
        I_supply=v["supply_current_limit_A"],
        switched=v["pwm_mode"] == "switched",
        delay=v["computation_delay_samples"],
        substeps=v["substeps"],
        counts_per_rad=4 * v["encoder_ppr"] / (2 * math.pi),
        adc_lsb=2 * rng / 2**bits if bits else 0.0,
        sensor_range=rng,
        offset_a=v["current_offset_A"][0],
        offset_b=v["current_offset_A"][1],
        trip_current=v["trip_current_A"],
        trip_speed=v["trip_speed_rad_s"],
        T_c=v["coulomb_friction_Nm"],
        T_s=v["stribeck_friction_Nm"],
        T_brk=v["coulomb_friction_Nm"] + v["stribeck_friction_Nm"],
        w_s=v["stribeck_speed_rad_s"],
        w_band=v["stick_band_rad_s"],
        alpha=v["resistance_temp_coeff_1_K"],
        R_th=v["thermal_resistance_K_W"],
        th_decay=math.exp(-ts / v["thermal_time_constant_s"]),
        dead=2.0 * v["dead_time_s"] / ts,
        dead_comp=bool(v["dead_time_compensation"]),
        ecc=v["encoder_eccentricity_rad"],
        ecc_phase=v["encoder_eccentricity_phase_rad"],
        line_err=line_errors(v),
        lines_per_rad=v["encoder_ppr"] / (2 * math.pi),
        gain_a=v["current_gain_error"][0],
        gain_b=v["current_gain_error"][1],
        drift_a=v["current_offset_drift_A"][0],
        drift_b=v["current_offset_drift_A"][1],
        tau_drift=v["current_offset_drift_time_s"],
        ideal=v["electrical"] == "ideal_current",
        ts=ts,
    )


LINE_ERROR_STREAM = 7
"""The stream of numpy's generator, seeded ``(seed, LINE_ERROR_STREAM)``, that draws the
encoder's line errors: independent of the Hall noise's stream, the same for the same seed."""


def line_errors(v: dict) -> np.ndarray:
    """Each encoder line's position error [rad], ``encoder_ppr`` draws of a normal of
    standard deviation ``encoder_line_error_rad`` (empty when it is 0), seeded."""
    std = v["encoder_line_error_rad"]
    if std == 0.0:
        return np.zeros(0)
    rng = np.random.default_rng((v["seed"], LINE_ERROR_STREAM))
    return rng.standard_normal(v["encoder_ppr"]) * std


def plant_at_start(values: dict | None = None, ts: float = SAMPLE_TIME_S):
    """The record and the state at t = 0 of the plant of ``values`` (defaults for what it
    leaves out), validated as a parameter file is: ``(PlantParams, PlantState)``."""
    from stepper_interfaces.params import validate

    v = validate(PLANT_PARAMS, dict(values or {}), "motor_plant: ")
    p = plant_params(v, ts)
    return p, plant_state(p, v)


def _harmonics(p):
    """How many harmonics of N_r theta the flux and cogging terms need."""
    return max(len(p.eta), 4 + len(p.cog))


def plant_state(p: PlantParams, v: dict) -> PlantState:
    """The state at t = 0 (``v``: the validated values with the initial conditions)."""
    h = _harmonics(p) + 1
    x = np.array([v["initial_theta_rad"], v["initial_omega_rad_s"], 0.0, 0.0])
    stuck = 1.0 if p.T_brk > 0.0 and x[X.omega_rad_s] == 0.0 else 0.0
    return PlantState(
        x,
        np.zeros(2),
        np.array([0.0, p.V_bus, 0.0, 0.0]),
        np.zeros(2),
        np.zeros(2 * h + 20),
        np.array([0.0, 0.0, stuck]),
    )


@njit(cache=True)
def _torques(p, x, cs, ss):
    """(eta_q, eta_d, i_d, i_q, T_ext) at state ``x``: the torque functions of (1), the
    Park currents and the torque on the rotor before friction, T_e - T_cog - T_L [N m];
    ``cs``, ``ss`` get cos(j N_r theta), sin(j N_r theta)."""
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
    return eta_q, eta_d, i_d, i_q, torque - t_cog - p.mgl * math.sin(theta)


@njit(cache=True)
def friction(p, omega, t_ext, stuck):
    r"""The friction torque [N m] on the rotor, Coulomb and Stribeck, at speed ``omega``
    [rad/s] under the torque ``t_ext`` [N m] of everything else (viscous D omega apart).

    .. math::

        T_f = \mathrm{sign}(\omega) \left(T_C + T_S e^{-(\omega/\omega_S)^2}\right),
        \quad \omega \ne 0; \qquad
        T_f = \mathrm{clip}(T_{ext}, \pm (T_C + T_S)), \quad \omega = 0 \text{ or stuck}

    At rest (or ``stuck``, see :data:`AUX`) it balances ``t_ext`` up to the breakaway
    torque T_C + T_S, so that the rotor stays at rest below it (Karnopp's model): no
    sign that flips from step to step, no chattering.

    Examples
    --------
    >>> p, _ = plant_at_start({"coulomb_friction_Nm": 0.02, "stribeck_friction_Nm": 0.01})
    >>> friction(p, 0.0, 0.025, 0.0), friction(p, 0.0, 0.5, 1.0), friction(p, -1.0, 0.0, 0.0)
    (0.025, 0.03, -0.02)
    """
    if stuck != 0.0 or omega == 0.0:
        return max(-p.T_brk, min(p.T_brk, t_ext))
    return math.copysign(p.T_c + p.T_s * math.exp(-((omega / p.w_s) ** 2)), omega)


@njit(cache=True)
def derivative(p, x, u_a, u_b, cs, ss, out, r_ohm, stuck):
    r"""dx/dt of model (1) into ``out``, for phase voltages applied at the terminals.

    .. math::

        \dot\theta = \omega, \quad
        J \dot\omega = \eta_q i_q + \eta_d i_d - T_{cog} - m g l \sin\theta - T_f - D \omega,

        L_0 \dot i_a = u_a - R i_a - e_a, \quad L_0 \dot i_b = u_b - R i_b - e_b   \qquad (1)

    with (i_d, i_q) the Park transform of (i_a, i_b) at N_r theta, (e_a, e_b) the
    inverse Park transform of (omega eta_d, omega eta_q) and T_f the Coulomb and Stribeck
    friction (:func:`friction`, 0 when both are 0: model (1) as the paper writes it).

    Parameters
    ----------
    p : PlantParams
        The record.
    x : ndarray, shape (4,)
        The state, slots :data:`X`: theta [rad], omega [rad/s], i_a, i_b [A].
    u_a, u_b : float
        Phase voltages [V].
    cs, ss : ndarray, shape (n + 1,)
        Scratch for cos(j N_r theta), sin(j N_r theta), j = 0..n.
    out : ndarray, shape (4,)
        Out: dx/dt, slots :data:`X` ([rad/s], [rad/s^2], [A/s], [A/s]).
    r_ohm : float
        The phase resistance R at the winding's temperature [ohm].
    stuck : float
        1.0 while static friction holds the rotor (:data:`AUX`), else 0.0.

    Returns
    -------
    eta_q, eta_d : float
        The torque functions of (1) at theta [N m/A].

    Examples
    --------
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> dx, h = np.zeros(4), np.zeros(len(p.eta) + len(p.cog) + 5)
    >>> _ = derivative(p, s.x, 1.0, 0.0, h, h.copy(), dx, p.R, 0.0)
    >>> round(float(dx[X.i_a_A]) * p.L0, 12)  # at rest, no current: L0 di_a/dt = u_a
    1.0
    """
    omega, i_a, i_b = x[X.omega_rad_s], x[X.i_a_A], x[X.i_b_A]
    eta_q, eta_d = _mechanics(p, x, cs, ss, out, stuck)
    c1, s1 = cs[1], ss[1]
    e_a, e_b = inv_park(c1, s1, omega * eta_d, omega * eta_q)  # back-EMF
    inv_l = 1.0 / p.L0
    out[X.i_a_A] = (u_a - r_ohm * i_a - e_a) * inv_l  # (1)
    out[X.i_b_A] = (u_b - r_ohm * i_b - e_b) * inv_l
    return eta_q, eta_d


@njit(cache=True)
def _mechanics(p, x, cs, ss, out, stuck):
    """d theta/dt and d omega/dt of (1) into ``out``; (eta_q, eta_d) at theta."""
    omega = x[X.omega_rad_s]
    eta_q, eta_d, _, _, t_ext = _torques(p, x, cs, ss)
    t_f = friction(p, omega, t_ext, stuck) if p.T_brk != 0.0 else 0.0
    out[X.theta_rad] = omega
    out[X.omega_rad_s] = (t_ext - t_f - p.D * omega) / p.J  # (1)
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
    (:func:`current_fed`); their derivatives are 0 (RK4 then keeps them, and
    :func:`plant_advance` sets them again at the interval's end). Arguments as for
    :func:`derivative`, with the references i_d*, i_q* [A] in place of the voltages.

    Examples
    --------
    >>> p, s = plant_at_start({"electrical": "ideal_current"})  # at rest at theta = pi
    >>> dx, h = np.zeros(4), np.zeros(len(p.eta) + len(p.cog) + 5)
    >>> _ = derivative_current_fed(p, s.x, 0.0, 2.0, h, h.copy(), dx, 0.0)
    >>> bool(abs(s.x[X.i_b_A] - 2.0) < 1e-12), float(dx[X.i_a_A]), float(dx[X.i_b_A])
    (True, 0.0, 0.0)
    """
    current_fed(p, x, i_d_ref, i_q_ref)
    eta_q, eta_d = _mechanics(p, x, cs, ss, out, stuck)
    out[X.i_a_A] = 0.0
    out[X.i_b_A] = 0.0
    return eta_q, eta_d


@njit(cache=True)
def _slope(p, x, u_a, u_b, cs, ss, out, r_ohm, stuck):
    """dx/dt of the plant's model: (1) for voltages, or the current-fed one for references."""
    if p.ideal:
        derivative_current_fed(p, x, u_a, u_b, cs, ss, out, stuck)
    else:
        derivative(p, x, u_a, u_b, cs, ss, out, r_ohm, stuck)


@njit(cache=True)
def _scratch(p, work):
    """Harmonics (2 of n + 1), four RK4 slopes and a stage state from ``work``."""
    h = (len(work) - 20) // 2
    return (
        work[:h],
        work[h : 2 * h],
        work[2 * h : 2 * h + 4],
        work[2 * h + 4 : 2 * h + 8],
        work[2 * h + 8 : 2 * h + 12],
        work[2 * h + 12 : 2 * h + 16],
        work[2 * h + 16 : 2 * h + 20],
    )


@njit(cache=True)
def _rk4(p, x, aux, u_a, u_b, h, n, work):
    """``n`` classical RK4 steps of length ``h`` [s] of (1) at constant voltages (of the
    current-fed model at constant references (i_d*, i_q*) = (u_a, u_b)), in place.

    With static friction (T_C + T_S > 0) the rotor sticks after a step that ends within
    the stick band or crosses omega = 0 while the torque on it is below breakaway (omega
    is then set to 0), and breaks away after a step that ends above it (:data:`AUX`)."""
    cs, ss, k1, k2, k3, k4, xt = _scratch(p, work)
    r = p.R * (1.0 + p.alpha * aux[AUX.dT_K])  # R(T) = R0 (1 + alpha dT)
    for _ in range(n):
        stuck = aux[AUX.stuck]
        w0 = x[X.omega_rad_s]
        _slope(p, x, u_a, u_b, cs, ss, k1, r, stuck)
        for i in range(4):
            xt[i] = x[i] + 0.5 * h * k1[i]
        _slope(p, xt, u_a, u_b, cs, ss, k2, r, stuck)
        for i in range(4):
            xt[i] = x[i] + 0.5 * h * k2[i]
        _slope(p, xt, u_a, u_b, cs, ss, k3, r, stuck)
        for i in range(4):
            xt[i] = x[i] + h * k3[i]
        _slope(p, xt, u_a, u_b, cs, ss, k4, r, stuck)
        for i in range(4):
            x[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if p.ideal:  # the currents of the references at the step's end angle
            current_fed(p, x, u_a, u_b)
        if p.T_brk != 0.0:  # stick or slip (Karnopp)
            w1 = x[X.omega_rad_s]
            t_ext = _torques(p, x, cs, ss)[4]
            if abs(t_ext) > p.T_brk:
                aux[AUX.stuck] = 0.0
            elif stuck != 0.0 or w0 * w1 < 0.0 or abs(w1) < p.w_band:
                aux[AUX.stuck] = 1.0
                x[X.omega_rad_s] = 0.0


@njit(cache=True)
def plant_measure(p, s, noise_a, noise_b):
    r"""What the sensors read at t_k: the encoder angle and the two Hall currents.

    .. math::

        \theta_m = \lfloor \theta \, 4 \mathrm{ppr} / 2\pi \rfloor \, 2\pi / (4 \mathrm{ppr}),
        \qquad i_m = q_{ADC}(\mathrm{clip}(i + i_{offset} + n))

    Parameters
    ----------
    p : PlantParams
        The record.
    s : PlantState
        The state (not changed).
    noise_a, noise_b : float
        This sample's white noise of each Hall channel [A].

    Returns
    -------
    theta_meas : float
        Encoder angle [rad].
    i_a, i_b : float
        Measured phase currents [A].

    Examples
    --------
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> th, i_a, i_b = plant_measure(p, s, 0.0, 0.0)
    >>> abs(th - np.pi) < 2 * np.pi / 4000, i_a, i_b  # within one count of pi
    (True, 0.0, 0.0)
    """
    x = s.x
    theta = x[X.theta_rad]
    err = p.ecc * math.sin(theta + p.ecc_phase) if p.ecc != 0.0 else 0.0
    if len(p.line_err):  # the error of the line the disc is at
        err += p.line_err[int(math.floor(theta * p.lines_per_rad)) % len(p.line_err)]
    counts = math.floor((theta + err) * p.counts_per_rad + 1e-9)
    i_a = (1.0 + p.gain_a) * x[X.i_a_A] + p.offset_a
    i_b = (1.0 + p.gain_b) * x[X.i_b_A] + p.offset_b
    if p.drift_a != 0.0 or p.drift_b != 0.0:  # the sensors warming up
        drift = 1.0 - math.exp(-s.aux[AUX.t_s] / p.tau_drift)
        i_a, i_b = i_a + p.drift_a * drift, i_b + p.drift_b * drift
    i_a, i_b = i_a + noise_a, i_b + noise_b
    i_a = max(-p.sensor_range, min(p.sensor_range, i_a))
    i_b = max(-p.sensor_range, min(p.sensor_range, i_b))
    if p.adc_lsb != 0.0:
        i_a = np.rint(i_a / p.adc_lsb) * p.adc_lsb
        i_b = np.rint(i_b / p.adc_lsb) * p.adc_lsb
    return counts / p.counts_per_rad, i_a, i_b


@njit(cache=True)
def plant_true_state(p, s, out):
    r"""The true state at t_k into ``out``: the values of TRUE_STATE_LAYOUT, by their slots
    :data:`TS`; the voltages and the bus values are those of the last interval.

    .. math:: T_e = \eta_q(\theta) i_q + \eta_d(\theta) i_d \qquad (1)

    Parameters
    ----------
    p : PlantParams
        The record.
    s : PlantState
        The state (not changed).
    out : ndarray, shape (13,)
        Out: the true state.

    Examples
    --------
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> out = np.zeros(len(TS))
    >>> plant_true_state(p, s, out)
    >>> out[[TS.theta_rad, TS.torque_Nm, TS.bus_voltage_V]].tolist() == [np.pi, 0.0, 80.0]
    True
    """
    cs, ss, _, _, _, _, _ = _scratch(p, s.work)
    x = s.x
    theta, omega, i_a, i_b = x[X.theta_rad], x[X.omega_rad_s], x[X.i_a_A], x[X.i_b_A]
    eta_q, eta_d, i_d, i_q, _ = _torques(p, x, cs, ss)
    out[TS.theta_rad], out[TS.omega_rad_s], out[TS.i_a_A], out[TS.i_b_A] = theta, omega, i_a, i_b
    out[TS.i_d_A], out[TS.i_q_A] = i_d, i_q
    out[TS.u_a_V], out[TS.u_b_V] = s.u[0], s.u[1]
    out[TS.torque_Nm] = eta_q * i_q + eta_d * i_d  # (1)
    out[TS.bus_current_A], out[TS.bus_voltage_V] = s.bus[0], s.bus[1]
    out[TS.voltage_saturated], out[TS.supply_current_limited] = s.bus[2], s.bus[3]


@njit(cache=True)
def _switched_interval(p, s, d_a, d_b, v):
    """Unipolar centre-aligned PWM over one period: a symmetric triangular carrier
    compared with |d| gives +/-V over the centred fraction |d| of the period and 0
    outside; the comparison instants are exact and each constant-voltage segment
    is integrated with RK4 (sub-steps in proportion to its length)."""
    ts = p.ts
    edges = np.sort(
        np.array(
            [
                0.0,
                ts,
                (1 - abs(d_a)) * ts / 2,
                (1 + abs(d_a)) * ts / 2,
                (1 - abs(d_b)) * ts / 2,
                (1 + abs(d_b)) * ts / 2,
            ]
        )
    )
    for i in range(len(edges) - 1):
        t0, t1 = edges[i], edges[i + 1]
        if t1 - t0 <= 0.0:
            continue
        mid = 0.5 * (t0 + t1)
        u_a = math.copysign(v, d_a) if abs(mid - ts / 2) < abs(d_a) * ts / 2 else 0.0
        u_b = math.copysign(v, d_b) if abs(mid - ts / 2) < abs(d_b) * ts / 2 else 0.0
        n = max(1, math.ceil(p.substeps * (t1 - t0) / ts))
        _rk4(p, s.x, s.aux, u_a, u_b, (t1 - t0) / n, n, s.work)


@njit(cache=True)
def plant_advance(p, s, u_a, u_b, i_d_ref, i_q_ref):
    r"""Apply the commanded phase voltages over [t_k, t_k+1) and advance the state (a
    current-fed plant applies the current references instead: :func:`_current_fed_interval`).

    Two H-bridges on a current-limited bench supply: the command becomes the duty cycle
    d = u / V_bus clipped to [-1, 1]; when the supply current sum d_j i_j exceeds the
    limit, the supply leaves constant-voltage mode and the bus voltage is scaled by
    I_lim / i_bus for that sample. Regenerated current is absorbed by the supply's output
    RC filter. The state then follows (1) by RK4, over the averaged interval or over each
    constant-voltage segment of the switched PWM period.

    .. math:: u_j = \mathrm{clip}(u_j^* / V_{bus}, -1, 1) \, V_{bus}

    Parameters
    ----------
    p : PlantParams
        The record.
    s : PlantState
        The state, advanced in place to t_k+1.
    u_a, u_b : float
        Commanded phase voltages [V].
    i_d_ref, i_q_ref : float
        The position loop's current references [A], which the current loop was given
        (applied by a current-fed plant only).

    Examples
    --------
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> plant_advance(p, s, 100.0, 0.0, 0.0, 0.0)  # more than the 80 V bus gives
    >>> s.u.tolist(), float(s.bus[2])  # applied, saturated
    ([80.0, 0.0], 1.0)
    """
    if p.ideal:
        _current_fed_interval(p, s, i_d_ref, i_q_ref)
        return
    if p.delay != 0:  # the command of the previous sample
        u_a, u_b, s.pending[0], s.pending[1] = s.pending[0], s.pending[1], u_a, u_b
    i_a, i_b = s.x[X.i_a_A], s.x[X.i_b_A]
    v = p.V_bus
    if v <= 0.0:
        d_a, d_b, v, sat, lim = 0.0, 0.0, 0.0, True, False
    else:
        d_a, d_b = u_a / v, u_b / v
        sat = abs(d_a) > 1.0 or abs(d_b) > 1.0
        d_a, d_b = max(-1.0, min(1.0, d_a)), max(-1.0, min(1.0, d_b))
        i_bus = d_a * i_a + d_b * i_b
        lim = i_bus > p.I_supply
        if lim:
            v = v * p.I_supply / i_bus
    if p.dead != 0.0:  # dead-time: each leg's edges lose t_d against the current's sign
        d_a, d_b = _dead_time(p, d_a, i_a), _dead_time(p, d_b, i_b)
    s.u[0], s.u[1] = d_a * v, d_b * v
    s.bus[0], s.bus[1] = d_a * i_a + d_b * i_b, v
    s.bus[2] = 1.0 if sat else 0.0
    s.bus[3] = 1.0 if lim else 0.0
    if p.switched:
        _switched_interval(p, s, d_a, d_b, v)
    else:
        _rk4(p, s.x, s.aux, s.u[0], s.u[1], p.ts / p.substeps, p.substeps, s.work)
    _heat(p, s, i_a, i_b)


@njit(cache=True)
def _heat(p, s, i_a, i_b):
    """The winding's temperature and the time over the interval that started at the
    phase currents ``i_a``, ``i_b`` [A]."""
    r = p.R * (1.0 + p.alpha * s.aux[AUX.dT_K])
    p_cu = r * (i_a * i_a + i_b * i_b)  # copper loss over the interval [W]
    dT = s.aux[AUX.dT_K]
    s.aux[AUX.dT_K] = dT * p.th_decay + p.R_th * p_cu * (
        1.0 - p.th_decay
    )  # C_th dT' = P - dT/R_th
    s.aux[AUX.t_s] += p.ts


@njit(cache=True)
def _current_fed_interval(p, s, i_d_ref, i_q_ref):
    """The interval of a current-fed plant: the references (held back by the computation
    delay as a voltage command is) applied over it by RK4 of
    :func:`derivative_current_fed`; no voltage is applied and no bus current drawn."""
    if p.delay != 0:
        i_d_ref, i_q_ref, s.pending[0], s.pending[1] = s.pending[0], s.pending[1], i_d_ref, i_q_ref
    i_a, i_b = s.x[X.i_a_A], s.x[X.i_b_A]
    s.u[0], s.u[1] = 0.0, 0.0
    s.bus[0], s.bus[1], s.bus[2], s.bus[3] = 0.0, p.V_bus, 0.0, 0.0
    _rk4(p, s.x, s.aux, i_d_ref, i_q_ref, p.ts / p.substeps, p.substeps, s.work)
    _heat(p, s, i_a, i_b)


@njit(cache=True)
def _dead_time(p, d, i):
    r"""The duty cycle the bridge applies for the commanded ``d`` with dead-time, against
    the phase current ``i`` [A] at the start of the period.

    .. math:: d_{applied} = d + c \, rac{2 t_d}{T_s} \mathrm{sign}(i) -
              rac{2 t_d}{T_s} \mathrm{sign}(i), \qquad |d| < 1

    In a full bridge each of the two legs loses t_d at one of its two edges a period, on
    the side the current's freewheeling diode takes: the average error is
    -2 t_d / Ts V_bus sign(i) (:data:`PlantParams.dead`). A leg that does not switch
    (|d| = 1) has none. ``c`` = 1 with ``dead_time_compensation``: the drive adds the
    error back to the command, clipped to [-1, 1].
    """
    if abs(d) >= 1.0 or i == 0.0:
        return d
    e = math.copysign(p.dead, i)
    if p.dead_comp:
        d = max(-1.0, min(1.0, d + e))
    return max(-1.0, min(1.0, d - e))


FAULTS = ("", "non-finite state", "overcurrent", "overspeed")
"""The drive's faults by the code :func:`plant_fault` returns."""


@njit(cache=True)
def plant_fault(p, s):
    r"""The drive's protection: 0, or the index in :data:`FAULTS` of the fault of this state.

    .. math:: \max(|i_a|, |i_b|) > I_{trip} \;\text{or}\; |\omega| > \omega_{trip}
              \;\text{or a non-finite state} \Rightarrow \text{trip}

    Parameters
    ----------
    p : PlantParams
        The record.
    s : PlantState
        The state (not changed).

    Returns
    -------
    int
        0: no fault; 1: non-finite state; 2: overcurrent; 3: overspeed.

    Examples
    --------
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> plant_fault(p, s)
    0
    >>> s.x[X.i_b_A] = 20.0
    >>> FAULTS[plant_fault(p, s)]
    'overcurrent'
    """
    x = s.x
    for i in range(len(X)):
        if not math.isfinite(x[i]):
            return 1
    if max(abs(x[X.i_a_A]), abs(x[X.i_b_A])) > p.trip_current:
        return 2
    if abs(x[X.omega_rad_s]) > p.trip_speed:
        return 3
    return 0


@njit(cache=True)
def plant_sample(p, s, u_a, u_b, i_d_ref, i_q_ref, noise_a, noise_b, out):
    r"""One sample as the plant node runs it, in one call.

    :func:`plant_advance` over [t_k, t_k+1), :func:`plant_fault`, then at t_k+1
    :func:`plant_measure` and :func:`plant_true_state` into ``out``.

    .. math:: x(t_{k+1}) = \Phi_{T_s}(x(t_k), u_k), \qquad
              y_{k+1} = h(x(t_{k+1}), n_{k+1})

    with Phi the H-bridges and (1) over one sample, h the sensors.

    Parameters
    ----------
    p, s, u_a, u_b, i_d_ref, i_q_ref
        As for :func:`plant_advance`: the record, the state (advanced in place to
        t_k+1), the commanded phase voltages [V] and the current references [A].
    noise_a, noise_b : float
        The Hall channels' noise at t_k+1 [A].
    out : ndarray, shape (16,)
        Out: the values of :data:`SAMPLED` (left as it was on a fault).

    Returns
    -------
    int
        The fault code of :func:`plant_fault`.

    Examples
    --------
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> out = np.zeros(len(SAMPLED))
    >>> plant_sample(p, s, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, out), float(out[SAMPLED.true_u_a_V])
    (0, 1.0)
    """
    plant_advance(p, s, u_a, u_b, i_d_ref, i_q_ref)
    fault = plant_fault(p, s)
    if fault != 0:
        return fault
    th, i_a, i_b = plant_measure(p, s, noise_a, noise_b)
    out[SAMPLED.theta_rad], out[SAMPLED.i_a_A], out[SAMPLED.i_b_A] = th, i_a, i_b
    plant_true_state(p, s, out[len(SENSORS) :])
    return 0


def trip_of(p: PlantParams, s: PlantState, fault: int, step: int) -> PlantTrip:
    """The :class:`PlantTrip` of fault code ``fault`` found after ``step`` steps."""
    theta, omega, i_a, i_b = (float(v) for v in s.x)
    values = {"theta_rad": theta, "omega_rad_s": omega, "i_a_A": i_a, "i_b_A": i_b}
    if FAULTS[fault] == "overcurrent":
        values["trip_current_A"] = p.trip_current
    elif FAULTS[fault] == "overspeed":
        values["trip_speed_rad_s"] = p.trip_speed
    return PlantTrip(FAULTS[fault], step * p.ts, values)


class SensorNoise:
    """The Hall sensors' white noise [A], seeded: drawn in blocks of 4096 samples of (a, b).

    Parameters
    ----------
    std_A : float
        Standard deviation [A] (0: none).
    seed : int
        Seed of numpy's default generator.
    """

    BLOCK = 4096

    def __init__(self, std_A: float, seed: int):
        self.std = std_A
        self._rng = np.random.default_rng(seed)
        self._buf = np.empty((0, 2))
        self._pairs = None  # the rows of _buf as Python floats, for next()
        self._i = 0

    def _refill(self):
        self._buf = self._rng.standard_normal((self.BLOCK, 2)) * self.std
        self._pairs = None  # the rows as Python floats: made by next() only, which needs them
        self._i = 0

    def rows(self, n: int) -> np.ndarray:
        """The next ``n`` samples, rows (a, b)."""
        rows = np.zeros((n, 2))
        filled = 0
        while self.std != 0.0 and filled < n:
            if self._i >= len(self._buf):
                self._refill()
            m = min(n - filled, len(self._buf) - self._i)
            rows[filled : filled + m] = self._buf[self._i : self._i + m]
            self._i += m
            filled += m
        return rows

    def next(self) -> list[float]:
        """The next sample [a, b]."""
        if self.std == 0.0:
            return [0.0, 0.0]
        if self._i >= len(self._buf):
            self._refill()
        if self._pairs is None:
            self._pairs = self._buf.tolist()
        self._i += 1
        return self._pairs[self._i - 1]


class MotorPlant:
    """The plant with its state, for the node: measure at t_k, then step to t_k+1.

    A step that ends in a tripped state raises :class:`PlantTrip`, after
    which the drive stays off (voltages zero) and every step raises again.

    Parameters
    ----------
    values : dict
        Validated :data:`PLANT_PARAMS` values.
    ts : float
        Sample time [s].
    """

    def __init__(self, values: dict, ts: float = SAMPLE_TIME_S):
        self.p = plant_params(values, ts)
        self.s = plant_state(self.p, values)
        self.noise = SensorNoise(values["current_noise_std_A"], values["seed"])
        self.k = 0
        self.tripped: PlantTrip | None = None
        self._true = np.zeros(len(TS))
        self._measure = bind(plant_measure, self.p, self.s, 0.0, 0.0)
        self._true_state = bind(plant_true_state, self.p, self.s, self._true)
        self._advance = bind(plant_advance, self.p, self.s, 0.0, 0.0, 0.0, 0.0)
        self._fault = bind(plant_fault, self.p, self.s)
        self._sampled = np.zeros(len(SAMPLED))
        zeros = (0.0,) * 6  # the command, the references and the noise
        self._sample = bind(plant_sample, self.p, self.s, *zeros, self._sampled)

    def retune(self, values: dict):
        """The function that puts the plant of ``values`` (validated :data:`PLANT_PARAMS`
        values) in place of this one, its state kept: a change on a running plant."""
        p = plant_params(values, self.p.ts)
        return lambda: setattr(self, "p", p)

    def measure(self) -> tuple[float, float, float]:
        """(encoder angle [rad], i_a [A], i_b [A]) at t_k."""
        na, nb = self.noise.next()
        return self._measure(self.p, self.s, na, nb)

    def true_state(self) -> tuple:
        """Values of TRUE_STATE_LAYOUT at t_k."""
        self._true_state(self.p, self.s, self._true)
        return tuple(self._true.tolist())

    def step(self, u_a: float, u_b: float, i_d_ref: float = 0.0, i_q_ref: float = 0.0):
        """Apply the commanded phase voltages [V] over one sample and advance to t_k+1
        (a current-fed plant applies the current references [A] instead)."""
        if self.tripped is not None:
            raise self.tripped
        self._advance(self.p, self.s, u_a, u_b, i_d_ref, i_q_ref)
        self.k += 1
        fault = self._fault(self.p, self.s)
        if fault:
            self._trip(fault)

    def step_measured(
        self, u_a: float, u_b: float, i_d_ref: float = 0.0, i_q_ref: float = 0.0
    ) -> tuple:
        """:meth:`step`, then :meth:`measure` and :meth:`true_state` at t_k+1, in one
        compiled call: the values of :data:`SAMPLED`."""
        if self.tripped is not None:
            raise self.tripped
        na, nb = self.noise.next()
        fault = self._sample(self.p, self.s, u_a, u_b, i_d_ref, i_q_ref, na, nb, self._sampled)
        self.k += 1
        if fault:
            self._trip(fault)
        return tuple(self._sampled.tolist())

    def _trip(self, fault: int):
        self.tripped = trip_of(self.p, self.s, fault, self.k)
        self.s.u[:] = 0.0  # bridges off
        self.s.pending[:] = 0.0
        raise self.tripped

    @property
    def x(self) -> tuple[float, float, float, float]:
        """(theta [rad], omega [rad/s], i_a [A], i_b [A])."""
        return tuple(self.s.x.tolist())

    @x.setter
    def x(self, value):
        self.s.x[:] = value
