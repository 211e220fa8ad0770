"""CDR (XCDR1, little endian) bytes of the contract's three message types.

The nodes publish and take serialized messages (rclpy accepts ``bytes`` in
``publish`` and hands them with ``raw=True``), the recorder writes those
bytes as they are, and the in-process runner writes the very same bytes, so
that every mode of running the graph yields the same bag payloads. Padding
bytes are zero (rclpy's own serializer leaves them uninitialised); the
decoders accept either. ``tests/test_cdr.py`` checks both directions against
rclpy's serializer.
"""

from __future__ import annotations

import struct

import numpy as np

from .contract import JOINT_NAME, TOPICS, Layout, split_ns

HEADER = b"\x00\x01\x00\x00"  # CDR little endian, no options
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_CLOCK = struct.Struct("<4siI").pack


class _Buf:
    def __init__(self):
        self.b = bytearray(HEADER)

    def align(self, n):
        self.b.extend(b"\0" * ((-(len(self.b) - 4)) % n))

    def u32(self, v):
        self.align(4)
        self.b.extend(_U32.pack(v))

    def string(self, s: str):
        data = s.encode() + b"\0"
        self.u32(len(data))
        self.b.extend(data)

    def doubles(self, values) -> int | None:
        """A float64 sequence; returns the byte offset of its first element (None if empty)."""
        self.u32(len(values))
        if not values:
            return None
        self.align(8)
        at = len(self.b)
        self.b.extend(struct.pack(f"<{len(values)}d", *values))
        return at

    def finish(self) -> bytes:
        return bytes(self.b)  # no trailing padding (rosbags checks the size)

    def raw(self, fmt: str, *values):
        """Primitives packed with ``struct`` format ``fmt`` (one kind), aligned to its size."""
        self.align(struct.calcsize("<" + fmt[-1]))
        self.b.extend(struct.pack("<" + fmt, *values))

    def sequence(self, fmt: str, values):
        """A sequence of one primitive kind: its count, then (if any) the values aligned."""
        self.u32(len(values))
        if values:
            self.raw(f"{len(values)}{fmt}", *values)


# ---- rcl_interfaces/msg/ParameterEvent -----------------------------------------
_PARAM_TYPES = {bool: (1, "?"), int: (2, "q"), float: (3, "d"), str: (4, None)}
"""Python type -> (rcl_interfaces/msg/ParameterType, struct code) of a scalar value."""


def _parameter_value(buf: _Buf, v):
    """rcl_interfaces/msg/ParameterValue of ``v`` (bool, int, float, str or a list of one
    of them), its type chosen as rclpy's ``Parameter`` chooses it."""
    kind = type(v)
    if kind in _PARAM_TYPES:
        code = _PARAM_TYPES[kind][0]
        items = []
    else:
        items = list(v)
        kinds = {type(x) for x in items}
        if len(kinds) != 1 or next(iter(kinds)) not in _PARAM_TYPES:
            raise TypeError(f"no parameter type for {v!r}")
        code = _PARAM_TYPES[next(iter(kinds))][0] + 5  # BOOL_ARRAY = 6 .. STRING_ARRAY = 9
    buf.raw("B", code)
    buf.raw("?", v if code == 1 else False)
    buf.raw("q", v if code == 2 else 0)
    buf.raw("d", v if code == 3 else 0.0)
    buf.string(v if code == 4 else "")
    buf.sequence("B", [])  # byte_array_value
    for array_code, fmt in ((6, "?"), (7, "q"), (8, "d")):
        buf.sequence(fmt, items if code == array_code else [])
    strings = items if code == 9 else []
    buf.u32(len(strings))
    for x in strings:
        buf.string(x)


def encode_parameter_event(t_ns: int, node: str, values) -> bytes:
    """CDR bytes of an rcl_interfaces/msg/ParameterEvent stamped ``t_ns`` of ``node``
    (its fully qualified name) whose ``changed_parameters`` are ``values``, (name, value)
    pairs: the message rclpy builds when it accepts a change, with zero padding (rclpy's
    and Fast DDS's serializers leave padding uninitialised, so their bytes of one message
    may differ)."""
    buf = _Buf()
    buf.b.extend(_STAMP.pack(*split_ns(t_ns)))
    buf.string(node)
    buf.u32(0)  # new_parameters
    buf.u32(len(values))
    for name, v in values:
        buf.string(name)
        _parameter_value(buf, v)
    buf.u32(0)  # deleted_parameters
    return buf.finish()


