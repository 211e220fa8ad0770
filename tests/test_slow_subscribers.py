"""A publisher ahead of a slow or stalled subscriber, and a node stopped while it waits at
start-up: real nodes over real DDS.

A reliable keep-all writer fails a write once about 10,000 messages wait for a subscriber
that takes none (its history and the reader's are full): a 4 s bag of encoder messages
(16,001) is enough, a 1 s one (4,001) never shows it.
"""

import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stepper_interfaces import contract as c
from stepper_sim.graph.launcher import node_command
from stepper_sim.graph.modes import execute
from stepper_sim.specs import RunSpec

from conftest import CONFIG, ROOT

ENCODER_4S = 16001  # encoder messages of a 4 s bag, stamps 0 .. 4 s


@pytest.fixture(scope="module")
def bag4(tmp_path_factory):
    bag = tmp_path_factory.mktemp("slow") / "pi4"
    execute(RunSpec(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml", 4.0, "engine", bag))
    return bag


def play(bag, *params, timeout=120, env=None):
    args = ["-p", f"bag_path:={bag}", "-p", "topics:=['/motor/encoder']", "-p", "rate:=0.0"]
    args += ["-p", "wait_for_subscribers:=1", "-p", "wait_for_consumers:=false"]
    for p in params:
        args += ["-p", p]
    cmd = node_command("bag_player") + ["--ros-args", *args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)


_SUBSCRIBER = """
import sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from stepper_interfaces import cdr, contract as c

# stalls "N:S,...": before taking message N (from 0), take nothing for S seconds
stalls = {int(n): float(s) for n, s in (x.split(":") for x in sys.argv[1].split(","))}
expect = int(sys.argv[2])
rclpy.init()
node = Node("slow_subscriber")
stamps = []

def take(raw):
    end = time.monotonic() + stalls.get(len(stamps), 0.0)
    while time.monotonic() < end and rclpy.ok():  # slow on purpose; a signal ends it
        time.sleep(0.05)
    stamps.append(cdr.decode_joint_state(raw)[0])

node.create_subscription(c.ENCODER.msg_class, c.ENCODER.name, take, c.qos(), raw=True)
ex = EventsExecutor()  # as the graph's nodes spin
ex.add_node(node)
while len(stamps) < expect and rclpy.ok():
    ex.spin_once(timeout_sec=0.1)
print(len(stamps), stamps == sorted(stamps) and len(set(stamps)) == len(stamps))
"""


def test_a_player_waits_for_a_subscriber_that_is_behind(bag4, ros_env, procs):
    """Before the fix the player died with rclpy's [FATAL] 'cannot publish data' and a
    traceback within 1.5 s; now it waits (saying for whom), and every message arrives, in
    order. It also waits at the end until its last messages are taken: the subscriber
    stalls again once the player has written them all (about 10,000 wait in the two
    histories), for longer than the player once waited (10 s), and still gets them all.
    A subscriber that is behind takes a few hundred messages a second while the writer
    holds more (Fast DDS repairs what a full history refused), so a generous
    ``publish_timeout_s`` keeps the test one of behaviour, not of this machine's load."""
    sub = procs(
        # 8 s: the player fills both histories in 1-2 s, then waits the rest in one write
        [sys.executable, "-c", _SUBSCRIBER, "0:8.0,7000:11.0", str(ENCODER_4S)],
        env=ros_env,
        stdout=subprocess.PIPE,
        text=True,
    )
    r = play(bag4, "publish_timeout_s:=150.0", env=ros_env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"played {ENCODER_4S} messages" in r.stderr, r.stderr
    assert "waiting" in r.stderr and "slow_subscriber to take its messages" in r.stderr
    assert "slow_subscriber to take its last messages" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "FATAL" not in r.stderr, r.stderr
    out, _ = sub.communicate(timeout=60)
    assert out.split() == [str(ENCODER_4S), "True"]


def test_a_player_gives_up_on_a_stalled_subscriber_in_one_line(bag4, ros_env, procs):
    sub = procs(
        [sys.executable, "-c", _SUBSCRIBER, "0:3600", str(ENCODER_4S)],
        env=ros_env,
        stdout=subprocess.DEVNULL,
    )
    t0 = time.monotonic()
    r = play(bag4, "publish_timeout_s:=2.0", env=ros_env)
    assert r.returncode == 1, r.stderr
    assert time.monotonic() - t0 < 30.0
    errors = [x for x in r.stderr.splitlines() if "ERROR" in x]
    assert len(errors) == 1, r.stderr
    assert "cannot publish on /motor/encoder: no subscriber took a message for 2." in errors[0]
    assert "subscribers: slow_subscriber" in errors[0], errors[0]
    assert "Traceback" not in r.stderr and "FATAL" not in r.stderr, r.stderr
    assert sub.poll() is None


def test_a_player_whose_last_messages_are_not_taken_fails_in_one_line(bag4, ros_env, procs):
    """A subscriber that stops taking once the player has written everything: the player
    does not end as if all was played (its last messages would go with it), it says so."""
    sub = procs(
        [sys.executable, "-c", _SUBSCRIBER, "7000:3600", str(ENCODER_4S)],
        env=ros_env,
        stdout=subprocess.DEVNULL,
    )
    r = play(bag4, "publish_timeout_s:=3.0", env=ros_env)
    assert r.returncode == 1, r.stderr
    errors = [x for x in r.stderr.splitlines() if "ERROR" in x]
    assert len(errors) == 1, r.stderr
    assert "cannot end on /motor/encoder: its last messages were not taken in 3." in errors[0]
    assert "subscribers: slow_subscriber" in errors[0], errors[0]
    assert f"played {ENCODER_4S} messages" not in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "FATAL" not in r.stderr, r.stderr
    assert sub.poll() is None


_FIRST_EVENT = """
import time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from stepper_interfaces import contract as c
from stepper_interfaces.node_utils import Finishable, subscribe_raw

class Gate:
    first_input = None

class Sub(Finishable, Node):
    pass

rclpy.init()
node, got = Sub("first_event"), []
subscribe_raw(node, c.ENCODER, got.append, Gate())
pub = node.create_publisher(c.ENCODER.msg_class, c.ENCODER.name, c.qos())
for _ in range(50):  # waiting before the executor sees the subscription: one event of 50
    pub.publish(JointState(position=[0.0]))
time.sleep(0.5)
ex = EventsExecutor()
ex.add_node(node)
end = time.monotonic() + 10
while len(got) < 50 and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.1)
print(len(got))
ex.shutdown()
node.destroy_node()
rclpy.shutdown()
"""


def test_a_first_event_of_many_messages_reaches_the_callback_of_each(ros_env):
    """The first callback of a gated subscription hands over to the node's own for the next
    messages. rclpy's EventsExecutor holds a borrowed reference to the callback for all the
    messages of one event: before the fix the first callback was freed after the first
    message, and the next call crashed (SIGSEGV every time under Python's debug allocator,
    which fills freed memory; now and then in a node waiting at start-up under load)."""
    env = {**ros_env, "PYTHONMALLOC": "debug"}
    r = subprocess.run(
        [sys.executable, "-c", _FIRST_EVENT], env=env, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["50"]


def _waiting_filter(ros_env, procs, *params):
    """A speed filter that got an encoder message and waits at start-up for its consumer
    (the position controller, never started): inside its callback."""
    args = ["--ros-args", *[a for p in params for a in ("-p", p)]]
    proc = procs(
        node_command(c.SPEED_FILTER) + args,
        env=ros_env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    return proc


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_node_waiting_at_start_up_stops_promptly_on_a_signal(bag4, ros_env, procs, sig):
    """Before the fix it ignored both until startup_timeout_s (60 s), then gave a
    TimeoutError traceback."""
    node = _waiting_filter(ros_env, procs)
    player = procs(
        node_command("bag_player")
        + ["--ros-args", "-p", f"bag_path:={bag4}", "-p", "topics:=['/motor/encoder']"]
        + ["-p", "rate:=0.0", "-p", "wait_for_subscribers:=1", "-p", "wait_for_consumers:=false"],
        env=ros_env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    err = []
    end = time.monotonic() + 60
    while not any("waiting at start-up" in x for x in err):
        assert node.poll() is None and time.monotonic() < end, "".join(err)
        err.append(node.stderr.readline())
    time.sleep(1.0)  # well inside the wait (its lines come every 3 s)
    t0 = time.monotonic()
    node.send_signal(sig)
    assert node.wait(10) == 0
    assert time.monotonic() - t0 < 3.0
    rest = node.stderr.read()
    assert "Traceback" not in rest and "FATAL" not in rest, rest
    player.wait(60)


def test_a_start_up_timeout_is_one_line_naming_what_never_came(bag4, ros_env, procs):
    node = _waiting_filter(ros_env, procs, "startup_timeout_s:=2.0")
    time.sleep(1.0)
    play(bag4, env=ros_env)
    assert node.wait(30) == 1
    err = node.stderr.read()
    errors = [x for x in err.splitlines() if "ERROR" in x]
    assert len(errors) == 1 and "Traceback" not in err and "FATAL" not in err, err
    assert "not ready after 2.0 s (startup_timeout_s)" in errors[0]
    assert f"not yet: {c.POSITION_CONTROLLER}" in errors[0], errors[0]


def _page_commands() -> list[list[str]]:
    """The two commands of the replay page's "Into a fresh node", as written there."""
    text = (ROOT / "docs/howto/replay-and-analyse.md").read_text()
    section = text.split("## Into a fresh node", 1)[1].split("\n## ", 1)[0]
    lines = [x.strip() for x in section.splitlines() if x.startswith("    ")]
    assert [x.split()[0] for x in lines] == [c.SPEED_FILTER, "stepper"], lines
    return [shlex.split(x) for x in lines]


def test_the_replay_pages_command_into_a_fresh_filter_runs_as_written(bag4, ros_env, procs):
    """Before the fix, the player died with a traceback within 1.5 s, every time."""
    filt, replay = _page_commands()
    exe = Path(sys.executable).parent
    node = procs(
        [exe / filt[0], *filt[1:]], env=ros_env, cwd=ROOT, stderr=subprocess.PIPE, text=True
    )
    time.sleep(1.0)
    replay = [str(bag4) if w == "bags/NAME" else w for w in replay]
    r = subprocess.run(
        [exe / replay[0], *replay[1:]],
        env=ros_env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout + r.stderr
    assert f"played {ENCODER_4S} messages" in out, out
    assert "Traceback" not in out and "FATAL" not in out, out
    assert node.poll() is None  # a ROS node runs on; Ctrl-C stops it
    node.send_signal(signal.SIGINT)
    assert node.wait(10) == 0
    err = node.stderr.read()
    assert "Traceback" not in err and "ERROR" not in err, err
