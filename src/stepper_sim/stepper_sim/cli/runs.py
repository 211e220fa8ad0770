"""``stepper run``: its parser, the run it describes (its bag folder made ready), and the
run itself with its lines at step 0 and at the end."""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys
from pathlib import Path

from ..analysis.plots import Trace, write_plots
from ..analysis.report import format_report
from ..bags.reader import bag_changes
from ..errors import writing
from ..graph import MODES
from ..specs import RunSpec, fresh_bag
from ..studies.progress import Progress
from .args import UsageError, add_placement, add_run_args, domain_id

__all__ = ["add_run", "bag_for", "run_spec", "attach_lines", "run"]


def _add_live_args(r):
    """The options of ``stepper run`` for a run that is tuned, attached to, watched and
    paced: parameter changes, live view, wall-clock pacing, domain."""
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override one parameter of the files for this run (repeatable; VALUE is "
        "YAML), checked as the files are, in every mode",
    )
    r.add_argument(
        "--set-at",
        nargs=2,
        action="append",
        default=[],
        metavar=("T", "NODE.PARAM=VALUE"),
        help="change a tunable parameter at the first step with t >= T s (repeatable; "
        "VALUE is YAML), in any mode, recorded on /parameter_events",
    )
    r.add_argument(
        "--changes-from",
        metavar="BAG",
        help="apply the parameter changes recorded in BAG at the same steps (a tuned run "
        "replayed exactly, in any mode)",
    )
    r.add_argument(
        "--live",
        metavar="[HOST:]PORT",
        help="graph modes: serve every topic to Foxglove (foxglove-sdk WebSocket, "
        "127.0.0.1 unless a host is named), with the nodes' parameters",
    )
    r.add_argument(
        "--live-rate",
        type=float,
        default=100.0,
        metavar="HZ",
        help="messages a second of each topic in the live view (default %(default)s)",
    )
    r.add_argument(
        "--realtime",
        nargs="?",
        type=float,
        const=1.0,
        default=None,
        metavar="FACTOR",
        help="graph modes: start step k no earlier than t0 + k Ts / FACTOR of wall time "
        "(default FACTOR 1: the 250 us of the paper's DSP) and report each step's lateness "
        "against its deadline",
    )
    r.add_argument(
        "--domain-id",
        type=domain_id,
        help="graph modes: the ROS_DOMAIN_ID of the graph, so that ROS tools can attach "
        "(default: this shell's exported ROS_DOMAIN_ID, else a free one of 1..100; printed "
        "at step 0)",
    )


def add_run(sub):
    """The parser of ``stepper run``."""
    r = sub.add_parser("run", help="run the graph and record a bag")
    r.add_argument("--config", required=True, help="controller set, e.g. config/pi_baseline.yaml")
    add_run_args(r)
    r.add_argument(
        "--bag",
        help="bag folder to write (default bags/<set>_<duration>s_<YYYYmmdd-HHMMSS>: a new "
        "one each run, as ros2 bag record names its bags)",
    )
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
    _add_live_args(r)
    add_placement(
        r,
        "processes mode: 'split' runs the four nodes of the loop on one CPU and the recorder "
        "on another, all under SCHED_BATCH and at one address layout (about half the wall "
        "time on a 2-core VM), 'none' leaves it to the OS",
    )
    r.set_defaults(func=run)


def bag_for(a, name: str) -> Path:
    """The bag folder ``stepper run`` writes: ``--bag``, or a new one for the set ``name``
    (:func:`~stepper_sim.specs.fresh_bag`), so that a run without ``--bag`` never meets
    the bag of an earlier one."""
    return Path(a.bag) if a.bag else fresh_bag(f"{name}_{a.duration:g}s")


