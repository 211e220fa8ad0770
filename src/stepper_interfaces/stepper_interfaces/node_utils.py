"""What every node of the graph shares: start-up, lockstep input matching,
waiting for subscribers, and a ``main`` that spins and shuts down cleanly.

The EventsExecutor of this rclpy busy-loops in ``spin()``; nodes are driven
with ``spin_until_future_complete(finished, timeout_sec=...)`` instead, which
runs every callback in C++ until the node has finished or a signal came: the
SIGINT and SIGTERM handlers complete the same future (from a helper thread:
the handler can interrupt this thread inside the future's own lock), so every
node stops promptly on either, after the callback that was running.

rclpy is imported in :func:`run` only: the engine, which imports these helpers
through the launcher, never needs it.
"""

from __future__ import annotations

import signal
import sys
import threading
import time

from .contract import RECORDER, qos
from .params import ParameterError, ParamSpec, declare


class StampMatcher:
    """Collects the inputs of one node by stamp and calls ``on_complete(t_ns, inputs)``
    once every named input stamped ``t_ns`` has arrived (never by arrival order).

    ``put(name, t_ns, value)`` takes one input (a closure: it runs for every message)."""

    def __init__(self, names, on_complete):
        self.names = tuple(names)
        self.pending: dict[int, dict] = {}
        pending, n, get = self.pending, len(self.names), self.pending.get

        def put(name, t_ns, value):
            slot = get(t_ns)
            if slot is None:
                slot = pending[t_ns] = {}
            slot[name] = value
            if len(slot) == n:
                del pending[t_ns]
                on_complete(t_ns, slot)

        self.put = put


class Finishable:
    """Mixin of the nodes that end by themselves, or with an error: setting ``done`` also
    completes ``finished`` (a ``rclpy.task.Future`` that :func:`run` spins on), if one is
    set; :meth:`fail` ends the node with one line and a non-zero exit status."""

    _done = False
    finished = None
    exit_status = 0
    error_text = ""

    def fail(self, text: str, status: int = 1):
        """End with ``text`` (logged as one error line) and exit status ``status``."""
        self.error_text = text
        self.get_logger().error(text)
        self.exit_status = status
        self.done = True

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


def close(executor, nodes):
    """Shut ``executor`` down, then destroy ``nodes`` in their order.

    In this order the executor clears the DDS callbacks it set on the nodes' entities while
    they exist; destroyed first, the entities were torn down again when the executor was
    freed, which could hang a process on its way out (busy, holding the GIL, in an event
    handler's exit) after a clean stop."""
    if executor is not None:
        executor.shutdown()
    for n in nodes:
        n.destroy_node()


STOP = threading.Event()
"""Set when the process got SIGINT or SIGTERM; long loops inside a callback check it."""


class Stopped(Exception):
    """SIGINT or SIGTERM came while a node waited inside a callback (:data:`STOP`)."""


class PublishError(RuntimeError):
    """A message that could not be published, in one line naming the topic and its
    subscribers (:func:`raw_publish`)."""


PUBLISH_TIMEOUT_S = 30.0
"""Default wall time a message may wait for a subscriber that takes none [s]."""

BLOCKED_LOG_S = 3.0
"""Wall time between two lines of a publisher that waits for a subscriber [s]."""


def raw_publish(publisher, node=None, timeout_s: float = PUBLISH_TIMEOUT_S):
    """``publisher.publish`` for CDR bytes, without its per-call type checks (half its
    cost, on the hot path of every node), that waits for a subscriber which is behind.

    A reliable keep-all writer keeps every message until each subscriber has acknowledged
    it; a subscriber whose callback does not return (one waiting at start-up, or a slow
    one) stops acknowledging once its own history is full, the writer's history fills in
    turn, and Fast DDS then gives up a write after its blocking time (100 ms) with
    "cannot publish data". That is back-pressure, not a fault: the write is tried again
    until it goes through, for up to ``timeout_s`` of wall time, saying every
    :data:`BLOCKED_LOG_S` whom it waits for; then :class:`PublishError`, one line naming the
    topic and the subscribers ``node`` sees on it. A signal meanwhile raises
    :class:`Stopped`."""
    raw = publisher.handle.publish_raw

    def publish(data: bytes):
        try:
            raw(data)
        except Exception as exc:  # rclpy's RCLError
            _publish_blocked(raw, data, publisher, node, exc, timeout_s)

    return publish


