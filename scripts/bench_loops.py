#!/usr/bin/env python3
"""Benchmark (not a test): ``stepper loops`` as a user times it, whole commands.

The linearised analysis of each set (its three loops at three angles, the closed graph's
stability, the report and the Bode figure), and the measured response at 30 frequencies
by injection (60 engine runs of 12 s on a local Dask cluster of ``--jobs`` workers).
Prints the median, min and max wall time of ``RUNS`` runs of each and the peak RSS of
the largest process.

    .venv/bin/python scripts/bench_loops.py [RUNS] [JOBS]
"""

import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPPER = str(Path(sys.executable).with_name("stepper"))
SETS = ("pi_baseline", "adaptive_learning_n15", "repetitive_pade_m7", "repetitive_delay")


def timed(args: list, runs: int) -> tuple[list[float], float]:
    """Wall seconds of each run of ``stepper ARGS`` and the peak RSS [MiB] of its children."""
    walls = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run([STEPPER, *args], cwd=ROOT, check=True, capture_output=True)
        walls.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return walls, peak


def main(runs: int = 3, jobs: int = 2) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        rows = [(f"loops --config {s}", ["loops", "--config", f"config/{s}.yaml"]) for s in SETS]
        rows.append(
            (
                f"loops --config pi_baseline --measure (30 frequencies, {jobs} workers)",
                ["loops", "--config", "config/pi_baseline.yaml", "--measure", "--jobs", str(jobs)],
            )
        )
        for name, args in rows:
            walls, peak = timed([*args, "--out", str(Path(tmp) / "out")], runs)
            print(
                f"{name}: {statistics.median(walls):.2f} s median ({min(walls):.2f}-"
                f"{max(walls):.2f}, {runs} runs), peak RSS so far {peak:.0f} MiB"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(*(int(x) for x in sys.argv[1:3])))
