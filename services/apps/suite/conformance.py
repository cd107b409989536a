"""``forcehil check-controller CMD``: does a swapped controller process follow PROTOCOL.md?

The checker is the rig: it opens its own Zenoh session (peer, multicast scouting
off, listening on a free ``tcp/127.0.0.1`` port), starts CMD with the
environment of PROTOCOL.md ("How a controller process learns where to
connect") and plays the F/T sensor itself, publishing synthetic
:class:`~protocol.WrenchSample` messages. Checks, in order:

- ``alive``: the process declares ``forcehil/<rig>/alive/controller`` (a lockstep
  run waits for it and fails without it: a failure here too);
- ``subscribes``: a subscriber matches ``forcehil/<rig>/ft/wrench`` (Zenoh
  matching status of the checker's publisher) within the start timeout;
- ``answers``: every sample gets exactly one command with ``in_reply_to`` = its seq;
- ``valid``: every reply decodes as a VelocityCommand (``protocol.decode``), its
  ``seq`` counts 0, 1, 2 ... per process, ``watchdog_ns`` > 0, and the twist is
  within the rig robot's speed limits;
- ``accepted by the robot server``: every command, in arrival order, goes through
  the robot server's own checks (a :class:`RobotServerCore` of the scenario, the
  code ``forcehil run`` uses), handled at the instant of the sample it answers, as
  in lockstep; any command it rejects (``future``, ``stale``, ``out_of_order``,
  ``over_limit``, ``malformed``) fails the check, naming the rule;
- ``latency``: every reply arrives within the budget (the sensor period, at least
  20 ms of wall time) — what a realtime rig allows before the robot's next ticks;
- ``dropped sample``: one sample is never sent (seq and sample_ns jump as behind
  a lossy link); the controller answers the next one and keeps going;
- ``sample clock``: the samples are on a regular ``sample_ns`` grid but published
  with irregular wall gaps, and the whole sequence is sent again after a restart
  with *different* wall gaps: a controller that takes dt from ``sample_ns`` answers
  both identically, one that reads its own clock does not;
- ``restart``: the process is killed (SIGTERM to its process group, SIGKILL after
  a grace), its liveliness token disappears, and a fresh start answers again.

Every check ``forcehil run`` enforces is a failure here, never a warning.
Every wait is bounded; the process group is always killed at the end.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from services.launch.children import start_command, stop_group

__all__ = ["CheckResult", "ConformanceReport", "check_controller", "format_report",
           "sample_forces"]

GRACE_S = 3.0


@dataclass(frozen=True)
class CheckResult:
    """One check: passed, whether a failure only warns, and what was seen."""

    name: str
    passed: bool
    detail: str
    warning_only: bool = False


@dataclass
class ConformanceReport:
    cmd: str
    checks: list[CheckResult] = field(default_factory=list)
    log_tail: str = ""

    @property
    def passed(self) -> bool:
        return all(c.passed or c.warning_only for c in self.checks)

    def add(self, name: str, passed: bool, detail: str, warning_only: bool = False) -> None:
        self.checks.append(CheckResult(name, passed, detail, warning_only))

    def get(self, name: str) -> CheckResult | None:
        return next((c for c in self.checks if c.name == name), None)


def format_report(r: ConformanceReport) -> str:
    """The report a user reads: one line per check, then the verdict."""
    lines = [f"check-controller: {r.cmd}"]
    for c in r.checks:
        mark = "PASS" if c.passed else ("WARN" if c.warning_only else "FAIL")
        lines.append(f"  {mark:4s} {c.name}: {c.detail}")
    lines.append("conforms to PROTOCOL.md" if r.passed else "DOES NOT conform to PROTOCOL.md")
    if not r.passed and r.log_tail:
        lines.append("--- controller output (tail) ---")
        lines.append(r.log_tail)
    return "\n".join(lines)


def sample_forces(n: int, F_d: float) -> list[float]:
    """The pressing force of the synthetic samples: free space, contact, overshoot, settle.

    Deterministic and varied, so a controller's integral and derivative terms
    both act (identical answers in two passes then mean identical time handling).
    """
    out = []
    for k in range(n):
        if k < n // 5:
            out.append(0.0)
        else:
            u = (k - n // 5) / max(1, n - n // 5)
            out.append(F_d * (1.0 + 0.6 * math.exp(-3 * u) * math.sin(12 * u)) * min(1.0, 4 * u))
    return out


class _Replies:
    """Collects decoded replies (thread-safe, from the Zenoh callback)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)
        self.items: list[tuple[float, Any, str | None]] = []  # (wall, command|None, error)

    def __call__(self, sample: Any) -> None:
        from protocol import DecodeError, VelocityCommand, decode

        now = time.monotonic()
        try:
            cmd: Any = decode(bytes(sample.payload.to_bytes()), VelocityCommand)
            err = None
        except DecodeError as exc:
            cmd, err = None, str(exc)
        with self.cond:
            self.items.append((now, cmd, err))
            self.cond.notify_all()

    def wait_reply(self, seq: int, timeout_s: float) -> tuple[float, Any] | None:
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while True:
                for w, c, _ in self.items:
                    if c is not None and c.in_reply_to == seq:
                        return w, c
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)

    def snapshot(self) -> list[tuple[float, Any, str | None]]:
        with self.lock:
            return list(self.items)

    def clear(self) -> None:
        with self.lock:
            self.items.clear()


