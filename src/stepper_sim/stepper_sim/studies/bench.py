"""``stepper bench``: wall time and real-time factor of each mode, and each block's cost."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from stepper_control.controllers import CO, PO, CurrentController, PositionController
from stepper_control.kalman import SpeedFilter
from stepper_interfaces import contract as c

from ..config import load_run
from ..graph.engine import collect_steps
from ..graph.modes import execute
from ..model.plant import MotorPlant
from ..specs import RunSpec
from .floor import run_ring

__all__ = ["block_costs", "bench"]


def block_costs(config, motor, steps=4000) -> dict:
    """Mean wall time per step of each block as a node calls it [us].

    The inputs are those of an engine run of the same configuration (its rows),
    fed to each block one step at a time; the first 10 steps are not timed.
    """
    p = load_run(config, motor)
    M, P, C, _, _ = collect_steps(p, steps + 10)
    plant, filt = MotorPlant(p[c.PLANT]), SpeedFilter(p[c.SPEED_FILTER])
    pos, cur = (
        PositionController(p[c.POSITION_CONTROLLER]),
        CurrentController(p[c.CURRENT_CONTROLLER]),
    )
    clock = time.perf_counter
    ms = c.MEASUREMENTS
    sensed = M[:, [ms.theta_rad, ms.omega_hat_rad_s, ms.i_a_A, ms.i_b_A]]
    refs = P[:, [PO.i_d_ref_A, PO.i_q_ref_A, PO.dlearning_A_s]]
    calls = {  # the plant: measure + true state
        "plant": lambda k: plant.step_measured(
            C[k, CO.u_a_V], C[k, CO.u_b_V], C[k, CO.i_d_ref_A], C[k, CO.i_q_ref_A]
        ),
        "speed_filter": lambda k: filt.step(M[k, ms.theta_rad]),
        "position_controller": lambda k: pos.step(*sensed[k]),
        "current_controller": lambda k: cur.step(*sensed[k], *refs[k]),
    }
    cost = {}
    for name, call in calls.items():
        for k in range(10):
            call(k)
        t = clock()
        for k in range(10, steps + 10):
            call(k)
        cost[name] = (clock() - t) / steps * 1e6
    return cost


def _time_mode(spec: RunSpec, mode: str, folder: Path, i: int, floor: bool):
    """One run of ``spec`` in ``mode`` (``engine-no-bag`` too): its summary and, with
    ``floor`` in a graph mode, the ring run after it as a (graph, ring, graph to step 0,
    ring to step 0) pair [s]."""
    bag = None if mode == "engine-no-bag" else folder / f"{mode}-{i}"
    run_mode = "engine" if mode.startswith("engine") else mode
    summary, _ = execute(spec.but(mode=run_mode, bag=bag))
    if not (floor and mode in ("composed", "processes")):
        return summary, None
    r = run_ring(mode, spec.steps, cpu_placement=spec.cpu_placement)
    pair = (
        summary["to_last_step_s"] - summary["to_step0_s"],
        r["wall_s"] - r["startup_s"],
        summary["to_step0_s"],
        r["startup_s"],
    )
    return summary, pair


def _echo_pairs(echo, pairs: dict, repeat: int):
    echo(
        f"\n{'graph mode':12s} {'graph [s]':>10s} {'ring [s]':>9s} {'ratio':>6s}   "
        f"{'to step 0: graph [s]':>20s} {'ring [s]':>9s}"
    )
    for mode, runs in pairs.items():
        med = [statistics.median(x) for x in zip(*runs)]
        ratios = [g / r for g, r, _, _ in runs]
        spread = f"   ratio {min(ratios):.2f}-{max(ratios):.2f} over {len(runs)} pairs"
        echo(
            f"{mode:12s} {med[0]:10.2f} {med[1]:9.2f} {statistics.median(ratios):6.2f}   "
            f"{med[2]:20.2f} {med[3]:9.2f}" + (spread if len(runs) > 1 else "")
        )
    echo(
        "(steps from step 0 to the last message recorded; start-up from the start of "
        "the node processes, or of the nodes in this process, to step 0"
        + ("; medians, and the median of the ratios pair by pair)" if repeat > 1 else ")")
    )


def bench(spec: RunSpec, modes, floor=False, repeat=1, echo=print):
    """Time one run of ``spec`` in each of ``modes`` (``engine-no-bag``, ``engine``,
    ``processes``, ``composed``; composed last) and print the table and each block's cost;
    with ``floor`` also the bare ring of the same topology (:mod:`.floor`) in each graph
    mode, and the ratios of the graph to it. ``repeat``: runs of each mode (each graph run
    followed by a ring run, pair by pair), reported by their median and range."""
    rows = []
    pairs = {}  # graph mode -> [(graph s, ring s, graph to step 0, ring to step 0)]
    # processes mode forks its nodes from this process only while DDS has never run in it
    # (graph/forked.py): before composed mode and the composed ring
    modes = sorted(modes, key=lambda m: m == "composed")
    duration = spec.duration_s
    with tempfile.TemporaryDirectory() as d:
        for mode in modes:
            walls = []
            for i in range(repeat):
                summary, pair = _time_mode(spec, mode, Path(d), i, floor)
                walls.append(summary["wall_s"])
                if pair is not None:
                    pairs.setdefault(mode, []).append(pair)
                if echo:
                    echo(
                        f"{mode:14s} {spec.name:28s} {duration:8g} s "
                        f"{summary['wall_s']:8.2f} s wall RTF {duration / summary['wall_s']:8.2f}"
                    )
            wall = statistics.median(walls)
            rows.append((mode, spec.name, duration, wall, duration / wall))
    if echo:
        echo(f"\n{'mode':14s} {'controller set':28s} {'sim [s]':>8s} {'wall [s]':>9s} {'RTF':>8s}")
        for r in rows:
            echo(f"{r[0]:14s} {r[1]:28s} {r[2]:8g} {r[3]:9.2f} {r[4]:8.2f}")
        if pairs:
            _echo_pairs(echo, pairs, repeat)
        echo("\nper-step cost of each block as a node calls it [us]:")
        for k, v in block_costs(spec.config, spec.motor).items():
            echo(f"  {k:22s} {v:9.1f}")
    return rows
