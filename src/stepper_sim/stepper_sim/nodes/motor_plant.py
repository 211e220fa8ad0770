"""``motor_plant``: the simulated motor, drive and sensors; owns /clock.

At step k it publishes /clock = t_k and the measurements stamped t_k, waits
for the phase voltages stamped t_k, applies them over [t_k, t_k+1) and
publishes step k+1 (a current-fed plant, ``electrical: ideal_current``, applies the
current references that message carries instead of its voltages). The physics is in
:class:`stepper_sim.model.plant.MotorPlant`.
"""

from __future__ import annotations

import json
import time

from rclpy.node import Node

from stepper_interfaces import cdr
from stepper_interfaces import contract as c
from stepper_interfaces.live import live_block
from stepper_interfaces.node_utils import (
    Finishable,
    PublishError,
    StartupGate,
    main_for,
    make_publishers,
    raw_publish,
    recorder_present,
    startup_param_specs,
    subscribe_raw,
    wait_for_acks,
)
from stepper_interfaces.params import ParamSpec, declare
from stepper_sim.errors import TRIP_EXIT, PlantTrip
from stepper_sim.model.plant import PLANT_PARAMS, SAMPLED, SENSORS, MotorPlant
from stepper_sim.pacing import Pacer

RUN_PARAMS = (
    ParamSpec("duration_s", 0.0, "simulated time to run [s]; 0: until stopped", 0.0, 1e6),
    ParamSpec(
        "input_timeout_s",
        0.0,
        "wall time to wait for the voltages of a step before stopping the run [s] (step 0: "
        "startup_timeout_s); 0: wait forever",
        0.0,
        3600.0,
    ),
    ParamSpec(
        "recorder_grace_s",
        5.0,
        "wall time from start-up during which the plant waits for a bag recorder to join "
        "before it starts without one [s]",
        0.0,
        3600.0,
    ),
    ParamSpec(
        "require_recorder",
        False,
        "the run records a bag: wait for the bag recorder at start-up (up to "
        "startup_timeout_s, never starting without it), and stop the run with an error if "
        "it leaves the graph",
    ),
    ParamSpec(
        "realtime_factor",
        0.0,
        "pace the run to the wall clock: step k starts no earlier than t0 + k Ts / factor "
        "(1: real time, 0.5: half speed); 0: as fast as the graph goes",
        0.0,
        100.0,
    ),
    ParamSpec(
        "timing_file",
        "",
        "JSON file the plant writes its deadline figures into when a paced run ends",
    ),
) + startup_param_specs()


RECORDER_LOOK_S = 1.0
"""Wall time between two looks for the bag recorder of a run that needs one [s]."""


