"""The how-to's by-hand commands (docs/howto/nodes-by-hand.md), as written there, in any start
order; controllers on a bag.

The five commands are read from the how-to's block under "Running each node on
its own" (so the two cannot drift apart); only the bag path and the 10 s
duration are replaced, by a temporary folder and 1 s.
"""

import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stepper_interfaces import contract as c
from stepper_sim.bags.reader import bag_info
from stepper_sim.graph.launcher import DomainLease, processes, ros_env
from stepper_sim.graph.modes import execute
from stepper_sim.specs import RunSpec

from conftest import CONFIG, ROOT
from test_modes_and_replay import payloads

STEPS = 4001  # 1 s at 4 kHz, stamps 0 .. 1 s


def readme_commands(bag: Path) -> dict[str, list[str]]:
    """Executable name -> argv of the how-to's five by-hand commands."""
    block = (ROOT / "docs/howto/nodes-by-hand.md").read_text().split("\n\n")
    lines = next(b for b in block if "bag_recorder --ros-args" in b).strip().splitlines()
    out = {}
    for line in lines:
        line = line.replace("bags/by_hand", str(bag))
        line = re.sub(r"(stop_after_s|duration_s):=10\.0", r"\1:=1.0", line)
        argv = shlex.split(line)
        out[argv[0]] = argv
    assert sorted(out) == sorted(
        [
            "bag_recorder",
            "speed_filter",
            "position_controller",
            "current_controller",
            "motor_plant",
        ]
    )
    return out


@pytest.fixture
def graph(tmp_path):
    """Starts the how-to's commands in a domain of its own; stops by PID whatever it started."""
    lease = DomainLease()
    env = ros_env(lease.domain_id)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env["PATH"]
    started = {}

    def start(name, argv):
        log = open(tmp_path / f"{name}.log", "w")
        started[name] = subprocess.Popen(
            argv, env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT
        )
        return started[name]

    yield start, started
    for p in started.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in started.values():
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    lease.release()


def wait_exit(proc, timeout):
    end = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < end:
        time.sleep(0.1)
    return proc.poll()


ORDERS = {
    "README order": [
        "bag_recorder",
        "speed_filter",
        "position_controller",
        "current_controller",
        "motor_plant",
    ],
    "plant first": [
        "motor_plant",
        "bag_recorder",
        "speed_filter",
        "position_controller",
        "current_controller",
    ],
    "recorder last": [
        "speed_filter",
        "position_controller",
        "current_controller",
        "motor_plant",
        "bag_recorder",
    ],
    "no recorder": ["current_controller", "motor_plant", "speed_filter", "position_controller"],
}


@pytest.mark.parametrize("order", list(ORDERS))
def test_readme_commands_complete_a_run_in_any_order(tmp_path, graph, order):
    start, started = graph
    bag = tmp_path / "by_hand"
    cmds = readme_commands(bag)
    for name in ORDERS[order]:
        start(name, cmds[name])
        time.sleep(0.5)
    assert wait_exit(started["motor_plant"], 90) == 0, (tmp_path / "motor_plant.log").read_text()
    assert "finished at t = 1.0000 s" in (tmp_path / "motor_plant.log").read_text()
    if "bag_recorder" in started:
        assert wait_exit(started["bag_recorder"], 30) == 0
        counts = {t["topic"]: t["count"] for t in bag_info(bag)["topics"]}
        assert {t: n for t, n in counts.items() if t != c.FAULT.name} == {
            **{t.name: STEPS for t in c.TOPICS if t.per_step},
            c.PARAMETER_EVENTS.name: 0,  # no change: the nodes' start-up declarations are not kept
        }
    # the controllers keep running after the plant finished, as ROS nodes do; Ctrl-C stops them
    for name in c.CONTROL_NODES:
        assert started[name].poll() is None, name
        started[name].send_signal(signal.SIGINT)
    for name in c.CONTROL_NODES:
        assert wait_exit(started[name], 15) == 0, name
    pids = {p.pid for p in started.values()}
    assert not processes(lambda pid, ppid, cmd: pid in pids)


