"""``position_controller``: reference generator and position/learning law (10).

Inputs (matched by stamp): encoder angle, filtered speed, phase currents.
Output: ``/position_controller/output`` with i_d*, i_q*, the learning term
and its derivative, and the errors of (2)-(3). The law is chosen by the
``algorithm`` parameter (:class:`stepper_control.controllers.PositionController`).
"""
from __future__ import annotations

from rclpy.node import Node

from stepper_interfaces import contract as c
from stepper_interfaces.node_utils import (StampMatcher, main_for, make_publishers,
                                           recorder_param_specs, subscribe_stamped, wait_matched)
from stepper_interfaces.params import declare
from stepper_control.controllers import PositionController, position_specs


class PositionControllerNode(Node):
    def __init__(self):
        super().__init__(c.POSITION_CONTROLLER)
        self.declare_parameter("algorithm", "pi")  # read first: it selects the law's parameters
        algo = self.get_parameter("algorithm").value
        self.undeclare_parameter("algorithm")
        specs = position_specs({"algorithm": algo}, f"{self.get_name()}: ")
        p = declare(self, specs + recorder_param_specs())
        self.block = PositionController({s.name: p[s.name] for s in specs})
        self.timeout = p["startup_timeout_s"]
        self.pubs = make_publishers(self, c.topics_of(c.POSITION_CONTROLLER), p["wait_for_recorder"])
        self.pub = self.pubs[c.POSITION_OUTPUT.name][0]
        self.msg = c.POSITION_OUTPUT_LAYOUT.message()
        self.matched = False
        self.inputs = StampMatcher(("theta", "omega", "currents"), self.on_inputs)
        subscribe_stamped(self, c.ENCODER, lambda t, m: self.inputs.put("theta", t, m.position[0]))
        subscribe_stamped(self, c.SPEED_ESTIMATE, lambda t, m: self.inputs.put("omega", t, m.velocity[0]))
        subscribe_stamped(self, c.PHASE_CURRENTS, lambda t, m: self.inputs.put("currents", t, m.data[2:4]))

    def on_inputs(self, t_ns, x):
        i_a, i_b = x["currents"]
        out = self.block.step(x["theta"], x["omega"], i_a, i_b)
        if not self.matched:
            wait_matched(self.pubs, self.timeout, self.get_name())
            self.matched = True
        self.pub.publish(c.POSITION_OUTPUT_LAYOUT.fill(self.msg, t_ns, out))


main = main_for(PositionControllerNode)

if __name__ == "__main__":
    main()
