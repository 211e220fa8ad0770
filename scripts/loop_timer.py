"""Times the compiled loop's calls in this process, for the benchmarks (not a test).

Imported, it wraps ``stepper_sim.graph.engine.loop_for`` once a process, so that every
call of a compiled loop adds its wall time to :data:`spent` (``spent[0]``, seconds):
``scripts/bench_overhead.py`` imports it. As a Dask worker preload
(``distributed.worker.preload``, ``scripts/bench_study.py``) with ``LOOP_TIMES_DIR`` set,
each worker writes its total to ``LOOP_TIMES_DIR/loops-PID`` when it stops.
"""

import atexit
import os
import time

from stepper_sim.graph import engine

if not hasattr(engine, "timed_loops"):  # Dask may run a preload file twice in a process
    engine.timed_loops = [0.0]
    loop_for = engine.loop_for

    def timed_loop_for(b, a):
        fn = loop_for(b, a)

        def run(*x):
            t0 = time.perf_counter()
            try:
                return fn(*x)
            finally:
                engine.timed_loops[0] += time.perf_counter() - t0

        return run

    engine.loop_for = timed_loop_for

spent = engine.timed_loops
"""The seconds spent in compiled loops in this process, as ``spent[0]``."""


def write():
    """``spent[0]`` into ``LOOP_TIMES_DIR/loops-PID``, where that variable is set."""
    out = os.environ.get("LOOP_TIMES_DIR")
    if out:
        with open(os.path.join(out, f"loops-{os.getpid()}"), "w") as f:
            f.write(repr(spent[0]))


atexit.register(write)


def dask_teardown(worker):
    """A Dask worker preload's hook, as the worker stops."""
    write()
