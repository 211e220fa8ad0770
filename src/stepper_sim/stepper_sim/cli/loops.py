"""``stepper loops``: a set's loops in the frequency domain (:mod:`stepper_sim.studies.loops`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import writing
from ..specs import DEFAULT_MOTOR
from .args import UsageError, add_cluster_args, positives

__all__ = ["add_loops", "loops_report"]


def _loops(text: str) -> tuple[str, ...]:
    """A comma-separated list of the loops (:data:`~stepper_sim.studies.loops.LOOPS`)."""
    from ..studies.loops import LOOPS

    names = tuple(x.strip() for x in text.split(","))
    for name in names:
        if name not in LOOPS:
            raise argparse.ArgumentTypeError(f"unknown loop {name!r} (loops: {', '.join(LOOPS)})")
    return names


def add_loops(sub):
    """The parser of ``stepper loops``."""
    lp = sub.add_parser(
        "loops",
        help="a set's loops linearised in discrete time: margins, crossovers, Ms, Bode "
        "(python-control); measured by injection on the simulation with --measure",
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
    m = lp.add_argument_group("measured by injection (--measure)")
    m.add_argument(
        "--measure",
        action="store_true",
        help="also measure the loops on the nonlinear simulation: a sine added at each "
        "loop's break point, one engine run a frequency on the Dask cluster",
    )
    m.add_argument(
        "--loops",
        type=_loops,
        default=None,
        help="the loops to measure, comma-separated (default current,speed,position)",
    )
    m.add_argument(
        "--freqs",
        type=positives,
        default=None,
        help="the frequencies [Hz], comma-separated, each moved to the nearest odd multiple "
        "of 1/(2 T*) (default 30 log-spaced over 1 Hz .. 1 kHz)",
    )
    m.add_argument(
        "--amplitude-u-q",
        type=float,
        default=None,
        help="the sine's amplitude at u_q [V] (default 2), below the bus voltage",
    )
    m.add_argument(
        "--amplitude-i-q",
        type=float,
        default=None,
        help="the sine's amplitude at i_q* [A] (default 1), below the drive's trip current",
    )
    add_cluster_args(m)
    lp.set_defaults(func=loops_report)


def _measure_settings(a, params) -> dict:
    """The checked settings of --measure: loops, snapped frequencies, amplitudes; a
    :class:`UsageError` in one line for a bad one."""
    from stepper_interfaces import contract as c

    from ..studies.fresp import INJECTION, MEASURED, check_amplitude, default_freqs, snap
    from ..studies.loops import LOOPS

    loops = a.loops or LOOPS
    nyquist = 0.5 / c.SAMPLE_TIME_S
    freqs = a.freqs if a.freqs is not None else default_freqs()
    for f in freqs:
        if not 0.0 < f < nyquist:
            raise UsageError(f"--freqs {f:g} Hz: must be above 0 and below the Nyquist frequency")
    period = params[c.POSITION_CONTROLLER]["period_s"]
    snapped = [f for f in snap(freqs, period) if f < nyquist]
    given = {"u_q": a.amplitude_u_q, "i_q_ref": a.amplitude_i_q}
    amplitudes = {}
    for point in sorted({MEASURED[x] for x in loops}):
        amp = INJECTION[point][2] if given[point] is None else given[point]
        why = check_amplitude(point, amp, params[c.PLANT])
        if why:
            raise UsageError(why)
        amplitudes[point] = amp
    return {"loops": list(loops), "freqs_hz": snapped, "amplitudes": amplitudes}


def loops_report(a) -> int:
    """``stepper loops``: the linearised loops' report, ``OUT/loops.{md,json}`` and
    ``OUT/bode.png`` (with the measured points where ``--measure``); or, with
    ``--harmonics``, every set's laws at the harmonics."""
    from stepper_interfaces.params import ParameterError

    from ..config import load_run
    from ..errors import ConfigError

    if a.harmonics == bool(a.config):
        raise UsageError("give --config SET (its loops) or --harmonics (every set's laws)")
    given = [o for o, v in (("--loops", a.loops), ("--freqs", a.freqs)) if v is not None]
    given += [o for o, v in (("--amplitude-u-q", a.amplitude_u_q),) if v is not None]
    given += [o for o, v in (("--amplitude-i-q", a.amplitude_i_q),) if v is not None]
    if given and not a.measure:
        raise UsageError(f"{given[0]} is an option of --measure")
    if a.measure and a.harmonics:
        raise UsageError("--measure measures one set's loops: give --config SET, not --harmonics")
    if a.harmonics:
        from ..studies.harmonics import analyse, format_report, write_outputs

        out = Path(a.out or "out/harmonics")
        args = (a.motor,)
    else:
        from ..studies.loops import analyse, format_report, write_outputs

        out = Path(a.out or f"out/loops_{Path(a.config).stem}")
        args = (a.config, a.motor)
    try:
        settings = _measure_settings(a, load_run(a.config, a.motor)) if a.measure else None
        report = analyse(*args)
    except (ParameterError, ConfigError) as exc:
        raise UsageError(str(exc)) from None
    if settings is not None:
        from ..studies.fresp import measure
        from ..studies.loops import add_measured

        points = measure(
            a.config,
            a.motor,
            settings["loops"],
            settings["freqs_hz"],
            settings["amplitudes"],
            a.jobs,
            a.scheduler,
        )
        add_measured(report, settings, points)
    with writing("the loops' report", out):
        files = write_outputs(report, out)
    print(format_report(report))
    print(f"report: {', '.join(map(str, files))}")
    return 0
