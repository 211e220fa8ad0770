"""``bag_player``: publishes a recorded bag on its topics (a stand-in for ``ros2 bag play``).

Messages go out in recorded order, as the CDR bytes that were recorded, with
the recorded ``/clock`` among them, so that nodes following /clock see the
run as it happened. ``rate`` R > 0 paces them at R times real time; R = 0
publishes as fast as the subscribers take them, keeping the order.
"""

from __future__ import annotations

import time

from rclpy.node import Node

from stepper_interfaces import contract as c
from stepper_interfaces.node_utils import (
    PUBLISH_TIMEOUT,
    STOP,
    Finishable,
    PublishError,
    StartupGate,
    guarded,
    main_for,
    raw_publish,
    wait_for_acks,
)
from stepper_interfaces.params import ParameterError, ParamSpec, declare
from stepper_sim.bags.reader import open_bag

PLAYER_PARAMS = (
    ParamSpec(
        "bag_path", "", "bag folder to play", check=lambda v: None if v else "must name a bag"
    ),
    ParamSpec(
        "rate", 1.0, "playback speed, times real time; 0: as fast as possible, in order", 0.0, 1e6
    ),
    ParamSpec("topics", [""], "topics to play (empty: all the bag's topics)"),
    ParamSpec("start_s", 0.0, "first recorded time to play [s]", 0.0, 1e6),
    ParamSpec("end_s", 0.0, "last recorded time to play [s]; 0: to the end", 0.0, 1e6),
    ParamSpec(
        "wait_for_consumers",
        True,
        "before playing, wait until the nodes of the contract that consume each played topic "
        "subscribe (and the bag recorder, if there is one)",
    ),
    ParamSpec(
        "wait_for_subscribers",
        0,
        "before playing, also wait until every played topic has this many subscribers",
        0,
        100,
    ),
    ParamSpec(
        "startup_timeout_s", 60.0, "wall time to wait for those subscribers [s]", 0.1, 3600.0
    ),
    PUBLISH_TIMEOUT,
)


PROGRESS_S = 5.0
"""Wall time between two progress lines of the player [s]."""


class BagPlayerNode(Finishable, Node):
    """Plays a bag's messages on their topics, /clock included."""

    def __init__(self):
        super().__init__("bag_player")
        p = declare(self, PLAYER_PARAMS)
        topics = p["topics"]
        self.reader = open_bag(p["bag_path"])
        conns = [x for x in self.reader.connections if not topics or x.topic in topics]
        unknown = set(topics) - {x.topic for x in conns}
        if unknown:
            raise ParameterError(f"bag_player: topics = {sorted(unknown)}: not in {p['bag_path']}")
        self.pubs, self.publish, gated = {}, {}, {}
        for x in conns:
            topic = c.TOPIC_BY_NAME.get(x.topic)
            msg_class = topic.msg_class if topic else _msg_class(x.msgtype)
            pub = self.pubs[x.topic] = self.create_publisher(msg_class, x.topic, c.qos())
            # a subscriber that is behind is waited for; one that takes nothing ends the play
            self.publish[x.topic] = raw_publish(pub, self, p["publish_timeout_s"])
            consumers = topic.consumers if topic and p["wait_for_consumers"] else ()
            gated[x.topic] = (pub, consumers)
        self.gate = StartupGate(self, gated, p["startup_timeout_s"])
        self.conns = conns
        self.p = p
        self.count = 0
        self.timer = self.create_timer(0.01, guarded(self, self.start))

    def start(self):
        p = self.p
        reasons = self.gate.pending() + [
            f"{name}: {pub.get_subscription_count()} of {p['wait_for_subscribers']} subscribers"
            for name, pub in self.pubs.items()
            if pub.get_subscription_count() < p["wait_for_subscribers"]
        ]
        if reasons:
            self.gate.log(reasons)
            return
        self.timer.cancel()
        start_ns = round(p["start_s"] * 1e9)
        end_ns = round(p["end_s"] * 1e9) if p["end_s"] > 0 else None
        rate = p["rate"]
        t_wall0 = first = None
        last_s = (end_ns if end_ns is not None else self.reader.end_time - 1) * 1e-9
        pace = f"{rate:g}x real time" if rate > 0 else "as fast as the subscribers take them"
        self.get_logger().info(
            f"playing {', '.join(self.pubs)} from {p['start_s']:g} to {last_s:g} s, {pace}"
        )
        next_log = time.monotonic() + PROGRESS_S
        messages = self.reader.messages(
            connections=self.conns, start=start_ns, stop=None if end_ns is None else end_ns + 1
        )
        for conn, t_ns, raw in _checked(messages, p["bag_path"]):
            if rate > 0:
                if first is None:
                    first, t_wall0 = t_ns, time.monotonic()
                delay = t_wall0 + (t_ns - first) * 1e-9 / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            self.publish[conn.topic](raw)
            self.count += 1
            if self.count % 1024 == 0 and time.monotonic() >= next_log:
                next_log = time.monotonic() + PROGRESS_S
                self.get_logger().info(
                    f"played {self.count} messages, up to t = {t_ns * 1e-9:.3f} of {last_s:g} s"
                )
            if STOP.is_set():
                break
        wait_for_acks(self.pubs.values(), self, p["publish_timeout_s"])
        self.get_logger().info(f"played {self.count} messages")
        self.done = True

    def destroy_node(self):
        self.reader.close()
        super().destroy_node()


def _checked(messages, bag):
    """rosbags' messages; a chunk whose CRC does not hold (rosbags checks each as it reads
    it) ends the play with the one line that names the chunk (a PublishError: the node
    fails with it)."""
    while True:
        try:
            item = next(messages)
        except StopIteration:
            return
        except Exception as exc:  # noqa: BLE001 - rosbags raises several types
            from stepper_sim.bags.integrity import damage_line

            raise PublishError(damage_line(bag, None, " ".join(str(exc).split()))) from None
        yield item


def _msg_class(msgtype: str):
    pkg, _, name = msgtype.split("/")
    return getattr(__import__(f"{pkg}.msg", fromlist=[name]), name)


main = main_for(BagPlayerNode)

if __name__ == "__main__":
    main()
