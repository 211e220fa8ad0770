"""What every node of the graph shares: start-up, lockstep input matching,
waiting for subscribers, and a ``main`` that spins and shuts down cleanly.

The EventsExecutor of this rclpy busy-loops in ``spin()``; nodes are driven
with ``spin_until_future_complete(finished, timeout_sec=...)`` instead, which
runs every callback in C++ until the node has finished or a signal came: the
SIGINT and SIGTERM handlers complete the same future (from a helper thread:
the handler can interrupt this thread inside the future's own lock), so every
node stops promptly on either, after the callback that was running.

rclpy is imported in :func:`run` only (0.2 s that the engine, which imports
these helpers through the launcher, never needs).
"""

from __future__ import annotations

import signal
import sys
import threading
import time

from .contract import RECORDER, TOPICS, qos
from .params import ParameterError, ParamSpec, declare


class StampMatcher:
    """Collects the inputs of one node by stamp and calls ``on_complete(t_ns, inputs)``
    once every named input stamped ``t_ns`` has arrived (never by arrival order)."""

    def __init__(self, names, on_complete):
        self.names = tuple(names)
        self.pending: dict[int, dict] = {}
        self.on_complete = on_complete

    def put(self, name, t_ns, value):
        slot = self.pending.setdefault(t_ns, {})
        slot[name] = value
        if len(slot) == len(self.names):
            del self.pending[t_ns]
            self.on_complete(t_ns, slot)


class Finishable:
    """Mixin of the nodes that end by themselves: setting ``done`` also completes
    ``finished`` (a ``rclpy.task.Future`` that :func:`run` spins on), if one is set."""

    _done = False
    finished = None

    @property
    def done(self) -> bool:
        return self._done

    @done.setter
    def done(self, value: bool):
        self._done = bool(value)
        if value and self.finished is not None and not self.finished.done():
            self.finished.set_result(True)


def spin_until(executor, future, poll_s: float = 0.05):
    """Run callbacks until ``future`` is done; returns at least every ``poll_s`` while idle
    (a busy graph runs on in C++, and ends when ``future`` completes)."""
    executor.spin_until_future_complete(future, timeout_sec=poll_s)


STOP = threading.Event()
"""Set when the process got SIGINT or SIGTERM; long loops inside a callback check it."""


def expected_subscribers(topic, with_recorder: bool, with_consumers: bool = True) -> int:
    return (len(topic.consumers) if with_consumers else 0) + (1 if with_recorder else 0)


def make_publishers(node, topics, with_recorder: bool, with_consumers: bool = True):
    """Publishers for ``topics`` plus the subscriber count each one waits for."""
    return {
        t.name: (
            node.create_publisher(t.msg_class, t.name, qos()),
            expected_subscribers(t, with_recorder, with_consumers),
        )
        for t in topics
    }


def raw_publish(publisher):
    """``publisher.publish`` for CDR bytes, without its per-call type checks (half its
    cost, on the hot path of every node)."""
    return publisher.handle.publish_raw


def subscribers_matched(pubs) -> bool:
    return all(p.get_subscription_count() >= n for p, n in pubs.values())


def wait_matched(pubs, timeout_s: float, node_name: str):
    """Block until every publisher has its subscribers (discovery is done by DDS
    threads, so this may run inside a callback). Raises TimeoutError."""
    end = time.monotonic() + timeout_s
    while not subscribers_matched(pubs):
        if time.monotonic() > end:
            missing = [
                f"{name} ({p.get_subscription_count()}/{n})"
                for name, (p, n) in pubs.items()
                if p.get_subscription_count() < n
            ]
            raise TimeoutError(
                f"{node_name}: no subscribers after {timeout_s} s on {', '.join(missing)}"
            )
        time.sleep(0.002)


class OutputPublisher:
    """A control node's output: before its first message it waits, once, until the
    topic's subscribers (its consumers, the recorder) are matched; then it publishes
    CDR bytes. ``p`` holds the node's :func:`recorder_param_specs` values."""

    def __init__(self, node, topic, p: dict):
        self.pubs = make_publishers(
            node, (topic,), p["wait_for_recorder"], p["wait_for_consumers"]
        )
        self.pub = self.pubs[topic.name][0]
        self._publish = raw_publish(self.pub)
        self.timeout, self.node_name = p["startup_timeout_s"], node.get_name()
        self.matched = False

    def publish(self, raw: bytes):
        if not self.matched:
            wait_matched(self.pubs, self.timeout, self.node_name)
            self.matched = True
        self._publish(raw)


def declare_with_algorithm(node, specs_for):
    """Declare a controller's parameters: ``law_modules`` and ``algorithm`` first (they
    select the law's own parameters), then those specs and :func:`recorder_param_specs`.

    Returns (the law's validated parameters, every validated parameter)."""
    first = {}
    for spec in specs_for({})[:2]:  # algorithm, law_modules
        node.declare_parameter(spec.name, spec.default)
        first[spec.name] = node.get_parameter(spec.name).value
        node.undeclare_parameter(spec.name)
    specs = specs_for(first, f"{node.get_name()}: ")
    p = declare(node, specs + recorder_param_specs())
    return {s.name: p[s.name] for s in specs}, p


def subscribe_raw(node, topic, callback):
    """Subscribe to a contract topic; ``callback(raw)`` gets the CDR bytes
    (decoded with :mod:`stepper_interfaces.cdr`, no Python message is built)."""
    return node.create_subscription(topic.msg_class, topic.name, callback, qos(), raw=True)


def recorder_param_specs():
    return (
        ParamSpec(
            "wait_for_recorder",
            False,
            "wait at start-up until the bag recorder subscribes "
            "to every output (the launcher sets it)",
        ),
        ParamSpec(
            "wait_for_consumers",
            True,
            "wait at start-up until the nodes of the contract that "
            "consume each output subscribe (off: e.g. re-filtering a replayed bag)",
        ),
        ParamSpec(
            "startup_timeout_s",
            60.0,
            "wall time to wait for subscribers at start-up [s]",
            0.1,
            3600.0,
        ),
    )


def _complete(future, value):
    if not future.done():
        future.set_result(value)


def run(node_factory, args=None) -> int:
    """Create the node, spin it until it is done or signalled, shut down; exit status.

    A :class:`ParameterError` at start-up is printed (it names the parameter,
    the value and the rule) and gives exit status 2.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    stop = {"signal": None}
    wake = Future()

    def on_signal(signum, _frame):
        stop["signal"] = signum
        STOP.set()
        # The handler may run while this thread holds the future's (non-reentrant) lock, e.g.
        # inside spin_until_future_complete's add_done_callback: complete it from another thread.
        threading.Thread(target=_complete, args=(wake, signum), daemon=True).start()

    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    status = 0
    try:
        node = node_factory()
        if isinstance(node, Finishable):
            node.finished = wake
        ex = EventsExecutor()
        ex.add_node(node)
        while stop["signal"] is None and not getattr(node, "done", False) and rclpy.ok():
            spin_until(ex, wake)
        status = getattr(node, "exit_status", 0)
        if stop["signal"] is not None and hasattr(node, "on_stop"):
            node.on_stop()  # a signal is a clean stop: status stays 0
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 130
    except TimeoutError as exc:
        print(f"error: {exc}", file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


def main_for(node_factory):
    """A console-script ``main`` for a node class."""

    def main(args=None):
        sys.exit(run(node_factory, args))

    return main


__all__ = [
    "Finishable",
    "spin_until",
    "StampMatcher",
    "make_publishers",
    "wait_matched",
    "subscribe_raw",
    "run",
    "main_for",
    "RECORDER",
    "TOPICS",
]
