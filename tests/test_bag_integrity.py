"""A bag proves it is whole: a byte flipped in any record of its MCAP file is found where the
bag is read (open, the numpy reader, rosbags' reader in the player), named in one line, and
`stepper bag repair` keeps the chunks that hold."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stepper_interfaces import contract as c

from conftest import CONFIG, ROOT

STEPPER = Path(sys.executable).parent / "stepper"

KINDS = {
    0x01: "Header",
    0x06: "Chunk",
    0x07: "MessageIndex",
    0x0C: "Metadata",
    0x0F: "DataEnd",
    0x03: "Schema",
    0x04: "Channel",
    0x08: "ChunkIndex",
    0x0D: "MetadataIndex",
    0x0B: "Statistics",
    0x0E: "SummaryOffset",
    0x02: "Footer",
}
"""The kinds of record of a bag's MCAP file (the schemas and channels of the data section
are in its first chunk, as rosbags writes them)."""


@pytest.fixture(scope="module", params=[True, False], ids=["zstd", "uncompressed"])
def bag(request, tmp_path_factory):
    """A 0.5 s engine bag of the PI baseline, zstd-compressed or not: 3 chunks."""
    from stepper_sim.config import load_run
    from stepper_sim.graph.engine import run_engine

    path = tmp_path_factory.mktemp("integrity") / "bag"
    params = load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml")
    run_engine(params, 0.5, bag=path, compress=request.param)
    return path


def _file(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def _records(data: bytes):
    """(offset, opcode, length) of every record of an MCAP file."""
    at, out = 8, []
    while at + 9 <= len(data) - 8:
        length = int.from_bytes(data[at + 1 : at + 9], "little")
        out.append((at, data[at], length))
        at += 9 + length
    return out


def _damaged(bag: Path, tmp: Path, offsets, name="bad") -> Path:
    """A copy of ``bag`` with the bytes at ``offsets`` flipped."""
    out = tmp / name
    shutil.rmtree(out, ignore_errors=True)
    shutil.copytree(bag, out)
    data = bytearray(_file(bag).read_bytes())
    for at in offsets:
        data[at] ^= 0x5A
    _file(out).write_bytes(bytes(data))
    return out


def _chunk_index(bag: Path, i: int):
    """The summary's index of the i-th chunk of a bag's file."""
    from mcap.reader import make_reader

    with open(_file(bag), "rb") as f:
        index = make_reader(f).get_summary().chunk_indexes
    return sorted(index, key=lambda x: x.chunk_start_offset)[i]


def _read(bag):
    from stepper_sim.bags.reader import read_arrays

    return read_arrays(bag, [c.POSITION_OUTPUT.name, c.CURRENT_OUTPUT.name])


def test_a_bag_carries_every_crc_and_mcaps_reader_checks_them(bag):
    """mcap's own stream reader, told to check, checks each chunk's CRC and the data
    section's; the footer's summary CRC is ours to check (it holds)."""
    from mcap.stream_reader import StreamReader

    from stepper_sim.bags.integrity import check_file

    with open(_file(bag), "rb") as f:
        chunks = [
            x for x in StreamReader(f, emit_chunks=True).records if type(x).__name__ == "Chunk"
        ]
    assert len(chunks) == 3 and all(x.uncompressed_crc for x in chunks)
    with open(_file(bag), "rb") as f:
        records = list(StreamReader(f, validate_crcs=True).records)
    assert sum(type(x).__name__ == "Message" for x in records) == 7 * 2001
    lay = check_file(_file(bag))
    assert lay.data_crc and lay.summary_crc


@pytest.mark.parametrize("where", ["start", "middle", "end"])
def test_a_byte_flipped_in_any_record_is_found_at_open(bag, tmp_path, where):
    """Every kind of record, a byte at its start (its opcode or length), in its middle and
    at its last byte: the bag is refused in one line that names the file as damaged, and
    the repair."""
    from stepper_sim.bags.reader import open_bag
    from stepper_sim.errors import BagError

    data = _file(bag).read_bytes()
    first = {}
    for at, op, length in _records(data):
        first.setdefault(op, (at, length))
    assert set(first) == set(KINDS), sorted(first)
    for op, (at, length) in first.items():
        flip = {"start": at + 1, "middle": at + 9 + length // 2, "end": at + 8 + length}[where]
        bad = _damaged(bag, tmp_path, [flip])
        with pytest.raises(BagError) as err:
            open_bag(bad).close()
        line = str(err.value)
        assert "\n" not in line and f"stepper bag repair {bad}" in line, (KINDS[op], line)
        assert f"{bad}: bag.mcap is damaged" in line, (KINDS[op], line)


def test_a_damaged_chunk_is_named_by_its_time_range_and_topics(bag, tmp_path):
    """8 bytes flipped in the data of the second chunk: the line names that chunk's time
    range and its topics (the summary's chunk index)."""
    from stepper_sim.bags.reader import open_bag
    from stepper_sim.errors import BagError

    x = _chunk_index(bag, 1)
    middle = x.chunk_start_offset + x.chunk_length // 2
    bad = _damaged(bag, tmp_path, range(middle, middle + 8))
    with pytest.raises(BagError) as err:
        open_bag(bad)
    line = str(err.value)
    span = f"{x.message_start_time * 1e-9:.3f}-{x.message_end_time * 1e-9:.3f} s"
    assert f"the chunk of {span} at byte {x.chunk_start_offset}" in line, line
    assert c.ENCODER.name in line and c.CLOCK.name in line


def _without_data_crc(bag: Path, tmp: Path, flips) -> Path:
    """As rosbag2 writes a bag: chunk CRCs, none for the data section; with ``flips``
    inside the records of a chunk."""
    from stepper_sim.bags.integrity import layout

    out = _damaged(bag, tmp, flips, "rosbag2_like")
    with open(_file(out), "r+b") as f:
        lay = layout(f, "x")
        f.seek(lay.data_end + 9)
        f.write(bytes(4))
    return out


def test_a_chunk_crc_is_checked_as_it_is_read_where_no_data_crc_was_written(bag, tmp_path, capsys):
    """A bag with chunk CRCs only (rosbag2's kind): the open says once that the data section
    is not checked; the numpy reader finds the damaged chunk as it decompresses it."""
    from stepper_sim.bags.reader import open_bag
    from stepper_sim.errors import BagError

    x = _chunk_index(bag, 2)
    at = x.chunk_start_offset + x.chunk_length // 2
    bad = _without_data_crc(bag, tmp_path, [at])
    open_bag(bad).close()  # the damage is inside a chunk: found only as it is read
    assert "carries no data-section CRC" in capsys.readouterr().out
    with pytest.raises(BagError) as err:
        _read(bad)
    line = str(err.value)
    assert f"at byte {x.chunk_start_offset}" in line and "bag repair" in line, line


def test_the_player_ends_on_a_damaged_chunk_in_one_line(bag, tmp_path):
    """rosbags' reader checks a chunk's CRC as the player reads it; the player turns what it
    raises into the one line that names the chunk (and so fails, not plays on)."""
    from rosbags.rosbag2 import Reader

    from stepper_interfaces.node_utils import PublishError
    from stepper_sim.nodes.bag_player import _checked

    x = _chunk_index(bag, 1)
    bad = _without_data_crc(bag, tmp_path, [x.chunk_start_offset + x.chunk_length // 2])
    with Reader(bad) as reader:
        with pytest.raises(PublishError) as err:
            for _ in _checked(reader.messages(), bad):
                pass
    assert f"at byte {x.chunk_start_offset}" in str(err.value)


def _stepper(*args):
    return subprocess.run(
        [str(STEPPER), *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=300
    )


def test_the_commands_refuse_a_damaged_bag_and_repair_keeps_what_holds(bag, tmp_path):
    """analyze, info and replay: exit status 1 and one line; repair drops the damaged chunk
    and says how many messages from which range; the repaired bag reads whole, and its
    messages are the intact bag's but for that chunk's."""
    x = _chunk_index(bag, 1)
    middle = x.chunk_start_offset + x.chunk_length // 2
    bad = _damaged(bag, tmp_path, range(middle, middle + 8))
    for cmd in (["analyze", bad], ["info", bad], ["replay", bad, "--rate", "0"]):
        r = _stepper(*cmd)
        assert r.returncode == 1, (cmd, r.stdout, r.stderr)
        errors = [x for x in r.stderr.splitlines() if x.startswith("stepper: error:")]
        assert len(errors) == 1 and "Traceback" not in r.stderr, r.stderr
        assert "the chunk of" in errors[0] and f"stepper bag repair {bad}" in errors[0]
    r = _stepper("bag", "repair", bad)
    assert r.returncode == 0, r.stderr
    span = f"{x.message_start_time * 1e-9:.3f}-{x.message_end_time * 1e-9:.3f} s"
    dropped = [x for x in r.stdout.splitlines() if x.startswith("dropped")]
    assert len(dropped) == 1 and span in dropped[0], r.stdout
    n = int(dropped[0].split()[1])
    repaired = bad.with_name(bad.name + "_repaired")
    whole, kept = _read(bag), _read(repaired)
    name = c.POSITION_OUTPUT.name
    assert len(kept[name][1]) < len(whole[name][1])
    from stepper_sim.bags.reader import times

    lost = np.setdiff1d(times(whole[name]), times(kept[name]))
    assert lost.min() >= x.message_start_time * 1e-9 - 1e-12
    assert lost.max() <= x.message_end_time * 1e-9 + 1e-12
    from stepper_sim.bags.reader import bag_info

    total = sum(t["count"] for t in bag_info(bag)["topics"])
    assert sum(t["count"] for t in bag_info(repaired)["topics"]) == total - n
    again = _stepper("bag", "repair", bad)
    assert again.returncode == 2 and "exists already" in again.stderr, again.stderr
    assert "--overwrite" in again.stderr and "Traceback" not in again.stderr
    r = _stepper("bag", "repair", bad, "--overwrite")
    assert r.returncode == 0 and f"dropped {n} messages" in r.stdout, r.stderr
