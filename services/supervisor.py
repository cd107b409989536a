"""Networked runs: one OS process per service, supervised from the launcher.

Two halves:

* :func:`service_main` — what ``forcehil service NAME`` runs inside one process
  (a core under a :class:`~services.runtime.service_host.ServiceHost`, the
  recorder, or the realtime start supervisor ``clock`` used by the compose file);
* :func:`run_networked` — what ``forcehil run --runtime lockstep|realtime`` does:
  start every service as a child process (its own session, its own log file),
  wait until all are live, drive or start the run, watch for deaths, wait until
  the recorder holds every message, stop everything it started (by PID, process
  group included) and write the outputs.

The same ``forcehil service`` command lines run under ``docker compose``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgpack

from protocol import (
    ClockTick,
    DecodeError,
    Event,
    Topic,
    WrenchSample,
    decode,
    decode_any,
    encode,
    key,
)
from services.child import command_argv, group_alive, no_interrupts, stop_group
from services.config.scenario import Scenario, load_scenario

__all__ = [
    "RECORDER_COUNTS_TOPIC",
    "ServiceProcess",
    "child_command",
    "participant_specs",
    "run_networked",
    "service_main",
    "task_env",
]

#: Recorder's queryable: replies a MessagePack map key -> messages recorded.
RECORDER_COUNTS_TOPIC = "recorder/counts"
SUPERVISOR_NAME = "supervisor"
START_MARGIN_NS = 300_000_000
CONTROLLER_GRACE_S = 30.0


def _rig_key(rig: str, suffix: str) -> str:
    return f"forcehil/{rig}/{suffix}"


# =====================================================================================
# Inside one service process
# =====================================================================================


def _zenoh_options(args: argparse.Namespace) -> Any:
    from services.runtime.zenoh_session import from_args

    return from_args(args)


def _run_core(args: argparse.Namespace, s: Scenario) -> int:
    from services.assembly import build_core
    from services.runtime.service_host import HostOptions, ServiceHost
    from services.runtime.zenoh_session import open_session

    core = build_core(args.name, s, args.runtime)
    opts = HostOptions(
        rig=s.rig,
        runtime=args.runtime,
        wait_timeout_s=args.wait_timeout_s,
        t0_ns=args.t0_ns,
        until_ns=s.duration_ns if args.runtime == "realtime" else None,
        await_external_reply=bool(args.external_controller) and args.name == "robot_server",
        wait_start=args.runtime == "realtime" and args.t0_ns is None,
    )
    with open_session(_zenoh_options(args)) as session:
        host = ServiceHost(core, session, opts)
        _on_signals(host.request_stop)
        return host.run()


def _on_signals(stop: Callable[[], None]) -> None:
    def handler(signum: int, frame: object) -> None:
        stop()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


@dataclass
class _RecorderState:
    t0_ns: int | None = None
    stop: threading.Event = field(default_factory=threading.Event)
    invalid: dict[str, int] = field(default_factory=dict)


def _run_recorder(args: argparse.Namespace, s: Scenario) -> int:
    """Record every message of the rig into ``<out>/recording.mcap``.

    Lockstep: log time = the message's stamp (simulated time), so a lockstep
    recording is identical to an in-process one. Realtime: log time = arrival on
    the rig's time base (from the start tick), so link latency is visible.
    """
    import zenoh

    from services.launcher import _metadata
    from services.recorder.core import RecorderSink, subscription_key
    from services.runtime.service_host import START_T0_KEY
    from services.runtime.zenoh_session import LivelinessWatcher, announce, open_session

    out = Path(args.out or os.environ.get("FORCEHIL_OUT") or f"out/{s.name}")
    out.mkdir(parents=True, exist_ok=True)
    sink = RecorderSink.open(out / "recording.mcap", rig=s.rig,
                             metadata=_metadata(s, args.runtime, 0))
    st = _RecorderState()
    prefix = f"forcehil/{s.rig}/"
    lockstep = args.runtime == "lockstep"

    def on_sample(sample: zenoh.Sample) -> None:
        k = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        try:
            msg = decode_any(payload)
        except DecodeError:
            st.invalid[k] = st.invalid.get(k, 0) + 1
            return
        if isinstance(msg, ClockTick) and msg.round == 0 and START_T0_KEY in msg.manifest:
            st.t0_ns = msg.manifest[START_T0_KEY]
        if lockstep or st.t0_ns is None:
            sink(k, msg, payload)
        else:
            # The start tick itself arrives before t0: nothing is logged before time 0.
            sink.record(k, payload, max(0, time.monotonic_ns() - st.t0_ns))
        # Only the supervisor's stop ends the recording: the lockstep master's stop
        # tick comes before the last messages have necessarily arrived.
        if (k == prefix + Topic.CLOCK_TICK.value and isinstance(msg, ClockTick) and msg.stop
                and msg.source == SUPERVISOR_NAME):
            st.stop.set()

    watcher: LivelinessWatcher | None = None

    def on_query(query: zenoh.Query) -> None:
        try:
            # "alive": the services this recorder sees. In peer mode a token arrives
            # over a direct link only, so a service the recorder sees reaches it:
            # the supervisor starts the run once it sees every one.
            alive = sorted(watcher.alive()) if watcher is not None else []
            body = msgpack.packb({"counts": sink.counts(), "invalid": dict(st.invalid),
                                  "alive": alive})
            query.reply(query.key_expr, body)
        except Exception as exc:  # a failed reply must not kill zenoh's callback thread
            print(f"recorder: counts query failed: {type(exc).__name__}: {exc}", file=sys.stderr)

    with open_session(_zenoh_options(args)) as session:
        sub = session.declare_subscriber(subscription_key(s.rig), on_sample)
        qbl = session.declare_queryable(_rig_key(s.rig, RECORDER_COUNTS_TOPIC), on_query)
        _on_signals(st.stop.set)
        try:
            with LivelinessWatcher(session, s.rig) as watcher, \
                    announce(session, s.rig, "recorder"):
                # Bounded: a lost supervisor leaves at most the run's length plus a margin.
                limit = time.monotonic() + max(60.0, 20.0 * s.duration_s) + 120.0
                while not st.stop.wait(0.1):
                    sink.tick(time.monotonic_ns())
                    if time.monotonic() > limit:
                        print("recorder: run limit reached, closing", file=sys.stderr)
                        break
        finally:
            sub.undeclare()
            qbl.undeclare()
            # Payloads this recorder could not decode were only in the live query
            # reply; keep them in the file's run_end metadata so a run's robustness
            # figures survive it.
            sink.invalid.update(st.invalid)
            sink.stop(time.monotonic_ns() - (st.t0_ns or 0))
    if args.write_outputs:
        from services.launcher import _finish

        _finish(s, args.runtime, out, float("nan"), dict(st.invalid))
    return 0


def _run_clock(args: argparse.Namespace, s: Scenario) -> int:
    """Realtime start supervisor (compose): wait for every service, start, end the run."""
    from services.runtime.zenoh_session import LivelinessWatcher, announce, open_session

    names = ["plant", "ft_sensor", "robot_server", "recorder"]
    with open_session(_zenoh_options(args)) as session, announce(session, s.rig, SUPERVISOR_NAME):
        with LivelinessWatcher(session, s.rig) as watcher:
            if not watcher.wait_for(names, args.start_timeout_s):
                missing = sorted(set(names) - watcher.alive())
                print(f"supervisor: {missing} not alive within {args.start_timeout_s:.0f} s",
                      file=sys.stderr)
                return 1
            # A swapped controller need not declare liveliness (PROTOCOL.md: "should"):
            # give it a while, then start without it and say so.
            if not watcher.wait_for(["controller"], CONTROLLER_GRACE_S):
                print("supervisor: no controller liveliness token; starting anyway",
                      file=sys.stderr)
            else:
                names.append("controller")
            t0 = _publish_start(session, s)
            end = t0 + s.duration_ns
            while time.monotonic_ns() < end + 500_000_000:
                time.sleep(0.05)
                # Hosts end themselves at until_ns; only an earlier loss is a death.
                lost = [n for n in names if n not in watcher.alive()]
                if lost and time.monotonic_ns() < end - 200_000_000:
                    print(f"supervisor: {lost} died during the run", file=sys.stderr)
                    _publish_stop(session, s)
                    return 1
            _wait_recorder_quiet(session, s, timeout_s=5.0)
            _publish_stop(session, s)
    return 0


def _publish_start(session: Any, s: Scenario) -> int:
    from services.runtime.service_host import START_T0_KEY, START_UNTIL_KEY

    t0 = time.monotonic_ns() + START_MARGIN_NS
    tick = ClockTick(seq=0, stamp_ns=0, source=SUPERVISOR_NAME, round=0, time_ns=0,
                     manifest={START_T0_KEY: t0, START_UNTIL_KEY: s.duration_ns})
    session.put(key(s.rig, Topic.CLOCK_TICK), encode(tick))
    return t0


def _publish_stop(session: Any, s: Scenario) -> None:
    tick = ClockTick(seq=1, stamp_ns=s.duration_ns, source=SUPERVISOR_NAME, round=1,
                     time_ns=s.duration_ns, stop=True)
    session.put(key(s.rig, Topic.CLOCK_TICK), encode(tick))


def _query_recorder(session: Any, s: Scenario) -> dict[str, int] | None:
    replies = session.get(_rig_key(s.rig, RECORDER_COUNTS_TOPIC), timeout=1.0)
    for r in replies:
        with contextlib.suppress(Exception):  # an error reply or garbage: no answer
            data = msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)
            return {str(k): int(v) for k, v in data["counts"].items()}
    return None


def _wait_recorder_sees(session: Any, s: Scenario, names: Sequence[str],
                        timeout_s: float) -> list[str]:
    """Until the recorder sees the liveliness of every one of ``names`` (bounded);
    returns those it still does not see."""
    deadline = time.monotonic() + timeout_s
    missing = list(names)
    while time.monotonic() < deadline:
        replies = session.get(_rig_key(s.rig, RECORDER_COUNTS_TOPIC), timeout=1.0)
        for r in replies:
            with contextlib.suppress(Exception):  # an error reply or garbage: ask again
                alive = set(msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)["alive"])
                missing = [n for n in names if n not in alive]
        if not missing:
            return []
        time.sleep(0.05)
    return missing


def _wait_recorder_quiet(session: Any, s: Scenario, timeout_s: float,
                         expected: Mapping[str, int] | None = None) -> bool:
    """Until the recorder holds ``expected`` (or its counts stop changing), bounded."""
    deadline = time.monotonic() + timeout_s
    last: dict[str, int] | None = None
    while time.monotonic() < deadline:
        counts = _query_recorder(session, s)
        if counts is not None:
            if expected is not None:
                if all(counts.get(k, 0) >= n for k, n in expected.items()):
                    return True
            elif counts == last:
                return True
            last = counts
        time.sleep(0.2)
    return False


def _hold_after_death(session: Any, s: Scenario, procs: list[ServiceProcess],
                      end_ns: int) -> None:
    """Realtime, after a service died: keep the rest of the rig running (bounded).

    Tearing everything down at once would hide what the robot does about the loss:
    the robot server's watchdog (at most ``max_watchdog_ms``) and stop ramp need
    real time to act, and the recorder to capture it. So the survivors run on for
    the longest watchdog plus a margin (never past the run's end), then the
    recorder is asked to close the file cleanly (footer) before the run fails.
    """
    grace_ns = round(s.robot.server.max_watchdog_ms * 1e6) + 500_000_000
    until = min(time.monotonic_ns() + grace_ns, end_ns)
    while time.monotonic_ns() < until:  # bounded by `until`
        time.sleep(0.05)
    rec = next((p for p in procs if p.name == "recorder"), None)
    if rec is None or not rec.alive():
        return
    _wait_recorder_quiet(session, s, timeout_s=3.0)
    _publish_stop(session, s)
    with contextlib.suppress(subprocess.TimeoutExpired):
        rec.popen.wait(timeout=10.0)


def service_main(args: argparse.Namespace, scenario: str) -> int:
    """``forcehil service NAME``: run one service of ``scenario`` in this process."""
    overrides = list(args.set)
    rig = args.rig or os.environ.get("FORCEHIL_RIG")
    if rig:
        overrides.append(f"rig={rig}")
    s = load_scenario(scenario, overrides, seed=args.seed, duration_s=args.duration)
    if args.name == "recorder":
        return _run_recorder(args, s)
    if args.name == "clock":
        return _run_clock(args, s)
    return _run_core(args, s)


# =====================================================================================
# The launcher side
# =====================================================================================


def participant_specs(with_controller: bool) -> list[Any]:
    """Lockstep participants, from the core classes (no physics is loaded here)."""
    from services.controller.core import ControllerCore
    from services.ft_sensor.core import FtSensorCore
    from services.plant.core import PlantCore
    from services.robot_server.core import RobotServerCore
    from services.runtime.lockstep import spec_of

    classes: list[Any] = [PlantCore, FtSensorCore, RobotServerCore]
    if with_controller:
        classes.append(ControllerCore)
    return [spec_of(c) for c in classes]


@dataclass
class ServiceProcess:
    """A child the supervisor started (and alone may end)."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes]

    def alive(self) -> bool:
        return self.popen.poll() is None

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])


