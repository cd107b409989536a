"""The parent side of a networked run (``forcehil run --runtime lockstep|realtime``).

Start every service as a child process (its own session, its own log file), wait
until all are live and the recorder sees them, drive (lockstep) or start
(realtime) the run, watch for deaths, wait until the recorder holds every
message, stop everything it started (by PID, process group included) and write
the outputs.

Lockstep hosts the emulated hardware (plant, ft_sensor, robot_server) in this
process beside the clock master, so only the controller's rounds cost Zenoh
hops; the controller (built-in, or the user's ``controller_cmd`` behind an
:class:`~services.runtime.external.ExternalController`) is a process of its own.
It records here too (:mod:`services.recorder.beside`), and puts on Zenoh only what
another process subscribes to (the controller's inputs, events, statistics);
``recorder_process`` starts the recorder as a process of its own instead, and then
every message goes on Zenoh for it (as realtime always does). ``separate`` gives
every service its own process in lockstep too, as realtime does by default (same
recording, slower). Realtime with ``shared`` hosts the emulated hardware in one child
process (:data:`~services.core.EMULATOR_PROCESS`, a ``RealtimeGroup``).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from protocol import Topic, key, rig_key
from services.assembly import build_core
from services.config.scenario import Scenario
from services.controller.core import ControllerCore
from services.core import EMULATOR_CORES, EMULATOR_PROCESS, SERVICE_ORDER
from services.launch import realtime_run
from services.launch.children import ServiceProcess, group_alive, spawn, stop_all
from services.launch.control import (
    publish_stop,
    wait_recorder_quiet,
    wait_recorder_sees,
)
from services.launch.environment import child_command, controller_env, role_env
from services.launch.errors import RunFailed
from services.launch.hosted_run import hosted_master
from services.launch.progress import Progress
from services.launch.supervise import CONTROLLER_GRACE_S
from services.launch.topology import NetworkOptions, topology
from services.recorder.beside import BesideRecording, fan_out
from services.recorder.decided import DecidedRule, DecidedWatch
from services.recorder.mcap_writer import Recording
from services.recorder.outputs import RecorderSink, finish_run, run_metadata
from services.ros2 import BRIDGE_TOKEN, NODE_PROCESS, bridge_command
from services.runtime.external import ControllerSilent, ExternalController
from services.runtime.host import DEFAULT_WAIT_TIMEOUT_S, HostOptions
from services.runtime.hosted import HostedMaster
from services.runtime.local_host import LocalHost, local_hosts
from services.runtime.lockstep import ClockMaster, LockstepSummary
from services.runtime.participants import InProcessParticipant, LockstepError, spec_of
from services.runtime.rtpolicy import apply_to_process, policy_for
from services.runtime.zenoh_session import (
    ENV_BLOCK_ZIDS,
    ENV_ZID,
    LivelinessWatcher,
    open_session,
)

__all__ = ["NetworkOptions", "participant_specs", "run_networked"]


def participant_specs(with_controller: bool) -> list[Any]:
    """Lockstep participants, from the core classes (no physics is loaded here)."""
    from services.ft_sensor.core import FtSensorCore
    from services.plant.core import PlantCore
    from services.robot_server.core import RobotServerCore

    classes: list[Any] = [PlantCore, FtSensorCore, RobotServerCore]
    if with_controller:
        classes.append(ControllerCore)
    return [spec_of(c) for c in classes]


#: Lockstep, no reply: how long the launcher waits for the ROS 2 bridge to end itself with
#: its own reason (it gives up 2 s before the rig's timeout; this covers a starved bridge).
_BRIDGE_VERDICT_S = 10.0


class _Rig:
    """One networked run in progress: its children, its session, its liveliness view."""

    def __init__(self, s: Scenario, runtime: str, out: Path, controller_cmd: str | None,
                 net: NetworkOptions, separate: bool, progress: Progress,
                 shared: bool = False, ros2_cmd: str | None = None,
                 recorder_process: bool = False, decided: DecidedRule | None = None) -> None:
        self.s = s
        #: a ROS 2 controller: the bridge is the controller process, ros2_cmd runs beside it
        self.ros2_cmd = ros2_cmd
        if ros2_cmd is not None:
            controller_cmd = bridge_command(out / "scenario.resolved.yaml")
        self.runtime = runtime
        self.out = out
        self.controller_cmd = controller_cmd
        self.external = controller_cmd is not None
        self.net = net
        self.topo = topology(net)
        self.hosted = runtime == "lockstep" and not separate
        #: the recorder as a process of its own (realtime always); else the recording
        #: is made in this process (lockstep), ``beside``
        self.recorder_process = runtime == "realtime" or recorder_process
        self.beside: BesideRecording | None = None
        #: a decided run (hosted lockstep) ends when this says so
        self.watch: DecidedWatch | None = None
        self.decided = decided if self.hosted else None
        self.summary: LockstepSummary | None = None
        #: realtime: the emulated hardware in one child process
        self.shared = runtime == "realtime" and shared
        #: realtime: the bare loop's lateness beside the run (machine_probe), if measured
        self.machine: dict[str, Any] | None = None
        #: realtime, swapped controller: the scheduling it was given, in words
        self.controller_policy: str | None = None
        #: realtime, swapped controller: its CPU and run-queue time during the run (s)
        self.controller_sched: dict[str, float] | None = None
        self.progress = progress
        self.procs: list[ServiceProcess] = []
        self.logs = out / "logs"
        self.env = {k: v for k, v in os.environ.items() if k not in (ENV_ZID, ENV_BLOCK_ZIDS)}
        self.env["PYTHONUNBUFFERED"] = "1"
        #: realtime, default topology: a Zenoh id per rig process (the recorder and the
        #: emulated hardware); puts toward them block, toward others (a controller) drop
        #: (zenoh_session.rig_qos). Not with the user's own topology: through a router
        #: the egress face is the router's, not the recorder's.
        self.zids = realtime_run.rig_zids(runtime, net, self.shared)
        # the children the launcher starts from this build (not the user's controller)
        self.names = ([] if self.hosted else list(EMULATOR_CORES)) + \
            ([] if self.external else ["controller"])
        self.session: zenoh.Session
        self.watcher: LivelinessWatcher

    # -- starting -----------------------------------------------------------------------
    def _start(self, name: str, **kw: Any) -> None:
        cmd = child_command(name, self.out / "scenario.resolved.yaml", self.runtime, self.s.rig,
                            self.topo.listen_for(), list(self.topo.connect),
                            self.topo.child_mode, **kw)
        env = role_env(self.env, self.net.cfg_file, name)
        if self.zids:
            if name in self.zids:
                env[ENV_ZID] = self.zids[name]
            env[ENV_BLOCK_ZIDS] = ",".join(z for n, z in self.zids.items() if n != name)
        spawn(name, cmd, self.logs, env, self.procs)

    def open_recording(self) -> None:
        """Lockstep without a recorder process: the recording in this process, open
        before any child starts (so it records from the first message)."""
        if self.recorder_process:
            return
        sink = RecorderSink.open(self.out / "recording.mcap", rig=self.s.rig,
                                 metadata=run_metadata(self.s, self.runtime, 0), keep=True)
        self.beside = BesideRecording(sink)
        # Keys a consumer here subscribes to itself reach the recording from that
        # consumer, before it acts on them: hosted, the commands (the robot server's
        # host, or a swapped controller's stand-in); always, the StepDones (the master).
        skip = [key(self.s.rig, Topic.CLOCK_DONE, n) for n in SERVICE_ORDER]
        if self.hosted:
            skip.append(key(self.s.rig, Topic.COMMAND))
        self.beside.subscribe(self.session, self.s.rig, skip)

    def close_beside(self, stop_ns: int | None) -> None:
        """Close the recording made in this process, if any (idempotent)."""
        if self.beside is not None:
            self.beside.close(stop_ns)

    def start_children(self) -> None:
        self.logs.mkdir(parents=True, exist_ok=True)
        if self.recorder_process:
            # The recorder first, so it is subscribed before anything is published.
            self._start("recorder", out=self.out)
            if not self.watcher.wait_for(["recorder"], 60.0):
                raise RunFailed(f"recorder not alive within 60 s:\n{self.procs[0].tail()}")
        for name in self.names:
            if not (self.shared and name in EMULATOR_CORES):
                self._start(name)
        if self.shared:
            self._start(EMULATOR_PROCESS)
        if self.controller_cmd is not None:
            env = controller_env(self.env, self.s, self.runtime, self.topo.child_mode,
                                 self.topo.connect, self.topo.listen_for(), self.net.cfg_file,
                                 self.out / "scenario.resolved.yaml")
            try:
                ctl = spawn("controller", self.controller_cmd, self.logs, env, self.procs)
                if self.runtime == "realtime":
                    # The built-in controller's policy (SCHED_FIFO 40 with FORCEHIL_RT=1 or
                    # more than 2 CPUs): at the default priority, below the rig's FIFO
                    # processes, a swapped controller answered 15-200 of 1200 samples in
                    # 60 s (docs/BENCHMARKS.md, session 8); at FIFO 40, all of them.
                    self.controller_policy = apply_to_process(ctl.popen.pid,
                                                              policy_for("controller"))
                if self.ros2_cmd is not None:
                    spawn(NODE_PROCESS, self.ros2_cmd, self.logs, env, self.procs)
            except OSError as exc:
                raise RunFailed(f"controller: {exc}") from None

    def check_children(self) -> None:
        for p in self.procs:
            if p.name == NODE_PROCESS and not p.alive() and not group_alive(p.popen.pid):
                # A ROS 2 node that ends, whatever its status, is a dead controller.
                raise RunFailed(f"the ROS 2 node ({self.ros2_cmd}) exited with status "
                                f"{p.popen.returncode} during the run:\n{p.tail()}")
            if not p.alive() and p.popen.returncode != 0:
                raise RunFailed(f"service {p.name} exited with status "
                                f"{p.popen.returncode}:\n{p.tail()}")

    def wait_alive(self, names: Sequence[str], timeout_s: float) -> bool:
        """Wait for the liveliness tokens of ``names``, but raise as soon as one of their
        processes has exited: a controller that dies at start-up is reported at once,
        with its log, instead of after the whole wait."""
        deadline = time.monotonic() + timeout_s
        # The shared emulator's process carries the tokens of the cores it hosts.
        watched = [p for p in self.procs if p.name in names or (
            p.name == EMULATOR_PROCESS and set(names) & set(EMULATOR_CORES)) or (
            p.name == NODE_PROCESS and "controller" in names) or (  # the bridge waits for it
            p.name == "controller" and BRIDGE_TOKEN in names)]
        while True:
            if self.watcher.wait_for(list(names),
                                     min(0.2, max(0.0, deadline - time.monotonic()))):
                return True
            alive = self.watcher.alive()
            for p in watched:
                # The leader gone and nothing left in its group (`ctl &` leaves a member).
                if not p.alive() and p.name not in alive and not group_alive(p.popen.pid):
                    raise RunFailed(f"{p.name} exited with status {p.popen.returncode} "
                                    f"before declaring its liveliness token:\n{p.tail()}")
            if time.monotonic() >= deadline:
                return False

    def recorder_sees(self, want: Sequence[str]) -> None:
        # A child's data reaches the recorder only over a direct peer link, which
        # gossip sets up after the child connected to us: wait until the recorder
        # sees each one, or its first messages are lost.
        missing = wait_recorder_sees(self.session, self.s, want, 60.0)
        if missing:
            self.check_children()
            raise RunFailed(f"the recorder does not see {missing} within 60 s")

    def controller_alive(self) -> bool:
        ps = [p for p in self.procs if p.name in ("controller", NODE_PROCESS)]
        return bool(ps) and all(p.alive() or group_alive(p.popen.pid) for p in ps)

    # -- lockstep -----------------------------------------------------------------------
    def _local_participants(self) -> list[InProcessParticipant]:
        """The emulated hardware as :class:`LocalHost` s, and the external controller's
        stand-in (it hands its replies to the robot server's host)."""
        s = self.s
        cores = [build_core(n, s, "lockstep") for n in EMULATOR_CORES]
        bes = self.beside
        if self.decided is not None:
            self.watch = DecidedWatch(self.decided, bes.sink if bes is not None else None)
        record = fan_out(self.watch or (bes.sink if bes is not None else None),
                         self.progress.see if self.progress.enabled else None)
        tap = bes.tap if bes is not None else None
        # Without a recorder process only the controller's inputs cross a process (and
        # events and statistics, for whoever watches the rig: rare and small).
        wire = None if bes is None else frozenset(
            (*spec_of(ControllerCore).inputs, Topic.EVENTS, Topic.STATS))
        hosts: list[LocalHost] = local_hosts(cores, self.session, lambda c: HostOptions(
            rig=s.rig, runtime="lockstep", wait_timeout_s=DEFAULT_WAIT_TIMEOUT_S),
            record=record, tap=tap, wire=wire)
        local: list[InProcessParticipant] = list(hosts)
        if self.external:
            # No tick follows a sample to flush the batched puts: the sample goes express,
            # and takes the states batched before it out in order.
            for h in hosts:
                if Topic.WRENCH in h.host.core.outputs:
                    h.host.express_topics.add(Topic.WRENCH)
            robot = next(h for h in hosts if Topic.COMMAND in h.host.core.inputs)
            target = robot.proxied_by("controller", Topic.COMMAND)
            local.append(ExternalController(self.session, s.rig, spec_of(ControllerCore),
                                            target, timeout_s=DEFAULT_WAIT_TIMEOUT_S,
                                            alive=self.controller_alive, tap=tap))
        return local

    def _wait_controller(self) -> bool:
        """The controller's token, within CONTROLLER_GRACE_S; longer for a ROS 2 bridge
        (ours, or the one in a suite's controller command: its token ``ros2_bridge`` says
        it is up), which bounds its own wait for the node and says what it found."""
        if self.ros2_cmd is not None and not self.wait_alive([BRIDGE_TOKEN], 120.0):
            raise RunFailed("the ROS 2 bridge did not start within 120 s")
        if self.wait_alive(["controller"], CONTROLLER_GRACE_S):
            return True
        more = self.s.ros2.node_wait_s + self.s.ros2.twist_wait_s
        return BRIDGE_TOKEN in self.watcher.alive() and self.wait_alive(["controller"], more)

    def run_lockstep(self) -> dict[str, int]:
        """Drive the run; returns the messages the recorder must hold per key."""
        if self.external and not self._wait_controller():
            self.check_children()
            raise RunFailed(
                f"no controller liveliness token ({rig_key(self.s.rig, 'alive/controller')}) "
                f"within {CONTROLLER_GRACE_S:.0f} s: lockstep sends the first sample only "
                "once the controller has declared its subscribers and then its token "
                "(protocol/PROTOCOL.md)")
        if not self.watcher.wait_for(self.names, 120.0):
            self.check_children()
            missing = sorted(set(self.names) - self.watcher.alive())
            raise RunFailed(f"services {missing} not alive within 120 s")
        if self.recorder_process:
            self.recorder_sees([*self.names, *(["controller"] if self.external else [])])
        master: ClockMaster | HostedMaster
        local: list[Any]
        if self.hosted and self.beside is not None:
            master, local = hosted_master(self)  # the emulated hardware on the in-process loop
        else:
            local = self._local_participants() if self.hosted else []
            local_names = {lp.spec.name for lp in local}
            specs = [p for p in participant_specs(not self.external)
                     if p.name not in local_names]
            master = ClockMaster(self.session, self.s.rig, specs, self.s.duration_ns,
                                 start_timeout_s=120.0, local=local,
                                 record=self.beside.sink if self.beside is not None else None,
                                 tap=self.beside.tap if self.beside is not None else None,
                                 stop=self.watch.decided if self.watch is not None else None)
        summary = self.summary = self._drive(master, local)
        published: dict[str, int] = {}
        for k, v in summary.published.items():
            topic = rig_key(self.s.rig, k.split("/", 1)[1])
            published[topic] = published.get(topic, 0) + v
        return published

    def _drive(self, master: ClockMaster | HostedMaster, local: list[Any]) -> LockstepSummary:
        result: dict[str, Any] = {}

        def drive() -> None:
            try:
                with contextlib.ExitStack() as stack:
                    for lp in local:
                        stack.enter_context(lp)
                    result["summary"] = master.run()
            except LockstepError as exc:
                result["error"] = str(exc)
                result["silent"] = isinstance(exc, ControllerSilent)
            except Exception as exc:  # reported below as the run's failure
                result["error"] = f"{type(exc).__name__}: {exc}"

        th = threading.Thread(target=drive, name="clock-master", daemon=True)
        th.start()
        deadline = time.monotonic() + 120.0 + 60.0 * self.s.duration_s
        while th.is_alive():
            th.join(0.1)
            self.progress.show()
            self.check_children()
            if time.monotonic() > deadline:
                raise RunFailed("lockstep run exceeded its wall-time bound")
        if "error" in result:
            if result.get("silent") and self.ros2_cmd is not None:
                self._let_bridge_say_why()
            dead = [p for p in self.procs if not p.alive() and p.popen.returncode]
            who = f" (service {', '.join(p.name for p in dead)} died)" if dead else ""
            last = "".join(f"\n{p.name}: {p.tail(2)}" for p in dead)
            raise RunFailed(f"lockstep failed{who}: {result['error']}{last}")
        summary: LockstepSummary = result["summary"]
        return summary

    def _let_bridge_say_why(self) -> None:
        """The rig waited for a reply in vain: give the ROS 2 bridge (bounded) the moment
        to end itself. It gives up on a reply before the rig does and exits naming the
        topic it waited on and what the node published; on a loaded machine it may still
        be on its way out when the rig's own timeout fires, and that message is the one
        worth quoting (its last log line, through the dead-process tail below)."""
        bridge = next((p for p in self.procs if p.name == "controller"), None)
        if bridge is None:
            return
        with contextlib.suppress(subprocess.TimeoutExpired):
            bridge.popen.wait(timeout=_BRIDGE_VERDICT_S)

    # -- realtime -----------------------------------------------------------------------
    def run_realtime(self) -> None:
        realtime_run.run(self)

    # -- the end ------------------------------------------------------------------------
    def _close_beside(self, expected: dict[str, int]) -> str | None:
        failure = None
        bes = self.beside
        assert bes is not None
        if not bes.wait_holds(expected, 10.0):
            failure = f"the recording lacks messages: {bes.sink.missing(expected)}"
        # The hosts this launcher started send their final statistics at the master's
        # stop tick, then leave: wait (bounded) for that, and for what they sent.
        deadline = time.monotonic() + 10.0
        while set(self.names) & self.watcher.alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        bes.wait_quiet(0.05, 1.0)
        tick = publish_stop(self.session, self.s)
        bes.sink(key(self.s.rig, Topic.CLOCK_TICK), tick, b"")
        bes.close(self.summary.final_ns if self.summary is not None else None)
        return failure

    def recorder(self) -> ServiceProcess | None:
        return next((p for p in self.procs if p.name == "recorder"), None)

    def close_recording(self, expected: dict[str, int] | None) -> str | None:
        """Let the recorder take everything and close its file; the failure, if any."""
        if self.beside is not None:
            return self._close_beside(expected or {})
        failure = None
        complete = wait_recorder_quiet(self.session, self.s, 10.0, expected)
        if not complete and expected is not None:
            failure = "the recorder did not receive every message"
        publish_stop(self.session, self.s)
        rec = self.recorder()
        assert rec is not None
        try:
            rec.popen.wait(timeout=20.0)
        except subprocess.TimeoutExpired:
            failure = "the recorder did not close the recording in time"
        return failure


def run_networked(s: Scenario, runtime: str, out: Path, *, controller_cmd: str | None,
                  quiet: bool, net: NetworkOptions | None = None,
                  separate: bool = False, shared: bool = False,
                  ros2_cmd: str | None = None, recorder_process: bool = False,
                  decided: DecidedRule | None = None,
                  on_recording: Callable[[Recording], None] | None = None) -> dict[str, Any]:
    """Run ``s`` across processes (see the module docstring); returns the metrics.

    ``decided``: hosted lockstep ends the run as soon as its verdict is final, as
    in-process does (``stopped_early_at_s``); ``--separate-processes`` and realtime
    run to the end. ``on_recording``: called with the recording made in this process
    (lockstep without ``recorder_process``) as its writer kept it. Raises
    :class:`RunFailed` when the run did not complete (what was recorded is written).
    """
    if runtime not in ("lockstep", "realtime"):
        raise RunFailed(f"unknown runtime {runtime!r}")
    if runtime == "lockstep" and separate and (controller_cmd or ros2_cmd) is not None:
        raise RunFailed("--separate-processes with --controller: a swapped controller runs "
                        "against the hosted emulator (the default lockstep), which delivers "
                        "its replies at the instants the built-in controller's would be")
    progress = Progress(s, not quiet)
    rig = _Rig(s, runtime, out, controller_cmd, net or NetworkOptions(), separate, progress,
               shared, ros2_cmd, recorder_process, decided)
    t_start = time.monotonic()
    failure: str | None = None
    try:
        with open_session(rig.topo.launcher) as session:
            rig.session = session
            # Hosted lockstep hands the progress line its messages in memory.
            subs = [] if rig.hosted else [
                session.declare_subscriber(key(s.rig, Topic.WRENCH), progress.on_wrench),
                session.declare_subscriber(key(s.rig, Topic.EVENTS), progress.on_event)]
            with LivelinessWatcher(session, s.rig) as watcher:
                rig.watcher = watcher
                rig.open_recording()
                rig.start_children()
                expected = rig.run_lockstep() if runtime == "lockstep" else None
                if runtime == "realtime":
                    rig.run_realtime()
                progress.show(final=True)
                failure = rig.close_recording(expected)
            for sub in subs:
                sub.undeclare()
    except KeyboardInterrupt:
        stop_all(rig.procs)
        rig.close_beside(None)
        raise
    except RunFailed:
        stop_all(rig.procs)
        rig.close_beside(None)  # what every process sent until it stopped
        with contextlib.suppress(Exception):
            finish_run(s, runtime, out, time.monotonic() - t_start, {})
        raise
    finally:
        stop_all(rig.procs)
        rig.close_beside(None)
    extra: dict[str, Any] = {}
    if rig.decided is not None and rig.summary is not None:
        # Simulated time at which the decided run ended (None: it ran to the end).
        early = rig.summary.stopped_early and rig.watch is not None
        extra["stopped_early_at_s"] = rig.summary.final_ns * 1e-9 if early else None
        extra["stopped_early_why"] = rig.watch.why if early and rig.watch else None
    invalid = dict(rig.beside.sink.invalid) if rig.beside is not None else {}
    kept = rig.beside.sink.recorder.kept if rig.beside is not None else None
    if kept is not None and on_recording is not None:
        on_recording(kept)
    metrics = finish_run(s, runtime, out, time.monotonic() - t_start, invalid, {**extra,
        "service_exit_codes": {p.name: p.popen.returncode for p in rig.procs},
        "controller_cmd": controller_cmd,
        **({"ros2_controller_cmd": ros2_cmd} if ros2_cmd is not None else {}),
        "recording_complete": failure is None,
        **({"machine_probe": rig.machine} if rig.machine is not None else {}),
        **({"controller_scheduling": {**rig.controller_sched,
                                      "policy": rig.controller_policy or "not set"}}
           if rig.controller_sched is not None else {}),
    }, recording=kept)
    if failure:
        raise RunFailed(failure)
    return metrics

