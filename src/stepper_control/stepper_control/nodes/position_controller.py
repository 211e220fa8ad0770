"""``position_controller``: reference generator and position/learning law (10).

Inputs (matched by stamp): encoder angle, filtered speed, phase currents.
Output: ``/position_controller/output`` with i_d*, i_q*, the learning term
and its derivative, and the errors of (2)-(3). The law is chosen by the
``algorithm`` parameter (:class:`stepper_control.controllers.PositionController`).
"""

from __future__ import annotations

from rclpy.node import Node

from stepper_control.controllers import PositionController, position_specs
from stepper_interfaces import cdr
from stepper_interfaces import contract as c
from stepper_interfaces.live import live_block
from stepper_interfaces.node_utils import (
    Finishable,
    OutputPublisher,
    StampMatcher,
    declare_with_algorithm,
    main_for,
    subscribe_raw,
)


class PositionControllerNode(Finishable, Node):
    """The position controller node: angle, speed and currents in, i_q* out."""

    def __init__(self):
        super().__init__(c.POSITION_CONTROLLER)
        own, every, p = declare_with_algorithm(self, position_specs)
        self.block = PositionController({s.name: p[s.name] for s in own})
        self.live = live_block(self, every, p, self.block, own)
        self.pub = OutputPublisher(self, c.POSITION_OUTPUT, p)
        self.out = cdr.CODECS[c.POSITION_OUTPUT.name]
        currents = cdr.CODECS[c.PHASE_CURRENTS.name]
        self.inputs = StampMatcher(("theta", "omega", "currents"), self.on_inputs)
        put = self.inputs.put

        def joint(name, field, velocity):
            decode = cdr.rotor_reader(velocity)

            def cb(raw):
                x = decode(raw)  # (stamp, position, velocity)
                put(name, x[0], x[field])

            return cb

        def on_currents(raw):
            put("currents", *currents.read(raw))  # (i_a, i_b)

        subscribe_raw(self, c.ENCODER, joint("theta", 1, False), self.pub.gate)
        subscribe_raw(self, c.SPEED_ESTIMATE, joint("omega", 2, True), self.pub.gate)
        subscribe_raw(self, c.PHASE_CURRENTS, on_currents, self.pub.gate)

    def on_inputs(self, t_ns, x):
        if t_ns >= self.live.due:  # changes to apply before this step
            self.live.apply(t_ns)
        i_a, i_b = x["currents"]
        out = self.block.step(x["theta"], x["omega"], i_a, i_b)
        self.pub.publish(self.out.encode(t_ns, out))


main = main_for(PositionControllerNode)

if __name__ == "__main__":
    main()