# ---- rosgraph_msgs/Clock ------------------------------------------------------
def encode_clock(t_ns: int) -> bytes:
    """CDR bytes of a rosgraph_msgs/Clock at ``t_ns``."""
    return _CLOCK(HEADER, *divmod(t_ns, 1_000_000_000))


# ---- sensor_msgs/JointState ---------------------------------------------------
def _joint_state(t_ns: int, position: float, velocity: float | None, name: str):
    """Field by field: a JointState with ``name`` and ``header.stamp``, empty frame_id and
    effort. Returns (bytes, byte offsets of position[0] and velocity[0] if any)."""
    b = _Buf()
    b.b.extend(_STAMP.pack(*split_ns(t_ns)))
    b.string("")  # header.frame_id
    b.u32(1)  # name
    b.string(name)
    offsets = [b.doubles([position])]
    if velocity is None:
        b.doubles([])
    else:
        offsets.append(b.doubles([velocity]))
    b.doubles([])  # effort
    return b.finish(), offsets


class JointStateCodec:
    """Rotor JointStates (with a velocity if ``velocity``) from a template of their
    fixed bytes: one at a time or many at once, byte for byte as the field-by-field
    encoding."""

    def __init__(self, velocity: bool, name: str = JOINT_NAME):
        self.template, self.offsets = _joint_state(0, 0.0, 0.0 if velocity else None, name)
        o, tpl = self.offsets, self.template
        self.velocity, self.length = velocity, len(tpl)
        # header, stamp (int32 sec, uint32 nanosec) at 4, then fixed bytes and doubles in
        # turn: one pack or unpack of the whole message
        ends = [(12, o[0])] + ([(o[0] + 8, o[1])] if velocity else [])
        self._fixed = tuple(tpl[a:e] for a, e in ends)
        tail = tpl[o[-1] + 8 :]
        fmt = "<4siI" + "".join(f"{e - a}sd" for a, e in ends)
        self._pack = struct.Struct(fmt + f"{len(tail)}s").pack
        self._tail = tail
        self._unpack = struct.Struct(fmt).unpack_from

    def encode(self, t_ns: int, position: float, velocity: float | None = None) -> bytes:
        sec, nsec = divmod(t_ns, 1_000_000_000)
        if self.velocity:
            f0, f1 = self._fixed
            return self._pack(HEADER, sec, nsec, f0, position, f1, velocity, self._tail)
        return self._pack(HEADER, sec, nsec, self._fixed[0], position, self._tail)

    def read(self, raw) -> tuple[int, float, float | None]:
        """(stamp [ns], position[0], velocity[0] or None) of a rotor JointState: at this
        template's offsets when the message has its length and fixed bytes, else field by
        field (:func:`decode_joint_state`)."""
        if len(raw) == self.length:
            x = self._unpack(raw)
            if x[3] == self._fixed[0]:
                if not self.velocity:
                    return x[1] * 1_000_000_000 + x[2], x[4], None
                if x[5] == self._fixed[1]:
                    return x[1] * 1_000_000_000 + x[2], x[4], x[6]
        t_ns, pos, vel = decode_joint_state(raw)
        return t_ns, pos[0], vel[0] if vel else None

    def encode_rows(self, t_ns, *columns):
        """Stamps ``t_ns`` (n,) and the position (and velocity) columns -> (n, length) uint8."""
        return _rows(
            self.template,
            len(t_ns),
            [(4, _stamps(t_ns))]
            + [(o, np.asarray(v, dtype="<f8")[:, None]) for o, v in zip(self.offsets, columns)],
        )


_ROTOR = {False: JointStateCodec(False), True: JointStateCodec(True)}
_ROTOR_BY_LENGTH = {codec.length: codec for codec in _ROTOR.values()}


def encode_joint_state(
    t_ns: int, position: float, velocity: float | None = None, name: str = JOINT_NAME
) -> bytes:
    """A rotor JointState: ``name`` and ``header.stamp`` filled, empty frame_id and effort."""
    if name == JOINT_NAME:
        return _ROTOR[velocity is not None].encode(t_ns, position, velocity)
    return _joint_state(t_ns, position, velocity, name)[0]


def encode_clock_rows(t_ns):
    """:func:`encode_clock` of many stamps -> (n, 12) uint8."""
    return _rows(HEADER + bytes(8), len(t_ns), [(4, _stamps(t_ns))])


