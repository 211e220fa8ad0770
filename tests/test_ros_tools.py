"""The packages under the real ROS 2 Jazzy tools: ``colcon build``, ``ros2 launch``,
``ros2 run``, ``ros2 param`` and ``ros2 topic``, each started as a user starts it, as a
subprocess (``launch_testing`` is not used: its pytest plugin breaks pytest 9).

These run where the tools are installed: a full ROS 2 install, or the upstream wheels
of ``../shared/ros2-jazzy`` in the venv (``.ci/run`` installs them). Elsewhere the tier
skips with its reason. Every ``ros2`` verb that talks to the graph runs with
``--no-daemon``, so that no daemon outlives the test.
"""

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_live import _free_port, connect_live

from stepper_interfaces import contract as c
from stepper_sim.bags.reader import bag_changes, run_info
from stepper_sim.graph.launcher import DomainLease
from stepper_sim.graph.modes import execute
from stepper_sim.graph.ros_launch import ARGUMENTS
from stepper_sim.specs import RunSpec

from conftest import CONFIG, ROOT, ament_env
from test_modes_and_replay import payloads

BIN = Path(sys.executable).parent


def _which(cmd: str) -> str | None:
    """``cmd`` beside this Python, else on PATH."""
    return shutil.which(cmd, path=os.pathsep.join([str(BIN), os.environ.get("PATH", "")]))


ROS2 = _which("ros2")


def _missing() -> str | None:
    if ROS2 is None:
        return "no `ros2` command"
    try:
        import launch_ros  # noqa: F401
        import ros2launch  # noqa: F401
        import ros2param  # noqa: F401
    except ImportError as exc:
        return f"{exc.name} does not import"
    if (
        shutil.which("colcon", path=os.pathsep.join([str(BIN), os.environ.get("PATH", "")]))
        is None
    ):
        return "no `colcon` command"
    return None


