"""rosbag2 bags in MCAP: the directory Jazzy's ``ros2 bag record -s mcap`` writes, from CDR bytes.

A bag is a directory ``<dir>/`` with ``metadata.yaml`` (rosbag2 version 9, storage ``mcap``) and one file
``<name>_0.mcap``: header profile ``ros2``; one schema per message type, encoding ``ros2msg``, holding the
type's ``.msg`` text followed by every dependency (a line of 80 ``=``, ``MSG: pkg/Type``, its text;
depth first, each level sorted, each type once), as rosbag2_storage_mcap writes it; channels with message
encoding ``cdr`` and the metadata ``offered_qos_profiles`` (YAML) and ``topic_type_hash`` (``RIHS01_...``);
chunked, with message indexes, statistics and a summary. Log times are sim time [ns].

The ``.msg`` texts and type hashes come from the installed interface packages
(``<prefix>/share/<pkg>/msg/<Type>.msg`` and ``.json``, the prefixes of AMENT_PREFIX_PATH, then this
Python's prefix). No rclpy: messages are given as CDR bytes (a raw subscription's, or
``rclpy.serialization.serialize_message``'s).
"""

from __future__ import annotations

import itertools
import json
import os
import re
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from impedance_learning.core.errors import ConfigError

METADATA_VERSION = 9
CHUNK_SIZE = 768 * 1024  # rosbag2_storage_mcap's default chunk size [bytes]
SEPARATOR = "=" * 80
INFINITE = {"sec": 9223372036, "nsec": 854775807}  # rmw's infinite duration, as rosbag2 writes it
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
               "uint32", "int64", "uint64", "string", "wstring"}


class BagError(ConfigError):
    """A bag that cannot be written or read as asked."""

    def __init__(self, message: str):
        super().__init__("bag", message)


def share_prefixes() -> list[Path]:
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return prefixes + [Path(sys.prefix)]


def _interface_file(type_name: str, suffix: str) -> Path:
    pkg, kind, name = _split(type_name)
    for prefix in share_prefixes():
        path = prefix / "share" / pkg / kind / f"{name}{suffix}"
        if path.is_file():
            return path
    raise BagError(f"no {kind}/{name}{suffix} of package {pkg} under {', '.join(map(str, share_prefixes()))}")


def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagError(f"not a message type name: {type_name!r} (want pkg/msg/Type)")
    return parts[0], parts[1], parts[2]


def _dependencies(text: str, pkg: str) -> set[str]:
    """The message types the fields of a .msg text refer to, as ``pkg/Type``."""
    deps = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        base = re.split(r"[\s\[<]", line, maxsplit=1)[0]  # float64[9] x, string<=8 s, pkg/Type[] v
        if base in _PRIMITIVES:  # constants are always of primitive types
            continue
        if base == "Header":  # the ROS 1 short form, still accepted by rosidl
            deps.add("std_msgs/Header")
        elif "/" in base:
            p, _, t = base.rpartition("/")
            deps.add(f"{p.split('/')[0]}/{t}")
        else:
            deps.add(f"{pkg}/{base}")
    return deps


