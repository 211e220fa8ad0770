#!/usr/bin/env python3
"""Soak benchmark (not a test): 20 engine runs in a sweep, then 3 consecutive
process-mode runs; reports processes, /dev/shm entries and file descriptors
before and after, and exits 1 if anything leaked."""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPPER = str(Path(sys.executable).parent / "stepper")
NAMES = (
    "motor_plant",
    "speed_filter",
    "position_controller",
    "current_controller",
    "bag_recorder",
    "bag_player",
)


def snapshot():
    from stepper_sim.graph.launcher import processes

    procs = processes(lambda pid, ppid, cmd: any(n in cmd for n in NAMES))
    shm = sorted(p.name for p in Path("/dev/shm").iterdir()) if Path("/dev/shm").exists() else []
    return {
        "project processes": len(procs),
        "/dev/shm entries": len(shm),
        "open fds (this process)": len(os.listdir("/proc/self/fd")),
    }


def main():
    before = snapshot()
    with tempfile.TemporaryDirectory() as d:
        values = ",".join(str(5.0 + i) for i in range(20))
        r = subprocess.run(
            [
                STEPPER,
                "sweep",
                "--config",
                str(ROOT / "config/pi_baseline.yaml"),
                "--duration",
                "8",
                "--set",
                f"position_controller.ki_omega={values}",
                "--no-bag",
                "--out",
                str(Path(d) / "sweep"),
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        print(f"sweep of 20 engine runs: exit {r.returncode}")
        for i in range(3):
            r = subprocess.run(
                [
                    STEPPER,
                    "run",
                    "--config",
                    str(ROOT / "config/pi_baseline.yaml"),
                    "--duration",
                    "2",
                    "--bag",
                    str(Path(d) / f"run{i}"),
                ],
                capture_output=True,
                text=True,
                cwd=ROOT,
            )
            print(f"process-mode run {i + 1}: exit {r.returncode}")
    after = snapshot()
    print(f"\n{'':28s} {'before':>8s} {'after':>8s}")
    leaked = False
    for k in before:
        print(f"{k:28s} {before[k]:8d} {after[k]:8d}")
        leaked |= after[k] > before[k]
    print("\nleaks:", "YES" if leaked else "none")
    sys.exit(1 if leaked else 0)


if __name__ == "__main__":
    main()
