"""A single-threaded executor that keeps its wait set between wake-ups.

rclpy's ``SingleThreadedExecutor`` rebuilds its wait set from every entity of its nodes on each wake-up
(entering every handle, summing entity counts, adding every QoS event handler), wraps each callback in a
Task and triggers its own guard condition twice per callback, which wakes it once more. Measured here on
a node with ``use_sim_time`` and nothing else to do, each ``/clock`` message at 1 kHz cost 390 us of CPU
(630 us with 8 more publishers), so three sim-time nodes spent more than a core on time alone
(docs/method.md, "Speed"). :class:`StepExecutor` does the same work with a wait set that is rebuilt
only when an entity is added or removed, and runs the callbacks directly:

* subscriptions: every waiting message is taken and passed to the callback;
* timers (``call_timer`` first, as rclpy does), services (request taken, response sent), clients
  (the pending future gets its result; its done callbacks run at once), guard conditions;
* waitables (the QoS event handlers of publishers and subscriptions) are checked every
  ``waitable_period_s`` rather than on every wake-up: an incompatible-QoS warning comes at most that late.

Callbacks must be plain functions (coroutine callbacks are run to completion and may not await
futures). Exceptions of callbacks propagate out of ``spin``, as with rclpy's executors. Entities whose
callback group refuses execution (:mod:`impedance_learning.fastpath`) are left alone.
"""

from __future__ import annotations

import inspect
import time
from contextlib import ExitStack

from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.utilities import timeout_sec_to_nsec


def _run(result) -> None:
    """Finish a coroutine callback's result, if it is one."""
    if inspect.iscoroutine(result):
        try:
            while True:
                result.send(None)
        except StopIteration:
            pass


class StepExecutor(Executor):
    def __init__(self, *, context=None, waitable_period_s: float = 0.1):
        super().__init__(context=context)
        self._sigint = SignalHandlerGuardCondition(self._context)
        self._dirty = True
        self._wait_set = None
        self._waitable_set = None
        self._entities: tuple = ((), (), (), (), (), ())
        self._waitable_period_ns = int(waitable_period_s * 1e9)
        self._next_waitables_ns = 0
        self.wakes = 0

    def wake(self) -> None:
        self._dirty = True
        super().wake()

    def add_node(self, node) -> bool:
        self._dirty = True
        return super().add_node(node)

    def remove_node(self, node) -> None:
        self._dirty = True
        super().remove_node(node)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        ok = super().shutdown(timeout_sec)
        try:
            self._sigint.destroy()
        except Exception:  # already gone with the context
            pass
        return ok

    # -- wait set -------------------------------------------------------------------------------------
    def _rebuild(self) -> None:
        subs, timers, clients, services, guards, waitables = [], [], [], [], [], []
        for node in self.get_nodes():
            subs += [e for e in node.subscriptions if e.callback_group.can_execute(e)]
            timers += [e for e in node.timers if e.callback_group.can_execute(e)]
            clients += [e for e in node.clients if e.callback_group.can_execute(e)]
            services += [e for e in node.services if e.callback_group.can_execute(e)]
            guards += [e for e in node.guards if e.callback_group.can_execute(e)]
            waitables += [e for e in node.waitables if e.callback_group.can_execute(e)]
        self._entities = (subs, timers, clients, services, guards, waitables)
        self._wait_set = _rclpy.WaitSet(len(subs), len(guards) + 2, len(timers), len(clients), len(services), 0,
                                        self._context.handle)
        counts = None
        for w in waitables:
            n = w.get_num_entities()
            counts = n if counts is None else counts + n
        self._waitable_set = None
        if counts is not None:
            self._waitable_set = _rclpy.WaitSet(counts.num_subscriptions, counts.num_guard_conditions,
                                                counts.num_timers, counts.num_clients, counts.num_services,
                                                counts.num_events, self._context.handle)
        self._dirty = False

    def spin_once(self, timeout_sec: float | None = None) -> None:
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        if self._dirty:
            self._rebuild()
        subs, timers, clients, services, guards, waitables = self._entities
        ws = self._wait_set
        timeout_ns = timeout_sec_to_nsec(timeout_sec)
        # Every handle is held while it is in the wait set, as rclpy's executors do: an entity destroyed
        # meanwhile (or the executor's guard conditions, by shutdown from another thread) is then freed
        # only after the wait, never under it.
        with ExitStack() as held:
            try:
                for e in (*subs, *timers, *clients, *services, *guards, self._guard, self._sigint):
                    held.enter_context(e.handle)
                held.enter_context(self._context.handle)
            except InvalidHandle:  # something was destroyed: rebuild on the next call
                self._dirty = True
                return
            ws.clear_entities()
            for e in subs:
                ws.add_subscription(e.handle)
            for e in timers:
                ws.add_timer(e.handle)
            for e in clients:
                ws.add_client(e.handle)
            for e in services:
                ws.add_service(e.handle)
            for e in guards:
                ws.add_guard_condition(e.handle)
            ws.add_guard_condition(self._guard.handle)
            ws.add_guard_condition(self._sigint.handle)
            if self._waitable_set is not None:
                now = time.monotonic_ns()
                if now >= self._next_waitables_ns:
                    self._poll_waitables(waitables)
                    self._next_waitables_ns = now + self._waitable_period_ns
                wait_ns = self._next_waitables_ns - now
                timeout_ns = wait_ns if timeout_ns < 0 else min(timeout_ns, wait_ns)
            ws.wait(timeout_ns)
            self.wakes += 1
            if self._is_shutdown:  # shutdown() from another thread: spin() ends quietly, as rclpy's does
                return
            if not self._context.ok():
                raise ExternalShutdownException()
            self._dispatch(ws, subs, timers, clients, services, guards)

    def _dispatch(self, ws, subs, timers, clients, services, guards) -> None:
        ready = ws.get_ready_entities("timer")
        for tmr in timers:
            if tmr.handle.pointer in ready and tmr.handle.is_timer_ready():
                tmr.handle.call_timer()
                _run(tmr.callback())
        ready = ws.get_ready_entities("subscription")
        for sub in subs:
            if sub.handle.pointer in ready:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    if sub._callback_type is sub.CallbackType.MessageOnly:
                        _run(sub.callback(taken[0]))
                    else:
                        _run(sub.callback(*taken))
        ready = ws.get_ready_entities("client")
        for client in clients:
            if client.handle.pointer in ready:
                header, response = client.handle.take_response(client.srv_type.Response)
                if header is not None:
                    try:
                        future = client.get_pending_request(header.request_id.sequence_number)
                    except KeyError:  # the request was cancelled
                        continue
                    future.set_result(response)
        ready = ws.get_ready_entities("service")
        for srv in services:
            if srv.handle.pointer in ready:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is not None:
                    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        ready = ws.get_ready_entities("guard_condition")
        for gc in guards:
            if gc.handle.pointer in ready and gc.callback is not None:
                _run(gc.callback())
        if self._tasks:  # tasks someone created with create_task: run what is runnable
            with self._tasks_lock:
                tasks, self._tasks = list(self._tasks), []
            for task, _, _ in tasks:
                if not task.done():
                    task()
                if not task.done():
                    with self._tasks_lock:
                        self._tasks.append((task, None, None))

    def _poll_waitables(self, waitables) -> None:
        ws = self._waitable_set
        ws.clear_entities()
        for w in waitables:
            w.add_to_wait_set(ws)
        ws.wait(0)
        for w in waitables:
            if w.is_ready(ws):
                _run(w.execute(w.take_data()))
