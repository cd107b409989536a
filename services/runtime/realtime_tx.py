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
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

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
        self._q: deque[tuple[Any, bytes]] = deque()
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._sleeping = False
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

    # -- the loop's side ------------------------------------------------------------------
    def put(self, publisher: Any, data: bytes, *, always: bool = False) -> bool:
        """Queue ``publisher.put(data)``; False (counted in ``overflow``) when the queue is
        full, unless ``always`` (stats, events: small and rare, and they carry the count)."""
        with self._cond:
            if self._closed:
                raise RuntimeError(f"{self.name}: put after close")
            q = self._q
            if len(q) >= self.capacity and not always:
                self.overflow += 1
                return False
            q.append((publisher, data))
            self.queued += 1
            if len(q) > self.depth_max:
                self.depth_max = len(q)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
                self._thread.start()
            elif self._sleeping:
                self._cond.notify()
        return True

    def hand_over(self, bound_ns: int = HAND_OVER_NS) -> None:
        """(The loop, after it queued messages.) Let the thread make the puts now, as the
        loop's own puts used to be made, by waiting (GIL released) until it has handed the
        queue to Zenoh: at most ``bound_ns``, and not at all while a put is held (started
        more than ``bound_ns`` ago: congestion), so a put still never holds the loop.
        Without this the thread got the GIL only when the loop next slept, after the rest
        of the instant's work: messages left later than the loop's own puts had."""
        t = time.monotonic_ns()
        deadline = t + bound_ns
        with self._cond:
            while self.queued != self.sent and self.error is None:
                p = self._put_t
                if p and t - p > bound_ns:
                    return  # held by congestion: the loop goes on
                if self._sleeping:
                    self._cond.notify()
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
                if left <= 0 or self._thread is None:
                    return False
                self._cond.wait(left)
            return self.queued == self.sent

    def close(self, timeout_s: float = 10.0) -> bool:
        """Flush (bounded by ``timeout_s``), then end the thread. True if all was sent."""
        done = self.flush(timeout_s)
        with self._cond:
            self._closed = True
            self._cond.notify_all()
            th = self._thread
        if th is not None:
            th.join(max(0.0, timeout_s) if done else 0.1)
        return done

    def figures(self) -> dict[str, float]:
        """``tx.*`` values for ServiceStats (cumulative over the session)."""
        with self._cond:
            return {"tx.queued": float(self.queued), "tx.overflow": float(self.overflow),
                    "tx.depth_max": float(self.depth_max),
                    "tx.put_max_ns": float(self.put_max_ns), "tx.blocked": float(self.blocked),
                    "tx.blocked_ns": float(self.blocked_ns)}

    # -- the thread -------------------------------------------------------------------
    def _run(self) -> None:
        cond, q = self._cond, self._q
        while True:
            with cond:
                while not q and not self._closed:
                    self._sleeping = True
                    cond.wait()
                    self._sleeping = False
                if not q:
                    return  # closed and drained
                batch = list(q)
                q.clear()
            longest = 0
            blocked = blocked_ns = 0
            for pub, data in batch:
                t = self._put_t = time.monotonic_ns()
                try:
                    pub.put(data)
                except Exception as exc:  # the session closed under us: say so, go on
                    if self.error is None:
                        self.error = f"{type(exc).__name__}: {exc}"
                self._put_t = 0
                d = time.monotonic_ns() - t
                if d > longest:
                    longest = d
                if d > BLOCKED_NS:
                    blocked += 1
                    blocked_ns += d
            with cond:
                self.sent += len(batch)
                self.put_max_ns = max(self.put_max_ns, longest)
                self.blocked += blocked
                self.blocked_ns += blocked_ns
                cond.notify_all()


class QueuedPublisher:
    """A Zenoh publisher whose ``put`` goes through a :class:`PutSender`."""

    __slots__ = ("always", "publisher", "sender")

    def __init__(self, sender: PutSender, publisher: Any, *, always: bool = False) -> None:
        self.sender = sender
        self.publisher = publisher
        self.always = always

    def put(self, data: bytes) -> None:
        self.sender.put(self.publisher, data, always=self.always)
