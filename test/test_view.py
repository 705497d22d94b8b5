"""Tests of impedance_learning/cell/view.py (``impedance_cell view``): the cell on Foxglove's WebSocket protocol.

The live test runs a cell on the node graph and reads it through the view with Foxglove's own client and
ROS 2 message reader (test/foxglove_client: @foxglove/ws-protocol, @foxglove/rosmsg2-serialization, run
by Node), beside a client that sends garbage and floods subscriptions, and checks what Foxglove decoded
against the bag of the same run.
"""

from __future__ import annotations

import json
import socket
import subprocess
import threading
import time

import pytest

import support

CLIENT_COUNT = 200  # messages of each topic the Foxglove client decodes


def values(v):
    """A rosbags message's plain values without rosbags' type tags (what Foxglove's reader decodes)."""
    if isinstance(v, dict):
        return {k: values(x) for k, x in v.items() if k != "__msgtype__"}
    return v


def junk_client(port: int, seconds: float, out: dict) -> None:
    """A client that sends garbage (text and binary) and floods subscriptions for ``seconds``; records how
    many frames it sent and whether the server dropped it."""
    from tornado.ioloop import IOLoop
    from tornado.websocket import websocket_connect

    async def go():
        import asyncio

        out["sent"] = 0
        try:
            conn = await websocket_connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"])
        except Exception as exc:  # noqa: BLE001
            out["error"] = repr(exc)
            return
        end = time.monotonic() + seconds
        i = 0
        try:
            while time.monotonic() < end:
                i += 1
                frames = [b"\xff\x00garbage" * 50, "not json {", json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": i * 100 + k, "channelId": k} for k in range(100)]}), json.dumps({"op": "unknown"})]
                for f in frames:
                    await asyncio.wait_for(conn.write_message(f, binary=isinstance(f, bytes)), 2.0)
                    out["sent"] += 1
        except asyncio.TimeoutError:  # the server no longer reads from this client
            out["dropped"] = "the server stopped reading"
        except Exception as exc:  # noqa: BLE001 - the server closed the connection: dropped
            out["dropped"] = repr(exc)
        conn.close()

    IOLoop().run_sync(go, timeout=seconds + 30)


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """A tiny run on the graph (lean bag) with ``impedance_cell view`` serving it, Foxglove's client
    decoding /joint_states and /ft_sensor/wrench, and a junk client beside them."""
    support.require("node")
    out = tmp_path_factory.mktemp("view") / "run"
    port = support.free_port()
    with support.reserved_domain() as domain:
        env = support.domain_env(domain)
        view = support.start_cli("view", "--port", str(port), "--wait", "60", env=env)
        time.sleep(2.0)  # (listening: the clients connect at once)
        client = subprocess.Popen(["node", "client.mjs", f"ws://127.0.0.1:{port}", "/joint_states,/ft_sensor/wrench",
                                   str(CLIENT_COUNT)], cwd=support.FOXGLOVE_CLIENT, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        junk: dict = {}
        junk_thread = threading.Thread(target=junk_client, args=(port, 15.0, junk), daemon=True)
        junk_thread.start()
        run = support.cli("run", "--scenario", support.scenario_file(out.parent, support.TINY), "--quiet", "--out",
                          str(out), env=env)
        client_out, client_err = client.communicate(timeout=support.CLI_TIMEOUT_S)
        junk_thread.join(timeout=60)
        view_rc, view_out, view_err = support.stop(view)
    return {"run": run, "out": out, "client": (client.returncode, client_out, client_err), "junk": junk,
            "view": (view_rc, view_out, view_err)}


def test_foxglove_s_own_client_decodes_the_live_cell_as_its_bag_has_it(live):
    """Every /joint_states and /ft_sensor/wrench message Foxglove's client decoded equals the bag's message of
    the same stamp (positions, velocities, efforts, forces, torques: exactly), at sim time; every process
    exits 0."""
    assert live["run"].returncode == 0, live["run"].stderr[-2000:]
    rc, out, err = live["client"]
    view_rc, _, view_err = live["view"]
    assert rc == 0, (err, live["junk"], view_err[-2000:])
    assert view_rc == 0, view_err[-2000:]
    decoded = [json.loads(line) for line in out.splitlines()]
    bag = support.bag_messages(live["out"])
    for topic, fields in (("/joint_states", ("position", "velocity", "effort")), ("/ft_sensor/wrench", ("wrench",))):
        recorded = {(m.header.stamp.sec, m.header.stamp.nanosec): support.plain(m) for _, m in bag[topic]}
        got = [d for d in decoded if d["topic"] == topic]
        assert len(got) == CLIENT_COUNT, topic
        for d in got:
            stamp = d["message"]["header"]["stamp"]
            key = (stamp["sec"], stamp["nanosec"])
            assert key in recorded, (topic, key)
            assert int(d["logTime"]) == key[0] * 1_000_000_000 + key[1]  # at sim time (the state's own)
            for f in fields:
                assert d["message"][f] == values(recorded[key][f]), (topic, key, f)


def test_a_client_sending_garbage_and_flooding_subscriptions_does_not_disturb_the_cell(live):
    """The junk client sent its frames (or was dropped by the server); the run completed, and Foxglove's
    client, connected at the same time, got every message it asked for."""
    junk = live["junk"]
    assert "error" not in junk, junk
    assert junk.get("sent", 0) > 100 or "dropped" in junk, junk
    assert live["run"].returncode == 0
    assert live["client"][0] == 0
    summary = json.loads((live["out"] / "run.json").read_text())
    assert summary["status"] == "completed"


def test_bad_input_is_one_line_naming_it_and_exit_2(tmp_path):
    """A port in use, a domain id that is not one, a domain with no cell, a bag that is not one, another host
    in the clear: one line naming it, exit 2."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        done = support.cli("view", "--bag", str(support.REPO / "test" / "data" / "reference"), "--port", str(busy))
        assert done.returncode == 2 and f"127.0.0.1:{busy}" in done.stderr, done.stderr
    not_a_bag = tmp_path / "not_a_bag"
    not_a_bag.mkdir()
    with support.reserved_domain() as domain:
        cases = [(("--domain", "300"), "--domain 300"), (("--bag", str(not_a_bag)), str(not_a_bag)),
                 (("--host", "0.0.0.0"), "--host 0.0.0.0"),
                 (("--domain", str(domain), "--wait", "1", "--port", str(support.free_port())), f"ROS domain {domain}")]
        for args, named in cases:
            done = support.cli("view", *args)
            lines = done.stderr.strip().splitlines()
            assert done.returncode == 2 and named in lines[-1], (args, done.stderr)
            assert "Traceback" not in done.stderr, args


def test_a_bag_is_served_paused_then_played_and_sought_by_playback_control():
    """BagPlayer.control: paused at the start, nothing served; play at a speed serves messages in log-time
    order; a seek while paused moves the position and serves nothing; played again, the first message served
    is the bag's first at or after the asked time."""
    import foxglove
    from foxglove.websocket import PlaybackCommand

    from impedance_learning.cell.view import BagPlayer

    class Request:
        def __init__(self, command, speed=1.0, seek=None):
            self.playback_command, self.playback_speed, self.seek_time, self.request_id = command, speed, seek, "r"

    served = []
    player = BagPlayer(support.REPO / "test" / "data" / "reference", context=foxglove.Context())
    player.on_serve = lambda t, topic: served.append(t)
    player.start(None)
    try:
        time.sleep(0.2)
        assert served == [] and player.position == player.range[0] and player.state().status.name == "Paused"
        player.control(Request(PlaybackCommand.Play, speed=50.0))
        time.sleep(0.5)
        assert len(served) > 10 and served == sorted(served) and served[0] == player.range[0]
        middle = (player.range[0] + player.range[1]) // 2
        state = player.control(Request(PlaybackCommand.Pause, seek=middle))
        assert state.did_seek and state.status.name == "Paused" and state.current_time == middle
        time.sleep(0.3)
        held = len(served)
        time.sleep(0.3)
        assert len(served) == held
        player.control(Request(PlaybackCommand.Play, speed=1.0))
        deadline = time.monotonic() + 5.0
        while len(served) == held and time.monotonic() < deadline:
            time.sleep(0.01)
        from impedance_learning.bag.reader import BagStream

        other = BagStream(support.REPO / "test" / "data" / "reference")
        expected = next(t for t, _, _ in other.messages(middle))
        other.close()
        assert served[held] == expected >= middle
    finally:
        player.stop()


def test_the_view_is_reachable_from_the_command_line_help():
    done = support.cli("view", "--help")
    assert done.returncode == 0 and "--bag" in done.stdout and "8765" in done.stdout




def test_with_a_tls_certificate_the_view_serves_wss_to_another_address(tmp_path):
    """--tls-cert/--tls-key: the server speaks wss:// (a TLS client gets the advertisement of the bag's
    channels) and may then listen beyond localhost; a plain ws:// client is refused."""
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
                    "-keyout", tmp_path / "key.pem", "-out", tmp_path / "cert.pem", "-days", "1", "-subj",
                    "/CN=localhost"], check=True, capture_output=True)
    port = support.free_port()
    view = support.start_cli("view", "--bag", str(support.REPO / "test" / "data" / "reference"), "--host", "0.0.0.0",
                             "--port", str(port), "--tls-cert", str(tmp_path / "cert.pem"), "--tls-key",
                             str(tmp_path / "key.pem"), "--seconds", "60")
    try:
        support.wait_for_line(view, "on ws://0.0.0.0")

        async def first_frames(url, ssl_options):
            from tornado.httpclient import HTTPRequest
            from tornado.websocket import websocket_connect

            request = HTTPRequest(url, ssl_options=ssl_options) if ssl_options else url
            conn = await websocket_connect(request, subprotocols=["foxglove.sdk.v1"])
            frames = [await conn.read_message() for _ in range(2)]
            conn.close()
            return frames

        import ssl

        from tornado.ioloop import IOLoop

        context = ssl.create_default_context(cafile=str(tmp_path / "cert.pem"))
        frames = IOLoop().run_sync(lambda: first_frames(f"wss://localhost:{port}", context), timeout=30)
        topics = {c["topic"] for f in frames if isinstance(f, str) and json.loads(f).get("op") == "advertise"
                  for c in json.loads(f)["channels"]}
        assert "/joint_states" in topics and "/tf" in topics, frames
        with pytest.raises(Exception):  # noqa: B017 - any failure of the plain handshake will do
            IOLoop().run_sync(lambda: first_frames(f"ws://127.0.0.1:{port}", None), timeout=30)
    finally:
        code, _, err = support.stop(view)
    assert code == 0, err[-2000:]


