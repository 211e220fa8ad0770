"""The graph launcher behind ``stepper run`` (a stand-in for ``ros2 launch``).

Starts the bag recorder, the three control nodes and the plant, each as its
own OS process with its parameter file, on a ROS domain of its own and with
DDS discovery kept on this machine; shows progress in simulated seconds;
stops every process at the end or as soon as one dies or the run stalls.

rclpy and the node modules are imported by composed mode only.
"""

from __future__ import annotations

import fcntl
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from stepper_interfaces import contract as c
from stepper_interfaces.live import CHANGES, change_entries
from stepper_interfaces.node_utils import close, spin_until

from ..errors import (
    TRIP_EXIT,
    RunError,
    TripError,
    WriteError,
    exit_status,
    write_error_line,
    writing,
)
from ..specs import RunSpec
from .forked import ForkedNode, may_fork, preload

EXECUTABLES = {
    c.RECORDER: ("bag_recorder", "stepper_sim.nodes.bag_recorder"),
    c.SPEED_FILTER: ("speed_filter", "stepper_control.nodes.speed_filter"),
    c.POSITION_CONTROLLER: ("position_controller", "stepper_control.nodes.position_controller"),
    c.CURRENT_CONTROLLER: ("current_controller", "stepper_control.nodes.current_controller"),
    c.PLANT: ("motor_plant", "stepper_sim.nodes.motor_plant"),
    "bag_player": ("bag_player", "stepper_sim.nodes.bag_player"),
}
DOMAIN_LOCK_DIR = Path("/tmp/stepper-ros-domains")
"""The lock files of the leased ROS_DOMAIN_IDs: one folder for every run on this machine,
whatever its TMPDIR, so that two runs never share a domain."""


def node_command(node: str) -> list[str]:
    """The command that starts ``node``: its console script beside this Python
    (what ``ros2 run`` finds), else ``python -m`` its module."""
    exe, module = EXECUTABLES[node]
    script = Path(sys.executable).parent / exe
    return [str(script)] if script.exists() else [sys.executable, "-m", module]