def _publish_blocked(raw, data, publisher, node, exc, timeout_s):
    start = last_log = time.monotonic()
    while "cannot publish data" in str(exc):  # the writer's history is full
        if STOP.is_set():
            raise Stopped(publisher.topic_name) from None
        now = time.monotonic()
        if now - start > timeout_s:
            break
        if node is not None and now - last_log >= BLOCKED_LOG_S:
            last_log = now
            node.get_logger().warning(
                f"{publisher.topic_name}: waiting {now - start:.0f} s for "
                f"{_subscribers(publisher, node)} to take its messages"
            )
        try:
            raw(data)
            return
        except Exception as again:
            exc = again
    raise PublishError(
        f"cannot publish on {publisher.topic_name}: no subscriber took a message for "
        f"{time.monotonic() - start:.1f} s (subscribers: {_subscribers(publisher, node)}; "
        f"{str(exc).splitlines()[0]})"
    ) from None


def wait_for_acks(publishers, node=None, timeout_s: float = PUBLISH_TIMEOUT_S):
    """Wait until every subscriber has taken every message of ``publishers`` into its
    history (acknowledged it).

    A reliable writer keeps each message until then, and a node that ends first takes the
    rest with it: a subscriber that is behind would never get them. So a node that ends its
    run waits here, as long as a message may wait for a subscriber that takes none
    (``timeout_s``, the node's ``publish_timeout_s``), saying every :data:`BLOCKED_LOG_S`
    whom it waits for; then :class:`PublishError`, one line naming the topic and its
    subscribers. A signal meanwhile raises :class:`Stopped`."""
    from rclpy.duration import Duration

    start = last_log = time.monotonic()
    for pub in publishers:
        while not pub.wait_for_all_acked(Duration(seconds=0.25)):
            if STOP.is_set():
                raise Stopped(pub.topic_name)
            now = time.monotonic()
            if now - start > timeout_s:
                raise PublishError(
                    f"cannot end on {pub.topic_name}: its last messages were not taken in "
                    f"{now - start:.1f} s (subscribers: {_subscribers(pub, node)})"
                )
            if node is not None and now - last_log >= BLOCKED_LOG_S:
                last_log = now
                node.get_logger().warning(
                    f"{pub.topic_name}: waiting {now - start:.0f} s for "
                    f"{_subscribers(pub, node)} to take its last messages"
                )


def _subscribers(publisher, node) -> str:
    try:
        infos = node.get_subscriptions_info_by_topic(publisher.topic_name)
        subs = sorted({i.node_name for i in infos})
    except Exception:  # no node given, or the graph cannot be read now
        subs = []
    return ", ".join(subs) if subs else "none left"


def guarded(node, callback):
    """``callback`` for a subscription or a timer of ``node`` (a :class:`Finishable`): a
    :class:`PublishError` or a start-up :class:`TimeoutError` ends the node with its one line
    (:meth:`Finishable.fail`) instead of leaving the executor, which would log it as a
    fatal error with a traceback; :class:`Stopped` returns (the signal stops the node)."""

    def call(*args):
        try:
            return callback(*args)
        except Stopped:
            return None
        except (PublishError, TimeoutError) as exc:
            node.fail(str(exc))
            return None

    return call


def recorder_present(node) -> bool:
    """Whether a bag recorder node is in the graph."""
    return RECORDER in node.get_node_names()


def recorded_topics(node) -> set[str] | None:
    """The topics the bag recorder of the graph subscribes to; None while none is visible
    yet (it subscribes to all of them at start-up, before it spins)."""
    try:
        subs = node.get_subscriber_names_and_types_by_node(RECORDER, "/")
    except Exception:  # the node left the graph between the two looks
        return None
    return {name for name, _ in subs} or None


def not_ready(node, pub, topic_name: str, need=()) -> str | None:
    """Why ``pub`` may not publish its first message on ``topic_name`` yet, or None.

    Ready once every node named in ``need`` (its consumers, and the bag recorder where it
    is expected: :meth:`StartupGate.pending`) subscribes to the topic, and ``pub`` has
    matched every subscription the graph knows. Subscribers are told apart by node name,
    not counted: a count is reached as well by the recorder alone, and a first message
    sent before a consumer matched is lost for it (volatile durability), which stalled the
    lockstep graph at step 0.
    """
    infos = node.get_subscriptions_info_by_topic(topic_name)
    missing = sorted(set(need) - {i.node_name for i in infos})
    matched = pub.get_subscription_count()
    if not missing and matched >= len(infos):
        return None
    text = f"{topic_name}: {matched} subscriber(s) matched of {len(infos)} in the graph"
    if need:
        text += f", expecting {', '.join(sorted(need))}"
    return text + (f"; not yet: {', '.join(missing)}" if missing else "")


