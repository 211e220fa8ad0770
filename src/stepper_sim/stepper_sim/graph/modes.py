"""One run of a configuration in any of the three modes.

========== ============================================== ===========================
mode       what talks                                     use
========== ============================================== ===========================
processes  one OS process per node, real DDS              by hand, integration
composed   every node and the recorder in one process     faster graph runs
engine     the blocks in lockstep, no DDS, the same bag   sweeps, tests, ``compare``
========== ============================================== ===========================
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from stepper_interfaces import contract as c

from ..analysis.metrics import Figures, analyze, default_window
from . import MODES
from .engine import run_engine, warm
from .launcher import run_graph, run_summary

__all__ = ["MODES", "run_info_for", "execute"]


def run_info_for(config, motor, params) -> dict:
    """What a bag stores about its run (metadata custom_data): command, set, parameters, files."""
    return {
        "stepper.command": " ".join(sys.argv),
        "stepper.controller_set": Path(config).stem,
        "stepper.params": json.dumps(params),
        "stepper.file." + Path(config).name: Path(config).read_text(),
        "stepper.file." + Path(motor).name: Path(motor).read_text(),
    }


def execute(
    mode,
    config,
    motor,
    params,
    duration,
    bag,
    compress=True,
    stall_timeout=30.0,
    progress=None,
    input_timeout=10.0,
    localhost_only=True,
    window=None,
    trace=None,
    cpu_placement="split",
):
    """Run one configuration in ``mode``; returns (summary, figures).

    ``config``, ``motor``: the parameter files; ``params``: their validated values
    (:func:`stepper_sim.config.load_run`), with any overrides applied (engine mode).
    The figures (:class:`~stepper_sim.analysis.metrics.Figures`) are those of ``window``
    (None: :func:`~stepper_sim.analysis.metrics.default_window`), streamed as the run goes
    in engine mode, from the bag after a graph run; ``trace``, a
    :class:`~stepper_sim.analysis.plots.Trace`, is fed the same columns.
    ``progress(simulated s)`` is called as the run goes. ``cpu_placement``: of processes
    mode (:func:`~stepper_sim.graph.launcher.placement`).
    """
    info = run_info_for(config, motor, params)
    period = params[c.POSITION_CONTROLLER]["period_s"]
    note = ""
    if window is None:
        window, note = default_window(duration, period)
    extra = (trace,) if trace is not None else ()
    if mode == "engine":
        warm(params)  # load (or compile) the compiled code first: not the run's cost
        fig = Figures(window, period, label=str(bag) if bag else "(in memory)")
        t0 = time.monotonic()
        run_engine(
            params,
            duration,
            bag=bag,
            compress=compress,
            run_info=info,
            sinks=(fig, *extra),
            progress=(lambda k: progress(k * c.SAMPLE_TIME_S)) if progress else None,
        )
        summary, r = run_summary(t0, duration, step0=t0), fig.result()
        r["controller_set"] = Path(config).stem
    else:
        files = {c.PLANT: Path(motor)}
        files.update({n: Path(config) for n in c.CONTROL_NODES})
        summary = run_graph(
            files,
            bag,
            duration,
            composed=mode == "composed",
            params=params,
            run_info=info,
            compress=compress,
            stall_timeout_s=stall_timeout,
            progress=progress,
            input_timeout_s=input_timeout,
            localhost_only=localhost_only,
            cpu_placement=cpu_placement,
        )
        r = analyze(bag, window, period, sinks=extra)
    if note:
        r["note"] = note
    return summary, r
