"""What ``ros2 launch stepper_sim stepper_graph.launch.py`` starts, and when it ends.

The launch file declares its arguments (:data:`ARGUMENTS`) and hands the rest to
:func:`graph_actions`, which, before any node starts:

- finds the parameter files: a relative ``config:=`` or ``motor:=`` is looked up in the
  current directory first, then in ``share/stepper_sim/config/`` (:func:`find_param_file`);
  a file found in neither is an error naming both paths;
- validates them, the bag and the live view's address as ``stepper run`` does
  (:class:`~stepper_sim.specs.RunSpec`), so that a bad value is one line and no node runs;
- gives every node the parameters ``stepper run`` gives it
  (:func:`~stepper_sim.graph.launcher.run_params`): the bag's run info (set, files,
  every node's parameters), the plant's need of the recorder, the timeouts.

While the graph runs, :class:`RunWatch` ends the launch as ``stepper run`` ends: once
the recorder has closed the bag (exit 0); with an error naming the node as soon as a
node dies, a controller stops, the drive trips or the recorder fails (``ros2 launch``
then exits 1).

``launch`` and ``launch_ros`` are imported by :func:`graph_actions` only.
"""

from __future__ import annotations

import os
from pathlib import Path

from stepper_interfaces import contract as c

from ..errors import TRIP_EXIT, ConfigError, RunError, exit_status
from ..specs import RunSpec, fresh_bag

__all__ = ["ARGUMENTS", "find_param_file", "launch_spec", "RunWatch", "graph_actions"]

ARGUMENTS = (
    (
        "config",
        "adaptive_learning_n15.yaml",
        "controller set: a path (relative: to the current directory) or a file of "
        "share/stepper_sim/config",
    ),
    (
        "motor",
        "motor.yaml",
        "plant parameter file: a path (relative: to the current directory) or a file of "
        "share/stepper_sim/config",
    ),
    (
        "bag",
        "",
        "folder of the MCAP bag to record (must not exist; default "
        "bags/stepper_graph_YYYYmmdd-HHMMSS, a new one each run)",
    ),
    ("duration", "36.0", "simulated time to run [s]; 0: until stopped"),
    ("live", "", "[HOST:]PORT of a Foxglove live view of every topic; empty: none"),
)
"""Each launch argument: name, default, description (``--show-args``)."""

LAUNCH_ORDER = (c.RECORDER, *c.CONTROL_NODES, c.PLANT)
"""The recorder first (the other nodes wait for its subscriptions), the plant last."""

RECORDER_CLOSE_S = 10.0
"""Wall time the launch waits, after the plant has finished, for the recorder to close
the bag before it stops with an error [s]."""


def find_param_file(arg: str, value: str, share_config: Path, cwd: Path | None = None) -> Path:
    """The parameter file ``arg:=value`` names: an absolute path as it is; a relative one
    in ``cwd`` (the current directory) first, then in ``share_config``.

    Raises :class:`ConfigError` naming every path tried when none is a file."""
    path = Path(value).expanduser()
    here = Path.cwd() if cwd is None else Path(cwd)
    tried = [path] if path.is_absolute() else [here / path, Path(share_config) / path]
    for p in tried:
        if p.is_file():
            return p.resolve()
    from ..config import param_file_problem

    for p in tried:
        problem = param_file_problem(p)
        if problem != "no such parameter file":
            raise ConfigError(f"{arg}:={value}: {p}: {problem}")
    raise ConfigError(
        f"{arg}:={value}: no such parameter file; tried " + ", ".join(str(p) for p in tried)
    )


def launch_spec(args: dict[str, str], share_config: Path, cwd: Path | None = None) -> RunSpec:
    """The run the launch arguments describe, checked as ``stepper run`` checks its own
    (:class:`ConfigError` or ``ParameterError``, one line, before any node starts)."""
    from ..liveview import parse_address

    config = find_param_file("config", args["config"], share_config, cwd)
    motor = find_param_file("motor", args["motor"], share_config, cwd)
    try:
        duration = float(args["duration"])
    except ValueError:
        raise ConfigError(f"duration:={args['duration']}: expected seconds, e.g. 36.0") from None
    if not 0.0 <= duration <= 1e6:
        raise ConfigError(f"duration:={args['duration']}: must be in [0, 1e6] s")
    bag = Path(args["bag"]) if args["bag"] else fresh_bag("stepper_graph")
    if bag.exists():
        raise ConfigError(f"bag:={args['bag']}: exists already (choose another folder)")
    if args["live"]:
        try:
            parse_address(args["live"])
        except ValueError as exc:
            raise ConfigError(f"live:={exc}") from None
    return RunSpec(config=config, motor=motor, duration_s=duration, bag=bag, live=args["live"])