def _role_cfg(user_cfg: str, name: str) -> str:
    """The Zenoh config file for service ``name`` under the user's ``--cfg``.

    The controller gets ``<stem>.controller.json5`` next to ``user_cfg`` when that
    file exists: under access control (docs/security.md) it is the one identity
    allowed to put velocity commands, so it cannot share the rig's credentials.
    """
    p = Path(user_cfg)
    if name == "controller":
        own = p.with_name(f"{p.stem}.controller{p.suffix}")
        if own.is_file():
            return str(own)
    return str(p)


def _role_env(env: Mapping[str, str], user_cfg: str | None, name: str) -> dict[str, str]:
    """``env`` plus the service's Zenoh config: ``--cfg`` must reach every child, not
    only the supervisor's own session (``from_args`` reads FORCEHIL_ZENOH_CONFIG)."""
    out = dict(env)
    if user_cfg:
        out["FORCEHIL_ZENOH_CONFIG"] = _role_cfg(user_cfg, name)
    return out


def child_command(name: str, scenario_file: Path, runtime: str, rig: str, listen: str | None,
                  connect: list[str], mode: str, *, external_controller: bool = False,
                  out: Path | None = None) -> list[str]:
    """The ``forcehil service`` command line of one service."""
    cmd = [sys.executable, "-m", "services.cli", "service", name,
           "--scenario", str(scenario_file), "--runtime", runtime, "--rig", rig, "--mode", mode]
    if listen:
        cmd += ["--listen", listen]
    for c in connect:
        cmd += ["--connect", c]
    if external_controller:
        cmd.append("--external-controller")
    if out is not None:
        cmd += ["--out", str(out)]
    return cmd