def _stamps(t_ns):
    """builtin_interfaces/Time (int32 sec, uint32 nanosec) of stamps in ns, as (n, 8) bytes."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    st = np.empty((len(t_ns), 2), dtype="<u4")
    st[:, 0], st[:, 1] = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    return st


def _rows(template: bytes, n: int, fields):
    """``n`` copies of ``template`` with (byte offset, (n, k) array) fields written in."""
    out = np.tile(np.frombuffer(template, dtype=np.uint8), (n, 1))
    for off, arr in fields:
        b = np.ascontiguousarray(arr).view(np.uint8).reshape(n, -1)
        out[:, off : off + b.shape[1]] = b
    return out


def decode_rotor(raw) -> tuple[int, float, float | None]:
    """(stamp [ns], position[0], velocity[0] or None) of a serialized rotor JointState."""
    return _ROTOR_BY_LENGTH.get(len(raw), _ROTOR[False]).read(raw)


def rotor_reader(velocity: bool):
    """:func:`decode_rotor` for a topic whose messages have a velocity or not: the graph's
    own layout first, in one call."""
    return _ROTOR[velocity].read


def decode_joint_state(raw) -> tuple[int, list[float], list[float]]:
    """(stamp ns, position, velocity) of any serialized JointState, field by field."""
    sec, nsec = _STAMP.unpack_from(raw, 4)
    pos = 12
    (n,) = _U32.unpack_from(raw, pos)  # frame_id
    pos += 4 + n
    pos += (-(pos - 4)) % 4
    (count,) = _U32.unpack_from(raw, pos)  # names
    pos += 4
    for _ in range(count):
        pos += (-(pos - 4)) % 4
        (n,) = _U32.unpack_from(raw, pos)
        pos += 4 + n
    seqs = []
    for _ in range(2):  # position, velocity
        pos += (-(pos - 4)) % 4
        (count,) = _U32.unpack_from(raw, pos)
        pos += 4
        if count:
            pos += (-(pos - 4)) % 8
            seqs.append(list(struct.unpack_from(f"<{count}d", raw, pos)))
            pos += 8 * count
        else:
            seqs.append([])
    return sec * 1_000_000_000 + nsec, seqs[0], seqs[1]


# ---- std_msgs/Float64MultiArray with a contract layout -------------------------
class ArrayCodec:
    """Encoder/decoder of one contract layout: a fixed prefix (the layout) and the doubles."""

    def __init__(self, layout: Layout):
        self.layout = layout
        b = _Buf()
        b.u32(1)  # one dimension
        b.string(layout.label)
        b.u32(layout.size)  # size
        b.u32(layout.size)  # stride
        b.u32(0)  # data_offset
        self.count_pos = len(b.b)
        b.u32(layout.size)  # data sequence length
        b.align(8)
        self.prefix = bytes(b.b)
        self.offset = len(self.prefix)
        self._data = struct.Struct(f"<{layout.size}d")
        self.length = self.offset + self._data.size  # bytes of a message
        self._pack = struct.Struct(f"<{self.offset}s{layout.size}d").pack  # prefix and data
        # the data sequence length, then (past the alignment) the data: one unpack
        pad = self.offset - self.count_pos - 4
        self._counted = struct.Struct(f"<I{pad}x{layout.size}d").unpack_from

    def encode(self, t_ns: int, values) -> bytes:
        try:
            return self._pack(self.prefix, *divmod(t_ns, 1_000_000_000), *values)
        except struct.error:
            self.layout.pack(t_ns, values)  # names the layout and the counts
            raise

    def encode_rows(self, t_ns, values):
        """:meth:`encode` of many messages at once: stamps ``t_ns`` (n,) and ``values``
        (n, size - 2) -> (n, length) uint8, row i the bytes of message i."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        data = np.empty((len(t_ns), self.layout.size), dtype="<f8")
        data[:, 0], data[:, 1] = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        data[:, 2:] = values
        return _rows(self.prefix + bytes(self._data.size), len(t_ns), ((self.offset, data),))

    def read(self, raw) -> tuple[int, tuple[float, ...]]:
        """(stamp [ns], the elements after the stamp elements) of a message with this layout:
        in one unpack where it has the layout's own label, else found by walking the layout."""
        if len(raw) == self.length:
            x = self._counted(raw, self.count_pos)
            if x[0] == self.layout.size:
                return int(x[1]) * 1_000_000_000 + int(x[2]), x[3:]
        d = self._data.unpack_from(raw, array_data_offset(raw))  # another label length
        return int(d[0]) * 1_000_000_000 + int(d[1]), d[2:]


