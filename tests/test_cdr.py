"""Our CDR bytes against rclpy's serializer, both directions."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from stepper_interfaces import cdr
from stepper_interfaces import contract as c

T_NS = c.step_to_ns(123457)


def test_joint_state_round_trips_with_rclpy():
    for vel in (2.5, None):
        raw = cdr.encode_joint_state(T_NS, 1.5, vel)
        msg = deserialize_message(raw, JointState)
        assert list(msg.name) == [c.JOINT_NAME]
        assert c.stamp_of_header(msg) == T_NS
        assert list(msg.position) == [1.5] and list(msg.velocity) == ([] if vel is None else [vel])
        theirs = serialize_message(c.joint_state(T_NS, 1.5, vel))
        assert cdr.decode_joint_state(theirs) == (T_NS, [1.5], [] if vel is None else [vel])


def test_rotor_decoder_reads_rclpys_bytes_and_any_other_joint_state():
    """decode_rotor: the graph's fixed-offset fast path and, for a JointState of another
    layout (joint name, frame_id), the field-by-field walk; both give rclpy's values."""
    for vel in (2.5, None):
        theirs = serialize_message(c.joint_state(T_NS, 1.5, vel))
        assert cdr.decode_rotor(theirs) == (T_NS, 1.5, vel)
        other = c.joint_state(T_NS, -0.25, vel)
        other.name, other.header.frame_id = ["a_much_longer_joint_name"], "base"
        raw = serialize_message(other)
        assert len(raw) != len(theirs)
        assert cdr.decode_rotor(raw) == (T_NS, -0.25, vel)
        assert cdr.stamp_of_raw(c.ENCODER, raw) == T_NS


def test_clock_and_stamps():
    msg = deserialize_message(cdr.encode_clock(T_NS), Clock)
    assert msg.clock.sec * 10**9 + msg.clock.nanosec == T_NS
    assert cdr.stamp_of_raw(c.CLOCK, cdr.encode_clock(T_NS)) == T_NS
    assert cdr.stamp_of_raw(c.ENCODER, cdr.encode_joint_state(T_NS, 0.0)) == T_NS


@pytest.mark.parametrize(
    "topic", [t for t in c.TOPICS if t.layout is not None], ids=lambda t: t.name
)
def test_arrays_round_trip_with_rclpy(topic):
    codec = cdr.ArrayCodec(topic.layout)
    values = [0.5 * i - 3.0 for i in range(topic.layout.size - 2)]
    raw = codec.encode(T_NS, values)
    msg = deserialize_message(raw, Float64MultiArray)
    assert c.Layout.names_of(msg) == topic.layout.fields
    assert list(msg.data) == topic.layout.pack(T_NS, values)
    theirs = serialize_message(topic.layout.fill(topic.layout.message(), T_NS, values))
    assert codec.read(theirs) == (T_NS, tuple(values))
    assert cdr.stamp_of_raw(topic, raw) == T_NS
    assert cdr.array_data_offset(raw) == codec.offset
    assert cdr.array_layout(theirs) == (msg.layout.dim[0].label, codec.offset)
    two = Float64MultiArray()  # a second dimension and a label of another length
    two.layout.dim = [type(msg.layout.dim[0])(label="ab", size=2, stride=4)] * 2
    two.data = [1.5, 2.5]
    raw2 = serialize_message(two)
    label, off = cdr.array_layout(raw2)
    longer = topic.layout.fill(topic.layout.message(), T_NS, values)
    longer.layout.dim[0].label += ",spare"  # the stamp found past a label of another length
    assert cdr.stamp_of_raw(topic, serialize_message(longer)) == T_NS
    assert codec.read(serialize_message(longer)) == (T_NS, tuple(values))
    assert label == "ab" and raw2[off : off + 16] == b"".join(
        x.to_bytes(8, "little") for x in (0x3FF8000000000000, 0x4004000000000000)
    )


def test_rosbags_deserializes_our_bytes():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    for vel in (2.5, None):
        msg = store.deserialize_cdr(cdr.encode_joint_state(T_NS, 1.5, vel), c.JOINT_STATE)
        assert list(msg.position) == [1.5]
    msg = store.deserialize_cdr(cdr.encode_clock(T_NS), c.CLOCK_TYPE)
    assert msg.clock.nanosec == T_NS % 10**9
    for topic in (t for t in c.TOPICS if t.layout is not None):
        raw = cdr.CODECS[topic.name].encode(T_NS, range(topic.layout.size - 2))
        assert list(store.deserialize_cdr(raw, c.ARRAY).data)[2:] == list(
            range(topic.layout.size - 2)
        )


