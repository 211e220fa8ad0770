"""Runs of several configurations, on all cores in engine mode."""

from __future__ import annotations

import shutil
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

from ..config import load_run, with_overrides
from ..errors import RunError
from ..graph.modes import execute

__all__ = ["run_one", "run_jobs"]


def run_one(job, keep_going: bool = False):
    """One set in one mode, bag and figures; runs in a worker process for engine mode.

    ``job`` = (name, config file, motor file, mode, duration [s], bag or None, overrides).
    With ``keep_going`` a run that fails gives ``{"set": name, "error": message}``.
    """
    name, config, motor, mode, duration, bag, overrides = job
    params = with_overrides(load_run(config, motor), overrides)
    if bag is not None and Path(bag).exists():
        shutil.rmtree(bag)
    try:
        summary, r = execute(mode, config, motor, params, duration, bag)
    except RunError as exc:
        if not keep_going:
            raise
        return name, {"set": name, "error": str(exc)}
    r["wall_s"] = summary["wall_s"]
    r["set"] = name
    return name, r


def run_jobs(jobs, workers, mode, keep_going: bool = False):
    """``{name: figures}`` of every job, on ``workers`` processes in engine mode (see
    :func:`run_one` for ``keep_going``)."""
    one = partial(run_one, keep_going=keep_going)
    if mode == "engine" and workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            return dict(ex.map(one, jobs))
    return dict(one(j) for j in jobs)
