"""The MuJoCo plant's own checks.

The checks both arm plants pass (F = k_e·δ and friction while sliding, tracking,
determinism, limits, frames) are in tests/plant/test_pybullet_plant.py, run on
both. Here: the drive does not give way under the contact load, the effort limit,
the vibration, the placement, and a missing package is one clear error.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.kinematics import PinocchioKinematics
from services.models import RobotModel, robot_model
from services.plant.disturbance import DisturbanceConfig
from services.plant.environment import Environment, Geometry
from services.plant.pybullet_config import PlantConfig
from tests.plant.test_pybullet_plant import ROBOTS, _env
from tests.support.tools import require_module

require_module("mujoco", "uv sync --extra mujoco (bash scripts/setup.sh installs it)")
from services.plant.mujoco_plant import MuJoCoPlant  # noqa: E402


@pytest.fixture(scope="module", params=ROBOTS)
def arm(request: pytest.FixtureRequest) -> tuple[RobotModel, PinocchioKinematics]:
    model = robot_model(request.param)
    return model, PinocchioKinematics.from_model(model)


def test_static_force_is_k_e_times_penetration_and_the_drive_holds(
    arm: tuple[RobotModel, PinocchioKinematics],
) -> None:
    """At rest the force is k_e·δ exactly, and the arm holds the commanded pose
    against 10 N to a micrometre (the PD servo of shared/notes/mujoco.md gave 44 µm)."""
    model, _ = arm
    plant = MuJoCoPlant(model, _env("flat", 1e4), PlantConfig(start_height_m=-0.001))
    for _ in range(300):
        plant.step()
    t = plant.truth()
    assert t.wrench_base[2] == pytest.approx(1e4 * t.penetration_m, rel=1e-6)
    assert t.penetration_m == pytest.approx(0.001, abs=2e-6)
    assert np.linalg.norm(t.wrench_base[:2]) < 1e-6  # no slip, no friction


def test_effort_limit_is_respected_and_reported() -> None:
    model = robot_model("xmate7pro")
    plant = MuJoCoPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=0.1))
    assert not any(plant.truth().at_effort_limit)
    qdot = np.zeros(7)
    qdot[0] = 1.5
    plant.set_joint_velocity_targets(qdot)
    plant.step()
    assert plant.truth().at_effort_limit[0]
    for _ in range(300):
        plant.step()
        tau = plant.applied_torque  # None: a bound showed it below the flags (kinematic step)
        assert tau is None or np.all(np.abs(tau) <= plant.effort_limit * (1 + 1e-9))
    t = plant.truth()
    assert not t.at_effort_limit[0]
    assert t.qdot[0] == pytest.approx(1.5, rel=1e-3)


def test_vibration_is_in_the_wrench_and_the_drive_holds_against_it() -> None:
    """The drive is PyBullet's velocity constraint solved exactly: it holds the tool
    against the vibration (PyBullet's iterative solver lets it move by < 1 mm)."""
    model = robot_model("xmate7pro")
    dist = DisturbanceConfig(enabled=True, sine_amplitude_N=(5.0,), sine_frequency_Hz=(10.0,),
                             sine_direction=(1.0, 0.0, 0.0), noise_std_N=(0.0, 0.0, 0.5))
    quiet = MuJoCoPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=0.05))
    shaken = MuJoCoPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=0.05,
                                                                disturbance=dist),
                         np.random.default_rng(4))
    dev, fx = [], []
    for _ in range(200):
        quiet.step()
        shaken.step()
        t = shaken.truth()
        fx.append(shaken.disturbance_force[0])
        np.testing.assert_allclose(t.wrench_base[:3], shaken.disturbance_force, atol=1e-12)
        np.testing.assert_allclose(t.wrench_base[3:], 0.0, atol=1e-12)
        dev.append(np.abs(t.tool_position_m - quiet.truth().tool_position_m).max())
    assert max(fx) > 4.0 and min(fx) < -4.0  # the 5 N sine was applied
    assert max(dev) < 1e-9


def test_start_height_and_dome_offset_as_pybullet() -> None:
    model = robot_model("xmate7pro")
    for env, cfg in (
        (Environment(geometry=Geometry(kind="slope", angle_deg=20.0)),
         PlantConfig(start_height_m=0.004, tool_axis="normal", contact_point_m=(0.5, 0.05, 0.2))),
        (Environment(geometry=Geometry(kind="curved", radius_m=1.0)),
         PlantConfig(start_height_m=0.0005, contact_point_m=(-0.325, 0.45, 0.30033),
                     dome_top_offset_m=(0.325, 0.0))),
    ):
        plant = MuJoCoPlant(model, env, cfg)
        t = plant.truth()
        d, _ = plant.surface.distance_and_normal(plant.tip_centre())
        assert d - model.tip_radius_m == pytest.approx(cfg.start_height_m, abs=1e-9)
        assert not t.contact and t.penetration_m == 0.0


def test_bad_targets_are_refused() -> None:
    plant = MuJoCoPlant(robot_model("xmate7pro"), Environment(), PlantConfig())
    with pytest.raises(ValueError, match="qdot"):
        plant.set_joint_velocity_targets(np.zeros(6))
    with pytest.raises(ValueError, match="qdot"):
        plant.set_joint_velocity_targets(np.full(7, np.nan))


def test_a_scenario_without_the_package_is_one_error_naming_the_install(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import importlib.util

    from services.config.scenario import load_scenario

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "mujoco" else real(name, *a))
    with pytest.raises(Exception, match=r"plant: mujoco needs the mujoco package.*uv sync"):
        load_scenario("default", ["plant=mujoco"])
    load_scenario("default")  # PyBullet, the default, needs no MuJoCo
