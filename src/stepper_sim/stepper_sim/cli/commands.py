"""What each ``stepper`` subcommand does, given its parsed arguments.

Each function returns the exit status; the errors of :mod:`stepper_sim.errors`
propagate to :mod:`stepper_sim.cli.entry`, which prints them in one line and maps
them to exit codes. The runners (the blocks; numba and scipy where the
ahead-of-time module does not serve them) are imported by the commands that
run something, so that the bag commands start without them.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from stepper_interfaces import contract as c
from stepper_interfaces.contract import SAMPLE_TIME_S

from ..analysis.metrics import analyze
from ..analysis.plots import Trace, write_plots
from ..analysis.report import format_info, format_report
from ..bags.reader import bag_changes, bag_end_s, bag_info, open_bag
from ..bags.repair import repair
from ..errors import BagError, writing
from ..graph import MODES
from ..graph.launcher import node_command, ros_env
from ..specs import RunSpec, StudySpec, fresh_bag
from ..studies.progress import Progress
from .args import add_cluster_args, add_placement, add_run_args, count, domain_id, positives, seed

__all__ = [
    "PARSERS",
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


def add_plant(sub):
    """The parser of ``stepper plant`` and its ``check``."""
    pl = sub.add_parser("plant", help="plant parameter files")
    psub = pl.add_subparsers(dest="plant_command", required=True)
    chk = psub.add_parser(
        "check", help="validate a motor file and print what its values imply, with warnings"
    )
    chk.add_argument("--motor", required=True, help="the plant parameter file to check")
    chk.add_argument(
        "--config",
        help="a controller set: also its speed loop against its filter, and the reference's "
        "peak speed and current against the drive",
    )
    chk.add_argument(
        "--rated-current",
        type=float,
        metavar="A",
        help="the datasheet's rated phase current [A] (default: trip_current_A / 2, said so)",
    )
    chk.set_defaults(func=plant_check)


def plant_check(a) -> int:
    """``stepper plant check``: the figures a motor file implies, and its warnings."""
    from ..config import load_param_file, load_run
    from ..studies.plantcheck import MOTOR_CONSTANTS, check_plant, format_check, given_values

    plant = load_param_file(a.motor, (c.PLANT,)).get(c.PLANT)
    if plant is None:
        raise UsageError(f"{a.motor}: no section for {c.PLANT}")
    given = given_values(a.motor)
    missing = [k for k in MOTOR_CONSTANTS if k not in given]
    if missing:
        raise UsageError(
            f"{a.motor}: the motor's own constants are missing ({', '.join(missing)}): a motor "
            "file gives them from its datasheet (docs/howto/your-motor.md)"
        )
    ctrl = load_run(a.config, a.motor) if a.config else None
    if a.rated_current is not None:
        if not 0.0 < a.rated_current <= plant["trip_current_A"] * 10:
            raise UsageError(
                f"--rated-current {a.rated_current:g}: must be in (0, 10 x trip_current_A = "
                f"{plant['trip_current_A'] * 10:g}] A"
            )
        rated, note = a.rated_current, f"rated current {a.rated_current:g} A, --rated-current"
    else:
        rated = plant["trip_current_A"] / 2.0
        note = f"rated current {rated:g} A = trip_current_A / 2; give --rated-current"
    rows, warnings = check_plant(plant, rated, ctrl)
    print(format_check(rows, warnings, a.motor, note + (f"; set {a.config}" if a.config else "")))
    defaults = sorted(set(plant) - given)
    if defaults:
        print(
            f"from the default plant (not in {a.motor}): {len(defaults)} values, "
            + ", ".join(defaults)
        )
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


def add_compare(sub):
    """The parser of ``stepper compare``."""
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
    add_cluster_args(cp)
    cp.add_argument(
        "--bags",
        action="store_true",
        help="record a bag per set under OUT/bags (engine mode records none by default: "
        "the compiled kernel then runs each set in well under a second)",
    )
    add_run_args(cp)
    cp.set_defaults(func=compare_sets)


def compare_sets(a) -> int:
    """``stepper compare``: the paper's sets, Tables II and III."""
    from ..studies.compare import compare

    with writing("the study's outputs", a.out):
        compare(study_spec(a), bags=a.bags)
    return 0


