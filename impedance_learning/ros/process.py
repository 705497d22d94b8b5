"""A node process's life: :func:`run_node` initialises rclpy, builds the node, spins it until a stop, and
shuts it down; a bad parameter or a refused parameter file ends it with exit code 2.

How it stops: a SIGINT or SIGTERM ends the spin, the node stops publishing, and its reliable publishers
wait (at most :data:`ACK_TIMEOUT_S`) until every matched reader has acknowledged what they sent. Only then
is the node destroyed and the context shut down.

Why not rclpy's own signal handlers: they shut the context down inside the signal, and rcl refuses to wait
for acknowledgments on a publisher whose context is shut down ("publisher's context is invalid"). A
reliable writer resends a sample lost in transport only when the reader asks for it, after the writer's
next heartbeat (100 ms here, config/fastdds_profiles.xml); a writer destroyed before that takes the sample
with it, and the reader then also drops the later samples it holds back for it. CI saw a bag lose the
simulator's last 59 states this way; pausing the recorder for 0.3 s and stopping the cell as it resumed
lost the last 155-241 ms (test_faults.py has that case).

So every node process holds SIGINT and SIGTERM blocked (ros/entry.py blocks them first thing, run_node again)
and :class:`StopSignals` takes them in a thread of its own with ``sigwait``: the first one requests the
stop and wakes the executor, a second one cuts the wait for acknowledgments short. Python-level handlers
do the same for a signal delivered to a thread that had them unblocked (a thread started before they were
blocked, under ``python -m``).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable

from impedance_learning.core.errors import ConfigError
from impedance_learning.executables import NODES
from impedance_learning.ros.entry import HELD_SIGNALS

PARENT_VAR = "IMPEDANCE_CELL_PARENT_PID"  # set by the orchestrator's Supervisor: the pid the node dies with
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_NODE_NAMES = {exe: n.name for exe, n in NODES.items()}  # a node executable's identity: its node's name
ACK_TIMEOUT_S = 1.0  # on a stop, the longest a node waits for its readers' acknowledgments
_ACK_SLICE_S = 0.05  # a second signal cuts the wait short within this long


class StopSignals:
    """SIGINT and SIGTERM, taken as stop requests: ``requested`` after the first, ``hurried`` after the
    second. ``wake`` (thread-safe: the spinning executor's ``wake``) runs after each."""

    def __init__(self, wake: Callable[[], None] = lambda: None):
        self.wake = wake
        self.received: list[int] = []
        self._lock = threading.Lock()

    @property
    def requested(self) -> bool:
        return bool(self.received)

    @property
    def hurried(self) -> bool:
        return len(self.received) > 1

    def hold(self) -> None:
        """Block the signals in the calling thread (threads started later inherit that) and install the
        Python-level fallback handlers: a signal delivered to a thread that started before the block
        (``python -m`` imports the node module, and numpy starts its OpenBLAS threads, before run_node
        runs) is taken, not left to its default action (SIGTERM's kills the process, -15) or to Python's
        KeyboardInterrupt (which could end the start-up before there is a node to finish)."""
        signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
        for sig in HELD_SIGNALS:
            signal.signal(sig, lambda signum, _frame: self.take(signum))

    def start(self) -> None:
        """:meth:`hold`, then start the thread that waits for the held signals."""
        self.hold()
        threading.Thread(target=self._watch, name="stop-signals", daemon=True).start()

    def take(self, signum: int) -> None:
        with self._lock:
            self.received.append(signum)
        try:
            self.wake()
        except Exception:  # noqa: BLE001 - the executor is already gone: nothing left to wake
            pass

    def _watch(self) -> None:
        while True:
            self.take(signal.sigwait(HELD_SIGNALS))


def stop_with_parent(env=None) -> str:
    """No orphans: a node the orchestrator started (its pid in ``PARENT_VAR``) asks the kernel for a SIGTERM
    when that process dies, by any means, SIGKILL included (``prctl(PR_SET_PDEATHSIG)``); the SIGTERM is a
    stop like any other (the bag is finished). If the orchestrator is already gone (it died while this
    process started), the SIGTERM is sent now. A node started otherwise (``ros2 run``) is left as it is.
    Returns what was done, for the log: "", "armed" or "parent gone"."""
    import ctypes
    import os

    value = (os.environ if env is None else env).get(PARENT_VAR, "")
    if not value.isdigit():
        return ""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG)")
    if os.getppid() != int(value):  # reparented: the orchestrator died before the request
        os.kill(os.getpid(), signal.SIGTERM)
        return "parent gone"
    return "armed"


def wait_for_acknowledgments(publishers: Iterable, timeout_s: float = ACK_TIMEOUT_S,
                             cut_short: Callable[[], bool] = lambda: False) -> list[str]:
    """Wait until every reliable publisher's matched readers have acknowledged all it sent, at most
    ``timeout_s`` in all; returns the topics still unacknowledged (a reader killed without leaving is
    counted until its lease expires). A publisher of a shut-down context has nothing left to wait for."""
    from rclpy.duration import Duration
    from rclpy.exceptions import InvalidHandle
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.qos import ReliabilityPolicy

    deadline = time.monotonic() + timeout_s
    late = []
    for pub in publishers:
        if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
            continue
        while True:
            left = max(0.0, min(_ACK_SLICE_S, deadline - time.monotonic()))
            try:
                if pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    break
            except (_rclpy.RCLError, InvalidHandle):
                break
            if time.monotonic() >= deadline or cut_short():
                late.append(pub.topic_name)
                break
    return late


