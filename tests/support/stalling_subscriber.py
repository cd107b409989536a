"""``python -m tests.support.stalling_subscriber``: a subscriber that stops reading.

Subscribes ``--key``, then holds the liveliness token ``forcehil/<rig>/alive/<name>``.
Its first sample's callback sleeps ``--stall-s`` seconds: Zenoh's receiving thread
for this session reads nothing meanwhile, as in a process starved of CPU, so a
publisher's transport queue toward it fills up. Afterwards it counts samples. Exits
on SIGTERM or after ``--max-s``; prints ``received N`` on stdout.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence

import zenoh


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--connect", required=True)
    ap.add_argument("--rig", required=True)
    ap.add_argument("--key", required=True, help="key expression, rig-relative")
    ap.add_argument("--name", default="stall")
    ap.add_argument("--stall-s", type=float, required=True)
    ap.add_argument("--max-s", type=float, default=60.0)
    a = ap.parse_args(argv)
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/endpoints", json.dumps([a.connect]))
    cfg.insert_json5("listen/endpoints", "[]")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    n = [0]

    def cb(_sample: zenoh.Sample) -> None:
        n[0] += 1
        if n[0] == 1:
            time.sleep(a.stall_s)  # this session's receive path reads nothing meanwhile

    with zenoh.open(cfg) as s:
        sub = s.declare_subscriber(f"forcehil/{a.rig}/{a.key}", cb)
        token = s.liveliness().declare_token(f"forcehil/{a.rig}/alive/{a.name}")
        stop.wait(a.max_s)
        token.undeclare()
        sub.undeclare()
    print(f"received {n[0]}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
