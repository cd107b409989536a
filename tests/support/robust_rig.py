"""Helpers of the robustness tests: a real ``forcehil run`` as a subprocess, watched
over Zenoh from this process, and its children found by PID.

The test's own Zenoh peer is the hub every process of the run connects to
(``--connect``), so the test sees the rig's traffic (readiness: the start tick,
contact in the wrench samples) without fixed sleeps. Only 127.0.0.1, multicast
scouting off.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from protocol import ClockTick, DecodeError, WrenchSample, decode
from services.runtime.realtime import START_T0_KEY
from services.runtime.zenoh_session import ZenohOptions, free_tcp_endpoint

REPO = Path(__file__).resolve().parents[2]
#: spring1d, tool starting on the surface: in contact within a second, cheap physics.
BASE_SET = ("plant=spring1d", "motion.start_height_m=0.0")
WATCHDOG_NS = 200_000_000  # the nvts_ur5 controller's speedl watchdog (ControllerSpec)
ROBOT_PERIOD_NS = 8_000_000  # UR5 CB3
SENSOR_PERIOD_NS = 50_000_000  # ur5_50ms
LINK_DELAY_NS = 1_000_000  # default scenario's command link
FORCE_LIMIT_N = 50.0


def children(pid: int) -> list[int]:
    out: list[int] = []
    task_dir = Path(f"/proc/{pid}/task")
    if not task_dir.exists():
        return out
    for task in task_dir.iterdir():
        try:
            out += [int(x) for x in (task / "children").read_text().split()]
        except OSError:
            continue
    return out


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@dataclass
class Watch:
    """What the hub session saw of the run (written from zenoh threads)."""

    t0_ns: int | None = None
    last_sample: WrenchSample | None = None
    max_force_N: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock)


class Run:
    """``forcehil run default ...`` in a subprocess, connected to this process's hub."""

    def __init__(self, out: Path, runtime: str, duration_s: float, *extra: str,
                 controller: str | None = None, cfg: str | None = None,
                 router: bool = False, flags: tuple[str, ...] = ()) -> None:
        self.out = out
        self.hub = free_tcp_endpoint()
        self.watch = Watch()
        # router=True: the hub is a Zenoh router and every rig process a client of it
        # (the topology the secure profile needs, docs/security.md).
        opts = ZenohOptions(mode="router" if router else "peer", listen=(self.hub,),
                            cfg_file=cfg)
        self.session = zenoh.open(opts.to_config())
        self._subs = [
            self.session.declare_subscriber("forcehil/default/clock/tick", self._on_tick),
            self.session.declare_subscriber("forcehil/default/ft/wrench", self._on_wrench),
        ]
        cmd = [sys.executable, "-m", "services.apps.cli", "run", "default", "--runtime", runtime,
               "--duration", str(duration_s), "--out", str(out), "--quiet",
               "--connect", self.hub, *flags]
        for s in (*BASE_SET, *extra):
            cmd += ["--set", s]
        if controller:
            cmd += ["--controller", controller]
        if cfg:
            cmd += ["--cfg", cfg]
        if router:
            cmd += ["--mode", "client"]
        self.popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=REPO)
        self.stdout = ""
        self.stderr = ""

    def _on_tick(self, sample: zenoh.Sample) -> None:
        try:
            t = decode(sample.payload.to_bytes(), ClockTick)
        except DecodeError:
            return
        if t.round == 0 and START_T0_KEY in t.manifest:
            with self.watch.lock:
                self.watch.t0_ns = t.manifest[START_T0_KEY]

    def _on_wrench(self, sample: zenoh.Sample) -> None:
        try:
            w = decode(sample.payload.to_bytes(), WrenchSample)
        except DecodeError:
            return
        with self.watch.lock:
            self.watch.last_sample = w
            self.watch.max_force_N = max(self.watch.max_force_N, -w.force_N[2])

    def wait_until(self, pred: Callable[[Watch], bool], timeout_s: float = 90.0) -> None:
        """Poll (bounded) until ``pred(watch)``; fails if the run ended first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.popen.poll() is not None:
                self.communicate()
                raise AssertionError(f"run ended early ({self.popen.returncode}):\n"
                                     f"{self.stderr[-3000:]}")
            with self.watch.lock:
                if pred(self.watch):
                    return
            time.sleep(0.01)
        raise AssertionError("readiness condition not reached")

    def wait_contact(self, min_sample_s: float, force_N: float = 1.0) -> None:
        """Until the sensor reports contact (pressing force > force_N) after min_sample_s."""
        def ready(w: Watch) -> bool:
            return (w.last_sample is not None and w.last_sample.sample_ns >= min_sample_s * 1e9
                    and -w.last_sample.force_N[2] > force_N)
        self.wait_until(ready)

    def service_pid(self, name: str, timeout_s: float = 30.0) -> int:
        """PID of the child running service ``name`` (the --controller shell's child too)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for c in children(self.popen.pid):
                line = cmdline(c)
                if f"service {name} " in line:
                    return c
                if name == "controller" and "p_controller.py" in line:
                    # /bin/sh -c CMD: the interpreter is the shell's child (or the shell
                    # itself when it execs the last command).
                    if line.startswith("/bin/sh"):
                        for g in children(c):
                            return g
                    else:
                        return c
            time.sleep(0.05)
        raise AssertionError(f"no process for service {name}")

    def kill(self, name: str) -> tuple[int, int]:
        """SIGKILL service ``name``; returns (its pid, CLOCK_MONOTONIC ns of the kill)."""
        pid = self.service_pid(name)
        t = time.monotonic_ns()
        os.kill(pid, signal.SIGKILL)
        return pid, t

    def communicate(self, timeout_s: float = 90.0) -> int:
        try:
            out, err = self.popen.communicate(timeout=timeout_s)
            self.stdout, self.stderr = out.decode(errors="replace"), err.decode(errors="replace")
        finally:
            if self.popen.poll() is None:
                self.popen.kill()
                self.popen.wait()
        return self.popen.returncode

    def close(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait()
        for s in self._subs:
            s.undeclare()
        self.session.close()


def stream(rec: Any, suffix: str) -> list[Any]:
    """Recorded messages on ``forcehil/default/<suffix>`` (RecordedMessage objects)."""
    k = f"forcehil/default/{suffix}"
    return [m for m in rec if m.topic == k]
