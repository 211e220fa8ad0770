"""``stepper loops``: a set's loops in the frequency domain (:mod:`stepper_sim.studies.loops`)."""

from __future__ import annotations

from pathlib import Path

from ..errors import writing
from ..specs import DEFAULT_MOTOR
from .args import UsageError

__all__ = ["add_loops", "loops_report"]


def add_loops(sub):
    """The parser of ``stepper loops``."""
    lp = sub.add_parser(
        "loops",
        help="a set's loops linearised in discrete time: margins, crossovers, Ms, Bode "
        "(python-control)",
    )
    lp.add_argument("--config", help="the controller set whose loops to analyse")
    lp.add_argument(
        "--harmonics",
        action="store_true",
        help="in place of one set's loops: every set's learning laws at the harmonics k/T* "
        "(k = 1..20), the Padé approximant's error there and the current loops' sensitivity",
    )
    lp.add_argument("--motor", default=DEFAULT_MOTOR, help="plant parameter file")
    lp.add_argument(
        "--out", default=None, help="output folder (default out/loops_<set>, out/harmonics)"
    )
    lp.set_defaults(func=loops_report)


def loops_report(a) -> int:
    """``stepper loops``: the linearised loops' report, ``OUT/loops.{md,json}`` and
    ``OUT/bode.png``."""
    from stepper_interfaces.params import ParameterError

    if a.harmonics == bool(a.config):
        raise UsageError("give --config SET (its loops) or --harmonics (every set's laws)")
    if a.harmonics:
        from ..studies.harmonics import analyse, format_report, write_outputs

        out = Path(a.out or "out/harmonics")
        args = (a.motor,)
    else:
        from ..studies.loops import analyse, format_report, write_outputs

        out = Path(a.out or f"out/loops_{Path(a.config).stem}")
        args = (a.config, a.motor)
    try:
        report = analyse(*args)
    except ParameterError as exc:
        raise UsageError(str(exc)) from None
    with writing("the loops' report", out):
        files = write_outputs(report, out)
    print(format_report(report))
    print(f"report: {', '.join(map(str, files))}")
    return 0
