"""An outside PI force controller that reads both the wrench and the robot state.

Written from protocol/PROTOCOL.md alone (zenoh + msgpack): v_z from a PI law on
the pressing force, plus a damping term on the tool's measured z velocity from
the latest robot state it holds, so its output depends on exactly which state
arrived before each sample.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from wire import command, command_publisher, open_session, serve

KP, KI, B_P, K_V = 0.4, 0.8, 15000.0, 0.05


def main() -> int:
    f_d = float(os.environ.get("FORCEHIL_DESIRED_FORCE_N", "10"))
    vel = [float(v) for v in os.environ.get("FORCEHIL_TANGENTIAL_VELOCITY_M_S",
                                            "0,0,0").split(",")]
    session = open_session()
    pub = command_publisher(session)
    st: dict[str, Any] = {"seq": 0, "last_ns": None, "integral": 0.0, "state_vz": 0.0}

    def on_state(m: dict[str, Any]) -> None:
        st["state_vz"] = float(m["tool_twist"][2])

    def on_wrench(m: dict[str, Any]) -> None:
        e = -float(m["force_N"][2]) - f_d
        t = int(m["sample_ns"])
        if st["last_ns"] is not None and t > st["last_ns"]:
            st["integral"] += e * (t - st["last_ns"]) / 1e9
        st["last_ns"] = t
        vz = (KP * e + KI * st["integral"]) / B_P - K_V * st["state_vz"]
        vz = max(-0.05, min(0.05, vz))
        pub.put(command(st["seq"], m, [vel[0], vel[1], vz, 0.0, 0.0, 0.0]))
        st["seq"] += 1

    serve(session, {"robot/state": on_state, "ft/wrench": on_wrench})
    return 0


if __name__ == "__main__":
    sys.exit(main())