def array_layout(raw) -> tuple[str, int]:
    """(label of the first dimension, byte offset of the first double) of any serialized
    Float64MultiArray."""
    pos = 4
    (ndim,) = _U32.unpack_from(raw, pos)
    pos += 4
    label = ""
    for i in range(ndim):
        pos += (-(pos - 4)) % 4
        (n,) = _U32.unpack_from(raw, pos)  # label: length with its NUL, then the bytes
        if i == 0:
            label = bytes(raw[pos + 4 : pos + 3 + n]).decode()
        pos += 4 + n
        pos += (-(pos - 4)) % 4
        pos += 8  # size, stride
    pos += (-(pos - 4)) % 4
    pos += 8  # data_offset, sequence length
    pos += (-(pos - 4)) % 8
    return label, pos


def array_data_offset(raw) -> int:
    """Byte offset of the first double of any serialized Float64MultiArray."""
    return array_layout(raw)[1]


def array_stamp_ns(raw, offset: int) -> int:
    """Stamp [ns] of a contract array whose data starts at ``offset``."""
    sec, nsec = struct.unpack_from("<dd", raw, offset)
    return int(sec) * 1_000_000_000 + int(nsec)


def header_stamp_ns(raw) -> int:
    """Stamp of a serialized JointState (header first) or Clock."""
    sec, nsec = _STAMP.unpack_from(raw, 4)
    return sec * 1_000_000_000 + nsec


def stamp_reader(topic):
    """A function of the CDR bytes of a ``topic`` message -> its stamp [ns]: the header stamp,
    or the stamp elements of a contract array (with its layout's offsets when the message
    has them, else found by walking the layout)."""
    if topic.layout is None:
        return header_stamp_ns
    codec = CODECS[topic.name]
    length, at, size = codec.length, codec.count_pos, topic.layout.size
    # the data sequence length, then (past the alignment) the stamp elements: one unpack
    unpack = struct.Struct(f"<I{codec.offset - at - 4}xdd").unpack_from

    def stamp(raw) -> int:
        if len(raw) == length:
            n, sec, nsec = unpack(raw, at)
            if n == size:
                return int(sec) * 1_000_000_000 + int(nsec)
        return array_stamp_ns(raw, array_data_offset(raw))

    return stamp


def stamp_of_raw(topic, raw) -> int:
    """Sim-time stamp [ns] of a serialized contract message."""
    return _STAMP_READERS[topic.name](raw)


def joined(raws) -> tuple[bytes, np.ndarray]:
    """Many serialized messages as one: (their CDR bytes one after another, the length of
    each (int64)), the form :func:`stamps_of` and the bag writer's ``write_many`` take."""
    return b"".join(raws), np.fromiter(map(len, raws), np.int64, len(raws))


def stamps_of(topic, payload: bytes, lengths) -> np.ndarray:
    """The stamps [ns] (int64) of many serialized ``topic`` messages, given :func:`joined`:
    read with numpy when the messages are all of one length (arrays: the graph's own
    layout), else one by one (:func:`stamp_of_raw`)."""
    n = len(lengths)
    if n == 0:
        return np.zeros(0, np.int64)
    codec = CODECS.get(topic.name)
    length = int(lengths[0]) if codec is None else codec.length
    if (lengths == length).all():
        rows = np.frombuffer(payload, np.uint8).reshape(n, length)
        if codec is None:  # header.stamp or clock: int32 sec, uint32 nanosec at byte 4
            sec = rows[:, 4:8].copy().view("<i4")[:, 0]
            nsec = rows[:, 8:12].copy().view("<u4")[:, 0]
        else:  # the stamp elements, where the data sequence has the layout's length
            x = rows[:, codec.offset : codec.offset + 16].copy().view("<f8")
            sec, nsec = x[:, 0], x[:, 1]
            at = codec.count_pos
            if (rows[:, at : at + 4].copy().view("<u4")[:, 0] != topic.layout.size).any():
                sec = None
        if sec is not None:
            return sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
    read, ends = _STAMP_READERS[topic.name], np.cumsum(lengths).tolist()
    starts = [0] + ends[:-1]
    return np.fromiter((read(payload[a:b]) for a, b in zip(starts, ends)), np.int64, n)


def _codecs():
    return {t.name: ArrayCodec(t.layout) for t in TOPICS if t.layout is not None}


CODECS = _codecs()
"""ArrayCodec of every Float64MultiArray topic of the contract, by topic name."""

_STAMP_READERS = {t.name: stamp_reader(t) for t in TOPICS}
