#!/usr/bin/env python3
"""Benchmark (not a test): what a study's plant costs beyond its compiled loop, in one worker.

Runs N plants drawn from ``config/robustness/uniform_30.yaml`` (the nominal one first) as a
Dask task of a robustness study runs them (``studies.jobs.run_batch``), in this process,
after one plant as a warm-up, with the allocator settings of the local cluster's workers
(``studies.jobs.MALLOC``: the process starts again with them when they are not set).
The compiled loop's calls are timed as they happen (``scripts/loop_timer.py``), so
that what is left is the study's own cost: reading and validating the parameter files,
building the blocks, drawing the sensor noise, the figures, the columns. Prints the time
a plant, the loop's share and the rest's, the page faults and system time a plant, and the
rest's largest items (cProfile, cumulative, in a second pass).

Usage: bench_overhead.py [N] [--config FILE]
"""

import argparse
import cProfile
import os
import pstats
import resource
import sys
import time
from pathlib import Path

from stepper_sim.specs import StudySpec
from stepper_sim.studies.jobs import MALLOC, make_job, run_batch
from stepper_sim.studies.plants import Variants, plant_cases

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    env = {k: str(v) for k, v in MALLOC}
    if any(os.environ.get(k) != v for k, v in env.items()):  # read at a process's start
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **env})
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=40, help="plants (default 40)")
    ap.add_argument("--config", default=str(ROOT / "config/adaptive_learning_n15.yaml"))
    args = ap.parse_args()
    study = StudySpec(out=None, motor=ROOT / "config/motor.yaml", echo=None)
    variants = Variants(ROOT / "config/robustness/uniform_30.yaml", args.n - 1, 1)
    _, _, cases, _ = plant_cases(study, variants)
    jobs = [make_job(f"set|{c}", study, args.config, None, ov) for c, ov in cases.items()]

    from loop_timer import spent  # the compiled loop's calls timed from here on

    run_batch(jobs[:1], True)  # warm-up: the compiled code loaded, the caches filled
    spent[0] = 0.0
    use0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    results = run_batch(jobs, True)
    wall, use = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
    loop = spent[0]
    n = len(jobs)
    trips = sum("error" in r for _, r in results)
    print(f"{n} plants ({trips} tripped), one process: {wall / n * 1e3:.1f} ms a plant")
    print(f"  compiled loop {loop / n * 1e3:.1f} ms a plant")
    rest = (wall - loop) / n
    share = 100 * rest / (loop / n)
    print(f"  the rest      {rest * 1e3:.1f} ms a plant: {share:.1f} % of the loop")
    faults, system = use.ru_minflt - use0.ru_minflt, use.ru_stime - use0.ru_stime
    print(f"  {faults / n:.0f} page faults and {system / n * 1e3:.2f} ms of system time a plant")

    prof = cProfile.Profile()
    prof.enable()
    run_batch(jobs, True)
    prof.disable()
    print("the rest's largest items (cProfile, a second pass):")
    pstats.Stats(prof).sort_stats("cumulative").print_stats(
        r"sink|rows|job_spec|result|build_blocks|columns|warm", 12
    )


if __name__ == "__main__":
    main()