def _start(cmd: str, env: dict[str, str], log: Any) -> subprocess.Popen[bytes]:
    # Its own session, so the whole process group can be stopped (services/child.py).
    return start_command(cmd, env, log)


def _stop(p: subprocess.Popen[bytes], grace_s: float = GRACE_S) -> None:
    stop_group(p, grace_s)


def _exit_detail(code: int | None) -> str:
    if code == 0:
        return "exited cleanly (status 0) on SIGTERM"
    if code == -signal.SIGTERM:
        return "ended by SIGTERM (status -15: no handler, or it re-raised)"
    if code == -signal.SIGKILL:
        return f"still running {GRACE_S:g} s after SIGTERM: SIGKILLed"
    return f"exited with status {code} on SIGTERM"


def _matching(pub: Any) -> bool:
    """Whether a subscriber matches ``pub`` (zenoh's stubs and runtime disagree on the type)."""
    st: Any = pub.matching_status
    return bool(getattr(st, "matching", st))


def _wait(pred: Any, timeout_s: float, poll_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll_s)
    return bool(pred())


@dataclass(frozen=True)
class _Pass:
    """What one pass of the sample sequence saw."""

    answered: dict[int, tuple[float, Any]]  # sample seq -> (latency wall s, command)
    missing: list[int]
    extra: int
    invalid: list[str]
    bad_seq: str | None
    sent: list[int]
    #: Commands the robot server rejected, and the first rejection of each rule.
    rejected: int = 0
    commands: int = 0
    rules: dict[str, str] = field(default_factory=dict)


class _RobotValidation:
    """The robot server's acceptance of a command stream: ``RobotServerCore`` itself.

    Each pass is a fresh robot (a run starts one); a command is handled at the
    instant of the sample it answers (what lockstep does), and the robot's timers
    run in between, so the checks made when the command link delivers a command
    (``out_of_order``, ``stale``) apply as in a run.
    """

    def __init__(self, scenario: Any, start_ns: int) -> None:
        from services.assembly import build_core
        from services.robot_server.core import RobotServerCore

        core = build_core("robot_server", scenario, "lockstep")
        assert isinstance(core, RobotServerCore)
        self.core = core
        self.now_ns = start_ns
        core.start(start_ns)
        self.rejected = 0
        self.fed = 0
        self.rules: dict[str, str] = {}

    def _advance(self, until_ns: int) -> None:
        # Bounded: the robot wakes at least once per control period.
        for _ in range(10_000_000):
            t = self.core.next_wakeup_ns()
            if t is None or t > until_ns:
                break
            self.core.on_timer(t)

    def feed(self, cmd: Any, at_ns: int) -> None:
        from protocol import Topic

        self.fed += 1
        self.now_ns = max(self.now_ns, at_ns)
        self._advance(self.now_ns)
        before = self.core.reject_reasons.total()
        self.core.on_message(Topic.COMMAND, cmd, self.now_ns)
        self._note(before)

    def finish(self, margin_ns: int) -> None:
        before = self.core.reject_reasons.total()
        self._advance(self.now_ns + margin_ns)
        self._note(before)

    def _note(self, before: int) -> None:
        n = self.core.reject_reasons.total() - before
        if n:
            self.rejected += n
            rule = self.core.last_rejection.split(":", 1)[0]
            self.rules.setdefault(rule, self.core.last_rejection)


