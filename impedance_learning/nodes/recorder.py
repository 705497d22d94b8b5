"""``recorder`` (node ``/recorder``): the topics of its recording profile (``profile``, ros/interfaces.py's
RECORD_PROFILES, named in metadata.yaml's ``custom_data``) into a rosbag2 MCAP bag (bag/writer.py).

What ``ros2 bag record -a -s mcap`` does, for a cell that cannot install rosbag2: every topic the graph
shows that the profile holds (``lean``: all but the samples and weights streams, which it never subscribes
to; ``all``: every one; a topic not of the cell, /rosout among them, in both) is subscribed to as soon as
it has a publisher, with raw subscriptions (the CDR bytes are written as they arrive, nothing is
deserialised) and a QoS matched to its publishers (reliable unless one of them is best effort; transient
local if all are, so latched topics are recorded whole; a deep queue). Log times
are the node's sim time, taken from the ``/clock`` it records (as rosbag2 uses the node clock under
``use_sim_time``); publish times equal them.

No thread wakes up per message: every ``take_period`` (5 ms) the step loop takes what each subscription
holds and writes it in the order it arrived (by reception time, across topics), so a message's log time is
the sim time of the last ``/clock`` received before it, as if the recorder had woken for each.

The bag is finished when the node stops (Ctrl-C, SIGTERM or an external shutdown); ``~/split`` is not
offered.
"""

from __future__ import annotations

import sys
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from impedance_learning.bag.writer import INFINITE, BagError, BagWriter
from impedance_learning.core.errors import ConfigError, InputError
from impedance_learning.ros import interfaces, sim_time, wire
from impedance_learning.ros.diagnostics import Diagnostics
from impedance_learning.ros.fastpath import FastPath
from impedance_learning.ros.parameters import PARAMETERS, declare_all
from impedance_learning.ros.process import run_node

CLOCK_SET_NS = 10_000_000  # the node clock follows the recorded /clock in steps of this much sim time
DEPTH = 1000  # the recorder's queue per topic: it falls behind rather than lose a message
SCAN_PERIOD_S = 0.1  # wall-clock period of the topic discovery

