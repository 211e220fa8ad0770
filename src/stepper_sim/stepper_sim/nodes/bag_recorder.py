"""``bag_recorder``: records every topic of the graph into a rosbag2 MCAP bag.

A stand-in for ``ros2 bag record`` on machines without rosbag2: raw (CDR)
subscriptions, reliable + keep-all so that nothing is lost, and every
message logged at its simulated stamp. With ``stop_after_s`` > 0 it closes
the bag and exits once every per-step topic has reached that stamp.
Progress (simulated seconds) is printed on stdout as ``progress <t>`` lines.
"""

from __future__ import annotations

import json

from rclpy.node import Node

from stepper_interfaces import contract as c
from stepper_interfaces.cdr import stamp_reader
from stepper_interfaces.node_utils import Finishable, main_for
from stepper_interfaces.params import ParameterError, ParamSpec, declare
from stepper_sim.bags.writer import BagWriter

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
        "run_info_file",
        "",
        "JSON file of strings stored in the bag's metadata "
        "(custom_data): parameter files and command of the run",
    ),
    ParamSpec("topics", [""], "topics to record (empty: every topic of the graph)"),
    ParamSpec("progress_interval_s", 0.5, "simulated time between progress lines [s]", 1e-3, 1e6),
)


class BagRecorderNode(Finishable, Node):
    """Records every contract topic into a rosbag2 MCAP bag."""

    def __init__(self):
        super().__init__(c.RECORDER)
        p = declare(self, RECORDER_PARAMS)
        info = {}
        if p["run_info_file"]:
            with open(p["run_info_file"]) as f:
                info = {str(k): str(v) for k, v in json.load(f).items()}
        names = p["topics"]
        unknown = sorted(set(names) - set(c.TOPIC_BY_NAME))
        if unknown:
            raise ParameterError(f"{c.RECORDER}: topics = {unknown}: not topics of the graph")
        topics = [t for t in c.TOPICS if not names or t.name in names]
        self.bag = BagWriter(p["bag_path"], topics, p["compress"], info)
        self.stop_ns = round(p["stop_after_s"] * 1e9) if p["stop_after_s"] > 0 else None
        self.progress_ns = round(p["progress_interval_s"] * 1e9)
        self.next_progress = self.next_event = 0  # stamps [ns]: next progress line, next look
        self.last = {t.name: -1 for t in topics if t.per_step}  # stamps at or past stop_after_s
        self.sim_t = 0.0
        self.on_progress = lambda t: print(f"progress {t:.3f}", flush=True)
        self.on_closed = lambda text: print(text, flush=True)
        self.done = False
        self.exit_status = 0
        for topic in topics:
            self.create_subscription(
                topic.msg_class, topic.name, self._callback(topic), c.qos(), raw=True
            )
        self.get_logger().info(f"recording {len(topics)} topics into {p['bag_path']}")

    def _callback(self, topic):
        name, stamp, put = topic.name, stamp_reader(topic), self.bag.appender(topic.name)
        per_step = name in self.last

        def cb(raw):  # the hot path: one call per message of the run
            if self.done:
                return
            t_ns = stamp(raw)
            put(t_ns, raw)
            if t_ns >= self.next_event:
                self._event(name, per_step, t_ns)

        return cb

    def _event(self, name, per_step, t_ns):
        """A message at or past the next progress line or the stop stamp."""
        if t_ns >= self.next_progress:
            self.sim_t = t_ns * 1e-9
            self.on_progress(self.sim_t)
            self.next_progress = t_ns + self.progress_ns
        if self.stop_ns is not None and t_ns >= self.stop_ns and per_step:
            self.last[name] = t_ns
            if min(self.last.values()) >= self.stop_ns:
                self.close()
        self.next_event = min(self.next_progress, self.stop_ns or self.next_progress)

    def close(self):
        if not self.bag.closed:
            self.bag.close()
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
