"""The ``stepper`` command line: the parser and entry point (:mod:`.entry`), the commands
(:mod:`.commands`), the argument types and exit codes (:mod:`.args`) and ``stepper
doctor`` (:mod:`.doctor`). The console script is ``stepper_sim.cli:main``."""

from .entry import EXIT_CODES, _subparsers, build_parser, main  # noqa: F401 - _subparsers for the docs

__all__ = ["EXIT_CODES", "build_parser", "main"]
