"""The blocks of the graph called in lockstep in one process, without DDS.

Same blocks, same order, same numbers as the node graph: at step k the plant
measures, the speed filter, the position controller and the current
controller step, and the plant applies the voltages. With a bag path it
writes the same topics, stamps and CDR payloads the node graph records.

The blocks are the compiled ones every node runs (:mod:`stepper_sim.kernel`,
:mod:`stepper_control.compiled`); where the compiled loop covers the
configuration, all steps run in one compiled call and the bag is written in
bulk afterwards. ``plain=True`` steps the plain blocks instead, the oracle of
the compiled ones.
"""
from __future__ import annotations

import numpy as np

from stepper_control import compiled
from stepper_control.compiled import DLEARNING, I_D_REF, I_Q_REF
from stepper_control.controllers import CurrentController, PositionController
from stepper_control.kalman import SpeedFilter
from stepper_interfaces import cdr
from stepper_interfaces import contract as c
from stepper_sim import kernel
from stepper_sim.plant import MotorPlant, PlantTrip



def run_blocks(params: dict, duration_s: float, bag=None, compress: bool = True,
               run_info: dict | None = None, plain: bool = False) -> dict[str, np.ndarray]:
    """Run the loop for ``duration_s`` of simulated time (stamps 0 .. duration inclusive).

    ``params`` maps node name -> validated parameters (see
    :func:`stepper_sim.config.load_run`). With ``bag`` (a folder) the run is
    recorded like the node graph records it. Returns ``{"t": ...}`` plus one
    array per element of the position and current controller layouts and of
    the true state, prefixed ``pos.``, ``cur.`` and ``true.``. A drive trip
    raises :class:`stepper_sim.launcher.RunError` (after the fault is recorded).
    """
    if not plain and kernel.supported(params):
        M, P, C, T, trip = kernel.run_kernel(params, duration_s)
        if bag is not None:
            write_bag(bag, M, P, C, T, trip, compress, run_info)
        if trip is not None:
            _stopped(trip)
        return columns(P, C, T)
    return _run_stepwise(params, duration_s, bag, compress, run_info, plain)


def _stopped(trip):
    from stepper_sim.launcher import RunError

    raise RunError(f"{c.PLANT} stopped the run: {trip}") from None


def _fault_bytes(t_ns, trip) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(c.fault_message(t_ns, trip.fault, str(trip), trip.values))


def write_bag(bag, M, P, C, T, trip, compress=True, run_info=None):
    """The bag of a run from its per-step rows (:func:`stepper_sim.kernel.run_kernel`), in bulk:
    the topics, stamps, payloads and per-step order the node graph records."""
    from stepper_sim.bag import BagWriter

    codec = cdr.CODECS
    enc, speed = cdr.JointStateCodec(False), cdr.JointStateCodec(True)
    t_of = lambda a, b: np.arange(a, b, dtype=np.int64) * c.SAMPLE_TIME_NS

    def rows(a, b):
        t = t_of(a, b)
        return [(c.ENCODER.name, enc.encode_rows(t, M[a:b, 0])),
                (c.PHASE_CURRENTS.name, codec[c.PHASE_CURRENTS.name].encode_rows(t, M[a:b, 1:3])),
                (c.CLOCK.name, cdr.encode_clock_rows(t)),
                (c.TRUE_STATE.name, codec[c.TRUE_STATE.name].encode_rows(t, T[a:b])),
                (c.SPEED_ESTIMATE.name, speed.encode_rows(t, M[a:b, 3], M[a:b, 4])),
                (c.POSITION_OUTPUT.name, codec[c.POSITION_OUTPUT.name].encode_rows(t, P[a:b])),
                (c.CURRENT_OUTPUT.name, codec[c.CURRENT_OUTPUT.name].encode_rows(t, C[a:b]))]

    writer = BagWriter(bag, c.TOPICS, compress, run_info)
    try:
        writer.write_steps(len(P), rows, t_of)
        if trip is not None:
            t_ns = c.step_to_ns(len(P))
            writer.write(c.FAULT.name, t_ns, _fault_bytes(t_ns, trip))
    finally:
        writer.close()


def _run_stepwise(params, duration_s, bag, compress, run_info, plain):
    """Step by step in Python: the plain blocks, or the compiled ones where the loop is not
    compiled as a whole (switched PWM). The rows, and the bag, are those of the compiled loop."""
    if plain:
        plant = MotorPlant(params.get(c.PLANT))
        filt = SpeedFilter(params.get(c.SPEED_FILTER))
        pos = PositionController(params.get(c.POSITION_CONTROLLER))
        cur = CurrentController(params.get(c.CURRENT_CONTROLLER))
    else:
        plant = kernel.motor_plant(params.get(c.PLANT))
        filt = compiled.speed_filter(params.get(c.SPEED_FILTER))
        pos = compiled.position_controller(params.get(c.POSITION_CONTROLLER))
        cur = compiled.current_controller(params.get(c.CURRENT_CONTROLLER))
    n = round(duration_s / c.SAMPLE_TIME_S) + 1
    M = np.empty((n, len(kernel.MEASUREMENTS)))
    P, C, T = (np.empty((n, lay.size - 2)) for lay in
               (c.POSITION_OUTPUT_LAYOUT, c.CURRENT_OUTPUT_LAYOUT, c.TRUE_STATE_LAYOUT))
    trip, done = None, n
    for k in range(n):
        m = plant.measure()
        T[k] = plant.true_state()
        th_hat, w = filt.step(m.theta_rad)
        po = pos.step(m.theta_rad, w, m.i_a_A, m.i_b_A)
        co = cur.step(m.theta_rad, w, m.i_a_A, m.i_b_A, po[I_D_REF], po[I_Q_REF], po[DLEARNING])
        M[k], P[k], C[k] = (m.theta_rad, m.i_a_A, m.i_b_A, th_hat, w), po, co
        if k < n - 1:
            try:
                plant.step(co[0], co[1])
            except PlantTrip as exc:
                trip, done = exc, k + 1
                break
    if bag is not None:
        write_bag(bag, M[:done], P[:done], C[:done], T[:done], trip, compress, run_info)
    if trip is not None:
        _stopped(trip)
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
