"""Recovering a bag whose recorder died: every message of every complete chunk."""

from __future__ import annotations

from pathlib import Path

import yaml

from stepper_interfaces import contract as c

from .writer import BagWriter

__all__ = ["repair"]


def repair(path, out=None) -> dict:
    """Recover a bag whose writer died (no summary, no metadata.yaml, a cut last chunk).

    Reads the MCAP file record by record and keeps every message of every
    complete chunk, then writes them to a new, properly closed bag at ``out``
    (default: ``<path>_repaired``). Returns ``{topic: count}``.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    if not files:
        raise FileNotFoundError(f"{path}: no .mcap file to repair")
    out = Path(out) if out else path.with_name(path.name + "_repaired")
    schemas, channels, messages = {}, {}, []
    custom = {}
    meta = path / "metadata.yaml" if path.is_dir() else None
    for f in files:
        with open(f, "rb") as fh:
            try:
                for rec in StreamReader(
                    fh, skip_magic=False, emit_chunks=False, validate_crcs=True
                ).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        channels[rec.id] = (rec.topic, rec.schema_id)
                    elif isinstance(rec, Message):
                        messages.append((rec.channel_id, rec.log_time, rec.data))
            except (McapError, EOFError, ValueError, OSError, Exception):  # the cut-off end
                pass
    if meta is not None and meta.exists():
        try:
            custom = (
                yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"].get("custom_data")
                or {}
            )
        except Exception:
            custom = {}
    by_topic = {t.name: t for t in c.TOPICS}
    topics = []
    for cid, (topic, sid) in channels.items():
        t = by_topic.get(topic) or c.Topic(topic, schemas[sid], "", ())
        topics.append(t)
    writer = BagWriter(out, topics, True, custom)
    try:
        for cid, t_ns, data in messages:
            writer.write(channels[cid][0], t_ns, data)
    finally:
        writer.close()
    return dict(writer.counts)
