"""The plant: the full-order voltage-fed hybrid step motor with its drive, sensors and
load, one sample at a time.

The parts are modules of their own, each with its parameters beside its equations:

- :mod:`~stepper_sim.model.motor`: model (1), its torques, back-EMF, cogging and flux
  harmonics, and the current-fed model of refs. [10], [19];
- :mod:`~stepper_sim.model.mechanics`: the link load and friction;
- :mod:`~stepper_sim.model.thermal`: the winding's temperature, R(T);
- :mod:`~stepper_sim.model.drive`: the bus, the H-bridges, PWM, dead-time, protection;
- :mod:`~stepper_sim.model.sensors`: the encoder and Hall sensors, their errors, noise.

This module composes them. The block is a record (:class:`PlantParams`, built once by
:func:`plant_params` from the validated :data:`PLANT_PARAMS`), a state
(:class:`PlantState`) and compiled functions: :func:`plant_measure` (sensors at t_k),
:func:`plant_true_state`, :func:`plant_advance` (H-bridges, then RK4 of (1) over
[t_k, t_k+1)) and :func:`plant_fault` (the drive's protection); :func:`plant_sample`
calls the last two and the first two in turn, one sample in one call.
:class:`MotorPlant` holds them together for the node; the engine calls them inside its
loop. Every parameter has its unit and provenance in its part's specs and in
``config/motor.yaml``.
"""

from __future__ import annotations

import numpy as np

from stepper_control.jit import bind, njit
from stepper_interfaces.contract import SAMPLE_TIME_S, TRUE_STATE_LAYOUT, slots

from ..errors import PlantTrip
from .drive import DRIVE_PARAMS, FAULTS, bridges, delayed, drive_fields, plant_fault, trip_of
from .integration import INTEGRATION_PARAMS, rk4, scratch, switched_interval
from .mechanics import MECHANICS_PARAMS, G, load_inertia, mechanics_fields
from .motor import (
    MOTOR_PARAMS,
    derivative,
    derivative_current_fed,
    harmonics,
    motor_fields,
    torques,
)
from .records import AUX, PlantParams, PlantState, X
from .sensors import NOISE, SENSOR_PARAMS, SENSORS, SensorNoise, plant_measure, sensor_fields
from .thermal import THERMAL_PARAMS, heat, thermal_fields

__all__ = [
    "G",
    "PLANT_PARAMS",
    "PlantParams",
    "PlantState",
    "plant_params",
    "plant_state",
    "plant_at_start",
    "load_inertia",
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
    "X",
    "AUX",
]

TS = TRUE_STATE_LAYOUT.slot
SAMPLED = slots("Sampled", SENSORS._fields + tuple("true_" + f for f in TS._fields))
"""The row of :func:`plant_sample`: the :data:`SENSORS` values, then the true state (its
names prefixed ``true_``)."""

PLANT_PARAMS = (
    *MOTOR_PARAMS,
    *MECHANICS_PARAMS,
    *THERMAL_PARAMS,
    *DRIVE_PARAMS,
    *SENSOR_PARAMS,
    *INTEGRATION_PARAMS,
)
"""Every parameter of the plant node, by part, with unit and provenance."""


def plant_params(v: dict, ts: float = SAMPLE_TIME_S) -> PlantParams:
    """The record from validated :data:`PLANT_PARAMS` values ``v``: each part's fields."""
    return PlantParams(
        **motor_fields(v),
        **mechanics_fields(v),
        **thermal_fields(v, ts),
        **drive_fields(v, ts),
        **sensor_fields(v),
        substeps=v["substeps"],
        ts=ts,
    )


def plant_at_start(values: dict | None = None, ts: float = SAMPLE_TIME_S):
    """The record and the state at t = 0 of the plant of ``values`` (defaults for what it
    leaves out), validated as a parameter file is: ``(PlantParams, PlantState)``."""
    from stepper_interfaces.params import validate

    v = validate(PLANT_PARAMS, dict(values or {}), "motor_plant: ")
    p = plant_params(v, ts)
    return p, plant_state(p, v)


def plant_state(p: PlantParams, v: dict) -> PlantState:
    """The state at t = 0 (``v``: the validated values with the initial conditions)."""
    h = harmonics(p) + 1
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


