"""The 1 kHz loop's subscriptions, served by one thread with a fixed wait set instead of the executor.

rclpy's executors rebuild their wait set from every entity of the node (parameter services, QoS event
handlers of every publisher and subscription, timers) on each wake-up, which costs a few hundred
microseconds of Python per message on this machine, more than the whole step budget allows for a
simulator <-> controller exchange at 1 kHz. A :class:`FastPath` takes the few subscriptions of the step
loop out of the executor (their callback group never lets the executor run them) and waits on them in a
thread of its own with one wait set built once, the way ``rclpy.wait_for_message`` does. Measured with a
ping-pong between two processes here: 240 us median round trip with the fixed wait set, 540-850 us with
``SingleThreadedExecutor.spin_once`` (docs/method.md, "Speed of the node graph").

``/clock``: with ``use_sim_time``, rclpy's TimeSource subscription is moved into this thread too, and
polled rather than waited on: at every wake-up caused by the loop's own topics (``clock_poll_s`` = 0), or
at most every ``clock_poll_s`` (controller, learner and env_id: 10 ms). The node's sim time is then at
most that old; no thread wakes up for /clock alone.

Fast DDS's own threads (``dds.shm.*`` receive, ``dds.ev.*`` events, ``dds.udp.*``): a sample for the loop
arrives on one of them, which then wakes the loop. Under the default policy every arriving sample preempts
whatever runs on that CPU, so three samples published one after the other cost the publisher and the loop
a context switch each. :func:`batch_dds_threads` puts them under ``SCHED_BATCH``, which on Linux never
preempts on wake-up: a receive thread runs when the current thread blocks or its slice ends, and then takes
every sample that arrived meanwhile (simulator and controller, parameter ``dds_sched_batch``;
docs/method.md, "Speed of the node graph").

Real-time priority (parameter ``loop_priority``, simulator and controller): the loop thread and the
process's Fast DDS threads run under ``SCHED_FIFO`` at that one priority, as ros2_control runs its control
loop. No other program's thread (the learners, the recorder, anything else on the machine) then delays a
step, and among a process's own FIFO threads none preempts another: a receive thread woken while the loop
runs waits until the loop blocks, as under ``SCHED_BATCH``, so the FIFO policy replaces the batch one.
(Between processes the orchestrator gives the simulator one priority more than the controller, so the
emulated arm's steps preempt the controller: cell/orchestrator.py ``loop_priority_for``.) The
Fast DDS threads must share the loop's priority: under ``SCHED_BATCH`` beside FIFO loops they waited for
every loop to block, and the answers came late (docs/method.md). It needs permission (root, CAP_SYS_NICE
or an ``rtprio`` limit, ``ulimit -r``); without it the node logs a warning and keeps the default policy.

Everything else of the node (parameters, services, timers, ``/clock`` of ``use_sim_time``) stays with the
ordinary executor in the main thread. Callbacks of both threads that touch the node's state take
:attr:`FastPath.lock`. The subscriptions are ordinary rclpy subscriptions: the graph, ``ros2 topic info``
and QoS matching see them as usual.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import weakref
from contextlib import ExitStack
from typing import Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from impedance_learning.ros.diagnostics import ThrottledLog
from impedance_learning.ros.profiling import PROFILE_VAR

# While the executor thread runs Python (a /clock callback, a service), the loop thread waits for the GIL
# for up to this long; CPython's default of 5 ms would stall a 1 ms loop.
SWITCH_INTERVAL_S = 0.0002
IDLE_WAKE_NS = 50_000_000  # wake this often without messages, to notice a shutdown


DDS_THREAD_PREFIX = "dds."  # Fast DDS names its threads dds.shm.<port>, dds.ev.<id>, dds.udp.<port>, ...


def batch_dds_threads() -> int:
    """Put this process's Fast DDS threads (named ``dds.*``) under SCHED_BATCH (no wake-up preemption);
    returns how many were changed. Threads of other names keep their policy. Raises OSError where the
    policy cannot be set (not Linux, or not permitted)."""
    if not hasattr(os, "SCHED_BATCH"):
        raise OSError("SCHED_BATCH is Linux's")
    return _set_dds_policy(os.SCHED_BATCH, 0)


def fifo_dds_threads(priority: int) -> int:
    """Put this process's Fast DDS threads under SCHED_FIFO at ``priority`` (1-99); returns how many were
    changed. Raises OSError where that is not permitted (no CAP_SYS_NICE, ``ulimit -r`` below it)."""
    if not hasattr(os, "SCHED_FIFO"):
        raise OSError("SCHED_FIFO is POSIX's, not this platform's")
    return _set_dds_policy(os.SCHED_FIFO, priority)


def _set_dds_policy(policy: int, priority: int) -> int:
    changed = 0
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                name = f.read().strip()
            if name.startswith(DDS_THREAD_PREFIX):
                os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
                changed += 1
        except (FileNotFoundError, ProcessLookupError):  # the thread ended meanwhile
            continue
    return changed


def fifo_this_thread(priority: int) -> None:
    """Run the calling thread under SCHED_FIFO at ``priority`` (Linux: pid 0 is the calling thread).
    Raises OSError where that is not permitted."""
    if not hasattr(os, "SCHED_FIFO"):
        raise OSError("SCHED_FIFO is POSIX's, not this platform's")
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


class _LoopOnly(CallbackGroup):
    """A callback group the executor never runs: its entities belong to the FastPath thread."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


