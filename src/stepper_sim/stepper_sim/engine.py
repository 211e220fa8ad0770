"""The blocks of the graph called in lockstep in one process, without DDS.

Same blocks, same order, same numbers as the node graph: at step k the plant
measures, the speed filter, the position controller and the current
controller step, and the plant applies the voltages. With a bag path it
writes the same topics, stamps and CDR payloads the node graph records.
"""
from __future__ import annotations

import numpy as np

from stepper_control.controllers import CurrentController, PositionController
from stepper_control.kalman import SpeedFilter
from stepper_interfaces import cdr
from stepper_interfaces import contract as c
from stepper_sim.plant import MotorPlant, PlantTrip

_POS = c.POSITION_OUTPUT_LAYOUT.index
_I_D_REF, _I_Q_REF, _DLEARN = (_POS[k] - 2 for k in ("i_d_ref_A", "i_q_ref_A", "dlearning_A_s"))


def run_blocks(params: dict, duration_s: float, bag=None, compress: bool = True,
               run_info: dict | None = None, fast: bool = False) -> dict[str, np.ndarray]:
    """Run the loop for ``duration_s`` of simulated time (stamps 0 .. duration inclusive).

    ``params`` maps node name -> validated parameters (see
    :func:`stepper_sim.config.load_run`). With ``bag`` (a folder) the run is
    recorded like the node graph records it. Returns ``{"t": ...}`` plus one
    array per element of the position and current controller layouts and of
    the true state, prefixed ``pos.``, ``cur.`` and ``true.``. With ``fast``
    and no bag, the compiled kernel (:mod:`stepper_sim.kernel`) runs the same
    equations where it supports the configuration.
    """
    if fast and bag is None:
        from stepper_sim import kernel

        if kernel.supported(params):
            try:
                return kernel.run_kernel(params, duration_s)
            except PlantTrip as trip:
                from stepper_sim.launcher import RunError

                raise RunError(f"{c.PLANT} stopped the run: {trip}") from None
    plant = MotorPlant(params.get(c.PLANT))
    filt = SpeedFilter(params.get(c.SPEED_FILTER))
    pos = PositionController(params.get(c.POSITION_CONTROLLER))
    cur = CurrentController(params.get(c.CURRENT_CONTROLLER))
    n = round(duration_s / c.SAMPLE_TIME_S) + 1
    P, C, T = (np.empty((n, lay.size - 2)) for lay in
               (c.POSITION_OUTPUT_LAYOUT, c.CURRENT_OUTPUT_LAYOUT, c.TRUE_STATE_LAYOUT))
    writer = None
    if bag is not None:
        from stepper_sim.bag import BagWriter

        writer = BagWriter(bag, c.TOPICS, compress, run_info)
        write = writer.write
        codec = cdr.CODECS
        enc_cur, enc_true = codec[c.PHASE_CURRENTS.name].encode, codec[c.TRUE_STATE.name].encode
        enc_pos, enc_out = codec[c.POSITION_OUTPUT.name].encode, codec[c.CURRENT_OUTPUT.name].encode
    try:
        for k in range(n):
            m = plant.measure()
            true = plant.true_state()
            _, w = filt.step(m.theta_rad)
            th_hat = filt.x[0]
            po = pos.step(m.theta_rad, w, m.i_a_A, m.i_b_A)
            co = cur.step(m.theta_rad, w, m.i_a_A, m.i_b_A, po[_I_D_REF], po[_I_Q_REF], po[_DLEARN])
            P[k], C[k], T[k] = po, co, true
            if writer is not None:             # the order the plant and the nodes publish in
                t_ns = c.step_to_ns(k)
                write(c.ENCODER.name, t_ns, cdr.encode_joint_state(t_ns, m.theta_rad))
                write(c.PHASE_CURRENTS.name, t_ns, enc_cur(t_ns, (m.i_a_A, m.i_b_A)))
                write(c.CLOCK.name, t_ns, cdr.encode_clock(t_ns))
                write(c.TRUE_STATE.name, t_ns, enc_true(t_ns, true))
                write(c.SPEED_ESTIMATE.name, t_ns, cdr.encode_joint_state(t_ns, th_hat, w))
                write(c.POSITION_OUTPUT.name, t_ns, enc_pos(t_ns, po))
                write(c.CURRENT_OUTPUT.name, t_ns, enc_out(t_ns, co))
            if k < n - 1:
                try:
                    plant.step(co[0], co[1])
                except PlantTrip as trip:
                    if writer is not None:
                        from rclpy.serialization import serialize_message

                        t_ns = c.step_to_ns(plant.k)
                        write(c.FAULT.name, t_ns, serialize_message(
                            c.fault_message(t_ns, trip.fault, str(trip), trip.values)))
                    from stepper_sim.launcher import RunError

                    raise RunError(f"{c.PLANT} stopped the run: {trip}") from None
    finally:
        if writer is not None:
            writer.close()
    return columns(P, C, T)


def columns(P, C, T) -> dict[str, np.ndarray]:
    """Per-step outputs (rows: steps) of the position controller, the current
    controller and the true state as named columns, plus ``t``."""
    out = {"t": np.arange(len(P)) * c.SAMPLE_TIME_S}
    for prefix, lay, arr in (("pos.", c.POSITION_OUTPUT_LAYOUT, P), ("cur.", c.CURRENT_OUTPUT_LAYOUT, C),
                             ("true.", c.TRUE_STATE_LAYOUT, T)):
        for j, name in enumerate(lay.fields[2:]):
            out[prefix + name] = arr[:, j]
    return out
