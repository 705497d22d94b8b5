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

from .reader import BagReadError, mcap_path, qos_from_offered, read_bag

CLOCK_TOPIC = "/clock"
ACK_TIMEOUT_S = 2.0  # at the end, wait at most this long per topic for reliable subscribers to acknowledge


def play(bag: Path, rate: float = 1.0, loop: bool = False, topics: list[str] | None = None, start: float = 0.0,
         clock_hz: float | None = None, delay: float = 0.0, progress=print, wait_for_subscribers: float = 0.0) -> int:
    """Publish the bag's messages on their topics; returns the number published."""
    if rate <= 0:
        raise BagReadError(f"--rate must be > 0, got {rate}")
    if start < 0 or delay < 0:
        raise BagReadError("--start and --delay must be >= 0")
    if clock_hz is not None and clock_hz <= 0:
        raise BagReadError(f"--clock rate must be > 0, got {clock_hz}")
    info, messages = read_bag(bag, topics)
    if clock_hz is not None:  # the player's clock replaces a recorded one
        info.pop(CLOCK_TOPIC, None)
        messages = [m for m in messages if m[1] != CLOCK_TOPIC]
    if not messages:
        progress(f"{bag}: no messages to play")
        return 0
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from impedance_learning.ros import interfaces, wire
    from impedance_learning.ros.dds import prefer_cell_dds_settings

    prefer_cell_dds_settings()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("impedance_cell_play", context=ctx)
    sent = 0
    try:
        pubs = {t: node.create_publisher(interfaces.message_class(typ), t, qos_from_offered(q)) for t, (typ, q) in info.items()}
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
                        clock_pub.publish(wire.clock_wire(t0 + int((now - wall0) * rate * 1e9)))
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