def replay(tmp_path, graph, source_bag, config, out):
    """The guide's recipe "Try a controller on recorded sensor data"."""
    start, started = graph
    text = (
        (ROOT / "docs/howto/nodes-by-hand.md")
        .read_text()
        .split("## Try a controller on recorded sensor data")
    )
    block = next(b for b in text[1].split("\n\n") if "bag_player --ros-args" in b)
    argv = {}
    for line in block.strip().splitlines():
        line = line.replace("config/adaptive_learning_n15.yaml", str(config))
        line = line.replace("bags/open_loop", str(out)).replace("bags/NAME", str(source_bag))
        line = line.replace("stop_after_s:=36.0", "stop_after_s:=1.0")
        a = shlex.split(line)
        argv[a[0]] = a
    for name in (
        "speed_filter",
        "position_controller",
        "current_controller",
        "bag_recorder",
        "bag_player",
    ):
        start(name, argv[name])
    assert wait_exit(started["bag_player"], 90) == 0, (tmp_path / "bag_player.log").read_text()
    assert wait_exit(started["bag_recorder"], 60) == 0
    return payloads(out)


OUTPUTS = (c.SPEED_ESTIMATE.name, c.POSITION_OUTPUT.name, c.CURRENT_OUTPUT.name)


def test_controllers_on_a_recorded_bag_reproduce_it_or_show_another_set(tmp_path, graph):
    cfg, motor = CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor.yaml"
    source = tmp_path / "source"
    execute(RunSpec(cfg, motor, 1.0, "engine", source))
    recorded = payloads(source)
    same = replay(tmp_path, graph, source, cfg, tmp_path / "same")
    for topic in OUTPUTS:
        assert same[topic] == recorded[topic], topic  # bit for bit, stamps too
    start, started = graph
    for name in list(started):
        p = started.pop(name)
        p.send_signal(signal.SIGINT)
        assert wait_exit(p, 15) == 0, name
    other = replay(tmp_path, graph, source, CONFIG / "repetitive_pade_m7.yaml", tmp_path / "other")
    for topic in OUTPUTS:
        assert [t for t, _ in other[topic]] == [t for t, _ in recorded[topic]]  # none lost
    assert other[c.POSITION_OUTPUT.name] != recorded[c.POSITION_OUTPUT.name]


def test_a_plant_that_needs_its_recorder_stops_when_the_recorder_dies(tmp_path, graph):
    """``require_recorder:=true`` (what ``stepper run`` and the launch file set): the plant
    waits for the recorder, and once the recorder is killed mid-run it stops the run with
    an error naming it, instead of running on with no bag."""
    start, started = graph
    cmds = readme_commands(tmp_path / "by_hand")
    cmds["motor_plant"] = [
        *(w.replace("duration_s:=1.0", "duration_s:=600.0") for w in cmds["motor_plant"]),
        "-p",
        "require_recorder:=true",
    ]
    cmds["bag_recorder"] = [w.replace(":=1.0", ":=600.0") for w in cmds["bag_recorder"]]
    for name in ("motor_plant", *c.CONTROL_NODES):
        start(name, cmds[name])
    time.sleep(8.0)  # longer than the plant's recorder_grace_s: it still waits
    log = (tmp_path / "motor_plant.log").read_text()
    assert started["motor_plant"].poll() is None and "step 0" not in log, log
    assert "no bag_recorder in the graph yet (require_recorder)" in log, log
    start("bag_recorder", cmds["bag_recorder"])
    end = time.monotonic() + 90
    while "step 0, with bag_recorder" not in (tmp_path / "motor_plant.log").read_text():
        assert time.monotonic() < end and started["motor_plant"].poll() is None
        time.sleep(0.2)
    time.sleep(2.0)
    started["bag_recorder"].kill()
    assert wait_exit(started["motor_plant"], 30) == 1
    log = (tmp_path / "motor_plant.log").read_text()
    # DDS drops a killed participant only at its lease's end: the plant's reliable writers
    # fill first, and it stops then, in one line naming the topic
    said = re.search(r"bag_recorder left the graph at t = [\d.]+ s: stopping the run", log) or (
        re.search(r"stopping the run at t = [\d.]+ s: cannot publish on /\S+: .*bag_recorder", log)
    )
    assert said and "Traceback" not in log, log
