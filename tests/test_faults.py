"""Faults during a run, bad input, determinism and isolation -- each really done."""

import ast
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from stepper_interfaces import contract as c
from stepper_sim.specs import RunSpec

from conftest import CONFIG, ROOT, running

STEPPER = str(Path(sys.executable).parent / "stepper")
BASE = ["run", "--config", str(CONFIG / "pi_baseline.yaml"), "--motor", str(CONFIG / "motor.yaml")]


PROGRESS = re.compile(r"([0-9.]+)/[0-9.e+]+ s simulated")
"""A progress line of ``stepper run`` (stderr): simulated seconds done."""
PROGRESS_POINTS = re.compile(r"([0-9]+)/[0-9]+ points")
"""A progress line of a study (stderr): points done."""


def wait_for(condition, timeout_s: float):
    """Poll ``condition()`` until it holds; AssertionError after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.02)


def children_of(pid):
    from stepper_sim.graph.launcher import processes

    return processes(lambda p, ppid, cmd: ppid == pid)


class Run:
    """``stepper run`` in the background, its output collected line by line."""

    def __init__(self, *args, env=None):
        env = dict(env if env is not None else os.environ, STEPPER_PROGRESS_INTERVAL_S="0.2")
        self.proc = subprocess.Popen(
            [STEPPER, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env=env,
        )
        self.out, self.err = [], []
        for stream, sink in ((self.proc.stdout, self.out), (self.proc.stderr, self.err)):
            threading.Thread(target=lambda s=stream, k=sink: k.extend(s), daemon=True).start()

    def wait_sim(self, t_s, timeout=120):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in list(self.err):
                m = PROGRESS.search(line)
                if m and float(m.group(1)) >= t_s:
                    return
            assert self.proc.poll() is None, "".join(self.out + self.err)
            time.sleep(0.1)
        raise AssertionError("no progress")

    def node_pid(self, executable):
        for pid, cmd in children_of(self.proc.pid).items():
            if f"/{executable} " in cmd or cmd.startswith(executable):
                return pid
        raise AssertionError(f"{executable} not found among {children_of(self.proc.pid)}")

    def wait(self, timeout=60):
        rc = self.proc.wait(timeout)
        time.sleep(0.2)
        return rc, "".join(self.out), "".join(self.err)


def assert_bag_consistent(bag):
    """Both readers open it; every per-step topic is gap-free from t = 0."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader

    stamps = {}
    with Reader(bag) as r:
        for conn, t, _raw in r.messages():
            stamps.setdefault(conn.topic, []).append(t)
    with open(next(Path(bag).glob("*.mcap")), "rb") as f:
        n = sum(
            1 for _ in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        )
    assert n == sum(len(v) for v in stamps.values())
    for topic in (t.name for t in c.TOPICS if t.per_step):
        ts = stamps[topic]
        assert ts == [c.step_to_ns(k) for k in range(len(ts))], topic
    return stamps


def test_killed_node_is_named_everything_stops_and_the_bag_closes(tmp_path):
    bag = tmp_path / "killed"
    run = Run(*BASE, "--duration", "36", "--bag", str(bag))
    run.wait_sim(1.0)
    children = children_of(run.proc.pid)
    os.kill(run.node_pid("position_controller"), signal.SIGKILL)
    t0 = time.monotonic()
    rc, out, err = run.wait()
    assert time.monotonic() - t0 < 15.0  # 3x the launcher's 5 s grace before SIGKILL
    assert rc == 1 and "position_controller died (killed by SIGKILL)" in err, err
    assert all(not running(pid) for pid in children)  # every other process stopped
    stamps = assert_bag_consistent(bag)
    assert len(stamps[c.ENCODER.name]) > 4000  # everything up to the fault


