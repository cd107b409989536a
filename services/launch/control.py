"""What the launcher says to a running rig: start and stop ticks, recorder queries."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Mapping, Sequence
from typing import Any

import msgpack

from protocol import (
    RECORDER_COUNTS,
    ROBOT_UNLOCK,
    ClockTick,
    DecodeError,
    Topic,
    UnlockReply,
    decode,
    encode,
    key,
    rig_key,
)
from services.config.scenario import Scenario
from services.recorder.process import LAUNCHER_NAME
from services.runtime.realtime import START_T0_KEY, START_UNTIL_KEY

__all__ = [
    "START_MARGIN_NS",
    "UnlockUnanswered",
    "publish_start",
    "publish_stop",
    "query_recorder",
    "request_unlock",
    "wait_recorder_quiet",
    "wait_recorder_sees",
]

#: Realtime: time 0 of the rig is this far after the start tick leaves (ns), so
#: every host has it before its first deadline.
START_MARGIN_NS = 300_000_000


def publish_start(session: Any, s: Scenario) -> int:
    """Realtime start tick (time 0 on CLOCK_MONOTONIC, the run's end); returns t0 (ns)."""
    t0 = time.monotonic_ns() + START_MARGIN_NS
    tick = ClockTick(seq=0, stamp_ns=0, source=LAUNCHER_NAME, round=0, time_ns=0,
                     manifest={START_T0_KEY: t0, START_UNTIL_KEY: s.duration_ns})
    session.put(key(s.rig, Topic.CLOCK_TICK), encode(tick))
    return t0


def publish_stop(session: Any, s: Scenario) -> ClockTick:
    """The launcher's stop tick: hosts and the recorder end (the recorder closes its file).
    Returns it (a recording beside the launcher records it too)."""
    tick = ClockTick(seq=1, stamp_ns=s.duration_ns, source=LAUNCHER_NAME, round=1,
                     time_ns=s.duration_ns, stop=True)
    session.put(key(s.rig, Topic.CLOCK_TICK), encode(tick))
    return tick


def _ask_recorder(session: Any, s: Scenario) -> dict[str, Any] | None:
    replies = session.get(rig_key(s.rig, RECORDER_COUNTS), timeout=1.0)
    for r in replies:
        with contextlib.suppress(Exception):  # an error reply or garbage: no answer
            data = msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)
            if isinstance(data, dict):
                return data
    return None


def query_recorder(session: Any, s: Scenario) -> dict[str, int] | None:
    """Messages the recorder holds per key, or ``None`` when it does not answer."""
    data = _ask_recorder(session, s)
    if data is None:
        return None
    with contextlib.suppress(Exception):
        return {str(k): int(v) for k, v in data["counts"].items()}
    return None


def wait_recorder_sees(session: Any, s: Scenario, names: Sequence[str],
                       timeout_s: float) -> list[str]:
    """Until the recorder sees the liveliness of every one of ``names`` (bounded);
    returns those it still does not see."""
    deadline = time.monotonic() + timeout_s
    missing = list(names)
    while time.monotonic() < deadline:
        data = _ask_recorder(session, s)
        if data is not None:
            with contextlib.suppress(Exception):  # garbage: ask again
                alive = set(data["alive"])
                missing = [n for n in names if n not in alive]
        if not missing:
            return []
        time.sleep(0.05)
    return missing


def wait_recorder_quiet(session: Any, s: Scenario, timeout_s: float,
                        expected: Mapping[str, int] | None = None) -> bool:
    """Until the recorder holds ``expected`` (or its counts stop changing), bounded."""
    deadline = time.monotonic() + timeout_s
    last: dict[str, int] | None = None
    while time.monotonic() < deadline:
        counts = query_recorder(session, s)
        if counts is not None:
            if expected is not None:
                if all(counts.get(k, 0) >= n for k, n in expected.items()):
                    return True
            elif counts == last:
                return True
            last = counts
        time.sleep(0.2)
    return False


class UnlockUnanswered(RuntimeError):
    """Nobody answered an unlock request (no robot server on that rig, or a wrong
    Zenoh configuration), or the only answers were not an ``UnlockReply``."""


def request_unlock(session: Any, rig: str, timeout_s: float = 5.0) -> UnlockReply:
    """Ask the rig's robot server to release its protective stop (PROTOCOL.md
    "Protective stop and unlock"): the operator's ``unlock protective stop``.

    Returns the reply, accepted or refused with its reason. Raises
    :class:`UnlockUnanswered` when no valid reply comes within ``timeout_s``.
    """
    if not timeout_s > 0:
        raise ValueError(f"timeout_s: {timeout_s} must be > 0")
    k = rig_key(rig, ROBOT_UNLOCK)
    errors: list[str] = []
    deadline = time.monotonic() + timeout_s
    # Asked again while nothing answers: a session opened just now may not know the
    # robot server's queryable yet, and a get that matches none returns at once.
    # Only the first answer counts, so a robot that is asked twice decides once.
    while not errors and (left := deadline - time.monotonic()) > 0:
        for r in session.get(k, timeout=left):
            try:
                return decode(r.ok.payload.to_bytes(), UnlockReply)
            except DecodeError as exc:
                errors.append(str(exc))
            except Exception as exc:  # an error reply (r.ok is None): say what it was
                errors.append(f"{type(exc).__name__}: {exc}")
        time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))
    why = f" (invalid replies: {'; '.join(errors)})" if errors else ""
    raise UnlockUnanswered(f"no robot server answered the unlock request on {k} "
                           f"within {timeout_s:g} s{why}")
