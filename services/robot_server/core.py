"""``RobotServerCore``: the emulated robot's speedl-like velocity interface.

Inputs: ``VelocityCommand`` (through the command link: latency), ``GroundTruth``
(the robot's joint encoders and, for the protective stop, its force sensing),
``WrenchSample`` (only its ``seq``: which sample still awaits the controller's
answer, for lockstep). Outputs at each control tick ``k * period_ns``:
``JointTargets`` to the plant (no link: it is inside the robot) and a
``RobotState`` through the state link. A protective stop is released only by
:meth:`RobotServerCore.unlock` (the host's ``robot/unlock`` query, or the
scenario's operator). See ``docs/robot_server.md``.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from protocol import (
    GroundTruth,
    Message,
    OutOfRange,
    RobotState,
    Topic,
    UnlockReply,
    VelocityCommand,
    WrenchSample,
)
from services.core import Outbound, ServiceCore
from services.kinematics import DampedInverse, Kinematics, scale_to_joint_limits
from services.links import Link
from services.robot_server.config import OperatorConfig, RobotServerConfig
from services.robot_server.fast import (
    _finite_vec,
    _floats,
    _is_int,
    _joint_targets,
    _restamped,
    _robot_state,
)
from services.robot_server.server import (
    VelocityShaper,
    clamp_angular,
    clamp_twist,
    quat_integrate_floats,
    rotation_error_floats,
)
from services.robot_server.unlock import unlock_verdict

__all__ = ["RobotServerCore"]

_NS_PER_S = 1e9
_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class RobotServerCore(ServiceCore):
    """The robot velocity server as a pure state machine.

    config: limits, period, lag, links. kinematics: the arm's (or the point
    plant's) kinematics; its joint order is that of GroundTruth.q_rad.
    physics_step_ns: the plant's step; the period must be a whole multiple
    and every link delays by at least one step. rng: the only randomness (the
    links' delay and loss draws). operator: a scripted unlock after each
    protective stop (None: nobody unlocks the robot but a ``robot/unlock`` request).
    """

    name = "robot_server"
    inputs = (Topic.COMMAND, Topic.TRUTH, Topic.WRENCH)
    outputs = (Topic.JOINT_TARGETS, Topic.ROBOT_STATE, Topic.EVENTS)
    passive_inputs = (Topic.TRUTH, Topic.WRENCH)

    def __init__(self, config: RobotServerConfig, kinematics: Kinematics,
                 physics_step_ns: int, rng: np.random.Generator,
                 operator: OperatorConfig | None = None) -> None:
        super().__init__()
        if not _is_int(physics_step_ns) or physics_step_ns <= 0:
            raise ValueError("physics_step_ns: must be an int > 0")
        self.config = config
        self.kin = kinematics
        self.period_ns = config.period_ns
        if self.period_ns % physics_step_ns:
            raise ValueError(f"period_ms: {config.period_ms} ms is not a whole multiple of the "
                             f"physics step {physics_step_ns} ns")
        self.physics_step_ns = physics_step_ns
        cmd_rng, state_rng = rng.spawn(2)
        self.command_link: Link[VelocityCommand] = Link(config.command_link, cmd_rng,
                                                        physics_step_ns)
        self.state_link: Link[RobotState] = Link(config.state_link, state_rng, physics_step_ns)
        self._dt_s = self.period_ns / _NS_PER_S
        self._max_watchdog_ns = round(config.max_watchdog_ms * 1e6)
        self._operator_after_ns = None if operator is None else operator.unlock_after_ns
        self._lo = np.array(config.workspace.min_m, dtype=float)
        self._hi = np.array(config.workspace.max_m, dtype=float)
        self._lo_list: list[float] = self._lo.tolist()
        self._hi_list: list[float] = self._hi.tolist()

        self.shaper = VelocityShaper(config.T_R_s)
        #: dls_inverse with config.ik, bit-identical, skipping provably unneeded work.
        self._dls = DampedInverse(config.ik)
        self.mode = "running"
        #: The twist the server tracks toward (after clamping; 6 floats): zero when stopped.
        self.target_twist: tuple[float, ...] = _ZERO6
        self.accel = config.max_accel_m_s2
        self.last_command_seq = -1
        self._last_command_stamp_ns = -1
        self._deadline_ns = 0
        self._next_tick_ns = 0
        self._last_tick_ns: int | None = None
        self._truth: GroundTruth | None = None
        #: Largest force above the trip threshold since the last tick (0: none).
        self._max_force_N = 0.0
        self._latest_force_N = 0.0
        #: Force above which a protective stop trips: the limit, or after an
        #: unlock in over-limit contact the force held at rest plus a margin, then
        #: the lowest force since plus the margin (may back off, may not push
        #: harder), down to the limit.
        self._force_trip_N = config.force_limit_N
        self._trip_margin_N = config.reenable_force_margin_N
        #: The protective stop's tick (None: not in protective stop).
        self._stopped_ns: int | None = None
        #: When the scenario's operator asks for an unlock (None: not due).
        self._operator_due_ns: int | None = None
        #: Stopped and at rest: the watched force is tracked in _rest_peak_N.
        self._rest_watch = False
        #: Largest watched force while stopped at rest (the unlock's threshold).
        self._rest_peak_N = 0.0
        #: Unlock requests answered (the UnlockReply seq), accepted, refused.
        self.unlock_requests = 0
        self.unlocks_accepted = 0
        #: The limit watches the true contact force (else the F/T samples).
        self._watch_contact = config.force_limit_source == "contact"
        #: Per axis, the side of the workspace box a truth since the last tick was
        #: outside of (+1.0 / -1.0), or None: every one was inside.
        self._outside_sign: list[float] | None = None
        #: The orientation hold's reference quaternion (xyzw floats).
        self._q_ref: list[float] | None = None
        self._latest_sample_seq = -1
        self._latest_answered = -1
        #: Why commands were rejected (``rejected`` counts them per topic).
        self.reject_reasons: Counter[str] = Counter()
        #: The latest rejection, ``"<reason>: <field> <detail>"`` (every one, while the
        #: events are rate-limited: what ``forcehil check-controller`` reports).
        self.last_rejection = ""
        #: Commands accepted but scaled down to the speed limits.
        self.clamped = 0
        #: Valid commands that could not move the robot (protective stop).
        self.ignored_while_stopped = 0
        #: Ticks at which the joint speed limits slowed the tool down.
        self.joint_limited_ticks = 0

    # -- lockstep ----------------------------------------------------------------
    def awaiting_reply_to(self) -> int | None:
        """``seq`` of the latest WrenchSample no command has answered yet, else None.

        Any well-formed command counts as an answer (``in_reply_to >= seq``),
        valid or not, so an invalid reply cannot stall a lockstep round.
        """
        if self._latest_sample_seq > self._latest_answered:
            return self._latest_sample_seq
        return None

    # -- ServiceCore ---------------------------------------------------------------
    def start(self, now_ns: int) -> list[Outbound]:
        self._deadline_ns = now_ns + round(self.config.default_watchdog_ms * 1e6)
        self._next_tick_ns = -(-now_ns // self.period_ns) * self.period_ns
        return []

    def next_wakeup_ns(self) -> int | None:
        # min() of the tick and the links' due times, without building a list.
        t = self._next_tick_ns
        due = self.command_link.next_due_ns()
        if due is not None and due < t:
            t = due
        due = self.state_link.next_due_ns()
        if due is not None and due < t:
            t = due
        due = self._operator_due_ns
        if due is not None and due < t:
            t = due
        return t

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        if topic is Topic.COMMAND and isinstance(message, VelocityCommand):
            return self._receive_command(message, now_ns)
        if topic is Topic.TRUTH and isinstance(message, GroundTruth):
            return self._receive_truth(message, now_ns)
        if topic is Topic.WRENCH and isinstance(message, WrenchSample):
            if _is_int(message.seq):
                self._latest_sample_seq = max(self._latest_sample_seq, message.seq)
            if not self._watch_contact and _finite_vec(message.force_N, 3):
                force = math.hypot(*message.force_N)
                self._latest_force_N = force
                self._observe_force(force)
            return []
        return self._reject(topic, "wrong_type", "message",
                            f"{type(message).__name__} on {topic.value}", now_ns)

    def link_latencies(self) -> dict[str, float]:
        """Both links' counters and scheduled latencies (a host publishes them)."""
        return {**self.command_link.stats("command."), **self.state_link.stats("state.")}

    def on_timer(self, now_ns: int) -> list[Outbound]:
        out: list[Outbound] = []
        if self._operator_due_ns is not None and now_ns >= self._operator_due_ns:
            # The operator's unlock comes first at its instant: a command the link
            # delivers at the same instant is the first one after the unlock.
            self._operator_due_ns = None
            out += self.unlock(now_ns, "operator")[1]
        for msg in self.command_link.pop_due(now_ns):
            out += self._apply_command(msg, now_ns)
        if now_ns >= self._next_tick_ns:
            out += self._tick(now_ns)
            # The next grid point strictly after now, even if a tick was late.
            self._next_tick_ns = (now_ns // self.period_ns + 1) * self.period_ns
        for state in self.state_link.pop_due(now_ns):
            out.append(Outbound(Topic.ROBOT_STATE, _restamped(
                state, self.next_seq(Topic.ROBOT_STATE), now_ns)))
        return out

    # -- inputs --------------------------------------------------------------------
    def _reject(self, topic: Topic, reason: str, field: str, detail: str,
                now_ns: int) -> list[Outbound]:
        self.reject_reasons[reason] += 1
        self.last_rejection = f"{reason}: {field} {detail}"
        return self.on_invalid(topic, OutOfRange(field, f"{reason}: {detail}"), now_ns)

    def _receive_command(self, cmd: VelocityCommand, now_ns: int) -> list[Outbound]:
        if _is_int(cmd.in_reply_to):
            self._latest_answered = max(self._latest_answered, cmd.in_reply_to)
        if not _finite_vec(cmd.twist, 6):
            return self._reject(Topic.COMMAND, "malformed", "twist",
                                "not 6 finite numbers", now_ns)
        accel = cmd.accel_m_s2
        if not (isinstance(accel, (int, float)) and not isinstance(accel, bool)
                and math.isfinite(accel) and accel >= 0.0):
            return self._reject(Topic.COMMAND, "malformed", "accel_m_s2",
                                f"{accel!r} is not a finite number >= 0", now_ns)
        if not (_is_int(cmd.watchdog_ns) and cmd.watchdog_ns > 0):
            return self._reject(Topic.COMMAND, "malformed", "watchdog_ns",
                                f"{cmd.watchdog_ns!r} is not an int > 0", now_ns)
        if not (_is_int(cmd.seq) and cmd.seq >= 0 and _is_int(cmd.stamp_ns)):
            return self._reject(Topic.COMMAND, "malformed", "seq",
                                "seq and stamp_ns must be ints, seq >= 0", now_ns)
        if cmd.stamp_ns > now_ns + self.period_ns:
            return self._reject(Topic.COMMAND, "future", "stamp_ns",
                                f"{cmd.stamp_ns} is after now {now_ns}", now_ns)
        lin = math.hypot(*cmd.twist[:3])
        ang = math.hypot(*cmd.twist[3:])
        cap = self.config.reject_speed_factor
        if lin > cap * self.config.max_tool_speed_m_s \
                or ang > cap * self.config.max_tool_speed_rad_s:
            return self._reject(
                Topic.COMMAND, "over_limit", "twist",
                f"|v| {lin:.4g} m/s, |w| {ang:.4g} rad/s above the hard cap "
                f"{cap * self.config.max_tool_speed_m_s:.4g} m/s, "
                f"{cap * self.config.max_tool_speed_rad_s:.4g} rad/s", now_ns)
        self.command_link.send(cmd, now_ns)
        return []

    def _apply_command(self, cmd: VelocityCommand, now_ns: int) -> list[Outbound]:
        """A command the link delivers now: ordering and age checks, then it takes effect."""
        watchdog_ns = min(cmd.watchdog_ns, self._max_watchdog_ns)
        if cmd.seq <= self.last_command_seq:
            return self._reject(Topic.COMMAND, "out_of_order", "seq",
                                f"{cmd.seq} <= last applied {self.last_command_seq}", now_ns)
        if cmd.stamp_ns < self._last_command_stamp_ns:
            return self._reject(Topic.COMMAND, "stale", "stamp_ns",
                                f"{cmd.stamp_ns} older than last applied "
                                f"{self._last_command_stamp_ns}", now_ns)
        if now_ns - cmd.stamp_ns >= watchdog_ns:
            return self._reject(Topic.COMMAND, "stale", "stamp_ns",
                                f"{(now_ns - cmd.stamp_ns) / 1e6:.3f} ms old, watchdog "
                                f"{watchdog_ns / 1e6:.3f} ms", now_ns)
        twist, clamped = clamp_twist(np.array(cmd.twist, dtype=float),
                                     self.config.max_tool_speed_m_s,
                                     self.config.max_tool_speed_rad_s)
        self.clamped += int(clamped)
        self.last_command_seq = cmd.seq
        self._last_command_stamp_ns = cmd.stamp_ns
        self._deadline_ns = now_ns + watchdog_ns
        out: list[Outbound] = []
        if self.mode == "protective_stop":
            # Nothing a controller sends releases a protective stop, zero twists
            # included: only unlock() does (issue 24).
            self.ignored_while_stopped += 1
            return out
        if self.mode == "watchdog_stop":
            self.mode = "running"
            self._q_ref = None
            out.append(self.event(now_ns, "running", "info",
                                  "valid command after a watchdog stop: running",
                                  seq=cmd.seq))
        self.target_twist = tuple(twist.tolist())
        accel = cmd.accel_m_s2
        self.accel = self.config.max_accel_m_s2 if accel == 0.0 or \
            accel > self.config.max_accel_m_s2 else float(accel)
        return out

    def _receive_truth(self, truth: GroundTruth, now_ns: int) -> list[Outbound]:
        n = self.kin.n_joints
        if not (_finite_vec(truth.q_rad, n) and _finite_vec(truth.tool_position_m, 3)
                and _finite_vec(truth.tool_orientation_xyzw, 4)
                and _finite_vec(truth.wrench_base, 6) and _is_int(truth.sim_ns)):
            return self._reject(Topic.TRUTH, "malformed", "q_rad",
                                f"ground truth with non-finite or wrong-size fields "
                                f"({n} joints expected)", now_ns)
        self._truth = truth
        if self._watch_contact:
            force = math.hypot(*truth.wrench_base[:3])
            self._latest_force_N = force
            # Steps between published truths (their wrenches come in the sensor frame;
            # the magnitude is frame-free): a spike between them still trips.
            tr = truth.wrench_trace
            for i in range(0, len(tr) - 5, 6):
                f_i = math.hypot(tr[i], tr[i + 1], tr[i + 2])
                if f_i > force:
                    force = f_i
            self._observe_force(force)
        # Per-axis float comparisons: same result as the numpy where() chain, without
        # three array allocations per GroundTruth. Inside the box nothing changes.
        p = truth.tool_position_m
        lo, hi = self._lo_list, self._hi_list
        if not (lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] and lo[2] <= p[2] <= hi[2]):
            sign = [0.0, 0.0, 0.0] if self._outside_sign is None else self._outside_sign
            for i in range(3):
                if p[i] > hi[i]:
                    sign[i] = 1.0
                elif p[i] < lo[i]:
                    sign[i] = -1.0
            self._outside_sign = sign
        return []

    def _observe_force(self, force: float) -> None:
        """One reading of the watched force (``force_limit_source``): latch a trip."""
        margin = self._trip_margin_N
        if force + margin < self._force_trip_N:
            # After an unlock in over-limit contact the threshold follows the force down
            # as the robot backs off (plus the margin: the reading's jitter), to the
            # limit; pushing back in trips. At the limit this changes nothing.
            self._force_trip_N = max(self.config.force_limit_N, force + margin)
        if force > self._force_trip_N:
            # Kept until the tick, so a spike between ticks still trips.
            self._max_force_N = max(self._max_force_N, force)
        if self._rest_watch and force > self._rest_peak_N:
            # The largest force while stopped at rest: in a contact the reading still
            # jitters (per physics step, or sensor noise), and an unlock with one
            # reading as threshold would trip again on the next.
            self._rest_peak_N = force

    # -- unlock ------------------------------------------------------------------------
    def unlock_decision(self, now_ns: int) -> tuple[bool, str]:
        """Whether an unlock request at ``now_ns`` is accepted, and why (no side effect)."""
        return unlock_verdict(self.mode, self._stopped_ns, now_ns,
                              self.config.unlock_min_delay_s, self.shaper.at_rest)

    def unlock(self, now_ns: int, by: str = "request") -> tuple[UnlockReply, list[Outbound]]:
        """An unlock request at ``now_ns`` (``by``: who asked, for the event): the
        reply, and the ``unlocked`` / ``unlock_refused`` event to publish.

        Accepted, the robot runs again from rest (zero target twist), with
        ``default_watchdog_ms`` of grace for its first command; in a contact above
        the limit, the trip threshold is the largest force held at rest plus
        ``reenable_force_margin_N``, then follows the force down (_observe_force).
        """
        accepted, reason = self.unlock_decision(now_ns)
        values: dict[str, float] = {}
        if self._stopped_ns is not None:
            values["since_stop_s"] = (now_ns - self._stopped_ns) / _NS_PER_S
        reply = UnlockReply(seq=self.unlock_requests, stamp_ns=now_ns, source=self.name,
                            accepted=accepted, reason=reason)
        self.unlock_requests += 1
        if not accepted:
            return reply, [self.event(now_ns, "unlock_refused", "warning",
                                      f"{by}: {reason}", **values)]
        self.unlocks_accepted += 1
        limit = self.config.force_limit_N
        held = max(self._latest_force_N, self._rest_peak_N)
        self._force_trip_N = limit if held <= limit \
            else held + self.config.reenable_force_margin_N
        self._max_force_N = 0.0  # readings before the unlock do not trip it again
        self.mode = "running"
        self.target_twist = _ZERO6
        self._q_ref = None
        self._stopped_ns = None
        self._operator_due_ns = None
        self._rest_watch = False
        self._deadline_ns = max(self._deadline_ns,
                                now_ns + round(self.config.default_watchdog_ms * 1e6))
        return reply, [self.event(now_ns, "unlocked", "info", f"{by}: {reason}",
                                  trip_threshold_N=self._force_trip_N, **values)]

    # -- the control tick ------------------------------------------------------------
    def _protect(self, now_ns: int, why: str, detail: str, **values: float) -> list[Outbound]:
        self.mode = "protective_stop"
        self.target_twist = _ZERO6
        self._stopped_ns = now_ns
        self._rest_watch = False
        self._rest_peak_N = 0.0
        if self._operator_after_ns is not None:
            self._operator_due_ns = now_ns + self._operator_after_ns
        return [self.event(now_ns, "protective_stop", "error", f"{why}: {detail}", **values)]

    def _safety(self, now_ns: int) -> list[Outbound]:
        out: list[Outbound] = []
        max_force, self._max_force_N = self._max_force_N, 0.0
        outside, self._outside_sign = self._outside_sign, None
        if self.mode != "protective_stop":
            if max_force > 0.0:
                out += self._protect(now_ns, "force", f"{max_force:.3f} N above the limit "
                                     f"{self._force_trip_N:.3f} N", force_N=max_force)
            elif outside is not None and any(outside):
                # Outside the box only trips while the robot drives (or is about to
                # drive) further out, so an unlocked robot can move back in.
                tw, lag = self.target_twist, self.shaper.lag_floats
                if any(outside[i] * tw[i] > 0.0 for i in range(3)) \
                        or any(outside[i] * lag[i] > 0.0 for i in range(3)):
                    assert self._truth is not None
                    p = self._truth.tool_position_m
                    out += self._protect(now_ns, "workspace",
                                         f"TCP {tuple(round(x, 4) for x in p)} m left the box",
                                         x_m=p[0], y_m=p[1], z_m=p[2])
        if self.mode == "running" and now_ns >= self._deadline_ns:
            self.mode = "watchdog_stop"
            self.target_twist = _ZERO6
            out.append(self.event(now_ns, "watchdog_stop", "warning",
                                  "no valid command within the watchdog time",
                                  last_command_seq=self.last_command_seq))
        if self.mode == "protective_stop" and not self._rest_watch and self.shaper.at_rest:
            self._rest_watch = True
            self._rest_peak_N = self._latest_force_N
        return out

    def _tick(self, now_ns: int) -> list[Outbound]:
        # Six-vectors are tuples / lists of Python floats here: the same IEEE operations,
        # in the same order, as the numpy formulation (tests/robot_server/test_rs_floats.py).
        out = self._safety(now_ns)
        dt_s = self._dt_s if self._last_tick_ns is None \
            else (now_ns - self._last_tick_ns) / _NS_PER_S
        self._last_tick_ns = now_ns
        running = self.mode == "running"
        if running:
            twist = self.shaper.step_floats(self.target_twist, self.accel, dt_s)
        else:
            # A stop is the robot's own braking of its actual motion (not a target
            # through the speedl lag): docs/robot_server.md "Stop model".
            twist = self.shaper.brake_floats(self.config.stop_decel_m_s2, dt_s)
        truth = self._truth
        if truth is None:
            # No joint state yet: hold the joints still.
            qdot_rad_s: tuple[float, ...] = (0.0,) * self.kin.n_joints
        else:
            quat, jac = self.kin.orientation_jacobian(np.array(truth.q_rad, dtype=float))
            gain = self.config.orientation_hold_gain_per_s
            if running and gain > 0.0:
                cur = quat.tolist()
                if self._q_ref is None:
                    self._q_ref = cur
                e0, e1, e2 = rotation_error_floats(self._q_ref, cur)
                ik_twist = np.array(clamp_angular(
                    [twist[0], twist[1], twist[2],
                     twist[3] + gain * e0, twist[4] + gain * e1, twist[5] + gain * e2],
                    self.config.max_tool_speed_rad_s))
                # The reference follows the commanded rotation, so only drift is corrected.
                self._q_ref = quat_integrate_floats(self._q_ref, twist[3], twist[4], twist[5],
                                                    self._dt_s)
            else:
                self._q_ref = None
                ik_twist = np.array(twist)
            qdot, scale = scale_to_joint_limits(self._dls(jac, ik_twist),
                                                self.kin.velocity_limits)
            self.joint_limited_ticks += int(scale < 1.0)
            qdot_rad_s = _floats(qdot)
        out.append(Outbound(Topic.JOINT_TARGETS, _joint_targets(
            seq=self.next_seq(Topic.JOINT_TARGETS), stamp_ns=now_ns, source=self.name,
            apply_ns=now_ns, qdot_rad_s=qdot_rad_s)))
        if truth is not None:
            self.state_link.send(_robot_state(
                seq=-1, stamp_ns=now_ns, source=self.name,
                measured_ns=truth.sim_ns, mode=self.mode,
                q_rad=truth.q_rad, qdot_rad_s=truth.qdot_rad_s,
                tool_position_m=truth.tool_position_m,
                tool_orientation_xyzw=truth.tool_orientation_xyzw,
                tool_twist=truth.tool_twist,
                # The same tuple object while the tracked twist keeps its bits (a held
                # command): the recorder reuses the encoding of an identical tuple.
                commanded_twist=self.shaper.tracked_floats,
                last_command_seq=self.last_command_seq,
            ), now_ns)
        return out