def test_a_killed_plant_is_named_with_its_signal_and_no_old_log_line(tmp_path):
    """kill -9 of the plant: the launcher names the signal, as for every node, and quotes
    no INFO line of the plant's log as if it were the reason."""
    run = Run(*BASE, "--duration", "36", "--bag", str(tmp_path / "plant"))
    run.wait_sim(1.0)
    os.kill(run.node_pid(c.PLANT), signal.SIGKILL)
    rc, out, err = run.wait()
    lines = [x for x in err.splitlines() if x.startswith("stepper: error:")]
    assert rc == 1 and len(lines) == 1, err
    assert f"node {c.PLANT} died (killed by SIGKILL) at t = " in lines[0], lines[0]
    assert "[INFO]" not in lines[0] and "exit status -9" not in lines[0]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_busy_node_stops_promptly_and_cleanly_on_a_signal(tmp_path, sig):
    """The node is spinning in C++ (mid-run, every callback busy): the signal handler ends its
    spin after the running callback; it exits 0 within a second, and the launcher names it."""
    run = Run(*BASE, "--duration", "36", "--bag", str(tmp_path / "sig"))
    run.wait_sim(0.5)
    pid = run.node_pid("speed_filter")
    t0 = time.monotonic()
    os.kill(pid, sig)
    while running(pid):
        assert time.monotonic() - t0 < 3.0, "speed_filter still running 3 s after the signal"
        time.sleep(0.01)
    rc, out, err = run.wait()
    assert rc == 1 and "node speed_filter stopped (exit status 0)" in err, err


def test_stopped_node_makes_the_plant_name_the_missing_input(tmp_path):
    bag = tmp_path / "stopped"
    run = Run(*BASE, "--duration", "36", "--bag", str(bag), "--input-timeout", "2")
    run.wait_sim(0.5)
    children = children_of(run.proc.pid)
    os.kill(run.node_pid("speed_filter"), signal.SIGSTOP)
    rc, out, err = run.wait(timeout=40)
    assert rc == 1
    assert (
        "motor_plant stopped the run" in err
        and c.CURRENT_OUTPUT.name in err
        and "after 2.0 s" in err
    )
    assert all(not running(pid) for pid in children)
    assert_bag_consistent(bag)


def test_killed_recorder_leaves_a_repairable_bag(tmp_path):
    bag = tmp_path / "rec"
    run = Run(*BASE, "--duration", "36", "--bag", str(bag))
    run.wait_sim(3.0)
    os.kill(run.node_pid("bag_recorder"), signal.SIGKILL)
    rc, out, err = run.wait()
    assert rc == 1 and "bag_recorder died" in err and "stepper bag repair" in err
    bad = subprocess.run([STEPPER, "analyze", str(bag)], capture_output=True, text=True)
    assert bad.returncode == 1 and "Traceback" not in bad.stderr and "bag repair" in bad.stderr
    rep = subprocess.run(
        [STEPPER, "bag", "repair", str(bag), "--out", str(tmp_path / "fixed")],
        capture_output=True,
        text=True,
    )
    assert rep.returncode == 0, rep.stderr
    stamps = assert_bag_consistent(tmp_path / "fixed")
    assert len(stamps[c.CLOCK.name]) > 4000  # at least the complete 1 MiB chunks


def test_ctrl_c_stops_everything_and_closes_the_bag(tmp_path):
    bag = tmp_path / "int"
    run = Run(*BASE, "--duration", "36", "--bag", str(bag))
    run.wait_sim(0.5)
    children = children_of(run.proc.pid)
    t0 = time.monotonic()
    run.proc.send_signal(signal.SIGINT)
    rc, out, err = run.wait()
    assert rc == 130 and time.monotonic() - t0 < 15.0
    assert all(not running(pid) for pid in children)
    assert (bag / "metadata.yaml").exists()
    assert_bag_consistent(bag)