def finish(node, stop: StopSignals | None = None, timeout_s: float = ACK_TIMEOUT_S) -> list[str]:
    """Before ``node.destroy_node()``: the node's step loops stop (nothing publishes any more: the executor
    has stopped spinning), then its publishers wait for their readers' acknowledgments, cut short by a
    second signal. Returns and logs the topics left unacknowledged."""
    from impedance_learning.ros.fastpath import loops_of

    for loop in loops_of(node):
        loop.stop()
    if not node.context.ok():  # an external shutdown: rcl can no longer wait
        return []
    started = time.monotonic()
    late = wait_for_acknowledgments(node.publishers, timeout_s, lambda: stop is not None and stop.hurried)
    if late:
        node.get_logger().warning(f"stopping: not acknowledged after {time.monotonic() - started:.2f} s on "
                                  f"{', '.join(late)} (a reader that died without leaving, or a second signal)")
    return late


def spin(node, stop: StopSignals) -> None:
    """Spin ``node`` until a stop signal (``stop``) or an external shutdown, with
    :class:`impedance_learning.ros.executor.StepExecutor`, a single-threaded executor that keeps its wait
    set between wake-ups (rclpy's SingleThreadedExecutor costs several times more CPU per message;
    executor.py has the figures). The context stays valid after a stop signal: the caller finishes the
    node (:func:`finish`)."""
    import gc

    from impedance_learning.ros.executor import StepExecutor

    executor = StepExecutor(context=node.context)
    executor.add_node(node)
    # what start-up built (modules, the node, its networks: about 37 000 objects) is never traversed again by
    # the cyclic garbage collector: a full collection of it took 7 ms here, seven 1 ms steps. (No
    # gc.collect() first: with a stop pending, collecting here made 3 of 30 such starts end in a segfault.)
    gc.freeze()
    stop.wake = executor.wake
    # entry.py held SIGINT and SIGTERM back while the modules imported, and they stayed held while the node
    # was built: taken from here on, a stop that came meanwhile ends the spin at once
    stop.start()
    try:
        while not stop.requested:
            executor.spin_once()
    finally:
        executor.shutdown(timeout_sec=0.0)
        gc.unfreeze()  # the node's end and the interpreter's exit may collect them again, as without the freeze


def run_node(factory, name: str, args=None) -> int:
    """The life of a node process, as ros2/demos do it on Jazzy: init, build, spin until Ctrl-C or an
    external shutdown, destroy, try_shutdown. A ConfigError at start-up (a bad parameter or scenario), or
    arguments rcl refuses (a missing or malformed parameter file), print one line and return 2; a clean
    stop returns 0, also one that came while the node started (entry.py holds the signals back until the
    spin takes them). After a stop signal the node's publishers are acknowledged before it is destroyed."""
    import os
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.signals import SignalHandlerOptions

    from impedance_learning.ros.dds import prefer_cell_dds_settings, prefer_secure_settings
    from impedance_learning.ros.profiling import PROFILE_VAR

    prefer_cell_dds_settings()  # before rclpy.init, which reads them (dds.py)
    try:  # secure mode, if the environment names a key directory (ros/secure.py)
        prefer_secure_settings(_NODE_NAMES.get(name, name))
    except ConfigError as exc:
        print(f"{name}: secure mode: {exc}", file=sys.stderr)
        return 2
    # the stop signals are taken by a thread of this module, not by rclpy's handlers, which would shut the
    # context down before the node's publishers are acknowledged; held back until the spin takes them
    # (entry.py did it already, ``python -m`` did not), so every thread started from here on inherits that
    stop = StopSignals()
    stop.hold()  # also what an older thread receives (python -m) is a stop request from here on
    stop_with_parent()  # (a SIGTERM it sends is held back like the rest, and taken by the spin)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # RCLError: a bad --ros-args (a missing or malformed --params-file, a bad -p)
        print(f"{name}: cannot start: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}",
              file=sys.stderr)
        return 2
    node = None
    code = 0
    profile_dir = os.environ.get(PROFILE_VAR)
    profiler = None
    if profile_dir:  # where every thread of the node spends its time (docs/performance.md)
        from impedance_learning.ros.profiling import SamplingProfiler

        profiler = SamplingProfiler()
        profiler.start()
    try:
        node = factory()
        spin(node, stop)
    except ConfigError as exc:
        print(f"{name}: bad parameter or scenario: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
        # an external shutdown (rclpy.shutdown from another thread) came under a call in progress: a stop
    finally:
        if node is not None:
            finish(node, stop)  # the loops stop publishing; what they sent is acknowledged
            node.destroy_node()
            rclpy.logging.get_logger(name).info("shut down cleanly")  # not via the node: its context may be gone
        rclpy.try_shutdown()
        if profiler is not None:
            os.makedirs(profile_dir, exist_ok=True)
            profiler.dump(os.path.join(profile_dir, f"{name}.txt"))
    return code
