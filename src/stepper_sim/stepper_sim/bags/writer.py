"""Writing rosbag2 MCAP bags: CDR bytes as received, or a run's rows in bulk, chunk by chunk.

Bags are standard rosbag2 folders (``metadata.yaml`` + one ``.mcap`` file
with ``ros2msg`` schemas and ``cdr`` payloads). ``rosbags``' MCAP writer writes the
header, the schemas, the channels, the summary and ``metadata.yaml``; the chunks are
built here, a whole chunk at a time with numpy, each with the CRC-32 of its records
and, unless turned off, zstd-compressed in frames that carry their content checksum.
Once the file is closed, :func:`~stepper_sim.bags.integrity.seal` puts in the data
section's and the summary's CRCs, so that every byte of the file is checked where it is
read (:mod:`stepper_sim.bags.integrity`). The log time of every message is its
simulated stamp t_k (not the wall time it arrived), so a bag does not depend on how
fast the graph ran.

The ``mcap`` library's own Writer computes the same CRCs, but it takes one message at a
time in Python (about 4 us each: 4 s for the million messages of a 36 s run, which
this writer encodes in well under a second), so it does not take this one's place.

rosbags and rclpy are imported where a bag is written: a run without a bag never
needs them.
"""

from __future__ import annotations

import struct
import threading
from collections import deque
from io import BytesIO
from pathlib import Path

import numpy as np

from stepper_interfaces import cdr
from stepper_interfaces import contract as c

from .integrity import crc32
from .records import MESSAGE_HEADER, put_messages

_HEAD = MESSAGE_HEADER.itemsize  # bytes of a Message record before its data (31)


def _message_headers(lengths, channel, t) -> np.ndarray:
    """The headers of MCAP Message records as (n, 31) bytes: data ``lengths``, ``channel``
    ids (each a scalar or one per message) and log (= publish) times ``t`` (n,) [ns]."""
    hdr = np.zeros(len(t), dtype=MESSAGE_HEADER)
    hdr["op"], hdr["length"], hdr["channel"] = 0x05, 22 + lengths, channel
    hdr["log_time"] = hdr["publish_time"] = t
    return hdr.view(np.uint8).reshape(len(t), _HEAD)


__all__ = ["schemas", "OrderedWork", "BagWriter", "RunBag", "step_payloads"]


def _qos_profile():
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_ALL,
        0,
        QosReliability.RELIABLE,
        QosDurability.VOLATILE,
        zero,
        zero,
        QosLiveliness.AUTOMATIC,
        zero,
        False,
    )


def schemas(types) -> dict[str, tuple[str, str]]:
    """(message definition, RIHS01 hash) of each message type as rosbags' Jazzy typestore
    gives them to its writer, kept in ``$XDG_CACHE_HOME/stepper/schemas-rosbags-<version>.json``
    (building the typestore would otherwise be paid at every start of a recorder)."""
    import json
    import os
    from importlib.metadata import version

    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    path = base / "stepper" / f"schemas-rosbags-{version('rosbags')}.json"
    try:
        known = json.loads(path.read_text())
    except (OSError, ValueError):
        known = {}
    if not all(t in known for t in types):
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_JAZZY)
        for t in types:
            known[t] = [store.generate_msgdef(t, ros_version=2)[0], store.hash_rihs01(t)]
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(known))
            os.replace(tmp, path)
        except OSError:  # a read-only home: build the typestore each time
            pass
    return {t: tuple(known[t]) for t in types}


class OrderedWork:
    """Work done in ``workers`` threads and finished in the order it was given.

    ``submit(then, fn, *args)`` runs ``fn(*args)`` in a thread; ``then(result)`` (if not
    None) is called here, in submission order, once it and everything before it are done.
    At most ``depth`` results wait: past that, ``submit`` waits for the oldest. ``close()``
    finishes the rest and stops the threads; an error of ``fn`` is raised where its
    ``then`` would run. For work that releases the GIL (zstd, the compiled loop).
    """

    def __init__(self, workers: int, depth: int, name: str):
        self.workers, self.depth, self.name = workers, depth, name
        self.pool, self.pending = None, deque()

    def submit(self, then, fn, *args):
        if self.pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self.pool = ThreadPoolExecutor(self.workers, thread_name_prefix=self.name)
        self.pending.append((self.pool.submit(fn, *args), then))
        while self.pending and (len(self.pending) > self.depth or self.pending[0][0].done()):
            self._finish_oldest()

    def _finish_oldest(self):
        done, then = self.pending.popleft()
        result = done.result()
        if then is not None:
            then(result)

    def close(self):
        try:
            while self.pending:
                self._finish_oldest()
        finally:
            if self.pool is not None:
                self.pool.shutdown()