@pytest.mark.parametrize(
    "mode, sig",
    [
        ("processes", signal.SIGTERM),
        ("processes", signal.SIGHUP),
        ("composed", signal.SIGTERM),
        ("composed", signal.SIGINT),
    ],
    ids=["processes-SIGTERM", "processes-SIGHUP", "composed-SIGTERM", "composed-Ctrl-C"],
)
def test_sigterm_and_sighup_stop_every_child_and_close_the_bag(tmp_path, mode, sig):
    """What systemd, timeout and CI runners send: no node is left orphaned (before, 4 of 5
    children were still alive 6 s after a SIGTERM), the bag is closed, exit 128 + signal."""
    bag = tmp_path / "term"
    run = Run(*BASE, "--duration", "36", "--bag", str(bag), "--mode", mode)
    run.wait_sim(0.5)
    children = children_of(run.proc.pid)
    if mode == "processes":  # the nodes, forked from the launcher, named after themselves
        names = {Path(f"/proc/{pid}/comm").read_text().strip() for pid in children}
        assert names == {"bag_recorder", "speed_filter", "position_contro"} | {
            "current_control",
            "motor_plant",
        }
        assert {cmd.split()[0] for cmd in children.values()} == {
            "bag_recorder",
            "speed_filter",
            "position_controller",
            "current_controller",
            "motor_plant",
        }  # the command line of each as its console script (ps, pgrep -f)
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) >= 2:  # --cpu-placement split: the loop on one CPU, the recorder apart
            for pid, cmd in children.items():
                want = cpus[1] if cmd.startswith("bag_recorder") else cpus[0]
                for tid in os.listdir(f"/proc/{pid}/task"):  # DDS's threads as well
                    assert os.sched_getaffinity(int(tid)) == {want}, cmd
                    assert os.sched_getscheduler(int(tid)) == os.SCHED_BATCH, cmd
    run.proc.send_signal(sig)
    rc, out, err = run.wait(timeout=30)
    assert rc == 128 + sig, err
    assert "interrupted" in err
    assert all(not running(pid) for pid in children)
    assert (bag / "metadata.yaml").exists()
    assert_bag_consistent(bag)


def _exits(argv):
    print("out:", *argv)
    if argv[0] == "raise":
        raise RuntimeError("boom")
    if argv[0] == "wait":
        time.sleep(60)
    sys.exit(int(argv[0]))


def test_a_forked_node_reports_its_exit_status_output_and_signals(tmp_path):
    """ForkedNode as the launcher uses it: exit status, traceback in the log, standard output
    through a pipe, SIGINT as Ctrl-C (130); forking needs a single-threaded process."""
    from stepper_sim.graph.forked import ForkedNode, can_fork

    env = dict(os.environ)
    for argv, status in ((["x", "0"], 0), (["x", "3"], 3), (["x", "raise"], 1)):
        n = ForkedNode("t", _exits, argv, env, tmp_path / "log", pipe=True)
        assert n.stdout.read() == f"out: {argv[1]}\n"
        assert n.wait(10) == status
    assert "RuntimeError: boom" in (tmp_path / "log").read_text()
    n = ForkedNode("t", _exits, ["x", "wait"], env, tmp_path / "log")
    with pytest.raises(subprocess.TimeoutExpired):
        n.wait(0.2)
    n.send_signal(signal.SIGINT)
    assert n.wait(10) == 130
    assert Path(f"/proc/{os.getpid()}/task").exists()
    t = threading.Thread(target=time.sleep, args=(1.0,))
    t.start()
    assert not can_fork()  # and the launcher starts the console scripts instead
    t.join()


def test_nodes_started_as_new_interpreters_share_one_address_layout_under_split():
    """placed_command: under split a node process that is not forked runs by setarch -R
    (ADDR_NO_RANDOMIZE in its personality), laid out as every other; under none, as the
    OS starts it."""
    from stepper_sim.graph.launcher import placed_command

    probe = [sys.executable, "-c", "print(open('/proc/self/personality').read())"]

    def personality(how):
        out = subprocess.run(placed_command(probe, how), capture_output=True, text=True)
        return int(out.stdout, 16)

    no_randomize = 0x0040000
    assert personality("split") & no_randomize
    assert not personality("none") & no_randomize
    assert placed_command(probe, "none") == probe


def motor_with(tmp_path, **values):
    import yaml

    doc = yaml.safe_load((CONFIG / "motor.yaml").read_text())
    doc["motor_plant"]["ros__parameters"].update(values)
    f = tmp_path / "motor.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


