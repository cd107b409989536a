"""Ordering rules of the in-process reference runtime."""

from __future__ import annotations

import pytest

from protocol import Event, Message, Topic, decode_any
from services.core import Outbound, ServiceCore
from services.runtime.inprocess import (
    CascadeError,
    LockstepContractError,
    Publish,
    RoundCore,
    RuntimeContractError,
    run_inprocess,
)
from services.runtime.schedule import Delivery
from tests.support.toycores import MS, ToyPlant, toy_set


class Probe(ServiceCore):
    """Records every call; publishes one Event on ``out`` at each time in ``fire``."""

    def __init__(self, name: str, inputs: tuple[Topic, ...], fire: tuple[int, ...] = (),
                 out: Topic = Topic.EVENTS, reply_to: Topic | None = None,
                 lazy: bool = False, stamp_offset: int = 0) -> None:
        super().__init__()
        self.name = name
        self.inputs = inputs
        self.lazy = lazy
        self.fire = sorted(fire)
        self.out = out
        self.reply_to = reply_to
        self.stamp_offset = stamp_offset
        self.calls: list[tuple[str, int, str, int]] = []  # (kind, now, source, seq)

    def _msg(self, topic: Topic, now: int) -> Outbound:
        ev = Event(seq=self.next_seq(topic), stamp_ns=now + self.stamp_offset, source=self.name,
                   kind="probe", severity="info")
        return Outbound(topic, ev)

    def start(self, now_ns: int) -> list[Outbound]:
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        self.calls.append(("msg", now_ns, message.source, message.seq))
        if self.reply_to is not None:
            return [self._msg(self.reply_to, now_ns)]
        return []

    def on_timer(self, now_ns: int) -> list[Outbound]:
        self.calls.append(("timer", now_ns, "", -1))
        self.fire.pop(0)
        return [self._msg(self.out, now_ns)]

    def next_wakeup_ns(self) -> int | None:
        return self.fire[0] if self.fire else None


def test_same_instant_order_later_in_pass_earlier_next_pass() -> None:
    # ft_sensor publishes at 5: robot_server (later) handles it in the same pass,
    # plant (earlier) in the next pass at the same instant, still at now=5.
    plant = Probe("plant", (Topic.WRENCH,))
    sensor = Probe("ft_sensor", (), fire=(5,), out=Topic.WRENCH)
    robot = Probe("robot_server", (Topic.WRENCH,), fire=(5,), out=Topic.ROBOT_STATE)
    ctrl = Probe("controller", (Topic.ROBOT_STATE,), reply_to=Topic.COMMAND)
    log: list[tuple[str, str, int]] = []
    s = run_inprocess([ctrl, robot, plant, sensor], 10,
                      lambda k, m, b: log.append((k, m.source, m.stamp_ns)))
    # deliveries before the timer, within one activation
    assert robot.calls == [("msg", 5, "ft_sensor", 0), ("timer", 5, "", -1)]
    assert ctrl.calls == [("msg", 5, "robot_server", 0)]
    assert plant.calls == [("msg", 5, "ft_sensor", 0)]
    assert s.max_passes == 2 and s.instants == 1
    assert [x[1] for x in log] == ["ft_sensor", "robot_server", "controller"]


def test_deliveries_sorted_by_stamp_source_seq() -> None:
    # two producers earlier than the consumer publish at the same instant: the
    # consumer handles them by source order then seq, whatever the list order.
    a = Probe("plant", (), fire=(3, 3), out=Topic.TRUTH)
    b = Probe("ft_sensor", (), fire=(3,), out=Topic.WRENCH)
    c = Probe("controller", (Topic.WRENCH, Topic.TRUTH))
    run_inprocess([c, b, a], 3)
    # the plant's timer fires twice at 3 (second in the next pass): the second
    # truth reaches the controller in a later activation than the first two.
    assert c.calls == [("msg", 3, "plant", 0), ("msg", 3, "ft_sensor", 0),
                       ("msg", 3, "plant", 1)]


def test_cascade_limit_raises_clearly() -> None:
    a = Probe("robot_server", (Topic.COMMAND,), fire=(1,), out=Topic.ROBOT_STATE,
              reply_to=Topic.ROBOT_STATE)
    b = Probe("controller", (Topic.ROBOT_STATE,), reply_to=Topic.COMMAND)
    with pytest.raises(CascadeError, match="more than 8 passes at t=1"):
        run_inprocess([a, b], 5, max_passes=8)


