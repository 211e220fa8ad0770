"""``stepper``: run the graph, record, replay, analyse and compare.

  stepper run --config config/adaptive_learning_n15.yaml --duration 36 [--mode engine]
  stepper analyze BAG [--window 32 36] [--plots DIR] [--json]
  stepper info BAG
  stepper replay BAG [--rate R] [--topics T ...] [--start S] [--end E]
  stepper bag repair BAG
  stepper compare [--out DIR]
  stepper robustness [--variants FILE.yaml] [--scheduler tcp://HOST:PORT]
  stepper sweep --config BASE.yaml --set position_controller.mu_q=0.5,1,2
  stepper bench

`stepper COMMAND --help` describes each command's options.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
from pathlib import Path

from . import commands
from .errors import (
    TRIP_EXIT,
    BagError,
    ConfigError,
    Interrupted,
    ParameterError,
    RunError,
    TripError,
)
from .graph import MODES

DEFAULT_MOTOR = Path("config/motor.yaml")


EXIT_CODES = """exit status:
  0    done
  1    the run, or a point of a study, failed (a node died, a stall, a bad bag)
  2    bad input (an option, a parameter file, a variants file), nothing started
  3    the drive tripped (overcurrent, overspeed, a non-finite state)
  130  interrupted by Ctrl-C (143 SIGTERM, 129 SIGHUP): every child stopped, bag closed"""


def _fail(text: str, status: int = 1) -> int:
    """The error in one line on stderr; results stay on stdout."""
    print("stepper: error: " + " ".join(str(text).split()), file=sys.stderr)
    return status


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("stepper_sim")
    except PackageNotFoundError:
        return "unknown"


class _Version(argparse.Action):
    """``--version``, looked up only when asked for (importlib.metadata: 50 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"stepper {_version()}")  # on stdout, as argparse's own version action
        parser.exit()


MAX_DURATION_S = 1e6
"""The longest run [s]: the plant's ``duration_s`` range."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line on stderr (exit status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _duration(text: str) -> float:
    """A simulated duration [s]: finite, positive, at most :data:`MAX_DURATION_S`."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and 0.0 < value <= MAX_DURATION_S):
        raise argparse.ArgumentTypeError(f"{text!r}: must be in (0, {MAX_DURATION_S:g}] s")
    return value


def _int_in(lo: int, hi: int | None = None):
    """An argparse type: an integer in lo..hi (no upper bound if ``hi`` is None)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < lo or (hi is not None and value > hi):
            rule = f"in {lo}..{hi}" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"{value}: must be {rule}")
        return value

    return parse


_domain_id = _int_in(0, 232)
"""A ROS_DOMAIN_ID."""
_count = _int_in(1, 100000)
"""A count of workers or of plants."""
_seed = _int_in(0)
"""A seed of numpy's generator."""


def _add_placement(parser, text: str):
    """``--cpu-placement`` (:data:`~stepper_sim.graph.launcher.PLACEMENTS`) with help ``text``."""
    from .graph.launcher import PLACEMENTS

    parser.add_argument(
        "--cpu-placement",
        choices=PLACEMENTS,
        default=PLACEMENTS[0],
        help=text + " (default %(default)s)",
    )


def _scheduler(text: str) -> str:
    """A Dask scheduler address, tcp://HOST:PORT."""
    host, _, port = text.removeprefix("tcp://").rpartition(":")
    if not text.startswith("tcp://") or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: expected tcp://HOST:PORT")
    return text


def _add_cluster_args(p):
    p.add_argument(
        "--jobs",
        type=_count,
        default=None,
        help="worker processes of the local Dask cluster (default: every core, "
        f"{os.cpu_count()} here)",
    )
    p.add_argument(
        "--scheduler",
        type=_scheduler,
        metavar="tcp://HOST:PORT",
        help="run on this existing Dask cluster instead of a local one (its workers need "
        "stepper installed and the same paths)",
    )


