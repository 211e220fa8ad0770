"""``bag_recorder``: records every topic of the graph into a rosbag2 MCAP bag.

A stand-in for ``ros2 bag record`` on machines without rosbag2: raw (CDR)
subscriptions, reliable + keep-all so that nothing is lost, and every
message logged at its simulated stamp. The subscriptions append the bytes to
a list per topic (no Python runs per message); every ``DRAIN_S`` the messages
that came are written at once, merged by stamp. With ``stop_after_s`` > 0 it
closes the bag and exits once every per-step topic has reached that stamp.
Progress (simulated seconds) is printed on stdout as ``progress <t>`` lines.
"""

from __future__ import annotations

import contextlib
import json
import sys

import numpy as np
from rclpy.node import Node

from stepper_interfaces import contract as c
from stepper_interfaces.cdr import joined, stamps_of
from stepper_interfaces.live import applied_change
from stepper_interfaces.node_utils import DRAIN_S, Finishable, main_for, subscribe_inboxes
from stepper_interfaces.params import ParameterError, ParamSpec, declare
from stepper_sim.bags.writer import BagWriter
from stepper_sim.errors import write_error_line
from stepper_sim.liveview import DEFAULT_RATE_HZ, LiveView, parse_address


def _address_check(v):
    if not v:
        return None
    try:
        parse_address(v)
    except ValueError as exc:
        return str(exc)
    return None


def _run_info_check(v):
    if not v:
        return None
    try:
        doc = json.loads(v)
    except ValueError as exc:
        return f"not JSON: {exc}"
    return None if isinstance(doc, dict) else "must be a JSON object"


RECORDER_PARAMS = (
    ParamSpec(
        "bag_path",
        "",
        "folder of the bag to create (must not exist)",
        check=lambda v: None if v else "must name a folder",
    ),
    ParamSpec(
        "stop_after_s",
        0.0,
        "close the bag once every per-step topic reached this "
        "simulated time [s]; 0: record until stopped",
        0.0,
        1e6,
    ),
    ParamSpec("compress", True, "zstd chunk compression of the MCAP file"),
    ParamSpec(
        "run_info",
        "",
        "JSON object of strings stored in the bag's metadata (custom_data): the command, "
        "the controller set, the parameter files and every node's parameters "
        "(stepper_sim.specs.RunSpec.run_info); empty: none",
        check=_run_info_check,
    ),
    ParamSpec("topics", [""], "topics to record (empty: every topic of the graph)"),
    ParamSpec("progress_interval_s", 0.5, "simulated time between progress lines [s]", 1e-3, 1e6),
    ParamSpec(
        "live",
        "",
        "serve every recorded topic to Foxglove at [HOST:]PORT (foxglove-sdk WebSocket "
        "server, 127.0.0.1 unless a host is named); empty: no live view",
        check=_address_check,
    ),
    ParamSpec(
        "live_rate_hz",
        DEFAULT_RATE_HZ,
        "messages a second of each topic served to the live view [Hz]",
        0.01,
        4000.0,
    ),
)


def applied_events(raws) -> list[tuple[int, str, bytes, tuple]]:
    """Of the ``/parameter_events`` messages that came, the changes the graph's nodes
    applied (not their start-up declarations, nor another node's events): (stamp [ns],
    node, CDR bytes, the (name, value) pairs) each."""
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.serialization import deserialize_message

    out = []
    for raw in raws:
        ch = applied_change(deserialize_message(raw, ParameterEvent), c.GRAPH_NODES)
        if ch is not None:
            out.append((ch.t_ns, ch.node, raw, ch.values))
    return out


