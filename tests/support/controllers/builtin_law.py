"""The built-in controller core, in a process of its own, speaking only the wire.

It builds ``ControllerCore`` from ``$FORCEHIL_SCENARIO_FILE`` exactly as the
launcher does (same law, parameters and seed), feeds it every message in the
order it arrives, with ``now`` = the message's stamp, and publishes what it
returns. Under the lockstep guarantee of PROTOCOL.md its recording must be the
built-in controller's.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import zenoh
from wire import PREFIX, open_session, serve

from protocol import TOPIC_TYPES, Topic, decode, encode
from services.assembly import build_core
from services.config.scenario import load_scenario


def main() -> int:
    s = load_scenario(os.environ["FORCEHIL_SCENARIO_FILE"])
    core = build_core("controller", s, "lockstep")
    session = open_session()
    pubs: dict[str, Any] = {}

    def put(outs: list[Any]) -> None:
        for ob in outs:
            k = f"{PREFIX}/{ob.topic.value}" + (f"/{ob.suffix}" if ob.suffix else "")
            if k not in pubs:
                pubs[k] = session.declare_publisher(
                    k, congestion_control=zenoh.CongestionControl.BLOCK)
            pubs[k].put(encode(ob.message))

    put(core.start(0))

    trace = open(os.environ["BUILTIN_LAW_TRACE"], "w") if "BUILTIN_LAW_TRACE" in os.environ \
        else None

    def handler(topic: Topic) -> Any:
        def on(m: dict[str, Any]) -> None:
            import msgpack

            msg = decode(msgpack.packb(m), TOPIC_TYPES[topic])
            if trace is not None:
                trace.write(f"{topic.value} {msg.stamp_ns} {msg.seq}\n")
                trace.flush()
            put(core.on_message(topic, msg, msg.stamp_ns))
        return on

    serve(session, {t.value: handler(t) for t in (Topic.WRENCH, Topic.ROBOT_STATE)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
