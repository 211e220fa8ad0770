#!/usr/bin/env python3
"""Benchmark (not a test): a robustness study of N drawn plants as a whole command, with the
peak memory of each of its processes.

Runs ``stepper robustness --variants config/robustness/uniform_30.yaml --samples N-1
--config config/adaptive_learning_n15.yaml`` (N plants of 36 s with the nominal one) on
a local cluster of 2 workers, or with ``--scheduler`` on a real ``dask scheduler`` and
two ``dask worker`` processes that this script starts on localhost and stops by PID.
Every 0.5 s it reads the peak resident set (``VmHWM`` of ``/proc/PID/status``) of the
client, of every process under it, and of the scheduler and workers it started; it
prints the wall time, plants per second and the largest peak of each role. A worker
preload (Dask's ``distributed.worker.preload``, ``scripts/loop_timer.py``) times the
compiled loop's calls in each worker, so that it also prints the study's CPU beyond its
loops, as a share of them: in the workers, and in all the processes.

Usage: bench_study.py N [--scheduler] [--workers W]
"""

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _peak_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _cpu_s(pid: int) -> float:
    """User + system seconds of ``pid`` so far (``/proc/PID/stat``), 0 once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    out = []
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            text = (task / "children").read_text().split()
            out += [int(x) for x in text]
    except OSError:
        pass
    return out


def _tree(pid: int) -> list[int]:
    todo, seen = [pid], []
    while todo:
        p = todo.pop()
        seen.append(p)
        todo += _children(p)
    return seen


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("plants", type=int)
    ap.add_argument("--scheduler", action="store_true", help="a real dask scheduler")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_study_"))
    (tmp / "loops").mkdir()
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        DASK_DISTRIBUTED__WORKER__PRELOAD=json.dumps([str(ROOT / "scripts/loop_timer.py")]),
        LOOP_TIMES_DIR=str(tmp / "loops"),
    )
    started, roles = [], {}
    cmd = [
        str(BIN / "stepper"),
        "robustness",
        "--variants",
        str(ROOT / "config/robustness/uniform_30.yaml"),
        "--samples",
        str(a.plants - 1),
        "--config",
        str(ROOT / "config/adaptive_learning_n15.yaml"),
        "--out",
        str(tmp / "out"),
    ]
    try:
        if a.scheduler:
            port = _free_port()
            address = f"tcp://127.0.0.1:{port}"
            quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
            s = subprocess.Popen(
                [BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port)]
                + ["--no-dashboard"],
                **quiet,
            )
            started.append(s)
            roles[s.pid] = "scheduler"
            for i in range(a.workers):
                w = subprocess.Popen(
                    [BIN / "dask", "worker", address, "--nthreads", "1", "--no-nanny"]
                    + ["--no-dashboard", "--host", "127.0.0.1"]
                    + ["--local-directory", str(tmp / f"w{i}")],
                    **quiet,
                )
                started.append(w)
                roles[w.pid] = "worker"
            from distributed import Client

            with Client(address, timeout="60s") as client:
                client.wait_for_workers(a.workers, timeout=60)
            cmd += ["--scheduler", address]
        else:
            cmd += ["--jobs", str(a.workers)]
        peaks: dict[int, int] = {}
        cpu: dict[int, float] = {}
        t0 = time.monotonic()
        log = open(tmp / "stderr", "w+b")  # a file, not a pipe: no write of it ever blocks
        client = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=log)
        roles[client.pid] = "client"
        while client.poll() is None:
            for pid in _tree(client.pid) + [p.pid for p in started]:
                peaks[pid] = max(peaks.get(pid, 0), _peak_kib(pid))
                cpu[pid] = max(cpu.get(pid, 0.0), _cpu_s(pid))
            time.sleep(0.5)
        wall = time.monotonic() - t0
        log.seek(0)
        err = log.read().decode(errors="replace").strip().splitlines()
        by_role: dict[str, int] = {}
        cpu_role: dict[str, float] = {}
        for pid, kib in peaks.items():
            role = roles.get(pid, "worker or helper (under the client)")
            by_role[role] = max(by_role.get(role, 0), kib)
            cpu_role[role] = cpu_role.get(role, 0.0) + cpu.get(pid, 0.0)
        where = "a real dask scheduler" if a.scheduler else "a local cluster"
        print(
            f"{a.plants} plants on {where} of {a.workers} workers: {wall:.1f} s of wall, "
            f"{a.plants / wall:.2f} plants/s, exit {client.returncode}"
        )
        for role, kib in sorted(by_role.items()):
            print(
                f"  {role}: peak RSS of the largest {kib / 1024:.0f} MiB, CPU of all "
                f"{cpu_role[role]:.1f} s (as last seen, every 0.5 s)"
            )
        if client.returncode:
            print("\n".join(err[-5:]))
    finally:
        for p in started:
            p.terminate()
        for p in started:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    try:
        loops = sum(float(f.read_text()) for f in (tmp / "loops").iterdir())
        workers = sum(v for k, v in cpu_role.items() if k != "client" and k != "scheduler")
        every = sum(cpu_role.values())
        print(
            f"  the compiled loops: {loops:.1f} s ({loops / a.plants * 1e3:.1f} ms a plant); "
            f"beyond them {workers - loops:.1f} s in the workers "
            f"({100 * (workers - loops) / loops:.1f} % of the loops), {every - loops:.1f} s "
            f"in all the processes ({100 * (every - loops) / loops:.1f} %)"
        )
    finally:
        subprocess.run(["rm", "-rf", str(tmp)], check=False)


if __name__ == "__main__":
    main()
