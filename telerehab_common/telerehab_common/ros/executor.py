"""Executors of every telerehab process: one factory, the choice a ROS parameter.

``make_executor(kind, context)`` gives one of
  * ``waitset`` (default): :class:`WaitSetExecutor`, a single-threaded loop over one rcl
    wait set per process, rebuilt only when an entity is added or destroyed;
  * ``single``: rclpy's SingleThreadedExecutor;
  * ``events``: rclpy.experimental.EventsExecutor (experimental upstream; see
    docs/design.md "Executors").

Why our own loop: rclpy's SingleThreadedExecutor rebuilds its wait set for every callback
it runs (it gathers every entity of every node into Python lists, enters each handle,
allocates a new rcl wait set and a timeout timer, and wraps each callback in a Task), which
measured as the largest cost of a lockstep sample (docs/results.md "Executors").
:class:`WaitSetExecutor` keeps the rclpy Executor's interface (add_node, wake, create_task,
shutdown, spin_once, spin_until_future_complete) and its guarantees: an exception raised in
a callback (NodeExit) leaves spin_once; Ctrl-C or rclpy.shutdown() ends it with
ExternalShutdownException; timers, subscriptions, services, clients, guard conditions,
waitables (QoS events) and tasks run in the calling thread. It runs every entity that is
ready after one wait, timers first, then subscriptions (every message waiting, up to DRAIN,
in order), then guard conditions and clients. Services (each node's parameter and type
description services) and waitables (QoS events) are off the loop: they join the wait every
COLD_PERIOD, so `ros2 param` and the graph tools still answer, within 50 ms. With the local
path on, so do the subscriptions that only this process's publishers feed (adding an entity
to the wait set costs ~1 us: a master site waited on 51 entities 3 times per sample, now on
17; a publisher that appears elsewhere is waited on from the next cold wait on).

With ``intra_process`` on (a process set up by telerehab_common.ros.intra.setup_process: a
site container), a publish hands the message to this executor's subscriptions of its topic
directly (:meth:`WaitSetExecutor.publish_local`), run after the callback that published, up
to LOCAL_ROUNDS rounds per wait; DDS carries it only to readers in other processes, and a
loop message that comes over DDS is taken as bytes and decoded by the wire codec. Off
(default), every hop goes through DDS and after the callbacks of a wait the executor takes
from the local subscribers of what they published (:meth:`WaitSetExecutor.wrote`), without
another wait per hop.
Callback groups are not consulted: one thread runs every callback to its end.
"""
from __future__ import annotations

import time
from typing import Optional