def processes(match=lambda pid, ppid, cmd: True) -> dict[int, str]:
    """Live processes (pid -> command line) that ``match(pid, ppid, cmdline)``; from /proc."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if match(int(d.name), ppid, cmd):
            out[int(d.name)] = cmd
    return out


class DomainLease:
    """A ROS_DOMAIN_ID no other stepper run on this machine holds (a locked file per id,
    which names the holder: its PID and command line)."""

    def __init__(self, first: int = 1, last: int = 100):
        """A free id of first..last (one chosen at random), or :class:`RunError`."""
        DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
        ids = list(range(first, last + 1))
        start = random.randrange(len(ids))
        holder = ""
        for d in ids[start:] + ids[:start]:
            f = open(DOMAIN_LOCK_DIR / f"{d}.lock", "a+")  # not "w": the holder's line stays
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.seek(0)
                holder = f.read().strip()
                f.close()
                continue
            f.truncate(0)
            f.write(f"pid {os.getpid()}: {' '.join(sys.argv)}\n")
            f.flush()
            self.domain_id, self._file = d, f
            return
        if first == last:
            raise RunError(
                f"ROS_DOMAIN_ID {first} is held by another stepper run on this machine "
                f"({holder or 'its holder unknown'}); choose a free one with --domain-id N, "
                "or leave ROS_DOMAIN_ID unset for a free one of 1..100"
            )
        raise RunError(f"no free ROS_DOMAIN_ID in {first}..{last}")

    def release(self):
        self._file.close()


PLACEMENTS = ("split", "none")
"""CPU placement of processes mode: ``split`` puts the four nodes of the loop on one CPU and
the recorder on another, all under ``SCHED_BATCH`` (when this process may use two or more
CPUs: :func:`place`), and starts the node processes it does not fork at one address layout
(:func:`placed_command`); ``none`` leaves it to the OS."""


def placement(node: str, how: str = "split") -> set[int] | None:
    """The CPUs ``node`` is pinned to under placement ``how``, or None (the OS decides).

    The loop is a chain of four serial hand-overs per step: a wake-up across CPUs costs more
    than the work it hands over on this kind of VM, so the chain shares one CPU; the
    recorder takes every message off that critical path, on the next CPU.
    """
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if how == "none" or len(cpus) < 2:
        return None
    return {cpus[1]} if node == c.RECORDER else {cpus[0]}


def place(pid: int, node: str, how: str = "split"):
    """Place process ``pid`` of ``node`` by :func:`placement`: pinned, and under ``SCHED_BATCH``
    (every thread it has so far; the ones it starts later inherit both). Nothing if it is
    gone.

    Under ``SCHED_BATCH`` a node that wakes another on its CPU is not preempted by it: the
    plant publishes its four messages, and a controller its output, before the consumer
    runs. Under the default policy the woken consumer takes the CPU in the middle of the
    step, and the run pays for the extra context switches (docs/performance.md).
    """
    cpus = placement(node, how)
    if cpus is None:
        return
    placed = set()
    while True:  # again until no new thread: one started between the two calls has only one
        try:
            threads = {int(t) for t in os.listdir(f"/proc/{pid}/task")} - placed
        except OSError:  # gone
            return
        if not threads:
            return
        for tid in threads:
            try:
                os.sched_setaffinity(tid, cpus)
                os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
            except (OSError, AttributeError):
                pass
        placed |= threads


def ros_env(domain_id: int, localhost_only: bool = True) -> dict:
    """The environment of every ROS process of a run: its domain, discovery on this machine."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    if localhost_only:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def placed_command(cmd: list[str], how: str = "split") -> list[str]:
    """The command line that starts a node process (not forked) under placement ``how``:
    under ``split``, run by ``setarch -R`` (util-linux), so that the address layout of every
    node is the same, not randomized, as forked nodes share the launcher's.

    Nodes started as new interpreters, each laid out at random, run the loop markedly
    slower than forked ones, and as fast with one layout (docs/performance.md). The likely
    cause is the branch predictor, which is indexed by virtual address: processes that
    take turns on one CPU keep its training only where their code is at the same
    addresses.
    """
    setarch = shutil.which("setarch") if how == "split" else None
    if how == "split" and setarch is None:
        from stepper_control.jit import fallback

        fallback(
            "setarch (util-linux) is not on PATH, so node processes start at random address "
            "layouts",
            "the loop ran 1.6x slower in nodes so started (docs/performance.md)",
        )
    return [setarch, "-R", *cmd] if setarch else list(cmd)


@dataclass
class Child:
    """A node process of a run, with its log file."""

    name: str
    proc: subprocess.Popen
    log: Path
    lines: list = field(default_factory=list)

    def tail(self) -> str:
        """The last line of its output."""
        try:
            text = self.log.read_text(errors="replace").strip().splitlines()
        except OSError:
            text = []
        lines = [x.strip() for x in text + self.lines if x.strip()]
        return lines[-1] if lines else "(no output)"


def _last_error(ch: Child) -> str:
    """A node's last error line (its log), or "" when it logged none: an INFO line is not
    the reason it ended."""
    try:
        lines = ch.log.read_text(errors="replace").strip().splitlines()
    except OSError:
        lines = []
    lines += ch.lines
    errors = [line.split("]: ", 1)[-1] for line in lines if "ERROR" in line or "error:" in line]
    return errors[-1].strip() if errors else ""


def since_command_s() -> float:
    """Wall seconds since this process started (the command, interpreter start-up and
    imports included), from /proc."""
    ticks = os.sysconf("SC_CLK_TCK")
    start = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19]) / ticks
    return float(Path("/proc/uptime").read_text().split()[0]) - start


