"""The schedule module on its own: which instant, who in which pass, the pass limit.

Pure and fast: members here are indices with a pending count and a wake-up; what
an activation publishes is a table of who it feeds.
"""

from __future__ import annotations

import pytest

from protocol import Event, Topic
from services.core import SERVICE_ORDER
from services.runtime.schedule import (
    CascadeError,
    Delivery,
    Instant,
    Pass,
    delivery_key,
    next_instant,
    next_round_instant,
    order_cores,
    order_of,
    sort_deliveries,
)
from tests.support.toycores import ToyController, ToyPlant, ToySensor

NAMES = list(SERVICE_ORDER[:4])


class _Toy:
    """Members with pending messages and wake-ups; activating one hands a message to
    each member in ``feeds[i]`` and fires its timer if due (deliveries first)."""

    def __init__(self, t_ns: int, wake: list[int | None], feeds: dict[int, list[int]],
                 budget: int = 1_000) -> None:
        self.t_ns = t_ns
        self.wake = wake
        self.feeds = feeds
        self.pending = [0] * len(wake)
        self.log: list[tuple[int, int, str]] = []  # (pass, member, what)
        self.budget = budget  # messages left to publish (bounds a cascade)

    def has_work(self, i: int, ps: Pass) -> bool:
        return self.pending[i] > 0 or self.wake[i] == ps.t_ns

    def activate(self, i: int, ps: Pass) -> None:
        if self.pending[i]:
            self.log.append((ps.number, i, f"deliveries x{self.pending[i]}"))
            self.pending[i] = 0
            self.publish(i)
        if self.wake[i] == ps.t_ns:
            self.log.append((ps.number, i, "timer"))
            self.wake[i] = None
            self.publish(i)

    def publish(self, i: int) -> None:
        for j in self.feeds.get(i, ()):
            if self.budget > 0:
                self.budget -= 1
                self.pending[j] += 1

    def run(self, max_passes: int = 64) -> Instant:
        inst = Instant(self.t_ns, NAMES, self.has_work, max_passes=max_passes)
        for ps in inst:
            for i in ps:
                self.activate(i, ps)
        return inst


def test_later_members_in_the_same_pass_earlier_ones_in_the_next() -> None:
    # plant -> sensor (later: same pass) -> controller -> robot_server (earlier: next pass)
    toy = _Toy(5, [5, None, None, None], {0: [1], 1: [3], 3: [2]})
    inst = toy.run()
    assert toy.log == [(0, 0, "timer"), (0, 1, "deliveries x1"), (0, 3, "deliveries x1"),
                       (1, 2, "deliveries x1")]
    assert inst.passes == 2


def test_deliveries_before_the_timer_of_the_same_member() -> None:
    toy = _Toy(7, [7, 7, None, None], {0: [1]})
    toy.run()
    assert toy.log == [(0, 0, "timer"), (0, 1, "deliveries x1"), (0, 1, "timer")]


def test_a_quiet_instant_has_no_pass() -> None:
    toy = _Toy(3, [4, None, None, None], {})
    inst = toy.run()
    assert (toy.log, inst.passes) == ([], 0)


def test_has_work_is_asked_when_the_members_turn_comes() -> None:
    asked: list[tuple[int, int, list[int]]] = []

    def has_work(i: int, ps: Pass) -> bool:
        asked.append((ps.number, i, list(ps.active)))
        return ps.number == 0 and i in (1, 2)

    inst = Instant(0, NAMES, has_work)
    seen = []
    for ps in inst:
        for i in ps:
            seen.append(i)
            asked.append((-1, i, []))  # the activation, between the questions
    assert seen == [1, 2]
    assert asked == [(0, 0, []), (0, 1, []), (-1, 1, []), (0, 2, [1]), (-1, 2, []),
                     (0, 3, [1, 2]), (1, 0, []), (1, 1, []), (1, 2, []), (1, 3, [])]
    assert inst.passes == 1


def test_a_cascade_stops_after_max_passes_naming_the_busy_members() -> None:
    # robot_server and sensor feed each other: robot_server -> sensor is earlier (next pass)
    toy = _Toy(1, [None, None, 1, None], {1: [2], 2: [1]})
    with pytest.raises(CascadeError, match=r"more than 8 passes at t=1 ns: \['ft_sensor'\]"):
        toy.run(max_passes=8)
    assert max(p for p, _, _ in toy.log) == 7  # exactly 8 passes ran


def test_a_cascade_that_ends_at_the_limit_is_fine() -> None:
    toy = _Toy(1, [None, None, 1, None], {1: [2], 2: [1]}, budget=6)
    inst = toy.run(max_passes=4)
    assert inst.passes == 4


def test_max_passes_must_be_positive() -> None:
    with pytest.raises(ValueError, match="max_passes"):
        Instant(0, NAMES, lambda i, ps: False, max_passes=0)


def test_deliveries_sort_by_stamp_source_seq_only() -> None:
    m = Event(seq=0, stamp_ns=0, source="plant", kind="k", severity="info")
    ds: list[Delivery] = [(5, 2, 0, Topic.ROBOT_STATE, m), (5, 1, 9, Topic.WRENCH, m),
                          (4, 3, 1, Topic.COMMAND, m), (5, 1, 2, Topic.TRUTH, m)]
    assert [delivery_key(d) for d in sort_deliveries(ds)] == [(4, 3, 1), (5, 1, 2), (5, 1, 9),
                                                              (5, 2, 0)]


def test_next_instant() -> None:
    assert next_instant([None, 30, 10, 20], 100) == 10
    assert next_instant([None, None], 100) is None
    assert next_instant([101, None], 100) is None
    assert next_instant([100], 100) == 100  # until is inclusive
    assert next_instant([10**15], None) == 10**15


def test_next_round_instant_gives_lazy_members_only_the_flush() -> None:
    lazy = [True, False, False]
    assert next_round_instant([1, 50, None], lazy, 100) == 50  # not the lazy 1
    assert next_round_instant([1, None, 200], lazy, 100) == 100  # the flush at until
    assert next_round_instant([101, None, 200], lazy, 100) is None
    assert next_round_instant([None, None, None], lazy, 100) is None


def test_order_cores() -> None:
    cores = [ToyController(), ToyPlant(), ToySensor()]
    assert [c.name for c in order_cores(cores)] == ["plant", "ft_sensor", "controller"]
    assert order_of("controller") == SERVICE_ORDER.index("controller")
    with pytest.raises(ValueError, match="two cores are named 'plant'"):
        order_cores([ToyPlant(), ToyPlant()])
