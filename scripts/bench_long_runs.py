#!/usr/bin/env python3
"""Benchmark (not a test): memory and time of long runs and of their analysis, as whole
commands from the shell (interpreter start-up and imports included).

Runs, in one go, `stepper run --mode engine` of 360 s and of 3600 s with the bag, 3600 s
without it, and `stepper analyze` of both bags, and prints wall time and peak RSS of each
against the targets:

* 3600 s with the bag: at most 1 GB peak RSS and at most 10.5x the wall time of 360 s;
* 3600 s without a bag: at most 400 MB;
* `stepper analyze` of the one-hour bag: at most 1 GB, its time linear in the bag's length.

Usage: bench_long_runs.py [LONG_S]  (default 3600; the bags, about 1.6 MB per simulated
second, go to a temporary folder)
"""

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPPER = str(Path(sys.executable).parent / "stepper")
CFG = ["--config", str(ROOT / "config/adaptive_learning_n15.yaml")]


def timed(*args):
    """(wall s, peak RSS MB) of one whole command."""
    t0 = time.monotonic()
    proc = subprocess.Popen([STEPPER, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        sys.exit(f"stepper {' '.join(args)} failed: {proc.stderr.read().decode()}")
    return wall, usage.ru_maxrss / 1024


def main():
    long_s = float(sys.argv[1]) if len(sys.argv) > 1 else 3600.0
    short_s = long_s / 10
    rows = []
    with tempfile.TemporaryDirectory(dir=ROOT / "bags") as d:
        b_short, b_long = Path(d) / "short", Path(d) / "long"
        run = ["run", "--mode", "engine", *CFG]
        w_short, m_short = timed(*run, "--duration", f"{short_s:g}", "--bag", str(b_short))
        w_long, m_long = timed(*run, "--duration", f"{long_s:g}", "--bag", str(b_long))
        w_nobag, m_nobag = timed(*run, "--duration", f"{long_s:g}", "--no-bag")
        size = sum(f.stat().st_size for f in b_long.glob("*.mcap")) / 1e6
        a_short, am_short = timed("analyze", str(b_short))
        a_long, am_long = timed("analyze", str(b_long))
    rows += [
        (f"run {short_s:g} s, bag", w_short, m_short, ""),
        (
            f"run {long_s:g} s, bag ({size:.0f} MB)",
            w_long,
            m_long,
            f"RSS <= 1024 MB: {m_long <= 1024}; wall {w_long / w_short:.2f}x of "
            f"{short_s:g} s (<= 10.5x: {w_long / w_short <= 10.5})",
        ),
        (f"run {long_s:g} s, no bag", w_nobag, m_nobag, f"RSS <= 400 MB: {m_nobag <= 400}"),
        (f"analyze {short_s:g} s bag", a_short, am_short, ""),
        (
            f"analyze {long_s:g} s bag",
            a_long,
            am_long,
            f"RSS <= 1024 MB: {am_long <= 1024}; wall {a_long / a_short:.2f}x of the "
            f"{short_s:g} s bag (linear: about 10x)",
        ),
    ]
    print(f"{'command':32s} {'wall [s]':>9s} {'peak RSS [MB]':>14s}  target")
    for name, wall, rss, note in rows:
        print(f"{name:32s} {wall:9.1f} {rss:14.0f}  {note}")


if __name__ == "__main__":
    main()
