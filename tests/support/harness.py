"""Start service hosts as subprocesses, record a rig's traffic, run a lockstep master.

Used by the integration tests and ``benchmarks/bench_runtime.py``; the
launcher may use it too. Every process started here is ended by its PID.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import zenoh

from protocol import PREFIX, Message, decode_any, validate_rig
from services.runtime.zenoh_session import ZenohOptions

__all__ = ["HostProcess", "Recorder", "host_command", "start_hosts"]

#: keys the runtimes themselves publish (not part of the cores' streams)
RUNTIME_TOPICS = ("clock/", "stats/")


def host_command(factory: str, kwargs: Mapping[str, object], rig: str, runtime: str,
                 options: ZenohOptions, extra: Sequence[str] = ()) -> list[str]:
    """The ``python -m tests.support.host_main`` command line for one core."""
    cmd = [sys.executable, "-m", "tests.support.host_main", "--factory", factory,
           "--kwargs", json.dumps(dict(kwargs)), "--rig", rig, "--runtime", runtime,
           "--mode", options.mode]
    for e in options.connect:
        cmd += ["--connect", e]
    for e in options.listen:
        cmd += ["--listen", e]
    return cmd + list(extra)


@dataclass
class HostProcess:
    name: str
    proc: subprocess.Popen[bytes]

    def stderr_text(self) -> str:
        if self.proc.stderr is None:
            return ""
        return self.proc.stderr.read().decode(errors="replace") if self.proc.poll() is not None \
            else ""


@contextmanager
def start_hosts(commands: Mapping[str, list[str]], env: Mapping[str, str] | None = None,
                stop_timeout_s: float = 10.0) -> Iterator[dict[str, HostProcess]]:
    """Start each command; on exit terminate (then kill) every one still running, by PID."""
    procs: dict[str, HostProcess] = {}
    full_env = dict(os.environ)
    full_env.update(env or {})
    try:
        for name, cmd in commands.items():
            p = subprocess.Popen(cmd, env=full_env, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE)
            procs[name] = HostProcess(name, p)
        yield procs
    finally:
        for hp in procs.values():
            if hp.proc.poll() is None:
                hp.proc.terminate()
        deadline = time.monotonic() + stop_timeout_s
        for hp in procs.values():
            try:
                hp.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                hp.proc.kill()
                hp.proc.wait(5)
            for f in (hp.proc.stdout, hp.proc.stderr):
                if f is not None:
                    f.close()


@dataclass
class Recorder:
    """Records every message of a rig, per key, as decoded messages, in arrival order."""

    session: zenoh.Session
    rig: str
    by_key: dict[str, list[Message]] = field(default_factory=dict)
    cond: threading.Condition = field(default_factory=threading.Condition)

    def __post_init__(self) -> None:
        validate_rig(self.rig)
        self._prefix = f"{PREFIX}/{self.rig}/"
        self._sub = self.session.declare_subscriber(self._prefix + "**", self._handle)

    def _handle(self, sample: zenoh.Sample) -> None:
        k = str(sample.key_expr)
        try:
            m = decode_any(sample.payload.to_bytes())
        except ValueError:  # DecodeError: garbage on the bus is not part of the stream
            return
        with self.cond:
            self.by_key.setdefault(k, []).append(m)
            self.cond.notify_all()

    def close(self) -> None:
        self._sub.undeclare()

    def data(self) -> dict[str, list[Message]]:
        """The cores' streams (runtime keys ``clock/`` and ``stats/`` left out)."""
        with self.cond:
            return {k: list(v) for k, v in self.by_key.items()
                    if not k[len(self._prefix):].startswith(RUNTIME_TOPICS)}

    def wait_counts(self, counts: Mapping[str, int], timeout_s: float) -> bool:
        """Wait until at least ``counts[key]`` messages were seen on each key."""
        with self.cond:
            return self.cond.wait_for(
                lambda: all(len(self.by_key.get(k, ())) >= n for k, n in counts.items()),
                timeout=timeout_s)
