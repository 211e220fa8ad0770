"""``current_controller``: the stator current loop (11) and the inverse Park transform.

Inputs (matched by stamp): the phase currents and the position controller's
output, which carries the encoder angle and filtered speed of the same sample.
Output: ``/current_controller/output``, whose ``u_a_V``, ``u_b_V`` the plant applies (a
current-fed plant applies its ``i_d_ref_A``, ``i_q_ref_A``, the references it was given).
The law is chosen by the
``algorithm`` parameter (:class:`stepper_control.controllers.CurrentController`).
"""

from __future__ import annotations

import operator

from rclpy.node import Node

from stepper_control.controllers import CurrentController, current_specs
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

_PO = c.POSITION_OUTPUT_LAYOUT.slot
# the position controller's output carries the angle and speed it used, so that
# both loops act on the same sample and this node needs two inputs, not four
# (the values past the stamp, as ArrayCodec.read gives them)
_INPUTS = operator.itemgetter(
    _PO.theta_meas_rad, _PO.omega_hat_rad_s, _PO.i_d_ref_A, _PO.i_q_ref_A, _PO.dlearning_A_s
)


class CurrentControllerNode(Finishable, Node):
    """The current controller node: phase currents and i_q* in, phase voltages out."""

    def __init__(self):
        super().__init__(c.CURRENT_CONTROLLER)
        own, every, p = declare_with_algorithm(self, current_specs)
        self.block = CurrentController({s.name: p[s.name] for s in own})
        self.live = live_block(self, every, p, self.block, own)
        self.pub = OutputPublisher(self, c.CURRENT_OUTPUT, p)
        self.out = cdr.CODECS[c.CURRENT_OUTPUT.name]
        currents, refs = cdr.CODECS[c.PHASE_CURRENTS.name], cdr.CODECS[c.POSITION_OUTPUT.name]
        self.inputs = StampMatcher(("currents", "refs"), self.on_inputs)
        put = self.inputs.put

        def on_currents(raw):
            put("currents", *currents.read(raw))  # (i_a, i_b)

        def on_refs(raw):
            t_ns, d = refs.read(raw)
            put("refs", t_ns, _INPUTS(d))

        subscribe_raw(self, c.PHASE_CURRENTS, on_currents, self.pub.gate)
        subscribe_raw(self, c.POSITION_OUTPUT, on_refs, self.pub.gate)

    def on_inputs(self, t_ns, x):
        if t_ns >= self.live.due:  # changes to apply before this step
            self.live.apply(t_ns)
        i_a, i_b = x["currents"]
        theta, omega, i_d_ref, i_q_ref, dlearn = x["refs"]
        out = self.block.step(theta, omega, i_a, i_b, i_d_ref, i_q_ref, dlearn)
        self.pub.publish(self.out.encode(t_ns, out))


main = main_for(CurrentControllerNode)

if __name__ == "__main__":
    main()
