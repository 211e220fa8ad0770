"""The commands of ``stepper``, by group: running (:mod:`.runs`), the bags (:mod:`.bags`),
the studies (:mod:`.studies`), the loops in the frequency domain (:mod:`.loops`) and the
tools (:mod:`.tools`); :data:`PARSERS` adds each
one's parser in the order of ``stepper --help``."""

from __future__ import annotations

from .args import UsageError
from .bags import add_analyze, add_bag, add_info, add_replay
from .loops import add_loops
from .runs import add_run
from .studies import add_compare, add_plant, add_robustness, add_sweep, add_tune
from .tools import add_bench, add_doctor

__all__ = ["PARSERS", "UsageError"]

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
    add_loops,
    add_bench,
    add_doctor,
)
"""The parser of every subcommand, in the order of ``stepper --help``."""