class _Server:
    """What LiveChannels asks of the server: its time."""

    def __init__(self):
        self.times: list[int] = []

    def broadcast_time(self, t: int) -> None:
        self.times.append(t)


class _OpenChannel:
    """A channel a client has open: it records what is logged to it."""

    def __init__(self):
        self.logged: list[tuple[bytes, int]] = []

    def has_sinks(self) -> bool:
        return True

    def log(self, data, log_time: int) -> None:
        self.logged.append((data, log_time))


def _live_channels():
    import foxglove

    from impedance_learning.cell.view import LiveChannels

    return LiveChannels(_Server(), progress=lambda *_: None, context=foxglove.Context())


def test_only_the_topics_a_client_has_open_are_read():
    """LiveChannels.wanted: with no channel open only the URDF (for /tf); an open stamped topic adds itself;
    /tf adds /joint_states; an unstamped topic adds /clock (its log time)."""
    live = _live_channels()
    assert live.wanted() == {"/robot_description"}
    live.channels["/ft_sensor/wrench"] = _OpenChannel()
    assert live.wanted() == {"/robot_description", "/ft_sensor/wrench"}
    live.frames.channel = _OpenChannel()
    assert live.wanted() == {"/robot_description", "/ft_sensor/wrench", "/joint_states"}
    live.channels["/controller/impedance"] = _OpenChannel()
    assert live.wanted() == {"/robot_description", "/ft_sensor/wrench", "/joint_states", "/controller/impedance",
                             "/clock"}


