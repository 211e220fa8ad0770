"""Reading the bags of a run: arrays straight from their CDR bytes, the run's own metadata.

Only the topics asked for are read, and Float64MultiArray payloads are
decoded with numpy; the element names come from the recorded layout labels,
so a bag stays readable when the contract grows.

rosbags and mcap are imported where a bag is opened, not before.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from stepper_interfaces import contract as c
from stepper_interfaces.cdr import array_layout

from .. import yamlfile
from ..errors import BagError

__all__ = [
    "open_bag",
    "CHUNK_MESSAGES",
    "iter_arrays",
    "read_arrays",
    "iter_columns",
    "bag_end_s",
    "column",
    "times",
    "run_info",
    "PREFIXES",
    "load_columns",
    "bag_info",
]


def _one_line(exc) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _check_mcap(path: Path):
    """A bag whose MCAP file has no valid footer and summary was not closed (or was cut)."""
    from mcap.reader import make_reader

    for f in sorted(path.glob("*.mcap")):
        try:
            with open(f, "rb") as fh:
                summary = make_reader(fh).get_summary()
        except Exception as exc:
            raise BagError(
                f"{path}: {f.name} is truncated or damaged ({_one_line(exc)}); "
                f"try `stepper bag repair {path}`"
            ) from None
        if summary is None:
            raise BagError(
                f"{path}: {f.name} has no summary (its writer did not close it); "
                f"try `stepper bag repair {path}`"
            )


def open_bag(path):
    """An open rosbags Reader of ``path``, or :class:`BagError` in one line."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_dir() and not any(path.iterdir()):
        raise BagError(f"{path}: empty folder, not a bag")
    if path.is_dir():
        from .integrity import check_bag

        check_bag(path)  # first: a damaged file is named as such, not as rosbags reads it
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several types for broken bags
        raise BagError(
            f"{path}: not a readable rosbag2 bag ({_one_line(exc)}); if its recorder died, "
            f"try `stepper bag repair {path}`"
        ) from None
    try:
        _check_mcap(path)
    except BagError:
        reader.close()
        raise
    return reader


CHUNK_MESSAGES = 16384
"""Messages per topic decoded at a time by :func:`iter_arrays` (about 4 s of a run)."""


def _chunks_fast(path: Path, topics):
    """Per MCAP chunk of a one-file bag in zstd or no compression: {topic: [CDR payload
    rows]}; None when the bag is not such a bag (then rosbags reads it). Each chunk's CRC
    is checked as it is decompressed where the file carries no data-section CRC (which,
    checked at the open, covers the chunks' bytes as stored)."""
    from mcap.reader import make_reader

    from .integrity import check_bag

    files = sorted(path.glob("*.mcap"))
    if len(files) != 1:
        return None
    f = open(files[0], "rb")
    try:
        summary = make_reader(f).get_summary()
    except Exception:
        summary = None
    index = sorted(summary.chunk_indexes, key=lambda x: x.chunk_start_offset) if summary else []
    if summary is None or any(x.compression not in ("", "zstd") for x in index):
        f.close()
        return None
    chans = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in topics}
    proven = bool(check_bag(path)[0].data_crc)

    def chunks():
        import zstandard

        from stepper_control.jit import bind

        from .integrity import chunk_crc_error, damage_line
        from .records import message_records

        walk = None
        dctx = zstandard.ZstdDecompressor()
        try:
            for x in index:
                # Chunk record: opcode, length, start, end, uncompressed size, crc, compression
                # (u32 length + text), records (u64 length + bytes)
                f.seek(x.chunk_start_offset + 9 + 8 * 3)
                crc = int.from_bytes(f.read(4), "little")
                clen = int.from_bytes(f.read(4), "little")
                size = int.from_bytes(f.read(clen + 8)[-8:], "little")
                data = f.read(size)
                try:
                    if x.compression == "zstd":
                        data = dctx.decompress(data, max_output_size=x.uncompressed_size)
                except zstandard.ZstdError as exc:
                    raise BagError(
                        damage_line(path, x.chunk_start_offset, f"zstd: {_one_line(exc)}")
                    ) from None
                # the data section's CRC, checked at the open, proved these bytes already
                error = "" if proven else chunk_crc_error(data, crc)
                if error:
                    raise BagError(damage_line(path, x.chunk_start_offset, error))
                buf = np.frombuffer(data, np.uint8)
                walk = walk or bind(message_records, buf)  # ahead of time where built
                recs = walk(buf)
                out = {}
                for cid, topic in chans.items():
                    sel = recs[recs[:, 0] == cid]
                    out[topic] = (buf, sel[:, 1], sel[:, 2])
                yield out
        finally:
            f.close()

    return chunks()


def _gather(buf, offsets, lengths, off, n) -> np.ndarray:
    """The n doubles at ``off`` of each payload (rows of ``offsets``) as (m, n) floats."""
    idx = (offsets + off)[:, None] + np.arange(8 * n)
    return buf[idx].view("<f8").reshape(len(offsets), n)