MISSING = _missing()
pytestmark = pytest.mark.skipif(
    MISSING is not None,
    reason=f"the real ROS 2 tools are not installed ({MISSING}): "
    "`../shared/ros2-jazzy/install.sh .venv`, or source a ROS 2 Jazzy install",
)
LAUNCH = ["launch", "stepper_sim", "stepper_graph.launch.py"]
DURATION = 1.0  # simulated seconds of each launched run
LAUNCH_TIMEOUT_S = 180.0


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """``colcon build`` of ``src/`` into a fresh workspace; the environment a user has
    after ``. install/setup.sh`` (install prefixes and the venv on AMENT_PREFIX_PATH)."""
    ws = tmp_path_factory.mktemp("ws")
    env = ament_env()
    r = subprocess.run(
        [_which("colcon"), "build"] + ["--base-paths", str(ROOT / "src")],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    install = ws / "install"
    prefixes = [install / p for p in ("stepper_sim", "stepper_control", "stepper_interfaces")]
    site = [str(next(p.glob("lib/python3*/site-packages"))) for p in prefixes]
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([*map(str, prefixes), env["AMENT_PREFIX_PATH"]])
    env["PYTHONPATH"] = os.pathsep.join([*site, *filter(None, [os.environ.get("PYTHONPATH")])])
    env["PATH"] = os.pathsep.join([str(BIN), env.get("PATH", "")])
    env["ROS_LOG_DIR"] = str(ws / "ros_log")
    return {"env": env, "install": install}


@pytest.fixture
def ros(workspace):
    """``start(args, cwd=...)``: a ``ros2`` command on a ROS domain of this test's own,
    SIGINT at its default (as in a terminal), output to a pipe; stopped by PID at the end
    of the test (tests/conftest.py)."""
    lease = DomainLease()
    env = dict(workspace["env"], ROS_DOMAIN_ID=str(lease.domain_id))

    def start(args, cwd=ROOT, **kw):
        return subprocess.Popen(
            [ROS2, *map(str, args)],
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            preexec_fn=_as_in_a_terminal,
            **kw,
        )

    def release() -> str:
        lease.release()
        return env["ROS_DOMAIN_ID"]

    start.env, start.release = env, release
    yield start
    lease.release()


def _as_in_a_terminal():
    """A process group of its own, as a terminal's foreground job (Ctrl-C is SIGINT to the
    group: :func:`_ctrl_c`), with SIGINT at its default."""
    os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _ctrl_c(proc):
    """What Ctrl-C in its terminal does: SIGINT to ``proc``'s process group (``ros2 run``
    passes nothing on: its node gets the terminal's signal itself)."""
    os.killpg(proc.pid, signal.SIGINT)


def _finish(proc, timeout=LAUNCH_TIMEOUT_S) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _ctrl_c(proc)
        out, _ = proc.communicate(timeout=30)
        raise AssertionError(f"did not end by itself within {timeout} s:\n{out[-4000:]}")
    return out


def _engine_bag(tmp_path, config, duration=DURATION, **kw) -> Path:
    bag = tmp_path / "engine"
    execute(RunSpec(config, CONFIG / "motor.yaml", duration, "engine", bag, **kw))
    return bag


def _same_bag(got: Path, ref: Path, config: Path):
    """Every topic, stamp and byte of ``ref``, and the run info of ``stepper run``."""
    want = payloads(ref)
    have = payloads(got)
    for topic in want:
        assert have.get(topic) == want[topic], topic
    info, ref_info = run_info(got), run_info(ref)
    assert info["stepper.controller_set"] == config.stem
    assert info["params"] == ref_info["params"]
    assert info["stepper.file." + config.name] == config.read_text()
    assert "ros2 launch" in info["stepper.command"]


def test_ros2_launch_shows_the_arguments_of_the_docs(ros):
    out = _finish(ros([*LAUNCH, "--show-args"]), 60)
    shown = re.findall(r"^    '(\w+)':\n        (.+?)\n        \(default: '(.*)'\)", out, re.M)
    assert [(n, d) for n, _, d in shown] == [(n, d) for n, d, _ in ARGUMENTS], out
    text = (ROOT / "src" / "stepper_sim" / "launch" / "stepper_graph.launch.py").read_text()
    pages = (ROOT / "README.md").read_text() + (ROOT / "docs/howto/ros2-tools.md").read_text()
    for name, _, _ in ARGUMENTS:
        assert f"``{name}``" in text and f"`{name}`" in pages, name


def test_ros2_launch_ends_with_the_run_and_records_the_engine_bag(ros, tmp_path):
    """Exit 0 by itself once the bag is closed; the bag equals the engine run's, with the
    set, the files and every node's parameters in its metadata."""
    bag = tmp_path / "launched"
    t0 = time.monotonic()
    proc = ros(
        [*LAUNCH, "config:=adaptive_learning_n15.yaml", f"duration:={DURATION}"] + [f"bag:={bag}"]
    )
    out = _finish(proc)
    assert proc.returncode == 0, out[-4000:]
    assert "the run is complete" in out or "was required: shutting down" in out, out[-2000:]
    assert "Callback failed" not in out
    print(f"ros2 launch of {DURATION} s: {time.monotonic() - t0:.1f} s wall")
    cfg = CONFIG / "adaptive_learning_n15.yaml"
    _same_bag(bag, _engine_bag(tmp_path, cfg), cfg)


def _live_client(port: int, proc, follow: str) -> dict:
    """A foxglove.sdk.v1 client: subscribes to every channel and to ``follow``'s updates,
    reads until the server closes; what it saw."""
    import asyncio
    import json

    import websockets

    seen = {"channels": 0, "frames": 0}

    async def client():
        ws = await connect_live(port, proc, tries=900, pause_s=0.1)
        await ws.send(json.dumps({"op": "subscribeParameterUpdates", "parameterNames": [follow]}))
        try:
            while True:
                msg = await asyncio.wait_for(ws.recv(), 60)
                if isinstance(msg, str):
                    d = json.loads(msg)
                    if d["op"] == "advertise":
                        seen["channels"] += len(d["channels"])
                        subs = [
                            {"id": i, "channelId": ch["id"]} for i, ch in enumerate(d["channels"])
                        ]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [0]}))
                else:
                    seen["frames"] += 1
        except (websockets.ConnectionClosed, asyncio.TimeoutError):
            pass

    asyncio.run(client())
    return seen


def test_ros2_launch_with_a_bare_live_port_and_a_config_relative_to_the_current_directory(
    ros, tmp_path
):
    """``live:=PORT`` (an integer to ROS) serves the live view, with no callback error in
    the log while a client subscribes to channels and parameters; ``config:=config/...``
    is the current directory's file, not share/'s ``config/config/...``."""
    port, bag = _free_port(), tmp_path / "live"
    proc = ros(
        [*LAUNCH, "config:=config/pi_baseline.yaml", f"live:={port}"]
        + [f"duration:={DURATION}", f"bag:={bag}"]
    )
    seen = _live_client(port, proc, "/position_controller.k_theta")
    out = _finish(proc)
    assert proc.returncode == 0, out[-4000:]
    assert f"live view on port {port}" in out
    assert seen["channels"] == len(c.TOPICS) and seen["frames"] > 0, seen
    assert "Callback failed" not in out and "AttributeError" not in out, out[-4000:]
    assert "not a file" not in out
    cfg = ROOT / "config" / "pi_baseline.yaml"
    _same_bag(bag, _engine_bag(tmp_path, cfg), cfg)


