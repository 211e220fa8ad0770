"""``stepper bench --blocks``: each block's cost a step inside the compiled loop.

The engine's loop (:func:`~stepper_sim.graph.engine.loop`) steps the plant, the speed
filter and the two controllers, and writes their rows, in one compiled call a chunk: a
profiler sees none of it. Here each block runs in a compiled loop of its own over the
inputs an engine run of the same set recorded (the rows of
:func:`~stepper_sim.graph.engine.collect_steps`), from the state the run started from, so
that it steps through the same states as in the run; the time of ``n`` steps divided by
``n`` is its cost a step. The plant is given by its parts: its interval (the H-bridges,
RK4 and the winding's heat), RK4's four slopes of (1) and, in them, the rotor's torque
functions, the sensors, the protection and the true-state row. The whole loop is timed
the same way, and what it costs beyond its blocks is the loop's own (its rows and calls).
Each figure is the fastest of ``repeat`` timings (the machine's noise only adds).
"""

from __future__ import annotations

import time

import numpy as np

from stepper_control.controllers import CO, PO, position_step
from stepper_control.controllers import current_step as current_controller_step
from stepper_control.jit import njit
from stepper_control.kalman import speed_filter_step
from stepper_control.laws import current_law_step, position_law_step
from stepper_interfaces import contract as c

from ..config import load_run
from ..graph.engine import Rows, build_blocks, collect_steps, loop_args, loop_for
from ..model.integration import scratch, slope
from ..model.motor import torques
from ..model.plant import TS as TSL
from ..model.plant import plant_advance, plant_fault, plant_measure, plant_true_state
from ..model.records import X
from .harmonics import SETS as HARMONIC_SETS

__all__ = ["block_costs_in_loop", "loop_cost", "format_costs", "print_blocks", "SETS"]

MS = c.MEASUREMENTS


@njit(cache=True)
def _t_advance(p, s, C, n):
    for k in range(n):
        plant_advance(p, s, C[k, CO.u_a_V], C[k, CO.u_b_V], C[k, CO.i_d_ref_A], C[k, CO.i_q_ref_A])


@njit(cache=True)
def _t_slopes(p, s, T, n):
    """RK4's four slopes of (1) at each recorded state and the voltages applied after it."""
    cs, ss, k1, _, _, _, xt = scratch(p, s.work)
    acc = 0.0
    for k in range(n - 1):
        row, nxt = T[k], T[k + 1]
        xt[X.theta_rad], xt[X.omega_rad_s] = row[TSL.theta_rad], row[TSL.omega_rad_s]
        xt[X.i_a_A], xt[X.i_b_A] = row[TSL.i_a_A], row[TSL.i_b_A]
        for _ in range(4):
            slope(p, xt, nxt[TSL.u_a_V], nxt[TSL.u_b_V], cs, ss, k1, p.R, 0.0)
            acc += k1[1]
    return acc


@njit(cache=True)
def _t_torques(p, s, T, n):
    cs, ss, _, _, _, _, xt = scratch(p, s.work)
    acc = 0.0
    for k in range(n):
        row = T[k]
        xt[X.theta_rad], xt[X.omega_rad_s] = row[TSL.theta_rad], row[TSL.omega_rad_s]
        xt[X.i_a_A], xt[X.i_b_A] = row[TSL.i_a_A], row[TSL.i_b_A]
        for _ in range(4):
            acc += torques(p, xt, cs, ss)[4]
    return acc


@njit(cache=True)
def _t_measure(p, s, n):
    acc = 0.0
    for k in range(n):
        th, ia, ib = plant_measure(p, s, 0.001 * (k % 7), -0.001 * (k % 5))
        acc += th + ia + ib
    return acc


@njit(cache=True)
def _t_fault(p, s, n):
    acc = 0
    for _ in range(n):
        acc += plant_fault(p, s)
    return acc


@njit(cache=True)
def _t_true_row(p, s, T, n):
    for k in range(n):
        plant_true_state(p, s, T[k])


@njit(cache=True)
def _t_filter(f, fs, M, n):
    acc = 0.0
    for k in range(n):
        th, w = speed_filter_step(f, fs, M[k, MS.theta_rad])
        acc += th + w
    return acc


@njit(cache=True)
def _t_position(pos, pos_s, M, out, n):
    for k in range(n):
        m = M[k]
        position_step(
            pos, pos_s, m[MS.theta_rad], m[MS.omega_hat_rad_s], m[MS.i_a_A], m[MS.i_b_A], out
        )


@njit(cache=True)
def _t_position_law(law, law_s, P, C, ts, n):
    acc = 0.0
    for k in range(n):
        po = P[k]
        base = po[PO.i_q_ref_A] - po[PO.learning_A]
        q, dq = position_law_step(
            law, law_s, k, k * ts, po[PO.e_theta_rad], po[PO.e_omega_rad_s], C[k, CO.i_q_A], base
        )
        acc += q + dq
    return acc


@njit(cache=True)
def _t_current(cur, cur_s, M, P, out, n):
    for k in range(n):
        m, po = M[k], P[k]
        current_controller_step(
            cur,
            cur_s,
            m[MS.theta_rad],
            m[MS.omega_hat_rad_s],
            m[MS.i_a_A],
            m[MS.i_b_A],
            po[PO.i_d_ref_A],
            po[PO.i_q_ref_A],
            po[PO.dlearning_A_s],
            out,
        )


