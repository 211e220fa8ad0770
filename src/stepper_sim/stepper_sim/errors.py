"""The errors of the simulator, at the bottom of the import graph.

Each says what went wrong in one line; the CLI maps them to exit codes.
"""

from __future__ import annotations

import errno as _errno
import os
import re
import shutil
from contextlib import contextmanager

from stepper_interfaces.params import ParameterError

__all__ = [
    "ParameterError",
    "ConfigError",
    "RunError",
    "TripError",
    "WriteError",
    "write_error_line",
    "os_error_reason",
    "writing",
    "TRIP_EXIT",
    "exit_status",
    "BagError",
    "PlantTrip",
    "Interrupted",
]

TRIP_EXIT = 3
"""The exit status of a run the drive tripped (the plant node's and ``stepper``'s)."""


def exit_status(rc: int) -> str:
    """How a process ended, in words: ``killed by SIGKILL`` for a negative status (the
    signal that ended it, as subprocess reports it), else ``exit status N``."""
    import signal

    if rc >= 0:
        return f"exit status {rc}"
    try:
        return f"killed by {signal.Signals(-rc).name}"
    except ValueError:
        return f"killed by signal {-rc}"


class ConfigError(ValueError):
    """A parameter file that cannot be used; the message names file, key and value."""


class RunError(RuntimeError):
    """A run that did not complete; the message says which node and why."""


class TripError(RunError):
    """A run the drive tripped: the message gives the fault, the time and the values."""


class WriteError(RunError):
    """An output that could not be written (a full disk, a read-only or missing folder, no
    permission): the message names what, the path and the errno, in one line."""


def _copy_errno(exc: OSError) -> int:
    """The errno of ``shutil.copytree``'s first failed file (its reason's ``[Errno N]``),
    0 for any other error without one."""
    entries = exc.args[0] if isinstance(exc, shutil.Error) and exc.args else None
    if not isinstance(entries, list) or not entries:
        return 0
    m = re.search(r"\[Errno (\d+)\]", str(entries[0][-1]))
    return int(m.group(1)) if m else 0


def os_error_reason(exc: OSError) -> str:
    """``STRERROR (ERRNO)`` of ``exc``, e.g. ``No space left on device (ENOSPC)``."""
    code = exc.errno or _copy_errno(exc)
    name = _errno.errorcode.get(code, "") if code else ""
    text = (os.strerror(code) if code else "") or exc.strerror or str(exc)
    return (text or type(exc).__name__) + (f" ({name})" if name else "")


def write_error_line(what: str, path, exc: OSError, hint: str = "") -> str:
    """``cannot write WHAT to PATH: STRERROR (ERRNO)[; HINT]``, the path being the one the
    operating system named, where it named one."""
    where = exc.filename or path
    return f"cannot write {what} to {where}: {os_error_reason(exc)}" + (
        f"; {hint}" if hint else ""
    )


@contextmanager
def writing(what: str, path, hint: str = ""):
    """Turn an ``OSError`` raised inside into a :class:`WriteError` of one line
    (:func:`write_error_line`)."""
    try:
        yield
    except OSError as exc:
        raise WriteError(write_error_line(what, path, exc, hint)) from None


class BagError(ValueError):
    """A bag that cannot be read or analysed; the message says why in one line."""


class PlantTrip(RuntimeError):
    """The drive tripped.

    Attributes
    ----------
    fault : str
        'non-finite state', 'overcurrent' or 'overspeed'.
    t_s : float
        Simulated time of the trip [s].
    values : dict
        The state that tripped it (and the trip level).
    """

    def __init__(self, fault: str, t_s: float, values: dict):
        self.fault, self.t_s, self.values = fault, t_s, values
        vals = ", ".join(f"{k} = {v:.6g}" for k, v in values.items())
        super().__init__(f"drive trip: {fault} at t = {t_s:.6f} s ({vals})")


class Interrupted(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised like Ctrl-C so that every run stops its children and closes
    its bag on the way out; ``signum`` gives the exit status 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
