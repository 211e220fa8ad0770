#!/usr/bin/env python3
"""Benchmark (not a test): `stepper run` of 36 s with the PI baseline as processes.

Prints wall time and real-time factor; the target on the 2-core machine is
36 s simulated within 180 s of wall time, bag included.
"""

import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    duration = float(sys.argv[1]) if len(sys.argv) > 1 else 36.0
    with tempfile.TemporaryDirectory() as d:
        bag = Path(d) / "bench"
        t0 = time.monotonic()
        r = subprocess.run(
            [
                str(Path(sys.executable).parent / "stepper"),
                "run",
                "--config",
                str(ROOT / "config/pi_baseline.yaml"),
                "--motor",
                str(ROOT / "config/motor.yaml"),
                "--duration",
                str(duration),
                "--bag",
                str(bag),
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        wall = time.monotonic() - t0
        size = sum(f.stat().st_size for f in bag.glob("*")) if bag.exists() else 0
    print(r.stdout[-1500:])
    if r.returncode:
        print(r.stderr, file=sys.stderr)
        sys.exit(r.returncode)
    print(
        f"mode processes, set pi_baseline, simulated {duration:g} s, wall {wall:.1f} s, "
        f"real-time factor {duration / wall:.3f}, bag {size / 1e6:.1f} MB, "
        f"target 180 s: {'met' if wall <= 180 else 'MISSED'}"
    )


if __name__ == "__main__":
    main()