def run_summary(
    t0: float, duration_s: float, domain=None, recorder: str = "", step0=None, last=None
) -> dict:
    """What a run returns: wall time since ``t0`` (monotonic), real-time factor, domain, the
    recorder's last words, and when step 0 was recorded (``step0``, monotonic): in wall
    seconds since ``t0`` and since the command started (:func:`since_command_s`); and when
    the recorder reported its last step (``last``, monotonic), since ``t0``."""
    now = time.monotonic()
    wall = now - t0
    return {
        "wall_s": wall,
        "simulated_s": duration_s,
        "real_time_factor": duration_s / wall,
        "domain_id": domain,
        "recorder": recorder,
        "to_step0_s": step0 - t0 if step0 is not None else None,
        "step0_after_command_s": since_command_s() - (now - step0) if step0 is not None else None,
        "to_last_step_s": last - t0 if last is not None else None,
    }


def stop_all(children, grace_s: float = 5.0):
    """SIGINT every live child (the recorder last), then SIGKILL what is left after ``grace_s``."""
    for ch in sorted(children, key=lambda ch: ch.name == c.RECORDER):
        if ch.proc.poll() is None:
            ch.proc.send_signal(signal.SIGINT)
    end = time.monotonic() + grace_s
    for ch in children:
        try:
            ch.proc.wait(max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            ch.proc.kill()
            ch.proc.wait()


def run_params(spec: RunSpec, work: Path | None = None) -> dict:
    """The parameters a run adds to the parameter files, by node: the run's own (duration,
    timeouts, the recorder's bag and the run's description) and the spec's overrides.
    ``work``: the run's scratch folder, where a paced run's plant writes its figures
    (:data:`TIMING_FILE`)."""
    out = {n: {} for n in c.GRAPH_NODES}
    out[c.PLANT]["duration_s"] = spec.duration_s
    out[c.PLANT]["input_timeout_s"] = float(spec.input_timeout_s)
    out[c.PLANT]["require_recorder"] = True  # the graph stops if its recorder dies
    if spec.realtime > 0:
        out[c.PLANT]["realtime_factor"] = float(spec.realtime)
        if work is not None:
            out[c.PLANT]["timing_file"] = str(Path(work) / TIMING_FILE)
    out[c.RECORDER] = {
        "bag_path": str(spec.bag),
        "stop_after_s": spec.duration_s,
        "compress": bool(spec.compress),
        "run_info": json.dumps(spec.run_info()),
        "live": spec.live,
        "live_rate_hz": float(spec.live_rate_hz),
    }
    for node, values in spec.node_overrides().items():
        out.setdefault(node, {}).update(values)
    for node in c.GRAPH_NODES:
        entries = change_entries(spec.changes, node)
        if entries:
            out[node][CHANGES.name] = entries
    return out


STOP_WAIT_S = 10.0
"""Wall seconds the launcher waits for the plant of a paced run to end after the bag."""

TIMING_FILE = "timing.json"
"""The file of the run's workspace where the plant of a paced run writes its deadline
figures (:func:`stepper_sim.pacing.lateness_figures`)."""


def paced_figures(spec: RunSpec, work: Path) -> dict | None:
    """The deadline figures of a paced run, also stored in its bag's metadata
    (``stepper.realtime``); None for a free-running run."""
    f = work / TIMING_FILE
    if spec.realtime <= 0 or not f.exists():
        return None
    figures = {"realtime_factor": spec.realtime, **json.loads(f.read_text())}
    meta = Path(spec.bag) / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    info = doc["rosbag2_bagfile_information"]
    info["custom_data"] = {
        **(info.get("custom_data") or {}),
        "stepper.realtime": json.dumps(figures),
    }
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))
    return figures


def write_run_params(path: Path, spec: RunSpec) -> Path:
    """A ROS 2 parameter file with :func:`run_params` (one section per node), in the run's
    scratch folder ``path.parent``."""
    doc = {n: {"ros__parameters": v} for n, v in run_params(spec, path.parent).items()}
    path.write_text(yaml.safe_dump(doc))
    return path


@contextmanager
def run_workspace(spec: RunSpec):
    """A leased ROS domain and a scratch folder with the run's parameter file, both
    given back when the run ends, however it ends. Yields (domain id, run.yaml)."""
    d = spec.domain_id
    lease = DomainLease() if d is None else DomainLease(d, d)
    work = Path(tempfile.mkdtemp(prefix="stepper-run-"))
    keep = False
    try:
        with writing("the run's parameter file", work):
            run_file = write_run_params(work / "run.yaml", spec)
        yield lease.domain_id, run_file
    except LogsKept:
        keep = True
        raise
    finally:
        lease.release()
        if not keep:
            shutil.rmtree(work, ignore_errors=True)