def _crc_fields_zeroed(data: bytes) -> bytes:
    """An MCAP file with its chunk, data-section and summary CRCs set to 0 (what rosbags'
    own writer leaves there)."""
    import io

    from stepper_sim.bags.integrity import MAGIC, layout

    b = bytearray(data)
    lay = layout(io.BytesIO(data), "bag")
    at = len(MAGIC)
    while at < lay.data_end:
        length = int.from_bytes(b[at + 1 : at + 9], "little")
        if b[at] == 0x06:
            b[at + 9 + 24 : at + 9 + 28] = bytes(4)
        at += 9 + length
    b[lay.data_end + 9 : lay.data_end + 13] = bytes(4)
    b[-12:-8] = bytes(4)
    return bytes(b)


def test_bag_writer_writes_what_rosbags_writes_with_every_crc(tmp_path):
    """BagWriter and rosbags' own Writer.write give the same MCAP file but for the CRCs,
    which BagWriter fills in and mcap's own reader checks (chunks and data section)."""
    from mcap.stream_reader import StreamReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    from stepper_sim.bags.writer import BagWriter, _qos_profile, schemas

    ours, theirs = tmp_path / "ours" / "bag", tmp_path / "theirs" / "bag"
    w = BagWriter(ours, c.TOPICS, compress=False)
    r = Writer(theirs, version=9, storage_plugin=StoragePlugin.MCAP)
    r.open()
    known = schemas(sorted({t.type for t in c.TOPICS}))
    conns = {
        t.name: r.add_connection(
            t.name,
            t.type,
            msgdef=known[t.type][0],
            rihs01=known[t.type][1],
            offered_qos_profiles=[_qos_profile()],
        )
        for t in c.TOPICS
    }
    for k in range(12000):  # 1.7 MB: one chunk closed past 1 MiB
        t = c.step_to_ns(k)
        for name, raw in (
            (c.CLOCK.name, cdr.encode_clock(t)),
            (c.ENCODER.name, cdr.encode_joint_state(t, 0.001 * k)),
        ):
            w.write(name, t, raw)
            r.write(conns[name], t, raw)
    w.close()
    r.close()
    mine = next(ours.glob("*.mcap")).read_bytes()
    assert _crc_fields_zeroed(mine) == next(theirs.glob("*.mcap")).read_bytes()
    assert _crc_fields_zeroed(mine) != mine
    with open(next(ours.glob("*.mcap")), "rb") as f:  # raises on a CRC that does not hold
        records = list(StreamReader(f, validate_crcs=True).records)
    messages = [x for x in records if type(x).__name__ == "Message"]
    assert len(messages) == 24000
    with open(next(ours.glob("*.mcap")), "rb") as f:
        records = list(StreamReader(f, emit_chunks=True).records)
    data_end = [x for x in records if type(x).__name__ == "DataEnd"]
    chunks = [x for x in records if type(x).__name__ == "Chunk"]
    assert data_end[0].data_section_crc != 0 and len(chunks) == 2
    assert all(x.uncompressed_crc != 0 for x in chunks)


def test_bulk_encoders_write_the_bytes_of_the_single_ones():
    import numpy as np

    t = np.array([0, c.step_to_ns(1), c.step_to_ns(4001), T_NS, 10**12 + 250_000])
    pos = np.array([1.5, -2.0, 3.25, np.pi, 1e-300])
    for vel in (None, pos * 7.0):
        rows = cdr.JointStateCodec(vel is not None).encode_rows(
            t, pos, *(() if vel is None else (vel,))
        )
        for i in range(len(t)):
            assert rows[i].tobytes() == cdr.encode_joint_state(
                int(t[i]), pos[i], None if vel is None else vel[i]
            )
    rows = cdr.encode_clock_rows(t)
    assert [r.tobytes() for r in rows] == [cdr.encode_clock(int(x)) for x in t]
    for name, codec in cdr.CODECS.items():
        vals = np.random.default_rng(1).standard_normal((len(t), codec.layout.size - 2))
        rows = codec.encode_rows(t, vals)
        assert [r.tobytes() for r in rows] == [codec.encode(int(x), v) for x, v in zip(t, vals)], (
            name
        )