@pytest.fixture
def context_node():
    """An rclpy node of a context of its own, spun by nobody (as the view's is)."""
    with support.own_context_node("view_test") as node:
        yield node


def test_a_reader_lives_only_while_its_topic_is_wanted(context_node):
    """LiveReaders.sync: one subscription per wanted topic, made when it becomes wanted and destroyed when it
    no longer is."""
    from impedance_learning.cell.view import LiveReaders

    live = _live_channels()
    wanted = {"/robot_description"}
    live.wanted = lambda: set(wanted)
    readers = LiveReaders(context_node, live, rate_hz=100.0)
    readers.sync()
    assert set(readers.readers) == {"/robot_description"} and len(list(context_node.subscriptions)) == 1
    wanted |= {"/joint_states", "/controller/impedance"}
    readers.sync()
    assert set(readers.readers) == wanted and len(list(context_node.subscriptions)) == 3
    wanted -= {"/joint_states"}
    readers.sync()
    assert set(readers.readers) == wanted and len(list(context_node.subscriptions)) == 2
    assert readers.created == 3


def test_a_message_is_served_at_its_stamp_and_an_unstamped_one_at_the_newest_time():
    """LiveChannels.on_message: a stamped message's log time is its header stamp and moves the server's time
    on; an unstamped one (after a /clock) is logged at the newest sim time; an older stamp does not move the
    time back."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    live = _live_channels()
    for name in ("/ft_sensor/wrench", "/controller/impedance", "/clock"):
        live.channels[name] = _OpenChannel()
    wrench = WrenchStamped()
    wrench.header.stamp = Time(sec=2, nanosec=5)
    live.on_message("/ft_sensor/wrench", serialize_message(wrench))
    assert live.channels["/ft_sensor/wrench"].logged[0][1] == 2_000_000_005 and live.server.times == [2_000_000_005]
    live.on_message("/clock", serialize_message(Clock(clock=Time(sec=3))))
    live.on_message("/controller/impedance", serialize_message(Float64MultiArray(data=[1.0])))
    assert live.channels["/controller/impedance"].logged[0][1] == 3_000_000_000
    wrench.header.stamp = Time(sec=1)
    live.on_message("/ft_sensor/wrench", serialize_message(wrench))
    assert live.channels["/ft_sensor/wrench"].logged[1][1] == 1_000_000_000
    assert live.server.times == [2_000_000_005, 3_000_000_000] and live.now == 3_000_000_000


def test_the_sdk_s_repeated_log_lines_are_held_back_and_counted():
    """OncePerTemplate: a line of one template (numbers aside) passes once per period; the next that passes
    says how many were held back; another template passes at once."""
    import logging

    from impedance_learning.cell.view import OncePerTemplate

    now = [0.0]
    throttle = OncePerTemplate(period_s=10.0, clock=lambda: now[0])

    def record(text):
        return logging.LogRecord("foxglove.websocket", logging.ERROR, __file__, 1, text, None, None)

    assert throttle.filter(record("Client 127.0.0.1:5 attempted to subscribe to unknown channel: 26"))
    assert not any(throttle.filter(record(f"Client 127.0.0.1:5 attempted to subscribe to unknown channel: {i}"))
                   for i in range(30))
    assert throttle.filter(record("Invalid message from 127.0.0.1:5: expected ident"))
    now[0] = 10.5
    passed = record("Client 127.0.0.1:7 attempted to subscribe to unknown channel: 3")
    assert throttle.filter(passed) and passed.getMessage().endswith("(30 more like it held back)")


def test_the_templates_remembered_stay_bounded():
    """OncePerTemplate: junk that makes a new template with every line (no numbers to take out) leaves at
    most TEMPLATES_KEPT and those of the last period remembered."""
    import logging

    from impedance_learning.cell.view import TEMPLATES_KEPT, OncePerTemplate

    now = [0.0]
    throttle = OncePerTemplate(period_s=10.0, clock=lambda: now[0])
    words = ("".join(chr(97 + (k // 26 ** i) % 26) for i in range(4)) for k in range(5 * TEMPLATES_KEPT))
    for w in words:
        now[0] += 0.1
        throttle.filter(logging.LogRecord("foxglove", logging.ERROR, __file__, 1, f"unknown variant `{w}`", None, None))
    assert len(throttle.last) <= TEMPLATES_KEPT + 1
