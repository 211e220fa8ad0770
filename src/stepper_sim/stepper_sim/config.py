"""ROS 2 parameter files of a run: loading and validation before anything starts.

A run is described by two parameter files in ROS 2 form
(``node_name: {ros__parameters: {...}}``): ``config/motor.yaml`` for the
plant and one controller set (``config/<set>.yaml``) with a section for each
control node. Every section is validated against the node's own parameter
declarations, so a bad file is refused with the file, key and value named.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import yaml

from stepper_control.controllers import (
    current_params,
    current_specs,
    position_params,
    position_specs,
)
from stepper_control.kalman import SPEED_FILTER_PARAMS, speed_filter_params
from stepper_interfaces import contract as c
from stepper_interfaces.live import changed
from stepper_interfaces.params import ParameterError, did_you_mean, validate

from . import yamlfile
from .errors import ConfigError
from .model.plant import PLANT_PARAMS, plant_params

__all__ = [
    "NODE_SPECS",
    "RECORDS",
    "validate_section",
    "load_param_file",
    "load_run",
    "with_overrides",
    "changed_values",
    "set_overrides",
    "check_changes",
]

NODE_SPECS = {
    c.PLANT: lambda v, w: PLANT_PARAMS,
    c.SPEED_FILTER: lambda v, w: SPEED_FILTER_PARAMS,
    c.POSITION_CONTROLLER: position_specs,
    c.CURRENT_CONTROLLER: current_specs,
}
"""Node name -> ``specs(values, where)``: the parameter declarations of each graph node."""

RECORDS = {
    c.PLANT: plant_params,
    c.SPEED_FILTER: speed_filter_params,
    c.POSITION_CONTROLLER: lambda v: position_params(v)[0],
    c.CURRENT_CONTROLLER: lambda v: current_params(v)[0],
}
"""Node name -> the builder of its block's record from its validated values: what a
parameter change builds again (the block's state is kept)."""


def validate_section(node: str, values: dict | None = None, where: str | None = None) -> dict:
    """Validated parameters of ``node`` (defaults for what ``values`` leaves out); raises
    :class:`~stepper_interfaces.params.ParameterError` naming the parameter, value and rule."""
    values = values or {}
    where = f"{node}: " if where is None else where
    return validate(NODE_SPECS[node](values, where), values, where)


def param_file_problem(path: Path) -> str:
    """Why ``path`` cannot be a parameter file, in words ("" when it can): missing, a
    directory, not a regular file (a device, a pipe), or empty."""
    import stat

    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return "no such parameter file"
    except OSError as exc:
        return f"cannot read it ({exc.strerror})"
    if stat.S_ISDIR(mode):
        return "a directory, not a parameter file"
    if not stat.S_ISREG(mode):
        kind = "a character device" if stat.S_ISCHR(mode) else "a pipe, socket or device"
        return f"not a regular file ({kind}), not a parameter file"
    if path.stat().st_size == 0:
        return "an empty file, not a parameter file (sections 'node: {ros__parameters: ...}')"
    return ""


def load_param_file(path, allowed_nodes=None) -> dict[str, dict]:
    """Sections of a ROS 2 parameter file: node name -> validated parameters, fresh values
    each call; a text is parsed and validated once per process (a study reads the same
    two files for each of its thousands of runs)."""
    path = Path(path)
    problem = param_file_problem(path)
    if problem:
        raise ConfigError(f"{path}: {problem}")
    doc = _validated_file(str(path), path.read_text(), tuple(allowed_nodes or NODE_SPECS))
    return {node: _fresh(values) for node, values in doc.items()}


def _fresh(values: dict) -> dict:
    """A copy of validated values that shares nothing mutable with them: a ROS 2 parameter
    is a scalar, a string or a list of scalars."""
    return {k: list(v) if isinstance(v, list) else v for k, v in values.items()}


@functools.lru_cache(maxsize=64)
def _validated_file(path: str, text: str, allowed: tuple) -> dict[str, dict]:
    """:func:`load_param_file` of the file ``path`` that holds ``text`` (to be copied)."""
    try:
        doc = yamlfile.load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(
            f"{path}: YAML syntax error{where}: {getattr(exc, 'problem', exc)}"
        ) from None
    if not isinstance(doc, dict) or not doc:
        raise ConfigError(f"{path}: expected sections 'node_name: {{ros__parameters: ...}}'")
    out = {}
    for node, section in doc.items():
        if node not in allowed:
            raise ConfigError(
                f"{path}: unknown node section {node!r}{did_you_mean(node, allowed)}; "
                f"allowed: {', '.join(allowed)}"
            )
        if (
            not isinstance(section, dict)
            or set(section) != {"ros__parameters"}
            or not isinstance(section["ros__parameters"], dict)
        ):
            raise ConfigError(
                f"{path}: section {node!r} must hold exactly 'ros__parameters: {{...}}'"
            )
        values = section["ros__parameters"]
        try:
            out[node] = validate_section(node, values, f"{path}: {node}.")
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
    return out


def load_run(controller_file, motor_file) -> dict[str, dict]:
    """Validated parameters of every graph node for a run."""
    params = load_param_file(motor_file, (c.PLANT,))
    ctrl = load_param_file(controller_file, c.CONTROL_NODES)
    missing = [n for n in c.CONTROL_NODES if n not in ctrl]
    if missing:
        raise ConfigError(f"{controller_file}: no section for {', '.join(missing)}")
    if c.PLANT not in params:
        raise ConfigError(f"{motor_file}: no section for {c.PLANT}")
    params.update(ctrl)
    return params


KNOWN_MOTOR_VALUES = {
    "rotor_teeth": "rotor_teeth",
    "inductance_H": "inductance_H",
    "r_d": "inductance_H",  # section VI: r_d = r_q = L0
    "r_q": "inductance_H",
    "encoder_ppr": "encoder_ppr",
}
"""The controllers' parameters that are the motor's known values (section II: N_r and L0;
section VI: r_d = r_q = L0; the encoder's lines), and the plant parameter each stands for."""


def known_value_differences(params: dict[str, dict]) -> list[str]:
    """``node.param = value (motor name = value)`` for every controller's known value that
    differs from the plant's: a set written for another motor, run as it is."""
    plant = params[c.PLANT]
    return [
        f"{node}.{name} = {params[node][name]:g} (motor {motor} = {plant[motor]:g})"
        for node in c.CONTROL_NODES
        for name, motor in KNOWN_MOTOR_VALUES.items()
        if name in params[node] and params[node][name] != plant[motor]
    ]


def with_overrides(params: dict[str, dict], overrides: dict) -> dict[str, dict]:
    """``params`` with ``{"node.param": value}`` overrides applied and the changed
    sections validated again (a bad override raises :class:`ConfigError`)."""
    out = {node: dict(values) for node, values in params.items()}
    for key, value in (overrides or {}).items():
        node, _, param = key.partition(".")
        if node not in out or not param:
            raise ConfigError(
                f"override {key!r}: expected NODE.PARAM with NODE one of {', '.join(out)}"
            )
        out[node][param] = value
    for node in {k.partition(".")[0] for k in overrides or {}}:
        try:
            out[node] = validate_section(node, out[node], f"override of {node}: ")
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
    return out


def changed_values(params: dict[str, dict], change) -> dict:
    """The values of ``change``'s node (:class:`~stepper_interfaces.live.Change`) after it,
    validated as the running node validates a change (:func:`~stepper_interfaces.live.changed`);
    :class:`~stepper_interfaces.params.ParameterError` if the node would refuse it."""
    node = change.node
    if node not in NODE_SPECS:
        raise ParameterError(f"{node}: not a node of the loop ({', '.join(NODE_SPECS)})")
    where = f"{node}: "
    specs = {s.name: s for s in NODE_SPECS[node](params[node], where)}
    return changed(specs, params[node], change.values, where)


def check_changes(params: dict[str, dict], changes) -> tuple:
    """``changes`` as their nodes would apply them, each value of its parameter's type (a
    YAML ``20`` for a double: 20.0), in the order of their steps; refused
    (:class:`ConfigError`) before a run starts if a node would refuse one, each checked on
    the values the ones before it left."""
    from stepper_interfaces.live import Change

    values = {node: dict(v) for node, v in params.items()}
    out = []
    for ch in sorted(changes, key=lambda ch: (ch.step, ch.node)):  # as the recorder orders
        try:
            values[ch.node] = changed_values(values, ch)
            RECORDS[ch.node](values[ch.node])
        except ParameterError as exc:
            raise ConfigError(
                f"change at step {ch.step} (t = {ch.t_ns * 1e-9:g} s): {exc}"
            ) from None
        out.append(Change(ch.step, ch.node, tuple((n, values[ch.node][n]) for n, _ in ch.values)))
    return tuple(out)


def _assignment(item: str, where: str, form: str) -> tuple[str, str, object]:
    """``NODE.PARAM=VALUE`` -> (node, param, VALUE read as YAML); :class:`ConfigError`
    naming ``where`` and the expected ``form`` otherwise."""
    key, eq, value = item.partition("=")
    node, _, param = key.partition(".")
    if not eq or not node or not param or not value.strip():
        raise ConfigError(f"{where}: expected {form}")
    try:
        v = yaml.safe_load(value)
    except yaml.YAMLError:
        raise ConfigError(f"{where}: {value!r} is not YAML") from None
    if isinstance(v, str) and re.fullmatch(r"[-+]?\d+(\.\d*)?[eE][-+]?\d+", v.strip()):
        v = float(v)  # 1e12, which YAML 1.1 reads as text and ROS as a double
    return node, param, v


def set_overrides(items) -> dict:
    """The overrides of ``--set NODE.PARAM=VALUE`` items, ``{"node.param": value}`` with
    VALUE read as YAML (the last of one parameter wins); :class:`RunSpec` validates them
    as it validates the files."""
    out = {}
    for item in items:
        node, param, v = _assignment(item, f"--set {item}", "NODE.PARAM=VALUE")
        out[f"{node}.{param}"] = v
    return out


def set_at_changes(items) -> list:
    """The changes of ``--set-at T NODE.PARAM=VALUE`` pairs ``(T, text)``: each at the first
    step with t >= T [s], VALUE read as YAML (:class:`~stepper_interfaces.live.Change`, in
    the order given)."""
    from stepper_interfaces.live import Change

    out = []
    for t_text, item in items:
        where = f"--set-at {t_text} {item}"
        try:
            t_s = float(t_text)
        except ValueError:
            raise ConfigError(f"{where}: {t_text!r} is not a time in seconds") from None
        node, param, v = _assignment(item, where, "T NODE.PARAM=VALUE")
        if not (0.0 <= t_s <= 1e6):
            raise ConfigError(f"{where}: the time must be in [0, 1e6] s")
        step = -(-round(t_s * 1e9) // c.SAMPLE_TIME_NS)  # the first step with t_k >= T
        out.append(Change(step, node, ((param, v),)))
    return out
