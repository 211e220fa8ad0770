"""``stepper plant check``: what a motor file's values imply, and what looks implausible.

The figures come from the plant's own record (:func:`~stepper_sim.model.plant.plant_params`:
the same J, m g l and K_m the model runs on) and, for a controller set, from its validated
parameters. Each warning is one line; none stops anything (a warning is a question to the
datasheet, not a refusal: the file has been validated as the nodes validate it).
"""

from __future__ import annotations

import math

from stepper_interfaces import contract as c

from ..model.mechanics import load_inertia
from ..model.plant import plant_params

__all__ = ["INERTIA_RATIO_MAX", "MOTOR_CONSTANTS", "given_values", "check_plant", "format_check"]

MOTOR_CONSTANTS = (
    "resistance_ohm",
    "inductance_H",
    "torque_constant_Nm_A",
    "rotor_inertia_kg_m2",
    "rotor_teeth",
)
"""The motor's own constants, from its datasheet: a motor file that lacks one is refused by
the check (the default plant's would be printed as if they were the file's)."""


def given_values(path) -> set:
    """The names of the plant's values a motor file gives itself (not the defaults)."""
    from pathlib import Path

    from .. import yamlfile

    doc = yamlfile.load(Path(path).read_text()) or {}
    section = (doc.get(c.PLANT) or {}).get("ros__parameters") or {}
    return set(section)


INERTIA_RATIO_MAX = 100.0
"""Load to rotor inertia ratio above which the check warns: stepper datasheets advise up to
about 10:1 for a geared or belt load; a direct-drive link of the paper's kind runs far above
it, and the position loop then rests on the speed filter and the gains alone."""

GRAVITY_SHARE_MAX = 0.5
"""Share of the holding torque that the load's gravity torque may take before a warning."""


def check_plant(plant: dict, rated_current_A: float, ctrl: dict | None = None):
    """``(rows, warnings)``: rows of ``(name, value, unit, how)`` derived from the validated
    plant values ``plant`` and the datasheet's rated phase current; with ``ctrl`` (the
    validated sections of a controller set), the speed loop and the reference's needs too."""
    p = plant_params(plant)
    km, r, l0 = plant["torque_constant_Nm_A"], plant["resistance_ohm"], plant["inductance_H"]
    j_rotor, j_load = plant["rotor_inertia_kg_m2"], load_inertia(plant)
    v_bus, n_r = plant["bus_voltage_V"], plant["rotor_teeth"]
    hold = math.sqrt(2.0) * km * rated_current_A  # both phases on at the rated current
    cog = max(abs(x) for x in plant["cogging_torques_Nm"]) if plant["cogging_torques_Nm"] else 0.0
    rows = [
        ("holding torque", hold, "N m", "sqrt(2) K_m I_rated, both phases on"),
        ("electrical time constant", l0 / r, "s", "L0 / R"),
        ("no-load speed at the bus", v_bus / km, "rad/s", "V_bus / K_m (back-EMF = bus)"),
        ("load inertia", j_load, "kg m^2", "m_bar l^2 / 3 + m_ball l_arm^2"),
        ("load / rotor inertia", j_load / j_rotor, "-", "J_load / J_rotor"),
        ("gravity torque, peak", p.mgl, "N m", "g (m_bar l / 2 + m_ball l_arm)"),
        ("gravity / holding torque", p.mgl / hold, "-", "m g l / T_hold"),
        ("cogging / holding torque", cog / hold, "-", "max |C_j| / T_hold"),
    ]
    warnings = []
    if j_load / j_rotor > INERTIA_RATIO_MAX:
        where = (
            "the speed loop's margins above are the set's"
            if ctrl is not None
            else "--config SET gives a set's margins on it"
        )
        warnings.append(
            f"load / rotor inertia {j_load / j_rotor:.0f}:1, above {INERTIA_RATIO_MAX:g}:1 (a "
            f"direct-drive load: the speed loop's crossover moves with the load; {where})"
        )
    if p.mgl > GRAVITY_SHARE_MAX * hold:
        warnings.append(
            f"the load's gravity torque {p.mgl:.3g} N m is {p.mgl / hold:.0%} of the holding "
            f"torque {hold:.3g} N m (above {GRAVITY_SHARE_MAX:.0%}): little is left to accelerate"
        )
    if plant["trip_current_A"] < rated_current_A:
        warnings.append(
            f"trip_current_A {plant['trip_current_A']:g} A is below the rated "
            f"{rated_current_A:g} A"
        )
    if ctrl is not None:
        rows_c, warn_c = _with_set(plant, p.J, km, r, l0, n_r, v_bus, rated_current_A, ctrl)
        rows += rows_c
        warnings += warn_c
    return rows, warnings


