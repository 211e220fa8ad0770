"""The blocks of the graph called in lockstep in one process, without DDS.

Same blocks, same order, same numbers as the node graph: at step k the plant
measures, the speed filter, the position controller and the current
controller step, and the plant applies the voltages. Used by tests and
sweeps; returns the per-step outputs as numpy arrays keyed like the
contract's layouts.
"""
from __future__ import annotations

import numpy as np

from stepper_control.controllers import CurrentController, PositionController
from stepper_control.kalman import SpeedFilter
from stepper_interfaces import contract as c
from stepper_sim.plant import MotorPlant


def run_blocks(params: dict, duration_s: float) -> dict[str, np.ndarray]:
    """Run the loop for ``duration_s`` of simulated time (stamps 0 .. duration inclusive).

    ``params`` maps node name -> validated parameters (see
    :func:`stepper_sim.config.load_run`). Returns ``{"t": ...}`` plus one
    array per element of the position and current controller layouts and of
    the true state, prefixed ``pos.``, ``cur.`` and ``true.``.
    """
    plant = MotorPlant(params.get(c.PLANT))
    filt = SpeedFilter(params.get(c.SPEED_FILTER))
    pos = PositionController(params.get(c.POSITION_CONTROLLER))
    cur = CurrentController(params.get(c.CURRENT_CONTROLLER))
    n = round(duration_s / c.SAMPLE_TIME_S) + 1
    P, C, T = (np.empty((n, lay.size - 2)) for lay in
               (c.POSITION_OUTPUT_LAYOUT, c.CURRENT_OUTPUT_LAYOUT, c.TRUE_STATE_LAYOUT))
    iref, iq, idl = (c.POSITION_OUTPUT_LAYOUT.index[k] - 2 for k in ("i_d_ref_A", "i_q_ref_A", "dlearning_A_s"))
    for k in range(n):
        m = plant.measure()
        T[k] = plant.true_state()
        _, w = filt.step(m.theta_rad)
        po = pos.step(m.theta_rad, w, m.i_a_A, m.i_b_A)
        co = cur.step(m.theta_rad, w, m.i_a_A, m.i_b_A, po[iref], po[iq], po[idl])
        P[k], C[k] = po, co
        if k < n - 1:
            plant.step(co[0], co[1])
    out = {"t": np.arange(n) * c.SAMPLE_TIME_S}
    for prefix, lay, arr in (("pos.", c.POSITION_OUTPUT_LAYOUT, P), ("cur.", c.CURRENT_OUTPUT_LAYOUT, C),
                             ("true.", c.TRUE_STATE_LAYOUT, T)):
        for j, name in enumerate(lay.fields[2:]):
            out[prefix + name] = arr[:, j]
    return out
