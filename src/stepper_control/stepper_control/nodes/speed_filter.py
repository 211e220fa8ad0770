"""``speed_filter``: steady-state Kalman speed filter on the encoder angle.

Subscribes to the encoder, publishes the filtered angle and speed stamped
like the encoder sample they come from. The filter is
:class:`stepper_control.kalman.SpeedFilter`.
"""

from __future__ import annotations

from rclpy.node import Node

from stepper_control.kalman import SPEED_FILTER_PARAMS, SpeedFilter
from stepper_interfaces import cdr
from stepper_interfaces import contract as c
from stepper_interfaces.live import live_block
from stepper_interfaces.node_utils import (
    Finishable,
    OutputPublisher,
    main_for,
    startup_param_specs,
    subscribe_raw,
)
from stepper_interfaces.params import declare


class SpeedFilterNode(Finishable, Node):
    """The speed filter node: encoder angle in, filtered angle and speed out."""

    def __init__(self):
        super().__init__(c.SPEED_FILTER)
        specs = SPEED_FILTER_PARAMS + startup_param_specs()
        p = declare(self, specs)
        self.filter = SpeedFilter({s.name: p[s.name] for s in SPEED_FILTER_PARAMS})
        self.live = live_block(self, specs, p, self.filter, SPEED_FILTER_PARAMS)
        self.pub = OutputPublisher(self, c.SPEED_ESTIMATE, p)
        self.decode = cdr.rotor_reader(velocity=False)
        self.encode = cdr.JointStateCodec(velocity=True).encode
        subscribe_raw(self, c.ENCODER, self.on_encoder, self.pub.gate)

    def on_encoder(self, raw):
        t_ns, position, _ = self.decode(raw)
        if t_ns >= self.live.due:  # changes to apply before this step
            self.live.apply(t_ns)
        theta, omega = self.filter.step(position)
        self.pub.publish(self.encode(t_ns, theta, omega))


main = main_for(SpeedFilterNode)

if __name__ == "__main__":
    main()