def _with_set(plant, j, km, r, l0, n_r, v_bus, rated, ctrl):
    """The rows and warnings that need a controller set: the speed loop against the filter,
    and the reference's peak speed and torque against the drive."""
    pos, filt = ctrl[c.POSITION_CONTROLLER], ctrl[c.SPEED_FILTER]
    w_c = pos["k_omega"] * km / j  # the speed loop's pole k_omega K_m / J
    w_ref = 2.0 * math.pi / pos["period_s"]
    speed = pos["reference_amplitude_rad"] * w_ref  # of A sin(2 pi t / T*)
    accel = pos["reference_amplitude_rad"] * w_ref**2
    torque = j * accel + plant["viscous_friction_Nm_s_rad"] * speed + plant_params(plant).mgl
    current = torque / km
    # the phase voltage at the peak speed and the rated current (i_d = 0, steady):
    # u_q = R i_q + K_m omega, u_d = -N_r omega L0 i_q
    u = math.hypot(r * rated + km * speed, n_r * speed * l0 * rated)
    rows = [
        ("speed-loop crossover", w_c / (2.0 * math.pi), "Hz", "k_omega K_m / J"),
        ("speed-filter cut-off", filt["bandwidth_hz"], "Hz", "bandwidth_hz of the set"),
        ("reference peak speed", speed, "rad/s", "A 2 pi / T*"),
        (
            "current for the reference, peak",
            current,
            "A",
            "(J A (2 pi / T*)^2 + D w + m g l) / K_m",
        ),
        ("voltage at peak speed, rated current", u, "V", "|(R I + K_m w, N_r w L0 I)|"),
    ]
    loops_rows, warnings = _margins(ctrl)
    rows += loops_rows
    if u > v_bus:
        warnings.append(
            f"the bus {v_bus:g} V is too low for the rated current at the reference's peak "
            f"speed ({u:.1f} V needed)"
        )
    if current > rated:
        warnings.append(
            f"the reference needs {current:.2f} A at its peak, above the rated {rated:g} A"
        )
    return rows, warnings


MIN_PHASE_MARGIN_DEG = 30.0
"""A loop's phase margin below which the check warns: the usual floor of a servo loop
(30 to 60 degrees); below it the closed loop rings, and a trip is near."""


def _margins(ctrl: dict):
    """Rows of each loop's crossover and margins, linearised at the reference's mean angle
    (:mod:`~stepper_sim.studies.loops`), and a warning for each phase margin below
    :data:`MIN_PHASE_MARGIN_DEG` (or none), one for an unstable linearised graph."""
    from .loops import LOOPS, loop_systems, margins, stability

    theta = ctrl[c.POSITION_CONTROLLER]["reference_offset_rad"]
    systems = loop_systems(ctrl, theta)
    rows, warnings = [], []
    for loop in LOOPS:
        m = margins(systems[loop])
        fc, pm, gm = m.get("crossover_hz"), m.get("phase_margin_deg"), m.get("gain_margin_db")
        how = "stepper loops, linearised"
        rows.append((f"{loop} loop: crossover", math.nan if fc is None else fc, "Hz", how))
        rows.append((f"{loop} loop: phase margin", math.nan if pm is None else pm, "deg", how))
        if gm is not None:
            rows.append((f"{loop} loop: gain margin", gm, "dB", how))
        if fc is None:
            warnings.append(f"the {loop} loop has no gain crossover: |L| stays below 1")
        elif pm < MIN_PHASE_MARGIN_DEG:
            warnings.append(
                f"the {loop} loop's phase margin is {pm:.1f} deg at its {fc:.1f} Hz crossover, "
                f"below {MIN_PHASE_MARGIN_DEG:g} deg: the set may trip on this motor (see "
                "stepper loops; stepper tune --min-phase-margin searches for gains that hold)"
            )
    if not stability(ctrl, theta)["stable"]:
        warnings.append("the linearised graph, every loop closed, is unstable (stepper loops)")
    return rows, warnings


def format_check(rows, warnings, motor, rated_note: str) -> str:
    """The report of :func:`check_plant`: a table, then one line per warning."""
    width = max(len(name) for name, *_ in rows)
    lines = [f"{motor}: valid ({rated_note})"]
    lines += [
        f"  {name:<{width}}  {value:10.4g} {unit:<7} {how}" for name, value, unit, how in rows
    ]
    lines += [f"warning: {w}" for w in warnings] or ["no warning"]
    return "\n".join(lines)
