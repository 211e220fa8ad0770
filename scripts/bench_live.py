#!/usr/bin/env python3
"""Benchmark (not a test): what the live view costs a run, with one client connected.

Alternates `stepper run` of the adaptive N = 15 set (processes mode, default 36 s)
without `--live` and with `--live` and one foxglove.sdk.v1 client subscribed to every
topic, pair by pair, and prints each pair's whole-command wall times, their ratio, and
the median and range of the ratios, with the frames the client received.

    .venv/bin/python scripts/bench_live.py [DURATION_S] [PAIRS]
"""

import asyncio
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPPER = Path(sys.executable).parent / "stepper"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def watch(port: int, proc) -> int:
    """Subscribe to every channel and count the message frames until the server closes."""
    import websockets

    url = f"ws://127.0.0.1:{port}"
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None)
            break
        except OSError:
            if proc.poll() is not None:
                return 0
            await asyncio.sleep(0.1)
    frames = 0
    try:
        async for msg in ws:
            if isinstance(msg, str):
                d = json.loads(msg)
                if d["op"] == "advertise":
                    subs = [{"id": ch["id"], "channelId": ch["id"]} for ch in d["channels"]]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg[0] == 1:
                frames += 1
    except websockets.ConnectionClosed:
        pass
    return frames


def run(duration: float, bag: Path, live: bool) -> tuple[float, int]:
    cmd = [str(STEPPER), "run", "--config", str(ROOT / "config/adaptive_learning_n15.yaml")]
    cmd += ["--duration", str(duration), "--bag", str(bag)]
    port = free_port()
    if live:
        cmd += ["--live", str(port)]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    frames = asyncio.run(watch(port, proc)) if live else 0
    rc = proc.wait()
    wall = time.monotonic() - t0
    if rc != 0:
        sys.exit(f"stepper run failed ({rc}): {proc.stderr.read().decode()[-400:]}")
    return wall, frames


def main():
    duration = float(sys.argv[1]) if len(sys.argv) > 1 else 36.0
    pairs = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    ratios = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(pairs):
            base, _ = run(duration, Path(d) / f"none{i}", False)
            live, frames = run(duration, Path(d) / f"live{i}", True)
            ratios.append(live / base)
            print(
                f"pair {i + 1}: no client {base:.1f} s, live view + 1 client {live:.1f} s "
                f"({frames} frames), ratio {live / base:.3f}",
                flush=True,
            )
    print(
        f"live view / none, {duration:g} s simulated, processes mode: median "
        f"{statistics.median(ratios):.3f} ({min(ratios):.3f}-{max(ratios):.3f}) over {pairs} pairs"
    )


if __name__ == "__main__":
    main()