class MotorPlantNode(Finishable, Node):
    """The plant node: owns /clock, publishes the measurements, applies the voltages."""

    def __init__(self):
        super().__init__(c.PLANT)
        p = declare(self, PLANT_PARAMS + RUN_PARAMS)
        self.plant = MotorPlant({k: p[k] for k in (s.name for s in PLANT_PARAMS)})
        self.live = live_block(self, PLANT_PARAMS + RUN_PARAMS, p, self.plant, PLANT_PARAMS)
        self.last_step = round(p["duration_s"] / c.SAMPLE_TIME_S) if p["duration_s"] > 0 else None
        self.input_timeout = p["input_timeout_s"]
        self.publish_timeout = p["publish_timeout_s"]
        self.pubs = make_publishers(self, c.topics_of(c.PLANT), p["wait_for_consumers"])
        self.gate = StartupGate(self, self.pubs, p["startup_timeout_s"])
        self.recorder_grace = p["recorder_grace_s"]
        self.require_recorder = p["require_recorder"]
        self.next_look = 0.0  # when a run that needs the recorder looks for it next
        self.recorder_missing = 0  # looks in a row that did not find it
        # whether the consumers were ready before any recorder came, and when one came
        self.checked, self.recorder_late = False, None
        self.outputs = tuple(
            raw_publish(self.pubs[t.name][0], self, p["publish_timeout_s"])
            for t in c.PLANT_PUBLISH_ORDER
        )
        self.t_ns = None  # the stamp of the step published last [ns]
        self.fault_pub = self.create_publisher(c.FAULT.msg_class, c.FAULT.name, c.qos())
        self.currents = cdr.CODECS[c.PHASE_CURRENTS.name]
        self.true = cdr.CODECS[c.TRUE_STATE.name]
        self.encoder = cdr.JointStateCodec(velocity=False).encode
        self.voltages = cdr.CODECS[c.CURRENT_OUTPUT.name]
        subscribe_raw(self, c.CURRENT_OUTPUT, self.on_voltages)
        # the values past the stamp, as ArrayCodec.read gives them: the voltages, and the
        # references a current-fed plant applies instead
        co = c.CURRENT_OUTPUT_LAYOUT.slot
        self.ua, self.ub, self.id_ref, self.iq_ref = co.u_a_V, co.u_b_V, co.i_d_ref_A, co.i_q_ref_A
        self.done = False
        self.exit_status = 0
        self.error_text = ""
        self.started = time.monotonic()
        self.pacer = Pacer(p["realtime_factor"]) if p["realtime_factor"] > 0 else None
        self.timing_file = p["timing_file"]
        self.waiting_since = None
        self.timer = self.create_timer(0.01, self.on_timer)

    def on_timer(self):
        now = time.monotonic()
        if self.waiting_since is None:  # start-up: step 0 once the graph is there
            present = recorder_present(self)  # one look, for the check and the grace
            reasons, extra = self.gate.pending(present), ""
            if not present and self.require_recorder:
                reasons.append(f"no {c.RECORDER} in the graph yet (require_recorder)")
            elif not present and now - self.started < self.recorder_grace:
                extra = (
                    f"; no {c.RECORDER} in the graph: starting without one in "
                    f"{self.recorder_grace - (now - self.started):.1f} s"
                )
            if present and self.recorder_late is None:
                # late: it came when every consumer was already there, waiting for it
                self.recorder_late = now if self.checked else 0.0
            if not reasons and present and self.recorder_late and now < self.recorder_late + 1.0:
                extra = f"; {c.RECORDER} joined late: letting every node discover it"
            if not reasons and not present:
                self.checked = True
            if not reasons and not extra:
                rec = "with" if present else "without"
                self.get_logger().info(f"every consumer subscribed: step 0, {rec} {c.RECORDER}")
                self.publish_step()
                return
            try:
                self.gate.log(reasons or ["consumers ready"], extra)
            except TimeoutError as exc:
                self.fail(str(exc))
            return
        if self.require_recorder and now >= self.next_look:
            self.next_look = now + RECORDER_LOOK_S
            # missing at two looks in a row: at the end of a run the recorder may close
            # its bag and leave just before the plant takes its last step's voltages
            self.recorder_missing = 0 if recorder_present(self) else self.recorder_missing + 1
            if self.recorder_missing >= 2:
                self.fail(
                    f"{c.RECORDER} left the graph at t = {self.plant.k * c.SAMPLE_TIME_S:.4f} s: "
                    "stopping the run, whose bag is no longer recorded"
                )
                return
        if self.input_timeout:
            # step 0's voltages come after every controller's first messages, which wait
            # for their own subscribers: that wait has the start-up timeout
            limit = self.input_timeout if self.plant.k else self.gate.timeout
            if now - self.waiting_since > limit:
                self.fail(
                    f"no {c.CURRENT_OUTPUT.name} for step {self.plant.k} "
                    f"(t = {self.plant.k * c.SAMPLE_TIME_S:.4f} s) after {limit} s"
                )

    def publish_step(self, sample=None):
        """Publish step k: ``sample`` from :meth:`MotorPlant.step_measured`, or measured here."""
        self.t_ns = t_ns = c.step_to_ns(self.plant.k)
        if self.pacer is not None:
            self.pacer.start(self.plant.k)
        if sample is None:
            sample = self.plant.measure() + self.plant.true_state()
        encoder, currents, clock, true = self.outputs
        encoder(self.encoder(t_ns, sample[SAMPLED.theta_rad]))
        currents(self.currents.encode(t_ns, sample[SAMPLED.i_a_A : SAMPLED.i_b_A + 1]))
        clock(cdr.encode_clock(t_ns))
        true(self.true.encode(t_ns, sample[len(SENSORS) :]))
        self.waiting_since = time.monotonic()

    def on_voltages(self, raw):
        t_ns, data = self.voltages.read(raw)
        if t_ns != self.t_ns or self.done:  # not this step's
            return
        if self.pacer is not None:
            self.pacer.done(self.plant.k)
        if self.last_step is not None and self.plant.k >= self.last_step:
            self.finish()
            return
        if t_ns >= self.live.due:  # changes to apply over this step's interval
            self.live.apply(t_ns)
        try:
            sample = self.plant.step_measured(
                data[self.ua], data[self.ub], data[self.id_ref], data[self.iq_ref]
            )
        except PlantTrip as trip:
            self.trip(trip)
            return
        try:
            self.publish_step(sample)
        except PublishError as exc:
            self.stop_run(exc)

    def stop_run(self, exc: PublishError):
        """End the run on messages that do not go through, naming the recorder if the run
        needs one."""
        t = self.plant.k * c.SAMPLE_TIME_S
        gone = f"; {c.RECORDER} died or stalled" if self.require_recorder else ""
        self.fail(f"stopping the run at t = {t:.4f} s: {exc}{gone}")

    def trip(self, trip):
        """Publish the fault (recorded), then end the run with a non-zero status."""
        self.fault_pub.publish(
            c.fault_message(c.step_to_ns(self.plant.k), trip.fault, str(trip), trip.values)
        )
        lost = ""
        try:
            wait_for_acks([self.fault_pub], self, self.publish_timeout)
        except PublishError as exc:
            lost = f"; the fault was not recorded: {exc}"
        self.fail(f"{trip}{lost}", TRIP_EXIT)

    def finish(self):
        try:
            wait_for_acks([pub for pub, _ in self.pubs.values()], self, self.publish_timeout)
        except PublishError as exc:
            self.stop_run(exc)
            return
        self.get_logger().info(f"finished at t = {self.plant.k * c.SAMPLE_TIME_S:.4f} s")
        if self.pacer is not None:
            timing = self.pacer.figures()
            self.get_logger().info(f"deadlines: {timing}")
            if self.timing_file:
                with open(self.timing_file, "w") as f:
                    json.dump(timing, f)
        self.done = True


main = main_for(MotorPlantNode)

if __name__ == "__main__":
    main()
