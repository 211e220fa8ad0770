"""The errors of the simulator, at the bottom of the import graph.

Each says what went wrong in one line; the CLI maps them to exit codes.
"""

from __future__ import annotations

from stepper_interfaces.params import ParameterError

__all__ = [
    "ParameterError",
    "ConfigError",
    "RunError",
    "TripError",
    "TRIP_EXIT",
    "BagError",
    "PlantTrip",
    "Interrupted",
]

TRIP_EXIT = 3
"""The exit status of a run the drive tripped (the plant node's and ``stepper``'s)."""


class ConfigError(ValueError):
    """A parameter file that cannot be used; the message names file, key and value."""


class RunError(RuntimeError):
    """A run that did not complete; the message says which node and why."""


class TripError(RunError):
    """A run the drive tripped: the message gives the fault, the time and the values."""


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