def test_a_missing_config_is_refused_before_any_node_starts(ros, tmp_path):
    proc = ros([*LAUNCH, "config:=config/no_such_set.yaml", f"bag:={tmp_path / 'b'}"])
    out = _finish(proc, 60)
    assert proc.returncode == 1, out
    line = next(x for x in out.splitlines() if "no such parameter file" in x)
    assert str(ROOT / "config/no_such_set.yaml") in line
    assert "share/stepper_sim/config/config/no_such_set.yaml" in line
    assert "process started" not in out and not (tmp_path / "b").exists()
    proc = ros([*LAUNCH, "motor:=/nowhere/motor.yaml", f"bag:={tmp_path / 'b'}"])
    out = _finish(proc, 60)
    assert proc.returncode == 1 and "motor:=/nowhere/motor.yaml: no such parameter file" in out


@pytest.mark.parametrize("victim", [c.POSITION_CONTROLLER, c.RECORDER])
def test_a_node_killed_mid_run_stops_the_launch_which_names_it(ros, tmp_path, victim):
    """SIGKILL to one node while the run goes: the launch stops every other node and
    exits 1 naming it (a recorder that dies does not leave the graph running without
    its bag). The config is an absolute path."""
    from conftest import descendants

    cfg = CONFIG / "adaptive_learning_n15.yaml"
    proc = ros([*LAUNCH, f"config:={cfg}", "duration:=600", f"bag:={tmp_path / 'b'}"])
    lines = []
    while not any("progress 1." in x for x in lines):  # a second of the run recorded
        line = proc.stdout.readline()
        assert line, "".join(lines)[-4000:]
        lines.append(line)
    exe = {c.POSITION_CONTROLLER: "position_controller", c.RECORDER: "bag_recorder"}[victim]
    kids = [p for p in descendants(proc.pid) if f"/{exe}" in _cmdline(p)]
    assert len(kids) == 1, kids
    os.kill(kids[0], signal.SIGKILL)
    out = "".join(lines) + _finish(proc, 120)
    assert proc.returncode == 1, out[-4000:]
    assert re.search(rf"\[launch\]: .*node {victim} was killed by SIGKILL", out), out[-4000:]
    left = [p for p in descendants(proc.pid)]
    assert not left, left


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _doc_lines(page: str, first: str) -> list[str]:
    from test_doc_commands import commands

    return [cmd for _, cmd, _ in commands(ROOT / page) if cmd.startswith(first)]


def test_the_documented_launch_lines_run_as_written(ros, tmp_path):
    """Every ``ros2 launch`` line of README and the how-to pages, run in a copy of the
    repository's layout, with a short duration and a fresh bag folder appended (the last
    of an argument given twice wins)."""
    lines = sorted(
        {
            cmd
            for page in (
                "README.md",
                *[f"docs/howto/{p.name}" for p in (ROOT / "docs/howto").glob("*.md")],
            )
            for cmd in _doc_lines(page, "ros2 launch")
            if "--show-args" not in cmd
        }
    )
    assert lines
    for i, cmd in enumerate(lines):
        bag = tmp_path / f"doc{i}"
        proc = ros([*shlex.split(cmd)[1:], "duration:=0.5", f"bag:={bag}"])
        out = _finish(proc)
        assert proc.returncode == 0, (cmd, out[-3000:])
        assert run_info(bag)["stepper.controller_set"], cmd


def test_the_by_hand_ros2_run_lines_write_the_engines_bag(ros, tmp_path):
    """The five ``ros2 run`` lines of docs/howto/nodes-by-hand.md, as written, from a folder
    with the repository's config/: the plant and the recorder end by themselves, the
    controllers stop on Ctrl-C with status 0, and the bag is the engine run's."""
    lines = _doc_lines("docs/howto/nodes-by-hand.md", "ros2 run")[:5]
    assert [shlex.split(x)[3] for x in lines] == [
        "bag_recorder",
        "speed_filter",
        "position_controller",
        "current_controller",
        "motor_plant",
    ]
    (tmp_path / "config").symlink_to(CONFIG)
    procs = {shlex.split(x)[3]: ros(shlex.split(x)[1:], cwd=tmp_path) for x in lines}
    for name in ("motor_plant", "bag_recorder"):
        out = _finish(procs[name], 300)
        assert procs[name].returncode == 0, (name, out[-3000:])
    for name in ("speed_filter", "position_controller", "current_controller"):
        _ctrl_c(procs[name])
        out = _finish(procs[name], 30)
        assert procs[name].returncode == 0, (name, out[-3000:])
    duration = float(re.search(r"stop_after_s:=([\d.]+)", lines[0]).group(1))
    cfg = CONFIG / "pi_baseline.yaml"
    ref = payloads(_engine_bag(tmp_path, cfg, duration))
    got = payloads(tmp_path / "bags" / "by_hand")
    for topic in ref:
        assert got[topic] == ref[topic], topic


