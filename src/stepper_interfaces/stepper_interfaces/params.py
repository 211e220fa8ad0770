"""Parameter declarations shared by the nodes and the in-process runners.

A block module lists its parameters as :class:`ParamSpec` rows (name,
default, unit and description, allowed range). A node declares them on
itself with :func:`declare` (description and range end up in the ROS
parameter descriptor); a runner without ROS validates a parameter-file
section with :func:`validate`. Both refuse a bad value with a
:class:`ParameterError` that names the parameter, the value and the rule.

``rcl_interfaces`` is imported in :func:`declare` only: runs without ROS never
pay for it (docs/performance.md, import costs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable


class ParameterError(ValueError):
    """A parameter value that breaks its rule; the message names both."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``name``, ``default`` (its type is the parameter's type),
    ``description`` (with unit and provenance), inclusive range ``lo``..``hi``
    (None: unbounded), an optional ``choices`` tuple, an optional extra
    ``check`` (value -> error text or None), and whether it is ``tunable``: changed on
    a running node (a gain, a plant constant) rather than fixed at start-up (an
    algorithm, a size, a file; declared read-only)."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple | None = None
    check: Callable[[Any], str | None] | None = None
    tunable: bool = False

    @property
    def kind(self):
        d = self.default
        if isinstance(d, bool):
            return bool
        if isinstance(d, (list, tuple)):
            return list
        return type(d)

    def rule(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.lo is not None or self.hi is not None:
            lo = "-inf" if self.lo is None else repr(self.lo)
            hi = "inf" if self.hi is None else repr(self.hi)
            return f"in [{lo}, {hi}]"
        return f"a {self.kind.__name__}"

    def coerce(self, value, where: str):
        """Return ``value`` converted to this parameter's type or raise."""
        kind = self.kind
        bad = ParameterError(
            f"{where}{self.name} = {value!r}: expected {kind.__name__} ({self.rule()})"
        )
        if kind is bool:
            if not isinstance(value, bool):
                raise bad
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise bad
        elif kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise bad
            value = float(value)
        elif kind is str:
            if not isinstance(value, str):
                raise bad
        elif kind is list and self.default and isinstance(self.default[0], str):
            if not isinstance(value, (list, tuple)) or any(not isinstance(v, str) for v in value):
                raise bad
            value = [v for v in value if v]  # [""] is ROS's empty string array
        elif kind is list:
            if not isinstance(value, (list, tuple)) or any(
                isinstance(v, bool) or not isinstance(v, (int, float)) for v in value
            ):
                raise bad
            value = [float(v) for v in value]
        return value

    def validate(self, value, where: str = ""):
        value = self.coerce(value, where)
        bad = f"{where}{self.name} = {value!r}: must be {self.rule()}"
        if self.choices is not None and value not in self.choices:
            raise ParameterError(bad)
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"{where}{self.name} = {value!r}: must be finite")
        vals = value if isinstance(value, list) else [value]
        for v in vals:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if (self.lo is not None and v < self.lo) or (self.hi is not None and v > self.hi):
                    raise ParameterError(bad)
        if self.check is not None:
            msg = self.check(value)
            if msg:
                raise ParameterError(f"{where}{self.name} = {value!r}: {msg}")
        return value


def did_you_mean(name: str, known) -> str:
    """``"; did you mean 'X'?"`` for the closest of ``known`` to a misspelt ``name``
    (difflib's close matches), else an empty string."""
    import difflib  # on a refusal only: not at every node's start

    close = difflib.get_close_matches(name, list(known), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def validate(specs, values: dict, where: str = "") -> dict:
    """Validated values of a parameter-file section (defaults filled in).

    Unknown keys are refused, so that a misspelt parameter never goes unseen.
    """
    by_name = {s.name: s for s in specs}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ParameterError(
            f"{where}unknown parameter {unknown[0]!r} = {values[unknown[0]]!r}"
            f"{did_you_mean(unknown[0], by_name)}; known: {', '.join(sorted(by_name))}"
        )
    return {s.name: s.validate(values.get(s.name, s.default), where) for s in specs}


def tunable(spec: ParamSpec) -> ParamSpec:
    """``spec``, tunable on a running node."""
    return replace(spec, tunable=True)


def odd_positive(v) -> str | None:
    """Refuse what is not a positive odd integer (a ParamSpec check)."""
    return None if v >= 1 and v % 2 == 1 else "must be a positive odd integer"


def declare(node, specs) -> dict:
    """Declare ``specs`` on a rclpy node and return the validated values.

    Range and type errors raise :class:`ParameterError` with the node name,
    the parameter, the value and the allowed range.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    where = f"{node.get_name()}: "
    overrides = getattr(node, "_parameter_overrides", {})
    values = {}
    for s in specs:
        what = "tunable" if s.tunable else "structural: fixed at start-up"
        desc = ParameterDescriptor(
            name=s.name,
            description=f"{s.description} (allowed: {s.rule()}; {what})",
            read_only=not s.tunable,
        )
        if s.kind is float and (s.lo is not None or s.hi is not None):
            desc.floating_point_range = [
                FloatingPointRange(
                    from_value=-1e308 if s.lo is None else float(s.lo),
                    to_value=1e308 if s.hi is None else float(s.hi),
                    step=0.0,
                )
            ]
        elif s.kind is int and (s.lo is not None or s.hi is not None):
            desc.integer_range = [
                IntegerRange(
                    from_value=-(2**62) if s.lo is None else int(s.lo),
                    to_value=2**62 if s.hi is None else int(s.hi),
                    step=1,
                )
            ]
        if s.name in overrides:
            raw = overrides[s.name].value
            if s.kind is float and isinstance(raw, int) and not isinstance(raw, bool):
                # a YAML "13" for a double parameter: accept it as 13.0
                from rclpy.parameter import Parameter

                overrides[s.name] = Parameter(s.name, Parameter.Type.DOUBLE, float(raw))
            elif s.kind is str and isinstance(raw, int) and not isinstance(raw, bool):
                # a YAML 8765 (``-p live:=8765``, a launch argument) for a string parameter:
                # ROS types it as an integer; taken as the text "8765"
                from rclpy.parameter import Parameter

                overrides[s.name] = Parameter(s.name, Parameter.Type.STRING, str(raw))
            # validate first: our message names the value and the range
            s.validate(overrides[s.name].value, where)
        try:
            p = node.declare_parameter(s.name, s.default, desc)
        except Exception as exc:  # rclpy type or range refusal
            raise ParameterError(f"{where}{s.name}: {exc}") from None
        values[s.name] = s.validate(p.value, where)
    known = {s.name for s in specs} | {"use_sim_time"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ParameterError(
            f"{where}unknown parameter {unknown[0]!r}{did_you_mean(unknown[0], known)}; "
            f"known: {', '.join(sorted(known))}"
        )
    return values
