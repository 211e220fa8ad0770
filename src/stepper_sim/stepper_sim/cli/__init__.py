"""The ``stepper`` command line: the parser and entry point (:mod:`.entry`), the commands by
group (:mod:`.commands`: :mod:`.runs`, :mod:`.bags`, :mod:`.studies`, :mod:`.tools`), the
argument types and exit codes (:mod:`.args`) and ``stepper doctor``'s report
(:mod:`.doctor`). The console script is ``stepper_sim.cli:main``."""

from .entry import EXIT_CODES, build_parser, main, subparsers  # noqa: F401 - subparsers: the docs

__all__ = ["EXIT_CODES", "build_parser", "main"]
