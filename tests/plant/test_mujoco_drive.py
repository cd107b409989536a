"""The MuJoCo plant's kinematic step and the bounds it rests on.

A step whose drive a bound shows unsaturated integrates qacc = dv without solving the
dynamics (services/plant/mujoco_plant.py); these checks hold it to the solved step,
and the bounds (services/plant/mujoco_model.py) to MuJoCo's own mass matrix and bias
forces in random configurations.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.models import robot_model
from services.plant.disturbance import DisturbanceConfig
from services.plant.pybullet_config import PlantConfig
from tests.plant.test_pybullet_plant import ROBOTS, _env
from tests.support.tools import require_module

require_module("mujoco", "uv sync --extra mujoco (bash scripts/setup.sh installs it)")
import mujoco  # noqa: E402

from services.kinematics import PinocchioKinematics  # noqa: E402
from services.plant.mujoco_plant import MuJoCoPlant  # noqa: E402


@pytest.mark.parametrize("robot", ROBOTS)
def test_drive_bounds_hold_in_random_configurations(robot: str) -> None:
    plant = MuJoCoPlant(robot_model(robot), _env("flat", 5e3), PlantConfig())
    m, d, b, n = plant.model, plant.data, plant.bounds, len(plant.joint_names)
    assert b.kinematic
    rng = np.random.default_rng(5)
    col, unit = np.zeros(n), np.eye(n)
    for _ in range(100):
        d.qpos[:] = rng.uniform(plant.lower, plant.upper)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        gravity = d.qfrc_bias.copy()
        rows = np.zeros(n)
        for j in range(n):
            mujoco.mj_mulM(m, d, col, unit[j])
            rows += np.abs(col)
        v = rng.normal(size=n) * rng.uniform(0.01, 3.0)
        d.qvel[:] = v
        mujoco.mj_forward(m, d)
        coriolis = d.qfrc_bias - gravity
        assert np.all(rows <= b.mass_row)
        assert np.all(np.abs(gravity) <= b.gravity)
        assert np.all(np.abs(coriolis) <= np.array(b.coriolis) * np.abs(v).sum() ** 2)


def _run(robot: str, kinematic: bool, counts: dict[str, int],
         monkeypatch: pytest.MonkeyPatch) -> list[np.ndarray]:
    """300 steps pressing in and sliding on the dome, with vibration; truth per step."""
    model = robot_model(robot)
    kin = PinocchioKinematics.from_model(model)
    cfg = PlantConfig(start_height_m=0.0005, disturbance=DisturbanceConfig(
        enabled=True, sine_amplitude_N=(2.0,), sine_frequency_Hz=(20.0,),
        noise_std_N=(0.2, 0.2, 0.5)))
    plant = MuJoCoPlant(model, _env("curved", 1e4), cfg, np.random.default_rng(2))
    plant._kinematic = kinematic
    euler, step2 = mujoco.mj_Euler, mujoco.mj_step2

    def counted_euler(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        counts["kinematic"] += 1
        euler(m, d)

    def counted_step2(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        counts["solved"] += 1
        step2(m, d)

    monkeypatch.setattr(mujoco, "mj_Euler", counted_euler)
    monkeypatch.setattr(mujoco, "mj_step2", counted_step2)
    out = []
    twist = np.array([0.002, 0.0, -0.004, 0.0, 0.0, 0.0])
    for i in range(300):
        if i % 8 == 0:  # a new target every 8 steps, as the UR5's robot server
            plant.set_joint_velocity_targets(kin.qdot_for_twist(plant.truth().q, twist))
        plant.step()
        t = plant.truth()
        out.append(np.concatenate([t.q, t.qdot, t.tool_position_m, t.wrench_base]))
    assert plant.truth().contact
    monkeypatch.undo()
    return out


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_kinematic_step_is_the_solved_step(robot: str,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """Skipping the dynamics where the bound holds changes nothing but rounding."""
    fast = {"kinematic": 0, "solved": 0}
    slow = {"kinematic": 0, "solved": 0}
    a = _run(robot, True, fast, monkeypatch)
    b = _run(robot, False, slow, monkeypatch)
    assert slow == {"kinematic": 0, "solved": 300}
    assert fast["kinematic"] > 250  # in contact and free, with the vibration on
    worst = max(float(np.abs(x - y).max()) for x, y in zip(a, b, strict=True))
    assert worst < 1e-9, worst


def test_a_saturating_step_is_solved() -> None:
    """A step to 1.5 rad/s saturates the base joint: the bound fails, the dynamics are
    solved and the torque clipped (as tests/plant/test_mujoco_plant.py checks)."""
    plant = MuJoCoPlant(robot_model("xmate7pro"), _env("flat", 5e3),
                        PlantConfig(start_height_m=0.1))
    qdot = np.zeros(7)
    qdot[0] = 1.5
    plant.set_joint_velocity_targets(qdot)
    plant.step()
    assert plant.applied_torque is not None
    assert plant.applied_torque[0] == pytest.approx(plant.effort_limit[0])


def test_the_reference_counts_its_steps_to_the_limit_exactly() -> None:
    """The reference's limit check is skipped for the steps it surely stays inside:
    the same reference, bit for bit, as checking every step, up to the stop."""
    model = robot_model("xmate7pro")
    plants = [MuJoCoPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=0.1))
              for _ in range(2)]
    plants[1]._steps_inside = lambda refs: 0  # type: ignore[method-assign]
    qdot = np.zeros(7)
    qdot[5] = 2.0
    for p in plants:
        p.set_joint_velocity_targets(qdot)
    hit = 0
    for _ in range(1500):
        for p in plants:
            p.step()
        assert plants[0].q_ref.tolist() == plants[1].q_ref.tolist()
        assert plants[0].truth().at_position_limit == plants[1].truth().at_position_limit
        hit += plants[0].truth().at_position_limit[5]
    assert hit > 0 and plants[0].q_ref[5] == plants[0].upper[5]
