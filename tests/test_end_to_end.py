"""The real nodes as processes over real DDS: 2 s of simulated time, recorded and checked."""

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from stepper_interfaces import contract as c

from conftest import CONFIG, ROOT

DURATION = 2.0
STEPS = round(DURATION / c.SAMPLE_TIME_S) + 1  # stamps 0 .. 2 s inclusive


def stepper(*args, timeout=300):
    exe = Path(sys.executable).parent / "stepper"
    return subprocess.run(
        [str(exe), *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A 2 s run as processes; every node it started was seen while it ran, and none is
    left when it ends."""
    from conftest import descendants, running

    path = tmp_path_factory.mktemp("e2e") / "pi_2s"
    exe = Path(sys.executable).parent / "stepper"
    cmd = [exe, "run", "--config", CONFIG / "pi_baseline.yaml", "--motor", CONFIG / "motor.yaml"]
    proc = subprocess.Popen(
        [str(x) for x in cmd + ["--duration", str(DURATION), "--bag", path]],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    seen = set()
    out = []
    reader = threading.Thread(target=lambda: out.append(proc.communicate(timeout=300)))
    reader.start()
    while proc.poll() is None:
        seen.update(descendants(proc.pid))
        time.sleep(0.05)
    reader.join()
    stdout, stderr = out[0]
    assert proc.returncode == 0, stdout + stderr
    assert "real-time factor" in stdout
    assert len(seen) >= 5  # the four nodes and the recorder
    assert not [p for p in seen if running(p)]  # every node stopped
    return path


def test_every_per_step_topic_has_one_message_per_step(bag):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    stamps = {t.name: [] for t in c.TOPICS}
    with Reader(bag) as reader:
        assert {x.topic for x in reader.connections} == set(stamps)
        for conn, t_log, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            if conn.msgtype == c.ARRAY:
                assert msg.layout.dim[0].label.split(",") == list(
                    c.TOPIC_BY_NAME[conn.topic].layout.fields
                )
                t = c.Layout.stamp_ns(msg.data)
            elif conn.msgtype == c.JOINT_STATE:
                assert list(msg.name) == [c.JOINT_NAME]
                t = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            else:
                t = msg.clock.sec * 10**9 + msg.clock.nanosec
            assert t == t_log  # logged at its sim stamp
            stamps[conn.topic].append(t)
    expected = [c.step_to_ns(k) for k in range(STEPS)]
    for topic, ts in stamps.items():
        if c.TOPIC_BY_NAME[topic].per_step:
            assert sorted(ts) == expected, topic  # none lost, none twice
        else:
            assert ts == [], topic  # no fault in a good run


def test_mcap_reader_with_ros2_decoder_opens_the_bag(bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    mcap_file = next(Path(bag).glob("*.mcap"))
    counts = {}
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {t.name: STEPS for t in c.TOPICS if t.per_step}


def test_the_loop_tracked(bag):
    r = stepper("analyze", str(bag), "--window", "1", "2", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["samples"] == STEPS
    assert res["max_abs_e_theta_rad"] < 0.05  # bounded tracking error
    assert 1e-4 < res["rms_e_theta_rad"] < 0.02
    # the encoder noise the 80 Hz speed filter lets into i_q*: 0.33 A on the default plant
    # (0.10 A at 40 Hz; docs/envelope.md)
    assert res["rms_e_iq_A"] < 0.5
    assert not res["bus_voltage_limit_hit"]


def test_analyze_refuses_a_window_the_bag_does_not_cover(bag):
    r = stepper("analyze", str(bag), "--window", "32", "36")
    assert r.returncode == 1
    assert "too short for the window [32, 36]" in r.stderr and "Traceback" not in r.stderr


def test_what_a_command_knows_it_says(bag, tmp_path):
    """An intact bag has nothing to repair (it used to be copied silently); a bag without
    parameter changes gives --changes-from nothing, and the run says so."""
    r = stepper("bag", "repair", str(bag), "--out", str(tmp_path / "copy"))
    assert r.returncode == 0, r.stderr
    from stepper_sim.bags.reader import bag_info

    n = sum(t["count"] for t in bag_info(bag)["topics"])
    assert r.stdout.strip() == f"{bag}: intact ({n} messages, closed by its recorder): " + (
        "nothing to repair"
    )
    assert not (tmp_path / "copy").exists()
    cfg = str(CONFIG / "pi_baseline.yaml")
    args = ["--mode", "engine", "--no-bag", "--duration", "0.01", "--changes-from", str(bag)]
    r = stepper("run", "--config", cfg, *args)
    assert r.returncode == 0, r.stderr
    notes = [x for x in r.stdout.splitlines() if "holds no parameter change" in x]
    assert len(notes) == 1 and str(bag) in notes[0], r.stdout


def test_analyze_of_a_short_bag_takes_its_last_full_period_and_says_so(bag):
    """The bag covers [0, DURATION] s with DURATION < T* = 4 s: no full period, the whole
    run; the same figures as that window given explicitly."""
    r = stepper("analyze", str(bag), "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    end = (STEPS - 1) * c.SAMPLE_TIME_S
    assert res["window_s"] == pytest.approx([0.0, end])
    assert "shorter than the paper's window" in res["note"] and "the whole run" in res["note"]
    text = stepper("analyze", str(bag)).stdout
    assert text.splitlines()[1].startswith("note: the run covers")
    same = json.loads(stepper("analyze", str(bag), "--window", "0", f"{end}", "--json").stdout)
    assert same["rms_e_theta_rad"] == res["rms_e_theta_rad"]


def test_the_chunk_reader_gives_what_rosbags_gives(bag, monkeypatch):
    """The recorder's bag (messages in arrival order) read by the numpy chunk walker and by
    rosbags' reader, message by message: the same arrays, in chunks of any size."""
    import numpy as np

    from stepper_sim.bags import reader

    topics = list(reader.PREFIXES)
    fast = reader.read_arrays(bag, topics)
    small = list(reader.iter_arrays(bag, topics, chunk=1000))
    monkeypatch.setattr(reader, "_chunks_fast", lambda path, topics: None)
    slow = reader.read_arrays(bag, topics)
    assert len(small) == -(-STEPS // 1000)
    for t in topics:
        assert fast[t][0] == slow[t][0] and fast[t][1].shape == (STEPS, len(fast[t][0]))
        assert np.array_equal(fast[t][1], slow[t][1]), t
        assert np.array_equal(np.concatenate([x[t][1] for x in small]), slow[t][1]), t