# node -> its FastPath loops, held weakly both ways (a loop refers to its node: strong values would keep
# every node alive)
_LOOPS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def loops_of(node) -> list[FastPath]:
    """The FastPath loops made for ``node`` (stopping.finish stops them before the wait for acknowledgments)."""
    return list(_LOOPS.get(node, ()))


class FastPath:
    """Subscriptions of the step loop, waited on and dispatched by a dedicated thread.

    ``on_idle(now_ns) -> timeout_ns`` (optional) runs after every wake-up and returns how long the next
    wait may last; the simulator's real-time mode uses it to step on its wall-clock deadlines, the
    controller's to answer only the newest state. With ``drain``, a wake-up takes every message queued on
    a ready subscription before ``on_idle`` runs. A ``rationed`` subscription's messages are taken after
    ``on_idle``, in the time :meth:`new_step` grants (the real-time controller's weights: nothing on them
    comes between a state and its answer, and what they cost per step is bounded by that time).
    """

    def __init__(self, node, clock_poll_s: float = 0.0, drain: bool = False, batch_dds: bool = False,
                 priority: int = 0):
        self.node = node
        self.batch_dds = batch_dds  # start() puts the process's Fast DDS threads under SCHED_BATCH
        self.dds_threads_batched = 0
        self.priority = priority  # > 0: the loop thread and the Fast DDS threads under SCHED_FIFO at it
        self._fifo = priority > 0  # still to be applied (start() clears it if the kernel refuses)
        self.dds_threads_fifo = 0
        self.loop_policy = "SCHED_OTHER"  # what the loop thread got (diagnostics)
        self.clock_poll_ns = int(clock_poll_s * 1e9)
        self.group = _LoopOnly()
        self.lock = threading.RLock()
        self._subs: list = []
        self._passive: list = []
        self._rationed: list = []
        self._armed: set = set()  # the rationed subscriptions (by id) that may give messages
        self._ration_until_ns = 0  # until when (monotonic) they may, after the first message each
        self._publishers: list = []
        self._stop = False
        self._thread: threading.Thread | None = None
        self._wake = GuardCondition(None, None, context=node.context)
        self.on_idle: Callable[[int], int] | None = None
        self.errors = 0
        self._log = ThrottledLog(node.get_logger())
        self.adopt_clock = True
        self._clock_sub = None
        self._dirty = False
        self.drain = drain  # take every queued message of a ready subscription, not one per wake-up
        _LOOPS.setdefault(node, weakref.WeakSet()).add(self)

    def create_subscription(self, msg_type, topic: str, callback, qos, raw: bool = False, passive: bool = False,
                            with_info: bool = False, rationed: bool = False):
        """A subscription of this loop; with ``raw`` the callback gets the CDR bytes (wire.py parses),
        with ``with_info`` also the message info (a dict: ``received_timestamp`` [ns, system clock], ...).

        A ``passive`` subscription is not waited on: whatever it holds is taken at every wake-up, before
        the subscriptions that caused it. The controller reads ``/ft_sensor/wrench`` this way: the
        simulator publishes it just before ``/joint_states``, and one wake-up per step serves both (a
        wake-up costs tens of microseconds of Python here). The real-time simulator reads
        ``/joint_commands`` this way: it wakes on its deadlines only. A ``rationed`` one gives its messages
        after ``on_idle``, one at least per :meth:`new_step` and more while its time lasts; then it is not
        waited on until the next :meth:`new_step`, and what arrives meanwhile waits in its reader queue (the
        QoS depth keeps the newest)."""
        sub = self.node.create_subscription(msg_type, topic, callback, qos, callback_group=self.group, raw=raw)
        sub._fastpath_info = with_info
        (self._passive if passive else self._rationed if rationed else self._subs).append(sub)
        if rationed:
            self._armed.add(id(sub))
        self._dirty = True  # a running loop rebuilds its wait set on its next wake-up
        if self._thread is not None:
            self._wake.trigger()
        return sub

    def new_step(self, until_ns: int = 0) -> None:
        """The rationed subscriptions may give messages again (in the loop's thread, after an answer): one
        each at least, then, taking them in turn, more until ``until_ns`` (time.monotonic_ns)."""
        self._armed.update(id(sub) for sub in self._rationed)
        self._ration_until_ns = until_ns

    def raw_publisher(self, pub) -> Callable[[bytes], None]:
        """A function publishing CDR bytes on ``pub`` without rclpy's per-call Python (``Publisher.publish``
        enters the handle and checks the type on every call: 13 us of the 66-80 us a publish costs in a 1 kHz
        loop here). The loop thread holds the publisher's handle while it runs, as it holds its
        subscriptions', so the publisher cannot be destroyed under a call; create it before :meth:`start`.
        With an rclpy that has no ``publish_raw``, this is ``pub.publish``."""
        publish_raw = getattr(getattr(pub, "_Publisher__publisher", None), "publish_raw", None)
        if publish_raw is None:
            return pub.publish
        self._publishers.append(pub)
        return publish_raw

    def create_polled_subscription(self, msg_type, topic: str, qos, raw: bool = False):
        """A subscription that neither this loop nor the executor takes: its owner takes the newest message
        when it needs one (:func:`take_newest`), so no thread wakes up for it. The simulator reads the
        controller's 100 Hz references this way for its 10 Hz markers."""
        return self.node.create_subscription(msg_type, topic, _never_called, qos, callback_group=self.group, raw=raw)

    def start(self) -> None:
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        log = self.node.get_logger()
        if self._fifo:  # Fast DDS starts its threads with the node's participant: they all exist now
            try:
                self.dds_threads_fifo = fifo_dds_threads(self.priority)
            except OSError as exc:
                log.warning(f"loop_priority: cannot put the Fast DDS threads under SCHED_FIFO {self.priority} "
                            f"({exc}); they keep their policy")
                self._fifo = False  # the loop thread does not try either
        if self.batch_dds and not self._fifo:  # (FIFO threads of one priority do not preempt one another)
            try:
                self.dds_threads_batched = batch_dds_threads()
            except OSError as exc:
                log.warning(f"dds_sched_batch: cannot set SCHED_BATCH ({exc}); Fast DDS threads keep their policy")
            else:
                if self.dds_threads_batched:
                    log.info(f"dds_sched_batch: {self.dds_threads_batched} Fast DDS threads under SCHED_BATCH")
                else:
                    log.info("dds_sched_batch: no Fast DDS threads (dds.*) in this process (another RMW?)")
        self._thread = threading.Thread(target=self._run, name=f"{self.node.get_name()}-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop = True
        try:
            self._wake.trigger()
        except Exception:  # the context is already gone: the thread notices on its next wake-up
            pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        _name_os_thread(f"{self.node.get_name()[:10]}-loop")  # top -H, /proc/<pid>/task/<tid>/comm
        if self._fifo:
            try:
                fifo_this_thread(self.priority)
                self.loop_policy = f"SCHED_FIFO {self.priority}"
                self.node.get_logger().info(f"loop_priority: the step loop and {self.dds_threads_fifo} Fast DDS "
                                            f"threads under SCHED_FIFO {self.priority}")
            except OSError as exc:
                self.node.get_logger().warning(f"loop_priority: cannot run the step loop under SCHED_FIFO "
                                               f"{self.priority} ({exc}); it keeps the default policy")
        profile_dir = os.environ.get(PROFILE_VAR)
        if not profile_dir:
            return self._loop()
        import cProfile

        profiler = cProfile.Profile()
        profiler.enable()
        try:
            self._loop()
        finally:
            profiler.disable()
            os.makedirs(profile_dir, exist_ok=True)
            profiler.dump_stats(os.path.join(profile_dir, f"{self.node.get_name()}-loop.prof"))

    def _loop(self) -> None:
        with ExitStack() as held, ExitStack() as publishers:
            for pub in self._publishers:
                publishers.enter_context(pub.handle)
            self._loop_holding(held)

    def _loop_holding(self, held: ExitStack) -> None:
        """The loop. The handles of the waited-on entities are entered once per wait-set build and held
        until the next build (they must stay valid under the wait, see executor.py): entering them on every
        wake-up cost more than the wait itself."""
        context = self.node.context
        wait_set = None
        subs: list = []
        passive: list = []
        timeout_ns = IDLE_WAKE_NS
        next_clock_ns = 0
        while not self._stop and context.ok():
            try:
                if self.adopt_clock and self._adopt_clock():
                    wait_set = None
                if wait_set is None or self._dirty:
                    self._dirty = False
                    held.close()
                    wait_set = None
                    self._subs = [s for s in self._subs if _valid(s)]
                    self._passive = [s for s in self._passive if _valid(s)]
                    self._rationed = [s for s in self._rationed if _valid(s)]
                    if self._clock_sub is not None and not _valid(self._clock_sub):
                        self._clock_sub = None
                    subs, passive, rationed = list(self._subs), list(self._passive), list(self._rationed)
                    for sub in subs + rationed:
                        held.enter_context(sub.handle)
                    held.enter_context(self._wake.handle)
                    wait_set = _rclpy.WaitSet(len(subs) + len(rationed), 1, 0, 0, 0, 0, context.handle)
                clock = self._clock_sub
                if clock is not None:  # /clock is polled, not waited on (see the class docstring)
                    now = time.monotonic_ns()
                    if now >= next_clock_ns:
                        self._take(clock)
                        next_clock_ns = now + self.clock_poll_ns
                    if self.clock_poll_ns:  # else: on every wake-up, which the loop's own topics cause
                        timeout_ns = min(timeout_ns, max(0, next_clock_ns - now))
                wait_set.clear_entities()
                for sub in subs:
                    wait_set.add_subscription(sub.handle)
                waited = [sub for sub in rationed if id(sub) in self._armed]
                for sub in waited:
                    wait_set.add_subscription(sub.handle)
                wait_set.add_guard_condition(self._wake.handle)
                wait_set.wait(timeout_ns)
                for sub in passive:
                    while self._take(sub):
                        pass
                ready = wait_set.get_ready_entities("subscription")
                for sub in subs:
                    if sub.handle.pointer in ready:
                        while self._take(sub) and self.drain:
                            pass
                timeout_ns = IDLE_WAKE_NS
                if self.on_idle is not None:
                    with self.lock:
                        timeout_ns = self.on_idle(time.monotonic_ns())
                if waited:
                    self._take_rationed([s for s in waited if s.handle.pointer in ready])
            except InvalidHandle:  # a subscription was destroyed (use_sim_time switched off): rebuild
                wait_set = None
            except Exception as exc:  # noqa: BLE001 - shutdown races end the loop; anything else is logged
                if self._stop or not context.ok():
                    return
                self.errors += 1
                self._log("error", "step loop", f"step loop: {type(exc).__name__}: {exc}")

    def _take_rationed(self, ready: list) -> None:
        """After on_idle: one message of each ready rationed subscription, then more in turn while the time
        new_step granted lasts; then none is waited on until the next new_step."""
        ready = [s for s in ready if id(s) in self._armed]
        self._armed.difference_update(id(s) for s in ready)  # (the others stay waited on)
        while ready:  # a round: one message of each that still has one
            ready = [s for s in ready if self._take(s)]
            if time.monotonic_ns() >= self._ration_until_ns:
                break

    def take_remaining(self) -> int:
        """After :meth:`stop`: hand every message still queued on the loop's subscriptions to its callback
        (a recorder finishing its bag); returns how many there were."""
        taken = 0
        for sub in [s for s in self._passive + self._subs + self._rationed if _valid(s)]:
            while self._take(sub):
                taken += 1
        return taken

    def _take(self, sub) -> bool:
        taken = sub.handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            return False
        with self.lock:
            if getattr(sub, "_fastpath_info", False):  # (the adopted /clock subscription has none)
                sub.callback(taken[0], taken[1])
            else:
                sub.callback(taken[0])
        return True

    def _adopt_clock(self) -> bool:
        """Move the node's /clock subscription (rclpy's TimeSource, present with use_sim_time) into this
        loop; True if the set of subscriptions changed. Every message arriving on the loop's topics is then
        handled by one thread, and the executor thread stays idle (no GIL hand-over per /clock message)."""
        time_source = getattr(self.node, "_time_source", None)
        sub = getattr(time_source, "_clock_sub", None)
        if sub is None or sub is self._clock_sub:
            return False
        self._clock_sub = sub
        sub.callback_group = self.group
        self.group.add_entity(sub)
        self.node._wake_executor()  # the executor drops it from its wait set
        return True


def _name_os_thread(name: str) -> None:
    """Give the calling thread an OS name (at most 15 bytes; Linux only, elsewhere nothing happens)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        libc.prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass


def take_newest(sub):
    """The newest message queued on ``sub`` (older ones are dropped), or None if there is none."""
    newest = None
    while True:
        taken = sub.handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            return newest
        newest = taken[0]


def _never_called(msg) -> None:
    raise AssertionError("a polled subscription is never dispatched")


def _valid(sub) -> bool:
    try:
        sub.handle.pointer
        return True
    except InvalidHandle:
        return False
