"""``impedance_cell play BAG``: republish a bag the way ``ros2 bag play`` does.

Each topic is published with the QoS it was recorded with (the channel's ``offered_qos_profiles``), the
messages as recorded (CDR bytes, no deserialising), in log-time order, at their log times scaled by
``--rate`` from the start of the bag (or ``--start`` seconds into it). ``--clock [HZ]`` publishes the
playback time on ``/clock`` (keep last 1, best effort, volatile) at HZ (default 40, as rosbag2), for
``use_sim_time`` nodes; a recorded ``/clock`` is then not replayed. ``--loop`` starts again at the end.
``--wait-for-subscribers S`` waits up to S seconds until every topic has a subscriber before the first
message. At the end the player waits (at most 2 s per topic) until reliable subscribers have acknowledged every
message, so the last ones are not lost when it exits.
"""

from __future__ import annotations

import time
from pathlib import Path

import yaml

from impedance_learning.core.errors import ConfigError

CLOCK_TOPIC = "/clock"
ACK_TIMEOUT_S = 2.0  # at the end, wait at most this long per topic for reliable subscribers to acknowledge


class PlayError(ConfigError):
    """A bag that cannot be read or played (also raised by render, report and recover)."""

    def __init__(self, message: str, where: str = "play"):
        super().__init__(where, message)


def mcap_path(bag: Path, where: str = "play") -> Path:
    """The .mcap file of a bag directory (its metadata.yaml's first file), or the file itself."""
    bag = Path(bag)
    if bag.is_file():
        return bag
    meta = bag / "metadata.yaml"
    if not meta.is_file():
        raise PlayError(f"{bag}: neither an .mcap file nor a bag directory with metadata.yaml", where)
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        return bag / info["relative_file_paths"][0]
    except (yaml.YAMLError, KeyError, IndexError, TypeError) as exc:
        raise PlayError(f"{meta}: not rosbag2 metadata ({exc})", where) from exc


def qos_from_offered(text: str):
    """A QoSProfile from a channel's offered_qos_profiles YAML (the first profile; reliable, volatile,
    keep last 10 when none is recorded)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    try:
        profiles = yaml.safe_load(text) or []
    except yaml.YAMLError as exc:
        raise PlayError(f"bad offered_qos_profiles: {exc}") from exc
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
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = mcap_path(bag, where)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise PlayError(f"{path}: no summary (an unfinished recording?)", where)
            channels = {c.id: c for c in summary.channels.values()}
            schemas = summary.schemas
            every = {c.topic: (schemas[c.schema_id].name, c.metadata.get("offered_qos_profiles", "[]"))
                     for c in channels.values()}
            missing = sorted(set(topics or []) - set(every))
            if missing:
                raise PlayError(f"topics not in the bag: {', '.join(missing)}", where)
            info = every if topics is None else {t: every[t] for t in topics}
            messages = [] if not info else [
                (m.log_time, channels[m.channel_id].topic, m.data)
                for _, _, m in reader.iter_messages(topics=list(info), log_time_order=ordered)]
    except OSError as exc:
        raise PlayError(f"cannot read {path}: {exc}", where) from exc
    except (McapError, KeyError, ValueError, EOFError) as exc:
        raise PlayError(f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})", where) from exc
    return (every, messages) if topics == [] else (info, messages)


def play(bag: Path, rate: float = 1.0, loop: bool = False, topics: list[str] | None = None, start: float = 0.0,
         clock_hz: float | None = None, delay: float = 0.0, progress=print, wait_for_subscribers: float = 0.0) -> int:
    """Publish the bag's messages on their topics; returns the number published."""
    if rate <= 0:
        raise PlayError(f"--rate must be > 0, got {rate}")
    if start < 0 or delay < 0:
        raise PlayError("--start and --delay must be >= 0")
    if clock_hz is not None and clock_hz <= 0:
        raise PlayError(f"--clock rate must be > 0, got {clock_hz}")
    info, messages = read_bag(bag, topics)
    if clock_hz is not None:  # the player's clock replaces a recorded one
        info.pop(CLOCK_TOPIC, None)
        messages = [m for m in messages if m[1] != CLOCK_TOPIC]
    if not messages:
        progress(f"{bag}: no messages to play")
        return 0
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from impedance_learning import messages as conv
    from impedance_learning.dds import prefer_cell_dds_settings

    prefer_cell_dds_settings()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("impedance_cell_play", context=ctx)
    sent = 0
    try:
        pubs = {t: node.create_publisher(conv.message_class(typ), t, qos_from_offered(q)) for t, (typ, q) in info.items()}
        clock_pub = None
        if clock_hz is not None:
            from rosgraph_msgs.msg import Clock

            clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.VOLATILE))
        t0 = messages[0][0] + int(start * 1e9)
        todo = [m for m in messages if m[0] >= t0]
        progress(f"playing {len(todo)} messages on {len(pubs)} topics from {mcap_path(bag)} at {rate}x")
        time.sleep(delay)
        deadline = time.monotonic() + wait_for_subscribers
        waited = list(pubs.values()) + ([clock_pub] if clock_pub is not None else [])
        while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in waited):
            time.sleep(0.05)  # --wait-for-subscribers: every topic matched (or the time is up)
        while True:
            wall0 = time.monotonic()
            next_clock = wall0
            for log_time, topic, data in todo:
                due = wall0 + (log_time - t0) * 1e-9 / rate
                while True:
                    now = time.monotonic()
                    if clock_pub is not None and now >= next_clock:
                        clock_pub.publish(conv.clock_wire(t0 + int((now - wall0) * rate * 1e9)))
                        next_clock += 1.0 / clock_hz
                    if now >= due:
                        break
                    wake = due if clock_pub is None else min(due, next_clock)
                    time.sleep(max(0.0, wake - now))
                pubs[topic].publish(data)
                sent += 1
            if not loop or not ctx.ok():
                break
        # as the recorder's side needs them: the last messages may still be unacknowledged by reliable
        # subscribers when the loop ends, and destroying the publishers would drop them
        from rclpy.duration import Duration

        for pub in pubs.values():
            pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return sent
