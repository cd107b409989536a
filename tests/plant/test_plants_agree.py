"""The PyBullet and MuJoCo arms and the paper's 1-D model agree on the contact force.

The same speedl command history (press down at 2 mm/s, then hold) goes through
the same robot server into each plant; once settled the forces match within 2%.
"""

from __future__ import annotations

import pytest

from protocol import GroundTruth, Message, Topic, VelocityCommand
from services.assembly import build_core
from services.config.scenario import load_scenario
from services.core import Outbound, ServiceCore
from services.runtime.inprocess import run_inprocess
from tests.support.tools import require_module


class PressThenHold(ServiceCore):
    """A scripted controller: -z at ``speed`` until ``until_ns``, then zero."""

    name = "controller"
    inputs = ()
    outputs = (Topic.COMMAND,)

    def __init__(self, speed_m_s: float, until_ns: int, period_ns: int = 8_000_000) -> None:
        super().__init__()
        self.speed, self.until, self.period = speed_m_s, until_ns, period_ns
        self.next = 0

    def start(self, now_ns: int) -> list[Outbound]:
        self.next = now_ns
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        return []

    def on_timer(self, now_ns: int) -> list[Outbound]:
        self.next = now_ns + self.period
        vz = -self.speed if now_ns < self.until else 0.0
        cmd = VelocityCommand(seq=self.next_seq(Topic.COMMAND), stamp_ns=now_ns, source=self.name,
                              twist=(0.0, 0.0, vz, 0.0, 0.0, 0.0), accel_m_s2=1.0,
                              watchdog_ns=500_000_000)
        return [Outbound(Topic.COMMAND, cmd)]

    def next_wakeup_ns(self) -> int | None:
        return self.next


def settled_force(plant: str, k_e: float) -> float:
    s = load_scenario("default", [f"plant={plant}", f"environment.material.k_e_N_per_m={k_e}",
                                  "motion.start_height_m=0.001"], duration_s=4.0)
    cores = [build_core("plant", s), build_core("robot_server", s),
             PressThenHold(0.002, 2_000_000_000)]
    last: list[GroundTruth] = []

    def sink(key: str, msg: Message, _: bytes) -> None:
        if isinstance(msg, GroundTruth):
            last[:] = [msg]

    run_inprocess(cores, s.duration_ns, sink, rig=s.rig)
    cores[0].plant.close()  # type: ignore[attr-defined]
    print(f"{plant} k_e {k_e:g}: settled F_z {last[0].wrench_base[2]:.5f} N")
    return last[0].wrench_base[2]


@pytest.mark.parametrize("k_e", [2e3, 1e4])
def test_pybullet_and_spring1d_agree_within_2_percent(k_e: float) -> None:
    f_arm = settled_force("pybullet", k_e)
    f_1d = settled_force("spring1d", k_e)
    # 2 s at 2 mm/s from 1 mm above: ~3 mm of penetration once the lag has settled
    # (less by what the server's stop ramp trims off the lag's tail)
    assert f_1d == pytest.approx(k_e * 0.003, rel=0.1)
    assert f_arm == pytest.approx(f_1d, rel=0.02)


@pytest.mark.parametrize("k_e", [2e3, 1e4])
def test_mujoco_and_spring1d_agree_within_2_percent(k_e: float) -> None:
    require_module("mujoco", "uv sync --extra mujoco (bash scripts/setup.sh installs it)")
    f_arm = settled_force("mujoco", k_e)
    f_1d = settled_force("spring1d", k_e)
    assert f_1d == pytest.approx(k_e * 0.003, rel=0.1)
    assert f_arm == pytest.approx(f_1d, rel=0.02)