class _Rows:
    """The decoded rows of each topic, gathered until every topic has a chunk of them."""

    def __init__(self, topics):
        self.rows: dict[str, list] = {t: [] for t in topics}  # decoded (m, n) arrays
        self.have = dict.fromkeys(topics, 0)
        self.layout: dict[str, tuple] = {}  # topic: (element names, payload offset)

    def learn(self, topic, raw: bytes):
        label, offset = array_layout(raw)
        self.layout[topic] = (tuple(label.split(",")), offset)

    def put(self, topic, arr):
        self.rows[topic].append(arr)
        self.have[topic] += len(arr)

    def decode(self, topic, msgs) -> np.ndarray:
        names, off = self.layout[topic]
        buf = b"".join(x[off : off + 8 * len(names)] for x in msgs)
        return np.frombuffer(buf, "<f8").reshape(-1, len(names))

    def full(self, m) -> bool:
        return min(self.have.values()) >= m

    def take(self, m):
        out = {}
        for topic, parts in self.rows.items():
            whole = np.concatenate(parts) if len(parts) > 1 else parts[0]
            out[topic] = (self.layout[topic][0], whole[:m])
            self.rows[topic] = [whole[m:]]
            self.have[topic] -= m
        return out


def _read_fast(path, fast, acc: _Rows, chunk: int):
    """The chunks of numpy's walk of the MCAP chunks (:func:`_chunks_fast`) into ``acc``."""
    for per_topic in fast:
        for topic, (buf, offs, lens) in per_topic.items():
            if not len(offs):
                continue
            if topic not in acc.layout:
                acc.learn(topic, buf[offs[0] : offs[0] + lens[0]].tobytes())
            names, off = acc.layout[topic]
            if np.any(lens < off + 8 * len(names)):
                raise BagError(f"{path}: a message of {topic} is too short")
            acc.put(topic, _gather(buf, offs, lens, off, len(names)))
        while acc.full(chunk):
            yield acc.take(chunk)


def _read_rosbags(path, reader, conns, acc: _Rows, chunk: int):
    """The messages of rosbags' reader into ``acc``, decoded ``chunk`` at a time."""
    raw: dict[str, list] = {t: [] for t in acc.rows}
    messages = reader.messages(connections=conns)
    while True:
        try:
            conn, _t, data = next(messages)
        except StopIteration:
            break
        except Exception as exc:  # rosbags checks each chunk's CRC: which one, and where
            from .integrity import damage_line

            raise BagError(damage_line(path, None, _one_line(exc))) from None
        if conn.topic not in acc.layout:
            acc.learn(conn.topic, data)
        raw[conn.topic].append(data)
        if len(raw[conn.topic]) >= chunk:
            acc.put(conn.topic, acc.decode(conn.topic, raw[conn.topic]))
            raw[conn.topic] = []
            while acc.full(chunk):
                yield acc.take(chunk)
    for topic, msgs in raw.items():
        if msgs:
            acc.put(topic, acc.decode(topic, msgs))


def iter_arrays(path, topics, chunk: int = CHUNK_MESSAGES):
    """Float64MultiArray topics of a bag, ``chunk`` messages of each at a time, in flat memory:
    yields {topic: (element names, array [m, n_fields])}, the same m for every topic (the
    last chunk: what is left). Topics with different message counts raise :class:`BagError`.

    The element names come from the recorded layout labels, not from the
    contract, so a bag stays readable when the contract grows. A one-file bag in zstd or
    no compression is read chunk by chunk with numpy (:func:`message_records`), any other
    through rosbags; both give the same arrays.
    """
    path = Path(path)
    acc = _Rows(topics)
    reader = open_bag(path)
    try:
        conns = [x for x in reader.connections if x.topic in topics]
        missing = set(topics) - {x.topic for x in conns}
        if missing:
            raise BagError(f"{path}: not a stepper bag (no topic {sorted(missing)[0]})")
        fast = _chunks_fast(path, topics)
        if fast is not None:
            yield from _read_fast(path, fast, acc, chunk)
        else:
            yield from _read_rosbags(path, reader, conns, acc, chunk)
    finally:
        reader.close()
    for topic in topics:
        if topic not in acc.layout:
            raise BagError(f"{path}: topic {topic} has no messages")
    left = set(acc.have.values())
    if len(left) != 1:
        raise BagError(f"{path}: topics hold different message counts {sorted(left)}")
    while min(acc.have.values()) > 0:
        yield acc.take(min(chunk, min(acc.have.values())))


def read_arrays(path, topics) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    """Float64MultiArray topics of a bag, whole: topic -> (element names, array [n_msgs,
    n_fields]); :func:`iter_arrays` in one piece."""
    parts = list(iter_arrays(path, topics))
    return {t: (parts[0][t][0], np.concatenate([p[t][1] for p in parts])) for t in topics}


