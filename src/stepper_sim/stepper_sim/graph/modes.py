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

import time

from stepper_interfaces import contract as c

from ..analysis.metrics import Figures, analyze, change_record, default_window
from ..specs import RunSpec
from . import MODES
from .engine import run_engine, warm
from .launcher import run_graph, run_summary

__all__ = ["MODES", "execute"]


def execute(spec: RunSpec, progress=None, trace=None, window=None, on_step0=None):
    """Run ``spec`` in its mode; returns (summary, figures).

    The figures (:class:`~stepper_sim.analysis.metrics.Figures`) are those of ``window``
    (None: :func:`~stepper_sim.analysis.metrics.default_window`), streamed as the run goes
    in engine mode, from the bag after a graph run; ``trace``, a
    :class:`~stepper_sim.analysis.plots.Trace`, is fed the same columns.
    ``progress(simulated s)`` is called as the run goes; ``on_step0(domain id)`` once a
    graph run has recorded step 0.
    """
    period = spec.params[c.POSITION_CONTROLLER]["period_s"]
    note = ""
    if window is None:
        window, note = default_window(spec.duration_s, period)
    extra = (trace,) if trace is not None else ()
    if spec.mode == "engine":
        warm(spec.params)  # load (or compile) the compiled code first: not the run's cost
        fig = Figures(window, period, label=str(spec.bag) if spec.bag else "(in memory)")
        t0 = time.monotonic()
        run_engine(
            spec.params,
            spec.duration_s,
            bag=spec.bag,
            compress=spec.compress,
            run_info=spec.run_info() if spec.bag is not None else None,  # a bag's metadata
            sinks=(fig, *extra),
            progress=(lambda k: progress(k * c.SAMPLE_TIME_S)) if progress else None,
            changes=spec.changes,
        )
        summary, r = run_summary(t0, spec.duration_s, step0=t0), fig.result()
        r["controller_set"] = spec.name
        r["changes"] = [change_record(ch) for ch in spec.changes if ch.step < spec.steps]
    else:
        summary = run_graph(spec, progress, on_step0)
        r = analyze(spec.bag, window, period, sinks=extra)
    if note:
        r["note"] = note
    return summary, r