def add_robustness(sub):
    """The parser of ``stepper robustness``."""
    rb = sub.add_parser(
        "robustness",
        help="controller sets on perturbed plants (+/-30 %% cases or drawn variants), "
        "controllers unchanged",
    )
    rb.add_argument(
        "--out", help="report folder (default out/robustness, with --boundary out/envelope)"
    )
    rb.add_argument(
        "--filter-map",
        action="store_true",
        help="map every set over load-mass factors 0.25-2 and speed-filter cut-offs 20-160 Hz "
        "(trip, RMS e_theta, RMS e_iq), and choose the cut-off of the widest passing load "
        "range: OUT/filter_map.md|csv|json|png",
    )
    rb.add_argument(
        "--loads",
        type=positives,
        metavar="F1,F2,...",
        help="with --filter-map: the load-mass factors of the map, 1 among them (default "
        "0.25,0.35,0.5,0.7,1,1.4,2)",
    )
    rb.add_argument(
        "--cutoffs",
        type=positives,
        metavar="HZ1,HZ2,...",
        help="with --filter-map: the speed filter's cut-offs [Hz] (default "
        "20,25,30,35,40,50,60,80,100,120,160)",
    )
    rb.add_argument(
        "--boundary",
        action="store_true",
        help="find, for every set and uncertain plant parameter, the factors below and above "
        "nominal where the set first trips and where its RMS first exceeds 2x nominal "
        "(bisection on a log scale in [0.1, 10] to 2 %%): OUT/envelope.md|csv|json|png",
    )
    rb.add_argument(
        "--variants",
        metavar="FILE.yaml",
        help="draw the plants from the distributions of FILE (e.g. "
        "config/robustness/uniform_30.yaml) instead of the 23 default cases",
    )
    rb.add_argument("--samples", type=count, help="plants to draw (default: the variants file's)")
    rb.add_argument("--seed", type=seed, help="seed of the draw (default: the variants file's)")
    rb.add_argument(
        "--config",
        action="append",
        metavar="SET.yaml",
        help="controller set to study, repeatable (default: the paper's sets and the PI baseline)",
    )
    add_cluster_args(rb)
    rb.add_argument(
        "--resume", action="store_true", help="skip the cases already in OUT/points.jsonl"
    )
    add_run_args(rb)
    rb.set_defaults(func=robustness_study)


def robustness_study(a) -> int:
    """``stepper robustness``: controller sets on perturbed plants; 1 if a case failed."""
    if a.variants is None and (a.samples is not None or a.seed is not None):
        raise UsageError("--samples and --seed need --variants (the default cases are fixed)")
    if a.filter_map and (a.variants is not None or a.boundary):
        raise UsageError("--filter-map runs its own grid: no --variants, no --boundary")
    if not a.filter_map and (a.loads or a.cutoffs):
        raise UsageError("--loads and --cutoffs set the grid of --filter-map")
    if a.loads and 1.0 not in a.loads:
        raise UsageError(
            f"--loads {','.join(f'{x:g}' for x in a.loads)}: the map needs the nominal load, 1"
        )
    if a.boundary and a.variants is not None:
        raise UsageError("--boundary searches each parameter alone: no --variants")
    kind = "filter_map" if a.filter_map else "envelope" if a.boundary else "robustness"
    a.out = a.out or f"out/{kind}"
    with writing("the study's outputs", a.out):
        if a.filter_map:
            from ..studies.filtermap import filter_map

            grid = {"loads": a.loads, "cutoffs": a.cutoffs}
            filter_map(study_spec(a), configs=a.config, **{k: v for k, v in grid.items() if v})
            return 0
        if a.boundary:
            from ..studies.envelope import envelope

            envelope(study_spec(a), configs=a.config)
            return 0
        from ..studies.robustness import Variants, robustness

        variants = Variants(a.variants, a.samples, a.seed) if a.variants else None
        doc = robustness(study_spec(a), configs=a.config, variants=variants)
    return 0 if doc["passed"] else 1


def add_tune(sub):
    """The parser of ``stepper tune``."""
    tu = sub.add_parser(
        "tune",
        help="search a set's gains for ones that hold over an envelope of plants (Optuna, "
        "on Dask; the study kept in a database)",
    )
    tu.add_argument("--config", required=True, help="the controller set whose gains to tune")
    tu.add_argument(
        "--trials", type=count, default=200, help="trials in all (default %(default)s)"
    )
    tu.add_argument("--out", default=None, help="output folder (default out/tune_<set>)")
    tu.add_argument(
        "--space",
        metavar="SPACE.yaml",
        help="change the search space: node.param: [low, high] narrows or adds a range, "
        "node.param: value fixes it (default: the set's gains, learning rates, beta and the "
        "filter's cut-off, each its value /10 to x10 within its spec)",
    )
    tu.add_argument(
        "--envelope",
        metavar="VARIANTS.yaml",
        help="the plants, a variants file as stepper robustness takes (default: nominal, the "
        "8 corners of +/-30 %% on R, K_m and the load masses, and the load masses x0.5, x2)",
    )
    tu.add_argument(
        "--storage",
        help="the study's database, any SQLAlchemy URL Optuna takes (default "
        "sqlite:///OUT/study.db)",
    )
    tu.add_argument(
        "--objective",
        choices=("both", "theta"),
        default="both",
        help="both: the worst RMS of e_theta and of e_iq, minimised together (a Pareto "
        "front); theta: e_theta alone, e_iq bounded by --max-e-iq (default %(default)s)",
    )
    tu.add_argument(
        "--max-e-iq",
        type=float,
        default=None,
        metavar="A",
        help="a bound on the worst RMS of e_iq [A], a constraint of every trial (default: "
        "none with --objective both, 0.5 with --objective theta)",
    )
    tu.add_argument(
        "--max-e-theta",
        type=float,
        default=None,
        metavar="RAD",
        help="a bound on the worst RMS of e_theta [rad] over the envelope, a constraint of "
        "every trial (default: 10 x the set's own RMS e_theta on the nominal plant, or 5 %% "
        "of the reference's amplitude where the set's own values do not run there)",
    )
    tu.add_argument("--resume", action="store_true", help="go on with the study in --storage")
    tu.add_argument(
        "--seed", type=seed, help="seed of the sampler (default: none, not repeatable)"
    )
    add_cluster_args(tu)
    add_run_args(tu)
    tu.set_defaults(func=tune_study)