def test_bulk_bag_write_gives_the_messages_of_single_writes(tmp_path):
    """write_steps (the engine's) and write (the recorder's): the same messages in the same
    order, and both bags read back by rosbags."""
    import numpy as np
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from stepper_sim.bags.writer import BagWriter

    n = 9000
    t_of = lambda a, b: np.arange(a, b, dtype=np.int64) * c.SAMPLE_TIME_NS
    theta = np.linspace(0.0, 3.0, n)
    enc = cdr.JointStateCodec(False)
    rows = lambda a, b: [
        (c.ENCODER.name, enc.encode_rows(t_of(a, b), theta[a:b])),
        (c.CLOCK.name, cdr.encode_clock_rows(t_of(a, b))),
    ]
    bags = {}
    for how in ("bulk", "single"):
        w = BagWriter(tmp_path / how, c.TOPICS)
        if how == "bulk":
            w.write_steps(n, rows, t_of)
        else:
            for k in range(n):
                t = c.step_to_ns(k)
                w.write(c.ENCODER.name, t, cdr.encode_joint_state(t, theta[k]))
                w.write(c.CLOCK.name, t, cdr.encode_clock(t))
        w.close()
        assert w.counts[c.ENCODER.name] == w.counts[c.CLOCK.name] == n
        with open(next((tmp_path / how).glob("*.mcap")), "rb") as f:
            bags[how] = [
                (ch.topic, m.log_time, m.data)
                for _, ch, m in make_reader(f).iter_messages(log_time_order=False)
            ]
        with AnyReader([tmp_path / how]) as r:
            assert r.message_count == 2 * n
    assert len(bags["bulk"]) == 2 * n
    assert bags["bulk"] == bags["single"]


def test_the_cached_schemas_are_the_typestores(tmp_path, monkeypatch):
    """The message definitions and hashes a bag stores come from rosbags' Jazzy typestore the
    first time, and from the cache after; both are the typestore's own."""
    from rosbags.typesys import Stores, get_typestore

    from stepper_sim.bags.writer import schemas

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    types = sorted({t.type for t in c.TOPICS})
    first = schemas(types)
    cache = list((tmp_path / "stepper").glob("schemas-rosbags-*.json"))
    assert len(cache) == 1
    store = get_typestore(Stores.ROS2_JAZZY)
    for t in types:
        assert first[t] == (store.generate_msgdef(t, ros_version=2)[0], store.hash_rihs01(t))
    monkeypatch.setattr("rosbags.typesys.get_typestore", None)  # the cache alone, now
    assert schemas(types) == first


def test_many_stamps_at_once_are_the_stamps_one_by_one():
    """stamps_of (the recorder's, with numpy) against stamp_of_raw for the graph's own
    messages, for messages of mixed lengths and for an array whose label has another length
    (both read one by one)."""
    t = [0, c.step_to_ns(1), c.step_to_ns(4001), T_NS, 10**12 + 250_000]
    other = c.joint_state(T_NS, 0.5, None)
    other.name = ["another_joint"]
    cases = {
        c.CLOCK: [cdr.encode_clock(x) for x in t],
        c.ENCODER: [cdr.encode_joint_state(x, 0.25 * i) for i, x in enumerate(t)],
        c.SPEED_ESTIMATE: [cdr.encode_joint_state(x, 1.0, -2.0) for x in t]
        + [serialize_message(other)],
    }
    for topic in (x for x in c.TOPICS if x.layout is not None):
        raws = [cdr.CODECS[topic.name].encode(x, [0.5] * (topic.layout.size - 2)) for x in t]
        longer = topic.layout.fill(topic.layout.message(), T_NS, [1.0] * (topic.layout.size - 2))
        longer.layout.dim[0].label += ",spare"
        cases[topic] = raws + [serialize_message(longer)]
        assert list(cdr.stamps_of(topic, *cdr.joined(raws))) == t  # the numpy path
    for topic, raws in cases.items():
        got = cdr.stamps_of(topic, *cdr.joined(raws))
        assert got.dtype == np.int64
        assert list(got) == [cdr.stamp_of_raw(topic, r) for r in raws], topic.name
    assert len(cdr.stamps_of(c.CLOCK, *cdr.joined([]))) == 0


