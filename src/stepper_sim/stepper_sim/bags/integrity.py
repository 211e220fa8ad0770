"""Whether a bag's MCAP file is whole: the CRCs its writer put in, checked where it is read.

An MCAP file (https://mcap.dev/spec) carries three kinds of check, all CRC-32 (zlib's
polynomial):

- each Chunk record's ``uncompressed_crc``, of its records before compression (a zstd
  frame also carries its own XXH64 content checksum, which zstd checks as it
  decompresses);
- the DataEnd record's ``data_section_crc``, of every byte from the file's magic to the
  DataEnd record: the chunks as stored, their message indexes and the metadata record;
- the Footer's ``summary_crc``, of the summary section and the footer's first two fields.

:class:`~stepper_sim.bags.writer.BagWriter` writes all three (:func:`seal` puts in the
last two once the file is closed). :func:`check_file` checks the summary and the data
section at every open, which is one pass of CRC-32 over the file (zlib-ng's, 12 GB/s
here; zlib's takes 3.5 times as long), and names the damaged chunks, their time range and
topics, when the data section's CRC does not hold. Where a file carries no data-section
CRC (rosbag2 writes chunk CRCs only), the bag reader checks each chunk's CRC as it
decompresses it. A CRC of 0 means "not computed" in the specification: such a part
cannot be checked, and :func:`verdict` says which.
"""

from __future__ import annotations

import functools
import struct
from dataclasses import dataclass, replace
from pathlib import Path

from zlib_ng.zlib_ng import crc32

from ..errors import BagError

__all__ = [
    "MAGIC",
    "crc32",
    "Chunk",
    "Layout",
    "layout",
    "seal",
    "check_file",
    "check_bag",
    "chunk_crc_error",
    "walk_chunks",
    "indexed_chunks",
    "chunks_of",
    "records_of",
    "describe",
    "damage_line",
    "verdict",
]

MAGIC = b"\x89MCAP0\r\n"
"""The 8 bytes an MCAP file starts and ends with."""

_FOOTER = 1 + 8 + 20 + len(MAGIC)
"""The Footer record (opcode, length, summary_start, summary_offset_start, summary_crc)
and the closing magic [bytes]."""

_DATA_END = 1 + 8 + 4
"""The DataEnd record (opcode 0x0F, length, data_section_crc) [bytes]."""

_BLOCK = 1 << 23
"""Bytes read at a time for a CRC of a whole section (8 MiB)."""


@dataclass(frozen=True)
class Layout:
    """Where the checked parts of an MCAP file lie: ``size`` [bytes]; the DataEnd record's
    offset and ``data_crc``; the summary's offset and the footer's ``summary_crc``."""

    size: int
    data_end: int
    data_crc: int
    summary_start: int
    summary_crc: int


@dataclass(frozen=True)
class Chunk:
    """A Chunk record of the data section: its offset and ``length`` [bytes], its time range
    [ns], the channel ids its message indexes name, and ``error``: why it does not hold
    (empty when it does). ``records``: its records, uncompressed (None when damaged)."""

    offset: int
    length: int
    start_ns: int
    end_ns: int
    channels: tuple
    error: str
    records: bytes | None
    messages: int = 0
    crc: int = 0


def layout(f, name) -> Layout:
    """The :class:`Layout` of the open MCAP file ``f`` (binary), or :class:`BagError` when its
    footer or DataEnd record is not where the specification puts them (a cut or unclosed
    file)."""
    size = f.seek(0, 2)
    if size < len(MAGIC) + _DATA_END + _FOOTER:
        raise BagError(f"{name} is damaged or was not closed: {size} bytes, too short for MCAP")
    f.seek(size - _FOOTER)
    foot = f.read(_FOOTER)
    if foot[0] != 0x02 or foot[-8:] != MAGIC or int.from_bytes(foot[1:9], "little") != 20:
        raise BagError(f"{name} is damaged or was not closed: no MCAP footer at its end")
    summary_start, _, summary_crc = struct.unpack_from("<QQI", foot, 9)
    data_end = (summary_start or size - _FOOTER) - _DATA_END
    if not len(MAGIC) <= data_end < size:
        raise BagError(f"{name} is damaged: its footer points outside the file ({summary_start})")
    f.seek(data_end)
    rec = f.read(_DATA_END)
    if rec[0] != 0x0F or int.from_bytes(rec[1:9], "little") != 4:
        raise BagError(f"{name} is damaged: no DataEnd record before its summary ({data_end})")
    return Layout(size, data_end, int.from_bytes(rec[9:], "little"), summary_start, summary_crc)


