"""``impedance_cell recover BAG``: turn an unfinished recording (the recorder killed, the machine lost)
into a finished rosbag2 bag, losing no complete chunk.

The MCAP file is read record by record from the start, as far as it is intact: every schema, channel and
message of each complete chunk is kept; a chunk cut short at the end of the file is dropped (the recorder
writes a chunk out at least every ``flush_period``, 0.5 s, so that is all a kill -9 loses). The original
file is kept as ``<name>_0.mcap.unfinished``; a new ``<name>_0.mcap`` with chunk and message indexes,
statistics and summary, and ``metadata.yaml`` are written beside it with :class:`bag.BagWriter`.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from .reader import BagReadError

MAGIC = b"\x89MCAP0\r\n"


def _scan(path: Path):
    """(schemas {id: name}, channels {id: (topic, schema id, QoS list)}, [(channel id, log time, publish
    time, data)], complete) of what is intact in ``path``."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, msgs = {}, {}, []
    complete = False
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise BagReadError(f"{path}: not an MCAP file (no MCAP magic)", "recover")
        f.seek(0)
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    try:
                        qos = yaml.safe_load(rec.metadata.get("offered_qos_profiles", "[]")) or []
                    except yaml.YAMLError:
                        qos = []
                    channels[rec.id] = (rec.topic, rec.schema_id, qos if isinstance(qos, list) else [])
                elif isinstance(rec, Message):
                    msgs.append((rec.channel_id, rec.log_time, rec.publish_time, rec.data))
            complete = True
        except Exception:  # McapError, EOFError, struct errors...: a record cut short at the end
            pass  # what was read before it is kept (a chunk's messages come whole or not at all)
    return schemas, channels, msgs, complete


def recover(bag: Path) -> dict:
    """Rebuild ``bag`` (a directory holding ``<name>_0.mcap``, or that file); returns counts."""
    from .writer import BagError, BagWriter

    bag = Path(bag)
    directory = bag.parent if bag.is_file() else bag
    path = directory / f"{directory.name}_0.mcap"
    if not path.is_file():
        raise BagReadError(f"{directory}: no {path.name} to recover", "recover")
    if (directory / "metadata.yaml").exists():
        raise BagReadError(f"{directory}: already a finished bag (metadata.yaml exists); nothing to recover", "recover")
    schemas, channels, msgs, complete = _scan(path)
    if not channels:
        raise BagReadError(f"{path}: no complete chunk to recover", "recover")
    kept = path.with_name(path.name + ".unfinished")
    path.rename(kept)
    try:
        writer = BagWriter(directory)
    except BagError as exc:
        kept.rename(path)
        raise BagReadError(str(exc), "recover") from exc
    with writer:
        for topic, schema_id, qos in channels.values():
            try:
                writer.add_topic(topic, schemas.get(schema_id, ""), qos)
            except BagError as exc:  # a type this installation does not know
                raise BagReadError(f"{topic}: {exc}", "recover") from exc
        for channel_id, log_time, publish_time, data in sorted(msgs, key=lambda m: m[1]):
            writer.write(channels[channel_id][0], data, log_time, publish_time)
    return {"messages": len(msgs), "topics": len(channels), "file_was_complete": complete,
            "last_log_time_s": max((m[1] for m in msgs), default=0) * 1e-9, "kept": str(kept)}
