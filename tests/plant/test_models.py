"""Robot models: URDF generation, frames, home poses, PyBullet vs pinocchio kinematics."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from services.kinematics import PinocchioKinematics
from services.models import TCP_FRAME, RobotModel, robot_model, robot_names
from services.plant.environment import Environment
from services.plant.pybullet_plant import PlantConfig, PyBulletPlant

#: A robot model and its kinematics.
Arm = tuple[RobotModel, PinocchioKinematics]

ROBOTS = ("ur5", "xmate7pro")


@pytest.fixture(scope="module", params=ROBOTS)
def arm(request: pytest.FixtureRequest) -> Arm:
    model = robot_model(request.param)
    return model, PinocchioKinematics.from_model(model)


def test_names_and_unknown_robot() -> None:
    assert set(robot_names()) == set(ROBOTS)
    with pytest.raises(ValueError, match="unknown"):
        robot_model("kuka")


def test_urdf_is_cached_by_content(arm: Arm) -> None:
    model, _ = arm
    text = open(model.urdf_path).read()
    assert TCP_FRAME in text and "ft_sensor" in text
    assert "package://" not in text  # absolute mesh paths for PyBullet
    for line in text.splitlines():
        if "<mesh filename=" in line:
            path = line.split('filename="')[1].split('"')[0]
            assert path.startswith("/") and open(path, "rb").read(4)
    # Same content, same file name (content address): concurrent processes agree.
    robot_model.cache_clear()
    assert robot_model(model.name).urdf_path == model.urdf_path


def test_home_pose_points_tool_down_and_is_not_singular(
    arm: Arm,
) -> None:
    model, kin = arm
    p, rot = kin.pose(np.array(model.home_q))
    np.testing.assert_allclose(rot[:, 2], [0.0, 0.0, -1.0], atol=1e-6)
    assert 0.3 < np.hypot(p[0], p[1]) < 0.7 and 0.1 < p[2] < 0.5
    sv = np.linalg.svd(kin.jacobian(np.array(model.home_q)), compute_uv=False)
    assert sv.min() > 0.1
    assert np.all(kin.lower < model.home_q) and np.all(np.array(model.home_q) < kin.upper)
    # The sensor frame is at the flange, the TCP tool_length_m along its z axis.
    ps, rs = kin.pose(np.array(model.home_q), model.sensor_frame)
    np.testing.assert_allclose(p - ps, model.tool_length_m * rs[:, 2], atol=1e-12)


def test_pybullet_and_pinocchio_forward_kinematics_agree(
    arm: Arm,
) -> None:
    model, kin = arm
    plant = PyBulletPlant(model, Environment(), PlantConfig(start_height_m=0.05))
    try:
        rng = np.random.default_rng(7)
        # Stay within +-pi of zero: the UR5's +-2 pi limits would only repeat poses.
        lo = np.maximum(kin.lower, -np.pi)
        hi = np.minimum(kin.upper, np.pi)
        worst_p = worst_r = 0.0
        for _ in range(25):
            q = rng.uniform(lo, hi)
            plant.reset_configuration(q)
            t = plant.truth()
            np.testing.assert_array_equal(t.q, q)
            p, rot = kin.pose(q)
            r_pb = np.array(pb.getMatrixFromQuaternion(t.tool_orientation_xyzw)).reshape(3, 3)
            worst_p = max(worst_p, float(np.abs(t.tool_position_m - p).max()))
            worst_r = max(worst_r, float(np.abs(r_pb - rot).max()))
        assert worst_p < 1e-6, worst_p
        assert worst_r < 1e-6, worst_r
    finally:
        plant.close()


def test_robot_model_validation(arm: Arm) -> None:
    model, _ = arm
    with pytest.raises(ValueError, match="home_q"):
        RobotModel(model.name, model.urdf_path, (), model.joint_names, TCP_FRAME, "ft_sensor",
                   model.home_q[:-1])
    with pytest.raises(ValueError, match="urdf_path"):
        RobotModel(model.name, "/nonexistent.urdf", (), model.joint_names, TCP_FRAME,
                   "ft_sensor", model.home_q)