def _spawn(name: str, cmd: list[str] | str, logs: Path, env: Mapping[str, str],
           shell: bool = False) -> ServiceProcess:
    log_path = logs / f"{name}.log"
    log = log_path.open("wb")
    popen = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
        env=dict(env), shell=shell, start_new_session=True,
    )
    return ServiceProcess(name, popen, log_path, log)


def task_env(s: Scenario) -> dict[str, str]:
    """The task of scenario ``s`` for a swapped controller (protocol/PROTOCOL.md):
    F_d (N), the force axis (unit, base frame, out of the surface) and the scan
    velocity (m/s, base frame), vectors as comma-separated floats."""
    return {
        "FORCEHIL_DESIRED_FORCE_N": repr(float(s.desired_force_N)),
        "FORCEHIL_NORMAL": ",".join(repr(float(v)) for v in s.motion.normal),
        "FORCEHIL_TANGENTIAL_VELOCITY_M_S": ",".join(
            repr(float(v)) for v in s.motion.tangential_velocity_m_s),
    }


def _wait_alive_or_dead(watcher: Any, names: Sequence[str], procs: list[ServiceProcess],
                        timeout_s: float) -> bool:
    """Wait for the liveliness tokens of ``names``, but raise as soon as one of their
    processes has exited: a controller that dies at start-up is reported at once,
    with its log, instead of after the whole wait."""
    from services.launcher import RunFailed

    deadline = time.monotonic() + timeout_s
    watched = [p for p in procs if p.name in names]
    while True:
        if watcher.wait_for(list(names), min(0.2, max(0.0, deadline - time.monotonic()))):
            return True
        alive = watcher.alive()
        for p in watched:
            # The leader gone and nothing left in its group (`ctl &` leaves a member).
            if not p.alive() and p.name not in alive and not group_alive(p.popen.pid):
                raise RunFailed(f"{p.name} exited with status {p.popen.returncode} before "
                                f"declaring its liveliness token:\n{p.tail()}")
        if time.monotonic() >= deadline:
            return False


