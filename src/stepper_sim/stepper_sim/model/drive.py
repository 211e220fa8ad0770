r"""The drive: the bench supply, two H-bridges, their PWM and dead-time, and the
protection that trips them.

The commanded phase voltage becomes a duty cycle d = u / V_bus clipped to [-1, 1]; when
the supply current sum d_j i_j exceeds its limit, the supply leaves constant-voltage
mode and the bus voltage is scaled by I_lim / i_bus for that sample (the paper's bench:
a GEN-300-11 at 80 V, limited to 10 A). Regenerated current is absorbed by the supply's
output RC filter. The bridge applies the duty cycle either averaged over the sample or
as unipolar centre-aligned 4 kHz PWM; dead-time takes 2 t_d / Ts of it against the
current's sign, and the drive may add it back. The protection trips on overcurrent,
overspeed or a non-finite state, as a real drive does.
"""

from __future__ import annotations

import math

from stepper_control.jit import njit
from stepper_interfaces.params import ParamSpec

from ..errors import PlantTrip
from .records import X

__all__ = [
    "DRIVE_PARAMS",
    "drive_fields",
    "bridges",
    "dead_time",
    "FAULTS",
    "plant_fault",
    "trip_of",
]

DRIVE_PARAMS = (
    # two H-bridges on the bench supply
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
)
"""The drive's parameters, with unit and provenance."""


def drive_fields(v: dict, ts: float) -> dict:
    """The fields of :class:`~stepper_sim.model.records.PlantParams` of the drive, from
    validated values ``v`` and the sample time ``ts`` [s]."""
    return dict(
        V_bus=v["bus_voltage_V"],
        I_supply=v["supply_current_limit_A"],
        switched=v["pwm_mode"] == "switched",
        delay=v["computation_delay_samples"],
        trip_current=v["trip_current_A"],
        trip_speed=v["trip_speed_rad_s"],
        dead=2.0 * v["dead_time_s"] / ts,
        dead_comp=bool(v["dead_time_compensation"]),
    )


@njit(cache=True, inline="always")  # on the step's path: no call
def delayed(p, s, a, b):
    """The command applied over this sample: ``(a, b)`` itself, or with the computation
    delay the one held back from the previous sample (``(a, b)`` is held in its place):
    voltages [V], or the current references [A] of a current-fed plant."""
    if p.delay != 0:
        a, b, s.pending[0], s.pending[1] = s.pending[0], s.pending[1], a, b
    return a, b


@njit(cache=True, inline="always")  # on the step's path: no call
def bridges(p, s, u_a, u_b):
    r"""The H-bridges' duty cycles and bus voltage for the commanded phase voltages
    ``u_a``, ``u_b`` [V] (those of the previous sample with the computation delay):
    ``(d_a, d_b, V)``; the applied voltages and the bus values go to ``s.u`` and ``s.bus``.

    .. math:: u_j = \mathrm{clip}(u_j^* / V_{bus}, -1, 1) \, V_{bus}

    Parameters
    ----------
    p : PlantParams
        The record.
    s : PlantState
        The state: its phase currents are read, its applied voltages and bus values set.
    u_a, u_b : float
        Commanded phase voltages [V].

    Examples
    --------
    >>> from stepper_sim.model.plant import plant_at_start
    >>> p, s = plant_at_start()  # the default plant: an 80 V bus
    >>> bridges(p, s, 40.0, -100.0), s.u.tolist(), float(s.bus[2])  # b saturated
    ((0.5, -1.0, 80.0), [40.0, -80.0], 1.0)
    """
    u_a, u_b = delayed(p, s, u_a, u_b)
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
        d_a, d_b = dead_time(p, d_a, i_a), dead_time(p, d_b, i_b)
    s.u[0], s.u[1] = d_a * v, d_b * v
    s.bus[0], s.bus[1] = d_a * i_a + d_b * i_b, v
    s.bus[2] = 1.0 if sat else 0.0
    s.bus[3] = 1.0 if lim else 0.0
    return d_a, d_b, v


@njit(cache=True)
def pwm_edges(p, d_a, d_b):
    """The switching instants of one period of unipolar centre-aligned PWM [s], sorted,
    with 0 and Ts: a symmetric triangular carrier compared with |d| gives +/-V over the
    centred fraction |d| of the period and 0 outside. Each leg's pair lies either side of
    Ts / 2, so that the six are sorted by two comparisons (a tuple: nothing allocated)."""
    ts = p.ts
    lo_a, lo_b = (1 - abs(d_a)) * ts / 2, (1 - abs(d_b)) * ts / 2
    hi_a, hi_b = (1 + abs(d_a)) * ts / 2, (1 + abs(d_b)) * ts / 2
    return (0.0, min(lo_a, lo_b), max(lo_a, lo_b), min(hi_a, hi_b), max(hi_a, hi_b), ts)


@njit(cache=True)
def pwm_voltage(p, d, v, t):
    """The voltage [V] the switched bridge of duty cycle ``d`` applies at the instant ``t``
    [s] of the period, on the bus voltage ``v`` [V]."""
    return math.copysign(v, d) if abs(t - p.ts / 2) < abs(d) * p.ts / 2 else 0.0


@njit(cache=True)
def dead_time(p, d, i):
    r"""The duty cycle the bridge applies for the commanded ``d`` with dead-time, against
    the phase current ``i`` [A] at the start of the period.

    .. math:: d_{applied} = d + c \, \frac{2 t_d}{T_s} \mathrm{sign}(i) -
              \frac{2 t_d}{T_s} \mathrm{sign}(i), \qquad |d| < 1

    In a full bridge each of the two legs loses t_d at one of its two edges a period, on
    the side the current's freewheeling diode takes: the average error is
    -2 t_d / Ts V_bus sign(i) (``PlantParams.dead``). A leg that does not switch
    (``|d| = 1``) has none. ``c`` = 1 with ``dead_time_compensation``: the drive adds the
    error back to the command, clipped to [-1, 1].

    Parameters
    ----------
    p : PlantParams
        The record.
    d : float
        The commanded duty cycle [-].
    i : float
        The phase current [A].

    Examples
    --------
    >>> from stepper_sim.model.plant import plant_at_start
    >>> p, _ = plant_at_start({"dead_time_s": 1e-6})  # 2 t_d / Ts = 0.008 at 4 kHz
    >>> round(dead_time(p, 0.5, 1.0), 6), round(dead_time(p, 0.5, -1.0), 6)
    (0.492, 0.508)
    """
    if abs(d) >= 1.0 or i == 0.0:
        return d
    e = math.copysign(p.dead, i)
    if p.dead_comp:
        d = max(-1.0, min(1.0, d + e))
    return max(-1.0, min(1.0, d - e))


FAULTS = ("", "non-finite state", "overcurrent", "overspeed")
"""The drive's faults by the code :func:`plant_fault` returns."""


@njit(cache=True, inline="always")  # on the step's path: no call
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
    >>> from stepper_sim.model.plant import plant_at_start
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


def trip_of(p, s, fault: int, step: int) -> PlantTrip:
    """The :class:`PlantTrip` of fault code ``fault`` found after ``step`` steps."""
    theta, omega, i_a, i_b = (float(v) for v in s.x)
    values = {"theta_rad": theta, "omega_rad_s": omega, "i_a_A": i_a, "i_b_A": i_b}
    if FAULTS[fault] == "overcurrent":
        values["trip_current_A"] = p.trip_current
    elif FAULTS[fault] == "overspeed":
        values["trip_speed_rad_s"] = p.trip_speed
    return PlantTrip(FAULTS[fault], step * p.ts, values)
