"""``stepper``: run the graph, record, replay, analyse and compare.

    stepper run --config config/adaptive_learning_n15.yaml --duration 36 --bag bags/NAME [--mode ...]
    stepper analyze BAG [--window 32 36] [--plots DIR] [--json]
    stepper info BAG
    stepper replay BAG [--rate R] [--topics T ...] [--start S] [--end E]
    stepper compare [--out DIR]
    stepper sweep --config BASE.yaml --set position_controller.mu_q=0.5,1,2
    stepper bench
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

from stepper_interfaces import contract as c

DEFAULT_MOTOR = Path("config/motor.yaml")


def _fail(text: str, status: int = 1) -> int:
    print(f"stepper: error: {text}", file=sys.stderr)
    return status


MODES = ("processes", "composed", "engine")


def run_info_for(config, motor, params) -> dict:
    """What a bag stores about its run (metadata custom_data): command, set, parameters, files."""
    return {
        "stepper.command": " ".join(sys.argv),
        "stepper.controller_set": Path(config).stem,
        "stepper.params": json.dumps(params),
        "stepper.file." + Path(config).name: Path(config).read_text(),
        "stepper.file." + Path(motor).name: Path(motor).read_text(),
    }


def execute(mode, config, motor, params, duration, bag, compress=True, stall_timeout=30.0, progress=None,
            input_timeout=10.0, localhost_only=True):
    """Run one configuration in ``mode``; returns (summary, in-memory result or None)."""
    import time

    from stepper_sim.launcher import run_composed, run_graph

    info = run_info_for(config, motor, params)
    if mode == "engine":
        from stepper_sim.engine import run_blocks
        from stepper_sim.kernel import warm

        warm()                 # load (or compile) the compiled code first: not the run's cost
        t0 = time.monotonic()
        res = run_blocks(params, duration, bag=bag, compress=compress, run_info=info)
        wall = time.monotonic() - t0
        return {"wall_s": wall, "simulated_s": duration, "real_time_factor": duration / wall,
                "domain_id": None, "recorder": ""}, res
    files = {c.PLANT: Path(motor)}
    files.update({n: Path(config) for n in c.CONTROL_NODES})
    runner = run_graph if mode == "processes" else run_composed
    return runner(files, bag, duration, run_info=info, compress=compress, stall_timeout_s=stall_timeout,
                  progress=progress, input_timeout_s=input_timeout, localhost_only=localhost_only), None


def cmd_run(a) -> int:
    from stepper_sim.analysis import BagError, analyze, analyze_arrays, format_report
    from stepper_sim.config import ConfigError, load_run
    from stepper_sim.launcher import RunError

    try:
        params = load_run(a.config, a.motor)
    except ConfigError as exc:
        return _fail(str(exc), 2)
    if a.no_bag and a.mode != "engine":
        return _fail("--no-bag needs --mode engine (the node graph is always recorded)", 2)
    bag = None if a.no_bag else Path(a.bag or f"bags/{Path(a.config).stem}_{a.duration:g}s")
    if bag is not None:
        if bag.exists():
            if not a.overwrite:
                return _fail(f"{bag} exists already (use --overwrite to replace it)", 2)
            shutil.rmtree(bag)
        bag.parent.mkdir(parents=True, exist_ok=True)
    where = f", bag {bag}" if bag else ", no bag"
    print(f"stepper run: {Path(a.config).stem}, {a.duration:g} s simulated, mode {a.mode}{where}", flush=True)
    try:
        summary, res = execute(a.mode, a.config, a.motor, params, a.duration, bag, not a.no_compress,
                               a.stall_timeout, progress=lambda s: print(s, flush=True),
                               input_timeout=a.input_timeout, localhost_only=not a.network)
    except RunError as exc:
        return _fail(str(exc), 1)
    except KeyboardInterrupt:
        print("stepper run: interrupted; every node stopped, bag closed", file=sys.stderr)
        return 130
    print(f"done: {a.duration:g} s simulated in {summary['wall_s']:.1f} s wall "
          f"(real-time factor {summary['real_time_factor']:.2f})"
          + (f", ROS_DOMAIN_ID {summary['domain_id']}" if summary["domain_id"] else ""))
    if summary["recorder"]:
        print(summary["recorder"])
    window = (32.0, 36.0) if a.duration >= 36.0 else (max(0.0, a.duration - 4.0), a.duration)
    try:
        r = analyze(bag, window) if bag is not None else analyze_arrays(res, window, label="(in memory)")
    except BagError as exc:
        return _fail(str(exc), 1)
    print(format_report(r))
    if a.plots and bag is not None:
        from stepper_sim.plots import write_plots

        for f in write_plots(bag, a.plots):
            print(f"plot: {f}")
    if bag is not None:
        print(f"bag: {bag}  (stepper info {bag}; stepper analyze {bag} --plots DIR; stepper replay {bag})")
    return 0


def cmd_analyze(a) -> int:
    from stepper_sim.analysis import BagError, analyze, format_report

    try:
        r = analyze(a.bag, tuple(a.window), a.period)
        files = []
        if a.plots:
            from stepper_sim.plots import write_plots

            files = write_plots(a.bag, a.plots)
    except BagError as exc:
        return _fail(str(exc), 1)
    if a.json:
        r["plots"] = [str(f) for f in files]
        print(json.dumps(r, indent=2))
    else:
        print(format_report(r))
        for f in files:
            print(f"plot: {f}")
    return 0


def cmd_info(a) -> int:
    from stepper_sim.analysis import BagError, bag_info, format_info

    try:
        info = bag_info(a.bag)
    except BagError as exc:
        return _fail(str(exc), 1)
    print(json.dumps(info, indent=2) if a.json else format_info(info))
    return 0


def cmd_replay(a) -> int:
    import subprocess

    from stepper_sim.analysis import BagError, _reader
    from stepper_sim.launcher import node_command, ros_env

    try:
        _reader(a.bag).close()
    except BagError as exc:
        return _fail(str(exc), 1)
    env = ros_env(int(a.domain_id) if a.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0")),
                  localhost_only=not a.network)
    cmd = node_command("bag_player") + ["--ros-args", "-p", f"bag_path:={a.bag}", "-p", f"rate:={float(a.rate)}",
                                        "-p", f"start_s:={float(a.start)}", "-p", f"end_s:={float(a.end or 0.0)}",
                                        "-p", f"wait_for_subscribers:={a.wait_for_subscribers}"]
    if a.topics:
        cmd += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in a.topics) + "]"]
    proc = subprocess.Popen(cmd, env=env)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(2)
        proc.wait(10)
        return 130


def cmd_bag_repair(a) -> int:
    from stepper_sim.bag import repair

    try:
        counts = repair(a.bag, a.out)
    except (OSError, ValueError) as exc:
        return _fail(str(exc), 1)
    out = a.out or Path(a.bag).with_name(Path(a.bag).name + "_repaired")
    print(f"repaired bag: {out}")
    for topic, n in counts.items():
        print(f"  {topic:32s} {n:8d}")
    return 0


def cmd_compare(a) -> int:
    from stepper_sim.compare import compare

    try:
        compare(Path(a.out), mode=a.mode, duration=a.duration, motor=a.motor, jobs=a.jobs, bags=a.bags)
    except Exception as exc:  # a failed run is reported, not a traceback
        from stepper_sim.launcher import RunError

        if isinstance(exc, RunError):
            return _fail(str(exc), 1)
        raise
    return 0


def cmd_sweep(a) -> int:
    from stepper_sim.compare import sweep
    from stepper_sim.config import ConfigError

    try:
        sweep(a.config, a.motor, a.set, a.duration, Path(a.out), bags=not a.no_bag, jobs=a.jobs)
    except ConfigError as exc:
        return _fail(str(exc), 2)
    return 0


def cmd_bench(a) -> int:
    from stepper_sim.compare import bench

    bench(a.config, a.motor, a.duration, a.modes)
    return 0


def _add_run_args(r):
    r.add_argument("--motor", default=str(DEFAULT_MOTOR), help="plant parameter file (default %(default)s)")
    r.add_argument("--duration", type=float, default=36.0, help="simulated seconds (default %(default)s)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stepper", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the graph and record a bag")
    r.add_argument("--config", required=True, help="controller set, e.g. config/pi_baseline.yaml")
    _add_run_args(r)
    r.add_argument("--bag", help="bag folder to write (default bags/<set>_<duration>s)")
    r.add_argument("--mode", choices=MODES, default="processes",
                   help="processes: one OS process per node (default); composed: every node in one "
                        "process, real DDS; engine: the blocks in lockstep, no DDS")
    r.add_argument("--no-bag", action="store_true", help="engine mode only: no bag, figures from memory")
    r.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    r.add_argument("--no-compress", action="store_true", help="write the MCAP file without zstd chunks")
    r.add_argument("--plots", metavar="DIR", help="also write the paper's figures as PNG into DIR")
    r.add_argument("--stall-timeout", type=float, default=30.0,
                   help="wall seconds without progress before the run is stopped (default %(default)s)")
    r.add_argument("--input-timeout", type=float, default=10.0,
                   help="wall seconds the plant waits for a step's voltages before it stops the run "
                        "naming the missing topic (default %(default)s)")
    r.add_argument("--network", action="store_true",
                   help="let DDS discovery leave this machine (default: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)")
    r.set_defaults(func=cmd_run)
    an = sub.add_parser("analyze", help="RMS of e_theta (21), per-trial RMS, current errors, from a bag")
    an.add_argument("bag")
    an.add_argument("--window", type=float, nargs=2, default=[32.0, 36.0], metavar=("T0", "T1"))
    an.add_argument("--period", type=float, default=None, help="trial length T* [s] (default: the bag's)")
    an.add_argument("--plots", metavar="DIR", help="write the paper's figures as PNG into DIR")
    an.add_argument("--json", action="store_true", help="print the figures as JSON")
    an.set_defaults(func=cmd_analyze)
    i = sub.add_parser("info", help="topics, types, counts, duration, controller set and parameters of a bag")
    i.add_argument("bag")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)
    rp = sub.add_parser("replay", help="publish a bag's messages on their topics, /clock included")
    rp.add_argument("bag")
    rp.add_argument("--rate", type=float, default=1.0, help="times real time; 0: as fast as possible")
    rp.add_argument("--topics", nargs="+", help="only these topics")
    rp.add_argument("--start", type=float, default=0.0, help="first recorded second to play")
    rp.add_argument("--end", type=float, default=None, help="last recorded second to play")
    rp.add_argument("--wait-for-subscribers", type=int, default=0, help="subscribers per topic to wait for")
    rp.add_argument("--domain-id", help="ROS_DOMAIN_ID to play on (default: this shell's)")
    rp.add_argument("--network", action="store_true",
                    help="let DDS discovery leave this machine (default: LOCALHOST only)")
    rp.set_defaults(func=cmd_replay)
    bg = sub.add_parser("bag", help="bag tools")
    bsub = bg.add_subparsers(dest="bag_command", required=True)
    rep = bsub.add_parser("repair", help="recover every complete chunk of a bag whose recorder died")
    rep.add_argument("bag")
    rep.add_argument("--out", help="repaired bag folder (default BAG_repaired)")
    rep.set_defaults(func=cmd_bag_repair)
    cp = sub.add_parser("compare", help="the paper's sets for 36 s each: Tables II and III, report.md")
    cp.add_argument("--out", default="out/compare", help="report folder (default %(default)s)")
    cp.add_argument("--mode", choices=MODES, default="engine")
    cp.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    cp.add_argument("--bags", action="store_true",
                    help="record a bag per set under OUT/bags (engine mode records none by default: "
                         "the compiled kernel then runs each set in well under a second)")
    _add_run_args(cp)
    cp.set_defaults(func=cmd_compare)
    sw = sub.add_parser("sweep", help="a grid of parameter values in engine mode on all cores")
    sw.add_argument("--config", required=True)
    sw.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=V1,V2,...")
    sw.add_argument("--out", default="out/sweep")
    sw.add_argument("--no-bag", action="store_true")
    sw.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    _add_run_args(sw)
    sw.set_defaults(func=cmd_sweep)
    b = sub.add_parser("bench", help="wall time and real-time factor of each mode (a benchmark)")
    b.add_argument("--config", default="config/adaptive_learning_n15.yaml")
    b.add_argument("--modes", nargs="+", default=["engine-no-bag", "engine", "composed", "processes"])
    _add_run_args(b)
    b.set_defaults(func=cmd_bench)
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
