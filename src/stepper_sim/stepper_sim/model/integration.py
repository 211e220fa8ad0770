"""The integration of the plant over one sample: classical RK4 of (1) (or of the
current-fed model) at constant inputs, over the averaged interval or each
constant-voltage segment of a switched PWM period, with the rotor's stick and slip
after each step; and the parameters of the integration and of the initial state.
"""

from __future__ import annotations

import math

from stepper_control.jit import njit
from stepper_interfaces.params import ParamSpec

from .drive import pwm_edges, pwm_voltage
from .mechanics import stick_or_slip
from .motor import current_fed, derivative, derivative_current_fed, torques
from .records import AUX, X
from .thermal import resistance

__all__ = ["INTEGRATION_PARAMS", "rk4", "switched_interval"]

INTEGRATION_PARAMS = (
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
"""The integration's and the initial state's parameters."""


@njit(cache=True, inline="always")  # on the step's path: no call
def slope(p, x, u_a, u_b, cs, ss, out, r_ohm, stuck):
    """dx/dt of the plant's model: (1) for voltages, or the current-fed one for references."""
    if p.ideal:
        derivative_current_fed(p, x, u_a, u_b, cs, ss, out, stuck)
    else:
        derivative(p, x, u_a, u_b, cs, ss, out, r_ohm, stuck)


@njit(cache=True, inline="always")  # on the step's path: no call
def scratch(p, work):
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
def rk4(p, x, aux, u_a, u_b, h, n, work):
    """``n`` classical RK4 steps of length ``h`` [s] of (1) at constant voltages (of the
    current-fed model at constant references (i_d*, i_q*) = (u_a, u_b)), in place; with
    static friction (T_C + T_S > 0) the rotor sticks or slips after each step
    (:func:`~stepper_sim.model.mechanics.stick_or_slip`)."""
    cs, ss, k1, k2, k3, k4, xt = scratch(p, work)
    r = resistance(p, aux)
    for _ in range(n):
        stuck = aux[AUX.stuck]
        w0 = x[X.omega_rad_s]
        slope(p, x, u_a, u_b, cs, ss, k1, r, stuck)
        for i in range(4):
            xt[i] = x[i] + 0.5 * h * k1[i]
        slope(p, xt, u_a, u_b, cs, ss, k2, r, stuck)
        for i in range(4):
            xt[i] = x[i] + 0.5 * h * k2[i]
        slope(p, xt, u_a, u_b, cs, ss, k3, r, stuck)
        for i in range(4):
            xt[i] = x[i] + h * k3[i]
        slope(p, xt, u_a, u_b, cs, ss, k4, r, stuck)
        for i in range(4):
            x[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if p.ideal:  # the currents of the references at the step's end angle
            current_fed(p, x, u_a, u_b)
        if p.T_brk != 0.0:  # stick or slip (Karnopp)
            stick_or_slip(p, x, aux, w0, stuck, torques(p, x, cs, ss)[4])


@njit(cache=True)
def switched_interval(p, s, d_a, d_b, v):
    """Switched PWM over one period: each constant-voltage segment between the exact
    switching instants (:func:`~stepper_sim.model.drive.pwm_edges`) integrated with RK4,
    sub-steps in proportion to its length."""
    edges = pwm_edges(p, d_a, d_b)
    for i in range(len(edges) - 1):
        t0, t1 = edges[i], edges[i + 1]
        if t1 - t0 <= 0.0:
            continue
        mid = 0.5 * (t0 + t1)
        u_a, u_b = pwm_voltage(p, d_a, v, mid), pwm_voltage(p, d_b, v, mid)
        n = max(1, math.ceil(p.substeps * (t1 - t0) / p.ts))
        rk4(p, s.x, s.aux, u_a, u_b, (t1 - t0) / n, n, s.work)
