"""Fuzzing every input key of a running realtime rig (services/fuzz.py payloads).

10,000 payloads per input key (plant: joint_targets; ft_sensor: truth; robot_server:
command, truth, wrench; controller: wrench, robot/state; the recorder gets them all),
plus 2,000 well-formed commands the robot server must reject itself. Every one is
counted, no service crashes, no invalid command moves the robot.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

import pytest
import zenoh

from protocol import TOPIC_TYPES, Event, RobotState, ServiceStats, Topic, VelocityCommand
from services.assembly import build_cores
from services.config.scenario import load_scenario
from services.recorder.mcap_writer import read_recording
from services.runtime.inprocess import run_inprocess
from tests.support.fuzz import FuzzPayload, invalid_payloads, rejected_commands
from tests.support.robust_rig import BASE_SET, Run, stream

pytestmark = pytest.mark.integration
PER_KEY = 10_000
N_REJECTED_CMD = 2_000
RATE_PER_S = 4_000  # bounded: the 2-core VM must still run the rig in real time
KEYS = (Topic.JOINT_TARGETS, Topic.TRUTH, Topic.COMMAND, Topic.WRENCH, Topic.ROBOT_STATE)
#: The fuzz takes 13 s at RATE_PER_S on a quiet machine and up to 17 s on a loaded one
#: (measured: two busy processes beside the run); the rig then still has messages in
#: its hosts' inboxes and in Zenoh. FUZZ_MARGIN_S of run after the last put lets every
#: one of them be handled, and counted, before the run ends.
DURATION_S = 27.0
FUZZ_MARGIN_S = 5.0


def _real_payloads() -> dict[str, list[bytes]]:
    """Real encoded messages per topic, from a 1 s in-process run of the same rig."""
    s = load_scenario("default", list(BASE_SET), duration_s=1.0)
    got: dict[str, list[bytes]] = {}

    def sink(k: str, m: object, b: bytes) -> None:
        got.setdefault(k.split("/", 2)[2], []).append(b)

    run_inprocess(build_cores(s), s.duration_ns, sink, rig="default")
    return got


def _plan() -> tuple[list[tuple[str, FuzzPayload]], dict[str, int], dict[str, int]]:
    real = _real_payloads()
    plan: list[tuple[str, FuzzPayload]] = []
    per_key: dict[str, int] = {}
    for i, t in enumerate(KEYS):
        valid = real[t.value][:200]
        others = [real[o.value][0] for o in KEYS if o is not t]
        ps = invalid_payloads(valid, TOPIC_TYPES[t], PER_KEY, seed=1000 + i, others=others)
        plan += [(t.value, p) for p in ps]
        per_key[t.value] = len(ps)
    rej = rejected_commands(real[Topic.COMMAND.value][5], N_REJECTED_CMD, seed=7,
                            max_speed_m_s=0.25, reject_factor=2.0)
    plan += [(Topic.COMMAND.value, p) for p in rej]
    # interleave the keys deterministically
    plan.sort(key=lambda kp: hash((kp[0], kp[1].data[:16], len(kp[1].data))) % 1_000_003)
    rec_invalid = Counter(k for k, p in plan if p.any_invalid)
    return plan, per_key, dict(rec_invalid)


@pytest.mark.realtime
def test_fuzz_every_input_of_a_running_rig(tmp_path: Path) -> None:
    t_plan = time.monotonic()
    plan, per_key, rec_invalid = _plan()
    plan_s = time.monotonic() - t_plan
    kinds = Counter(p.kind for _, p in plan)
    run = Run(tmp_path, "realtime", DURATION_S)
    try:
        run.wait_until(lambda w: w.last_sample is not None and w.last_sample.sample_ns > 3e8)
        pubs = {k: run.session.declare_publisher(
            f"forcehil/default/{k}", congestion_control=zenoh.CongestionControl.BLOCK)
            for k in per_key}
        t_start = time.monotonic()
        for i, (k, p) in enumerate(plan):
            # paced: i-th payload not before i / RATE
            ahead = i / RATE_PER_S - (time.monotonic() - t_start)
            if ahead > 0:
                time.sleep(ahead)
            pubs[k].put(p.data)
        fuzz_s = time.monotonic() - t_start
        with run.watch.lock:
            t_end_fuzz = run.watch.last_sample.sample_ns if run.watch.last_sample else 0
        rc = run.communicate()
    finally:
        run.close()
    assert rc == 0, run.stderr[-3000:]
    print(f"fuzzing took {fuzz_s:.1f} s, ended at rig time {t_end_fuzz / 1e9:.2f} s")
    assert t_end_fuzz < (DURATION_S - FUZZ_MARGIN_S) * 1e9, "fuzzing ran into the end of the run"
    rec = read_recording(tmp_path / "recording.mcap")
    assert not rec.truncated

    def final(service: str) -> dict[str, float]:
        st = [m.message for m in stream(rec, f"stats/{service}")]
        assert st and isinstance(st[-1], ServiceStats)
        return dict(st[-1].values)

    n = per_key
    plant, ft, rs, ctl = final("plant"), final("ft_sensor"), final("robot_server"), \
        final("controller")
    assert plant["invalid"] == n["plant/joint_targets"]
    assert plant["rejected.plant/joint_targets"] == n["plant/joint_targets"]
    assert ft["invalid"] == n["plant/truth"]
    assert ft["rejected.plant/truth"] == n["plant/truth"]
    assert rs["invalid"] == n["robot/command"] + n["plant/truth"] + n["ft/wrench"]
    # Every fuzz command is counted; some of the controller's own may be rejected
    # too: stale, because under this load on 2 cores the realtime robot server host
    # can lag its inputs by more than the 200 ms watchdog (measured 0-13 % of them
    # across runs). The bound only catches a server that rejects most valid commands;
    # that none of the fuzz was applied is checked on the robot state below.
    n_ctl = sum(1 for m in stream(rec, "robot/command")
                if isinstance(m.message, VelocityCommand) and m.message.source == "controller")
    extra = rs["rejected.robot/command"] - (n["robot/command"] + N_REJECTED_CMD)
    assert 0 <= extra <= 0.5 * n_ctl, (extra, n_ctl)
    assert rs["rejected.plant/truth"] == n["plant/truth"]
    assert rs["rejected.ft/wrench"] == n["ft/wrench"]
    assert ctl["invalid"] == n["ft/wrench"] + n["robot/state"]
    assert ctl["rejected.ft/wrench"] == n["ft/wrench"]
    assert ctl["rejected.robot/state"] == n["robot/state"]
    # the recorder: its undecodable counts are in the file's run_end metadata
    end = rec.metadata["forcehil.run_end"]
    rinv = {k.split("/", 2)[2]: v for k, v in json.loads(end["invalid"]).items()}
    assert rinv == rec_invalid, (rinv, rec_invalid)
    # rate-limited rejected_message events: present per service and key, <= 1 per s
    ev = Counter()
    for m in stream(rec, "events"):
        e = m.message
        if isinstance(e, Event) and e.kind == "rejected_message":
            ev[(e.source, e.detail.split(" on ")[1].split(":")[0])] += 1
    expect_pairs = {("plant", "plant/joint_targets"), ("ft_sensor", "plant/truth"),
                    ("robot_server", "robot/command"), ("robot_server", "plant/truth"),
                    ("robot_server", "ft/wrench"), ("controller", "ft/wrench"),
                    ("controller", "robot/state")}
    assert expect_pairs <= set(ev), ev
    assert max(ev.values()) <= DURATION_S + 1
    # no motion from a fuzz command: every applied command is one of the controller's
    # (the recorder keeps well-formed messages of another type that fuzz put on a key)
    ctl_seqs = {m.message.seq for m in stream(rec, "robot/command")
                if isinstance(m.message, VelocityCommand) and m.message.source == "controller"}
    states = [m.message for m in stream(rec, "robot/state") if isinstance(m.message, RobotState)
              and m.message.source == "robot_server"]
    applied = {s.last_command_seq for s in states} - {-1}
    assert applied <= ctl_seqs
    # Never a protective stop (no runaway, no force spike). A watchdog stop may occur
    # when the fuzz load starves the hosts so the controller's commands come late: the
    # safe reaction, and it resumes with the next valid command.
    assert {s.mode for s in states} <= {"running", "watchdog_stop"}
    assert states[-1].mode == "running" or states[-1].last_command_seq >= 0
    wd_stops = sum(1 for m in stream(rec, "events") if isinstance(m.message, Event)
                   and m.message.kind == "watchdog_stop")
    assert max(max(abs(x) for x in s.commanded_twist[:3]) for s in states) <= 0.25
    print(json.dumps({"payloads": len(plan), "per_key": n, "rejected_commands": N_REJECTED_CMD,
                      "controller_cmds_rejected": extra, "watchdog_stops": wd_stops,
                      "controller_cmds": n_ctl,
                      "fuzz_wall_s": round(fuzz_s, 2), "plan_s": round(plan_s, 1),
                      "kinds": dict(kinds),
                      "recorder_invalid": rec_invalid, "rejected_events": {
                          f"{a}:{b}": c for (a, b), c in ev.items()}}))