def test_lazy_plant_steps_every_ms_and_latches() -> None:
    cores = toy_set(robot_ms=8, sensor_ms=50)
    plant = cores[0]
    s = run_inprocess(cores, 100 * MS)
    assert s.published["forcehil/local/plant/truth"] == 100
    assert s.published["forcehil/local/ft/wrench"] == 3  # 0, 50, 100 ms
    assert s.published["forcehil/local/robot/command"] == 3
    assert s.final_ns == 100 * MS
    assert isinstance(plant, ToyPlant) and plant.v != 0.0  # joint targets reached the plant


def test_contract_stamp_must_be_publish_instant() -> None:
    bad = Probe("ft_sensor", (), fire=(2,), out=Topic.WRENCH, stamp_offset=1)
    with pytest.raises(LockstepContractError, match="stamp_ns must be the publish instant"):
        run_inprocess([bad], 5)
    assert run_inprocess([Probe("ft_sensor", (), fire=(2,), stamp_offset=1)], 5,
                         check_contract=False).final_ns == 2


def test_contract_reacting_to_lazy_output_is_rejected() -> None:
    plant = Probe("plant", (), fire=(1,), out=Topic.TRUTH, lazy=True)
    sensor = Probe("ft_sensor", (Topic.TRUTH,), reply_to=Topic.WRENCH)
    ctrl = Probe("controller", (Topic.WRENCH,))
    with pytest.raises(LockstepContractError, match="from a lazy core"):
        run_inprocess([plant, sensor, ctrl], 5)


def test_wakeup_in_the_past_is_an_error() -> None:
    class Back(Probe):
        def next_wakeup_ns(self) -> int | None:
            return 3 if not self.calls else 1

    with pytest.raises(RuntimeContractError, match="before now"):
        run_inprocess([Back("ft_sensor", (), fire=(3,))], 10)


def test_deterministic_and_sink_gets_encoded_messages() -> None:
    def record() -> list[tuple[str, bytes]]:
        out: list[tuple[str, bytes]] = []

        def sink(k: str, m: Message, b: bytes) -> None:
            assert decode_any(b) == m
            out.append((k, b))

        run_inprocess(toy_set(robot_ms=1, sensor_ms=4), 200 * MS, sink)
        return out

    a, b = record(), record()
    assert a == b and len(a) > 400


def test_contract_passive_input_must_stay_passive() -> None:
    # a passive input whose handling publishes a consumed topic is rejected ...
    sensor = Probe("ft_sensor", (), fire=(1,), out=Topic.WRENCH)
    robot = Probe("robot_server", (Topic.WRENCH,), reply_to=Topic.ROBOT_STATE)
    robot.passive_inputs = (Topic.WRENCH,)
    ctrl = Probe("controller", (Topic.ROBOT_STATE,))
    with pytest.raises(LockstepContractError, match="passive input ft/wrench"):
        run_inprocess([sensor, robot, ctrl], 5)

    # ... and so is one that moves the wake-up earlier
    class Early(Probe):
        def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
            self.fire.insert(0, now_ns + 1)
            return super().on_message(topic, message, now_ns)

    early = Early("robot_server", (Topic.WRENCH,), fire=(4,), out=Topic.ROBOT_STATE)
    early.passive_inputs = (Topic.WRENCH,)
    with pytest.raises(LockstepContractError, match="moved its wake-up earlier"):
        run_inprocess([Probe("ft_sensor", (), fire=(1,), out=Topic.WRENCH), early], 5)

    # passive inputs must be inputs
    odd = Probe("controller", (Topic.WRENCH,))
    odd.passive_inputs = (Topic.TRUTH,)
    with pytest.raises(ValueError, match="not among its inputs"):
        run_inprocess([odd], 5)


def test_contract_passive_batches_must_keep_their_order() -> None:
    # At t=2 the robot's RobotState reaches the controller (passive) and the sensor
    # in pass 1; the sensor answers with a WrenchSample the controller gets in
    # pass 2. In-process order: state, then sample; lockstep handles a
    # passive-only batch with the next one, sorted (sample first): rejected ...
    def rig(ctrl_fire: tuple[int, ...]) -> tuple[list[Probe], Probe]:
        sensor = Probe("ft_sensor", (Topic.ROBOT_STATE,), reply_to=Topic.WRENCH)
        robot = Probe("robot_server", (), fire=(2,), out=Topic.ROBOT_STATE)
        ctrl = Probe("controller", (Topic.ROBOT_STATE, Topic.WRENCH), fire=ctrl_fire)
        ctrl.passive_inputs = (Topic.ROBOT_STATE,)
        return [sensor, robot, ctrl], ctrl

    cores, _ = rig(())
    with pytest.raises(LockstepContractError, match="would sort after later ones"):
        run_inprocess(cores, 5)
    # ... unless the controller's own timer at 2 makes pass 1 a full activation
    cores, ctrl = rig((2,))
    run_inprocess(cores, 5)
    assert ctrl.calls == [("msg", 2, "robot_server", 0), ("timer", 2, "", -1),
                          ("msg", 2, "ft_sensor", 0)]


