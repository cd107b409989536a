"""The realtime policy: asked per service, granted or refused, and said truthfully."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from services.runtime.rtpolicy import DEFAULT_PRIORITIES, RealtimePolicy, apply_policy, policy_for


def test_policy_per_service_and_opt_out(monkeypatch: pytest.MonkeyPatch) -> None:
    p = policy_for("ft_sensor", env={}, cpu_count=8)
    assert p.priority == DEFAULT_PRIORITIES["ft_sensor"] > DEFAULT_PRIORITIES["plant"]
    assert p.lock_memory and p.cpus == tuple(range(1, 8))
    # two CPUs: no FIFO unless forced (it would starve the rest of the rig)
    assert policy_for("ft_sensor", env={}, cpu_count=2) == RealtimePolicy()
    assert policy_for("ft_sensor", env={"FORCEHIL_RT": "1"}, cpu_count=2).priority == 45
    assert policy_for("robot_server", env={"FORCEHIL_NO_RT": "1"}) == RealtimePolicy()
    monkeypatch.setenv("FORCEHIL_NO_RT", "1")
    assert apply_policy(RealtimePolicy()).endswith("none asked (FORCEHIL_NO_RT)")
    monkeypatch.delenv("FORCEHIL_NO_RT")
    assert "only with more than 2 CPUs" in apply_policy(RealtimePolicy())


@pytest.mark.parametrize("bad", [0, 100])
def test_bad_priority_is_refused_naming_the_field(bad: int) -> None:
    with pytest.raises(ValueError, match="priority"):
        RealtimePolicy(priority=bad)


def test_what_is_said_is_what_was_granted() -> None:
    # In a child (the policy sticks to the process): the line says SCHED_FIFO exactly
    # when the kernel reports it, and otherwise why not.
    code = (
        "import json, os\n"
        "from services.runtime.rtpolicy import RealtimePolicy, apply_policy\n"
        "line = apply_policy(RealtimePolicy(priority=10, lock_memory=True, cpus=(0,)))\n"
        "print(json.dumps({'line': line, 'fifo': os.sched_getscheduler(0) == os.SCHED_FIFO,"
        " 'cpus': sorted(os.sched_getaffinity(0))}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True, env={**os.environ, "PYTHONPATH": os.getcwd()})
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert ("SCHED_FIFO 10" in r["line"]) == r["fifo"], r
    assert ("CPUs [0]" in r["line"]) == (r["cpus"] == [0]), r
    if not r["fifo"]:
        assert "refused" in r["line"], r


def test_a_started_process_gets_the_policy_or_says_why_not() -> None:
    from services.runtime.rtpolicy import apply_to_process

    assert apply_to_process(os.getpid(), RealtimePolicy()).startswith("default scheduler")
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"],
                             stdin=subprocess.PIPE)
    try:
        said = apply_to_process(child.pid, RealtimePolicy(priority=10))
        got = os.sched_getscheduler(child.pid)
        # Granted (CAP_SYS_NICE) or refused, the line says which, and it is the truth.
        assert (said == "SCHED_FIFO 10") == (got == os.SCHED_FIFO), (said, got)
        assert said == "SCHED_FIFO 10" or "refused" in said
    finally:
        child.communicate(b"", timeout=30)
    assert apply_to_process(child.pid, RealtimePolicy(priority=10)).startswith(
        "default scheduler (process")