def _crc_of(f, start: int, end: int) -> int:
    """CRC-32 of the bytes [start, end) of ``f``."""
    crc, f_at = 0, f.seek(start)
    while f_at < end:
        block = f.read(min(_BLOCK, end - f_at))
        if not block:
            break
        crc, f_at = crc32(block, crc), f_at + len(block)
    return crc


def seal(path, crc_at: dict | None = None) -> None:
    """Put the data section's and the summary's CRCs into a closed MCAP file whose writer
    left them 0 (rosbags' does). ``crc_at``: the CRC of the bytes before each record's
    offset, as the writer computed them ({offset: CRC}); without it, or without the
    DataEnd record's offset in it, the data section is read again for its CRC."""
    with open(path, "r+b") as f:
        lay = layout(f, path)
        data_crc = (crc_at or {}).get(lay.data_end)
        if data_crc is None:
            data_crc = _crc_of(f, 0, lay.data_end)
        f.seek(lay.data_end + 9)
        f.write(data_crc.to_bytes(4, "little"))
        summary_crc = _crc_of(f, lay.summary_start or lay.size - _FOOTER, lay.size - 12)
        f.seek(lay.size - 12)
        f.write(summary_crc.to_bytes(4, "little"))


def _records(f, start: int, end: int):
    """(offset, opcode, length) of each record in [start, end) of ``f``; stops at a length
    that points past ``end`` (yielded with opcode None)."""
    at = start
    while at + 9 <= end:
        f.seek(at)
        head = f.read(9)
        op, length = head[0], int.from_bytes(head[1:9], "little")
        if at + 9 + length > end:
            yield at, None, length
            return
        yield at, op, length
        at += 9 + length


def chunk_crc_error(records: bytes, crc: int) -> str:
    """Why a chunk's uncompressed ``records`` do not match its ``uncompressed_crc``, or ""."""
    if crc and crc32(records) != crc:
        return f"its CRC does not hold ({crc32(records):08x}, written {crc:08x})"
    return ""


def _unpack_chunk(body: bytes) -> tuple[int, int, str, bytes | None, int]:
    """(start, end [ns], error, uncompressed records or None, CRC) of a Chunk record's
    body."""
    import zstandard

    if len(body) < 40:
        return 0, 0, "its record is too short", None, 0
    start, end, size, crc = struct.unpack_from("<QQQI", body)
    n = int.from_bytes(body[28:32], "little")
    compression = body[32 : 32 + n].decode(errors="replace")
    m = int.from_bytes(body[32 + n : 40 + n], "little")
    data = body[40 + n : 40 + n + m]
    if len(data) != m:
        return start, end, "its length fields do not hold", None, crc
    try:
        if compression == "zstd":
            data = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        elif compression:
            return start, end, f"it is compressed with {compression!r}, not read", None, crc
    except zstandard.ZstdError as exc:
        return start, end, f"zstd: {' '.join(str(exc).split())}", None, crc
    if len(data) != size:
        return start, end, f"{len(data)} bytes uncompressed, {size} written", None, crc
    error = chunk_crc_error(data, crc)
    return start, end, error, None if error else data, crc


def _chunk(at: int, length: int, times, channels, body: bytes, messages: int) -> Chunk:
    start, end, error, records, crc = (
        _unpack_chunk(body) if body is not None else (0, 0, "", None, 0)
    )
    start, end = times or (start, end)
    return Chunk(at, length, start, end, tuple(channels), error, records, messages, crc)


def _index_entries(f, at: int) -> tuple[int, int]:
    """(channel id, entries) of the MessageIndex record at byte ``at``."""
    f.seek(at + 9)
    head = f.read(6)
    return int.from_bytes(head[:2], "little"), int.from_bytes(head[2:6], "little") // 16


def _walked(at: int, length: int, body: bytes, channels: list, messages: int) -> Chunk:
    return _chunk(at, length, None, channels, body, messages)


def walk_chunks(f, end: int):
    """The :class:`Chunk` records among the records of ``f`` up to byte ``end``, each checked
    (its CRC, its zstd frame, its lengths), with the channels of the message indexes that
    follow it. Stops where a record's length is not readable: a last Chunk of error
    "cut" then stands for what is lost past that offset."""
    pending = None  # the chunk whose message indexes are being read: offset, length, body
    for at, op, length in _records(f, len(MAGIC), end):
        if op == 0x07 and pending is not None:
            cid, n = _index_entries(f, at)
            pending[3].append(cid)
            pending[4] += n
            continue
        if pending is not None:
            yield _walked(*pending)
            pending = None
        if op is None:
            yield Chunk(at, end - at, 0, 0, (), "cut", None)
            return
        if op == 0x06:
            f.seek(at + 9)
            pending = [at, 9 + length, f.read(length), [], 0]
    if pending is not None:
        yield _walked(*pending)


