#!/usr/bin/env python3
"""Benchmark (not a test): a 64-point study on a Dask LocalCluster with 1 and 2 workers.

64 plants of config/robustness/uniform_30.yaml (63 drawn and the nominal one) x 36 s of
the adaptive N = 15 set, with the figures of each point, no bags. Prints the wall time
of each study (cluster start-up included) against the targets:

* 2 workers at least 1.7x faster than 1 worker;
* each within 15 % of 64 x the single-run time / workers (the single run: one point
  in this process, the median of 3, compiled code loaded).

Usage: bench_cluster.py [POINTS]
"""

import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    from stepper_sim.specs import StudySpec
    from stepper_sim.studies.jobs import make_job, run_jobs, run_one
    from stepper_sim.studies.plants import Variants, plant_cases

    points = int(sys.argv[1]) if len(sys.argv) > 1 else 64
    cfg, motor = ROOT / "config/adaptive_learning_n15.yaml", ROOT / "config/motor.yaml"
    study = StudySpec(Path(tempfile.gettempdir()), motor, 36.0)
    variants = Variants(ROOT / "config/robustness/uniform_30.yaml", samples=points - 1)
    _, _, cases, _ = plant_cases(study, variants)
    jobs = [make_job(name, study, cfg, None, ov) for name, ov in cases.items()]
    run_one(jobs[0])  # compiled code loaded
    single = []
    for job in jobs[:3]:
        t = time.monotonic()
        run_one(job)
        single.append(time.monotonic() - t)
    one = statistics.median(single)
    print(f"single run (36 s simulated, figures): {one:.3f} s (median of {single})")
    wall = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            t = time.monotonic()
            at = StudySpec(Path(d), motor, 36.0, workers=workers)
            res = run_jobs(jobs, at, keep_going=True)
            wall[workers] = time.monotonic() - t
        failed = sum("error" in r for r in res.values())
        ideal = len(jobs) * one / workers
        inside = statistics.mean(r["wall_s"] for r in res.values() if "wall_s" in r)
        print(
            f"{workers} worker(s): {len(jobs)} points in {wall[workers]:.1f} s, "
            f"{wall[workers] / ideal:.3f}x of {len(jobs)} x single / workers = {ideal:.1f} s "
            f"(target <= 1.15), {failed} failed; the loop's own wall time: {inside:.3f} s "
            f"of its run_one ({inside / one:.2f}x the single run_one)"
        )
    print(f"speed-up 2 workers / 1 worker: {wall[1] / wall[2]:.2f}x (target >= 1.7)")


if __name__ == "__main__":
    main()