def test_real_cores_passive_inputs_hold_the_contract() -> None:
    from services.assembly import build_cores
    from services.config.scenario import load_scenario

    s = load_scenario("default", ["plant=spring1d"], duration_s=1.0)
    cores = build_cores(s)
    assert all(c.passive_inputs for c in cores)
    run_inprocess(cores, s.duration_ns)  # raises on a broken contract


class _DeferringStandIn(RoundCore):
    """Drives a real core as a lockstep host in another process would (without the
    process): passive-only activations are held back, and each round handles the held
    messages at their own instants, then this round's, then the timer."""

    def __init__(self, core: ServiceCore) -> None:
        super().__init__()
        self.core = core
        self.name, self.inputs, self.outputs = core.name, core.inputs, core.outputs
        self.passive_inputs = core.passive_inputs
        self.held: list[Delivery] = []
        self.rounds = 0
        self.handled = 0

    def start(self, now_ns: int) -> list[Outbound]:
        return self.core.start(now_ns)

    def run_round(self, deliveries: list[Delivery], now_ns: int,
                  timer_due: bool) -> list[Outbound]:
        self.held.extend(deliveries)
        if not timer_due and all(d[3] in self.passive_inputs for d in deliveries):
            return []
        self.rounds += 1
        outs: list[Outbound] = []
        held, self.held = self.held, []
        self.handled += len(held)
        for stamp, _src, _seq, topic, msg in held:
            assert not outs or stamp == now_ns, "a passive input published something"
            outs += self.core.on_message(topic, msg, stamp)
        if self.core.next_wakeup_ns() == now_ns:
            outs += self.core.on_timer(now_ns)
        return outs

    def next_wakeup_ns(self) -> int | None:
        return self.core.next_wakeup_ns()


@pytest.mark.parametrize("case", [("default", "plant=spring1d"), ("group3_flat", "plant=spring1d")])
def test_a_round_core_that_defers_passive_inputs_reproduces_the_run(case: tuple[str, str]) -> None:
    """Hosted lockstep's controller stand-in: one call per activation, passive-only ones
    deferred to the next round, gives the in-process run message for message."""
    from services.assembly import build_cores
    from services.config.scenario import load_scenario

    s = load_scenario(case[0], [case[1]], duration_s=1.0)

    def run(stand_in: bool) -> tuple[list[tuple[str, bytes]], _DeferringStandIn | None]:
        cores = build_cores(s)
        wrap = _DeferringStandIn(cores[-1]) if stand_in else None
        got: list[tuple[str, bytes]] = []
        run_inprocess([*cores[:-1], wrap] if wrap else cores, s.duration_ns,
                      lambda k, m, b: got.append((k, b)))
        return got, wrap

    plain, _ = run(False)
    hosted, wrap = run(True)
    assert wrap is not None and 0 < wrap.rounds
    assert any(k.endswith("robot/command") for k, _ in plain)
    assert hosted == plain
    # every input reached the stand-in once: handled in a round, or held for the flush
    inputs = sum(1 for k, _ in plain if k.endswith(("ft/wrench", "robot/state")))
    assert wrap.handled + len(wrap.held) == inputs


def test_an_activation_hook_runs_first_and_publishes_as_the_core() -> None:
    a = Probe("plant", (), fire=(0, 2 * MS))
    b = Probe("ft_sensor", (Topic.EVENTS,))
    seen: list[int] = []

    def hook(now: int, publish: Publish) -> None:
        seen.append(now)
        if now == 2 * MS:
            publish([a._msg(Topic.EVENTS, now)])

    got: list[str] = []
    run_inprocess([a, b], 3 * MS, lambda k, m, _: got.append(f"{m.source}@{m.stamp_ns}"),
                  before={"plant": hook})
    assert seen == [0, 2 * MS]  # the plant's activations only
    assert got == ["plant@0", f"plant@{2 * MS}", f"plant@{2 * MS}"]
    with pytest.raises(ValueError, match="no core named 'nobody'"):
        run_inprocess([a, b], MS, before={"nobody": hook})