def run_graph(spec: RunSpec, progress=None, on_step0=None) -> dict:
    """Run the node graph of ``spec`` until its duration of simulated time is recorded:
    one process per node (pinned to CPUs by :func:`placement` ``spec.cpu_placement``), or
    in composed mode every node and the recorder in this process.

    ``progress(simulated s)`` is called as the run goes, ``on_step0(domain id)`` once step 0
    is recorded. Returns a summary dict;
    raises :class:`RunError` if a node dies or the run stalls, and re-raises
    KeyboardInterrupt after stopping everything.
    """
    if spec.mode == "composed":
        return _run_composed(spec, progress, on_step0)
    from .engine import warm  # the blocks: not for replay or the bag tools

    warm(spec.params)  # compile the blocks here if their cache is stale, not in every node
    with run_workspace(spec) as (domain, run_file):
        return _run_processes(spec, domain, run_file, progress, on_step0)


STARTUP_LIMIT_S = 90.0
"""Wall seconds a graph may take to reach step 0 before the launcher calls it stalled (the
nodes' own ``startup_timeout_s``, 60 s, names what they wait for first)."""


def _stall_limit(stall_timeout_s: float, step0) -> float:
    """The stall timeout counts from step 0; before it, start-up has :data:`STARTUP_LIMIT_S`."""
    return stall_timeout_s if step0 else max(stall_timeout_s, STARTUP_LIMIT_S)


def _stalled(sim_t: float, stall_timeout_s: float, step0) -> RunError:
    limit = _stall_limit(stall_timeout_s, step0)
    what = "no progress for" if step0 else "no step 0 after"
    return RunError(
        f"run stalled at t = {sim_t:.3f} s simulated: {what} {limit:.0f} s of wall time"
    )


class _Watch:
    """What the launcher knows of a graph run from the recorder's progress lines."""

    def __init__(self, t0: float):
        self.sim_t, self.changed, self.closed = 0.0, t0, False
        self.step0 = self.last = None

    def read(self, ch: Child):
        """Follow the recorder's stdout (a thread): ``progress T`` and ``closed ...``."""
        for line in ch.proc.stdout:
            line = line.rstrip()
            if line.startswith("progress "):
                self.sim_t = float(line.split()[1])
                self.changed = self.last = time.monotonic()
                if self.step0 is None:
                    self.step0 = self.last
            else:
                self.closed = self.closed or line.startswith("closed ")
                ch.lines.append(line)


def _start_node(node: str, spec: RunSpec, run_file: Path, env: dict, mains: dict) -> Child:
    """One node's process: forked from this process's preloaded modules (``mains``), or a
    new interpreter; placed on its CPUs."""
    exe, module = EXECUTABLES[node]
    args = ["--ros-args"]
    if node in spec.files():
        args += ["--params-file", str(spec.files()[node])]
    args += ["--params-file", str(run_file)]
    log = run_file.parent / f"{node}.log"
    if mains:
        proc = ForkedNode(
            node, mains[module].main, [exe, *args], env, log, pipe=node == c.RECORDER
        )
    else:
        with open(log, "w") as logf:
            proc = subprocess.Popen(
                placed_command(node_command(node) + args, spec.cpu_placement),
                env=env,
                stdin=subprocess.DEVNULL,
                stderr=logf,
                stdout=subprocess.PIPE if node == c.RECORDER else logf,
                text=True,
                start_new_session=True,
            )
    place(proc.pid, node, spec.cpu_placement)
    return Child(node, proc, log)