def indexed_chunks(f, summary):
    """The :class:`Chunk` records where the summary's chunk indexes put them, each checked:
    its record where and as long as the index says, its zstd frame, its CRC."""
    for x in sorted(summary.chunk_indexes, key=lambda x: x.chunk_start_offset):
        f.seek(x.chunk_start_offset)
        head = f.read(9)
        length = int.from_bytes(head[1:9], "little")
        times = (x.message_start_time, x.message_end_time)
        body = f.read(length) if head[:1] == b"\x06" and 9 + length == x.chunk_length else None
        n = sum(_index_entries(f, at)[1] for at in x.message_index_offsets.values())
        chunk = _chunk(
            x.chunk_start_offset, x.chunk_length, times, x.message_index_offsets, body, n
        )
        if chunk.records is None and not chunk.error:
            chunk = replace(chunk, error="its record is not where and as long as the index says")
        yield chunk


def _summary(f, lay: Layout | None):
    """The summary (mcap's reader) where it is there and its CRC holds, else None."""
    from mcap.reader import make_reader

    if lay is None or not lay.summary_start:
        return None
    if lay.summary_crc and _crc_of(f, lay.summary_start, lay.size - 12) != lay.summary_crc:
        return None
    try:
        f.seek(0)
        return make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 - mcap raises several types for a bad summary
        return None


def chunks_of(f, lay: Layout | None):
    """(the checked :class:`Chunk` records, {channel id: (topic, type)}) of the open file ``f``:
    by the summary's chunk indexes where the summary holds, else by a walk of the data
    section, with the channels of the first chunk that holds (rosbags writes them there)."""
    from mcap.records import Channel, Schema

    summary = _summary(f, lay)
    if summary is not None:
        names = {sid: x.name for sid, x in summary.schemas.items()}
        channels = {cid: (x.topic, names.get(x.schema_id)) for cid, x in summary.channels.items()}
        return list(indexed_chunks(f, summary)), channels
    chunks = list(walk_chunks(f, lay.data_end if lay else f.seek(0, 2)))
    for chunk in chunks:
        if chunk.records is not None:
            recs = records_of(chunk)
            names = {r.id: r.name for r in recs if isinstance(r, Schema)}
            return chunks, {
                r.id: (r.topic, names.get(r.schema_id)) for r in recs if isinstance(r, Channel)
            }
    return chunks, {}


def records_of(chunk: Chunk) -> list:
    """The Schema, Channel and Message records (mcap's) of a chunk that holds."""
    from mcap.records import Chunk as McapChunk
    from mcap.stream_reader import breakup_chunk

    data = chunk.records
    return breakup_chunk(McapChunk("", data, chunk.end_ns, chunk.start_ns, 0, len(data)))


def describe(chunk: Chunk, channels: dict[int, tuple]) -> str:
    """A damaged chunk in words: its time range [s] and topics (``channels`` of
    :func:`chunks_of`)."""
    if chunk.error == "cut":
        return f"the records from byte {chunk.offset} on (a record length is not readable)"
    topics = {channels.get(c, (f"channel {c}",))[0] for c in chunk.channels}
    names = ", ".join(sorted(topics)) or "?"
    return (
        f"the chunk of {chunk.start_ns * 1e-9:.3f}-{chunk.end_ns * 1e-9:.3f} s at byte "
        f"{chunk.offset} ({names}): {chunk.error}"
    )


def _damage(f, lay: Layout) -> str:
    """The damaged parts of a file whose data section's CRC does not hold, in one line."""
    chunks, topics = chunks_of(f, lay)
    bad = [ch for ch in chunks if ch.error]
    if not bad:
        return (
            "its data section's CRC does not hold, but every chunk's does (a record outside "
            "the chunks is damaged: the header, a message index, the metadata or the DataEnd "
            "record; the messages are intact)"
        )
    more = f" and {len(bad) - 1} more" if len(bad) > 1 else ""
    return f"{describe(bad[0], topics)}{more}"


