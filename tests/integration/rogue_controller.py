"""A rogue external controller (zenoh + msgpack only, PROTOCOL.md): regulation, then a dive.

Usage: ``python rogue_controller.py V_M_S ACCEL_M_S2``.

Phases, on the sensor's sample time (``sample_ns``) only:
1. *regulate*: a PI force law along the surface normal (UR5 gains of Table 2:
   ``v_z = (kp e + ki integral(e dt)) / B_p``, ``e = F_p - F_d``, positive v_z lifts);
2. *dive*, 3 s after first contact (F_p >= 1 N): ``v_z = -V`` at ``ACCEL`` for 2 s,
   valid commands all along (the robot must stop it, not reject it);
3. *hold zero*: an all-zero twist for 1.5 s (once the robot server's re-enable gesture,
   which issue 24 removed: it must not release the stop);
4. *retreat*: ``v_z = +0.01`` m/s to the end.
Every sample is answered (``in_reply_to``), so lockstep never waits on it.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import msgpack
import zenoh

# The session as PROTOCOL.md describes it, shared with the other test controllers.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support" / "controllers"))
from wire import open_session

KP, KI, B_P = 0.4, 0.8, 15000.0
REGULATE_S, DIVE_S, ZERO_S = 3.0, 2.0, 1.5


def main() -> int:
    v_dive, accel_dive = float(sys.argv[1]), float(sys.argv[2])
    rig = os.environ.get("FORCEHIL_RIG", "default")
    f_d = float(os.environ.get("FORCEHIL_DESIRED_FORCE_N", "10"))
    session = open_session()
    prefix = f"forcehil/{rig}"
    pub = session.declare_publisher(f"{prefix}/robot/command",
                                    congestion_control=zenoh.CongestionControl.BLOCK)
    lock = threading.Lock()
    st: dict[str, float | int | None] = {"seq": 0, "last_ns": None, "integral": 0.0,
                                         "vz": 0.0, "contact_ns": None}

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            m = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            if not (isinstance(m, dict) and m.get("type") == "wrench"):
                return
            t, f_p, seq = int(m["sample_ns"]), -float(m["force_N"][2]), int(m["seq"])
            stamp = int(m["stamp_ns"])
        except Exception:  # not a wrench sample this controller can use
            return
        with lock:
            if st["contact_ns"] is None and f_p >= 1.0:
                st["contact_ns"] = t
            since = None if st["contact_ns"] is None else (t - int(st["contact_ns"])) / 1e9
            accel = 0.5
            last = st["last_ns"]
            if since is not None and since >= REGULATE_S + DIVE_S + ZERO_S:
                vz = 0.01
            elif since is not None and since >= REGULATE_S + DIVE_S:
                vz = 0.0
            elif since is not None and since >= REGULATE_S:
                vz, accel = -v_dive, accel_dive
            else:
                vz = float(st["vz"] or 0.0)
                if last is None or t > int(last):
                    dt = 0.0 if last is None else (t - int(last)) / 1e9
                    e = f_p - f_d
                    st["integral"] = float(st["integral"] or 0.0) + e * dt
                    vz = max(-0.05, min(0.05, (KP * e + KI * float(st["integral"])) / B_P))
                    st["vz"] = vz
            if last is None or t > int(last):
                st["last_ns"] = t
            cmd = {"v": [1, 0], "type": "command", "seq": st["seq"], "stamp_ns": stamp,
                   "source": "rogue_controller", "twist": [0.0, 0.0, vz, 0.0, 0.0, 0.0],
                   "accel_m_s2": accel, "watchdog_ns": 200_000_000, "in_reply_to": seq}
            st["seq"] = int(st["seq"] or 0) + 1
            pub.put(msgpack.packb(cmd, use_bin_type=True))

    sub = session.declare_subscriber(f"{prefix}/ft/wrench", on_sample)
    token = session.liveliness().declare_token(f"{prefix}/alive/controller")
    try:
        deadline = time.monotonic() + 600  # bounded: the rig ends us long before
        while time.monotonic() < deadline:
            time.sleep(0.5)
    finally:
        sub.undeclare()
        token.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
