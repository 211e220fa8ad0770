"""The plant's record and state, which every part of the plant reads.

:class:`PlantParams` holds every constant the equations read, by name, in SI units; each
part builds its own fields from its validated parameters (``motor.motor_fields``,
``drive.drive_fields``, ...) and :func:`stepper_sim.model.plant.plant_params` joins them.
:class:`PlantState` is updated in place by the compiled step; :data:`X` and :data:`AUX`
name the slots of its vectors.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stepper_interfaces.contract import slots

__all__ = ["X", "AUX", "PlantParams", "PlantState"]

X = slots("PlantStateVector", ["theta_rad", "omega_rad_s", "i_a_A", "i_b_A"])
"""The slots of the state vector x of (1) and of its derivative."""

AUX = slots("PlantAux", ["t_s", "dT_K", "stuck"])
"""The slow states of :attr:`PlantState.aux`: time since the start [s], winding temperature
rise [K], and 1.0 while the rotor sticks (static friction holds it), else 0.0."""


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
