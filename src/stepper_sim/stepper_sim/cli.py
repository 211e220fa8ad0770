"""``stepper``: run the graph, analyse bags.

    stepper run --config config/pi_baseline.yaml --duration 36 --bag bags/NAME
    stepper analyze BAG [--window 32 36] [--json]
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from stepper_interfaces import contract as c

DEFAULT_MOTOR = Path("config/motor.yaml")


def _fail(text: str, status: int = 1) -> int:
    print(f"stepper: error: {text}", file=sys.stderr)
    return status


def cmd_run(a) -> int:
    from stepper_sim.analysis import BagError, analyze, format_report
    from stepper_sim.config import ConfigError, load_run
    from stepper_sim.launcher import RunError, run_graph

    try:
        params = load_run(a.config, a.motor)
    except ConfigError as exc:
        return _fail(str(exc), 2)
    bag = Path(a.bag)
    if bag.exists():
        if not a.overwrite:
            return _fail(f"{bag} exists already (use --overwrite to replace it)", 2)
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    files = {c.PLANT: Path(a.motor)}
    files.update({n: Path(a.config) for n in c.CONTROL_NODES})
    run_info = {
        "stepper.command": " ".join(sys.argv),
        "stepper.controller_set": Path(a.config).stem,
        "stepper.params": json.dumps(params),
        "stepper.file." + Path(a.config).name: Path(a.config).read_text(),
        "stepper.file." + Path(a.motor).name: Path(a.motor).read_text(),
    }
    print(f"stepper run: {Path(a.config).stem}, {a.duration:g} s simulated, bag {bag}", flush=True)
    try:
        summary = run_graph(files, bag, a.duration, run_info=run_info, compress=not a.no_compress,
                            stall_timeout_s=a.stall_timeout,
                            progress=lambda s: print(s, flush=True))
    except RunError as exc:
        return _fail(str(exc), 1)
    except KeyboardInterrupt:
        print("stepper run: interrupted; every node stopped, bag closed", file=sys.stderr)
        return 130
    print(f"done: {a.duration:g} s simulated in {summary['wall_s']:.1f} s wall "
          f"(real-time factor {summary['real_time_factor']:.2f}), ROS_DOMAIN_ID {summary['domain_id']}")
    print(summary["recorder"])
    if a.duration >= 36.0:
        try:
            print(format_report(analyze(bag)))
        except BagError as exc:
            return _fail(str(exc), 1)
    return 0


def cmd_analyze(a) -> int:
    from stepper_sim.analysis import BagError, analyze, format_report

    try:
        r = analyze(a.bag, tuple(a.window), a.period)
    except BagError as exc:
        return _fail(str(exc), 1)
    print(json.dumps(r, indent=2) if a.json else format_report(r))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stepper", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the node graph as processes and record a bag")
    r.add_argument("--config", required=True, help="controller set, e.g. config/pi_baseline.yaml")
    r.add_argument("--motor", default=str(DEFAULT_MOTOR), help="plant parameter file (default %(default)s)")
    r.add_argument("--duration", type=float, default=36.0, help="simulated seconds (default %(default)s)")
    r.add_argument("--bag", required=True, help="bag folder to write, e.g. bags/NAME")
    r.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    r.add_argument("--no-compress", action="store_true", help="write the MCAP file without zstd chunks")
    r.add_argument("--stall-timeout", type=float, default=30.0,
                   help="wall seconds without progress before the run is stopped (default %(default)s)")
    r.set_defaults(func=cmd_run)
    an = sub.add_parser("analyze", help="RMS of e_theta (21), per-trial RMS, current errors, from a bag")
    an.add_argument("bag")
    an.add_argument("--window", type=float, nargs=2, default=[32.0, 36.0], metavar=("T0", "T1"))
    an.add_argument("--period", type=float, default=None, help="trial length T* [s] (default 4)")
    an.add_argument("--json", action="store_true", help="print the figures as JSON")
    an.set_defaults(func=cmd_analyze)
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
