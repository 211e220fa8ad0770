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

from .engine import run_engine, warm
from .launcher import run_graph, run_summary

__all__ = ["MODES", "run_info_for", "execute"]

MODES = ("processes", "composed", "engine")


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
):
    """Run one configuration in ``mode``; returns (summary, in-memory columns or None).

    ``config``, ``motor``: the parameter files; ``params``: their validated values
    (:func:`stepper_sim.config.load_run`), with any overrides applied (engine mode).
    """
    info = run_info_for(config, motor, params)
    if mode == "engine":
        warm(params)  # load (or compile) the compiled code first: not the run's cost
        t0 = time.monotonic()
        res = run_engine(params, duration, bag=bag, compress=compress, run_info=info)
        return run_summary(t0, duration), res
    files = {c.PLANT: Path(motor)}
    files.update({n: Path(config) for n in c.CONTROL_NODES})
    kwargs = dict(
        run_info=info,
        compress=compress,
        stall_timeout_s=stall_timeout,
        progress=progress,
        input_timeout_s=input_timeout,
        localhost_only=localhost_only,
    )
    composed = mode == "composed"
    return run_graph(files, bag, duration, composed=composed, params=params, **kwargs), None
