"""``impedance_cell view``: the cell on Foxglove's WebSocket protocol (foxglove-sdk), live or from a bag.

Live, the view is one more reader of the cell of a ROS domain: it subscribes to every topic of
ros/interfaces.py and hands each message's CDR bytes as they came to a channel of the same name
(``cdr`` encoding, the type's ``ros2msg`` schema, as in the cell's bags), at sim time: a stamped message's
header stamp, any other the newest ``/clock`` (the server's time too). From ``/robot_description`` and ``/joint_states`` it builds ``/tf``
(``foxglove.FrameTransforms``: each URDF joint's transform at the joint angles), so that Foxglove's 3D
panel poses the URDF as robot_state_publisher's transforms would. Its subscriptions are served by a thread
of their own with a fixed wait set (ros/fastpath.py) and ask for best effort on the per-step topics, so a
viewer costs the publishers no acknowledgements; reliable and transient local where the topic is latched.

From a bag (``--bag DIR``) it serves the recorded messages the same way, with Foxglove's playback control
(play, pause, seek, speed) and the bag's time range.

Bad input (a port in use, a ROS domain that is not one or where no cell is heard, a bag that is not one):
one line naming it, exit 2.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import threading
import time
from pathlib import Path

from impedance_learning.core.errors import ConfigError

DEFAULT_PORT = 8765  # what Foxglove's "Open connection" proposes
DEFAULT_HOST = "127.0.0.1"
TF_TOPIC = "/tf"
NO_CELL_S = 10.0  # live: a domain where no publisher of /joint_states is seen within this long has no cell
DEFAULT_RATE_HZ = 100.0  # live: messages a second the view serves of each per-step topic (the newest at each poll)
EVERY_MESSAGE_POLL_S = 0.005  # live, --rate 0: the poll period; a per-step reader then holds a poll's messages
EVERY_MESSAGE_DEPTH = 50
LOG_PERIOD_S = 10.0  # foxglove-sdk's log lines: one per template per this long
TEMPLATES_KEPT = 1000  # the templates remembered, beyond which those not seen within LOG_PERIOD_S go


class ViewError(ConfigError):
    def __init__(self, message: str):
        super().__init__("view", message)


def cdr_channel(topic: str, type_name: str, context=None):
    """A Foxglove channel for ``topic``'s CDR bytes, with the type's ``ros2msg`` schema (the bag writer's)."""
    import foxglove

    from impedance_learning.bag.writer import message_definition

    schema = foxglove.Schema(name=type_name, encoding="ros2msg", data=message_definition(type_name).encode())
    return foxglove.Channel(topic, message_encoding="cdr", schema=schema, context=context)


class ArmFrames:
    """``/tf`` from the joint states: the URDF's joints as frame transforms (core/urdf.py ``frame_poses``)."""

    def __init__(self, context=None):
        from foxglove.channels import FrameTransformsChannel

        self.channel = FrameTransformsChannel(TF_TOPIC, context=context)
        self.frames = None
        self.wire = None

    def describe(self, urdf_text: str) -> None:
        from impedance_learning.core.urdf import frame_tree
        from impedance_learning.ros import wire

        self.frames = frame_tree(urdf_text)
        self.wire = wire.JointStateWire([f.joint for f in self.frames if f.moving])

    def log_joint_states(self, data: bytes, log_time: int) -> None:
        """The transforms at a ``/joint_states`` message's angles (nothing before the URDF came)."""
        if self.frames is None or not self.channel.has_sinks():
            return
        from impedance_learning.core.errors import InputError
        from impedance_learning.ros import wire

        try:
            ns, q, _, _ = wire.joint_state_from_wire(self.wire, data)
        except InputError:
            return
        self.log(dict(zip(self.wire.names, q)), ns, log_time)

    def log(self, q: dict, stamp_ns: int, log_time: int) -> None:
        from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

        from impedance_learning.core.urdf import frame_poses

        stamp = Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)
        self.channel.log(FrameTransforms(transforms=[
            FrameTransform(timestamp=stamp, parent_frame_id=f.parent, child_frame_id=f.child,
                           translation=Vector3(x=t[0], y=t[1], z=t[2]),
                           rotation=Quaternion(x=r[0], y=r[1], z=r[2], w=r[3]))
            for f, t, r in frame_poses(self.frames, q)]), log_time=log_time)


