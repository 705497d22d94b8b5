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

import bisect
import os
import sys
import threading
import time
from pathlib import Path

from impedance_learning.core.errors import ConfigError

DEFAULT_PORT = 8765  # what Foxglove's "Open connection" proposes
DEFAULT_HOST = "127.0.0.1"
TF_TOPIC = "/tf"
NO_CELL_S = 10.0  # live: a domain where no publisher of /joint_states is seen within this long has no cell
PER_STEP_DEPTH = 10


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


def _per_step_qos(t):
    """What the view asks for: the latched topics as offered (reliable, transient local: their last
    messages come to a late reader), the others best effort (no acknowledgements for the publisher)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if t.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return t.qos
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PER_STEP_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def serve_until(seconds: float | None) -> None:
    """Return after ``seconds`` (None: never), or at Ctrl-C (SIGINT, SIGTERM: cli.py)."""
    stop_at = None if seconds is None else time.monotonic() + seconds
    try:
        while stop_at is None or time.monotonic() < stop_at:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass


class LiveChannels:
    """The live view's channels: each topic's messages logged as they come, at sim time; ``/tf`` from
    ``/robot_description`` and ``/joint_states``."""

    def __init__(self, server, progress=print):
        from impedance_learning.ros import interfaces

        self.server, self.progress = server, progress
        self.channels = {t.name: cdr_channel(t.name, t.type) for t in interfaces.TOPICS}
        self.frames = ArmFrames()
        self.now = 0  # sim time [ns], from /clock
        self.messages = 0

    def handler(self, t):
        """The raw subscription callback of topic ``t`` (ros/interfaces.py)."""
        channel, has_stamp = self.channels[t.name], stamped(t.type)

        def on_message(data: bytes) -> None:
            self.messages += 1
            stamp = header_stamp_ns(data) if has_stamp else None
            if t.name == "/clock":
                self.on_clock(data)
            elif t.name == "/robot_description" and self.frames.frames is None:
                try:
                    self.frames.describe(_description(data))
                except Exception as exc:  # noqa: BLE001 - a URDF the view cannot pose: no /tf
                    self.progress(f"view: no /tf: {exc}")
            elif t.name == "/joint_states":
                self.frames.log_joint_states(data, self.now if stamp is None else stamp)
            if channel.has_sinks():  # at the message's own sim time if it has one, else the newest /clock
                channel.log(data, log_time=self.now if stamp is None else stamp)
        return on_message

    def on_clock(self, data: bytes) -> None:
        from impedance_learning.ros import wire

        try:
            self.now = wire.clock_from_wire(data)
        except Exception:  # noqa: BLE001 - junk on /clock: served as it is, the time kept
            return
        self.server.broadcast_time(self.now)


def serve_live(domain: int | None, port: int = DEFAULT_PORT, host: str = DEFAULT_HOST,
               tls: tuple[bytes, bytes] | None = None, wait_s: float = NO_CELL_S, seconds: float | None = None,
               secure: str | None = None, progress=print) -> int:
    """Serve the cell of ``domain`` (default: ROS_DOMAIN_ID) until interrupted (or ``seconds``); with
    ``secure`` (a key directory) as the certified participant ``view`` of a secure cell."""
    import foxglove
    import rclpy

    from impedance_learning.ros import interfaces
    from impedance_learning.ros.dds import prefer_cell_dds_settings
    from impedance_learning.ros.fastpath import FastPath

    if domain is not None:
        if not 0 <= domain <= 232:
            raise ViewError(f"--domain {domain}: not a ROS domain id (0-232)")
        os.environ["ROS_DOMAIN_ID"] = str(domain)
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    prefer_cell_dds_settings()
    if secure:
        from impedance_learning.ros import secure as secure_mode

        os.environ[secure_mode.KEYS_VAR] = str(Path(secure).resolve())
        secure_mode.configure(os.environ, secure_mode.VIEW)  # ConfigError naming a missing identity
    server = start_server(port, host, [foxglove.Capability.Time], tls)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("view", context=ctx)
    loop = None
    try:
        live = LiveChannels(server, progress)
        loop = FastPath(node, drain=True)
        for t in interfaces.TOPICS:
            loop.create_subscription(interfaces.message_class(t.type), t.as_created if t.relative else t.name,
                                     live.handler(t), _per_step_qos(t), raw=True)
        loop.start()
        progress(f"view: the cell of ROS domain {domain} on ws://{host}:{server.port} (Foxglove: Open connection)")
        end = time.monotonic() + wait_s
        while not node.get_publishers_info_by_topic("/joint_states"):
            if time.monotonic() > end:
                raise ViewError(f"no cell in ROS domain {domain}: no publisher of /joint_states within {wait_s:g} s")
            time.sleep(0.1)
        serve_until(seconds)
        progress(f"view: {live.messages} messages served")
        return 0
    finally:
        if loop is not None:
            loop.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        server.stop()


class BagPlayer:
    """A bag's messages logged on their channels at their log times, paced by a thread: play, pause, seek
    and speed by Foxglove's playback control requests."""

    def __init__(self, bag: Path, context=None):
        from impedance_learning.bag.reader import read_bag

        self.info, self.messages = read_bag(bag, where="view")
        if not self.messages:
            raise ViewError(f"{bag}: no messages")
        self.times = [m[0] for m in self.messages]
        self.range = (self.times[0], self.times[-1])
        self.channels = {topic: cdr_channel(topic, typ, context) for topic, (typ, _) in self.info.items()}
        self.frames = ArmFrames(context)
        for _, topic, data in self.messages:
            if topic == "/robot_description":
                self.frames.describe(_description(data))
                break
        self.lock = threading.Condition()
        self.playing, self.speed, self.index, self.did_seek = False, 1.0, 0, False
        self.server = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True, name="view-bag")

    def current_time(self) -> int:
        return self.times[min(self.index, len(self.times) - 1)]

    def state(self, request_id=None):
        from foxglove.websocket import PlaybackState, PlaybackStatus

        status = (PlaybackStatus.Ended if self.index >= len(self.messages) else
                  PlaybackStatus.Playing if self.playing else PlaybackStatus.Paused)
        return PlaybackState(status=status, current_time=self.current_time(), playback_speed=self.speed,
                             did_seek=self.did_seek, request_id=request_id)

    def control(self, request):
        """Foxglove's playback control request: play or pause, speed, seek; returns the new state."""
        from foxglove.websocket import PlaybackCommand

        with self.lock:
            if request.playback_speed and request.playback_speed > 0:
                self.speed = float(request.playback_speed)
            self.did_seek = request.seek_time is not None
            if self.did_seek:
                self.index = bisect.bisect_left(self.times, int(request.seek_time))
            self.playing = request.playback_command == PlaybackCommand.Play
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

    def _run(self) -> None:
        wall0 = bag0 = None
        while True:
            with self.lock:
                while not self._stop and (not self.playing or self.index >= len(self.messages)):
                    wall0 = None
                    self.lock.wait()
                if self._stop:
                    return
                if wall0 is None or self.did_seek:
                    wall0, bag0, self.did_seek = time.monotonic(), self.times[self.index], False
                t, topic, data = self.messages[self.index]
                due = wall0 + (t - bag0) * 1e-9 / self.speed
                wait = due - time.monotonic()
                if wait > 0:
                    self.lock.wait(min(wait, 0.05))
                    continue
                self.index += 1
                ended = self.index >= len(self.messages)
            self.channels[topic].log(data, log_time=t)
            if topic == "/joint_states":
                self.frames.log_joint_states(data, t)
            if self.server is not None:
                self.server.broadcast_time(t)
                if ended:
                    self.server.broadcast_playback_state(self.state())


def serve_bag(bag: str, port: int = DEFAULT_PORT, host: str = DEFAULT_HOST, tls: tuple[bytes, bytes] | None = None,
              seconds: float | None = None, progress=print) -> int:
    """Serve a recorded run until interrupted (or ``seconds``); paused at its start."""
    import foxglove
    from foxglove.websocket import ServerListener

    player = BagPlayer(Path(bag))

    class Listener(ServerListener):
        def on_playback_control_request(self, request):
            return player.control(request)

    server = start_server(port, host, [foxglove.Capability.PlaybackControl, foxglove.Capability.Time], tls,
                          server_listener=Listener(), playback_time_range=player.range)
    player.start(server)
    progress(f"view: {bag} ({len(player.messages)} messages, {(player.range[1] - player.range[0]) * 1e-9:.1f} s) "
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
                      secure=args.secure)


if __name__ == "__main__":
    sys.exit(2)