def test_writing_many_at_once_writes_the_bag_of_single_writes(tmp_path):
    """write_many (the recorder's: batches merged by stamp, topics in the order given) writes
    byte for byte the bag that write gives called message by message in that order, chunks
    closed past 1 MiB included (batches that end inside a chunk and span two), with single
    writes in between and messages of another length within a batch."""
    from stepper_sim.bags.writer import BagWriter

    n, rng = 9000, np.random.default_rng(2)
    t = [c.step_to_ns(k) for k in range(n)]
    enc = [cdr.encode_joint_state(x, 0.001 * k) for k, x in enumerate(t)]
    other = c.joint_state(t[5], 0.5, None)
    other.name = ["another_joint"]
    enc[5] = serialize_message(other)  # longer than the rest
    cur = [
        cdr.CODECS[c.CURRENT_OUTPUT.name].encode(
            x, rng.standard_normal(len(c.CURRENT_OUTPUT_LAYOUT.slot))
        )
        for x in t
    ]
    clk = [cdr.encode_clock(x) for x in t]
    single = range(4001, 4004)  # written one by one in the "many" bag too
    files = []
    for how in ("many", "single"):
        w = BagWriter(tmp_path / how / "bag", c.TOPICS, compress=False)
        if how == "many":
            edges = [0, 1, 700, 4000, 4001, 4004, 8999, n]  # about 1.5 MiB in all
            for a, b in zip(edges, edges[1:]):
                if a in single:
                    for k in range(a, b):
                        w.write(c.CLOCK.name, t[k - 1], clk[k - 1])
                        w.write(c.ENCODER.name, t[k], enc[k])
                        w.write(c.CURRENT_OUTPUT.name, t[k], cur[k])
                    continue
                # the clock arrives a step late: merged back into the order of the stamps
                late = slice(max(0, a - 1), b - 1)
                w.write_many(
                    [
                        (c.ENCODER.name, t[a:b], *cdr.joined(enc[a:b])),
                        (c.CURRENT_OUTPUT.name, t[a:b], *cdr.joined(cur[a:b])),
                        (c.CLOCK.name, t[late], *cdr.joined(clk[late])),
                    ]
                )
            w.write_many([(c.CLOCK.name, t[-1:], *cdr.joined(clk[-1:]))])
        else:
            for k in range(n):  # the order of the stamps, and of the batches within a step
                w.write(c.ENCODER.name, t[k], enc[k])
                w.write(c.CURRENT_OUTPUT.name, t[k], cur[k])
                w.write(c.CLOCK.name, t[k], clk[k])
        assert w.counts == {
            x.name: n if x.name in (c.ENCODER.name, c.CURRENT_OUTPUT.name, c.CLOCK.name) else 0
            for x in c.TOPICS
        }
        w.close()
        files.append(next((tmp_path / how / "bag").glob("*.mcap")).read_bytes())
    assert len(files[0]) > 2**20 and files[0] == files[1]


_RECORDER_DRAINS = """
import json, sys
import rclpy
from stepper_interfaces import cdr, contract as c
rclpy.init(args=["x", "--ros-args", "-p", "bag_path:=" + sys.argv[1], "-p", "stop_after_s:=0.5",
                 "-p", "topics:=['/clock', '/motor/encoder']"])
from stepper_sim.nodes.bag_recorder import BagRecorderNode
rec = BagRecorderNode()
seen, closed = [], []
rec.on_progress, rec.on_closed = seen.append, closed.append
for a, b in ((0, 1000), (1000, 3000)):  # two drains; the plant runs on past 0.5 s
    for k in range(a, b):
        rec.inbox["/motor/encoder"].append(cdr.encode_joint_state(c.step_to_ns(k), 0.0))
    for k in range(max(0, a - 1), b - 1):  # the clock of a drain's last step comes later
        rec.inbox["/clock"].append(cdr.encode_clock(c.step_to_ns(k)))
    rec.drain()
    print(json.dumps({"done": rec.done, "seen": seen, "closed": len(closed)}), flush=True)
rec.destroy_node()
rclpy.shutdown()
"""


def test_the_recorder_writes_what_came_and_stops_at_the_step_of_stop_after(tmp_path, ros_env):
    """The recorder's drain: progress lines on multiples of the interval (with the stamp
    reached), the bag closed once every per-step topic reached stop_after_s, and nothing
    past that step written though more came in the same drain."""
    import json
    import subprocess
    import sys

    from test_modes_and_replay import payloads

    r = subprocess.run(
        [sys.executable, "-c", _RECORDER_DRAINS, str(tmp_path / "bag")],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    first, second = (json.loads(x) for x in r.stdout.split("\n") if x.startswith("{"))
    assert first == {"done": False, "seen": [pytest.approx(0.24975)], "closed": 0}
    assert second == {"done": True, "seen": [pytest.approx(0.24975), 0.5], "closed": 1}
    got = payloads(tmp_path / "bag")
    assert sorted(got) == [c.CLOCK.name, c.ENCODER.name]
    for name in got:
        assert [t for t, _ in got[name]] == [c.step_to_ns(k) for k in range(2001)], name
