"""Reading a rosbag2 MCAP bag (a bag directory with metadata.yaml, or the .mcap file itself): its topics
with their types and recorded QoS, and its messages as CDR bytes in log-time order. Outside the tests the
bag tools (play, report, render, recover) read through this module only."""

from __future__ import annotations

from pathlib import Path

import yaml

from impedance_learning.core.errors import ConfigError


class BagReadError(ConfigError):
    """A bag that cannot be read or used: the message names the file and what is wrong (play, render,
    report and recover end with it, exit code 2)."""

    def __init__(self, message: str, where: str = "play"):
        super().__init__(where, message)


def mcap_path(bag: Path, where: str = "play") -> Path:
    """The .mcap file of a bag directory (its metadata.yaml's first file), or the file itself."""
    bag = Path(bag)
    if bag.is_file():
        return bag
    meta = bag / "metadata.yaml"
    if not meta.is_file():
        raise BagReadError(f"{bag}: neither an .mcap file nor a bag directory with metadata.yaml", where)
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        return bag / info["relative_file_paths"][0]
    except (yaml.YAMLError, KeyError, IndexError, TypeError) as exc:
        raise BagReadError(f"{meta}: not rosbag2 metadata ({exc})", where) from exc


def qos_from_offered(text: str):
    """A QoSProfile from a channel's offered_qos_profiles YAML (the first profile; reliable, volatile,
    keep last 10 when none is recorded)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    try:
        profiles = yaml.safe_load(text) or []
    except yaml.YAMLError as exc:
        raise BagReadError(f"bad offered_qos_profiles: {exc}") from exc
    p = profiles[0] if profiles else {}
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if p.get("history") == "keep_all" else HistoryPolicy.KEEP_LAST,
        depth=max(1, int(p.get("depth", 10) or 10)),
        reliability=(ReliabilityPolicy.BEST_EFFORT if p.get("reliability") == "best_effort"
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if p.get("durability") == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def read_bag(bag: Path, topics: list[str] | None = None, ordered: bool = True,
             where: str = "play") -> tuple[dict, list]:
    """({topic: (type, QoS YAML)}, [(log_time, topic, bytes)] in log-time order, or in file order when not
    ``ordered``) of ``topics`` (all when None; an empty list reads only the topics); PlayError if
    unreadable or a topic is missing."""
    stream = BagStream(bag, where)
    try:
        every = stream.info
        missing = sorted(set(topics or []) - set(every))
        if missing:
            raise BagReadError(f"topics not in the bag: {', '.join(missing)}", where)
        info = every if topics is None else {t: every[t] for t in topics}
        messages = [] if not info else list(stream.messages(topics=list(info), ordered=ordered))
    finally:
        stream.close()
    return (every, messages) if topics == [] else (info, messages)


class BagStream:
    """A bag read as it is played: its topics (``info``: {topic: (type, QoS YAML)}), message count and
    log-time range from the summary at once, its messages from any time on through the chunk index
    (:meth:`messages`), none of them held. BagReadError as :func:`read_bag`."""

    def __init__(self, bag: Path, where: str = "play"):
        from mcap.reader import make_reader

        self.path, self.where = mcap_path(bag, where), where
        try:
            self._file = open(self.path, "rb")
            self._reader = make_reader(self._file)
            summary = self._reader.get_summary()
        except OSError as exc:
            raise BagReadError(f"cannot read {self.path}: {exc}", where) from exc
        except Exception as exc:  # noqa: BLE001 - mcap's errors for a file that is not one
            self.close()
            raise BagReadError(f"{self.path}: not a readable MCAP file ({type(exc).__name__}: {exc})", where) from exc
        if summary is None:
            self.close()
            raise BagReadError(f"{self.path}: no summary (an unfinished recording?)", where)
        self._topics = {c.id: c.topic for c in summary.channels.values()}
        self.info = {c.topic: (summary.schemas[c.schema_id].name, c.metadata.get("offered_qos_profiles", "[]"))
                     for c in summary.channels.values()}
        stats = summary.statistics  # (None: count and range unknown)
        self.count = None if stats is None else stats.message_count
        self.range = None if stats is None else (stats.message_start_time, stats.message_end_time)

    def messages(self, start_ns: int | None = None, topics: list[str] | None = None, ordered: bool = True):
        """(log_time, topic, bytes) in log-time order (file order if not ``ordered``) from ``start_ns`` on
        (the first message at or after it; default the start). One iterator at a time: the file is shared."""
        from mcap.exceptions import McapError

        try:
            for _, _, m in self._reader.iter_messages(topics=topics, log_time_order=ordered,
                                                      starting_at=start_ns):
                yield m.log_time, self._topics[m.channel_id], m.data
        except (McapError, KeyError, ValueError, EOFError) as exc:
            raise BagReadError(f"{self.path}: not a readable MCAP file ({type(exc).__name__}: {exc})",
                               self.where) from exc

    def first(self, topic: str) -> bytes | None:
        """The first message of ``topic`` (None if it has none)."""
        for _, _, data in self.messages(topics=[topic]):
            return data
        return None

    def close(self) -> None:
        f = getattr(self, "_file", None)
        if f is not None:
            f.close()
