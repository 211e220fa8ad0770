"""ROS 2 parameter files of a run: loading and validation before anything starts.

A run is described by two parameter files in ROS 2 form
(``node_name: {ros__parameters: {...}}``): ``config/motor.yaml`` for the
plant and one controller set (``config/<set>.yaml``) with a section for each
control node. Every section is validated against the node's own parameter
declarations, so a bad file is refused with the file, key and value named.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from stepper_control.controllers import current_specs, position_specs
from stepper_control.kalman import SPEED_FILTER_PARAMS
from stepper_interfaces import contract as c
from stepper_interfaces.params import ParameterError, validate

from . import yamlfile
from .errors import ConfigError
from .model.plant import PLANT_PARAMS

__all__ = ["NODE_SPECS", "validate_section", "load_param_file", "load_run", "with_overrides"]

NODE_SPECS = {
    c.PLANT: lambda v, w: PLANT_PARAMS,
    c.SPEED_FILTER: lambda v, w: SPEED_FILTER_PARAMS,
    c.POSITION_CONTROLLER: position_specs,
    c.CURRENT_CONTROLLER: current_specs,
}
"""Node name -> ``specs(values, where)``: the parameter declarations of each graph node."""


def validate_section(node: str, values: dict | None = None, where: str | None = None) -> dict:
    """Validated parameters of ``node`` (defaults for what ``values`` leaves out); raises
    :class:`~stepper_interfaces.params.ParameterError` naming the parameter, value and rule."""
    values = values or {}
    where = f"{node}: " if where is None else where
    return validate(NODE_SPECS[node](values, where), values, where)


def load_param_file(path, allowed_nodes=None) -> dict[str, dict]:
    """Sections of a ROS 2 parameter file: node name -> validated parameters."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such parameter file")
    try:
        doc = yamlfile.load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(
            f"{path}: YAML syntax error{where}: {getattr(exc, 'problem', exc)}"
        ) from None
    if not isinstance(doc, dict) or not doc:
        raise ConfigError(f"{path}: expected sections 'node_name: {{ros__parameters: ...}}'")
    allowed = tuple(allowed_nodes or NODE_SPECS)
    out = {}
    for node, section in doc.items():
        if node not in allowed:
            raise ConfigError(
                f"{path}: unknown node section {node!r}; allowed: {', '.join(allowed)}"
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
            out[node] = validate_section(node, out[node], f"override {node}.")
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
    return out
