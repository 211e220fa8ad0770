"""Our CDR bytes against rclpy's serializer, both directions."""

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
    assert codec.decode(theirs) == tuple(topic.layout.pack(T_NS, values))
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


def test_fast_bag_writer_writes_what_rosbags_writes(tmp_path):
    """BagWriter's fast path and rosbags' own Writer.write give byte-identical MCAP files."""
    from stepper_sim.bags.writer import BagWriter

    files = []
    for fast in (True, False):
        w = BagWriter(
            tmp_path / str(fast) / "bag", c.TOPICS, compress=False, fast=fast
        )  # same name and metadata
        assert w._fast == fast
        for k in range(12000):  # 1.7 MB: one chunk closed by the fast path
            t = c.step_to_ns(k)
            w.write(c.CLOCK.name, t, cdr.encode_clock(t))
            w.write(c.ENCODER.name, t, cdr.encode_joint_state(t, 0.001 * k))
        w.close()
        files.append(next((tmp_path / str(fast) / "bag").glob("*.mcap")).read_bytes())
    assert files[0] == files[1]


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
