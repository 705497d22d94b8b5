"""Raw rclpy round trip between two processes: the reference figure for a lockstep sim<->controller loop.

A lockstep loop at 1 kHz needs one simulator -> controller -> simulator exchange per step, so the
inter-process round trip of rclpy bounds the steps per second it can reach. This module measures that
round trip with nothing else in the loop:

* ``python -m impedance_learning.bench.pingpong echo`` runs the node ``pingpong_echo``, which republishes
  every ``sensor_msgs/JointState`` it receives on ``pingpong/ping`` unchanged on ``pingpong/pong``.
* :func:`measure` starts that echo process, and from a node in its own rclpy Context sends one ping at a
  time (stamped with its sequence number, in nanoseconds), spinning until the matching pong is back, and
  records the round trip with ``time.perf_counter_ns()``.
* ``python -m impedance_learning.bench.pingpong measure [--n N]`` prints a one-line summary.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from impedance_learning.ros import conversions
from impedance_learning.ros.dds import PUBLICATION_MODE_VAR

PING_TOPIC = "pingpong/ping"
PONG_TOPIC = "pingpong/pong"
ECHO_NODE = "pingpong_echo"
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)

MATCH_TIMEOUT_S = 20.0  # echo process start-up (interpreter, rclpy) plus discovery
WARMUP_RESEND_S = 0.5  # a warm-up ping without pong in this time is sent again (discovery may still settle)
ROUND_TRIP_TIMEOUT_S = 5.0  # a measured ping without pong in this time is an error
STOP_TIMEOUT_S = 5.0  # SIGINT, then SIGKILL of the echo process group after this long
SPIN_TIMEOUT_S = 0.001


# --- echo node -----------------------------------------------------------------------------------------

def echo_main(args: list[str] | None = None) -> int:
    """Run the echo node until SIGINT (or an external shutdown); 0 on a clean stop."""
    rclpy.init(args=args)
    node = None
    try:
        node = rclpy.create_node(ECHO_NODE)
        pub = node.create_publisher(JointState, PONG_TOPIC, QOS)
        node.create_subscription(JointState, PING_TOPIC, pub.publish, QOS)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- measurement ---------------------------------------------------------------------------------------

def peak_rss_mb(pid: int | None = None) -> float:
    """Peak resident set size (VmHWM of /proc/<pid>/status) of ``pid`` (this process if None), in MiB."""
    path = f"/proc/{'self' if pid is None else int(pid)}/status"
    with open(path) as f:
        for line in f:
            if line.startswith("VmHWM:"):
                value, unit = line.split()[1:3]
                assert unit == "kB", line
                return int(value) / 1024.0
    raise RuntimeError(f"no VmHWM in {path}")


def _ping_msg(seq: int, names: list[str]) -> JointState:
    zeros = [0.0] * len(names)
    return conversions.joint_state_msg(seq, names, zeros, zeros, zeros)


def _percentile(sorted_values: list[int], q: float) -> float:
    """Nearest-rank percentile (q in (0, 100]) of an ascending list."""
    rank = max(1, math.ceil(q / 100.0 * len(sorted_values)))
    return float(sorted_values[rank - 1])


def _median(sorted_values: list[int]) -> float:
    n = len(sorted_values)
    mid = n // 2
    return float(sorted_values[mid]) if n % 2 else (sorted_values[mid - 1] + sorted_values[mid]) / 2.0


def _start_echo(stderr) -> subprocess.Popen:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return subprocess.Popen([sys.executable, "-m", "impedance_learning.bench.pingpong", "echo"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr,
                            env=env, start_new_session=True)


def _stop_echo(proc: subprocess.Popen) -> int:
    """SIGINT the echo process; SIGKILL its process group if it has not exited after STOP_TIMEOUT_S."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return proc.wait()


def _echo_stderr(log) -> str:
    log.flush()
    log.seek(0)
    text = log.read().decode(errors="replace").strip()
    return f"; its stderr:\n{text}" if text else ""


def _wait_for_echo(pub, sub, executor, proc, log) -> None:
    """Until the echo process's endpoints have matched this one's (or an error naming what is missing)."""
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while not (pub.get_subscription_count() >= 1 and sub.get_publisher_count() >= 1):
        if proc.poll() is not None:
            raise RuntimeError(f"pingpong echo process exited with code {proc.returncode} before matching"
                               + _echo_stderr(log))
        if time.monotonic() > deadline:
            raise TimeoutError(f"pingpong echo not matched within {MATCH_TIMEOUT_S:.0f} s "
                               f"({PING_TOPIC} subscribers: {pub.get_subscription_count()}, "
                               f"{PONG_TOPIC} publishers: {sub.get_publisher_count()})" + _echo_stderr(log))
        executor.spin_once(timeout_sec=0.05)