class BagRecorderNode(Finishable, Node):
    """Records every contract topic into a rosbag2 MCAP bag."""

    def __init__(self):
        super().__init__(c.RECORDER)
        p = declare(self, RECORDER_PARAMS)
        info = {str(k): str(v) for k, v in json.loads(p["run_info"] or "{}").items()}
        names = p["topics"]
        unknown = sorted(set(names) - set(c.TOPIC_BY_NAME))
        if unknown:
            raise ParameterError(f"{c.RECORDER}: topics = {unknown}: not topics of the graph")
        topics = [t for t in c.TOPICS if not names or t.name in names]
        self.stop_ns = round(p["stop_after_s"] * 1e9) if p["stop_after_s"] > 0 else None
        if self.stop_ns is not None:  # the stamp of the step at or just past stop_after_s
            self.stop_cut = -(-self.stop_ns // c.SAMPLE_TIME_NS) * c.SAMPLE_TIME_NS
        self.progress_ns = round(p["progress_interval_s"] * 1e9)
        self.next_progress = 0  # stamp [ns] of the next progress line (a multiple of the interval)
        self.last = {t.name: -1 for t in topics if t.per_step}  # latest stamp of each [ns]
        self.held = []  # applied parameter changes not written yet: (stamp, node, bytes)
        self.sim_t = 0.0
        self.on_progress = lambda t: print(f"progress {t:.3f}", flush=True)
        self.on_closed = lambda text: print(text, flush=True)
        self.on_error = lambda text: print(f"error: {text}", file=sys.stderr, flush=True)
        self.done = False
        self.exit_status = 0
        self.error_text = ""
        # each message is appended to its topic's inbox as it comes (the callback is the
        # list's append: no Python runs per message), and written every DRAIN_S. The
        # subscriptions come first, with the node: the other nodes take the recorder's
        # subscriptions seen within 1 s of the node as the topics it records
        # (node_utils.RECORDER_TOPICS_S), and opening the bag takes a noticeable part of
        # that, more on a loaded machine
        self.topics = topics
        self.inbox = subscribe_inboxes(self, topics)
        self.bag = BagWriter(p["bag_path"], topics, p["compress"], info)
        self.timer = self.create_timer(DRAIN_S, self._drain_or_fail)
        self.live = LiveView(self, topics, p["live"], p["live_rate_hz"]) if p["live"] else None
        if self.live is not None:
            self.get_logger().info(f"live view on port {self.live.port} (foxglove.sdk.v1)")
        self.get_logger().info(f"recording {len(topics)} topics into {p['bag_path']}")

    def _fail(self, exc: OSError):
        """A write that failed: one line on stderr, the bag closed as far as it goes (left
        for ``stepper bag repair``), exit status 1."""
        path = self.bag.path
        hint = f"the partial bag is left for `stepper bag repair {path}`"
        self.error_text = write_error_line("the bag", path, exc, hint)
        self.on_error(self.error_text)
        self._stop_live()
        with contextlib.suppress(OSError):
            self.bag.close()
        self.bag.closed = True
        self.exit_status = 1
        self.done = True

    def _drain_or_fail(self):
        try:
            self.drain()
        except OSError as exc:
            self._fail(exc)

    def drain(self, closing: bool = False):
        """Write the messages that came since the last call, then the progress line and,
        once every per-step topic has reached ``stop_after_s``, the end of the bag (its
        messages past that step are not written)."""
        batches = []
        for topic in self.topics:
            box = self.inbox[topic.name]
            if topic is c.PARAMETER_EVENTS:  # held until every node has passed its step
                applied = applied_events(box)
                box.clear()
                self.held += applied
                if self.live is not None and applied:  # its subscribed clients are told
                    self.live.changed([(e[1], e[3]) for e in applied])
                events = self._ready_events(closing)
                if events:
                    batches.append(events)
                continue
            if box:
                payload, lengths = joined(box)
                t = stamps_of(topic, payload, lengths)
                if self.stop_ns is not None and t.max() > self.stop_cut:
                    keep = t <= self.stop_cut
                    t = t[keep]
                    payload, lengths = joined([r for r, k in zip(box, keep) if k])
                box.clear()
                if len(t):
                    batches.append((topic.name, t, payload, lengths))
        if self.done or not batches:
            return
        self.bag.write_many(batches)
        if self.live is not None:
            for batch in batches:
                self.live.forward(*batch)
        for name, t, _, _ in batches:
            if name in self.last:
                self.last[name] = max(self.last[name], int(t.max()))
        t_ns = max(int(b[1].max()) for b in batches)
        if t_ns >= self.next_progress:
            self.sim_t = t_ns * 1e-9
            self.on_progress(self.sim_t)
            self.next_progress = (t_ns // self.progress_ns + 1) * self.progress_ns
        if not closing and self.stop_ns is not None and min(self.last.values()) >= self.stop_ns:
            self.close()

    def _ready_events(self, closing: bool):
        """The batch of the held parameter events whose step every per-step topic has
        passed (all of them when closing), by stamp and, of one stamp, by node (one
        node's in the order it published them): the order the engine writes them in."""
        passed = min(self.last.values(), default=-1)
        ready = sorted((e for e in self.held if closing or e[0] < passed), key=lambda e: e[:2])
        if not ready:
            return None
        self.held = [e for e in self.held if not (closing or e[0] < passed)]
        if self.stop_ns is not None:
            ready = [e for e in ready if e[0] <= self.stop_cut]
        payload, lengths = joined([e[2] for e in ready])
        return c.PARAMETER_EVENTS.name, np.array([e[0] for e in ready], np.int64), payload, lengths

    def _stop_live(self):
        if self.live is not None:
            self.live.stop()
            self.live = None

    def close(self):
        self._stop_live()
        if not self.bag.closed:
            try:
                self.drain(closing=True)
                self.bag.close()
            except OSError as exc:
                self._fail(exc)
                return
            counts = ", ".join(f"{k} {v}" for k, v in self.bag.counts.items())
            self.on_closed(f"closed {self.bag.path}: {counts}")
        self.done = True

    def on_stop(self):
        self.close()

    def destroy_node(self):
        self.close()
        super().destroy_node()


main = main_for(BagRecorderNode)

if __name__ == "__main__":
    main()
