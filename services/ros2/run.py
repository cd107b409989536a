"""``forcehil ros2-bridge``: the bridge node until SIGTERM (or its failure)."""

from __future__ import annotations

import signal
import sys
import threading
from typing import Any

from services.config.scenario import Scenario
from services.models import robot_model
from services.ros2.launch import BRIDGE_TOKEN
from services.runtime.host import DEFAULT_WAIT_TIMEOUT_S
from services.runtime.zenoh_session import ZenohOptions, announce, open_session

__all__ = ["EXIT_NO_NODE", "run_bridge", "unlock_via"]

#: Exit status when no ROS 2 node came, or a sample stayed unanswered (lockstep).
EXIT_NO_NODE = 3
#: Lockstep: the bridge gives up this long before the rig's own timeout would.
_REPLY_MARGIN_S = 2.0


def unlock_via(session: Any, rig: str) -> tuple[bool, str]:
    """The rig's protective-stop unlock (``forcehil/<rig>/robot/unlock``), as
    ``(accepted, reason)`` for ``std_srvs/Trigger``."""
    try:
        from services.launch.control import request_unlock  # type: ignore[attr-defined]
    except ImportError:
        return False, "this forcehil build has no unlock (services.launch.control.request_unlock)"
    try:
        reply = request_unlock(session, rig)
    except Exception as exc:  # no answer, no robot server: the caller gets the reason
        return False, f"unlock failed: {exc}"
    return bool(reply.accepted), str(reply.reason)


def run_bridge(s: Scenario, runtime: str, zopts: ZenohOptions) -> int:
    """Serve the bridge for scenario ``s`` until SIGTERM; 0 then, :data:`EXIT_NO_NODE` when
    no node subscribed or (lockstep) a sample went unanswered, with the reason on stderr."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_session(zopts) as session, announce(session, s.rig, BRIDGE_TOKEN):
        # rclpy and the message packages only now: seconds on a busy machine.
        from services.ros2.bridge import Bridge, BridgeSettings

        c = s.controller_config
        settings = BridgeSettings(
            rig=s.rig, ros2=s.ros2, lockstep=runtime == "lockstep",
            joint_names=robot_model(s.robot.model).joint_names, accel_m_s2=c.accel_m_s2,
            watchdog_ns=round(c.watchdog_ms * 1e6),
            reply_timeout_s=max(1.0, DEFAULT_WAIT_TIMEOUT_S - _REPLY_MARGIN_S))
        with Bridge(session, settings, lambda: unlock_via(session, s.rig)) as bridge:
            return _serve(bridge, s, runtime, stop)


def _say(text: str) -> None:
    print(f"ros2-bridge: {text}", file=sys.stderr, flush=True)


def _serve(bridge: Any, s: Scenario, runtime: str, stop: threading.Event) -> int:
    _say(f"rig {s.rig!r}, {runtime}; waiting for a node on {s.ros2.wrench_topic}")
    if not bridge.ready(stop):
        if stop.is_set():
            return 0
        _say(str(bridge.failure))
        return EXIT_NO_NODE
    bridge.announce()
    _say("node subscribed; controller token declared")
    while not stop.is_set() and not bridge.failed.is_set():
        stop.wait(0.1)  # bounded: SIGTERM ends every run
    _say(f"relayed {bridge.counts}")
    if bridge.failed.is_set():
        _say(str(bridge.failure))  # last: the launcher quotes the log's last lines
        return EXIT_NO_NODE
    return 0