RECORDER_TOPICS_S = 1.0
"""How long after a recorder appears a node takes its visible subscriptions as the topics it
records (before that, it is expected on every topic) [s]."""

DISCOVERY_SETTLE_S = 3.5
"""How long from its first input message a node gives DDS to discover a bag recorder before
its first message without one [s]."""


class StartupGate:
    """What a node waits for before its first message: its publishers ready (:func:`not_ready`).

    ``pubs`` maps topic name -> (publisher, consumer node names). :meth:`pending` says what
    is missing; :meth:`log` reports it every ``every_s`` of wall time; :meth:`wait` blocks
    until ready (discovery runs in DDS threads, so this may run inside a callback).
    """

    def __init__(self, node, pubs: dict, timeout_s: float, every_s: float = 3.0):
        self.node, self.pubs, self.timeout = node, pubs, timeout_s
        self.every = every_s
        self.started = self.last_log = time.monotonic()
        self.open = False
        self.recorder_seen = None  # when this node first saw a recorder
        self.first_input = None  # when this node got its first message (subscribe_raw)

    def pending(self, recorder: bool | None = None) -> list[str]:
        """What is still missing (empty: ready); ``recorder``: whether a recorder is in the
        graph, if the caller looked already (one look for every topic).

        A recorder in the graph is expected on every topic until :data:`RECORDER_TOPICS_S`
        after this node first saw it, then on the topics it is seen to subscribe to (it may
        record a few only)."""
        if recorder is None:
            recorder = recorder_present(self.node)
        recorded = None  # the topics of the recorder; None: expected on every topic
        if recorder:
            if self.recorder_seen is None:
                self.recorder_seen = time.monotonic()
            # its subscriptions are discovered one by one: looked up once they have settled
            if time.monotonic() - self.recorder_seen >= RECORDER_TOPICS_S:
                recorded = recorded_topics(self.node)
        reasons = []
        for name, (pub, consumers) in self.pubs.items():
            need = set(consumers)
            if recorder and (recorded is None or name in recorded):
                need.add(RECORDER)
            reasons.append(not_ready(self.node, pub, name, need))
        return [r for r in reasons if r]

    def log(self, reasons, extra: str = ""):
        """Log the reasons of the wait every few seconds; TimeoutError past the timeout."""
        now = time.monotonic()
        if now - self.started > self.timeout:
            raise TimeoutError(
                f"not ready after {self.timeout} s (startup_timeout_s): " + "; ".join(reasons)
            )
        if now - self.last_log >= self.every:
            self.last_log = now
            self.node.get_logger().info("waiting at start-up: " + "; ".join(reasons) + extra)

    def wait(self, settle_s: float = DISCOVERY_SETTLE_S):
        """Block until ready (once; later calls return at once).

        A node that sees no bag recorder waits until ``settle_s`` after its first input
        message (or its start, without one): DDS may take that long to discover a recorder
        that is there (a participant whose first announcements were missed is found at the
        next one, 3 s later). It counts from the first input rather than from the node's
        start, because a recorder started after the node, which the plant found for step
        0, would otherwise be missed by a controller started long enough before, and lose
        its first messages. The first inputs of every node come with step 0, so their
        waits overlap.
        """
        since = self.first_input if self.first_input is not None else self.started
        while not self.open:
            present = recorder_present(self.node)
            reasons = self.pending(present)
            young = time.monotonic() - since < settle_s
            if not reasons and (present or not young):
                self.open = True
                return
            if STOP.is_set():
                raise Stopped("start-up")
            self.log(
                reasons
                or [
                    f"giving DDS {settle_s:g} s from start-up to discover a "
                    f"{RECORDER}, if there is one"
                ]
            )
            time.sleep(0.002)


def make_publishers(node, topics, with_consumers: bool = True) -> dict:
    """Publishers for ``topics``: name -> (publisher, consumer node names it waits for)."""
    return {
        t.name: (
            node.create_publisher(t.msg_class, t.name, qos()),
            t.consumers if with_consumers else (),
        )
        for t in topics
    }