def check_file(path) -> Layout:
    """Check an MCAP file's summary CRC and data-section CRC (where written); returns its
    :class:`Layout`, or raises :class:`BagError` in one line naming what is damaged (a
    chunk's time range and topics) and the repair."""
    path = Path(path)
    bag = path.parent
    with open(path, "rb") as f:
        try:
            lay = layout(f, path.name)
        except BagError as exc:
            raise BagError(f"{bag}: {exc}; try `stepper bag repair {bag}`") from None
        if lay.summary_crc:
            crc = _crc_of(f, lay.summary_start or lay.size - _FOOTER, lay.size - 12)
            if crc != lay.summary_crc:
                raise BagError(
                    f"{bag}: {path.name} is damaged: its summary's CRC does not hold "
                    f"({crc:08x}, written {lay.summary_crc:08x}); "
                    f"`stepper bag repair {bag}` rebuilds it from the chunks"
                )
        if lay.data_crc and _crc_of(f, 0, lay.data_end) != lay.data_crc:
            raise BagError(
                f"{bag}: {path.name} is damaged: {_damage(f, lay)}; "
                f"`stepper bag repair {bag}` keeps the chunks whose CRC holds"
            )
    return lay


@functools.lru_cache(maxsize=64)
def _checked(path: str, size: int, mtime_ns: int) -> Layout:
    return check_file(path)


_NOTED: set = set()


def check_bag(path) -> list[Layout]:
    """:func:`check_file` for each MCAP file of the bag folder ``path``, once per file
    version in a process (a command opens a bag several times). A file without a data
    section CRC is said once, as a note on stdout: only its chunks' own CRCs, where
    written, are checked then, as they are read."""
    out = []
    for f in sorted(Path(path).glob("*.mcap")):
        st = f.stat()
        lay = _checked(str(f), st.st_size, st.st_mtime_ns)
        if not lay.data_crc and str(f) not in _NOTED:
            _NOTED.add(str(f))
            print(
                f"stepper: note: {f} carries no data-section CRC (an older writer's, or "
                "another tool's): only the chunks that carry their own CRC are checked",
                flush=True,
            )
        out.append(lay)
    return out


def verdict(path) -> str:
    """What was checked of a bag, in one line (``stepper info``): its files' summary and data
    section CRCs (:func:`check_bag`), and where the data section's is not written (a bag of
    rosbag2's, say) each chunk's, read whole; :class:`BagError` for a damaged one."""
    parts = []
    for file, lay in zip(sorted(Path(path).glob("*.mcap")), check_bag(path)):
        if lay.data_crc and lay.summary_crc:
            parts.append(f"{file.name}: its data section's and summary's CRCs hold")
            continue
        with open(file, "rb") as f:
            chunks, channels = chunks_of(f, lay)
        bad = [ch for ch in chunks if ch.error]
        if bad:
            raise BagError(
                f"{path}: {file.name} is damaged: {describe(bad[0], channels)}; "
                f"`stepper bag repair {path}` keeps the chunks whose CRC holds"
            )
        with_crc = sum(1 for ch in chunks if ch.crc)
        missing = [
            what
            for what, crc in (("data section", lay.data_crc), ("summary", lay.summary_crc))
            if not crc
        ]
        chunk_part = (
            f"{with_crc} of {len(chunks)} chunks carry a CRC, and each holds"
            if with_crc
            else "nor for any chunk: damage cannot be found"
        )
        parts.append(
            f"{file.name}: no CRC written for its {' and '.join(missing)} (not checked); "
            + chunk_part
        )
    return "; ".join(parts)


def damage_line(path, offset: int | None = None, error: str = "") -> str:
    """One line for a bag found damaged while it was read: the chunk at byte ``offset``
    (found damaged with ``error``), else the first damaged chunk, with its time range and
    topics, and the repair."""
    path = Path(path)
    files = sorted(path.glob("*.mcap"))
    with open(files[0], "rb") as f:
        try:
            lay = layout(f, files[0].name)
        except BagError:
            lay = None
        chunks, topics = chunks_of(f, lay)
    if offset is None:
        chunk = next((ch for ch in chunks if ch.error), None)
    else:
        chunk = next((ch for ch in chunks if ch.offset == offset), None)
        chunk = chunk or Chunk(offset, 0, 0, 0, (), error, None)
        chunk = chunk if chunk.error else replace(chunk, error=error, records=None)
    what = describe(chunk, topics) if chunk else error or "a record does not hold"
    return (
        f"{path}: {files[0].name} is damaged: {what}; "
        f"`stepper bag repair {path}` keeps the chunks whose CRC holds"
    )