def _stop_all(procs: list[ServiceProcess], grace_s: float = 5.0) -> None:
    """SIGTERM every still-running child's process group, then SIGKILL after ``grace_s``."""
    with no_interrupts():  # a Ctrl-C or SIGTERM now would leave groups running
        for p in procs:
            if p.alive() or group_alive(p.popen.pid):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.popen.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for p in procs:
            # One deadline for all: each group (a user's shell command may leave
            # grandchildren finishing their SIGTERM handlers) gets what is left of it.
            stop_group(p.popen, max(0.0, deadline - time.monotonic()), terminate=False)
            p.log.close()


class _Progress:
    """One status line on a terminal: simulated time, wall time, current force."""

    def __init__(self, s: Scenario, enabled: bool) -> None:
        self.s = s
        self.enabled = enabled and sys.stderr.isatty()
        self.t_wall0 = time.monotonic()
        self.sim_s = 0.0
        self.force_N = float("nan")
        self.events: list[Event] = []
        self._last_print = 0.0
        self._lock = threading.Lock()

    def on_wrench(self, sample: Any) -> None:
        try:
            m = decode(sample.payload.to_bytes(), WrenchSample)
        except DecodeError:
            return
        with self._lock:
            self.sim_s = m.sample_ns / 1e9
            self.force_N = -m.force_N[2]

    def on_event(self, sample: Any) -> None:
        try:
            m = decode(sample.payload.to_bytes(), Event)
        except DecodeError:
            return
        with self._lock:
            self.events.append(m)

    def show(self, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not final and now - self._last_print < 0.5:
            return
        self._last_print = now
        with self._lock:
            line = (f"\r{self.s.name}: sim {self.sim_s:6.1f}/{self.s.duration_s:g} s  "
                    f"wall {now - self.t_wall0:6.1f} s  force {self.force_N:6.2f} N")
        sys.stderr.write(line + ("\n" if final else ""))
        sys.stderr.flush()


#: Lockstep by default hosts these beside the clock master (see ``separate``).
EMULATOR_CORES: tuple[str, ...] = ("plant", "ft_sensor", "robot_server")


def _local_emulator(s: Scenario, session: Any, external: bool) -> list[Any]:
    """The emulated hardware's cores as lockstep :class:`LocalHost` s in this process."""
    from services.assembly import build_core
    from services.runtime.service_host import DEFAULT_WAIT_TIMEOUT_S, HostOptions, local_hosts

    cores = [build_core(n, s, "lockstep") for n in EMULATOR_CORES]
    return local_hosts(cores, session, lambda c: HostOptions(
        rig=s.rig, runtime="lockstep", wait_timeout_s=DEFAULT_WAIT_TIMEOUT_S,
        await_external_reply=external and c.name == "robot_server"))


def run_networked(s: Scenario, runtime: str, out: Path, *, controller_cmd: str | None,
                  quiet: bool, zenoh_args: argparse.Namespace | None,
                  finish: Callable[..., dict[str, Any]],
                  separate: bool = False) -> dict[str, Any]:
    """Run ``s`` across processes (see the module docstring). Raises RunFailed.

    Lockstep hosts the emulated hardware (plant, ft_sensor, robot_server) in this
    process beside the clock master, so only the controller's rounds cost Zenoh
    hops; the controller (built-in or ``controller_cmd``) and the recorder are
    processes of their own. ``separate`` gives every service its own process in
    lockstep too, as realtime always does (same recording, slower).
    """
    from services.launcher import RunFailed
    from services.runtime.lockstep import ClockMaster, LockstepError
    from services.runtime.zenoh_session import (
        LivelinessWatcher,
        ZenohOptions,
        free_tcp_endpoint,
        open_session,
    )

    if runtime not in ("lockstep", "realtime"):
        raise RunFailed(f"unknown runtime {runtime!r}")
    scenario_file = out / "scenario.resolved.yaml"
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)

    # Topology: by default every process is a peer listening on its own loopback
    # port and connecting to the supervisor's; user flags (a router, other hosts)
    # replace that.
    user_connect = list(getattr(zenoh_args, "connect", None) or [])
    user_mode = getattr(zenoh_args, "mode", None)
    user_cfg = getattr(zenoh_args, "cfg", None)
    if user_connect or user_mode == "client":
        sup_listen: tuple[str, ...] = tuple(getattr(zenoh_args, "listen", None) or ())
        child_mode = user_mode or "peer"
        connect = user_connect
        listen_for: Callable[[], str | None] = (
            (lambda: None) if child_mode == "client" else (lambda: free_tcp_endpoint()))
    else:
        sup_ep = free_tcp_endpoint()
        sup_listen = (sup_ep,)
        child_mode = "peer"
        connect = [sup_ep]
        listen_for = free_tcp_endpoint
    sup_opts = ZenohOptions(mode=child_mode, connect=tuple(connect),  # type: ignore[arg-type]
                            listen=sup_listen, cfg_file=user_cfg)

    external = controller_cmd is not None
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    hosted = runtime == "lockstep" and not separate
    names = ([] if hosted else list(EMULATOR_CORES)) + ([] if external else ["controller"])
    procs: list[ServiceProcess] = []
    t_start = time.monotonic()
    progress = _Progress(s, not quiet)
    summary_published: dict[str, int] | None = None
    failure: str | None = None
    try:
        with open_session(sup_opts) as session:
            subs = [session.declare_subscriber(key(s.rig, Topic.WRENCH), progress.on_wrench),
                    session.declare_subscriber(key(s.rig, Topic.EVENTS), progress.on_event)]
            with LivelinessWatcher(session, s.rig) as watcher:
                # The recorder first, so it is subscribed before anything is published.
                procs.append(_spawn("recorder", child_command(
                    "recorder", scenario_file, runtime, s.rig, listen_for(), connect, child_mode,
                    out=out), logs, _role_env(env, user_cfg, "recorder")))
                if not watcher.wait_for(["recorder"], 60.0):
                    raise RunFailed(f"recorder not alive within 60 s:\n{procs[0].tail()}")
                for name in names:
                    procs.append(_spawn(name, child_command(
                        name, scenario_file, runtime, s.rig, listen_for(), connect, child_mode,
                        external_controller=external), logs, _role_env(env, user_cfg, name)))
                if external:
                    cenv = dict(env)
                    ep = listen_for()
                    cenv.update({
                        "FORCEHIL_RIG": s.rig, "FORCEHIL_ZENOH_MODE": child_mode,
                        "FORCEHIL_ZENOH_CONNECT": ",".join(connect),
                        "FORCEHIL_ZENOH_LISTEN": ep or "",
                        "FORCEHIL_RUNTIME": runtime,
                        **task_env(s),
                    })
                    if user_cfg:
                        cenv["FORCEHIL_ZENOH_CONFIG"] = _role_cfg(user_cfg, "controller")
                    assert controller_cmd is not None
                    try:
                        procs.append(_spawn("controller", command_argv(controller_cmd),
                                            logs, cenv))
                    except OSError as exc:
                        raise RunFailed(f"controller: {exc}") from None

                def check_children() -> None:
                    for p in procs:
                        if not p.alive() and p.popen.returncode != 0:
                            raise RunFailed(f"service {p.name} exited with status "
                                            f"{p.popen.returncode}:\n{p.tail()}")

                def recorder_sees(want: list[str]) -> None:
                    # A child's data reaches the recorder only over a direct peer link,
                    # which gossip sets up after the child connected to us: wait until
                    # the recorder sees each one, or its first messages are lost.
                    missing = _wait_recorder_sees(session, s, want, 60.0)
                    if missing:
                        check_children()
                        raise RunFailed(f"the recorder does not see {missing} within 60 s")

                if runtime == "lockstep":
                    # The external controller is no participant: nothing else makes sure
                    # its subscriber is there before the first sample goes out.
                    ext_alive = external and _wait_alive_or_dead(
                        watcher, ["controller"], procs, CONTROLLER_GRACE_S)
                    if external and not ext_alive:
                        check_children()
                        print("forcehil run: no controller liveliness token "
                              f"(forcehil/{s.rig}/alive/controller) within "
                              f"{CONTROLLER_GRACE_S:.0f} s; starting anyway", file=sys.stderr)
                    if not watcher.wait_for(names, 120.0):
                        check_children()
                        missing = sorted(set(names) - watcher.alive())
                        raise RunFailed(f"services {missing} not alive within 120 s")
                    recorder_sees([*names, *(["controller"] if ext_alive else [])])
                    local = _local_emulator(s, session, external) if hosted else []
                    specs = [p for p in participant_specs(not external)
                             if not hosted or p.name not in EMULATOR_CORES]
                    master = ClockMaster(session, s.rig, specs, s.duration_ns,
                                         start_timeout_s=120.0, local=local)
                    result: dict[str, Any] = {}

                    def drive() -> None:
                        try:
                            with contextlib.ExitStack() as stack:
                                for lh in local:
                                    stack.enter_context(lh)
                                result["summary"] = master.run()
                        except LockstepError as exc:
                            result["error"] = str(exc)
                        except Exception as exc:  # reported below as the run's failure
                            result["error"] = f"{type(exc).__name__}: {exc}"

                    th = threading.Thread(target=drive, name="clock-master", daemon=True)
                    th.start()
                    deadline = time.monotonic() + 120.0 + 60.0 * s.duration_s
                    while th.is_alive():
                        th.join(0.1)
                        progress.show()
                        check_children()
                        if time.monotonic() > deadline:
                            raise RunFailed("lockstep run exceeded its wall-time bound")
                    if "error" in result:
                        dead = [p.name for p in procs if not p.alive() and p.popen.returncode]
                        who = f" (service {', '.join(dead)} died)" if dead else ""
                        raise RunFailed(f"lockstep failed{who}: {result['error']}")
                    summary_published = {
                        f"forcehil/{s.rig}/{k.split('/', 1)[1]}": 0 for k in
                        result["summary"].published}
                    for k, v in result["summary"].published.items():
                        summary_published[f"forcehil/{s.rig}/{k.split('/', 1)[1]}"] += v
                else:
                    all_names = [*names, "recorder"] + (["controller"] if external else [])
                    if not _wait_alive_or_dead(watcher, all_names, procs, 120.0):
                        check_children()
                        missing = sorted(set(all_names) - watcher.alive())
                        raise RunFailed(f"services {missing} not alive within 120 s")
                    recorder_sees([n for n in all_names if n != "recorder"])
                    t0 = _publish_start(session, s)
                    end = t0 + s.duration_ns
                    death: str | None = None
                    while time.monotonic_ns() < end and death is None:
                        time.sleep(0.05)
                        progress.show()
                        try:
                            check_children()
                        except RunFailed as exc:
                            death = str(exc)
                        # Hosts end themselves at until_ns; only an earlier loss is a death.
                        lost = [n for n in all_names if n not in watcher.alive()]
                        if death is None and lost and time.monotonic_ns() < end - 200_000_000:
                            death = f"service {', '.join(lost)} died during the run"
                    if death is not None:
                        _hold_after_death(session, s, procs, end)
                        raise RunFailed(death)
                    # Hosts stop themselves at until_ns; give them a moment to flush stats.
                    for p in procs:
                        if p.name not in ("recorder", "controller"):
                            with contextlib.suppress(subprocess.TimeoutExpired):
                                p.popen.wait(timeout=5.0)
                progress.show(final=True)
                complete = _wait_recorder_quiet(session, s, 10.0, summary_published)
                if not complete and summary_published is not None:
                    failure = "the recorder did not receive every message"
                _publish_stop(session, s)
                rec = next(p for p in procs if p.name == "recorder")
                try:
                    rec.popen.wait(timeout=20.0)
                except subprocess.TimeoutExpired:
                    failure = "the recorder did not close the recording in time"
            for sub in subs:
                sub.undeclare()
    except KeyboardInterrupt:
        _stop_all(procs)
        raise
    except RunFailed:
        _stop_all(procs)
        with contextlib.suppress(Exception):
            finish(s, runtime, out, time.monotonic() - t_start, {})
        raise
    finally:
        _stop_all(procs)
    wall = time.monotonic() - t_start
    metrics = finish(s, runtime, out, wall, {}, {
        "service_exit_codes": {p.name: p.popen.returncode for p in procs},
        "controller_cmd": controller_cmd,
        "recording_complete": failure is None,
    })
    if failure:
        raise RunFailed(failure)
    return metrics
