"""What every test controller shares, written from protocol/PROTOCOL.md alone:
open the session the launcher describes, subscribe, then declare the token."""

from __future__ import annotations

import json
import os
import signal
import threading
from collections.abc import Callable
from typing import Any

import msgpack
import zenoh

RIG = os.environ.get("FORCEHIL_RIG", "default")
PREFIX = f"forcehil/{RIG}"


def open_session() -> zenoh.Session:
    env = os.environ

    def endpoints(name: str) -> str:
        return json.dumps([e.strip() for e in env.get(name, "").split(",") if e.strip()])

    path = env.get("FORCEHIL_ZENOH_CONFIG")
    config = zenoh.Config.from_file(path) if path else zenoh.Config()
    config.insert_json5("mode", json.dumps(env.get("FORCEHIL_ZENOH_MODE", "peer")))
    config.insert_json5("connect/endpoints", endpoints("FORCEHIL_ZENOH_CONNECT"))
    config.insert_json5("listen/endpoints", endpoints("FORCEHIL_ZENOH_LISTEN"))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def serve(session: zenoh.Session, handlers: dict[str, Callable[[dict[str, Any]], None]]) -> None:
    """Subscribe ``handlers`` (rig-relative key -> handler of the unpacked map), then
    declare the liveliness token; run until SIGTERM.

    One subscriber on ``forcehil/<rig>/*/*`` dispatching by key, not one per key:
    Zenoh keeps the publish order within one subscriber, but hands different
    subscribers' callbacks over on different threads (PROTOCOL.md, "Lockstep").
    """
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    lock = threading.Lock()

    by_key = {f"{PREFIX}/{k}": fn for k, fn in handlers.items()}

    def cb(sample: zenoh.Sample) -> None:
        fn = by_key.get(str(sample.key_expr))
        if fn is None:
            return  # truth, commands, stats: not for a controller
        m = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        if isinstance(m, dict) and m.get("v", [0])[:1] == [1]:
            with lock:
                fn(m)

    subs = [session.declare_subscriber(f"{PREFIX}/*/*", cb)]
    token = session.liveliness().declare_token(f"{PREFIX}/alive/controller")
    stop.wait(3600)  # bounded: the launcher stops every run long before
    token.undeclare()
    for s in subs:
        s.undeclare()
    session.close()


def command_publisher(session: zenoh.Session) -> Any:
    return session.declare_publisher(f"{PREFIX}/robot/command",
                                     congestion_control=zenoh.CongestionControl.BLOCK)


def command(seq: int, sample: dict[str, Any], twist: list[float], accel: float = 0.5,
            watchdog_ns: int = 200_000_000) -> bytes:
    """A VelocityCommand answering ``sample`` (its seq and stamp), MessagePack-encoded."""
    return msgpack.packb({"v": [1, 0], "type": "command", "seq": seq,
                          "stamp_ns": sample["stamp_ns"], "source": "controller",
                          "twist": twist, "accel_m_s2": accel, "watchdog_ns": watchdog_ns,
                          "in_reply_to": sample["seq"]})