def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``pkg/msg/Type``: its text, then each dependency once."""
    pkg, _, _ = _split(type_name)
    root = _interface_file(type_name, ".msg").read_text()
    out = [root]
    seen: set[str] = set()

    def append(text: str, context: str) -> None:
        for dep in sorted(_dependencies(text, context)):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg, dep_name = dep.split("/")
            dep_text = _interface_file(f"{dep_pkg}/msg/{dep_name}", ".msg").read_text()
            out.append(f"{SEPARATOR}\nMSG: {dep}\n{dep_text}")
            append(dep_text, dep_pkg)

    append(root, pkg)
    return "\n".join(text.rstrip("\n") for text in out) + "\n"


def type_hash(type_name: str) -> str:
    """The type description hash (``RIHS01_<hex>``) rosidl generated for ``pkg/msg/Type``."""
    data = json.loads(_interface_file(type_name, ".json").read_text())
    full = "/".join(_split(type_name))
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return entry["hash_string"]
    raise BagError(f"no type hash for {full} in its .json")


def qos_dict(reliability: str, durability: str, depth: int, history: str = "keep_last") -> dict:
    """One offered QoS profile as rosbag2 (metadata version 9) writes it."""
    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": dict(INFINITE), "lifespan": dict(INFINITE), "liveliness": "automatic",
            "liveliness_lease_duration": dict(INFINITE), "avoid_ros_namespace_conventions": False}


@dataclass
class _Topic:
    name: str
    type: str
    qos: list[dict]
    type_hash: str
    channel: int
    count: int = 0


# an MCAP Message record's opcode, length and fixed fields: channel id, sequence, log time, publish time
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_OPCODE, _MESSAGE_FIXED = 0x05, 22
MESSAGE_HEADER = _MESSAGE.size  # a Message record's bytes before its payload (bag/blocks.py builds them too)


class _PackedMessageIndex(MessageIndex):
    """mcap's MessageIndex written with one ``struct`` call for all its entries instead of two ``write8``
    calls per entry (a third of the in-process recorder's time per step went there); the same bytes.
    Entries come as (log time, offset) tuples in ``records`` (one message) or as arrays (a block of them,
    :meth:`extend`), kept in the order they came."""

    def extend(self, log_times, offsets) -> None:
        """The entries of a block of messages: numpy arrays of log times and offsets."""
        import numpy as np

        parts = self.__dict__.setdefault("_parts", [])
        if self.records:  # (tuples that came before the block stay before it)
            parts.append(np.array(self.records, dtype="<u8").reshape(-1, 2))
            self.records.clear()
        parts.append(np.stack((log_times, offsets), axis=1).astype("<u8"))

    def write(self, stream) -> None:
        parts = self.__dict__.get("_parts")
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        if parts:
            import numpy as np

            if self.records:
                parts = parts + [np.array(self.records, dtype="<u8").reshape(-1, 2)]
            entries = np.concatenate(parts) if len(parts) > 1 else parts[0]
            stream.write4(len(entries) * 16)
            stream.write(entries.tobytes())
        else:
            stream.write4(len(self.records) * 16)
            stream.write(struct.pack(f"<{2 * len(self.records)}Q", *itertools.chain.from_iterable(self.records)))
        stream.finish_record()


class _MessagePath:
    """Messages into mcap's Writer without its per-message Python (a Message record object, six ``struct``
    calls and two seeks per message: 40-100 us of the recorder's thread per message in the cell): the
    record is packed with one ``struct`` call and written into the Writer's current chunk, and the chunk
    index, statistics and chunk size are kept exactly as ``Writer.add_message`` keeps them. It uses the
    Writer's private state (mcap is pinned in requirements.txt); ``test_bag.py`` checks that the file is
    the same, byte for byte, as the Writer's own path writes. :func:`message_path` falls back to
    ``Writer.add_message`` where that state is not found."""

    def __init__(self, writer: Writer, chunk_size: int):
        self._chunk = writer._Writer__chunk_builder
        self._stats = writer._Writer__statistics
        self._finalize_chunk = writer._Writer__finalize_chunk
        self._chunk_size = chunk_size
        if self._chunk is None or not hasattr(self._chunk.record_writer, "_buffer"):
            raise AttributeError("an unchunked Writer, or another mcap")

    def add(self, channel: int, log_time: int, publish_time: int, data: bytes) -> None:
        stats, chunk = self._stats, self._chunk
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel] += 1
        stats.message_count += 1
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = chunk.message_indices.get(channel)
        if index is None:
            index = chunk.message_indices[channel] = _PackedMessageIndex(channel_id=channel, records=[])
        buffer = chunk.record_writer._buffer
        index.records.append((log_time, buffer.tell()))
        chunk.num_messages += 1
        buffer.write(_MESSAGE.pack(_MESSAGE_OPCODE, _MESSAGE_FIXED + len(data), channel, 0, log_time, publish_time))
        buffer.write(data)
        if buffer.tell() > self._chunk_size:
            self._finalize_chunk()


    def add_block(self, channels, log_times, starts, data) -> None:
        """Many messages at once, as :meth:`add` one after another would write them: ``data`` holds their
        Message records (opcode, length, channel, sequence 0, log time, publish time, payload) back to back,
        record i at ``starts[i]`` (numpy int64 arrays, one entry per message, and a last entry of ``starts``
        where the block ends). The chunk is finished after the same message as :meth:`add` finishes it."""
        import numpy as np  # (the per-message path needs no numpy)

        stats, chunk, view = self._stats, self._chunk, memoryview(data)
        n, first = len(channels), 0
        while first < n:
            buffer = chunk.record_writer._buffer
            base = buffer.tell() - int(starts[first])  # file offset = base + starts[i] in this chunk
            ends = starts[first + 1:n + 1] + base
            # the first message after which the chunk is bigger than chunk_size ends it (as add does)
            last = first + int(np.searchsorted(ends, self._chunk_size, side="right"))
            stop = min(last + 1, n)
            lt = log_times[first:stop]
            lo, hi = int(lt.min()), int(lt.max())
            if stats.message_count == 0 or lo < stats.message_start_time:
                stats.message_start_time = lo
            if hi > stats.message_end_time:
                stats.message_end_time = hi
            if chunk.num_messages == 0 or lo < chunk.message_start_time:
                chunk.message_start_time = lo
            if hi > chunk.message_end_time:
                chunk.message_end_time = hi
            ch = channels[first:stop]
            offsets = starts[first:stop] + base
            present, first_at = np.unique(ch, return_index=True)
            for channel in present[np.argsort(first_at)].tolist():  # (a chunk's indexes: in order of first use)
                mask = ch == channel
                index = chunk.message_indices.get(channel)
                if index is None:
                    index = chunk.message_indices[channel] = _PackedMessageIndex(channel_id=channel, records=[])
                index.extend(lt[mask], offsets[mask])
                stats.channel_message_counts[channel] += int(mask.sum())
            stats.message_count += stop - first
            chunk.num_messages += stop - first
            buffer.write(view[int(starts[first]):int(starts[stop])])
            if buffer.tell() > self._chunk_size:
                self._finalize_chunk()
            first = stop


class _WriterPath:
    """The same interface through mcap's own ``Writer.add_message``, one message at a time."""

    def __init__(self, writer: Writer):
        self._writer = writer

    def add(self, channel: int, log_time: int, publish_time: int, data: bytes) -> None:
        self._writer.add_message(channel, log_time=log_time, data=data, publish_time=publish_time)

    def add_block(self, channels, log_times, starts, data) -> None:
        view = memoryview(data)
        for i, (channel, log_time) in enumerate(zip(channels.tolist(), log_times.tolist())):
            record = view[int(starts[i]):int(starts[i + 1])]
            publish_time = _MESSAGE.unpack_from(record)[5]
            self.add(channel, log_time, publish_time, bytes(record[MESSAGE_HEADER:]))


def message_path(writer: Writer, chunk_size: int, fast: bool = True):
    """What writes messages into ``writer`` (``add`` one, ``add_block`` many): :class:`_MessagePath`
    (``fast``, where the Writer's state is found), else :class:`_WriterPath`."""
    if fast:
        try:
            return _MessagePath(writer, chunk_size)
        except AttributeError:
            pass
    return _WriterPath(writer)


@dataclass
class BagWriter:
    """Write one rosbag2 bag directory. ``add_topic`` each topic, ``write`` CDR bytes, ``close`` (always:
    an unfinished MCAP file has no summary, and readers refuse it). ``custom_data``: metadata.yaml's
    ``custom_data`` (rosbag2 metadata version 9: string keys and values), e.g. the recording profile."""

    directory: Path
    topics: dict[str, _Topic] = field(default_factory=dict)
    fast_messages: bool = True  # False: every message through mcap's Writer.add_message (tests compare)
    custom_data: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        self.directory = Path(self.directory)
        self.file_name = f"{self.directory.name}_0.mcap"
        for name in ("metadata.yaml", self.file_name):  # other files (run.json, logs/) may sit beside a bag
            if (self.directory / name).exists():
                raise BagError(f"{self.directory} already holds a bag ({name})")
        self.directory.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.directory / self.file_name, "wb")
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="impedance_learning")
        self._path = message_path(self._writer, CHUNK_SIZE, self.fast_messages)
        self._add = self._path.add
        self._schemas: dict[str, int] = {}
        self._first: int | None = None
        self._last: int | None = None
        self.closed = False

    def add_topic(self, name: str, type_name: str, qos: list[dict]) -> None:
        """Declare a topic (once; a second call with the same type is ignored)."""
        if name in self.topics:
            if self.topics[name].type != type_name:
                raise BagError(f"{name} added as {self.topics[name].type} and as {type_name}")
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=message_definition(type_name).encode())
        h = type_hash(type_name)
        channel = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": _qos_yaml(qos), "topic_type_hash": h})
        self.topics[name] = _Topic(name, type_name, qos, h, channel)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        t = self.topics[topic]
        log_time = int(log_time_ns)
        self._add(t.channel, log_time, log_time if publish_time_ns is None else int(publish_time_ns), bytes(data))
        t.count += 1
        if self._first is None:
            self._first = self._last = log_time
        elif log_time < self._first:
            self._first = log_time
        elif log_time > self._last:
            self._last = log_time

    def write_block(self, topics: list[str], indices, log_times, starts, data) -> None:
        """Many messages at once (bag/blocks.py builds them), in the order given, the same file as
        :meth:`write` of each in turn: message i is on topic ``topics[indices[i]]`` at ``log_times[i]``
        (publish time the same), its MCAP Message record (channel ids of this bag) in ``data`` from
        ``starts[i]`` to ``starts[i + 1]`` (numpy int64 arrays)."""
        import numpy as np

        if not len(indices):
            return
        known = [self.topics[name] for name in topics]
        channel_of = np.array([t.channel for t in known], dtype=np.int64)
        self._path.add_block(channel_of[indices], log_times, starts, data)
        for i, count in enumerate(np.bincount(indices, minlength=len(known)).tolist()):
            known[i].count += count
        lo, hi = int(log_times.min()), int(log_times.max())
        if self._first is None:
            self._first, self._last = lo, hi
        else:
            self._first, self._last = min(self._first, lo), max(self._last, hi)

    def flush(self) -> None:
        """Finish the chunk in progress and hand everything to the OS: a kill -9 after this loses nothing
        written so far (``impedance_cell recover`` rebuilds the summary and metadata.yaml)."""
        if not self.closed:
            self._writer.flush()

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes, end magic) and write metadata.yaml."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()
        start = self._first or 0
        duration = (self._last - self._first) if self._first is not None else 0
        info = {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": int(duration)},
            "starting_time": {"nanoseconds_since_epoch": int(start)},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash},
                 "message_count": t.count}
                for t in self.topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": {"nanoseconds_since_epoch": int(start)},
                       "duration": {"nanoseconds": int(duration)}, "message_count": self.message_count}],
            "custom_data": {str(k): str(v) for k, v in self.custom_data.items()},
            "ros_distro": "jazzy",
        }
        text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
        (self.directory / "metadata.yaml").write_text(text)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _qos_yaml(qos: list[dict]) -> str:
    return yaml.safe_dump(qos, sort_keys=False) if qos else "[]"