def _exit_text(node: str, rc: int) -> str:
    """Why a node's exit with status ``rc`` ends the run, in one line."""
    if rc < 0:
        return f"node {node} was {exit_status(rc)}: the run is stopped"
    if node == c.PLANT and rc == TRIP_EXIT:
        return f"{c.PLANT} stopped the run: the drive tripped (exit status {rc}, its log says why)"
    if node == c.RECORDER:
        return (
            f"node {c.RECORDER} failed (exit status {rc}, its log says why): "
            f"the run is stopped, since its bag is not being recorded"
        )
    if rc == 0:
        return f"node {node} stopped before the run ended (exit status 0): the run is stopped"
    return f"node {node} died (exit status {rc}, its log says why): the run is stopped"


class RunWatch:
    """The launch's ``OnProcessExit`` handler of every node of the graph.

    - The recorder exits 0 once it has closed the bag at the run's duration: the launch
      shuts down, and ``ros2 launch`` exits 0.
    - The plant exits 0 once it has taken its last step: the recorder then has
      :data:`RECORDER_CLOSE_S` to close the bag.
    - Any other exit before the launch shuts down raises :class:`RunError` naming the
      node; ``ros2 launch`` logs it in one line, stops the others and exits 1.
    """

    def __init__(self, names: dict):
        self.names = names  # launch action -> contract node name

    def on_exit(self, event, context):
        from launch.actions import OpaqueFunction, Shutdown, TimerAction

        if context.is_shutdown:  # stopping already (Ctrl-C, or the end of the run)
            return None
        node, rc = self.names[event.action], event.returncode
        if node == c.RECORDER and rc == 0:
            return [Shutdown(reason=f"the run is complete: {c.RECORDER} closed the bag")]
        if node == c.PLANT and rc == 0:
            return [TimerAction(period=RECORDER_CLOSE_S, actions=[OpaqueFunction(function=_late)])]
        raise RunError(_exit_text(node, rc))


def _late(context):
    if not context.is_shutdown:
        raise RunError(
            f"{c.PLANT} finished, but {c.RECORDER} had not closed the bag "
            f"{RECORDER_CLOSE_S:g} s later: the run is stopped"
        )


def graph_actions(context, share_config) -> list:
    """The launch actions of the run the launch arguments describe (an ``OpaqueFunction``):
    each node with its parameter file and :func:`~stepper_sim.graph.launcher.run_params`,
    and a :class:`RunWatch` on every one."""
    from launch.actions import RegisterEventHandler
    from launch.event_handlers import OnProcessExit
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
    from launch_ros.parameter_descriptions import ParameterValue

    from .launcher import EXECUTABLES, run_params

    args = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    spec = launch_spec(args, Path(share_config), Path(os.getcwd()))
    params, files = run_params(spec), spec.files()
    names = {}
    for node in LAUNCH_ORDER:
        exe, module = EXECUTABLES[node]
        values = {  # a string stays a string (launch_ros reads "8765" as an integer)
            k: ParameterValue(v, value_type=str) if isinstance(v, str) else v
            for k, v in params[node].items()
        }
        parameters = ([str(files[node])] if node in files else []) + ([values] if values else [])
        action = Node(
            package=module.split(".")[0],
            executable=exe,
            name=node,
            parameters=parameters,
            output="screen",
        )
        names[action] = node
    watch = RunWatch(names)
    handlers = [
        RegisterEventHandler(OnProcessExit(target_action=a, on_exit=watch.on_exit)) for a in names
    ]
    return [*handlers, *names]  # the handlers first: a node may exit at once