def stamped(type_name: str) -> bool:
    """Whether the type's first field is a std_msgs/Header (its CDR bytes then start with the stamp)."""
    from impedance_learning.ros import interfaces

    fields = interfaces.message_class(type_name).get_fields_and_field_types()
    return next(iter(fields.values()), "") == "std_msgs/Header"


def header_stamp_ns(data: bytes) -> int | None:
    """The header stamp [ns] of a stamped message's CDR bytes (after the 4-byte encapsulation: int32 sec,
    uint32 nanosec, little endian as the cell's CDR is); None if too short."""
    if len(data) < 12:
        return None
    sec = int.from_bytes(data[4:8], "little", signed=True)
    return sec * 1_000_000_000 + int.from_bytes(data[8:12], "little")


def _description(data: bytes) -> str:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    return deserialize_message(data, String).data


def start_server(port: int, host: str, capabilities: list, tls: tuple[bytes, bytes] | None = None, **kwargs):
    """foxglove's WebSocket server; ViewError naming the port if it cannot listen there."""
    import foxglove

    try:
        return foxglove.start_server(name="impedance_cell view", host=host, port=port, capabilities=capabilities,
                                     supported_encodings=["cdr"], **({"tls_cert": tls[0], "tls_key": tls[1]}
                                                                     if tls else {}), **kwargs)
    except Exception as exc:  # noqa: BLE001 - the SDK raises its own error type for a bind failure
        raise ViewError(f"cannot serve on {host}:{port}: {exc}") from None


