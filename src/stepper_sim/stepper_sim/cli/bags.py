"""The commands that take a bag: ``stepper analyze``, ``info``, ``replay`` and ``bag
repair``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

from stepper_interfaces.contract import SAMPLE_TIME_S

from ..analysis.metrics import analyze
from ..analysis.plots import Trace, write_plots
from ..analysis.report import format_info, format_report
from ..bags.reader import bag_end_s, bag_info, open_bag
from ..bags.repair import repair
from ..errors import BagError, writing
from ..graph.launcher import node_command, ros_env
from .args import UsageError, domain_id

__all__ = [
    "add_analyze",
    "analyze_bag",
    "add_info",
    "info",
    "add_replay",
    "replay",
    "add_bag",
    "bag_repair",
]


def add_analyze(sub):
    """The parser of ``stepper analyze``."""
    an = sub.add_parser(
        "analyze", help="RMS of e_theta (21), per-trial RMS, current errors, from a bag"
    )
    an.add_argument("bag", help="the bag folder")
    an.add_argument(
        "--window",
        type=float,
        nargs=2,
        default=None,
        metavar=("T0", "T1"),
        help="window [T0, T1) s of the RMS (21) (default: [32, 36], or the last full period "
        "of a shorter bag); the bag must cover it",
    )
    an.add_argument(
        "--period", type=float, default=None, help="trial length T* [s] (default: the bag's)"
    )
    an.add_argument(
        "--periods",
        type=int,
        default=4,
        help="whole periods, the last ones, of the synchronous average (default %(default)s)",
    )
    an.add_argument("--plots", metavar="DIR", help="write the paper's figures as PNG into DIR")
    an.add_argument("--json", action="store_true", help="print the figures as JSON")
    an.set_defaults(func=analyze_bag)


def analyze_bag(a) -> int:
    """``stepper analyze``: the figures of a bag."""
    trace = Trace(round(bag_end_s(a.bag) / SAMPLE_TIME_S) + 1) if a.plots else None
    window = tuple(a.window) if a.window else None
    r = analyze(a.bag, window, a.period, a.periods, sinks=(trace,) if trace else ())
    with writing("the plots", a.plots):
        files = (
            write_plots(a.plots, trace, r, r["controller_set"], r["motor_file"]) if a.plots else []
        )
    if a.json:
        r["plots"] = [str(f) for f in files]
        with writing("the figures as JSON", "standard output"):
            print(json.dumps(r, indent=2), flush=True)
    else:
        print(format_report(r))
        for f in files:
            print(f"plot: {f}")
    return 0


def add_info(sub):
    """The parser of ``stepper info``."""
    i = sub.add_parser(
        "info", help="topics, types, counts, duration, controller set and parameters of a bag"
    )
    i.add_argument("bag", help="the bag folder")
    i.add_argument("--json", action="store_true", help="print it as JSON")
    i.set_defaults(func=info)


def info(a) -> int:
    """``stepper info``: what a bag holds."""
    info = bag_info(a.bag)
    print(json.dumps(info, indent=2) if a.json else format_info(info))
    return 0


def add_replay(sub):
    """The parser of ``stepper replay``."""
    rp = sub.add_parser("replay", help="publish a bag's messages on their topics, /clock included")
    rp.add_argument("bag", help="the bag folder")
    rp.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="times real time (default %(default)g); 0: as fast as the subscribers take them",
    )
    rp.add_argument("--topics", nargs="+", help="only these topics")
    rp.add_argument("--start", type=float, default=0.0, help="first recorded second to play")
    rp.add_argument("--end", type=float, default=None, help="last recorded second to play")
    rp.add_argument(
        "--wait-for-subscribers",
        type=int,
        default=0,
        help="subscribers per topic to wait for before playing (default 0: play at once, as "
        "ros2 bag play; a recorder in the graph is always waited for)",
    )
    rp.add_argument(
        "--wait-for-consumers",
        action="store_true",
        help="also wait for the nodes of the contract that consume each played topic, by name",
    )
    rp.add_argument(
        "--domain-id", type=domain_id, help="ROS_DOMAIN_ID to play on (default: this shell's)"
    )
    rp.add_argument(
        "--network",
        action="store_true",
        help="let DDS discovery leave this machine (default: LOCALHOST only)",
    )
    rp.set_defaults(func=replay)


def replay(a) -> int:
    """``stepper replay``: a bag published on its topics by the bag_player node."""
    open_bag(a.bag).close()
    env = ros_env(
        int(a.domain_id) if a.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0")),
        localhost_only=not a.network,
    )
    cmd = node_command("bag_player") + [
        "--ros-args",
        "-p",
        f"bag_path:={a.bag}",
        "-p",
        f"rate:={float(a.rate)}",
        "-p",
        f"start_s:={float(a.start)}",
        "-p",
        f"end_s:={float(a.end or 0.0)}",
        "-p",
        f"wait_for_subscribers:={a.wait_for_subscribers}",
        "-p",
        f"wait_for_consumers:={str(a.wait_for_consumers).lower()}",
    ]
    if a.topics:
        cmd += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in a.topics) + "]"]
    proc = subprocess.Popen(cmd, env=env)
    try:
        return proc.wait()
    except KeyboardInterrupt as exc:
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
        return 128 + getattr(exc, "signum", signal.SIGINT)


def add_bag(sub):
    """The parser of ``stepper bag`` and its ``repair``."""
    bg = sub.add_parser("bag", help="bag tools")
    bsub = bg.add_subparsers(dest="bag_command", required=True)
    rep = bsub.add_parser(
        "repair",
        help="recover every chunk that holds of a bag whose recorder died or whose file is "
        "damaged (CRC)",
    )
    rep.add_argument("bag", help="the bag folder to repair")
    rep.add_argument("--out", help="repaired bag folder (default BAG_repaired)")
    rep.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    rep.set_defaults(func=bag_repair)


def bag_repair(a) -> int:
    """``stepper bag repair``: recover a bag whose recorder died or whose file is damaged;
    an intact bag (its metadata, every MCAP summary and every CRC holding) is left as it
    is, and no copy written."""
    out = Path(a.out) if a.out else Path(a.bag).with_name(Path(a.bag).name + "_repaired")
    try:
        reader = open_bag(a.bag)
    except BagError:
        pass  # damaged, or not a bag at all: repair says which
    else:
        n = reader.message_count
        reader.close()
        print(f"{a.bag}: intact ({n} messages, closed by its recorder): nothing to repair")
        return 0
    if out.exists() and not a.overwrite:
        raise UsageError(f"{out} exists already (use --overwrite to replace it, or --out DIR)")
    try:
        with writing("the repaired bag", out):
            done = repair(a.bag, out, a.overwrite)
    except ValueError as exc:
        raise BagError(str(exc)) from None
    print(f"repaired bag: {out}")
    for topic, n in done.counts.items():
        print(f"  {topic:32s} {n:8d}")
    if done.dropped:
        n = sum(d[2] for d in done.dropped)
        spans = ", ".join(
            f"{t0 * 1e-9:.3f}-{t1 * 1e-9:.3f} s ({why})" if why != "cut" else f"a cut end ({why})"
            for t0, t1, _, why in done.dropped
        )
        print(f"dropped {n} messages in {len(done.dropped)} damaged chunk(s): {spans}")
    else:
        print("dropped no message: every chunk holds")
    return 0
