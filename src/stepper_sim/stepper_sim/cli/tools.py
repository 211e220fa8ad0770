"""The tools' commands: ``stepper bench`` and ``stepper doctor``."""

from __future__ import annotations

from ..specs import RunSpec
from .args import add_placement, add_run_args, count

__all__ = ["add_bench", "bench_modes", "add_doctor", "doctor"]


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
    b.add_argument(
        "--blocks",
        action="store_true",
        help="in place of the modes: each block's cost a step inside the compiled loop (the "
        "plant by its parts, the filter, the controllers and their laws, the loop's own), "
        "for --config, and the whole loop for every paper set",
    )
    add_placement(b, "CPU placement of processes mode and its ring, as for stepper run")
    add_run_args(b)
    b.set_defaults(func=bench_modes)


def bench_modes(a) -> int:
    """``stepper bench``: wall time of each mode."""
    if a.blocks:
        from ..studies.blockbench import print_blocks

        print_blocks(a.config, a.motor)
        return 0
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
    """``stepper doctor``: what this machine runs, a line each."""
    from .doctor import report

    for line in report():
        print(line)
    return 0
