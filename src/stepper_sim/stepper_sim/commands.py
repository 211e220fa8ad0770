"""What each ``stepper`` subcommand does, given its parsed arguments.

Each function returns the exit status; the errors of :mod:`stepper_sim.errors`
propagate to :mod:`stepper_sim.cli`, which prints them in one line and maps
them to exit codes. The runners (the blocks; numba and scipy where the
ahead-of-time module does not serve them) are imported by the commands that
run something, so that the bag commands start without them.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from stepper_interfaces.contract import SAMPLE_TIME_S

from .analysis.metrics import analyze
from .analysis.plots import Trace, write_plots
from .analysis.report import format_info, format_report
from .bags.reader import bag_end_s, bag_info, open_bag
from .bags.repair import repair
from .errors import BagError
from .graph.launcher import node_command, ros_env
from .progress import Progress
from .specs import RunSpec, StudySpec

__all__ = [
    "UsageError",
    "run",
    "analyze_bag",
    "info",
    "replay",
    "bag_repair",
    "compare_sets",
    "sweep_grid",
    "robustness_study",
    "bench_modes",
]


class UsageError(ValueError):
    """A combination of arguments that cannot be used (exit status 2)."""


def run_spec(a) -> RunSpec:
    """The :class:`~stepper_sim.specs.RunSpec` of ``stepper run``'s arguments; the bag
    folder made ready (an existing one replaced only with ``--overwrite``)."""
    if a.no_bag and a.mode != "engine":
        raise UsageError("--no-bag needs --mode engine (the node graph is always recorded)")
    spec = RunSpec(
        a.config,
        a.motor,
        a.duration,
        a.mode,
        compress=not a.no_compress,
        cpu_placement=a.cpu_placement,
        localhost_only=not a.network,
        stall_timeout_s=a.stall_timeout,
        input_timeout_s=a.input_timeout,
    )
    if a.no_bag:
        return spec
    bag = Path(a.bag or f"bags/{spec.name}_{a.duration:g}s")
    if bag.exists():
        if not a.overwrite:
            raise UsageError(f"{bag} exists already (use --overwrite to replace it)")
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    return spec.but(bag=bag)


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
    from .graph.modes import execute

    spec = run_spec(a)
    where = f", bag {spec.bag}" if spec.bag else ", no bag"
    print(
        f"stepper run: {spec.name}, {spec.duration_s:g} s simulated, mode {spec.mode}{where}",
        flush=True,
    )
    trace = Trace(spec.steps) if a.plots else None
    try:
        with Progress(spec.duration_s, desc="stepper run: ") as bar:
            summary, r = execute(spec, progress=bar.update_to, trace=trace)
    except KeyboardInterrupt as exc:
        print("stepper run: interrupted; every node stopped, bag closed", file=sys.stderr)
        return 128 + getattr(exc, "signum", signal.SIGINT)
    print(_summary_line(spec, summary))
    if summary["recorder"]:
        print(summary["recorder"])
    print(format_report(r))
    if trace is not None:
        for f in write_plots(a.plots, trace, r, spec.name):
            print(f"plot: {f}")
    if spec.bag is not None:
        bag = spec.bag
        print(
            f"bag: {bag}  (stepper info {bag}; stepper analyze {bag} --plots DIR; stepper "
            f"replay {bag})"
        )
    return 0


def analyze_bag(a) -> int:
    """``stepper analyze``: the figures of a bag."""
    trace = Trace(round(bag_end_s(a.bag) / SAMPLE_TIME_S) + 1) if a.plots else None
    window = tuple(a.window) if a.window else None
    r = analyze(a.bag, window, a.period, a.periods, sinks=(trace,) if trace else ())
    files = write_plots(a.plots, trace, r, r["controller_set"]) if a.plots else []
    if a.json:
        r["plots"] = [str(f) for f in files]
        print(json.dumps(r, indent=2))
    else:
        print(format_report(r))
        for f in files:
            print(f"plot: {f}")
    return 0


def info(a) -> int:
    """``stepper info``: what a bag holds."""
    info = bag_info(a.bag)
    print(json.dumps(info, indent=2) if a.json else format_info(info))
    return 0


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


def bag_repair(a) -> int:
    """``stepper bag repair``: recover a bag whose recorder died."""
    try:
        counts = repair(a.bag, a.out)
    except (OSError, ValueError) as exc:
        raise BagError(str(exc)) from None
    out = a.out or Path(a.bag).with_name(Path(a.bag).name + "_repaired")
    print(f"repaired bag: {out}")
    for topic, n in counts.items():
        print(f"  {topic:32s} {n:8d}")
    return 0


def study_spec(a) -> StudySpec:
    """The :class:`~stepper_sim.specs.StudySpec` of a study's arguments."""
    return StudySpec(
        Path(a.out),
        a.motor,
        a.duration,
        getattr(a, "mode", "engine"),
        workers=a.jobs,
        scheduler=a.scheduler,
        resume=getattr(a, "resume", False),
    )


def compare_sets(a) -> int:
    """``stepper compare``: the paper's sets, Tables II and III."""
    from .studies.compare import compare

    compare(study_spec(a), bags=a.bags)
    return 0


def robustness_study(a) -> int:
    """``stepper robustness``: controller sets on perturbed plants; 1 if a case failed."""
    if a.variants is None and (a.samples is not None or a.seed is not None):
        raise UsageError("--samples and --seed need --variants (the default cases are fixed)")
    from .studies.robustness import Variants, robustness

    variants = Variants(a.variants, a.samples, a.seed) if a.variants else None
    doc = robustness(study_spec(a), configs=a.config, variants=variants)
    return 0 if doc["passed"] else 1


def sweep_grid(a) -> int:
    """``stepper sweep``: a grid of parameter values; 1 if a point failed."""
    from .studies.sweep import sweep

    res = sweep(study_spec(a), a.config, a.set, bags=not a.no_bag)
    return 1 if any("error" in r for r in res.values()) else 0


def bench_modes(a) -> int:
    """``stepper bench``: wall time of each mode."""
    from .studies.bench import bench

    spec = RunSpec(a.config, a.motor, a.duration, cpu_placement=a.cpu_placement)
    bench(spec, a.modes, floor=a.floor, repeat=a.repeat)
    return 0