class BagWriter:
    """Write contract topics to a new rosbag2 MCAP bag at ``path``.

    Parameters
    ----------
    path : str or Path
        Bag folder to create (must not exist).
    topics : sequence of contract Topic
    compress : bool
        zstd chunk compression (default on).
    custom_data : dict of str to str
        Stored in ``metadata.yaml`` (the run's parameter files, the command).
    """

    def __init__(
        self, path, topics=c.TOPICS, compress: bool = True, custom_data: dict | None = None
    ):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        self.path = Path(path)
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for k, v in (custom_data or {}).items():
            self.writer.set_custom_data(k, v)
        self.writer.open()
        known = schemas(sorted({t.type for t in topics}))
        qos = [_qos_profile()]
        self.connections = {
            t.name: self.writer.add_connection(
                t.name,
                t.type,
                msgdef=known[t.type][0],
                rihs01=known[t.type][1],
                offered_qos_profiles=qos,
            )
            for t in topics
        }
        self._counts = dict.fromkeys(self.connections, 0)  # of the messages in closed chunks
        self.closed = False
        self._compress = OrderedWork(2, self.PENDING, "bag-zstd")
        st = self.writer.storage
        if not (
            type(st).__name__ == "McapWriter"
            and all(hasattr(st, k) for k in ("chunk", "channel_stats", "chunks", "path"))
            and hasattr(self.writer, "min_timestamp")
        ):
            self.writer.close()
            raise RuntimeError(
                "rosbags' MCAP writer is not the one this writer builds on (requirements.txt "
                "pins rosbags 0.11.9): install the pinned version"
            )
        self._file = st.path
        st.bio = _CrcFile(st.bio, st.path)  # the data section's CRC as it is written
        # the messages of the open chunk: segments of (channel ids, stamps [ns], lengths,
        # offsets in the payload, payload: their CDR bytes), in the order written, and the
        # single writes not yet in a segment (channel ids, stamps, CDR bytes); its size
        self._segments, self._loose, self._size = [], ([], [], []), 0
        self._put_messages = None  # put_messages compiled for the chunk's arrays
        self._cid = {name: conn.id for name, conn in self.connections.items()}
        self._name = {cid: name for name, cid in self._cid.items()}
        self._prefix = st.chunk.bio.getvalue()  # rosbags put the schemas and channels there
        self._size = len(self._prefix)
        st.chunk.bio = type(st.chunk.bio)()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, by topic."""
        counts = dict(self._counts)
        for cid in self._loose[0]:
            counts[self._name[cid]] += 1
        for seg in self._segments:
            for cid, m in zip(*np.unique(seg[0], return_counts=True)):
                counts[self._name[int(cid)]] += int(m)
        return counts

    def write(self, topic_name: str, t_ns: int, raw: bytes):
        """One message (CDR bytes) logged at ``t_ns``: the records rosbags' McapWriter.write
        writes, chunk for chunk (pinned rosbags 0.11.9), but for the CRCs; each message is
        kept and the records of a chunk built at once when the chunk closes."""
        cids, stamps, raws = self._loose
        cids.append(self._cid[topic_name])
        stamps.append(t_ns)
        raws.append(raw)
        self._size += _HEAD + len(raw)
        if self._size > 2**20:
            self._flush()

    def write_many(self, batches):
        """Messages of several topics at once: ``batches`` of (topic name, stamps [ns],
        CDR bytes, lengths), the messages of each in the order they came, given
        :func:`~stepper_interfaces.cdr.joined`; written merged in the order of their stamps
        (equal stamps: in the order of the batches). The same bag as :meth:`write` called
        for each message in that order, with no Python per message (the recorder's hot
        path)."""
        counts = [len(b[3]) for b in batches]
        n = sum(counts)
        if not n:
            return
        t = np.concatenate([np.asarray(b[1], dtype=np.int64) for b in batches])
        order = np.lexsort((np.repeat(np.arange(len(batches)), counts), t))
        lengths = np.concatenate([np.asarray(b[3], dtype=np.int64) for b in batches])
        src = (np.cumsum(lengths) - lengths)[order]
        lengths, t = lengths[order], t[order].astype(np.uint64)
        payload = np.frombuffer(b"".join(b[2] for b in batches), np.uint8)
        self._seal()
        cids = np.repeat(np.array([self._cid[b[0]] for b in batches], np.uint16), counts)[order]
        cum = np.cumsum(_HEAD + lengths)
        start = 0
        while start < n:
            # the message past which the open chunk holds more than 1 MiB closes it
            sizes = self._size + cum[start:] - (cum[start - 1] if start else 0)
            past = int(np.searchsorted(sizes, 2**20, side="right"))
            end = min(n, start + past + 1)
            part = slice(start, end)
            self._segments.append((cids[part], t[part], lengths[part], src[part], payload))
            self._size = int(sizes[end - start - 1])
            if past < len(sizes):
                self._flush()
            start = end

    def _seal(self):
        """The single writes (:meth:`write`) not yet in a segment of the chunk, as one."""
        cids, stamps, raws = self._loose
        if raws:
            payload, lengths = cdr.joined(raws)
            self._segments.append(
                (
                    np.array(cids, np.uint16),
                    np.array(stamps, np.uint64),
                    lengths,
                    np.cumsum(lengths) - lengths,
                    np.frombuffer(payload, np.uint8),
                )
            )
            self._loose = ([], [], [])

    def _flush(self):
        """Close the open chunk: its message records in the order written
        (:func:`~stepper_sim.bags.records.put_messages`), its message indexes by channel in
        the order of their first message (rosbags' close_chunk)."""
        self._seal()
        segments = self._segments
        if not segments:
            return
        self._segments = []
        channel, t, lengths = (np.concatenate([seg[i] for seg in segments]) for i in range(3))
        head = _message_headers(lengths, channel, t)
        at = len(self._prefix)
        data = np.empty(at + _HEAD * len(t) + int(lengths.sum()), np.uint8)
        data[:at] = np.frombuffer(self._prefix, np.uint8)
        if self._put_messages is None:
            from stepper_control.jit import bind

            seg = segments[0]
            self._put_messages = bind(put_messages, head, seg[2], seg[3], seg[4], data, at)
        pos, i = at, 0
        for _, _, seg_lengths, src, payload in segments:
            m = len(seg_lengths)
            pos = self._put_messages(head[i : i + m], seg_lengths, src, payload, data, pos)
            i += m
        offsets = (at + np.cumsum(_HEAD + lengths) - (_HEAD + lengths)).astype(np.uint64)
        uniq, first = np.unique(channel, return_index=True)
        index = {}
        for cid in uniq[np.argsort(first)]:
            sel = channel == cid
            index[int(cid)] = np.stack([t[sel], offsets[sel]], axis=1)
            self._counts[self._name[int(cid)]] += int(sel.sum())
        self._put_chunk(data.tobytes(), int(t.min()), int(t.max()), index)
        self._prefix, self._size = b"", 0

    def write_steps(self, n: int, rows, t_of_step):
        """Write ``n`` steps of one message per topic per step, in bulk: the same records,
        in the same order, as ``write`` called for each message of each step.

        ``rows(a, b)`` gives, for steps a..b-1, a list of (topic name, (b - a, length)
        uint8 payload rows) in the order the topics are written within a step;
        ``t_of_step(a, b)`` their stamps [ns]. Chunks close past 1 MiB, as rosbags' do
        (at the end of a step).
        """
        self._flush()
        row_len = sum(_HEAD + p.shape[1] for _, p in rows(0, 1)) if n else 0  # the same every step
        a = 0
        while a < n:
            prefix = self._prefix  # schema and channel records not yet in a chunk
            b = min(n, a + max(1, (2**20 - len(prefix)) // row_len + 1))
            t = np.asarray(t_of_step(a, b), dtype=np.uint64)
            cols, index, col = [], {}, len(prefix)
            for name, pay in rows(a, b):
                cid = self._cid[name]
                cols += [_message_headers(pay.shape[1], cid, t), pay]
                index[cid] = np.stack(
                    [t, col + row_len * np.arange(b - a, dtype=np.uint64)], axis=1
                )
                col += _HEAD + pay.shape[1]
                self._counts[name] += b - a
            self._put_chunk(prefix + np.hstack(cols).tobytes(), int(t[0]), int(t[-1]), index)
            self._prefix, self._size = b"", 0
            a = b

    PENDING = 4
    """Chunks that may wait for their compression (1 MiB each) before the writer waits."""

    def _put_chunk(self, data: bytes, t0: int, t1: int, index: dict):
        """rosbags' McapWriter.close_chunk for a chunk given whole: its bytes, time range and
        {channel: (m, 2) uint64 rows of (log time, offset)} message indexes, with the
        statistics rosbags keeps, and the CRC-32 of its records (rosbags writes 0).

        zstd and crc32 release the GIL: a chunk is packed (:func:`_pack`) in a thread of its
        own while this one goes on (runs the loop, encodes the next chunk), and its records
        are written, in order, once it is packed."""
        st, size = self.writer.storage, len(data)
        self._compress.submit(
            lambda packed: self._write_chunk(*packed, size, t0, t1, index),
            _pack,
            data,
            bool(st.compression),
        )

    def _write_chunk(self, crc: int, packed: bytes, size: int, t0: int, t1: int, index: dict):
        w, st = self.writer, self.writer.storage
        comp = st.compression.encode()
        rec = BytesIO()
        rec.write(struct.pack("<QQQI", t0, t1, size, crc))
        rec.write(struct.pack("<I", len(comp)) + comp + struct.pack("<Q", len(packed)))
        rec.write(packed)
        chunk_start = st.bio.tell()
        _write_record(st.bio, 0x06, rec)
        chunk_end = st.bio.tell()
        offsets = []
        for cid, idx in index.items():
            offsets.append((cid, st.bio.tell()))
            rec = BytesIO()
            rec.write(struct.pack("<HI", cid, idx.nbytes))
            rec.write(idx.astype("<u8").tobytes())
            _write_record(st.bio, 0x07, rec)
            st.channel_stats[cid] += len(idx)
            w.counts[cid] += len(idx)
        ci = BytesIO()
        ci.write(
            struct.pack("<QQQQI", t0, t1, chunk_start, chunk_end - chunk_start, len(offsets) * 10)
        )
        for cid, off in offsets:
            ci.write(struct.pack("<HQ", cid, off))
        ci.write(struct.pack("<Q", st.bio.tell() - chunk_end))
        ci.write(struct.pack("<I", len(comp)) + comp + struct.pack("<QQ", len(packed), size))
        st.chunks.append(ci)
        st.message_start_time, st.message_end_time = (
            min(st.message_start_time, t0),
            max(st.message_end_time, t1),
        )
        w.min_timestamp, w.max_timestamp = min(w.min_timestamp, t0), max(w.max_timestamp, t1)

    def close(self):
        """Write the last chunk, the summary and ``metadata.yaml`` (rosbags), then the data
        section's and the summary's CRCs (:func:`~stepper_sim.bags.integrity.seal`)."""
        from .integrity import seal

        if not self.closed:
            self._flush()
            if self._prefix:  # no message at all: the schemas and channels in a chunk
                self._put_chunk(self._prefix, 2**63 - 1, 0, {})
            self._compress.close()
            bio = self.writer.storage.bio
            self.writer.close()
            seal(self._file, bio.crc_at)
            self.closed = True


class _CrcFile:
    """rosbags' MCAP file, as it writes it: the CRC-32 of every byte written so far (from
    the file's magic on), and ``crc_at``: that CRC at the offset of each record's opcode
    (the one write of a single byte rosbags makes), so that the data section's CRC is
    known once the DataEnd record's offset is, without reading the file again."""

    def __init__(self, f, path):
        f.flush()
        self.f = f
        self.crc = crc32(Path(path).read_bytes()[: f.tell()])  # magic and header
        self.crc_at = {}

    def write(self, b) -> int:
        if len(b) == 1:
            self.crc_at[self.f.tell()] = self.crc
        self.crc = crc32(b, self.crc)
        return self.f.write(b)

    def __getattr__(self, name):
        return getattr(self.f, name)


_ZSTD = threading.local()
ZSTD_LEVEL = 3
"""zstd's level for the chunks (zstd's default, which rosbags uses too)."""


def _write_record(bio, op: int, record: BytesIO) -> None:
    """An MCAP record (opcode, length, body) as rosbags' ``write_record`` writes it, from the
    body's bytes, not a view of its buffer: a write that fails keeps its arguments in its
    frames, and a ``BytesIO.getbuffer()`` view among them, freed by the garbage collector
    with its buffer, crashes CPython 3.12.1 (a segfault after the error's line)."""
    body = record.getvalue()
    bio.write(op.to_bytes(1, "little") + len(body).to_bytes(8, "little"))
    bio.write(body)


def _pack(data: bytes, compress: bool) -> tuple[int, bytes]:
    """(CRC-32 of a chunk's records, the records as stored): zstd-compressed in one frame
    that carries its size and content checksum, or as they are."""
    crc = crc32(data)
    if not compress:
        return crc, data
    cctx = getattr(_ZSTD, "cctx", None)
    if cctx is None:  # a compressor is not shared between threads
        import zstandard

        cctx = _ZSTD.cctx = zstandard.ZstdCompressor(
            level=ZSTD_LEVEL, write_checksum=True, write_content_size=True
        )
    return crc, cctx.compress(data)


def _fault_bytes(t_ns, trip) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(c.fault_message(t_ns, trip.fault, str(trip), trip.values))


def step_payloads(t_ns, M, P, C, T) -> list:
    """The CDR payloads of the steps stamped ``t_ns`` as the node graph publishes them:
    (topic name, (steps, length) uint8 rows) in the order of a step. ``M``: rows of
    :data:`~stepper_interfaces.contract.MEASUREMENTS`; ``P``, ``C``, ``T``: the values of
    the position and current controller layouts and of the true state."""
    codec = cdr.CODECS
    enc, speed = cdr.JointStateCodec(False), cdr.JointStateCodec(True)
    ms = c.MEASUREMENTS
    currents = M[:, ms.i_a_A : ms.i_b_A + 1]
    return [
        (c.ENCODER.name, enc.encode_rows(t_ns, M[:, ms.theta_rad])),
        (c.PHASE_CURRENTS.name, codec[c.PHASE_CURRENTS.name].encode_rows(t_ns, currents)),
        (c.CLOCK.name, cdr.encode_clock_rows(t_ns)),
        (c.TRUE_STATE.name, codec[c.TRUE_STATE.name].encode_rows(t_ns, T)),
        (
            c.SPEED_ESTIMATE.name,
            speed.encode_rows(t_ns, M[:, ms.theta_hat_rad], M[:, ms.omega_hat_rad_s]),
        ),
        (c.POSITION_OUTPUT.name, codec[c.POSITION_OUTPUT.name].encode_rows(t_ns, P)),
        (c.CURRENT_OUTPUT.name, codec[c.CURRENT_OUTPUT.name].encode_rows(t_ns, C)),
    ]


class RunBag:
    """The bag of an engine run, written chunk by chunk of its per-step rows as they come:
    the topics, stamps, payloads and per-step order the node graph records.

    :meth:`add` takes the rows of steps ``step0 ..``: ``M`` of
    :data:`~stepper_interfaces.contract.MEASUREMENTS`; ``P``, ``C``, ``T``: the values of
    the position and current controller layouts and of the true state. :meth:`close`
    records the :class:`~stepper_sim.errors.PlantTrip` that ended the run, if any, and
    closes the bag.
    """

    def __init__(self, bag, compress=True, run_info=None):
        self.writer = BagWriter(bag, c.TOPICS, compress, run_info)
        self.steps = 0
        self.changes = []

    def add(self, step0, M, P, C, T):
        def t_of(a, b):
            return np.arange(step0 + a, step0 + b, dtype=np.int64) * c.SAMPLE_TIME_NS

        def rows(a, b):
            return step_payloads(t_of(a, b), M[a:b], P[a:b], C[a:b], T[a:b])

        self.writer.write_steps(len(P), rows, t_of)
        self.steps = step0 + len(P)

    def add_change(self, change):
        """A parameter change (:class:`~stepper_interfaces.live.Change`) for
        ``/parameter_events`` at its step, as the node that applies it publishes it; written
        when the bag closes, by stamp and, of one stamp, by node, as the recorder orders
        them."""
        self.changes.append(change)

    def close(self, trip=None):
        from stepper_interfaces.live import event_bytes

        try:
            for ch in sorted(self.changes, key=lambda ch: (ch.step, ch.node)):
                self.writer.write(c.PARAMETER_EVENTS.name, ch.t_ns, event_bytes(ch))
            if trip is not None:
                t_ns = c.step_to_ns(self.steps)
                self.writer.write(c.FAULT.name, t_ns, _fault_bytes(t_ns, trip))
        finally:
            self.writer.close()