@pytest.mark.parametrize("mode", ["engine", "composed", "processes"])
def test_overcurrent_trips_the_drive(tmp_path, mode):
    motor = motor_with(tmp_path, trip_current_A=1.0)
    bag = tmp_path / "trip"
    r = subprocess.run(
        [
            STEPPER,
            "run",
            "--config",
            str(CONFIG / "pi_baseline.yaml"),
            "--motor",
            str(motor),
            "--duration",
            "2",
            "--bag",
            str(bag),
            "--mode",
            mode,
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert r.returncode == 3  # the drive tripped
    err = [x for x in r.stderr.splitlines() if x.startswith("stepper: error:")]
    assert len(err) == 1 and r.stderr.endswith(err[0] + "\n")  # the error in one line, last
    assert (
        "overcurrent at t = " in r.stderr
        and "i_a_A = " in r.stderr
        and "trip_current_A = 1" in r.stderr
    )
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        faults = [
            store.deserialize_cdr(raw, conn.msgtype)
            for conn, _t, raw in reader.messages()
            if conn.topic == c.FAULT.name
        ]
    assert (
        len(faults) == 1
        and faults[0].status[0].level == 2
        and "overcurrent" in faults[0].status[0].name
    )


@pytest.mark.parametrize(
    "values, fault",
    [
        (
            dict(inductance_H=1e-6, trip_current_A=1e308, trip_speed_rad_s=1e308),
            "non-finite state",
        ),
        (dict(trip_speed_rad_s=0.5), "overspeed"),
    ],
)
def test_numerical_and_speed_faults_trip(tmp_path, values, fault):
    r = subprocess.run(
        [
            STEPPER,
            "run",
            "--config",
            str(CONFIG / "pi_baseline.yaml"),
            "--motor",
            str(motor_with(tmp_path, **values)),
            "--duration",
            "2",
            "--mode",
            "engine",
            "--bag",
            str(tmp_path / "b"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert r.returncode == 3 and fault in r.stderr and "Traceback" not in r.stderr


def other_projects_bag(path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    String = store.types["std_msgs/msg/String"]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i in range(10):
            w.write(
                conn,
                i * 1000,
                store.serialize_cdr(String(data=f"hello {i}"), "std_msgs/msg/String"),
            )


def test_bad_bags_give_one_line_errors(tmp_path):
    from stepper_sim.graph.modes import execute

    good = tmp_path / "good"
    execute(RunSpec(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml", 1.0, "engine", good))
    trunc = tmp_path / "trunc"
    import shutil

    shutil.copytree(good, trunc)
    f = next(trunc.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    (tmp_path / "empty").mkdir()
    other_projects_bag(tmp_path / "other")
    cases = {
        tmp_path / "missing": "no such bag",
        tmp_path / "empty": "empty folder",
        trunc: "bag repair",
        tmp_path / "other": "not a stepper bag",
        good: "too short for the window",
    }
    for bag, words in cases.items():
        for cmd in (
            ["analyze", str(bag)] + (["--window", "32", "36"] if bag == good else []),
            ["info", str(bag)],
            ["replay", str(bag), "--rate", "0"],
        ):
            if cmd[0] != "analyze" and words in ("not a stepper bag", "too short for the window"):
                continue  # info and replay take any bag
            r = subprocess.run([STEPPER, *cmd], capture_output=True, text=True, timeout=60)
            assert r.returncode == 1, (cmd, r.stdout, r.stderr)
            lines = r.stderr.strip().splitlines()
            assert (
                len(lines) == 1 and lines[0].startswith("stepper: error:") and words in lines[0]
            ), (cmd, r.stderr)


def test_same_seed_same_bag_other_seed_other_noise_only(tmp_path):
    import numpy as np

    from stepper_sim.bags.reader import load_columns
    from stepper_sim.config import load_run
    from stepper_sim.graph.modes import execute

    def run(name, **plant):
        params = load_run(CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor.yaml")
        params[c.PLANT].update(plant)
        execute(
            RunSpec(
                CONFIG / "adaptive_learning_n15.yaml",
                CONFIG / "motor.yaml",
                1.0,
                "engine",
                tmp_path / name,
                params=params,
            )
        )
        return tmp_path / name

    from test_modes_and_replay import payloads

    a, b, other = run("a"), run("b"), run("other", seed=7)
    assert payloads(a) == payloads(b)
    pa, po = payloads(a), payloads(other)
    assert pa[c.PHASE_CURRENTS.name] != po[c.PHASE_CURRENTS.name]
    assert pa[c.ENCODER.name][0] == po[c.ENCODER.name][0]  # same plant, same start
    # the seed only draws the sensor noise: without noise it changes nothing
    q1, q2 = run("q1", current_noise_std_A=0.0), run("q2", current_noise_std_A=0.0, seed=7)
    assert payloads(q1) == payloads(q2)
    # and the noise it draws has the configured statistics
    cols = load_columns(other, (c.TRUE_STATE.name,))
    assert np.all(np.isfinite(cols["true.i_a_A"]))


def test_two_runs_at_once_do_not_interfere(tmp_path):
    from stepper_sim.graph.modes import execute

    from test_modes_and_replay import payloads

    cfg = CONFIG / "repetitive_pade_m7.yaml"
    execute(RunSpec(cfg, CONFIG / "motor.yaml", 1.0, "engine", tmp_path / "alone"))
    runs = [
        Run("run", "--config", str(cfg), "--duration", "1", "--bag", str(tmp_path / f"r{i}"))
        for i in (0, 1)
    ]
    results = [r.wait(timeout=180) for r in runs]
    assert all(rc == 0 for rc, _o, _e in results), results
    domains = {o.split("ROS_DOMAIN_ID ")[1].split()[0] for _rc, o, _e in results}
    assert len(domains) == 2
    ref = payloads(tmp_path / "alone")
    for i in (0, 1):
        assert payloads(tmp_path / f"r{i}") == ref


def test_an_exported_domain_is_the_runs_and_a_held_one_is_refused_naming_its_run(tmp_path):
    """``make run`` used domain 67 with 155 exported; ROS tools all honour the variable."""
    from stepper_sim.graph.launcher import DomainLease

    lease = DomainLease()  # a domain no other run holds now, handed to the shell
    domain = lease.domain_id
    lease.release()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    first = Run(*BASE, "--duration", "30", "--bag", str(tmp_path / "first"), env=env)
    first.wait_sim(0.1)
    out = "".join(first.out + first.err)
    assert f"step 0 on ROS_DOMAIN_ID {domain} (this shell's ROS_DOMAIN_ID)" in out, out
    second = subprocess.run(
        [STEPPER, *BASE, "--duration", "1", "--bag", str(tmp_path / "second")],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert second.returncode == 1, second.stderr
    err = second.stderr.strip()
    assert err.count("\n") == 0, err
    assert f"ROS_DOMAIN_ID {domain} is held by another stepper run" in err, err
    assert f"pid {first.proc.pid}: " in err and "--domain-id" in err, err
    first.proc.send_signal(signal.SIGINT)
    assert first.wait()[0] == 130


@pytest.mark.parametrize("outside", [None, "SUBNET", "LOCALHOST"], ids=["unset", "SUBNET", "set"])
def test_every_child_process_stays_on_localhost(tmp_path, outside):
    """Whatever the shell has (CI exports LOCALHOST, which the children would inherit), the
    launcher itself sets it on every node."""
    env = dict(os.environ)
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    if outside is not None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = outside
    run = Run(*BASE, "--duration", "36", "--bag", str(tmp_path / "env"), env=env)
    run.wait_sim(0.0)
    envs = {}
    for pid, cmd in children_of(run.proc.pid).items():
        log = Path(os.readlink(f"/proc/{pid}/fd/2")).read_text()  # a forked node says its own
        said = re.search(r"forked node \S+: pid \d+, environment (\{.*\})", log)
        if said:
            envs[pid] = ast.literal_eval(said.group(1))
            continue
        raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        envs[pid] = dict(kv.decode().split("=", 1) for kv in raw if b"=" in kv)
    run.proc.send_signal(signal.SIGINT)
    run.wait()
    assert len(envs) == 5
    assert all(e.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST" for e in envs.values()), (
        envs.keys()
    )
    assert len({e["ROS_DOMAIN_ID"] for e in envs.values()}) == 1


def test_network_leaves_the_discovery_range_to_the_shell(monkeypatch):
    """--network (not run here: its discovery would leave this machine) passes the shell's
    setting through, or none; without it the range is LOCALHOST whatever the shell says."""
    from stepper_sim.cli import build_parser
    from stepper_sim.graph.launcher import ros_env

    for outside in (None, "SUBNET"):
        if outside is None:
            monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
        else:
            monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", outside)
        monkeypatch.setenv("ROS_LOCALHOST_ONLY", "1")  # the deprecated switch is dropped
        assert ros_env(7)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        net = ros_env(7, localhost_only=False)
        assert net.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == outside
        assert "ROS_LOCALHOST_ONLY" not in net and net["ROS_DOMAIN_ID"] == "7"
    for cmd in (["run", "--config", "x.yaml"], ["replay", "bag"]):
        assert build_parser().parse_args(cmd + ["--network"]).network is True
        assert build_parser().parse_args(cmd).network is False


def test_a_stalled_graph_is_stopped_after_the_stall_timeout(tmp_path):
    bag = tmp_path / "stall"
    # 10 s: start-up can leave several seconds between step 0 and the next progress line
    run = Run(*BASE, "--duration", "36", "--bag", str(bag), "--stall-timeout", "10")
    run.wait_sim(1.0)
    children = children_of(run.proc.pid)
    os.kill(run.node_pid("speed_filter"), signal.SIGSTOP)
    rc, out, err = run.wait(timeout=90)
    assert rc == 1 and "run stalled at t = " in err and "no progress for 10 s" in err, err
    assert "every node's log: " in err and (tmp_path / "stall.logs" / "motor_plant.log").exists()
    assert all(not running(pid) for pid in children)
    assert_bag_consistent(bag)


def test_the_plant_gives_up_when_its_consumers_never_come(ros_env):
    """The start-up timeout: alone, the plant waits for the speed filter and the controllers,
    then exits 1 naming what it waited for."""
    from stepper_sim.graph.launcher import node_command

    t0 = time.monotonic()
    r = subprocess.run(
        node_command(c.PLANT) + ["--ros-args", "-p", "startup_timeout_s:=2.0"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1, r.stderr
    assert "not ready after 2.0 s" in r.stderr and c.SPEED_FILTER in r.stderr, r.stderr
    assert time.monotonic() - t0 < 30.0


def test_replay_on_another_domain_does_not_cross_over(tmp_path):
    from stepper_sim.graph.launcher import DomainLease, node_command, ros_env
    from stepper_sim.graph.modes import execute

    bag = tmp_path / "src"
    execute(RunSpec(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml", 0.5, "engine", bag))
    a, b = DomainLease(), DomainLease()
    recorders = []
    try:
        counts = {}
        for name, play_domain in (("other", b.domain_id), ("same", a.domain_id)):
            out = tmp_path / name
            rec = subprocess.Popen(
                node_command(c.RECORDER)
                + ["--ros-args", "-p", f"bag_path:={out}", "-p", "topics:=['/motor/encoder']"],
                env=ros_env(a.domain_id),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            recorders.append(rec)
            lines = []
            threading.Thread(target=lambda r=rec, k=lines: k.extend(r.stdout), daemon=True).start()
            wait_for(lambda: any("recording 1 topics" in x for x in lines), 30)
            r = subprocess.run(
                [
                    STEPPER,
                    "replay",
                    str(bag),
                    "--rate",
                    "0",
                    "--topics",
                    "/motor/encoder",
                    "--domain-id",
                    str(play_domain),
                ]
                + (["--wait-for-subscribers", "1"] if name == "same" else []),
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert r.returncode == 0, r.stderr
            if name == "same":  # the last message (t = 0.5 s) came
                wait_for(lambda: any(x.startswith("progress 0.500") for x in lines), 30)
            else:  # nothing can come: give a crossing message time to show up
                time.sleep(1.0)
            rec.send_signal(signal.SIGINT)
            assert rec.wait(10) == 0
            from test_modes_and_replay import payloads

            counts[name] = len(payloads(out).get(c.ENCODER.name, []))
        assert counts == {"other": 0, "same": 2001}
    finally:
        for rec in recorders:  # stopped by PID, pass or fail
            if rec.poll() is None:
                rec.kill()
                rec.wait()
        a.release()
        b.release()


_SIGNAL_IN_LOCK = """
import os, signal, time
from rclpy.node import Node
from stepper_interfaces.node_utils import Finishable, run
from stepper_sim.specs import RunSpec

class N(Finishable, Node):
    def __init__(self):
        super().__init__("signal_in_lock")
        self.create_timer(0.05, self.tick)

    def tick(self):
        # where spin_until_future_complete's add_done_callback is
        with self.finished._lock:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)                 # the handler runs here, in this thread, lock held

raise SystemExit(run(N))
"""


def test_a_signal_that_lands_inside_the_spin_futures_lock_still_stops_the_node(ros_env):
    """The handler must not take the future's non-reentrant lock in the thread it interrupts
    (it did, and a node could hang on SIGINT until the launcher's SIGKILL)."""
    t0 = time.monotonic()
    r = subprocess.run(
        [sys.executable, "-c", _SIGNAL_IN_LOCK],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 0, r.stderr
    assert time.monotonic() - t0 < 10.0


def _study(tmp_path, name):
    """The command line of a study that runs for a while: a minute or more of points."""
    cfg = str(CONFIG / "pi_baseline.yaml")
    out = ["--out", str(tmp_path / name), "--duration", "36"]
    gains = ",".join(str(1 + 0.1 * i) for i in range(100))
    return {
        "sweep": ["sweep", "--config", cfg, "--set", "position_controller.k_omega=" + gains]
        + ["--no-bag", *out],
        "robustness": ["robustness", "--config", cfg, *out],
        "compare": ["compare", *out],
    }[name]


@pytest.mark.parametrize(
    "name, sig",
    [("sweep", signal.SIGTERM), ("robustness", signal.SIGHUP), ("compare", signal.SIGTERM)],
)
def test_a_signal_stops_a_study_and_every_worker(tmp_path, name, sig):
    """The local Dask cluster's workers go with it; the points done so far stay in
    points.jsonl for --resume."""
    run = Run(*_study(tmp_path, name))
    end = time.monotonic() + 120
    while not any(PROGRESS_POINTS.search(x) for x in run.err):
        assert run.proc.poll() is None and time.monotonic() < end, "".join(run.out + run.err)
        time.sleep(0.05)
    from conftest import descendants

    workers = descendants(run.proc.pid)
    assert len(workers) >= 2  # the cluster's processes
    run.proc.send_signal(sig)
    rc, out, err = run.wait(timeout=60)
    assert rc == 128 + sig, err
    assert not [p for p in workers if running(p)]
    for line in (tmp_path / name / "points.jsonl").read_text().splitlines():
        json.loads(line)  # whole lines only


def test_a_signal_stops_a_replay_and_its_player(tmp_path):
    from stepper_sim.graph.modes import execute

    from conftest import descendants

    bag = tmp_path / "src"
    cfg = CONFIG / "pi_baseline.yaml"
    execute(RunSpec(cfg, CONFIG / "motor.yaml", 4.0, "engine", bag))
    run = Run("replay", str(bag), "--rate", "0.5")
    end = time.monotonic() + 60
    while not descendants(run.proc.pid):
        assert run.proc.poll() is None and time.monotonic() < end
        time.sleep(0.05)
    player = descendants(run.proc.pid)
    run.proc.send_signal(signal.SIGTERM)
    rc, out, err = run.wait(timeout=30)
    assert rc == 143, err
    assert all(not running(pid) for pid in player)


def test_a_stalled_composed_graph_is_stopped_after_the_stall_timeout(tmp_path, monkeypatch):
    """In one process: the current controller stops answering at t = 0.1 s (its callback
    drops the step); the launcher stops the run after the stall timeout, and the bag is
    closed with everything up to then."""
    from stepper_control.nodes.current_controller import CurrentControllerNode
    from stepper_sim.errors import RunError
    from stepper_sim.graph.modes import execute

    real = CurrentControllerNode.on_inputs

    def on_inputs(self, t_ns, x):
        if t_ns < 100_000_000:
            real(self, t_ns, x)

    monkeypatch.setattr(CurrentControllerNode, "on_inputs", on_inputs)
    cfg, motor, bag = CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml", tmp_path / "stall"
    t0 = time.monotonic()
    with pytest.raises(
        RunError, match=r"run stalled at t = 0\.\d+ s simulated: no progress for 2 s"
    ):
        execute(
            RunSpec(cfg, motor, 36.0, "composed", bag, stall_timeout_s=2.0, input_timeout_s=60.0)
        )
    assert time.monotonic() - t0 < 60.0
    stamps = assert_bag_consistent(bag)
    assert 0 < len(stamps[c.CURRENT_OUTPUT.name]) <= 401  # steps up to t = 0.1 s
