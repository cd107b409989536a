"""Access control (configs/zenoh/secure.json5, docs/security.md) in a real run: only the
controller's identity can command the robot."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
import zenoh

from protocol import ServiceStats, VelocityCommand, encode
from services.recorder.mcap_writer import read_recording
from services.runtime.zenoh_session import ZenohOptions
from tests.support.robust_rig import REPO, Run, stream

pytestmark = pytest.mark.integration
SECURE = str(REPO / "configs/zenoh/secure.json5")
INTRUDER_SEQ = 10**12


def _intruder(hub: str, cfg: str | None, stop: threading.Event, sent: list[int],
              refused: list[str] | None = None) -> None:
    """Puts well-formed, currently stamped commands pressing into the surface at 100 Hz."""
    opts = ZenohOptions(mode="client", connect=(hub,), cfg_file=cfg)
    try:
        session = zenoh.open(opts.to_config())
    except zenoh.ZError as exc:  # no credentials: the router refuses the link
        if refused is None:
            raise
        refused.append(str(exc))
        return
    with session as s:
        pub = s.declare_publisher("forcehil/default/robot/command")
        t0 = time.monotonic_ns()
        for i in range(2000):  # bounded; the test stops it first
            if stop.wait(0.01):
                break
            cmd = VelocityCommand(seq=INTRUDER_SEQ + i, stamp_ns=(time.monotonic_ns() - t0),
                                  source="intruder", twist=(0.0, 0.0, -0.05, 0.0, 0.0, 0.0),
                                  accel_m_s2=0.5, watchdog_ns=200_000_000)
            pub.put(encode(cmd))
            sent.append(i)


@pytest.mark.realtime
def test_only_the_controller_identity_commands_the_robot(tmp_path: Path) -> None:
    # A 1 s speedl watchdog instead of 200 ms: on a loaded 2-core machine the realtime
    # controller's replies can lag by more than 200 ms, and the stop that follows is
    # timing, not access control (the check below is that the robot ran throughout).
    run = Run(tmp_path, "realtime", 4.0, "controller.watchdog_ms=1000", cfg=SECURE,
              router=True)
    stop = threading.Event()
    sent_rig: list[int] = []
    sent_anon: list[int] = []
    refused: list[str] = []
    threads = [threading.Thread(target=_intruder, args=(run.hub, SECURE, stop, sent_rig)),
               threading.Thread(target=_intruder,
                                args=(run.hub, None, stop, sent_anon, refused))]
    try:
        run.wait_until(lambda w: w.last_sample is not None and w.last_sample.sample_ns > 5e8)
        for th in threads:
            th.start()
        rc = run.communicate()
    finally:
        stop.set()
        for th in threads:
            th.join(10)
        run.close()
    assert rc == 0, run.stderr[-3000:]
    # the rig identity may connect (and is denied robot/command at the router);
    # a process without credentials cannot even open a session to the rig
    assert len(sent_rig) > 100
    assert refused and sent_anon == []
    rec = read_recording(tmp_path / "recording.mcap")
    cmds = [m.message for m in stream(rec, "robot/command")]
    # the recorder (same profile) never received an intruder's put either
    assert {c.source for c in cmds} == {"controller"}
    states = [m.message for m in stream(rec, "robot/state")]
    applied = {s.last_command_seq for s in states}
    assert max(applied) < INTRUDER_SEQ
    # The legitimate controller's commands were applied, to its last ones. Every
    # reply routes through this process's router: on a loaded machine (two busy
    # processes beside it: 26 commands in one run, a late one in another) replies come
    # late, the sensor drops samples whose truth is stale, and the robot may take a
    # watchdog stop, its safe reaction to late commands and no access-control matter.
    # A protective stop (a runaway, a force spike) would be.
    assert max(applied) >= len(cmds) - 3 and len(cmds) >= 10
    assert {s.mode for s in states} <= {"running", "watchdog_stop"}
    rs = [m.message for m in stream(rec, "stats/robot_server")]
    final = rs[-1]
    assert isinstance(final, ServiceStats)
    # the robot server never saw them: nothing rejected, nothing invalid
    assert final.values.get("rejected.robot/command", 0.0) == 0.0
    assert final.values["invalid"] == 0.0
    print(json.dumps({"intruder_rig_identity_sent": len(sent_rig),
                      "intruder_no_credentials_refused": bool(refused),
                      "controller_commands": len(cmds), "last_applied_seq": max(applied)}))