def column(table, name) -> np.ndarray:
    """The column ``name`` of a table of :func:`read_arrays`."""
    names, arr = table
    return arr[:, names.index(name)]


def times(table) -> np.ndarray:
    """The stamps [s] of a table of :func:`read_arrays`."""
    return column(table, "stamp_sec") + column(table, "stamp_nanosec") * 1e-9


def run_info(path, checked: bool = False) -> dict:
    """The run's own description stored in the bag's metadata (custom_data); ``checked``:
    the caller opened the bag already (:func:`open_bag`: a clear error for what is not one)."""
    if not checked:
        open_bag(path).close()
    try:
        doc = yamlfile.load((Path(path) / "metadata.yaml").read_text())
        meta = doc["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        meta = {}
    out = dict(meta)
    if "stepper.params" in out:
        try:
            out["params"] = json.loads(out["stepper.params"])
        except ValueError:
            pass
    return out


PREFIXES = {
    c.POSITION_OUTPUT.name: "pos.",
    c.CURRENT_OUTPUT.name: "cur.",
    c.TRUE_STATE.name: "true.",
}


def _columns(tables) -> dict[str, np.ndarray]:
    cols = {}
    for topic, (names, arr) in tables.items():
        for j, name in enumerate(names):
            cols[PREFIXES[topic] + name] = arr[:, j]
    cols["t"] = times(next(iter(tables.values())))
    return cols


def iter_columns(path, topics=tuple(PREFIXES), chunk: int = CHUNK_MESSAGES):
    """Columns of a bag, keyed like :func:`stepper_sim.graph.engine.columns`, ``chunk`` steps
    at a time (:func:`iter_arrays`)."""
    for tables in iter_arrays(path, list(topics), chunk):
        yield _columns(tables)


def load_columns(path, topics=tuple(PREFIXES)) -> dict[str, np.ndarray]:
    """Columns of a bag, whole (:func:`iter_columns` in one piece)."""
    return _columns(read_arrays(path, list(topics)))


def bag_end_s(path) -> float:
    """The last log time of a bag [s] (its simulated length). rosbags' ``end_time`` is one
    nanosecond past the last message."""
    reader = open_bag(path)
    try:
        return (reader.end_time - 1) * 1e-9 if reader.message_count else 0.0
    finally:
        reader.close()


def bag_info(path) -> dict:
    """Topics, types, counts, simulated duration, controller set and parameters of a bag."""
    reader = open_bag(path)
    try:
        topics = [
            {"topic": x.topic, "type": x.msgtype, "count": x.msgcount} for x in reader.connections
        ]
        start, end = reader.start_time, reader.end_time
        count = reader.message_count
    finally:
        reader.close()
    from .integrity import verdict

    files = sorted(Path(path).glob("*.mcap"))
    meta = run_info(path)
    return {
        "integrity": verdict(path),
        "bag": str(path),
        "size_bytes": sum(f.stat().st_size for f in files),
        "messages": count,
        "simulated_s": (end - start) * 1e-9 if count else 0.0,
        "start_s": start * 1e-9 if count else 0.0,
        "topics": topics,
        "controller_set": meta.get("stepper.controller_set"),
        "command": meta.get("stepper.command"),
        "parameters": meta.get("params"),
        "electrical": ((meta.get("params") or {}).get(c.PLANT) or {}).get("electrical"),
        "files": sorted(k[len("stepper.file.") :] for k in meta if k.startswith("stepper.file.")),
    }


_VALUE_FIELDS = {
    1: "bool_value",
    2: "integer_value",
    3: "double_value",
    4: "string_value",
    5: "byte_array_value",
    6: "bool_array_value",
    7: "integer_array_value",
    8: "double_array_value",
    9: "string_array_value",
}
"""rcl_interfaces/msg/ParameterValue: the field that holds a value of each type."""


def _value(v):
    x = getattr(v, _VALUE_FIELDS[v.type])
    if isinstance(x, np.ndarray):
        return x.tolist()
    return list(x) if isinstance(x, (list, tuple)) else x


def bag_changes(path) -> list:
    """The parameter changes recorded in a bag (``/parameter_events``), in their order:
    :class:`~stepper_interfaces.live.Change` each, at the step of its stamp."""
    from rosbags.typesys import Stores, get_typestore

    from stepper_interfaces.live import Change

    reader = open_bag(path)
    try:
        conns = [x for x in reader.connections if x.topic == c.PARAMETER_EVENTS.name]
        if not conns:
            return []
        store = get_typestore(Stores.ROS2_JAZZY)
        out = []
        for conn, t, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            values = tuple((p.name, _value(p.value)) for p in msg.changed_parameters)
            out.append(Change(c.ns_to_step(t), msg.node.lstrip("/"), values))
        return out
    finally:
        reader.close()
