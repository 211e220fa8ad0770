"""The transport floor of the node graph: a bare ring of the same topology.

Five nodes with the names, topics, types, payload sizes and QoS of the graph
(:mod:`stepper_interfaces.contract`), the same raw publish and subscribe, the
same start-up wait (:class:`~stepper_interfaces.node_utils.StartupGate`) and
the same EventsExecutor spin, and no computation: each node publishes its
outputs (fixed payloads of the real sizes) once every input of a step has
come, the plant steps on each current-controller output, and the recorder
takes the messages as the bag recorder does (into lists, no Python per message) and
only counts them. What the real graph takes beyond this ring is the project's own
cost; ``stepper bench --floor`` prints both, run in the same command.

Run one ring node: ``python -m stepper_sim.studies.floor NODE STEPS``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from stepper_interfaces import contract as c

__all__ = ["ring_payloads", "run_ring"]


def ring_payloads() -> dict[str, bytes]:
    """One payload of each per-step topic, of its real size (all values zero)."""
    from ..bags.writer import step_payloads

    zeros = lambda n: np.zeros((1, n))  # noqa: E731
    rows = step_payloads(
        np.zeros(1, dtype=np.int64),
        zeros(5),
        zeros(len(c.POSITION_OUTPUT_LAYOUT.slot)),
        zeros(len(c.CURRENT_OUTPUT_LAYOUT.slot)),
        zeros(len(c.TRUE_STATE_LAYOUT.slot)),
    )
    return {name: pay[0].tobytes() for name, pay in rows}


def _ring_node(name: str, steps: int, marks: dict):
    from rclpy.node import Node

    from stepper_interfaces.node_utils import (
        DRAIN_S,
        Finishable,
        StartupGate,
        make_publishers,
        raw_publish,
        subscribe_inboxes,
        subscribe_raw,
    )

    per_step = [t for t in c.TOPICS if t.per_step]
    payload = ring_payloads()

    class RingNode(Finishable, Node):
        def __init__(self):
            super().__init__(name)
            if name == c.RECORDER:
                inputs, outputs = per_step, []
            else:
                inputs = [t for t in per_step if name in t.consumers]
                outputs = [t for t in per_step if t.producer == name]
                if name == c.PLANT:  # in the plant node's order: the loop's inputs first
                    outputs = list(c.PLANT_PUBLISH_ORDER)
            pubs = make_publishers(self, outputs)
            self.gate = StartupGate(self, pubs, 60.0)
            self.out = [(raw_publish(p), payload[n]) for n, (p, _) in pubs.items()]
            self.need = {t.name: 0 for t in inputs}
            self.k = 0  # steps published (the plant: the step it is at)
            if name == c.RECORDER:  # as the bag recorder: into lists, counted every DRAIN_S
                self.inbox = subscribe_inboxes(self, inputs)
                self.timer = self.create_timer(DRAIN_S, self.drain)
            else:
                self.subs = [
                    subscribe_raw(self, t, lambda raw, n=t.name: self.on_input(n), self.gate)
                    for t in inputs
                ]
            if name == c.PLANT:
                self.timer = self.create_timer(0.001, self.start)

        def drain(self):
            for topic, box in self.inbox.items():
                self.need[topic] += len(box)
                box.clear()
            if not self.done and all(v >= steps for v in self.need.values()):
                marks["end"] = time.time()
                self.done = True

        def start(self):
            self.timer.cancel()
            if self.k == 0:
                self.publish()

        def publish(self):
            if not self.gate.open:
                self.gate.wait()
            if self.k == 0:
                marks["step0"] = time.time()
            for pub, raw in self.out:
                pub(raw)
            self.k += 1
            if name != c.PLANT and self.k >= steps:
                self.done = True

        def on_input(self, topic):
            need = self.need
            need[topic] += 1
            if name == c.PLANT:
                if self.k < steps:
                    self.publish()
                else:
                    self.done = True
            elif all(v > self.k for v in need.values()):
                self.publish()

    return RingNode()


def _spin(nodes):
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    from stepper_interfaces.node_utils import close, spin_until, wait_for_acks

    finished = Future()
    ex = EventsExecutor()
    for n in nodes:
        ex.add_node(n)
    try:
        while not all(n.done for n in nodes) and rclpy.ok():
            spin_until(ex, finished)
        for n in nodes:  # as the plant node does: nothing lost for a recorder that lags
            wait_for_acks(n.publishers, n)
    finally:
        close(ex, nodes)


def _run_ring_processes(steps: int, env: dict, cpu_placement: str) -> dict:
    """The ring's five processes, started as the graph's nodes are: forked from this one
    where it may fork (:func:`~stepper_sim.graph.forked.can_fork`), else new interpreters
    (:func:`~stepper_sim.graph.launcher.placed_command`): a floor started another way than
    the graph is no floor. Returns the marks they print."""
    import tempfile

    from ..graph.forked import ForkedNode, may_fork, preload
    from ..graph.launcher import place, placed_command

    nodes = (c.RECORDER, *c.CONTROL_NODES, c.PLANT)
    fork = may_fork()
    if fork:
        preload(())
    marks, procs = {}, []
    with tempfile.TemporaryDirectory(prefix="stepper-ring-") as logs:
        try:
            for node in nodes:
                log = Path(logs) / f"{node}.log"  # its stderr, read if it fails
                if fork:
                    argv = [f"ring_{node}", node, str(steps)]
                    proc = ForkedNode(node, _main, argv, env, log, True)
                else:
                    cmd = [sys.executable, "-m", __name__, node, str(steps)]
                    with open(log, "w") as err:
                        proc = subprocess.Popen(
                            placed_command(cmd, cpu_placement),
                            env=env,
                            stdout=subprocess.PIPE,
                            stderr=err,
                            text=True,
                        )
                place(proc.pid, node, cpu_placement)
                procs.append(proc)
            # until all have ended: one that fails (or a ring that stalls) ends the ring
            limit = time.monotonic() + 60.0 + 0.01 * steps
            while any(proc.poll() is None for proc in procs):
                for node, proc in zip(nodes, procs):
                    if proc.poll():
                        log = Path(logs) / f"{node}.log"
                        tail = log.read_text()[-2000:] if log.exists() else ""
                        raise RuntimeError(f"ring node {node}: exit status {proc.poll()}\n{tail}")
                if time.monotonic() > limit:
                    alive = [n for n, proc in zip(nodes, procs) if proc.poll() is None]
                    raise RuntimeError(f"ring of {steps} steps: {', '.join(alive)} still running")
                time.sleep(0.05)
            for proc in procs:
                for line in proc.stdout.read().split():
                    key, _, value = line.partition("=")
                    marks[key] = float(value)
        finally:
            for proc in procs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                if proc.stdout is not None:
                    proc.stdout.close()
    return marks


def run_ring(
    mode: str, steps: int, localhost_only: bool = True, cpu_placement: str = "split"
) -> dict:
    """The bare ring for ``steps`` steps in ``mode`` (``processes`` or ``composed``): wall
    seconds from the start (of the processes, or of the nodes here) to step 0 and to the
    recorder's last message. Its processes are placed on CPUs as the graph's are
    (:func:`~stepper_sim.graph.launcher.placement`)."""
    from ..graph.launcher import DomainLease, ros_env

    lease = DomainLease()
    env = ros_env(lease.domain_id, localhost_only)
    t0 = time.time()
    try:
        if mode == "processes":
            marks = _run_ring_processes(steps, env, cpu_placement)
        else:
            import rclpy

            old = dict(os.environ)
            os.environ.update(env)
            marks = {}
            rclpy.init()
            try:
                nodes = [
                    _ring_node(n, steps, marks) for n in (c.RECORDER, *c.CONTROL_NODES, c.PLANT)
                ]
                _spin(nodes)
            finally:
                rclpy.shutdown()
                os.environ.clear()
                os.environ.update(old)
    finally:
        lease.release()
    return {"startup_s": marks["step0"] - t0, "wall_s": marks["end"] - t0, "steps": steps}


def _main(argv):
    import rclpy

    name, steps = argv[0], int(argv[1])
    marks = {}
    rclpy.init()
    try:
        _spin([_ring_node(name, steps, marks)])
    finally:
        rclpy.shutdown()
    print(" ".join(f"{k}={v!r}" for k, v in marks.items()), flush=True)


if __name__ == "__main__":
    _main(sys.argv[1:])
