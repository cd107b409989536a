"""A reference force controller speaking PROTOCOL.md in plain Python (zenoh + msgpack only).

A PI admittance law in the style of NVTS (paper eq. 24 with a fixed stiffness):
``v_z = (kp * e + ki * integral(e dt)) / B_p`` with ``e = F_p - F_d`` (positive
``v_z`` moves the tool away from the surface), UR5 gains of Table 2. dt comes
from differences of ``sample_ns`` only, as the protocol requires; a sample that
does not advance ``sample_ns`` is answered but not integrated.

``--fault wallclock`` takes dt from its own clock instead; ``--fault skip``
answers only every other sample; ``--fault ownclock`` stamps its commands with its
own clock (``time.monotonic_ns()``) instead of the sample's ``stamp_ns``;
``--fault notoken`` declares no liveliness token. All break the contract on
purpose, for the tests of ``forcehil check-controller`` and ``forcehil run``.
"""

from __future__ import annotations

import argparse
import os
import threading
import time
from typing import Any

import msgpack
import zenoh

KP, KI, B_P = 0.4, 0.8, 15000.0
MAX_SPEED = 0.05  # m/s


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fault", choices=["none", "wallclock", "skip", "ownclock", "notoken"],
                    default="none")
    fault = ap.parse_args().fault
    rig = os.environ.get("FORCEHIL_RIG", "default")
    f_d = float(os.environ.get("FORCEHIL_DESIRED_FORCE_N", "10"))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"' + os.environ.get("FORCEHIL_ZENOH_MODE", "peer") + '"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    connect = [e for e in os.environ.get("FORCEHIL_ZENOH_CONNECT", "").split(",") if e]
    listen = [e for e in os.environ.get("FORCEHIL_ZENOH_LISTEN", "").split(",") if e]
    if connect:
        conf.insert_json5("connect/endpoints", repr(connect).replace("'", '"'))
    conf.insert_json5("listen/endpoints", repr(listen).replace("'", '"'))
    session = zenoh.open(conf)
    prefix = f"forcehil/{rig}"
    token = None if fault == "notoken" else \
        session.liveliness().declare_token(f"{prefix}/alive/controller")
    pub = session.declare_publisher(f"{prefix}/robot/command")
    state: dict[str, Any] = {"seq": 0, "last_ns": None, "last_wall": None, "integral": 0.0,
                             "n": 0}
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        m = msgpack.unpackb(bytes(sample.payload.to_bytes()), raw=False)
        if not isinstance(m, dict) or m.get("v", [0])[0] != 1 or m.get("type") != "wrench":
            return
        with lock:
            state["n"] += 1
            if fault == "skip" and state["n"] % 2 == 0:
                return
            e = -float(m["force_N"][2]) - f_d
            if fault == "wallclock":
                now = time.monotonic()
                dt = 0.0 if state["last_wall"] is None else now - state["last_wall"]
                state["last_wall"] = now
            else:
                t = int(m["sample_ns"])
                dt = 0.0 if state["last_ns"] is None else max(0, t - state["last_ns"]) / 1e9
                if state["last_ns"] is None or t > state["last_ns"]:
                    state["last_ns"] = t
            state["integral"] += e * dt
            vz = (KP * e + KI * state["integral"]) / B_P
            vz = max(-MAX_SPEED, min(MAX_SPEED, vz))
            cmd = {"v": [1, 0], "type": "command", "seq": state["seq"],
                   "stamp_ns": time.monotonic_ns() if fault == "ownclock"
                   else int(m["stamp_ns"]), "source": "ref_controller",
                   "twist": [0.0, 0.0, float(vz), 0.0, 0.0, 0.0], "accel_m_s2": 0.5,
                   "watchdog_ns": 200_000_000, "in_reply_to": int(m["seq"])}
            state["seq"] += 1
            pub.put(msgpack.packb(cmd, use_bin_type=True))

    sub = session.declare_subscriber(f"{prefix}/ft/wrench", on_sample)
    try:
        # Bounded: the rig kills us; a forgotten process still ends after an hour.
        deadline = time.monotonic() + 3600
        while time.monotonic() < deadline:
            time.sleep(0.5)
    finally:
        sub.undeclare()
        if token is not None:
            token.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
