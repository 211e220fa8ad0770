"""What a run is, and what a study adds to it: the records every runner takes.

A :class:`RunSpec` names the parameter files, the overrides, the duration, the
mode, the bag and the options of the graph; :func:`stepper_sim.graph.modes.execute`
runs one in any mode. A :class:`StudySpec` adds what a study of many runs needs:
the output folder, the workers, the scheduler and whether to resume. The
runners read these records, not long argument lists, so that a new option is
added in one place.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from stepper_interfaces import contract as c

__all__ = ["DEFAULT_MOTOR", "RunSpec", "StudySpec", "fresh_bag"]


def fresh_bag(stem: str, folder="bags") -> Path:
    """A bag folder no run has used: ``FOLDER/STEM_YYYYmmdd-HHMMSS`` (local time, as
    ``ros2 bag record`` names its bags), with ``-2``, ``-3`` ... after it where a run of
    the same second took that one."""
    import time

    base = Path(folder) / f"{stem}_{time.strftime('%Y%m%d-%H%M%S')}"
    bag, k = base, 1
    while bag.exists():
        k += 1
        bag = base.with_name(f"{base.name}-{k}")
    return bag


DEFAULT_MOTOR = Path("config/motor.yaml")
"""The plant parameter file of a run that names none."""


@dataclass(frozen=True)
class RunSpec:
    """One run: its parameter files and overrides, its length, its mode, its bag, its options.

    Attributes
    ----------
    config : Path
        The controller set (a parameter file of the three control nodes).
    motor : Path
        The plant parameter file.
    duration_s : float
        Simulated seconds; stamps 0 .. duration inclusive.
    mode : str
        ``processes``, ``composed`` or ``engine`` (:data:`stepper_sim.graph.MODES`).
    bag : Path or None
        The bag folder to write; None: engine mode only, the figures from memory.
    overrides : dict
        ``{"node.param": value}`` applied over the files, in every mode (the graph gets
        them as a last parameter file).
    params : dict or None
        The validated values by node, the overrides applied; None: loaded from the files
        when the record is made (a bad file or override is refused then).
    compress : bool
        zstd chunks in the MCAP file.
    cpu_placement : str
        Processes mode: :data:`stepper_sim.graph.launcher.PLACEMENTS`.
    localhost_only : bool
        ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` for every process of the graph.
    stall_timeout_s : float
        Wall seconds without progress before a graph run is stopped.
    input_timeout_s : float
        Wall seconds the plant waits for a step's voltages.
    domain_id : int or None
        The graph's ROS_DOMAIN_ID (:data:`~stepper_interfaces.contract.DOMAIN_IDS`); None:
        a free one of 1..100.
    live : str
        Graph modes: ``[HOST:]PORT`` of the Foxglove live view the recorder serves
        (:mod:`stepper_sim.liveview`); empty: none.
    live_rate_hz : float
        Messages a second of each topic in the live view.
    realtime : float
        Graph modes: pace the run to the wall clock at this real-time factor
        (:mod:`stepper_sim.pacing`; 1: real time); 0: as fast as the graph goes.
    changes : tuple of Change
        Parameter changes (:class:`~stepper_interfaces.live.Change`) applied at their
        steps, in every mode (``--set-at``, ``--changes-from``); checked when the record
        is made, as their nodes would check them.
    """

    config: Path
    motor: Path = DEFAULT_MOTOR
    duration_s: float = 36.0
    mode: str = "processes"
    bag: Path | None = None
    overrides: dict = field(default_factory=dict)
    params: dict | None = None
    compress: bool = True
    cpu_placement: str = "split"
    localhost_only: bool = True
    stall_timeout_s: float = 30.0
    input_timeout_s: float = 10.0
    domain_id: int | None = None
    live: str = ""
    live_rate_hz: float = 100.0
    realtime: float = 0.0
    changes: tuple = ()

    def __post_init__(self):
        set_ = object.__setattr__  # frozen: normalised once, here
        set_(self, "config", Path(self.config))
        set_(self, "motor", Path(self.motor))
        set_(self, "duration_s", float(self.duration_s))
        if self.bag is not None:
            set_(self, "bag", Path(self.bag))
        set_(self, "overrides", dict(self.overrides or {}))
        # the blocks' parameter specs: imported by what makes a run, not by the bag tools
        from .config import check_changes, load_run, with_overrides

        if self.params is None:
            base = load_run(self.config, self.motor)
            set_(self, "params", with_overrides(base, self.overrides))
        set_(self, "changes", check_changes(self.params, self.changes))

    @property
    def name(self) -> str:
        """The controller set's name: its file's stem."""
        return self.config.stem

    @property
    def steps(self) -> int:
        """Steps of the run, step 0 and the last included."""
        return round(self.duration_s / c.SAMPLE_TIME_S) + 1

    def files(self) -> dict[str, Path]:
        """The parameter file of every node of the graph."""
        return {c.PLANT: self.motor, **{n: self.config for n in c.CONTROL_NODES}}

    def node_overrides(self) -> dict[str, dict]:
        """The overrides by node, ``{node: {param: value}}``, for a ROS parameter file."""
        out: dict[str, dict] = {}
        for key, value in self.overrides.items():
            node, _, param = key.partition(".")
            out.setdefault(node, {})[param] = value
        return out

    def run_info(self) -> dict:
        """What the bag stores about its run (metadata custom_data): the command, the set,
        the validated parameters and both files' text."""
        electrical = self.params[c.PLANT]["electrical"]
        return {
            "stepper.command": " ".join(sys.argv),
            "stepper.controller_set": self.name,
            "stepper.plant_electrical": electrical,
            "stepper.current_output_applied": str(electrical == "full_order").lower(),
            "stepper.motor_file": self.motor.name,
            "stepper.params": json.dumps(self.params),
            "stepper.file." + self.config.name: self.config.read_text(),
            "stepper.file." + self.motor.name: self.motor.read_text(),
        }

    def but(self, **fields) -> RunSpec:
        """This run with other ``fields`` (the parameters loaded again if a file or an
        override changes)."""
        if {"config", "motor", "overrides"} & set(fields):
            fields.setdefault("params", None)
        return replace(self, **fields)


@dataclass(frozen=True)
class StudySpec:
    """What a study of many runs adds: where its results go and where its runs run.

    Attributes
    ----------
    out : Path or None
        The output folder: the report, ``points.jsonl``, the plots, any bags (None: the
        results are only returned).
    motor : Path
        The plant parameter file every run starts from.
    duration_s : float
        Simulated seconds of every run.
    mode : str
        Mode of every run; the graph modes run one at a time, here.
    workers : int or None
        Worker processes of the local Dask cluster (None: every core).
    scheduler : str or None
        ``tcp://HOST:PORT`` of an existing Dask cluster instead of a local one.
    resume : bool
        Take the results already in ``out/points.jsonl`` for the same runs.
    echo : callable or None
        Where the summary lines go (None: nowhere).
    """

    out: Path | None
    motor: Path = DEFAULT_MOTOR
    duration_s: float = 36.0
    mode: str = "engine"
    workers: int | None = None
    scheduler: str | None = None
    resume: bool = False
    echo: Callable[[str], Any] | None = print

    def __post_init__(self):
        if self.out is not None:
            object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "motor", Path(self.motor))
        object.__setattr__(self, "duration_s", float(self.duration_s))