from rclpy.executors import (Executor, ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.exceptions import InvalidHandle
from rclpy.logging import get_logger
from rclpy.subscription import Subscription

from ..ratelog import KeyedThrottle
from ..wire import TopicLayout, codec_for
from .intra import WIRE_TOPICS, local_info, queue_for
from .sample_loop import SampleLoop

__all__ = ["EXECUTORS", "DEFAULT_EXECUTOR", "make_executor", "WaitSetExecutor"]

EXECUTORS = ("waitset", "single", "events")
DEFAULT_EXECUTOR = "waitset"
DRAIN = 64        # messages taken from one ready subscription per wait
FOLLOW_ROUNDS = 8   # rounds of local follow-through per wait (see WaitSetExecutor.wrote)
LOCAL_ROUNDS = 32   # rounds of intra-process deliveries per wait (see publish_local)
COLD_PERIOD = 0.05   # [s] services and QoS events are waited on this often
_KINDS_HOT = ("timer", "subscription", "guard_condition", "client")
_KINDS_COLD = _KINDS_HOT + ("service",)


def make_executor(kind: str = DEFAULT_EXECUTOR, context=None,
                  intra_process: bool = False) -> Executor:
    """The executor named ``kind`` (one of EXECUTORS) on ``context`` (None: the default);
    ``intra_process``: the local path of WaitSetExecutor (the other executors have none)."""
    if kind == "waitset":
        return WaitSetExecutor(context=context, intra_process=intra_process)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    raise ValueError(f"executor '{kind}' is not one of {', '.join(EXECUTORS)}")


class _Entities:
    """The entities of the executor's nodes and the rcl wait set sized for them."""

    def __init__(self, executor: "WaitSetExecutor"):
        self.timers, self.subs, self.guards, self.clients, self.services = [], [], [], [], []
        self.waitables = []
        for node in executor.get_nodes():
            self.timers.extend(node.timers)
            self.subs.extend(node.subscriptions)
            self.guards.extend(node.guards)
            self.clients.extend(node.clients)
            self.services.extend(node.services)
            self.waitables.extend(node.waitables)
        self.guards.extend(g for g in (executor._guard, executor._sigint_gc) if g is not None)
        extra = [w.get_num_entities() for w in self.waitables]
        with executor.context.handle:
            self.wait_set = _rclpy.WaitSet(
                len(self.subs) + sum(e.num_subscriptions for e in extra),
                len(self.guards) + sum(e.num_guard_conditions for e in extra),
                len(self.timers) + sum(e.num_timers for e in extra),
                len(self.clients) + sum(e.num_clients for e in extra),
                len(self.services) + sum(e.num_services for e in extra),
                sum(e.num_events for e in extra), executor.context.handle)
        # hot: waited on at every spin; cold: services (parameters, type descriptions) and
        # waitables (QoS events), added every COLD_PERIOD only (adding an entity to the wait
        # set costs ~1 us here, and every node brings ~7 services). With the local path on,
        # a subscription is hot only while a publisher in another process is matched
        # (remote_fed): the others get their messages from publish_local, never from DDS.
        self.remote_only = executor.intra_process
        self.hot_subs = [s.handle for s in self.subs]
        self.hot_sub_entities = list(self.subs)     # the same, as subscriptions
        self.hot = [(self.wait_set.add_subscription, self.hot_subs),
                    (self.wait_set.add_timer, [t.handle for t in self.timers]),
                    (self.wait_set.add_guard_condition, [g.handle for g in self.guards]),
                    (self.wait_set.add_client, [c.handle for c in self.clients])]
        self.cold = [s.handle for s in self.services]
        self.cold_subs: list = []
        # the local path's transient-local publishers (a latched /telerehab/start is
        # published once): asked every cold wait whether a reader elsewhere has come, so
        # a late one still gets what they delivered locally (intra.Outbox.check_remote)
        self.outboxes = [p.outbox for node in executor.get_nodes() for p in node.publishers
                         if getattr(p, "outbox", None) is not None
                         and p.outbox.history is not None]
        self.subs_by_topic: dict[str, list] = {}
        for sub in self.subs:
            self.subs_by_topic.setdefault(sub.topic_name, []).append(sub)
        self.local: dict[tuple, list] = {}      # (topic, type) -> local subscriptions
        self.by_ptr = {kind: {e.handle.pointer: e for e in group} for kind, group in (
            ("timer", self.timers), ("subscription", self.subs), ("guard_condition", self.guards),
            ("client", self.clients), ("service", self.services))}

    def local_subs(self, topic: str, msg_type) -> list:
        """The subscriptions of ``topic`` in ``msg_type`` (those a local publish feeds)."""
        key = (topic, msg_type)
        subs = self.local.get(key)
        if subs is None:
            subs = self.local[key] = [s for s in self.subs_by_topic.get(topic, ())
                                      if s.msg_type is msg_type]
        return subs

    def remote_fed(self) -> None:
        """With the local path on: which subscriptions a publisher in another process feeds
        (the participant ignores the process's own endpoints, so a subscription's matched
        publishers are all elsewhere); those are hot, the rest wait with the cold set. A
        publisher that appears elsewhere is waited on from the next cold wait on; what it
        sent before is taken in that cold wait."""
        hot, cold = [], []
        for s in self.subs:
            (hot if s.get_publisher_count() > 0 else cold).append(s)
        self.hot_subs[:] = [s.handle for s in hot]
        self.hot_sub_entities = hot
        self.cold_subs = [s.handle for s in cold]

    def fill(self, cold: bool) -> None:
        ws = self.wait_set
        ws.clear_entities()
        if cold and self.remote_only:
            self.remote_fed()
        for add, handles in self.hot:
            for h in handles:
                add(h)
        if cold:
            for h in self.cold_subs:
                ws.add_subscription(h)
            for h in self.cold:
                ws.add_service(h)
            for w in self.waitables:
                w.add_to_wait_set(ws)


class WaitSetExecutor(Executor):
    """Single-threaded executor over one cached rcl wait set (see the module docstring)."""

    drains_subscriptions = True   # a ready subscription runs every waiting message (DRAIN)

    def __init__(self, *, context=None, intra_process: bool = False) -> None:
        super().__init__(context=context)
        self._entities: Optional[_Entities] = None
        self._next_cold = 0.0
        self._written: list[str] = []     # topics published by this process since the wait
        self.intra_process = intra_process
        self._queues: dict = {}           # subscription -> deque of (message, time ns)
        self._ready: dict = {}            # subscriptions with local messages, in order
        self._layouts: dict = {}          # subscription -> wire.TopicLayout (DDS takes)
        self.refused: dict[str, int] = {}   # topic -> messages the wire codec refused
        self._refuse_log = KeyedThrottle(get_logger("intra_process").error)
        self.local_deliveries = 0
        self.waits = 0                    # rcl waits (spin_once)
        # a realtime process's loop that owns the clock (a plant registers as clocked)
        self.sample_loop = SampleLoop(self)

    # Anything that changes the entity set comes through wake() (rclpy's nodes call it on
    # every create_*/destroy_*) or add/remove_node: the wait set is rebuilt before the next wait.
    def wake(self) -> None:
        self._entities = None
        super().wake()

    def add_node(self, node) -> bool:
        self._entities = None
        return super().add_node(node)

    def remove_node(self, node) -> None:
        self._entities = None
        super().remove_node(node)

    def shutdown(self, timeout_sec: Optional[float] = None) -> bool:
        self._entities = None
        return super().shutdown(timeout_sec)

    def wrote(self, topic: str) -> None:
        """A publisher of one of this executor's nodes wrote on ``topic`` (endpoints.publisher
        calls this). DDS has delivered the sample to the subscribers in this process by now
        (intra-process delivery happens inside the write), so after the callbacks of a wait
        the executor takes from those subscribers directly, up to FOLLOW_ROUNDS rounds of
        callbacks that publish in turn, instead of one more wait per hop (a wait costs
        ~50 us of CPU here, docs/design.md "Executors"). Correctness does not depend on it:
        whatever is not taken this way makes the next wait return."""
        self._written.append(topic)

    def publish_local(self, pub, msg) -> None:
        """``pub`` (endpoints.publisher) publishes ``msg``: DDS only if a reader is in another
        process (pub.outbox), and the local subscriptions of the topic get it in their
        queues, run after this callback."""
        ents = self._entities
        if ents is None:
            ents = self._entities = self._build()
        subs = ents.local_subs(pub.name, pub.msg_type)
        out = pub.outbox
        out.check_remote(time.monotonic())
        data = out.sent(msg)
        if not subs:
            return
        now_ns = time.time_ns()
        for sub in subs:
            q = self._queues.get(sub)
            if q is None:
                q = self._queues[sub] = queue_for(sub)
            if sub.raw:
                if data is None:
                    data = out.encode(msg)
                q.append((data, now_ns))
            else:
                q.append((msg, now_ns))
            self._ready[sub] = None
        self.local_deliveries += len(subs)

    def local_readers(self, pub) -> int:
        """How many subscriptions of this executor a publish of ``pub`` reaches locally."""
        ents = self._entities
        if ents is None:
            ents = self._entities = self._build()
        return len(ents.local_subs(pub.name, pub.msg_type))

    def waited_topics(self) -> list[str]:
        """The topics of the subscriptions every wait includes (with the local path on, those
        a publisher in another process feeds; the others join the cold wait)."""
        ents = self._entities
        if ents is None:
            return []
        hot = {h.pointer for h in ents.hot_subs}
        return sorted(s.topic_name for s in ents.subs if s.handle.pointer in hot)

    # -- for a loop that owns the clock (sample_loop.SampleLoop) --
    @property
    def next_cold(self) -> float:
        """time.monotonic() of the next wait on services, QoS events and cold subscriptions."""
        return self._next_cold

    def take_remote(self) -> None:
        """Without waiting: every message waiting on the subscriptions a publisher in another
        process feeds (with the local path off: on every subscription), taken and run in
        order (raw takes, decoded by the wire codec where it applies; an empty one costs a
        take), then the deliveries inside the process they cause (:meth:`run_local`)."""
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        ents = self._entities
        if ents is None:
            ents = self._entities = self._build()
        for sub in ents.hot_sub_entities:
            self._run_subscription(sub)
        self._follow(ents)

    def run_local(self) -> None:
        """The deliveries inside the process of what the callbacks since the last wait
        published (the local path's queues, or the DDS follow-through), and the tasks."""
        ents = self._entities
        if ents is None:
            ents = self._entities = self._build()
        self._run_tasks()
        self._follow(ents)

    def spin(self) -> None:
        while self._context.ok() and not self._is_shutdown:
            self.spin_once()

    def spin_until_future_complete(self, future, timeout_sec: Optional[float] = None) -> None:
        future.add_done_callback(lambda _f: self.wake())
        if timeout_sec is None or timeout_sec < 0:
            while self._context.ok() and not future.done() and not self._is_shutdown:
                self.spin_once()
            return
        end = self._clock.now().nanoseconds + int(timeout_sec * 1e9)
        while self._context.ok() and not future.done() and not self._is_shutdown:
            left = end - self._clock.now().nanoseconds
            if left <= 0:
                return
            self.spin_once(left * 1e-9)

    def spin_once_until_future_complete(self, future, timeout_sec=None) -> None:
        future.add_done_callback(lambda _f: self.wake())
        self.spin_once(timeout_sec)

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever) and run everything that is ready."""
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        if self._run_tasks() or self._ready:
            timeout_sec = 0.0
        ents = self._entities
        if ents is None:
            ents = self._entities = self._build()
        now = time.monotonic()
        cold = now >= self._next_cold
        if cold:
            self._next_cold = now + COLD_PERIOD
            if self.intra_process:
                for box in ents.outboxes:
                    if box.history and not box.remote:
                        box.check_remote(now)
        try:
            ents.fill(cold)
        except InvalidHandle:            # destroyed between the wake and this wait
            self._entities = None
            return
        if not cold and (timeout_sec is None or timeout_sec < 0
                         or timeout_sec > self._next_cold - now):
            timeout_sec = max(0.0, self._next_cold - now)   # a service waits COLD_PERIOD at most
        timeout_ns = -1 if timeout_sec is None or timeout_sec < 0 else int(timeout_sec * 1e9)
        self.waits += 1
        ents.wait_set.wait(timeout_ns)
        if self._is_shutdown:
            raise ShutdownException()
        if not self._context.ok():
            raise ExternalShutdownException()
        self._dispatch(ents, cold)
        self._follow(ents)

    def _follow(self, ents: _Entities) -> None:
        """The local subscribers of what the callbacks just published: the intra-process
        queues (:meth:`publish_local`), then the DDS follow-through (:meth:`wrote`)."""
        for _ in range(LOCAL_ROUNDS):
            if not self._ready:
                break
            ready, self._ready = list(self._ready), {}
            for i, sub in enumerate(ready):
                try:
                    self._run_local(sub)
                except BaseException:
                    # what was not run yet stays ready, ahead of what the callback queued
                    self._ready = {**dict.fromkeys(ready[i:]), **self._ready}
                    raise
        for _ in range(FOLLOW_ROUNDS):
            if not self._written or self._entities is not ents:   # none, or entities changed
                break
            topics, self._written = self._written, []
            seen = set()
            for topic in topics:
                for sub in ents.subs_by_topic.get(topic, ()):
                    if sub not in seen:
                        seen.add(sub)
                        self._run_subscription(sub)
        self._written.clear()

    def _run_local(self, sub) -> None:
        """Every message the local path queued for ``sub``, in publish order."""
        q = self._queues.get(sub)
        if not q:
            return
        callback = sub.callback
        whole = sub._callback_type is not Subscription.CallbackType.MessageOnly
        while q:
            msg, t_ns = q.popleft()
            if whole:
                callback(msg, local_info(t_ns))
            else:
                callback(msg)

    def _build(self) -> _Entities:
        with self._nodes_lock:
            ents = _Entities(self)
        present = set(ents.subs)
        for table in (self._queues, self._layouts):
            for sub in [s for s in table if s not in present]:
                del table[sub]
        self._ready = {s: None for s in self._ready if s in present}
        return ents

    def _dispatch(self, ents: _Entities, cold: bool) -> None:
        ws = ents.wait_set
        ready_waitables = [w for w in ents.waitables if w.is_ready(ws)] if cold else ()
        for kind in (_KINDS_COLD if cold else _KINDS_HOT):
            ready = ws.get_ready_entities(kind)
            if not ready:
                continue
            table, run = ents.by_ptr[kind], _RUNNERS[kind]
            for ptr in ready:
                entity = table.get(ptr)
                if entity is not None:
                    run(self, entity)
        for w in ready_waitables:
            self.create_task(w.execute(w.take_data()))   # rare (QoS events): next spin

    # -- one callback each; an exception leaves spin_once, as with rclpy's executors --
    def _run_timer(self, tmr) -> None:
        try:
            with tmr.handle:
                if not tmr.handle.is_timer_ready():     # cancelled since the wait
                    return
                tmr.handle.call_timer()
        except InvalidHandle:
            return
        tmr.callback()

    def _shutdown_or_raise(self) -> None:
        """A take that failed inside rclpy: during a shutdown (a signal's handler shut the
        context down while a take was under way, rclpy then cannot convert the message
        type: "Unable to convert call argument '0'") the process is ending, which is an
        ExternalShutdownException as any other wait would give; else the error stands."""
        if not self._context.ok() or self._is_shutdown:
            raise ExternalShutdownException() from None
        raise

    def _run_subscription(self, sub) -> None:
        """Every message waiting on a ready subscription (up to DRAIN), in order: one wait
        for a burst instead of one each (a wait costs ~0.1 ms with Fast DDS here)."""
        callback, msg_type, raw = sub.callback, sub.msg_type, sub.raw
        whole = sub._callback_type is not Subscription.CallbackType.MessageOnly
        if (self.intra_process and not raw and sub.topic_name in WIRE_TOPICS
                and codec_for(msg_type) is not None):
            return self._run_decoded(sub, callback, whole)
        for _ in range(DRAIN):
            try:
                with sub.handle:
                    taken = sub.handle.take_message(msg_type, raw)
            except InvalidHandle:
                return
            except RuntimeError:
                self._shutdown_or_raise()
            if taken is None:
                return
            if whole:
                callback(*taken)
            else:
                callback(taken[0])

    def _run_decoded(self, sub, callback, whole: bool) -> None:
        """A loop topic from another process: its bytes, decoded by the wire codec
        (wire.TopicLayout); bytes that are not a well-formed message are refused, counted in
        ``refused`` and logged with the topic and the reason, never half-read."""
        layout = self._layouts.get(sub)
        if layout is None:
            layout = self._layouts[sub] = TopicLayout(sub.topic_name, codec_for(sub.msg_type))
        for _ in range(DRAIN):
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
            except InvalidHandle:
                return
            except RuntimeError:
                self._shutdown_or_raise()
            if taken is None:
                return
            msg = layout.decode(taken[0])
            if msg is None:
                self.refused[sub.topic_name] = self.refused.get(sub.topic_name, 0) + 1
                self._refuse_log(sub.topic_name, f"refused a message: {layout.last_reason}")
                continue
            if whole:
                callback(msg, taken[1])
            else:
                callback(msg)

    def _run_guard_condition(self, gc) -> None:
        if gc.callback is not None:
            gc.callback()

    @staticmethod
    def _take(entity, take) -> tuple:
        """``take(handle)`` under the entity's handle; (None, None) once it is destroyed."""
        try:
            with entity.handle:
                return take(entity.handle)
        except InvalidHandle:
            return None, None

    def _run_client(self, client) -> None:
        header, response = self._take(
            client, lambda h: h.take_response(client.srv_type.Response))
        if header is None:
            return
        try:
            future = client.get_pending_request(header.request_id.sequence_number)
        except KeyError:                 # the request was cancelled
            return
        future._set_executor(self)
        future.set_result(response)

    def _run_service(self, srv) -> None:
        request, header = self._take(
            srv, lambda h: h.service_take_request(srv.srv_type.Request))
        if header is None:
            return
        response = srv.callback(request, srv.srv_type.Response())
        srv.send_response(response, header)

    def _run_tasks(self) -> bool:
        """Step the tasks of create_task(); True if any is still pending."""
        with self._tasks_lock:
            tasks = list(self._tasks)
        if not tasks:
            return False
        for task, _entity, _node in tasks:
            if not task.executing() and not task.done():
                task()
                if task.exception() is not None:
                    with self._tasks_lock:
                        self._tasks = [t for t in self._tasks if not t[0].done()]
                    raise task.exception()
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not t[0].done()]
            return bool(self._tasks)



# per kind, the function run(executor, entity): plain functions, not bound methods, so the
# table holds no reference to an executor (a cycle would leave it to the collector at exit,
# where rclpy's Executor.__del__ fails once the context is gone)
_RUNNERS = {kind: getattr(WaitSetExecutor, "_run_" + kind) for kind in _KINDS_COLD}
