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
import os
import signal
import sys

from ..errors import (
    TRIP_EXIT,
    BagError,
    ConfigError,
    Interrupted,
    ParameterError,
    RunError,
    TripError,
    os_error_reason,
)
from . import commands
from .args import EXIT_CODES, Parser, UsageError

__all__ = ["EXIT_CODES", "build_parser", "main"]


def _fail(text: str, status: int = 1) -> int:
    """The error in one line on stderr; results stay on stdout. Standard output that cannot
    be written (a full disk under a redirection) is pointed at /dev/null first, so that the
    interpreter's last flush does not print a second error."""
    try:
        sys.stdout.flush()
    except OSError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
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


def subparsers(parser):
    """Every subcommand parser under ``parser``, nested ones included."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for p in action.choices.values():
                yield p
                yield from subparsers(p)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand and option: each subcommand's own, written beside
    its command function (:data:`stepper_sim.cli.commands.PARSERS`)."""
    p = Parser(
        prog="stepper",
        description=__doc__.replace("``", ""),  # the docstring is reST; the help is plain text
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action=_Version, help="show the version and exit")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in commands.PARSERS:
        add(sub)
    for parser in subparsers(p):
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
    # Ctrl-C raises KeyboardInterrupt even where SIGINT came ignored (a job a shell without
    # job control started with &, as CI runners do): the run's children stop, its bag closes
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for s in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, _on_signal)
    try:
        return a.func(a)
    except (ConfigError, ParameterError, UsageError) as exc:
        return _fail(str(exc), 2)
    except TripError as exc:
        return _fail(str(exc), TRIP_EXIT)
    except (RunError, BagError) as exc:
        return _fail(str(exc), 1)
    except OSError as exc:  # a file not wrapped by errors.writing (a read, say): one line
        return _fail(f"{exc.filename or 'a file'}: {os_error_reason(exc)}", 1)
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"stepper: interrupted by {signal.Signals(signum).name}", file=sys.stderr)
        return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