def tune_study(a) -> int:
    """``stepper tune``: the study, ``OUT/tuned.yaml`` and its report."""
    from ..studies.tune import setup_from, tune

    if a.max_e_iq is not None and not 0.0 < a.max_e_iq < 1e3:
        raise UsageError(f"--max-e-iq {a.max_e_iq:g}: must be a current in (0, 1000) A")
    if a.max_e_theta is not None and not 0.0 < a.max_e_theta < 1e3:
        raise UsageError(f"--max-e-theta {a.max_e_theta:g}: must be an angle in (0, 1000) rad")
    a.out = a.out or f"out/tune_{Path(a.config).stem}"
    setup = setup_from(
        study_spec(a),
        a.config,
        a.trials,
        a.space,
        a.envelope,
        a.storage,
        a.seed,
        a.objective,
        a.max_e_iq,
        a.max_e_theta,
    )
    with writing("the study's outputs", a.out):
        summary = tune(setup, resume=a.resume)
    values = ", ".join(f"{v:.4g}" for v in summary["values"])
    print(f"chosen: trial {summary['trial']} ({values}); files: {', '.join(summary['files'])}")
    return 0


def add_sweep(sub):
    """The parser of ``stepper sweep``."""
    sw = sub.add_parser(
        "sweep", help="a grid of parameter values in engine mode, on a Dask cluster"
    )
    sw.add_argument("--config", required=True, help="the controller set every point starts from")
    sw.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=V1,V2,...",
        help="a parameter and its values (YAML), repeatable: the grid is every combination; "
        "NODE.A+NODE.B=V1,V2,... gives both parameters each value together",
    )
    sw.add_argument(
        "--out", default="out/sweep", help="folder of the results and bags (default %(default)s)"
    )
    sw.add_argument(
        "--no-bag", action="store_true", help="record no bag (default: OUT/pointNNN per point)"
    )
    add_cluster_args(sw)
    sw.add_argument(
        "--resume", action="store_true", help="skip the points already in OUT/points.jsonl"
    )
    add_run_args(sw)
    sw.set_defaults(func=sweep_grid)


def sweep_grid(a) -> int:
    """``stepper sweep``: a grid of parameter values; 1 if a point failed."""
    from ..studies.sweep import sweep

    with writing("the study's outputs", a.out):
        res = sweep(study_spec(a), a.config, a.set, bags=not a.no_bag)
    return 1 if any("error" in r for r in res.values()) else 0


def add_bench(sub):
    """The parser of ``stepper bench``."""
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
        type=count,
        default=1,
        help="runs of each mode, each graph run followed by its ring run: medians and the "
        "range of the ratios (default %(default)s)",
    )
    add_placement(b, "CPU placement of processes mode and its ring, as for stepper run")
    add_run_args(b)
    b.set_defaults(func=bench_modes)


def bench_modes(a) -> int:
    """``stepper bench``: wall time of each mode."""
    from ..studies.bench import bench

    spec = RunSpec(a.config, a.motor, a.duration, cpu_placement=a.cpu_placement)
    bench(spec, a.modes, floor=a.floor, repeat=a.repeat)
    return 0


def add_doctor(sub):
    """The parser of ``stepper doctor``."""
    d = sub.add_parser(
        "doctor",
        help="what this machine will run: compiled or plain, the ahead-of-time module and its "
        "laws, forked or console-script nodes, CPU placement, DDS environment, cache folder",
    )
    d.set_defaults(func=doctor)


def doctor(a) -> int:
    from .doctor import report

    for line in report():
        print(line)
    return 0


PARSERS = (
    add_run,
    add_analyze,
    add_info,
    add_replay,
    add_bag,
    add_plant,
    add_compare,
    add_robustness,
    add_sweep,
    add_tune,
    add_bench,
    add_doctor,
)
"""The parser of every subcommand, in the order of ``stepper --help``."""