@njit(cache=True, inline="always")  # on the step's path: no call
def plant_true_state(p, s, out):
    r"""The true state at t_k into ``out``: the values of TRUE_STATE_LAYOUT, by their slots
    ``TS``; the voltages and the bus values are those of the last interval.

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
    cs, ss, _, _, _, _, _ = scratch(p, s.work)
    x = s.x
    theta, omega, i_a, i_b = x[X.theta_rad], x[X.omega_rad_s], x[X.i_a_A], x[X.i_b_A]
    eta_q, eta_d, i_d, i_q, _ = torques(p, x, cs, ss)
    out[TS.theta_rad], out[TS.omega_rad_s], out[TS.i_a_A], out[TS.i_b_A] = theta, omega, i_a, i_b
    out[TS.i_d_A], out[TS.i_q_A] = i_d, i_q
    out[TS.u_a_V], out[TS.u_b_V] = s.u[0], s.u[1]
    out[TS.torque_Nm] = eta_q * i_q + eta_d * i_d  # (1)
    out[TS.bus_current_A], out[TS.bus_voltage_V] = s.bus[0], s.bus[1]
    out[TS.voltage_saturated], out[TS.supply_current_limited] = s.bus[2], s.bus[3]


@njit(cache=True)
def plant_advance(p, s, u_a, u_b, i_d_ref, i_q_ref):
    r"""Apply the commanded phase voltages [V] over [t_k, t_k+1) and advance the state in
    place: the H-bridges (:func:`~stepper_sim.model.drive.bridges`), then RK4 of (1) over
    the averaged interval or each constant-voltage segment of the switched PWM period,
    then the winding's temperature. A current-fed plant applies the position loop's
    current references ``i_d_ref``, ``i_q_ref`` [A] instead, which the current loop was
    given (held back by the computation delay as a voltage command is): no voltage is
    applied and no bus current drawn.

    .. math:: x(t_{k+1}) = \Phi_{T_s}(x(t_k), u_k)

    Parameters
    ----------
    p : PlantParams
        The record.
    s : PlantState
        The state, advanced in place to t_k+1.
    u_a, u_b : float
        Commanded phase voltages [V].
    i_d_ref, i_q_ref : float
        The position loop's current references [A] (applied by a current-fed plant only).

    Examples
    --------
    >>> p, s = plant_at_start()  # the default plant, at rest at theta = pi
    >>> plant_advance(p, s, 100.0, 0.0, 0.0, 0.0)  # more than the 80 V bus gives
    >>> s.u.tolist(), float(s.bus[2])  # applied, saturated
    ([80.0, 0.0], 1.0)
    """
    i_a, i_b = s.x[X.i_a_A], s.x[X.i_b_A]
    if p.ideal:
        i_d_ref, i_q_ref = delayed(p, s, i_d_ref, i_q_ref)
        s.u[0], s.u[1] = 0.0, 0.0
        s.bus[0], s.bus[1], s.bus[2], s.bus[3] = 0.0, p.V_bus, 0.0, 0.0
        rk4(p, s.x, s.aux, i_d_ref, i_q_ref, p.ts / p.substeps, p.substeps, s.work)
    else:
        d_a, d_b, v = bridges(p, s, u_a, u_b)
        if p.switched:
            switched_interval(p, s, d_a, d_b, v)
        else:
            rk4(p, s.x, s.aux, s.u[0], s.u[1], p.ts / p.substeps, p.substeps, s.work)
    heat(p, s.aux, i_a, i_b)
    s.aux[AUX.t_s] += p.ts


@njit(cache=True)
def plant_sample(p, s, u_a, u_b, i_d_ref, i_q_ref, noise_a, noise_b, out):
    r"""One sample as the plant node runs it, in one call: :func:`plant_advance` over
    [t_k, t_k+1), :func:`plant_fault`, then at t_k+1 :func:`plant_measure` and
    :func:`plant_true_state` into ``out`` (the values of :data:`SAMPLED`, left as they were
    on a fault); returns the fault code.

    .. math:: x(t_{k+1}) = \Phi_{T_s}(x(t_k), u_k), \qquad
              y_{k+1} = h(x(t_{k+1}), n_{k+1})

    with Phi the H-bridges and (1) over one sample, h the sensors.

    Parameters
    ----------
    p, s, u_a, u_b, i_d_ref, i_q_ref
        As for :func:`plant_advance`.
    noise_a, noise_b : float
        The Hall channels' noise at t_k+1 [A].
    out : ndarray, shape (16,)
        Out: the values of :data:`SAMPLED`.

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
