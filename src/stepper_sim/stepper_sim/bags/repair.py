"""Recovering a bag whose recorder died or whose file is damaged: every chunk that holds."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import yaml

from stepper_interfaces import contract as c

from ..errors import BagError
from .integrity import chunks_of, layout, records_of
from .writer import BagWriter

__all__ = ["Repaired", "repair"]


@dataclass(frozen=True)
class Repaired:
    """What :func:`repair` wrote: ``counts`` {topic: messages kept}, and ``dropped``: the
    chunks left out, as (first, last log time [ns], messages its indexes count, why)."""

    counts: dict
    dropped: tuple


def _custom_data(path: Path) -> dict:
    """The run's own description of a bag's ``metadata.yaml`` (custom_data), or {}."""
    meta = path / "metadata.yaml" if path.is_dir() else None
    if meta is None or not meta.exists():
        return {}
    try:
        doc = yaml.safe_load(meta.read_text())
        return doc["rosbag2_bagfile_information"].get("custom_data") or {}
    except Exception:  # noqa: BLE001 - a damaged metadata.yaml: the messages still count
        return {}


def repair(path, out=None, overwrite: bool = False) -> Repaired:
    """Recover a bag whose writer died (no summary, no metadata.yaml, a cut last chunk) or
    whose file is damaged: every chunk whose CRC, zstd frame and lengths hold
    (:func:`~stepper_sim.bags.integrity.chunks_of`: by the summary's chunk indexes where
    the summary holds, else by a walk of the records), written to a new, properly closed
    bag at ``out`` (default: ``<path>_repaired``; an existing one replaced only with
    ``overwrite``, else :class:`BagError`)."""
    from mcap.records import Message

    path = Path(path)
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    if not files or not files[0].is_file():
        raise BagError(f"{path}: no .mcap file to repair")
    out = Path(out) if out else path.with_name(path.name + "_repaired")
    if out.exists():
        if not overwrite:
            raise FileExistsError(f"{out} exists already (use --overwrite to replace it)")
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    channels, messages, dropped = {}, [], []
    for file in files:
        with open(file, "rb") as f:
            try:
                lay = layout(f, file.name)
            except BagError:
                lay = None  # not closed: walk what is there
            chunks, known = chunks_of(f, lay)
        channels.update(known)  # the summary's, where it holds, else the first chunk's
        for chunk in chunks:
            if chunk.error:
                dropped.append((chunk.start_ns, chunk.end_ns, chunk.messages, chunk.error))
                continue
            for rec in records_of(chunk):
                if isinstance(rec, Message):
                    messages.append((rec.channel_id, rec.log_time, rec.data))
    lost = sorted({cid for cid, _, _ in messages} - set(channels))
    if lost:
        raise BagError(f"{path}: the chunk that defined channel {lost[0]} is damaged")
    by_topic = {t.name: t for t in c.TOPICS}
    topics = [by_topic.get(topic) or c.Topic(topic, ty, "", ()) for topic, ty in channels.values()]
    writer = BagWriter(out, topics, True, _custom_data(path))
    try:
        for cid, t_ns, data in messages:
            writer.write(channels[cid][0], t_ns, data)
    finally:
        writer.close()
    return Repaired(dict(writer.counts), tuple(dropped))