@njit(cache=True)
def _t_current_law(law, law_s, M, C, ts, n):
    acc = 0.0
    for k in range(n):
        co = C[k]
        v_d, v_q = co[CO.u_d_V] - co[CO.q_d_hat_V], co[CO.u_q_V] - co[CO.q_q_hat_V]
        qd, qq = current_law_step(
            law,
            law_s,
            k,
            k * ts,
            co[CO.e_id_A],
            co[CO.e_iq_A],
            M[k, MS.omega_hat_rad_s],
            co[CO.i_d_A],
            co[CO.i_q_A],
            v_d,
            v_q,
        )
        acc += qd + qq
    return acc


def _best(run, fresh, n: int, repeat: int) -> float:
    """The fastest of ``repeat`` timings of ``run(*fresh(), n)`` [us a step]; compiled on a
    first short call."""
    run(*fresh(), 10)
    best = float("inf")
    for _ in range(repeat):
        args = fresh()
        t0 = time.perf_counter()
        run(*args, n)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def loop_cost(params: dict, steps: int = 40000, repeat: int = 3) -> float:
    """The whole compiled loop's cost a step [us]: the engine's own compiled loop
    (:func:`~stepper_sim.graph.engine.loop_for`: ahead of time where it is built), over
    ``steps`` steps in one call, its noise drawn before, a fresh graph each timing."""
    rows = Rows(*(np.zeros((steps, w)) for w in _widths()))

    def fresh():
        b = build_blocks(params)
        return (b,)

    def run(b, k):
        r = Rows(rows.M[:k], rows.P[:k], rows.C[:k], rows.T[:k])
        args = loop_args(b, b.noise.rows(k), *r, False)
        fn = loop_for(b, args)
        if k == steps:  # the timed call: the noise and the look-up before it are not the loop's
            t0 = time.perf_counter()
            fn(*args)
            run.spent = time.perf_counter() - t0
        else:
            fn(*args)

    run(*fresh(), 10)
    best = float("inf")
    for _ in range(repeat):
        run(*fresh(), steps)
        best = min(best, run.spent)
    return best / steps * 1e6


def _widths():
    return len(MS), len(PO), len(CO), len(TSL)


def block_costs_in_loop(config, motor, steps: int = 40000, repeat: int = 3) -> dict:
    """{block: cost a step [us]} of a set, each block in a compiled loop of its own over
    an engine run's recorded inputs (the module docstring); ``whole loop``: the whole loop,
    ``loop's own``: what it costs beyond the blocks."""
    params = load_run(config, motor)
    M, P, C, T, _ = collect_steps(params, steps + 1)
    ts = c.SAMPLE_TIME_S
    out = np.zeros(max(len(PO), len(CO)))
    timed = (  # each block: its label, its compiled loop, that loop's arguments of fresh blocks
        (
            "plant: interval (bridges, RK4, heat)",
            _t_advance,
            lambda b: (b.plant, b.plant_state, C),
        ),
        ("plant:   RK4's 4 slopes of (1)", _t_slopes, lambda b: (b.plant, b.plant_state, T)),
        ("plant:     their 4 torque functions", _t_torques, lambda b: (b.plant, b.plant_state, T)),
        ("plant: sensors", _t_measure, lambda b: (b.plant, b.plant_state)),
        ("plant: protection", _t_fault, lambda b: (b.plant, b.plant_state)),
        (
            "plant: true-state row",
            _t_true_row,
            lambda b: (b.plant, b.plant_state, np.zeros_like(T)),
        ),
        ("speed filter", _t_filter, lambda b: (b.speed_filter, b.speed_filter_state, M)),
        (
            "position controller",
            _t_position,
            lambda b: (b.position, b.position_state, M, out[: len(PO)]),
        ),
        (
            "position controller:   its law",
            _t_position_law,
            lambda b: (b.position.law, b.position_state.law, P, C, ts),
        ),
        (
            "current controller",
            _t_current,
            lambda b: (b.current, b.current_state, M, P, out[: len(CO)]),
        ),
        (
            "current controller:   its law",
            _t_current_law,
            lambda b: (b.current.law, b.current_state.law, M, C, ts),
        ),
    )
    costs = {
        label: _best(run, lambda of=of: of(build_blocks(params)), steps, repeat)
        for label, run, of in timed
    }
    whole = loop_cost(params, steps, repeat)
    parts = (
        "plant: interval (bridges, RK4, heat)",
        "plant: sensors",
        "plant: protection",
        "plant: true-state row",
        "speed filter",
        "position controller",
        "current controller",
    )
    costs["loop's own (rows, calls)"] = whole - sum(costs[k] for k in parts)
    costs["whole loop"] = whole
    return costs


def format_costs(name: str, costs: dict) -> list[str]:
    """The lines of one set's table."""
    lines = [f"per-step cost inside the compiled loop, {name} [us]:"]
    lines += [f"  {k:40s} {v:8.3f}" for k, v in costs.items()]
    return lines


SETS = HARMONIC_SETS
"""The sets whose whole loop ``stepper bench --blocks`` times: the paper's, the delay line
and the PI baseline, each with its own current law."""


def print_blocks(config, motor, echo=print) -> dict:
    """``stepper bench --blocks``: the blocks of ``config``, then the whole loop of each of
    :data:`SETS`; returns ``{"blocks": {...}, "loops": {set: us}}``."""
    from pathlib import Path

    costs = block_costs_in_loop(config, motor)
    for line in format_costs(Path(config).stem, costs):
        echo(line)
    loops = {}
    echo("whole loop a step, each set [us]:")
    for name in SETS:
        loops[name] = loop_cost(load_run(Path(config).parent / f"{name}.yaml", motor))
        echo(f"  {name:40s} {loops[name]:8.3f}")
    return {"blocks": costs, "loops": loops}
