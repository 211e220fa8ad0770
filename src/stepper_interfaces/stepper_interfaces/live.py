"""Parameters of a running node: tunable ones applied at a defined step, the rest refused.

A ROS client (``ros2 param set``, rqt_reconfigure, Foxglove's Parameters panel) sets a
parameter through the node's standard ``set_parameters`` services. rclpy refuses a
read-only (structural) parameter and a value of the wrong type or out of the declared
range itself; :class:`LiveParameters` then validates the value with the same
:class:`~stepper_interfaces.params.ParamSpec` that validated the parameter file, and has
the node's block build its new record from it, so that a value the block cannot take
(a Padé ``beta`` whose q_pi is not Hurwitz) is refused too, with a reason that names the
parameter, the value and the rule.

An accepted change takes effect at the first step whose inputs complete after it was
accepted: the node calls :meth:`LiveParameters.apply` with that step's stamp before it
computes the step. The change is then logged with its step and simulated time, and its
``rcl_interfaces/msg/ParameterEvent`` (the one rclpy built when it accepted the change,
held until then) is published on ``/parameter_events`` stamped with that step's
simulated time, which is what the bag recorder keeps. Its bytes are this package's own
(:func:`event_bytes`): an engine run that applies the same change writes the same bytes.
A run that replays a bag's changes, or ``--set-at`` ones,
hands them to the nodes as ``parameter_changes`` entries (:func:`change_entries`); the
node sets them itself at their step, through the same path.

rclpy is imported where a message is built.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Callable

from .contract import SAMPLE_TIME_NS, ns_to_step
from .params import ParameterError, ParamSpec

__all__ = [
    "CHANGES",
    "Change",
    "changed",
    "change_entries",
    "parse_entries",
    "event_bytes",
    "applied_change",
    "LiveParameters",
    "live_block",
]

CHANGES = ParamSpec(
    "parameter_changes",
    [""],
    "parameter changes this node applies at given steps, one JSON entry each, "
    "[step, [[name, value], ...]] (written by the launcher for --set-at and "
    "--changes-from); none by default",
)


@dataclass(frozen=True)
class Change:
    """One accepted change of one node: the step where it takes effect and its values.

    Attributes
    ----------
    step : int
        The step k, stamped t_k = k Ts.
    node : str
        The node's name.
    values : tuple of (str, value)
        Each parameter and its validated value, in the order they were set.
    """

    step: int
    node: str
    values: tuple

    @property
    def t_ns(self) -> int:
        """The stamp of its step [ns]."""
        return self.step * SAMPLE_TIME_NS


def change_entries(changes, node: str) -> list[str]:
    """The ``parameter_changes`` entries of ``node`` for ``changes`` (:class:`Change`)."""
    return [
        json.dumps([ch.step, [[n, v] for n, v in ch.values]]) for ch in changes if ch.node == node
    ]


def parse_entries(entries, where: str = "") -> dict[int, list[tuple]]:
    """step -> the value lists of the ``parameter_changes`` entries, in their order."""
    out: dict[int, list[tuple]] = {}
    for text in entries:
        try:
            step, values = json.loads(text)
            values = tuple((str(n), v) for n, v in values)
        except (ValueError, TypeError) as exc:
            raise ParameterError(f"{where}parameter_changes entry {text!r}: {exc}") from None
        if not isinstance(step, int) or step < 0:
            raise ParameterError(f"{where}parameter_changes entry {text!r}: step must be >= 0")
        out.setdefault(step, []).append(values)
    return out


def changed(specs: dict, current: dict, values, where: str = "") -> dict:
    """``current`` with ``values`` ((name, value) pairs) set, each validated by its spec:
    refused (:class:`ParameterError`) if it is not tunable, breaks its rule, or changes
    the number of values of a list."""
    new = dict(current)
    for name, raw in values:
        spec = specs.get(name)
        if spec is None or not spec.tunable:
            tunable = ", ".join(n for n, s in specs.items() if s.tunable)
            raise ParameterError(
                f"{where}{name} = {raw!r}: structural, fixed at start-up (tunable: {tunable})"
            )
        value = spec.validate(raw, where)
        old = new[name]
        if isinstance(old, list) and len(value) != len(old):
            raise ParameterError(
                f"{where}{name} = {value!r}: must keep its {len(old)} values (their number "
                f"is structural)"
            )
        new[name] = value
    return new


def _parameter(name: str, value):
    from rclpy.parameter import Parameter

    return Parameter(name, value=value)


def event_bytes(change: Change) -> bytes:
    """The CDR bytes of the ``ParameterEvent`` of an applied change, as its node publishes
    them: stamped with the step's simulated time, zero padding
    (:func:`~stepper_interfaces.cdr.encode_parameter_event`)."""
    from .cdr import encode_parameter_event

    return encode_parameter_event(change.t_ns, "/" + change.node, change.values)


def applied_change(msg, nodes) -> Change | None:
    """The :class:`Change` a ``ParameterEvent`` records, if it is a change that one of
    ``nodes`` applied (not a start-up declaration, nor another node's event)."""
    from rclpy.parameter import parameter_value_to_python

    name = msg.node.lstrip("/")
    if name not in nodes or not msg.changed_parameters:
        return None
    if msg.new_parameters or msg.deleted_parameters:
        return None
    t_ns = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
    values = tuple(
        (p.name, _plain(parameter_value_to_python(p.value))) for p in msg.changed_parameters
    )
    return Change(ns_to_step(t_ns), name, values)


def _plain(value):
    """A parameter's value as Python's own types (rclpy gives arrays as array.array)."""
    if isinstance(value, (str, bytes, bool, int, float)):
        return value
    return [v for v in value]


class _HeldEvents:
    """Stands in for rclpy's ``/parameter_events`` publisher of a node: the event rclpy
    builds when it accepts a change is held until the step where the change takes effect."""

    def __init__(self, live: LiveParameters):
        self.live = live

    def publish(self, msg):
        self.live._accepted(msg)


class LiveParameters:
    """The tunable parameters of a running node.

    Parameters
    ----------
    node : rclpy.node.Node
        The node, its parameters declared (:func:`~stepper_interfaces.params.declare`).
    specs : sequence of ParamSpec
        Every parameter it declared.
    values : dict
        Their validated values.
    retune : callable
        ``retune(values) -> apply``: builds the node's block for the whole validated
        ``values`` (raising :class:`ParameterError` if they make no valid block) and
        returns the function without arguments that puts it in place.
    """

    def __init__(self, node, specs, values: dict, retune: Callable[[dict], Callable[[], Any]]):
        from rclpy.parameter import Parameter

        self._parameter = Parameter
        self.node = node
        self.where = f"{node.get_name()}: "
        self.specs = {s.name: s for s in specs}
        self.values = dict(values)  # applied
        self.accepted = dict(values)  # applied, and accepted since
        self.retune = retune
        self.pending: list = []  # (event, apply) accepted, not applied yet
        self._next = None
        self.schedule = parse_entries(values.get(CHANGES.name, []), self.where)
        self.due = self._due()
        """The stamp [ns] from which :meth:`apply` has something to do (a node's per-step
        check is one comparison)."""
        self.publisher = node._parameter_event_publisher
        node._parameter_event_publisher = _HeldEvents(self)
        node.add_on_set_parameters_callback(self._on_set)

    def _due(self) -> float:
        if self.pending:
            return 0
        return min(self.schedule) * SAMPLE_TIME_NS if self.schedule else math.inf

    def _refuse(self, text: str):
        from rcl_interfaces.msg import SetParametersResult

        return SetParametersResult(successful=False, reason=text)

    def _on_set(self, params):
        """rclpy's check of a set: validated by ParamSpec, then built by the block."""
        from rcl_interfaces.msg import SetParametersResult

        try:
            new = changed(
                self.specs, self.accepted, [(p.name, p.value) for p in params], self.where
            )
            apply = self.retune(new)
        except ParameterError as exc:
            return self._refuse(str(exc))
        self._next = (new, apply)
        return SetParametersResult(successful=True)

    def _accepted(self, msg):
        if self._next is None:  # a declaration, not a change: nothing to record
            return
        self.accepted, apply = self._next
        self._next = None
        self.pending.append((msg, apply))
        self.due = 0

    def apply(self, t_ns: int):
        """Before the step stamped ``t_ns`` is computed: set the changes scheduled for it,
        then apply every accepted change, publish their events and log them."""
        step = ns_to_step(t_ns)
        for values in self.schedule.pop(step, ()):
            result = self.node.set_parameters_atomically(
                [self._parameter(n, value=v) for n, v in values]
            )
            if not result.successful:
                raise ParameterError(
                    f"{self.where}scheduled change at step {step}: {result.reason}"
                )
        for msg, apply in self.pending:
            apply()
            values = tuple(
                (p.name, _plain(self._parameter.from_parameter_msg(p).value))
                for p in msg.changed_parameters
            )
            self.publisher.publish(event_bytes(Change(step, self.node.get_name(), values)))
            text = ", ".join(f"{n} = {v!r}" for n, v in values)
            self.node.get_logger().info(f"applied {text} at step {step} (t = {t_ns * 1e-9:.4f} s)")
        self.pending.clear()
        self.values = dict(self.accepted)
        self.due = self._due()


def live_block(node, specs, values: dict, block, block_specs) -> LiveParameters:
    """:class:`LiveParameters` of ``node`` whose changes retune ``block`` (its ``retune``
    takes the values of ``block_specs``)."""
    names = [s.name for s in block_specs]
    return LiveParameters(node, specs, values, lambda v: block.retune({n: v[n] for n in names}))
