#!/usr/bin/env python3
"""Benchmark (not a test): the project's bag writer against the ``mcap`` library's Writer.

Both write the messages of one recorded bag (default: a 36 s engine run of adaptive
learning N = 15, about a million messages) to a new MCAP file with zstd chunks, chunk
CRCs and the data section's CRC. The project's writer takes them as the recorder does
(``BagWriter.write_many``, whole batches of each topic); mcap's takes one message at a
time, as its API has it. Prints the wall time of each (writing only, the messages in
memory) and checks that both files read back whole with mcap's CRC-checking reader.

    .venv/bin/python scripts/bench_bag_writers.py [BAG]
"""

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _messages(bag: Path):
    """{topic: (stamps [ns], CDR bytes)} of a bag, and its channels' (topic, schema)."""
    from mcap.reader import make_reader

    per = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for _, ch, m in reader.iter_messages(log_time_order=False):
            per.setdefault(ch.topic, ([], []))
            per[ch.topic][0].append(m.log_time)
            per[ch.topic][1].append(m.data)
    return per, summary


def _ours(path: Path, per: dict) -> float:
    from stepper_interfaces import cdr
    from stepper_interfaces import contract as c
    from stepper_sim.bags.writer import BagWriter

    batches = []
    for topic, (t, raws) in per.items():
        payload, lengths = cdr.joined(raws)
        batches.append((topic, np.array(t, np.int64), payload, lengths))
    t0 = time.perf_counter()
    w = BagWriter(path, c.TOPICS)
    w.write_many(batches)
    w.close()
    return time.perf_counter() - t0


def _mcaps(path: Path, per: dict, summary) -> float:
    from mcap.writer import CompressionType, Writer

    order = sorted(((t, topic, i) for topic, (ts, _) in per.items() for i, t in enumerate(ts)))
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
        w.start("ros2", "bench")
        ids = {}
        for ch in summary.channels.values():
            s = summary.schemas[ch.schema_id]
            sid = w.register_schema(s.name, s.encoding, s.data)
            ids[ch.topic] = w.register_channel(ch.topic, ch.message_encoding, sid)
        for t, topic, i in order:
            w.add_message(ids[topic], t, per[topic][1][i], t)
        w.finish()
    return time.perf_counter() - t0


def _check(path: Path) -> int:
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        return sum(
            type(r).__name__ == "Message" for r in StreamReader(f, validate_crcs=True).records
        )


def main() -> int:
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        bag = Path(sys.argv[1]) if len(sys.argv) > 1 else d / "n15"
        if len(sys.argv) <= 1:
            cfg = ROOT / "config/adaptive_learning_n15.yaml"
            cmd = [Path(sys.executable).parent / "stepper", "run", "--config", cfg]
            subprocess.run(
                [*map(str, cmd), "--mode", "engine", "--duration", "36", "--bag", str(bag)],
                check=True,
                capture_output=True,
            )
        per, summary = _messages(bag)
        n = sum(len(t) for t, _ in per.values())
        ours = _ours(d / "ours", per)
        mcaps = _mcaps(d / "mcap.mcap", per, summary)
        checked = (_check(next((d / "ours").glob("*.mcap"))), _check(d / "mcap.mcap"))
        print(f"messages: {n}; read back with CRCs checked: {checked[0]} and {checked[1]}")
        print(f"BagWriter.write_many: {ours:.2f} s ({ours / n * 1e6:.2f} us a message)")
        print(f"mcap Writer.add_message: {mcaps:.2f} s ({mcaps / n * 1e6:.2f} us a message)")
        print(f"mcap / ours: {mcaps / ours:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