def _duration(d) -> dict:
    ns = int(d.nanoseconds)
    return dict(INFINITE) if ns <= 0 or ns >= INFINITE["sec"] * 10**9 else {"sec": ns // 10**9, "nsec": ns % 10**9}


def offered_qos(info) -> dict:
    """One publisher's QoS (rclpy TopicEndpointInfo) as rosbag2 writes it in metadata version 9."""
    q = info.qos_profile
    return {"history": q.history.name.lower(), "depth": int(q.depth), "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(), "deadline": _duration(q.deadline),
            "lifespan": _duration(q.lifespan), "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)}


def matching_qos(offered: list[dict]) -> QoSProfile:
    """A subscription QoS that matches every offered profile and keeps as much as they offer."""
    best_effort = any(o["reliability"] == "best_effort" for o in offered)
    latched = all(o["durability"] == "transient_local" for o in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    def __init__(self):
        super().__init__("recorder")
        p = declare_all(self, PARAMETERS["recorder"])
        if not p["output"]:
            raise ConfigError("output", "give the bag directory to write")
        self.profile = p["profile"]
        try:
            self.bag = BagWriter(Path(p["output"]), custom_data={interfaces.RECORD_PROFILE_KEY: self.profile})
        except (BagError, OSError) as exc:
            raise ConfigError("output", str(exc)) from exc
        self.now_ns = 0  # sim time of the last /clock recorded
        # with use_sim_time the node clock follows the /clock the recorder records (every CLOCK_SET_NS of
        # sim time), not a second /clock subscription of rclpy's own (sim_time.py)
        self.clock_from_record = sim_time.uses_sim_time(self) and sim_time.drop_clock_subscription(self)
        self._clock_set_ns = -CLOCK_SET_NS
        self.loop = FastPath(self, clock_poll_s=0.01)
        self.take_period_ns = int(p["take_period"] * 1e9)
        self.loop.on_idle = self.write_taken
        # messages taken but not written yet: (reception time, order taken, topic, CDR bytes)
        self._taken: list[tuple[int, int, str, bytes]] = []
        self.recorded: dict[str, int] = {}
        self.skipped: dict[str, str] = {}
        self.left_out: set[str] = set()  # topics seen that the profile does not hold: never subscribed to
        self.counters = {"messages": 0, "topics": 0, "rejected_clock": 0, "flushes": 0, "write_errors": 0}
        self.diagnostics = Diagnostics(self, "recorder: bag", p["diagnostics_period"], self.diagnostic_values,
                                       rates=("messages",), lock=self.loop.lock)
        self.create_timer(SCAN_PERIOD_S, self.scan, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_timer(p["flush_period"], self.flush, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"recording the topics of profile {self.profile} to {self.bag.directory}")
        self.scan()
        self.loop.start()

    def diagnostic_values(self) -> dict:
        return dict(self.counters, topics_left_out=len(self.left_out), bag=str(self.bag.directory),
                    profile=self.profile, sim_time_s=self.now_ns * 1e-9)

    def flush(self) -> None:
        """Close the chunk in progress and write it out, so a kill -9 loses at most ``flush_period``."""
        with self.loop.lock:
            self.bag.flush()
        self.counters["flushes"] += 1

    def scan(self) -> None:
        """Subscribe to each topic of the profile that has publishers and is not recorded yet."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.recorded or topic in self.skipped or topic in self.left_out:
                continue
            if not interfaces.recorded(self.profile, topic):
                self.left_out.add(topic)
                self.get_logger().info(f"not recording {topic} (profile {self.profile})")
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            if len(types) != 1:
                self.skipped[topic] = f"several types {types}"
                self.get_logger().warning(f"not recording {topic}: {self.skipped[topic]}")
                continue
            offered = [offered_qos(i) for i in infos]
            try:
                msg_type = interfaces.message_class(types[0])
                with self.loop.lock:
                    self.bag.add_topic(topic, types[0], offered)
            except (BagError, InputError) as exc:
                self.skipped[topic] = str(exc)
                self.get_logger().warning(f"not recording {topic}: {exc}")
                continue
            self.recorded[topic] = 0
            self.counters["topics"] += 1
            self.loop.create_subscription(msg_type, topic, self._callback(topic), matching_qos(offered), raw=True,
                                          passive=True, with_info=True)
            self.get_logger().info(f"recording {topic} ({types[0]})")

    def _callback(self, topic: str):
        taken = self._taken

        def take(data: bytes, info: dict) -> None:
            taken.append((info.get("received_timestamp") or 0, len(taken), topic, data))

        return take

    def write_taken(self, now_ns: int = 0) -> int:
        """FastPath.on_idle, after the loop took every queued message: write them in the order they arrived
        (a /clock among them sets the log time of those after it); returns the wait until the next take."""
        batch = sorted(self._taken)
        self._taken.clear()
        for _, _, topic, data in batch:
            if topic == "/clock":
                try:
                    self.now_ns = wire.clock_from_wire(data)
                except InputError:
                    self.counters["rejected_clock"] += 1
                else:
                    if self.clock_from_record and abs(self.now_ns - self._clock_set_ns) >= CLOCK_SET_NS:
                        sim_time.set_sim_time(self, self.now_ns)
                        self._clock_set_ns = self.now_ns
            try:
                self.bag.write(topic, data, self.now_ns)
            except (BagError, OSError) as exc:  # this message is lost, not the rest of the batch
                self.counters["write_errors"] += 1
                self.diagnostics.error = f"cannot write {topic}: {exc}"
                self.diagnostics.log("error", "write", self.diagnostics.error)
                continue
            self.recorded[topic] += 1
            self.counters["messages"] += 1
        return self.take_period_ns

    def destroy_node(self):
        self.loop.stop()
        with self.loop.lock:
            self.loop.take_remaining()
            drained = len(self._taken)  # what arrived but was not written yet
            self.write_taken()
            self.bag.close()
        if drained:
            self.get_logger().info(f"wrote {drained} queued messages at shutdown")
        self.get_logger().info(f"bag finished: {self.bag.message_count} messages on {len(self.recorded)} topics "
                               f"in {self.bag.directory}")
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(RecorderNode, "recorder", args)


if __name__ == "__main__":
    sys.exit(main())