def run_spec(a) -> RunSpec:
    """The :class:`~stepper_sim.specs.RunSpec` of ``stepper run``'s arguments; the bag
    folder made ready (an existing one replaced only with ``--overwrite``)."""
    if a.no_bag and a.mode != "engine":
        raise UsageError("--no-bag needs --mode engine (the node graph is always recorded)")
    graph_only = (
        (a.domain_id is not None, "--domain-id"),
        (a.live, "--live"),
        (a.realtime is not None, "--realtime"),
    )
    if a.realtime is not None and not 0.0 < a.realtime <= 100.0:
        raise UsageError(f"--realtime {a.realtime:g}: the factor must be in (0, 100]")
    for given, option in graph_only:
        if given and a.mode == "engine":
            raise UsageError(f"{option} needs a graph mode (--mode processes or composed)")
    if a.live:
        from ..liveview import parse_address

        try:
            parse_address(a.live)
        except ValueError as exc:
            raise UsageError(f"--live {exc}") from None
    if not 0.01 <= a.live_rate <= 4000.0:
        raise UsageError(f"--live-rate {a.live_rate:g}: must be in [0.01, 4000] Hz")
    from ..config import set_at_changes, set_overrides

    domain = a.domain_id
    if domain is None and a.mode != "engine" and os.environ.get("ROS_DOMAIN_ID", "").strip():
        try:  # every ROS tool honours it: so does a run
            domain = domain_id(os.environ["ROS_DOMAIN_ID"].strip())
        except argparse.ArgumentTypeError as exc:
            raise UsageError(f"ROS_DOMAIN_ID of this shell: {exc}") from None
    changes = set_at_changes(a.set_at)
    if a.changes_from:
        recorded = bag_changes(a.changes_from)
        if not recorded:
            print(
                f"stepper run: note: {a.changes_from} holds no parameter change "
                "(its /parameter_events are empty): --changes-from adds none",
                flush=True,
            )
        changes = recorded + changes
    spec = RunSpec(
        a.config,
        a.motor,
        a.duration,
        a.mode,
        overrides=set_overrides(a.set),
        changes=tuple(changes),
        compress=not a.no_compress,
        cpu_placement=a.cpu_placement,
        localhost_only=not a.network,
        stall_timeout_s=a.stall_timeout,
        input_timeout_s=a.input_timeout,
        domain_id=domain,
        live=a.live or "",
        live_rate_hz=a.live_rate,
        realtime=a.realtime or 0.0,
    )
    if a.no_bag:
        return spec
    bag = bag_for(a, spec.name)
    if bag.exists():
        if not a.overwrite:
            raise UsageError(f"{bag} exists already (use --overwrite to replace it)")
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    return spec.but(bag=bag)


def attach_lines(spec: RunSpec, bar):
    """``on_step0`` of a graph run: the ROS_DOMAIN_ID, and the environment another terminal
    needs to attach to the running graph (``ros2 topic echo``, ``ros2 param set``,
    PlotJuggler)."""

    exported = os.environ.get("ROS_DOMAIN_ID", "").strip()

    def on_step0(domain: int):
        whose = " (this shell's ROS_DOMAIN_ID)" if exported == str(domain) else ""
        lines = [
            f"step 0 on ROS_DOMAIN_ID {domain}{whose}; to attach from another terminal "
            "(ros2 topic echo, ros2 param set, PlotJuggler):",
            f"  export ROS_DOMAIN_ID={domain}",
        ]
        if spec.localhost_only:
            lines.append("  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST")
        if spec.live:
            from ..liveview import parse_address

            host, port = parse_address(spec.live)
            lines.append(
                f"live view: ws://{host}:{port} (Foxglove: Open connection, Foxglove WebSocket)"
            )
        bar.write("\n".join(lines))

    return on_step0


def _summary_line(spec: RunSpec, summary: dict) -> str:
    step0 = summary["step0_after_command_s"]
    return (
        f"done: {spec.duration_s:g} s simulated in {summary['wall_s']:.1f} s wall "
        f"(real-time factor {summary['real_time_factor']:.2f})"
        + (f", step 0 at {step0:.2f} s from the command" if step0 is not None else "")
        + (f", ROS_DOMAIN_ID {summary['domain_id']}" if summary["domain_id"] else "")
    )


def run(a) -> int:
    """``stepper run``: one run in any mode, its figures and plots."""
    from ..config import known_value_differences
    from ..graph.modes import execute

    spec = run_spec(a)
    where = f", bag {spec.bag}" if spec.bag else ", no bag"
    print(
        f"stepper run: {spec.name}, {spec.duration_s:g} s simulated, mode {spec.mode}{where}",
        flush=True,
    )
    differ = known_value_differences(spec.params)
    if differ:
        print(
            f"stepper run: note: the set's known motor values differ from {spec.motor}: "
            + "; ".join(differ)
            + ". They are run as the set has them; --set NODE.PARAM=VALUE changes one",
            flush=True,
        )
    trace = Trace(spec.steps) if a.plots else None
    try:
        with Progress(spec.duration_s, desc="stepper run: ") as bar:
            summary, r = execute(
                spec, progress=bar.update_to, trace=trace, on_step0=attach_lines(spec, bar)
            )
    except KeyboardInterrupt as exc:
        print("stepper run: interrupted; every node stopped, bag closed", file=sys.stderr)
        return 128 + getattr(exc, "signum", signal.SIGINT)
    print(_summary_line(spec, summary))
    if summary["recorder"]:
        print(summary["recorder"])
    print(format_report(r))
    if trace is not None:
        with writing("the plots", a.plots):
            for f in write_plots(a.plots, trace, r, spec.name, spec.motor.name):
                print(f"plot: {f}")
    if spec.bag is not None:
        bag = spec.bag
        print(
            f"bag: {bag}  (stepper info {bag}; stepper analyze {bag} --plots DIR; stepper "
            f"replay {bag})"
        )
    return 0
