"""The recorder as a process of its own (``forcehil service recorder``).

It records every message of the rig into ``<out>/recording.mcap`` and answers
the :data:`protocol.RECORDER_COUNTS` query (messages per key, undecodable
payloads per key, the services it sees), which the launcher uses to start a run
only once the recorder sees every service and to close it only once the
recorder holds every message. Only the launcher's stop tick ends it.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import zenoh

from protocol import RECORDER_COUNTS, ClockTick, DecodeError, Topic, decode_any, rig_key
from services.config.scenario import Scenario
from services.recorder.outputs import RecorderSink, finish_run, run_metadata, subscription_key
from services.runtime.realtime import START_T0_KEY
from services.runtime.rtpolicy import apply_policy, policy_for
from services.runtime.service import on_stop_signals
from services.runtime.zenoh_session import LivelinessWatcher, ZenohOptions, announce, open_session

__all__ = ["LAUNCHER_NAME", "run_recorder"]

#: Source name of the launcher's start and stop ticks (``ClockTick``).
LAUNCHER_NAME = "supervisor"


@dataclass
class _RecorderState:
    t0_ns: int | None = None
    stop: threading.Event = field(default_factory=threading.Event)
    invalid: dict[str, int] = field(default_factory=dict)
    #: (key, payload, CLOCK_MONOTONIC arrival ns) taken by Zenoh's callback, written by
    #: the recorder's main thread: a chunk's compression and write (measured up to
    #: 17 ms at p99.9, 54 ms max, on a loaded 2-core machine) must not hold Zenoh's
    #: callback thread, or every sample behind it is stamped that much late.
    queue: deque[tuple[str, bytes, int]] = field(default_factory=deque)
    arrived: threading.Event = field(default_factory=threading.Event)


def _arrivals(st: _RecorderState, sink: RecorderSink, tick_key: str, lockstep: bool,
              ) -> tuple[Callable[[zenoh.Sample], None], Callable[[], None]]:
    """Zenoh's callback (stamp and queue) and the main thread's ``drain`` (write)."""

    def on_sample(sample: zenoh.Sample) -> None:
        arrival = time.monotonic_ns()  # first: the arrival on the rig's time base
        st.queue.append((str(sample.key_expr), sample.payload.to_bytes(), arrival))
        st.arrived.set()

    def write(k: str, payload: bytes, arrival: int) -> None:
        try:
            msg = decode_any(payload)
        except DecodeError:
            st.invalid[k] = st.invalid.get(k, 0) + 1
            return
        if isinstance(msg, ClockTick) and msg.round == 0 and START_T0_KEY in msg.manifest:
            st.t0_ns = msg.manifest[START_T0_KEY]
        if lockstep or st.t0_ns is None:
            sink(k, msg, payload)
        else:
            # The start tick itself arrives before t0: nothing is logged before time 0.
            sink.record(k, payload, max(0, arrival - st.t0_ns))
        # Only the launcher's stop ends the recording: the lockstep master's stop
        # tick comes before the last messages have necessarily arrived.
        if (k == tick_key and isinstance(msg, ClockTick) and msg.stop
                and msg.source == LAUNCHER_NAME):
            st.stop.set()

    def drain() -> None:
        """Write what has arrived, in arrival order (bounded: what is queued now)."""
        for _ in range(len(st.queue)):
            write(*st.queue.popleft())

    return on_sample, drain


def run_recorder(s: Scenario, runtime: str, out: Path, zenoh_options: ZenohOptions, *,
                 write_outputs: bool = False) -> int:
    """Record every message of the rig of ``s`` into ``out/recording.mcap``.

    Lockstep: log time = the message's stamp (simulated time), so a lockstep
    recording is identical to an in-process one. Realtime: log time = arrival on
    the rig's time base (from the start tick), so link latency is visible.
    ``write_outputs``: also write metrics.json and force.png at the end (compose,
    where no launcher does it).
    """
    out.mkdir(parents=True, exist_ok=True)
    if runtime == "realtime":
        print(apply_policy(policy_for("recorder")), file=sys.stderr, flush=True)
    sink = RecorderSink.open(out / "recording.mcap", rig=s.rig,
                             metadata=run_metadata(s, runtime, 0))
    st = _RecorderState()
    tick_key = rig_key(s.rig, Topic.CLOCK_TICK.value)
    lockstep = runtime == "lockstep"

    on_sample, drain = _arrivals(st, sink, tick_key, lockstep)
    watcher: LivelinessWatcher | None = None

    def on_query(query: zenoh.Query) -> None:
        try:
            # "alive": the services this recorder sees. In peer mode a token arrives
            # over a direct link only, so a service the recorder sees reaches it:
            # the launcher starts the run once it sees every one.
            alive = sorted(watcher.alive()) if watcher is not None else []
            body = msgpack.packb({"counts": sink.counts(), "invalid": dict(st.invalid),
                                  "alive": alive})
            query.reply(query.key_expr, body)
        except Exception as exc:  # a failed reply must not kill zenoh's callback thread
            print(f"recorder: counts query failed: {type(exc).__name__}: {exc}", file=sys.stderr)

    with open_session(zenoh_options) as session:
        sub = session.declare_subscriber(subscription_key(s.rig), on_sample)
        qbl = session.declare_queryable(rig_key(s.rig, RECORDER_COUNTS), on_query)
        on_stop_signals(st.stop.set)
        try:
            with LivelinessWatcher(session, s.rig) as watcher, \
                    announce(session, s.rig, "recorder"):
                # Bounded: a lost launcher leaves at most the run's length plus a margin.
                limit = time.monotonic() + max(60.0, 20.0 * s.duration_s) + 120.0
                while not st.stop.is_set():
                    st.arrived.wait(0.1)
                    st.arrived.clear()
                    drain()
                    sink.tick(time.monotonic_ns())
                    if time.monotonic() > limit:
                        print("recorder: run limit reached, closing", file=sys.stderr)
                        break
        finally:
            sub.undeclare()
            qbl.undeclare()
            drain()  # what arrived before the stop
            # Payloads this recorder could not decode were only in the live query
            # reply; keep them in the file's run_end metadata so a run's robustness
            # figures survive it.
            sink.invalid.update(st.invalid)
            sink.stop(time.monotonic_ns() - (st.t0_ns or 0))
    if write_outputs:
        finish_run(s, runtime, out, float("nan"), dict(st.invalid))
    return 0
