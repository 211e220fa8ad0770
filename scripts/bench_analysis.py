#!/usr/bin/env python3
"""Benchmark (not a test): time to analyse a 36 s bag (RMS table), and with the plots.

Targets on the 2-core machine: at most 10 s for the table, 20 s with the plots.
Usage: bench_analysis.py [BAG]  (default: records a 36 s adaptive N = 15 bag in engine mode first)
"""

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    from stepper_sim.analysis.metrics import analyze
    from stepper_sim.analysis.plots import write_plots

    with tempfile.TemporaryDirectory() as d:
        if len(sys.argv) > 1:
            bag = Path(sys.argv[1])
        else:
            from stepper_sim.config import load_run
            from stepper_sim.graph.engine import run_engine

            bag = Path(d) / "bag"
            cfg = ROOT / "config/adaptive_learning_n15.yaml"
            run_engine(load_run(cfg, ROOT / "config/motor.yaml"), 36.0, bag=bag)
        size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
        t0 = time.monotonic()
        analyze(bag)
        t1 = time.monotonic()
        write_plots(bag, Path(d) / "plots")
        t2 = time.monotonic()
    print(
        f"bag {size / 1e6:.1f} MB: RMS table {t1 - t0:.2f} s (target 10 s), "
        f"plots {t2 - t1:.2f} s, table + plots {t2 - t0:.2f} s (target 20 s)"
    )


if __name__ == "__main__":
    main()