def _reader_qos(t, rate_hz: float):
    """What the view asks for: a latched topic as offered (reliable, transient local: its last messages come to
    a late reader); a per-step one best effort (no acknowledgements for the publisher), keeping the newest
    message only when the view serves at ``rate_hz`` (Fast DDS overwrites it in place between polls, no
    Python runs for it), else enough for a poll period at 1 kHz."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if t.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return t.qos
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if rate_hz > 0 else EVERY_MESSAGE_DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)


def serve_until(seconds: float | None, tick=None, period_s: float = 0.2) -> None:
    """Call ``tick`` every ``period_s`` and return after ``seconds`` (None: never), or at Ctrl-C (SIGINT,
    SIGTERM: cli.py)."""
    stop_at = None if seconds is None else time.monotonic() + seconds
    next_at = time.monotonic()
    try:
        while stop_at is None or time.monotonic() < stop_at:
            if tick is not None:
                tick()
            next_at = max(next_at + period_s, time.monotonic())
            time.sleep(max(0.0, next_at - time.monotonic()))
    except KeyboardInterrupt:
        pass


class OncePerTemplate(logging.Filter):
    """Lets a log record through once per ``period_s`` per message template (its text with the numbers taken
    out), saying how many like it were held back: a client that sends junk makes foxglove-sdk's server log
    one error per frame, each taken through Python's logging (pyo3-log) from the server's threads."""

    def __init__(self, period_s: float = LOG_PERIOD_S, clock=time.monotonic):
        super().__init__()
        self.period_s, self.clock = period_s, clock
        self.last: dict[str, float] = {}
        self.held: dict[str, int] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        key = re.sub(r"\d+", "#", record.getMessage())
        now = self.clock()
        if len(self.last) > TEMPLATES_KEPT:  # (junk can make templates without end: keep the recent ones)
            self.last = {k: t for k, t in self.last.items() if now - t < self.period_s}
            self.held = {k: n for k, n in self.held.items() if k in self.last}
        if key in self.last and now - self.last[key] < self.period_s:
            self.held[key] = self.held.get(key, 0) + 1
            return False
        self.last[key] = now
        held = self.held.pop(key, 0)
        if held:
            record.msg, record.args = f"{record.getMessage()} ({held} more like it held back)", None
        return True


def quiet_sdk_logs(stream=None) -> OncePerTemplate:
    """foxglove-sdk's log records (logger ``foxglove``) to stderr, warnings and errors only, throttled by
    :class:`OncePerTemplate`."""
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(logging.Formatter("view: foxglove-sdk: %(message)s"))
    throttle = OncePerTemplate()
    handler.addFilter(throttle)
    logger = logging.getLogger("foxglove")
    logger.handlers[:] = [handler]
    logger.setLevel(logging.WARNING)
    logger.propagate = False
    return throttle


class LiveChannels:
    """The live view's channels: each topic's messages logged as they come, at sim time; ``/tf`` from
    ``/robot_description`` and ``/joint_states``."""

    def __init__(self, server, progress=print, context=None):
        from impedance_learning.ros import interfaces

        self.server, self.progress = server, progress
        self.topics = {t.name: t for t in interfaces.TOPICS}
        self.channels = {t.name: cdr_channel(t.name, t.type, context) for t in interfaces.TOPICS}
        self.stamped = {t.name: stamped(t.type) for t in interfaces.TOPICS}
        self.frames = ArmFrames(context)
        self.now = 0  # sim time [ns]: the newest /clock or header stamp seen
        self.messages = 0

    def wanted(self) -> set[str]:
        """The topics to read now: those a client has open (``/joint_states`` too for ``/tf``), the URDF (for
        ``/tf``), and ``/clock`` while an unstamped topic is open (its messages' log time)."""
        open_ = {name for name, ch in self.channels.items() if ch.has_sinks()}
        if self.frames.channel.has_sinks():
            open_.add("/joint_states")
        if any(not self.stamped[name] for name in open_):
            open_.add("/clock")
        return open_ | {"/robot_description"}

    def on_message(self, name: str, data: bytes) -> None:
        """One message of topic ``name``: served on its channel at its sim time (a stamped message's header
        stamp, another's the newest sim time seen); the server's time moves with it."""
        self.messages += 1
        stamp = header_stamp_ns(data) if self.stamped[name] else None
        if name == "/clock":
            self.on_clock(data)
        elif name == "/robot_description" and self.frames.frames is None:
            try:
                self.frames.describe(_description(data))
            except Exception as exc:  # noqa: BLE001 - a URDF the view cannot pose: no /tf
                self.progress(f"view: no /tf: {exc}")
        log_time = self.now if stamp is None else stamp
        if name == "/joint_states":
            self.frames.log_joint_states(data, log_time)
        channel = self.channels[name]
        if channel.has_sinks():
            channel.log(data, log_time=log_time)
        if stamp is not None and stamp > self.now:
            self.now = stamp
            self.server.broadcast_time(stamp)

    def on_clock(self, data: bytes) -> None:
        from impedance_learning.ros import wire

        try:
            now = wire.clock_from_wire(data)
        except Exception:  # noqa: BLE001 - junk on /clock: served as it is, the time kept
            return
        if now > self.now:
            self.now = now
            self.server.broadcast_time(now)


class LiveReaders:
    """The view's subscriptions, polled by one thread every ``1 / rate_hz`` (0: every message, polled every
    EVERY_MESSAGE_POLL_S): a topic has a reader only while :meth:`LiveChannels.wanted` names it, so a topic no
    client has open costs its publisher nothing; at a rate each per-step reader keeps the newest message only
    and each poll serves one message a topic."""

    def __init__(self, node, live: LiveChannels, rate_hz: float):
        from impedance_learning.ros import interfaces

        self.node, self.live, self.rate_hz = node, live, rate_hz
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else EVERY_MESSAGE_POLL_S
        self.classes = {t.name: interfaces.message_class(t.type) for t in interfaces.TOPICS}
        self.readers: dict = {}  # topic -> subscription
        self.polled: set[str] = set()  # the topics whose reader has been polled once
        self.created = 0

    def sync(self) -> None:
        """Create the readers of the topics now wanted, destroy the others'."""
        from impedance_learning.ros.fastpath import _never_called

        wanted = self.live.wanted()
        for name in [n for n in self.readers if n not in wanted]:
            self.node.destroy_subscription(self.readers.pop(name))
            self.polled.discard(name)
        for name in wanted - self.readers.keys():
            t = self.live.topics[name]
            self.readers[name] = self.node.create_subscription(
                self.classes[name], t.as_created if t.relative else t.name, _never_called,
                _reader_qos(t, self.rate_hz), raw=True)
            self.created += 1

    def poll(self) -> None:
        """Take what each reader holds and serve it: at a rate the newest message of each topic only (a
        per-step reader holds no more), except on a reader's first poll, which serves the history a latched
        topic gives a late reader; with rate 0 every message."""
        from impedance_learning.ros.fastpath import take_newest

        self.sync()
        for name, sub in list(self.readers.items()):
            if self.rate_hz > 0 and name in self.polled:
                newest = take_newest(sub)
                taken = [] if newest is None else [newest]
            else:
                taken = []
                while (got := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                    taken.append(got[0])
            self.polled.add(name)
            for data in taken:
                self.live.on_message(name, data)


def serve_live(domain: int | None, port: int = DEFAULT_PORT, host: str = DEFAULT_HOST,
               tls: tuple[bytes, bytes] | None = None, wait_s: float = NO_CELL_S, seconds: float | None = None,
               secure: str | None = None, rate_hz: float = DEFAULT_RATE_HZ, progress=print) -> int:
    """Serve the cell of ``domain`` (default: ROS_DOMAIN_ID) until interrupted (or ``seconds``); with
    ``secure`` (a key directory) as the certified participant ``view`` of a secure cell."""
    import foxglove
    import rclpy

    from impedance_learning.ros.dds import prefer_cell_dds_settings

    if domain is not None:
        if not 0 <= domain <= 232:
            raise ViewError(f"--domain {domain}: not a ROS domain id (0-232)")
        os.environ["ROS_DOMAIN_ID"] = str(domain)
    if rate_hz < 0:
        raise ViewError(f"--rate {rate_hz:g}: not a rate (Hz, 0 for every message)")
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    prefer_cell_dds_settings()
    if secure:
        from impedance_learning.ros import secure as secure_mode

        os.environ[secure_mode.KEYS_VAR] = str(Path(secure).resolve())
        secure_mode.configure(os.environ, secure_mode.VIEW)  # ConfigError naming a missing identity
    quiet_sdk_logs()
    server = start_server(port, host, [foxglove.Capability.Time], tls)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("view", context=ctx)
    try:
        live = LiveChannels(server, progress)
        readers = LiveReaders(node, live, rate_hz)
        readers.sync()
        progress(f"view: the cell of ROS domain {domain} on ws://{host}:{server.port} (Foxglove: Open connection)")
        end = time.monotonic() + wait_s
        while not node.get_publishers_info_by_topic("/joint_states"):
            if time.monotonic() > end:
                raise ViewError(f"no cell in ROS domain {domain}: no publisher of /joint_states within {wait_s:g} s")
            time.sleep(0.1)
        serve_until(seconds, readers.poll, readers.period_s)
        progress(f"view: {live.messages} messages served ({readers.created} readers made)")
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        server.stop()


class BagPlayer:
    """A bag's messages logged on their channels at their log times, read as they are played
    (bag/reader.py ``BagStream``: nothing held but the next message) and paced by a thread: play, pause,
    seek and speed by Foxglove's playback control requests."""

    def __init__(self, bag: Path, context=None):
        from impedance_learning.bag.reader import BagStream

        self.stream = BagStream(bag, where="view")
        if not self.stream.count:
            self.stream.close()
            raise ViewError(f"{bag}: no messages" if self.stream.count == 0 else f"{bag}: no message statistics")
        self.range = self.stream.range
        self.channels = {topic: cdr_channel(topic, typ, context) for topic, (typ, _) in self.stream.info.items()}
        self.frames = ArmFrames(context)
        if "/robot_description" in self.stream.info:
            urdf = self.stream.first("/robot_description")
            if urdf is not None:
                self.frames.describe(_description(urdf))
        self.lock = threading.Condition()
        self.playing, self.speed, self.did_seek, self.ended = False, 1.0, False, False
        self.position = self.range[0]  # the log time the playback is at [ns]
        self.served = 0
        self.on_serve = None  # called with (log time, topic) of each message served (tests)
        self._seek: int | None = self.range[0]  # where the thread is to read from next (None: read on)
        self._rebase = True  # the thread is to pace from the next message anew (play, seek, speed)
        self.server = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True, name="view-bag")

    def current_time(self) -> int:
        return self.position

    def state(self, request_id=None):
        from foxglove.websocket import PlaybackState, PlaybackStatus

        status = (PlaybackStatus.Ended if self.ended else
                  PlaybackStatus.Playing if self.playing else PlaybackStatus.Paused)
        return PlaybackState(status=status, current_time=self.current_time(), playback_speed=self.speed,
                             did_seek=self.did_seek, request_id=request_id)

    def control(self, request):
        """Foxglove's playback control request: play or pause, speed, seek (to the first message at or after
        the time, within the bag's range); returns the new state."""
        from foxglove.websocket import PlaybackCommand

        with self.lock:
            if request.playback_speed and request.playback_speed > 0 and request.playback_speed != self.speed:
                self.speed, self._rebase = float(request.playback_speed), True
            self.did_seek = request.seek_time is not None
            if self.did_seek:
                self.position = min(max(int(request.seek_time), self.range[0]), self.range[1])
                self._seek, self.ended, self._rebase = self.position, False, True
            playing = request.playback_command == PlaybackCommand.Play
            self._rebase |= playing and not self.playing
            self.playing = playing
            self.lock.notify_all()
            return self.state(request.request_id)

    def start(self, server) -> None:
        self.server = server
        self._thread.start()

    def stop(self) -> None:
        with self.lock:
            self._stop = True
            self.lock.notify_all()
        self._thread.join(timeout=2.0)
        self.stream.close()

    def _run(self) -> None:
        messages, pending = None, None
        wall0 = bag0 = 0.0
        while True:
            with self.lock:
                while not self._stop and (not self.playing or (self.ended and self._seek is None)):
                    self.lock.wait()
                if self._stop:
                    return
                if self._seek is not None:  # (a read from the chunk index: tens of ms)
                    if messages is not None:
                        messages.close()
                    messages, self._seek = self.stream.messages(self._seek), None
                    pending = next(messages, None)
                if pending is None:
                    self.ended = True
                    ended_now = True
                else:
                    ended_now = False
                    t, topic, data = pending
                    if self._rebase:
                        wall0, bag0, self._rebase = time.monotonic(), t, False
                    wait = wall0 + (t - bag0) * 1e-9 / self.speed - time.monotonic()
                    if wait > 0:
                        self.lock.wait(min(wait, 0.05))
                        continue
                    self.position = t
                    pending = next(messages, None)
            if ended_now:
                if self.server is not None:
                    self.server.broadcast_playback_state(self.state())
                continue
            self._serve(t, topic, data)

    def _serve(self, t: int, topic: str, data: bytes) -> None:
        self.channels[topic].log(data, log_time=t)
        if topic == "/joint_states":
            self.frames.log_joint_states(data, t)
        self.served += 1
        if self.on_serve is not None:
            self.on_serve(t, topic)
        if self.server is not None:
            self.server.broadcast_time(t)


def serve_bag(bag: str, port: int = DEFAULT_PORT, host: str = DEFAULT_HOST, tls: tuple[bytes, bytes] | None = None,
              seconds: float | None = None, progress=print) -> int:
    """Serve a recorded run until interrupted (or ``seconds``); paused at its start."""
    import foxglove
    from foxglove.websocket import ServerListener

    player = BagPlayer(Path(bag))

    class Listener(ServerListener):
        def on_playback_control_request(self, request):
            return player.control(request)

    quiet_sdk_logs()
    server = start_server(port, host, [foxglove.Capability.PlaybackControl, foxglove.Capability.Time], tls,
                          server_listener=Listener(), playback_time_range=player.range)
    player.start(server)
    progress(f"view: {bag} ({player.stream.count} messages, {(player.range[1] - player.range[0]) * 1e-9:.1f} s) "
             f"on ws://{host}:{server.port} (Foxglove: Open connection; paused at the start)")
    try:
        serve_until(seconds)
    finally:
        player.stop()
        server.stop()
    return 0


def read_tls(cert: str | None, key: str | None) -> tuple[bytes, bytes] | None:
    """The WebSocket's TLS certificate and key (PEM) if both are given; ViewError naming a missing one."""
    if not cert and not key:
        return None
    if not (cert and key):
        raise ViewError("--tls-cert and --tls-key go together")
    try:
        return Path(cert).read_bytes(), Path(key).read_bytes()
    except OSError as exc:
        raise ViewError(f"cannot read the WebSocket's TLS certificate or key: {exc}") from None


def main(args) -> int:
    """``impedance_cell view``: ViewError (exit 2 in cli.py) for bad input."""
    tls = read_tls(args.tls_cert, args.tls_key)
    if args.host not in ("127.0.0.1", "localhost", "::1") and tls is None:
        raise ViewError(f"--host {args.host}: the view serves in the clear on localhost only; give --tls-cert "
                        "and --tls-key to serve another host")
    if args.bag:
        if args.secure:
            raise ViewError("--secure is for a live cell; a bag is served as it is")
        return serve_bag(args.bag, args.port, args.host, tls, seconds=args.seconds)
    return serve_live(args.domain, args.port, args.host, tls, wait_s=args.wait, seconds=args.seconds,
                      secure=args.secure, rate_hz=args.rate)


if __name__ == "__main__":
    sys.exit(2)
