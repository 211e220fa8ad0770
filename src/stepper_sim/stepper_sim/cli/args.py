"""Argument types and option groups that several ``stepper`` subcommands share.

Each subcommand's parser is written beside its command function (the modules of
:mod:`stepper_sim.cli.commands`' groups); what they have in common lives here.
"""

from __future__ import annotations

import argparse
import math
import os

from stepper_interfaces.contract import DOMAIN_IDS

from ..specs import DEFAULT_MOTOR

__all__ = [
    "UsageError",
    "EXIT_CODES",
    "MAX_DURATION_S",
    "Parser",
    "duration",
    "int_in",
    "domain_id",
    "count",
    "seed",
    "positives",
    "scheduler",
    "add_run_args",
    "add_cluster_args",
    "add_placement",
]

EXIT_CODES = """exit status:
  0    done
  1    the run, or a point of a study, failed (a node died, a stall, a bad bag,
       an output that cannot be written)
  2    bad input (an option, a parameter file, a variants file), nothing started
  3    the drive tripped (overcurrent, overspeed, a non-finite state)
  130  interrupted by Ctrl-C (143 SIGTERM, 129 SIGHUP): every child stopped, bag closed"""


class UsageError(ValueError):
    """A combination of arguments that cannot be used (exit status 2)."""


MAX_DURATION_S = 1e6
"""The longest run [s]: the plant's ``duration_s`` range."""


class Parser(argparse.ArgumentParser):
    """argparse with its errors in one line on stderr (exit status 2), and no abbreviated
    options: ``--set`` must never be taken for ``--set-at``. The subcommands' parsers are
    of this class too (argparse makes them of the parent's)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def duration(text: str) -> float:
    """A simulated duration [s]: finite, positive, at most :data:`MAX_DURATION_S`."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and 0.0 < value <= MAX_DURATION_S):
        raise argparse.ArgumentTypeError(f"{text!r}: must be in (0, {MAX_DURATION_S:g}] s")
    return value


def int_in(lo: int, hi: int | None = None):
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


domain_id = int_in(*DOMAIN_IDS)
"""A ROS_DOMAIN_ID (:data:`stepper_interfaces.contract.DOMAIN_IDS`)."""
count = int_in(1, 100000)
"""A count of workers or of plants."""
seed = int_in(0)
"""A seed of numpy's generator."""


def positives(text: str) -> tuple[float, ...]:
    """A comma-separated list of positive finite numbers, in increasing order, none twice."""
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected numbers separated by commas"
        ) from None
    if not all(math.isfinite(v) and v > 0.0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: every value must be positive and finite")
    if list(values) != sorted(set(values)):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give the values in increasing order, each once"
        )
    return values


def scheduler(text: str) -> str:
    """A Dask scheduler address, tcp://HOST:PORT."""
    host, _, port = text.removeprefix("tcp://").rpartition(":")
    if not text.startswith("tcp://") or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r}: expected tcp://HOST:PORT")
    return text


def add_run_args(r):
    """``--motor`` and ``--duration``: what every run and study has."""
    r.add_argument(
        "--motor", default=str(DEFAULT_MOTOR), help="plant parameter file (default %(default)s)"
    )
    r.add_argument(
        "--duration",
        type=duration,
        default=36.0,
        help=f"simulated seconds, in (0, {MAX_DURATION_S:g}] (default %(default)s)",
    )


def add_cluster_args(p):
    """``--jobs`` and ``--scheduler``: where a study's runs run."""
    p.add_argument(
        "--jobs",
        type=count,
        default=None,
        help="worker processes of the local Dask cluster (default: every core, "
        f"{os.cpu_count()} here)",
    )
    p.add_argument(
        "--scheduler",
        type=scheduler,
        metavar="tcp://HOST:PORT",
        help="run on this existing Dask cluster instead of a local one (its workers need "
        "stepper installed and the same paths)",
    )


def add_placement(parser, text: str):
    """``--cpu-placement`` (:data:`~stepper_sim.graph.launcher.PLACEMENTS`) with help ``text``."""
    from ..graph.launcher import PLACEMENTS

    parser.add_argument(
        "--cpu-placement",
        choices=PLACEMENTS,
        default=PLACEMENTS[0],
        help=text + " (default %(default)s)",
    )
