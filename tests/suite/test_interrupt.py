"""An interrupted suite with a swapped controller leaves no process behind and a partial report.

Issue 18: ``timeout 70 forcehil suite --controller ... --quick`` left two controller
processes running and no report. ``timeout`` signals the launcher's whole process
group (the pool's workers too); ``kill PID`` signals the launcher alone. Both are
tried. Readiness is polled (the first progress line, then a later run's controller
log in the out dir), never a fixed sleep.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
P_CONTROLLER = f"{sys.executable} {REPO / 'tests' / 'robustness' / 'p_controller.py'}"

pytestmark = pytest.mark.integration


def _wait_for(cond: Callable[[], bool], timeout_s: float, proc: subprocess.Popen[bytes],
              what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if proc.poll() is not None:
            pytest.fail(f"the suite exited ({proc.returncode}) before {what}")
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout_s:.0f} s: {what}")
        time.sleep(0.1)


def _mentions(needles: tuple[str, ...]) -> dict[int, str]:
    """Processes (not this one) whose cmdline or environment mentions a needle."""
    found: dict[int, str] = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as f:
                if f.read().rsplit(b")", 1)[1].split()[0] == b"Z":
                    continue  # a zombie runs nothing
            cmdline = Path(f"/proc/{entry.name}/cmdline").read_bytes()
            environ = Path(f"/proc/{entry.name}/environ").read_bytes()
        except OSError:
            continue  # gone meanwhile, or not ours to read
        blob = cmdline + b"\0" + environ
        if any(n.encode() in blob for n in needles):
            found[int(entry.name)] = cmdline.replace(b"\0", b" ").decode(errors="replace")
    return found


@pytest.mark.parametrize("target", ["pid", "group"])
def test_interrupted_suite_leaves_no_process_and_a_partial_report(tmp_path: Path,
                                                                  target: str) -> None:
    rig = f"suiteint-{target}-{os.getpid()}"
    out = tmp_path / "suite_out"
    cmd = [sys.executable, "-m", "services.apps.cli", "suite", "--controller", P_CONTROLLER,
           "--quick", "--duration", "8", "--set", "plant=spring1d", "--set", f"rig={rig}",
           "--jobs", "2", "--out", str(out)]
    err = (tmp_path / "stderr.txt").open("wb")
    # A session of its own: "group" then signals the suite's group as `timeout` does.
    proc = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=err, stderr=err,
                            start_new_session=True)
    try:
        runs = out / "runs"
        # metrics.json appears before the suite has judged the run: the run has
        # finished for the suite when its progress line is out.
        log = tmp_path / "stderr.txt"
        _wait_for(lambda: "[1/" in log.read_text(errors="replace"), 300, proc,
                  "a first run finished")
        done = {p.parent for p in runs.glob("*/metrics.json")}

        def in_flight() -> bool:
            return any(p.parent.parent not in done
                       for p in runs.glob("*/logs/controller.log"))

        _wait_for(in_flight, 120, proc, "a later run's controller started")
        assert _mentions((rig,)), "no process of the run found: the check would be blind"
        if target == "group":
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            proc.send_signal(signal.SIGTERM)
        rc = proc.wait(120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
        err.close()
    stderr = (tmp_path / "stderr.txt").read_text(errors="replace")
    assert rc == 128 + signal.SIGTERM, stderr[-3000:]
    left = _mentions((rig, str(out)))
    assert not left, f"left running: {left}"
    assert "partial report" in stderr, stderr[-3000:]
    d = json.loads((out / "suite.json").read_text())
    assert d["partial"] is True and d["finished_runs"] >= 1 and d["passed"] is None
    assert d["baseline"] is not None or any(d["sweeps"].values()) or d["stability_map"]
    assert "PARTIAL: the suite was interrupted" in (out / "suite.md").read_text()