def _add_run_args(r):
    r.add_argument(
        "--motor", default=str(DEFAULT_MOTOR), help="plant parameter file (default %(default)s)"
    )
    r.add_argument(
        "--duration",
        type=_duration,
        default=36.0,
        help=f"simulated seconds, in (0, {MAX_DURATION_S:g}] (default %(default)s)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand and option."""
    p = _Parser(
        prog="stepper",
        description=__doc__,
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action=_Version, help="show the version and exit")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="run the graph and record a bag")
    r.add_argument("--config", required=True, help="controller set, e.g. config/pi_baseline.yaml")
    _add_run_args(r)
    r.add_argument("--bag", help="bag folder to write (default bags/<set>_<duration>s)")
    r.add_argument(
        "--mode",
        choices=MODES,
        default="processes",
        help="processes: one OS process per node (default); composed: every node in one "
        "process, real DDS; engine: the blocks in lockstep, no DDS",
    )
    r.add_argument(
        "--no-bag", action="store_true", help="engine mode only: no bag, figures from memory"
    )
    r.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    r.add_argument(
        "--no-compress", action="store_true", help="write the MCAP file without zstd chunks"
    )
    r.add_argument("--plots", metavar="DIR", help="also write the paper's figures as PNG into DIR")
    r.add_argument(
        "--stall-timeout",
        type=float,
        default=30.0,
        help="wall seconds without progress before the run is stopped (default %(default)s)",
    )
    r.add_argument(
        "--input-timeout",
        type=float,
        default=10.0,
        help="wall seconds the plant waits for a step's voltages before it stops the run "
        "naming the missing topic (default %(default)s)",
    )
    r.add_argument(
        "--network",
        action="store_true",
        help="let DDS discovery leave this machine (default: "
        "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)",
    )
    _add_placement(
        r,
        "processes mode: 'split' runs the four nodes of the loop on one CPU and the recorder "
        "on another, all under SCHED_BATCH and at one address layout (about half the wall "
        "time on a 2-core VM), 'none' leaves it to the OS",
    )
    r.set_defaults(func=commands.run)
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
    an.set_defaults(func=commands.analyze_bag)
    i = sub.add_parser(
        "info", help="topics, types, counts, duration, controller set and parameters of a bag"
    )
    i.add_argument("bag", help="the bag folder")
    i.add_argument("--json", action="store_true", help="print it as JSON")
    i.set_defaults(func=commands.info)
    rp = sub.add_parser("replay", help="publish a bag's messages on their topics, /clock included")
    rp.add_argument("bag", help="the bag folder")
    rp.add_argument(
        "--rate", type=float, default=1.0, help="times real time; 0: as fast as possible"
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
        "--domain-id", type=_domain_id, help="ROS_DOMAIN_ID to play on (default: this shell's)"
    )
    rp.add_argument(
        "--network",
        action="store_true",
        help="let DDS discovery leave this machine (default: LOCALHOST only)",
    )
    rp.set_defaults(func=commands.replay)
    bg = sub.add_parser("bag", help="bag tools")
    bsub = bg.add_subparsers(dest="bag_command", required=True)
    rep = bsub.add_parser(
        "repair", help="recover every complete chunk of a bag whose recorder died"
    )
    rep.add_argument("bag", help="the bag folder whose recorder died")
    rep.add_argument("--out", help="repaired bag folder (default BAG_repaired)")
    rep.set_defaults(func=commands.bag_repair)
    cp = sub.add_parser(
        "compare", help="the paper's sets for 36 s each: Tables II and III, report.md"
    )
    cp.add_argument("--out", default="out/compare", help="report folder (default %(default)s)")
    cp.add_argument(
        "--mode",
        choices=MODES,
        default="engine",
        help="mode of every run (default %(default)s; the graph modes run one set at a time)",
    )
    _add_cluster_args(cp)
    cp.add_argument(
        "--bags",
        action="store_true",
        help="record a bag per set under OUT/bags (engine mode records none by default: "
        "the compiled kernel then runs each set in well under a second)",
    )
    _add_run_args(cp)
    cp.set_defaults(func=commands.compare_sets)
    rb = sub.add_parser(
        "robustness",
        help="controller sets on perturbed plants (+/-30 %% cases or drawn variants), "
        "controllers unchanged",
    )
    rb.add_argument("--out", default="out/robustness", help="report folder (default %(default)s)")
    rb.add_argument(
        "--variants",
        metavar="FILE.yaml",
        help="draw the plants from the distributions of FILE (e.g. "
        "config/robustness/uniform_30.yaml) instead of the 23 default cases",
    )
    rb.add_argument("--samples", type=_count, help="plants to draw (default: the variants file's)")
    rb.add_argument("--seed", type=_seed, help="seed of the draw (default: the variants file's)")
    rb.add_argument(
        "--config",
        action="append",
        metavar="SET.yaml",
        help="controller set to study, repeatable (default: the paper's sets and the PI baseline)",
    )
    _add_cluster_args(rb)
    rb.add_argument(
        "--resume", action="store_true", help="skip the cases already in OUT/points.jsonl"
    )
    _add_run_args(rb)
    rb.set_defaults(func=commands.robustness_study)
    sw = sub.add_parser(
        "sweep", help="a grid of parameter values in engine mode, on a Dask cluster"
    )
    sw.add_argument("--config", required=True, help="the controller set every point starts from")
    sw.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=V1,V2,...",
        help="a parameter and its values (YAML), repeatable: the grid is every combination",
    )
    sw.add_argument(
        "--out", default="out/sweep", help="folder of the results and bags (default %(default)s)"
    )
    sw.add_argument(
        "--no-bag", action="store_true", help="record no bag (default: OUT/pointNNN per point)"
    )
    _add_cluster_args(sw)
    sw.add_argument(
        "--resume", action="store_true", help="skip the points already in OUT/points.jsonl"
    )
    _add_run_args(sw)
    sw.set_defaults(func=commands.sweep_grid)
    b = sub.add_parser("bench", help="wall time and real-time factor of each mode (a benchmark)")
    b.add_argument(
        "--config",
        default="config/adaptive_learning_n15.yaml",
        help="controller set (default %(default)s)",
    )
    b.add_argument(
        "--modes",
        nargs="+",
        default=["engine-no-bag", "engine", "processes", "composed"],
        help="modes to time (default: %(default)s)",
    )
    b.add_argument(
        "--floor",
        action="store_true",
        help="also time the bare ring of the same topology (same topics, sizes, QoS, "
        "executor; no computation) in each graph mode, and print the ratios",
    )
    b.add_argument(
        "--repeat",
        type=_count,
        default=1,
        help="runs of each mode, each graph run followed by its ring run: medians and the "
        "range of the ratios (default %(default)s)",
    )
    _add_placement(b, "CPU placement of processes mode and its ring, as for stepper run")
    _add_run_args(b)
    b.set_defaults(func=commands.bench_modes)
    for parser in [*sub.choices.values(), *bsub.choices.values()]:
        parser.epilog = EXIT_CODES
        parser.formatter_class = argparse.RawDescriptionHelpFormatter
    return p


def _on_signal(signum, _frame):
    """SIGTERM, SIGHUP: stop like Ctrl-C (children stopped, bag closed), once."""
    for s in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)  # a second one must not cut the clean-up short
    raise Interrupted(signum)


def main(argv=None) -> int:
    """Parse the arguments and run the subcommand; errors in one line on stderr.

    Exit status: :data:`EXIT_CODES`.
    """
    a = build_parser().parse_args(argv)
    for s in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, _on_signal)
    try:
        return a.func(a)
    except (ConfigError, ParameterError, commands.UsageError) as exc:
        return _fail(str(exc), 2)
    except TripError as exc:
        return _fail(str(exc), TRIP_EXIT)
    except (RunError, BagError) as exc:
        return _fail(str(exc), 1)
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"stepper: interrupted by {signal.Signals(signum).name}", file=sys.stderr)
        return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