class OutputPublisher:
    """A control node's output: before its first message it waits, once, until its
    consumers and the recorder (if there is one) are matched (:class:`StartupGate`);
    then it publishes CDR bytes. ``p`` holds the node's :func:`startup_param_specs` values."""

    def __init__(self, node, topic, p: dict):
        pubs = make_publishers(node, (topic,), p["wait_for_consumers"])
        self.pub = pubs[topic.name][0]
        self._publish = raw_publish(self.pub, node, p["publish_timeout_s"])
        self.gate = StartupGate(node, pubs, p["startup_timeout_s"])

    def publish(self, raw: bytes):
        """Publish CDR bytes (the first call waits for the subscribers; later calls go to
        the raw publish itself)."""
        self.gate.wait()
        self.publish = self._publish
        self._publish(raw)


def declare_with_algorithm(node, specs_for):
    """Declare a controller's parameters: ``law_modules`` and ``algorithm`` first (they
    select the law's own parameters), then those specs and :func:`startup_param_specs`.

    Returns (the controller's own specs, every spec declared, every validated value)."""
    first = {}
    for spec in specs_for({})[:2]:  # algorithm, law_modules
        node.declare_parameter(spec.name, spec.default)
        first[spec.name] = node.get_parameter(spec.name).value
        node.undeclare_parameter(spec.name)
    specs = specs_for(first, f"{node.get_name()}: ")
    every = specs + startup_param_specs()
    return specs, every, declare(node, every)


def subscribe_raw(node, topic, callback, gate: StartupGate | None = None):
    """Subscribe to a contract topic; ``callback(raw)`` gets the CDR bytes
    (decoded with :mod:`stepper_interfaces.cdr`, no Python message is built), and is
    :func:`guarded`. With ``gate``, the time of the first message is kept in
    ``gate.first_input`` (:meth:`StartupGate.wait`)."""
    callback = guarded(node, callback)
    if gate is not None:
        inner = callback

        def callback(raw):  # the first message only: then the callback itself runs
            if gate.first_input is None:
                gate.first_input = time.monotonic()
            sub.callback = inner
            inner(raw)

    sub = node.create_subscription(topic.msg_class, topic.name, callback, qos(), raw=True)
    # rclpy's EventsExecutor calls the callback of one event, which may stand for many
    # messages, through a borrowed reference taken before the first: the first callback,
    # replaced while it runs, must outlive that event (freed, the next call crashed)
    sub.first_callback = callback
    return sub


DRAIN_S = 0.05
"""Wall time between two takes of what :func:`subscribe_inboxes` collected [s]: long enough
that the bag recorder writes many steps at a time, where its cost per message levels off."""


def subscribe_inboxes(node, topics) -> dict[str, list]:
    """Subscribe to contract topics without running Python per message: each subscription's
    callback is the ``append`` of its topic's list, which collects the CDR bytes as they
    come (the bag recorder's way; a timer takes them every :data:`DRAIN_S`). Returns topic
    name -> list."""
    inbox = {t.name: [] for t in topics}
    for t in topics:
        node.create_subscription(t.msg_class, t.name, inbox[t.name].append, qos(), raw=True)
    return inbox


def startup_param_specs():
    """The start-up parameters of every node of the loop, and its scheduled changes
    (:data:`stepper_interfaces.live.CHANGES`)."""
    from .live import CHANGES

    return (
        CHANGES,
        ParamSpec(
            "wait_for_consumers",
            True,
            "wait at start-up until the nodes of the contract that consume each output "
            "subscribe (off: e.g. controllers fed by a replayed bag, without the plant)",
        ),
        ParamSpec(
            "startup_timeout_s",
            60.0,
            "wall time to wait for subscribers at start-up [s]",
            0.1,
            3600.0,
        ),
        PUBLISH_TIMEOUT,
    )


PUBLISH_TIMEOUT = ParamSpec(
    "publish_timeout_s",
    PUBLISH_TIMEOUT_S,
    "wall time a message may wait for a subscriber that takes none (the last messages of "
    "a run too), before the node stops with an error naming the topic and the subscribers [s]",
    0.1,
    3600.0,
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
    node = ex = None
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
    except (TimeoutError, OSError, PublishError) as exc:  # an output that cannot be written
        print(f"error: {exc}", file=sys.stderr)
        status = 1
    finally:
        close(ex, [node] if node is not None else [])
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
    "close",
    "StampMatcher",
    "Stopped",
    "PublishError",
    "PUBLISH_TIMEOUT_S",
    "PUBLISH_TIMEOUT",
    "raw_publish",
    "wait_for_acks",
    "guarded",
    "recorder_present",
    "recorded_topics",
    "not_ready",
    "StartupGate",
    "make_publishers",
    "OutputPublisher",
    "declare_with_algorithm",
    "subscribe_raw",
    "DRAIN_S",
    "subscribe_inboxes",
    "startup_param_specs",
    "run",
    "main_for",
]
