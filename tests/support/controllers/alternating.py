"""A buggy controller: every other reply carries a NaN (it still names its sample).

It writes how many invalid replies it sent to ``$ALT_COUNT_FILE`` at exit, so a
test can compare that with what the robot server rejected.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import msgpack

sys.path.insert(0, str(Path(__file__).resolve().parent))

from wire import command, command_publisher, open_session, serve


def main() -> int:
    f_d = float(os.environ.get("FORCEHIL_DESIRED_FORCE_N", "10"))
    session = open_session()
    pub = command_publisher(session)
    st = {"seq": 0, "bad": 0, "integral": 0.0}

    def on_wrench(m: dict[str, Any]) -> None:
        e = -float(m["force_N"][2]) - f_d
        st["integral"] += e * 0.05
        vz = max(-0.02, min(0.02, (0.4 * e + 0.8 * st["integral"]) / 15000.0))
        payload = command(st["seq"], m, [0.0, 0.0, vz, 0.0, 0.0, 0.0])
        if m["seq"] % 2 == 1:
            d = msgpack.unpackb(payload, raw=False)
            d["twist"][2] = float("nan")
            payload = msgpack.packb(d)
            st["bad"] += 1
        pub.put(payload)
        st["seq"] += 1

    try:
        serve(session, {"ft/wrench": on_wrench})
    finally:
        out = os.environ.get("ALT_COUNT_FILE")
        if out:
            Path(out).write_text(str(st["bad"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