def _check_children(children: list[Child], watch: _Watch, bag) -> None:
    """Raise the error of the first child that ended before its time; a recorder that
    could not write the bag first, since the others then fail for want of it (the plant's
    reliable publisher fills up once the recorder stops reading)."""
    if any(ch.proc.poll() not in (None, 0) for ch in children):
        said = _last_error(children[0])
        if said.startswith("error: cannot write"):
            raise WriteError(
                f"node {c.RECORDER} stopped at t = {watch.sim_t:.3f} s simulated: "
                + said.removeprefix("error: ")
            )
    for ch in children:
        rc = ch.proc.poll()
        if rc is None or (rc == 0 and ch.name == c.PLANT):  # the plant ends with the run
            continue
        if rc == 0 and ch.name == c.RECORDER and watch.closed:
            continue
        said = _last_error(ch)
        if ch.name == c.PLANT and rc > 0:
            raise (TripError if rc == TRIP_EXIT else RunError)(
                f"{c.PLANT} stopped the run ({exit_status(rc)})"
                + (f": {said}" if said else f" at t = {watch.sim_t:.3f} s simulated")
            )
        at = f"at t = {watch.sim_t:.3f} s simulated"
        if ch.name == c.RECORDER:
            raise RunError(
                f"node {c.RECORDER} died ({exit_status(rc)}) {at}; the bag was not closed: "
                f"`stepper bag repair {bag}` recovers every complete chunk"
            )
        how = "stopped (exit status 0)" if rc == 0 else f"died ({exit_status(rc)})"
        raise RunError(
            f"node {ch.name} {how} {at}" + (f"; its last error: {said}" if said else "")
        )


def _run_processes(spec: RunSpec, domain: int, run_file: Path, progress, on_step0=None) -> dict:
    """One process per node, watched until the recorder has closed the bag."""
    children: list[Child] = []
    t0 = time.monotonic()
    watch = _Watch(t0)
    nodes = (c.RECORDER,) + c.CONTROL_NODES + (c.PLANT,)
    fork = may_fork()
    mains = preload(EXECUTABLES[n][1] for n in nodes) if fork else {}
    env = ros_env(domain, spec.localhost_only)
    try:
        for node in nodes:
            children.append(_start_node(node, spec, run_file, env, mains))
        threading.Thread(target=watch.read, args=(children[0],), daemon=True).start()
        while True:
            time.sleep(0.05)
            _check_children(children, watch, spec.bag)
            if children[0].proc.poll() == 0 and watch.closed:
                break
            if time.monotonic() - watch.changed > _stall_limit(spec.stall_timeout_s, watch.step0):
                raise _stalled(watch.sim_t, spec.stall_timeout_s, watch.step0)
            if on_step0 and watch.step0 is not None:
                on_step0(domain)
                on_step0 = None
            if progress:
                progress(watch.sim_t)
        summary = run_summary(
            t0, spec.duration_s, domain, "\n".join(children[0].lines), watch.step0, watch.last
        )
        if spec.realtime > 0:  # the plant writes its deadline figures as it ends
            children[-1].proc.wait(STOP_WAIT_S)
        summary["realtime"] = paced_figures(spec, run_file.parent)
        return summary
    except RunError as exc:
        stop_all(children)
        raise _with_logs(exc, run_file.parent, Path(spec.bag)) from None
    finally:
        stop_all(children)


class LogsKept(RunError):
    """A failed run whose node logs could not be copied next to the bag: they stay in the
    run's scratch folder, which is then not deleted; the message names it."""


def _with_logs(exc: RunError, work: Path, bag: Path) -> RunError:
    """``exc`` with where every node's log is: copied to ``BAG.logs``, or, where that
    fails (a full disk, say), left in ``work`` (:class:`LogsKept`)."""
    logs = bag.with_name(bag.name + ".logs")
    try:
        shutil.rmtree(logs, ignore_errors=True)
        shutil.copytree(work, logs, ignore=shutil.ignore_patterns("*.yaml", "*.json"))
    except OSError as copy_exc:  # shutil.Error too
        shutil.rmtree(logs, ignore_errors=True)
        why = write_error_line("the node logs", logs, copy_exc)
        return LogsKept(f"{exc}; {why}; every node's log stays in {work}")
    return type(exc)(f"{exc}; every node's log: {logs}")