def _round_trip(seq: int, recorded: bool, names, pub, executor, last_pong, proc, log) -> int | None:
    """One ping and its pong [ns] (None for a warm-up ping, which is resent until answered)."""
    msg = _ping_msg(seq, names)
    limit = ROUND_TRIP_TIMEOUT_S if recorded else WARMUP_RESEND_S
    t0 = time.perf_counter_ns()
    pub.publish(msg)
    sent = time.monotonic()
    resends = 0
    while last_pong[0] != seq:
        executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        if last_pong[0] == seq:
            break
        if time.monotonic() - sent > limit:
            if proc.poll() is not None:
                raise RuntimeError(f"pingpong echo process exited with code {proc.returncode}" + _echo_stderr(log))
            if recorded or resends * WARMUP_RESEND_S >= ROUND_TRIP_TIMEOUT_S:
                raise TimeoutError(f"no pong for ping {seq} within {ROUND_TRIP_TIMEOUT_S:.0f} s")
            resends += 1
            pub.publish(msg)
            sent = time.monotonic()
    t1 = time.perf_counter_ns()
    return t1 - t0 if recorded else None


def measure(n: int = 2000, warmup: int = 200, payload_joints: int = 4, publication_mode: str | None = None) -> dict:
    """Round-trip times of ``n`` sequential pings to a separate echo process (after ``warmup`` unrecorded).
    ``publication_mode`` sets RMW_FASTRTPS_PUBLICATION_MODE for both processes (None: as inherited,
    rclpy's default ASYNCHRONOUS unless set).

    Returns the round-trip statistics in microseconds, the bound on lockstep steps per second this implies
    (1e6 / median), and the peak RSS of the echo process and of this one, in MiB.
    """
    if n < 1 or warmup < 0 or payload_joints < 0:
        raise ValueError(f"need n >= 1, warmup >= 0, payload_joints >= 0 (got {n}, {warmup}, {payload_joints})")
    # This process's node must discover the echo the same way the echo discovers it.
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if publication_mode is not None:
        previous = os.environ.get(PUBLICATION_MODE_VAR)
        os.environ[PUBLICATION_MODE_VAR] = publication_mode
        try:
            return measure(n, warmup, payload_joints)
        finally:
            if previous is None:
                os.environ.pop(PUBLICATION_MODE_VAR, None)
            else:
                os.environ[PUBLICATION_MODE_VAR] = previous
    names = [f"joint{i + 1}" for i in range(payload_joints)]
    log = tempfile.TemporaryFile()
    proc = _start_echo(log)
    ctx = rclpy.Context()
    executor = node = None
    try:
        rclpy.init(context=ctx)
        node = rclpy.create_node("pingpong_measure", context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        last_pong = [-1]

        def on_pong(msg: JointState) -> None:
            last_pong[0] = conversions.time_ns(msg.header.stamp)

        pub = node.create_publisher(JointState, PING_TOPIC, QOS)
        sub = node.create_subscription(JointState, PONG_TOPIC, on_pong, QOS)

        _wait_for_echo(pub, sub, executor, proc, log)
        round_trips = [t for seq in range(warmup + n)
                       if (t := _round_trip(seq, seq >= warmup, names, pub, executor, last_pong, proc, log)) is not None]

        echo_rss = peak_rss_mb(proc.pid)
        rt = sorted(round_trips)
        median_us = _median(rt) / 1e3
        return {
            "round_trips": len(rt),
            "median_us": median_us,
            "p90_us": _percentile(rt, 90) / 1e3,
            "p99_us": _percentile(rt, 99) / 1e3,
            "max_us": rt[-1] / 1e3,
            "steps_per_s_bound": 1e6 / median_us,
            "echo_peak_rss_mb": echo_rss,
            "self_peak_rss_mb": peak_rss_mb(),
        }
    finally:
        try:
            _stop_echo(proc)
        finally:
            log.close()
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=ctx)


def summary(r: dict) -> str:
    return (f"rclpy ping-pong between two processes: median {r['median_us']:.0f} us, p90 {r['p90_us']:.0f} us, "
            f"p99 {r['p99_us']:.0f} us, max {r['max_us']:.0f} us over {r['round_trips']} round trips "
            f"(bound: {r['steps_per_s_bound']:.0f} steps/s; peak RSS echo {r['echo_peak_rss_mb']:.0f} MiB, "
            f"self {r['self_peak_rss_mb']:.0f} MiB)")


# --- command line --------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m impedance_learning.bench.pingpong",
                                     description="Raw rclpy round trip between two processes.")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("echo", help=f"run the echo node ({PING_TOPIC} -> {PONG_TOPIC}) until SIGINT")
    m = sub.add_parser("measure", help="start an echo process and time sequential round trips to it")
    m.add_argument("--n", type=int, default=2000, help="round trips to record (default 2000)")
    m.add_argument("--warmup", type=int, default=200, help="round trips before recording (default 200)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # Everything from --ros-args on is for rclpy (echo), not for argparse.
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    args = build_parser().parse_args(argv)
    if args.command == "echo":
        return echo_main([sys.argv[0], *ros_args] if ros_args else None)
    try:
        r = measure(n=args.n, warmup=args.warmup)
    except (RuntimeError, TimeoutError, ValueError) as exc:
        print(f"pingpong measure: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        print("pingpong measure: interrupted", file=sys.stderr)
        return 130
    print(summary(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
