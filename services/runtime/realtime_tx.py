"""A realtime session's Zenoh puts, made by a thread of their own (issue 27).

Realtime publishers use ``CongestionControl.BLOCK``: the recording must hold
everything the rig did, and ``DROP`` lost the rig's own messages toward a busy
recorder (tests/robustness/test_fuzz.py's flood). But with ``BLOCK`` a put waits
while *any* matching subscriber's transport queue is full, and a subscriber
that stops reading (a swapped controller starved of CPU) held a realtime loop
for 5 s, Zenoh's ``wait_before_close``, after which Zenoh closes that transport.

So a realtime loop never calls Zenoh's ``put`` itself. :class:`PutSender` keeps a
bounded FIFO per session; the loop appends ``(publisher, bytes)`` (a lock and a
deque append, microseconds, never a wait) and one daemon thread makes the
``BLOCK`` puts in order, so publish order on the session is kept. A put that
waits on a slow subscriber now holds that thread only; zenoh-python releases the
GIL while a put waits (measured: a thread blocked 5.0 s in a put, another thread
of the process kept a 1 ms loop going). Nothing is lost unless the queue
overflows (:data:`DEFAULT_CAPACITY` messages, tens of seconds of a 1 kHz rig's
output, against the 5 s after which Zenoh gives up on a blocked transport);
overflow is counted, never silent: ``tx.overflow`` in every ``ServiceStats``,
which the run's warnings name. ServiceStats and events themselves are always
queued (``always=True``), so the count reaches the recording.

After queueing, the loop calls :meth:`PutSender.hand_over`: it waits (the GIL
released) until the thread has made those puts, at most 0.5 ms and not at all
while a put is held. So messages leave when the loop's own puts used to, not when
the loop next sleeps (after the rest of the instant's work: measured 2-5 ms later
at p99 at the recorder), and a busy loop still lets the thread and Zenoh's
callbacks have the GIL, as its own puts did (without it, a loop behind its
deadlines gave the GIL away only every 5 ms, CPython's switch interval: the
plant's sender fell 4 s behind in tests/robustness/test_fuzz.py's flood).

Two lanes, a thread each. A message no rig process consumes (a group's 1 kHz truth: its
cores get it in memory, only the recorder over Zenoh) is queued ``lazy``: a thread of
its own makes those puts, and :meth:`PutSender.hand_over` does not wait for them. With
one thread a wrench queued behind up to eight truths waited for their puts, each
``BLOCK`` toward a recorder that had fallen behind (``tx.delay.wrench`` p99 1-6 ms), and
the loop waited with it in the hand-over (docs/BENCHMARKS.md, session 9). A host with a
lazy lane (a group's members) puts the other lane at Zenoh's ``DATA_HIGH`` priority
(realtime.py), a queue of its own in every transport, so a full data queue toward the
recorder does not hold it either.
Order is kept per lane, so per key; across keys a realtime rig never had one (its
processes publish independently).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

from services.runtime.looptrace import Quantiles

__all__ = ["DEFAULT_CAPACITY", "HAND_OVER_NS", "PutSender", "QueuedPublisher"]

#: Messages a session may hold unsent before new data is dropped (and counted). A UR5
#: rig publishes ~1.3 k messages/s, a 1 kHz Xmate7Pro one ~3.5 k: 64 k is 18-50 s.
DEFAULT_CAPACITY = 65_536
#: :meth:`PutSender.hand_over` waits at most this long for the thread (ns).
HAND_OVER_NS = 500_000
#: A single put longer than this counts as blocked (``tx.blocked``): congestion
#: control held it (a batched put without congestion costs ~5-60 µs).
BLOCKED_NS = 1_000_000


class PutSender:
    """One thread that makes a session's puts, in order; see the module doc.

    Thread-safe. The thread starts with the first :meth:`put` and ends with
    :meth:`close`; it is a daemon, so a process that never closes it still exits.
    """

    def __init__(self, capacity: int = DEFAULT_CAPACITY, name: str = "forcehil-tx") -> None:
        if capacity < 1:
            raise ValueError(f"capacity: {capacity} must be >= 1")
        self.capacity = capacity
        self.name = name
        #: (publisher, data, CLOCK_MONOTONIC ns queued, label: "" = not timed), per lane
        self._q: deque[tuple[Any, bytes, int, str]] = deque()
        self._lazy: deque[tuple[Any, bytes, int, str]] = deque()
        #: messages of the lazy lane queued and sent (the other lane: the totals minus these)
        self.lazy_queued = 0
        self.lazy_sent = 0
        lock = threading.Lock()
        #: what hand_over / flush wait on (the threads notify it after every batch)
        self._cond = threading.Condition(lock)
        #: per lane (index: lazy), what its thread sleeps on, the thread, whether it sleeps
        self._wake = (threading.Condition(lock), threading.Condition(lock))
        self._threads: list[threading.Thread | None] = [None, None]
        self._sleeping = [False, False]
        self._closed = False
        #: CLOCK_MONOTONIC ns when the thread's current put began (0: none in progress)
        self._put_t = 0
        #: messages queued, sent, and dropped because the queue was full
        self.queued = 0
        self.sent = 0
        self.overflow = 0
        #: the most messages waiting at once, and the longest single put (ns)
        self.depth_max = 0
        self.put_max_ns = 0
        #: puts longer than :data:`BLOCKED_NS`, and their total time (ns)
        self.blocked = 0
        self.blocked_ns = 0
        #: the first put error (the session closed under it), if any
        self.error: str | None = None
        #: per label (a data topic), queued -> put returned (ns): the sender's share of a
        #: message's latency, a put held toward one subscriber delaying those behind it
        self._delay: dict[str, Quantiles] = {}

    # -- the loop's side ------------------------------------------------------------------
    def put(self, publisher: Any, data: bytes, *, always: bool = False, label: str = "",
            lazy: bool = False) -> bool:
        """Queue ``publisher.put(data)``; False (counted in ``overflow``) when the queue is
        full, unless ``always`` (stats, events: small and rare, and they carry the count).
        ``label``: time it from here to Zenoh's put returning (``tx.delay.<label>``).
        ``lazy``: the lane of messages no rig process waits for (module doc)."""
        with self._cond:
            if self._closed:
                raise RuntimeError(f"{self.name}: put after close")
            q = self._lazy if lazy else self._q
            depth = len(self._q) + len(self._lazy)
            if depth >= self.capacity and not always:
                self.overflow += 1
                return False
            q.append((publisher, data, time.monotonic_ns() if label else 0, label))
            self.queued += 1
            self.lazy_queued += lazy
            if depth + 1 > self.depth_max:
                self.depth_max = depth + 1
            if self._threads[lazy] is None:
                th = self._threads[lazy] = threading.Thread(
                    target=self._run, args=(lazy,), daemon=True,
                    name=self.name + ("-lazy" if lazy else ""))
                th.start()
            elif self._sleeping[lazy]:
                self._wake[lazy].notify()
        return True

    def hand_over(self, bound_ns: int = HAND_OVER_NS, *, lazy: bool = False) -> None:
        """(The loop, after it queued messages.) Let the thread make the puts now, as the
        loop's own puts used to be made, by waiting (GIL released) until it has handed the
        queue to Zenoh: at most ``bound_ns``, and not at all while a put is held (started
        more than ``bound_ns`` ago: congestion), so a put still never holds the loop.
        Without this the thread got the GIL only when the loop next slept, after the rest
        of the instant's work: messages left later than the loop's own puts had.
        ``lazy``: wait for the lazy lane too (a backlog), else for the other lane only."""
        t = time.monotonic_ns()
        deadline = t + bound_ns
        with self._cond:
            while self.error is None and (self.queued - self.lazy_queued
                                          != self.sent - self.lazy_sent
                                          or (lazy and self.queued != self.sent)):
                p = self._put_t
                if p and t - p > bound_ns:
                    return  # held by congestion: the loop goes on
                for lane in (False, True) if lazy else (False,):
                    if self._sleeping[lane]:
                        self._wake[lane].notify()
                left = deadline - t
                if left <= 0:
                    return
                self._cond.wait(left / 1e9)
                t = time.monotonic_ns()

    def pending(self) -> int:
        """Messages queued and not yet handed to Zenoh (including a batch in progress)."""
        with self._cond:
            return self.queued - self.sent

    def flush(self, timeout_s: float) -> bool:
        """Wait (bounded) until every queued message was handed to Zenoh."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.queued != self.sent and self.error is None:
                left = deadline - time.monotonic()
                if left <= 0 or self._threads == [None, None]:
                    return False
                self._cond.wait(left)
            return self.queued == self.sent

    def close(self, timeout_s: float = 10.0) -> bool:
        """Flush (bounded by ``timeout_s``), then end the thread. True if all was sent."""
        done = self.flush(timeout_s)
        with self._cond:
            self._closed = True
            for w in self._wake:
                w.notify_all()
            threads = [t for t in self._threads if t is not None]
        for th in threads:
            th.join(max(0.0, timeout_s) if done else 0.1)
        return done

    def figures(self) -> dict[str, float]:
        """``tx.*`` values for ServiceStats (cumulative over the session)."""
        with self._cond:
            v = {"tx.queued": float(self.queued), "tx.overflow": float(self.overflow),
                 "tx.depth_max": float(self.depth_max),
                 "tx.put_max_ns": float(self.put_max_ns), "tx.blocked": float(self.blocked),
                 "tx.blocked_ns": float(self.blocked_ns)}
            delays = list(self._delay.items())
        for label, dq in sorted(delays):  # the thread adds only under the lock: a copy
            if dq:
                v[f"tx.delay.{label}.p99_ns"] = dq.percentile(99)
                v[f"tx.delay.{label}.max_ns"] = float(dq.max or 0)
        return v

    # -- the thread -------------------------------------------------------------------
    def _run(self, lazy: bool) -> None:
        """One lane's thread (``lazy``: the lazy lane's)."""
        cond, wake = self._cond, self._wake[lazy]
        q = self._lazy if lazy else self._q
        while True:
            with cond:
                while not q and not self._closed:
                    self._sleeping[lazy] = True
                    wake.wait()
                    self._sleeping[lazy] = False
                if not q:
                    return  # closed and drained
                batch = list(q)
                q.clear()
            longest = 0
            blocked = blocked_ns = 0
            timed: list[tuple[str, int]] = []
            for pub, data, queued_t, label in batch:
                t = time.monotonic_ns()
                if not lazy:  # what hand_over looks at: a held put of the lane it waits for
                    self._put_t = t
                try:
                    pub.put(data)
                except Exception as exc:  # the session closed under us: say so, go on
                    if self.error is None:
                        self.error = f"{type(exc).__name__}: {exc}"
                if not lazy:
                    self._put_t = 0
                end = time.monotonic_ns()
                d = end - t
                if label:
                    timed.append((label, end - queued_t))
                if d > longest:
                    longest = d
                if d > BLOCKED_NS:
                    blocked += 1
                    blocked_ns += d
            with cond:
                self.sent += len(batch)
                if lazy:
                    self.lazy_sent += len(batch)
                self.put_max_ns = max(self.put_max_ns, longest)
                self.blocked += blocked
                self.blocked_ns += blocked_ns
                for label, late in timed:
                    dq = self._delay.get(label)
                    if dq is None:
                        dq = self._delay[label] = Quantiles()
                    dq.add(late)
                cond.notify_all()


class QueuedPublisher:
    """A Zenoh publisher whose ``put`` goes through a :class:`PutSender`."""

    __slots__ = ("always", "label", "lazy", "publisher", "sender")

    def __init__(self, sender: PutSender, publisher: Any, *, always: bool = False,
                 label: str = "", lazy: bool = False) -> None:
        self.sender = sender
        self.publisher = publisher
        self.always = always
        self.label = label
        self.lazy = lazy

    def put(self, data: bytes) -> None:
        self.sender.put(self.publisher, data, always=self.always, label=self.label,
                        lazy=self.lazy)