def _ros2(ros, *args, timeout=90) -> str:
    """A ``ros2`` verb on the graph, without the daemon, given time to discover it on a
    loaded machine; its output (exit status 0 asserted)."""
    extra = ["--no-daemon", "--spin-time", "3"] + (
        ["--timeout", "10"] if args[0] == "param" else []
    )
    proc = ros([*args, *extra])
    out = _finish(proc, timeout)
    assert proc.returncode == 0, (args, out)
    return out


def test_ros2_param_and_topic_on_a_running_stepper_run(ros, tmp_path):
    """``ros2 param get``, ``describe`` and ``set`` and ``ros2 topic echo --once`` on a
    graph started by ``stepper run --domain-id``: the changes (a gain, and the current
    controller's excitation switched on) are applied, recorded and replayed by the engine
    bit for bit; each refusal says what docs/howto/live.md quotes."""
    cfg = CONFIG / "adaptive_learning_n15.yaml"
    bag = tmp_path / "tuned"
    domain = ros.release()  # stepper run leases the domain it is given itself
    run = subprocess.Popen(
        [BIN / "stepper", "run", "--config", cfg, "--duration", "6", "--realtime", "0.05"]
        + ["--bag", bag, "--domain-id", domain],
        cwd=ROOT,
        env={k: v for k, v in ros.env.items() if k != "ROS_DOMAIN_ID"},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    while not any(f"export ROS_DOMAIN_ID={domain}" in x for x in lines):  # step 0
        line = run.stdout.readline()
        assert line, "".join(lines)
        lines.append(line)
    # 120 s of wall for the run: a dozen ros2 verbs of 5-10 s each on a loaded machine
    echo = _ros2(ros, "topic", "echo", "--once", c.ENCODER.name)
    assert "position:" in echo and "frame_id" in echo, echo
    got = _ros2(ros, "param", "get", "/position_controller", "k_theta")
    assert "Double value is: 13.0" in got, got
    described = _ros2(ros, "param", "describe", "/position_controller", "k_theta")
    assert "Type: double" in described and "Min value: 1e-09" in described, described
    assert "tunable" in described
    assert "Set parameter successful" in _ros2(
        ros, "param", "set", "/position_controller", "k_theta", "20.0"
    )
    for name, value in (("excitation_frequency_hz", "50.0"), ("excitation", "u_q")):
        said = _ros2(ros, "param", "set", "/current_controller", name, value)
        assert "Set parameter successful" in said, said  # a sine at u_q, switched on
    quoted = _live_page_refusals()
    for (node, name, value), want in quoted.items():
        said = _ros2(ros, "param", "set", f"/{node}", name, value)
        assert want in said, (node, name, value, said, want)
    out = _finish(run, 300)
    assert run.returncode == 0, out[-3000:]
    changes = bag_changes(bag)
    assert [(ch.node, ch.values) for ch in changes] == [
        (c.POSITION_CONTROLLER, (("k_theta", 20.0),)),
        (c.CURRENT_CONTROLLER, (("excitation_frequency_hz", 50.0),)),
        (c.CURRENT_CONTROLLER, (("excitation", "u_q"),)),
    ]
    ref = _engine_bag(tmp_path, cfg, 6.0, changes=tuple(changes))
    want, have = payloads(ref), payloads(bag)
    assert set(want) <= set(have)
    for topic in want:
        assert have[topic] == want[topic], topic


def _live_page_refusals() -> dict:
    """The refusals docs/howto/live.md quotes: (node, parameter, value) -> what
    ``ros2 param set`` prints, from its lines ``ros2 param set /NODE NAME VALUE`` followed
    by a comment ``# refused: "TEXT"``."""
    out = {}
    for line in (ROOT / "docs/howto/live.md").read_text().splitlines():
        m = re.match(r"\s*ros2 param set /(\w+) (\w+) (\S+)\s+# refused: \"(.+)\"", line)
        if m:
            out[m.groups()[:3]] = m.group(4)
    assert len(out) >= 3, out
    return out
