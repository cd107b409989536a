"""The realtime start supervisor of the compose file (``forcehil service clock``).

Under ``docker compose`` no launcher starts the services; this process waits
until they are all live, publishes the start tick, watches the run and ends it.
"""

from __future__ import annotations

import sys
import time

from services.config.scenario import Scenario
from services.core import EMULATOR_CORES
from services.launch.control import publish_start, publish_stop, wait_recorder_quiet
from services.recorder.process import LAUNCHER_NAME
from services.runtime.zenoh_session import LivelinessWatcher, ZenohOptions, announce, open_session

__all__ = ["CONTROLLER_GRACE_S", "run_start_supervisor"]

#: How long to wait for a controller's liveliness token before starting without it.
CONTROLLER_GRACE_S = 30.0


def run_start_supervisor(s: Scenario, zenoh_options: ZenohOptions, start_timeout_s: float) -> int:
    """Wait for every service, start the realtime run, end it; the exit status."""
    names = [*EMULATOR_CORES, "recorder"]
    with open_session(zenoh_options) as session, announce(session, s.rig, LAUNCHER_NAME):
        with LivelinessWatcher(session, s.rig) as watcher:
            if not watcher.wait_for(names, start_timeout_s):
                missing = sorted(set(names) - watcher.alive())
                print(f"supervisor: {missing} not alive within {start_timeout_s:.0f} s",
                      file=sys.stderr)
                return 1
            # A swapped controller need not declare liveliness (PROTOCOL.md: "should"):
            # give it a while, then start without it and say so.
            if not watcher.wait_for(["controller"], CONTROLLER_GRACE_S):
                print("supervisor: no controller liveliness token; starting anyway",
                      file=sys.stderr)
            else:
                names.append("controller")
            t0 = publish_start(session, s)
            end = t0 + s.duration_ns
            while time.monotonic_ns() < end + 500_000_000:  # bounded by the run's end
                time.sleep(0.05)
                # Hosts end themselves at until_ns; only an earlier loss is a death.
                lost = [n for n in names if n not in watcher.alive()]
                if lost and time.monotonic_ns() < end - 200_000_000:
                    print(f"supervisor: {lost} died during the run", file=sys.stderr)
                    publish_stop(session, s)
                    return 1
            wait_recorder_quiet(session, s, timeout_s=5.0)
            publish_stop(session, s)
    return 0
