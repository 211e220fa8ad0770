"""``speed_filter``: steady-state Kalman speed filter on the encoder angle.

Subscribes to the encoder, publishes the filtered angle and speed stamped
like the encoder sample they come from. The filter is
:class:`stepper_control.kalman.SpeedFilter`.
"""
from __future__ import annotations

from rclpy.node import Node

from stepper_interfaces import cdr
from stepper_interfaces import contract as c
from stepper_interfaces.node_utils import (main_for, make_publishers, recorder_param_specs,
                                           subscribe_raw, wait_matched)
from stepper_interfaces.params import declare
from stepper_control.kalman import SPEED_FILTER_PARAMS, SpeedFilter


class SpeedFilterNode(Node):
    def __init__(self):
        super().__init__(c.SPEED_FILTER)
        p = declare(self, SPEED_FILTER_PARAMS + recorder_param_specs())
        self.filter = SpeedFilter({s.name: p[s.name] for s in SPEED_FILTER_PARAMS})
        self.timeout = p["startup_timeout_s"]
        self.pubs = make_publishers(self, c.topics_of(c.SPEED_FILTER), p["wait_for_recorder"],
                                    p["wait_for_consumers"])
        self.pub = self.pubs[c.SPEED_ESTIMATE.name][0]
        self.matched = False
        subscribe_raw(self, c.ENCODER, self.on_encoder)

    def on_encoder(self, raw):
        t_ns, position, _ = cdr.decode_joint_state(raw)
        theta, omega = self.filter.step(position[0])
        if not self.matched:
            wait_matched(self.pubs, self.timeout, self.get_name())
            self.matched = True
        self.pub.publish(cdr.encode_joint_state(t_ns, theta, omega))


main = main_for(SpeedFilterNode)

if __name__ == "__main__":
    main()