def _run_composed(spec: RunSpec, progress, on_step0=None) -> dict:
    """Every node and the recorder in this process under one EventsExecutor, real DDS topics."""
    with run_workspace(spec) as (domain, run_file):
        keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY")
        saved = {k: os.environ.get(k) for k in keys}
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        env = ros_env(domain, spec.localhost_only)
        os.environ.update({k: v for k, v in env.items() if k in keys})
        try:
            return _run_in_process(spec, domain, run_file, progress, on_step0)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def _raise_if_stopped(ex, nodes):
    """Raise the error of a node of ``nodes`` (the recorder first, the plant last) that
    stopped the run: the plant's (a trip once the recorder has taken its fault message,
    for 2 s at most), or a controller's."""
    recorder, plant = nodes[0], nodes[-1]
    if plant.done and plant.exit_status:
        err = TripError if plant.exit_status == TRIP_EXIT else RunError
        if err is TripError:  # let the recorder take the fault message first
            from rclpy.task import Future

            end = time.monotonic() + 2.0
            while not recorder.bag.counts.get(c.FAULT.name) and time.monotonic() < end:
                spin_until(ex, Future(), 0.01)
        raise err(f"{c.PLANT} stopped the run: {plant.error_text}")
    failed = [n for n in nodes[1:-1] if n.exit_status]
    if failed:
        raise RunError(f"{failed[0].get_name()} stopped the run: {failed[0].error_text}")


def _run_in_process(spec: RunSpec, domain: int, run_file: Path, progress, on_step0=None) -> dict:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    from stepper_control.nodes.current_controller import CurrentControllerNode
    from stepper_control.nodes.position_controller import PositionControllerNode
    from stepper_control.nodes.speed_filter import SpeedFilterNode
    from stepper_sim.nodes.bag_recorder import BagRecorderNode
    from stepper_sim.nodes.motor_plant import MotorPlantNode

    files = list(dict.fromkeys(str(f) for f in spec.files().values())) + [str(run_file)]
    args = ["stepper", "--ros-args"] + [a for f in files for a in ("--params-file", f)]
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    nodes, ex = [], None
    t0 = time.monotonic()
    try:
        for cls in (
            BagRecorderNode,
            SpeedFilterNode,
            PositionControllerNode,
            CurrentControllerNode,
            MotorPlantNode,
        ):
            nodes.append(cls())
        recorder = nodes[0]
        closed = []
        step0 = []  # wall times of the first and of the latest progress report

        def on_progress(t_sim):  # called by the recorder as the run goes
            if not step0 and on_step0:
                on_step0(domain)
            step0[1:] = [time.monotonic()]
            if progress:
                progress(t_sim)

        recorder.on_progress = on_progress
        recorder.on_closed = closed.append
        recorder.on_error = lambda _text: None  # raised below as this command's one line
        finished = Future()  # the recorder closed the bag, or a node stopped
        for n in nodes:
            n.finished = finished
        ex = EventsExecutor()
        for n in nodes:
            ex.add_node(n)
        last_t, changed = -1.0, time.monotonic()
        idle = Future()  # never done: once the plant has finished, the recorder's timer runs on
        while not recorder.done:
            # returns when finished, or every 50 ms while idle
            spin_until(ex, idle if finished.done() else finished)
            now = time.monotonic()
            _raise_if_stopped(ex, nodes)
            if recorder.sim_t != last_t:
                last_t, changed = recorder.sim_t, now
            elif now - changed > _stall_limit(spec.stall_timeout_s, step0):
                raise _stalled(recorder.sim_t, spec.stall_timeout_s, step0)
        if recorder.exit_status:
            raise WriteError(recorder.error_text)
        summary = run_summary(
            t0,
            spec.duration_s,
            domain,
            "\n".join(closed),
            step0[0] if step0 else None,
            step0[-1] if step0 else None,
        )
        summary["realtime"] = paced_figures(spec, run_file.parent)
        return summary
    finally:
        close(ex, reversed(nodes))  # the recorder last: it closes the bag
        if rclpy.ok():
            rclpy.shutdown()