#: What to do about each of the robot server's rules (PROTOCOL.md "Timing contract").
_RULE_HINTS = {
    "future": "stamp_ns is ahead of the rig's time: put the stamp_ns of the sample you "
              "answer, not your own clock",
    "stale": "stamp_ns is older than the last applied command's or than watchdog_ns: put "
             "the stamp_ns of the sample you answer",
    "out_of_order": "seq must count 0, 1, 2 ... per process",
    "over_limit": "the twist is far above the robot's speed limits",
    "malformed": "a field is out of its range (twist finite, accel_m_s2 >= 0, "
                 "watchdog_ns > 0, ints)",
}


def check_controller(
    cmd: str,
    *,
    scenario: str = "default",
    n_samples: int = 40,
    drop_index: int = 17,
    start_timeout_s: float = 20.0,
    reply_timeout_s: float = 0.5,
    budget_ms: float | None = None,
    seed: int = 7,
    rig: str | None = None,
    log_path: str | None = None,
) -> ConformanceReport:
    """Run the conformance checks of the module doc against ``cmd``."""
    # Long: the checks share one session, one sample publisher and the
    # processes they start; each phase is a nested function over that state, read in order.
    import zenoh

    from protocol import Topic, WrenchSample, encode, key, liveliness_key
    from services.config.scenario import load_scenario
    from services.launch.environment import task_env
    from services.runtime.zenoh_session import (
        LivelinessWatcher,
        ZenohOptions,
        free_tcp_endpoint,
        open_session,
    )

    s = load_scenario(scenario)
    period_ns = round(s.robot.sensor.period_ms * 1e6)
    budget_s = (budget_ms if budget_ms is not None else max(20.0, s.robot.sensor.period_ms)) / 1e3
    max_speed = s.robot.server.max_tool_speed_m_s
    rig = rig or f"check{os.getpid()}"
    report = ConformanceReport(cmd)
    endpoint = free_tcp_endpoint()
    opts = ZenohOptions(mode="peer", listen=(endpoint,))
    env = dict(os.environ)
    env.update({"FORCEHIL_RIG": rig, "FORCEHIL_ZENOH_MODE": "peer",
                "FORCEHIL_ZENOH_CONNECT": endpoint, "FORCEHIL_ZENOH_LISTEN": "",
                "FORCEHIL_RUNTIME": "realtime", **task_env(s)})
    env.pop("FORCEHIL_ZENOH_CONFIG", None)
    forces = sample_forces(n_samples, s.desired_force_N)
    rng = np.random.default_rng(seed)
    # Irregular wall gaps, different for the two passes (the clock check).
    gaps = [rng.uniform(0.002, 0.06, n_samples), rng.uniform(0.002, 0.06, n_samples)[::-1]]
    log_file = log_path or os.devnull
    replies = _Replies()

    with open(log_file, "ab") as log, open_session(opts) as session, \
            LivelinessWatcher(session, rig) as alive:
        sub = session.declare_subscriber(key(rig, Topic.COMMAND), replies)
        pub = session.declare_publisher(key(rig, Topic.WRENCH),
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        procs: list[subprocess.Popen[bytes]] = []
        try:
            def start_and_wait(tag: str) -> bool:
                try:
                    p = _start(cmd, env, log)
                except OSError as exc:
                    report.add(f"subscribes ({tag})", False, str(exc))
                    return False
                procs.append(p)
                t0 = time.monotonic()
                matched = _wait(lambda: _matching(pub) or p.poll() is not None,
                                start_timeout_s)
                if p.poll() is not None:
                    report.add(f"subscribes ({tag})", False,
                               f"process exited with status {p.returncode} before subscribing")
                    return False
                ok = matched and _matching(pub)
                report.add(f"subscribes ({tag})", ok,
                           f"a subscriber matched {key(rig, Topic.WRENCH)} after "
                           f"{time.monotonic() - t0:.2f} s" if ok else
                           f"no subscriber on {key(rig, Topic.WRENCH)} within "
                           f"{start_timeout_s:g} s")
                live = alive.wait_for(["controller"], timeout_s=2.0)
                report.add(f"alive ({tag})", live,
                           f"liveliness token {liveliness_key(rig, 'controller')}"
                           + ("" if live else " not declared within 2 s (PROTOCOL.md "
                              "'Transport': required in lockstep, where forcehil run waits "
                              "for it and fails without it)"))
                # A matched subscriber may still be completing its route set-up.
                time.sleep(0.2)
                return ok

            def one_pass(k0: int, seq0: int, wall_gaps: np.ndarray) -> _Pass:
                replies.clear()
                sent: list[int] = []
                answered: dict[int, tuple[float, Any]] = {}
                missing: list[int] = []
                for i in range(n_samples):
                    seq = seq0 + i
                    if i == drop_index:
                        continue  # the dropped sample: seq and sample_ns jump
                    time.sleep(float(wall_gaps[i]))
                    sample_ns = (k0 + i) * period_ns
                    # The stamp_of map below holds the same stamps.
                    msg = WrenchSample(seq=seq, stamp_ns=sample_ns + 1_000_000,
                                       source="ft_sensor", sample_ns=sample_ns,
                                       force_N=(0.0, 0.0, -forces[i]),
                                       torque_Nm=(0.0, 0.0, 0.0))
                    t_pub = time.monotonic()
                    pub.put(encode(msg))
                    sent.append(seq)
                    got = replies.wait_reply(seq, reply_timeout_s)
                    if got is None:
                        missing.append(seq)
                    else:
                        answered[seq] = (got[0] - t_pub, got[1])
                time.sleep(0.2)  # late or extra replies
                items = replies.snapshot()
                robot = _RobotValidation(s, k0 * period_ns)
                stamp_of = {seq0 + i: (k0 + i) * period_ns + 1_000_000 for i in range(n_samples)}
                for _, c, _ in items:
                    if c is not None:
                        robot.feed(c, stamp_of.get(c.in_reply_to, robot.now_ns))
                robot.finish(2 * period_ns)
                invalid = [e for _, c, e in items if c is None and e]
                cmds = [c for _, c, _ in items if c is not None]
                counts: dict[int, int] = {}
                for c in cmds:
                    counts[c.in_reply_to] = counts.get(c.in_reply_to, 0) + 1
                extra = sum(n - 1 for n in counts.values() if n > 1) + sum(
                    n for r, n in counts.items() if r not in sent)
                seqs = [c.seq for c in cmds]
                bad_seq = None
                if seqs and seqs != list(range(seqs[0], seqs[0] + len(seqs))):
                    bad_seq = f"command seq not +1 per message: {seqs[:8]}..."
                elif seqs and seqs[0] != 0:
                    bad_seq = f"first command seq is {seqs[0]}, not 0"
                for c in cmds:
                    v = float(np.linalg.norm(c.twist[:3]))
                    if c.watchdog_ns <= 0:
                        invalid.append(f"watchdog_ns {c.watchdog_ns} <= 0")
                        break
                    if v > max_speed:
                        invalid.append(f"tool speed {v:.3f} m/s above the robot's "
                                       f"{max_speed:g} m/s")
                        break
                return _Pass(answered, missing, extra, invalid, bad_seq, sent,
                             robot.rejected, robot.fed, robot.rules)

            def judge_pass(tag: str, ps: _Pass) -> None:
                n = len(ps.sent)
                report.add(f"answers every sample ({tag})", not ps.missing and not ps.extra,
                           f"{len(ps.answered)}/{n} answered"
                           + (f", no reply to seq {ps.missing[:6]}" if ps.missing else "")
                           + (f", {ps.extra} extra or duplicate replies" if ps.extra else ""))
                report.add(f"valid commands ({tag})", not ps.invalid and ps.bad_seq is None,
                           "all decode as VelocityCommand with sane fields" if not ps.invalid
                           and ps.bad_seq is None else "; ".join([*ps.invalid[:3],
                                                                   *([ps.bad_seq] if ps.bad_seq
                                                                     else [])]))
                report.add(f"accepted by the robot server ({tag})", ps.rejected == 0,
                           "the robot server's own checks (as in forcehil run) accept every "
                           "command" if not ps.rejected else
                           f"the robot server rejects {ps.rejected} of the {ps.commands} "
                           "commands: " + "; ".join(
                               f"rule {rule!r}: {example} ({_RULE_HINTS.get(rule, '')}; "
                               "PROTOCOL.md 'Timing contract')"
                               for rule, example in sorted(ps.rules.items())))
                lat = [v[0] for v in ps.answered.values()]
                if lat:
                    worst = max(lat)
                    report.add(f"latency ({tag})", worst <= budget_s,
                               f"reply latency median {1e3 * float(np.median(lat)):.1f} ms, "
                               f"max {1e3 * worst:.1f} ms (budget {1e3 * budget_s:.0f} ms)")
                after = [q for q in ps.sent if q > ps.sent[0] + drop_index - 1]
                ok_after = bool(after) and all(q in ps.answered for q in after)
                report.add(f"survives a dropped sample ({tag})", ok_after,
                           f"answered all {len(after)} samples after the dropped one" if ok_after
                           else "stopped answering after the dropped sample")

            if not start_and_wait("first start"):
                return report
            pass1 = one_pass(1000, 0, gaps[0])
            judge_pass("first start", pass1)

            p = procs[-1]
            _stop(p)
            gone = _wait(lambda: "controller" not in alive.alive(), 5.0)
            report.add("killed", p.poll() is not None,
                       _exit_detail(p.returncode)
                       + ("" if gone else "; liveliness token still present"))

            if not start_and_wait("restart"):
                return report
            # The sensor did not restart: its seq and sample_ns go on.
            k1 = 1000 + n_samples + 10
            pass2 = one_pass(k1, n_samples + 10, gaps[1])
            judge_pass("restart", pass2)

            report.add(*_compare_passes(pass1, pass2))
        finally:
            for p in procs:
                _stop(p)
            sub.undeclare()
            pub.undeclare()
    if log_path:
        with contextlib.suppress(OSError), open(log_path, "rb") as f:
            report.log_tail = f.read()[-2000:].decode(errors="replace")
    return report


def _compare_passes(a: _Pass, b: _Pass, rtol: float = 1e-6, atol: float = 1e-9
                    ) -> tuple[str, bool, str]:
    """Same samples (relative to each pass), different wall timing: same answers?"""
    name = "uses sample_ns for time"
    pa = [a.answered.get(q) for q in a.sent]
    pb = [b.answered.get(q) for q in b.sent]
    pairs = [(x[1].twist, y[1].twist) for x, y in zip(pa, pb, strict=False)
             if x is not None and y is not None]
    if len(pairs) < 5:
        return name, False, "too few answered samples in both passes to compare"
    worst = 0.0
    first_bad = None
    for i, (ta, tb) in enumerate(pairs):
        d = max(abs(u - v) - rtol * max(abs(u), abs(v)) for u, v in zip(ta, tb, strict=True))
        if d > atol and first_bad is None:
            first_bad = i
        worst = max(worst, d)
    if first_bad is None:
        return name, True, (f"{len(pairs)} commands identical across two passes with "
                            "different wall-clock timing")
    return name, False, (f"commands differ between two passes of the same samples with "
                         f"different wall timing (first at sample {first_bad}, by up to "
                         f"{worst:.3g}): the controller reads its own clock, not sample_ns")
