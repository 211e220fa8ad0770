"""The plant linearised at an operating point: the model the loop analysis reads.

Model (1) in the rotor's d-q frame with i_d = 0 (the current loop holds it there) and
its cross-coupling N_r omega L0 i_d cancelled by the decoupling of (11), the flux and
cogging harmonics and the friction's nonlinear part left out, and the load torque
T_L = m g l sin(theta) linearised about theta_0:

.. math::

    L_0 \\dot i_q = u_q - R i_q - K_m \\omega, \\qquad
    J \\dot\\omega = K_m i_q - D \\omega - m g l \\cos(\\theta_0)\\, \\theta, \\qquad
    \\dot\\theta = \\omega

State (i_q [A], omega [rad/s], theta [rad]), input u_q [V], outputs (i_q, theta): what
the Hall sensors and the encoder measure. The same values as the plant's record
(:func:`~stepper_sim.model.plant.plant_params`: J, m g l, R, L0), so that the linear and
the nonlinear model describe one motor.
"""

from __future__ import annotations

import math

import numpy as np

from .plant import plant_params

__all__ = ["plant_linear", "gravity_stiffness"]


def gravity_stiffness(values: dict, theta_rad: float) -> float:
    """d T_L / d theta = m g l cos(theta) at ``theta_rad`` [N m/rad] (negative: the load
    pushes away, past the horizontal)."""
    return plant_params(values).mgl * math.cos(theta_rad)


def plant_linear(values: dict, theta_rad: float) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of the continuous linear model above at ``theta_rad``, from validated
    plant values ``values`` [SI units]."""
    p = plant_params(values)
    km = values["torque_constant_Nm_A"]
    kg = gravity_stiffness(values, theta_rad)
    A = np.array(
        [[-p.R / p.L0, -km / p.L0, 0.0], [km / p.J, -p.D / p.J, -kg / p.J], [0.0, 1.0, 0.0]]
    )
    B = np.array([[1.0 / p.L0], [0.0], [0.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return A, B, C, np.zeros((2, 1))
