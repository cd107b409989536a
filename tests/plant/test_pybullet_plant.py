"""The PyBullet plant: contact force, tracking, determinism, limits, vibration, frames."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from services.kinematics import PinocchioKinematics
from services.models import RobotModel, robot_model
from services.plant.disturbance import DisturbanceConfig
from services.plant.environment import Environment, Geometry, Material
from services.plant.pybullet_plant import PlantConfig, PyBulletPlant

#: A robot model and its kinematics.
Arm = tuple[RobotModel, PinocchioKinematics]

ROBOTS = ("ur5", "xmate7pro")
#: Sliding speeds of the paper: flat / slope 5 (UR5) and 6.5 (Xmate) mm/s, curved 2 mm/s.
SPEED = {"flat": 0.005, "slope": 0.0065, "curved": 0.002}


@pytest.fixture(scope="module", params=ROBOTS)
def arm(request: pytest.FixtureRequest) -> Arm:
    model = robot_model(request.param)
    return model, PinocchioKinematics.from_model(model)


def _env(kind: str, k_e: float, friction: float = 0.3) -> Environment:
    return Environment(
        name=f"{kind}_{k_e:g}",
        material=Material("test", k_e, 0.002 * k_e, friction),
        geometry=Geometry(kind=kind),  # type: ignore[arg-type]
    )


def _tangent(normal: np.ndarray) -> np.ndarray:
    """The surface direction of steepest ascent/descent along +x (x for flat)."""
    t = np.cross([0.0, 1.0, 0.0], normal)
    return t / np.linalg.norm(t)


def _drive(plant: PyBulletPlant, kin: PinocchioKinematics, twist: np.ndarray) -> None:
    """What the robot server does, minimally: qdot = J+ v at the measured joints."""
    plant.set_joint_velocity_targets(kin.qdot_for_twist(plant.truth().q, twist))
    plant.step()


@pytest.mark.parametrize("kind", ["flat", "slope", "curved"])
@pytest.mark.parametrize("k_e", [1e3, 1e4, 1e5])
def test_force_is_k_e_times_penetration_while_sliding(
    arm: Arm, kind: str, k_e: float
) -> None:
    model, kin = arm
    pen = 10.0 / k_e  # about 10 N, the paper's desired force
    plant = PyBulletPlant(model, _env(kind, k_e), PlantConfig(start_height_m=-pen))
    try:
        v = np.concatenate([SPEED[kind] * _tangent(plant.surface.normal), np.zeros(3)])
        ratios = []
        friction = []
        for i in range(300):
            _drive(plant, kin, v if i >= 60 else np.zeros(6))
            if i >= 80:  # settled after the start, and sliding
                t = plant.truth()
                _, n = plant.surface.distance_and_normal(plant.tip_centre())
                f = t.wrench_base[:3]
                fn = float(f @ n)
                assert t.contact and t.penetration_m > 0.5 * pen
                ratios.append(fn / (k_e * t.penetration_m))
                friction.append(np.linalg.norm(f - fn * n) / fn)
        assert min(ratios) > 0.99 and max(ratios) < 1.01, (min(ratios), max(ratios))
        # Sliding: kinetic Coulomb friction, mu = 0.3.
        assert np.median(friction) == pytest.approx(0.3, rel=0.02)
    finally:
        plant.close()


def test_cartesian_velocity_tracking_in_contact(arm: Arm) -> None:
    model, kin = arm
    plant = PyBulletPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=-0.002))
    try:
        for _ in range(50):
            _drive(plant, kin, np.zeros(6))
        v = np.array([0.005, 0.0, 0.0, 0.0, 0.0, 0.0])
        x0 = plant.truth().tool_position_m.copy()
        worst = 0.0
        n = 2000  # 10 mm at 5 mm/s, 1 ms steps
        for i in range(1, n + 1):
            _drive(plant, kin, v)
            t = plant.truth()
            worst = max(worst, float(np.linalg.norm(t.tool_position_m - (x0 + v[:3] * i * 1e-3))))
            assert t.contact
        assert np.linalg.norm(plant.truth().tool_position_m - x0) == pytest.approx(0.010, abs=1e-4)
        assert worst < 1e-4, worst
    finally:
        plant.close()


def _record(model: RobotModel, kin: PinocchioKinematics, seed: int, n: int = 150) -> list[bytes]:
    cfg = PlantConfig(
        start_height_m=0.001,
        disturbance=DisturbanceConfig(enabled=True, sine_amplitude_N=(1.0,),
                                      sine_frequency_Hz=(20.0,), noise_std_N=(0.2, 0.2, 0.65)),
    )
    plant = PyBulletPlant(model, _env("curved", 1.2e4), cfg, np.random.default_rng(seed))
    out = []
    try:
        v = np.array([0.002, 0.0, -0.01, 0.0, 0.0, 0.0])
        for _ in range(n):
            _drive(plant, kin, v)
            t = plant.truth()
            out.append(b"".join(np.ascontiguousarray(a).tobytes() for a in (
                t.q, t.qdot, t.tool_position_m, t.tool_orientation_xyzw, t.tool_twist,
                t.wrench_sensor, t.wrench_base, np.array([t.penetration_m]))))
        assert plant.truth().contact
    finally:
        plant.close()
    return out


def test_same_seed_gives_bit_identical_truth(arm: Arm) -> None:
    model, kin = arm
    a = _record(model, kin, 11)
    b = _record(model, kin, 11)
    c = _record(model, kin, 12)
    assert a == b
    assert a != c


def test_position_and_velocity_limits_are_respected_and_reported() -> None:
    model = robot_model("xmate7pro")
    plant = PyBulletPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=0.1))
    try:
        assert not any(plant.truth().at_position_limit)
        qdot = np.zeros(7)
        qdot[5] = 10.0  # above joint6's 2.0944 rad/s: clamped to it
        plant.set_joint_velocity_targets(qdot)
        ref0 = plant.q_ref[5]
        plant.step()
        assert plant.q_ref[5] - ref0 == pytest.approx(plant.velocity_limit[5] * 1e-3)
        flags = []
        for _ in range(400):
            plant.step()
            t = plant.truth()
            flags.append(t.at_position_limit[5])
            # Running into the stop at full speed overshoots it dynamically by < 1 mrad.
            assert t.q[5] <= plant.upper[5] + 2e-3
            assert not any(t.at_position_limit[:5]) and not t.at_position_limit[6]
        assert flags[-1] and not flags[0]
        assert plant.q_ref[5] == plant.upper[5]
        assert abs(plant.truth().q[5] - plant.upper[5]) < 1e-4  # settles on the limit
    finally:
        plant.close()


def test_effort_limit_is_respected_and_reported() -> None:
    model = robot_model("xmate7pro")
    plant = PyBulletPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=0.1))
    try:
        assert not any(plant.truth().at_effort_limit)
        qdot = np.zeros(7)
        qdot[0] = 1.5  # a step to 1.5 rad/s: the motor saturates while it accelerates
        plant.set_joint_velocity_targets(qdot)
        plant.step()
        assert plant.truth().at_effort_limit[0]
        for _ in range(300):
            plant.step()
            torques = [pb.getJointState(plant._robot_id, j, physicsClientId=plant._cid)[3]
                       for j in plant._joints]
            assert np.all(np.abs(torques) <= plant.effort_limit * (1 + 1e-9))
        t = plant.truth()
        assert not t.at_effort_limit[0]
        assert t.qdot[0] == pytest.approx(1.5, rel=1e-3)
    finally:
        plant.close()


def test_vibration_moves_the_tool_and_is_in_the_wrench() -> None:
    model = robot_model("xmate7pro")
    dist = DisturbanceConfig(enabled=True, sine_amplitude_N=(5.0,), sine_frequency_Hz=(10.0,),
                             sine_direction=(1.0, 0.0, 0.0), noise_std_N=(0.0, 0.0, 0.5))
    quiet = PyBulletPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=0.05))
    shaken = PyBulletPlant(model, _env("flat", 5e3), PlantConfig(start_height_m=0.05,
                                                                  disturbance=dist),
                           np.random.default_rng(4))
    try:
        dev = []
        for _ in range(200):
            quiet.step()
            shaken.step()
            t = shaken.truth()
            # Free space: the wrench is exactly the vibration force, no torque about the TCP.
            np.testing.assert_allclose(t.wrench_base[:3], shaken.disturbance_force, atol=1e-12)
            np.testing.assert_allclose(t.wrench_base[3:], 0.0, atol=1e-12)
            dev.append(np.abs(t.tool_position_m - quiet.truth().tool_position_m).max())
        assert max(dev) > 1e-7  # applied in the physics: the tool moves
        assert max(dev) < 1e-3  # ...against a stiff position-controlled arm
    finally:
        quiet.close()
        shaken.close()


def test_sensor_and_base_wrenches_are_the_same_wrench(
    arm: Arm,
) -> None:
    model, kin = arm
    plant = PyBulletPlant(model, _env("slope", 8e3), PlantConfig(start_height_m=-0.001))
    try:
        v = np.concatenate([0.005 * _tangent(plant.surface.normal), np.zeros(3)])
        for _ in range(150):
            _drive(plant, kin, v)
        t = plant.truth()
        p_tcp, _ = kin.pose(t.q)
        p_s, r_s = kin.pose(t.q, model.sensor_frame)
        f, tau_tcp = t.wrench_base[:3], t.wrench_base[3:]
        np.testing.assert_allclose(p_tcp, t.tool_position_m, atol=1e-6)
        np.testing.assert_allclose(t.wrench_sensor[:3], r_s.T @ f, atol=1e-6)
        np.testing.assert_allclose(
            t.wrench_sensor[3:], r_s.T @ (tau_tcp + np.cross(p_tcp - p_s, f)), atol=1e-6
        )
        # Pressing on the surface: the force on the tool points out of the surface,
        # against the tool axis (sensor z) in the sensor frame.
        assert f @ plant.surface.normal > 5.0
        assert t.wrench_sensor[2] < -5.0
        # Twist is the TCP's: the commanded sliding velocity.
        np.testing.assert_allclose(t.tool_twist[:3], v[:3], atol=2e-5)
    finally:
        plant.close()


def test_start_height_and_tool_axis() -> None:
    model = robot_model("xmate7pro")
    for axis in ("vertical", "normal"):
        plant = PyBulletPlant(
            model, Environment(geometry=Geometry(kind="slope", angle_deg=20.0)),
            PlantConfig(start_height_m=0.004, tool_axis=axis,  # type: ignore[arg-type]
                        contact_point_m=(0.5, 0.05, 0.2)),
        )
        try:
            t = plant.truth()
            d, _ = plant.surface.distance_and_normal(plant.tip_centre())
            # PyBullet's link frames agree with pinocchio to a few 1e-8 m.
            assert d - model.tip_radius_m == pytest.approx(0.004, abs=1e-7)
            assert not t.contact and t.penetration_m == 0.0
            z = np.array(pb.getMatrixFromQuaternion(t.tool_orientation_xyzw)).reshape(3, 3)[:, 2]
            want = -plant.surface.normal if axis == "normal" else np.array([0.0, 0.0, -1.0])
            np.testing.assert_allclose(z, want, atol=1e-9)
        finally:
            plant.close()


def test_dome_top_offset_keeps_the_contact_point_on_the_dome() -> None:
    """The top moves by the offset and up; the start sits on the tilted side, 0.5 mm off."""
    model = robot_model("xmate7pro")
    cp = np.array([-0.325, 0.45, 0.30033])
    env = Environment(geometry=Geometry(kind="curved", radius_m=1.0))
    plant = PyBulletPlant(model, env, PlantConfig(start_height_m=0.0005, contact_point_m=tuple(cp),
                                                  dome_top_offset_m=(0.325, 0.0)))
    try:
        s = plant.surface
        assert s.distance_and_normal(cp)[0] == pytest.approx(0.0, abs=1e-12)
        top = s.centre + np.array([0.0, 0.0, 1.0])
        np.testing.assert_allclose(top[:2], [0.0, 0.45], atol=1e-12)
        assert top[2] - cp[2] == pytest.approx(1.0 - np.sqrt(1.0 - 0.325**2), abs=1e-12)
        # Tilted away from the top by asin(0.325) = 19 deg.
        assert np.degrees(np.arccos(s.normal[2])) == pytest.approx(18.97, abs=0.01)
        assert s.normal[0] < 0.0
        d, _ = s.distance_and_normal(plant.tip_centre())
        assert d - model.tip_radius_m == pytest.approx(0.0005, abs=1e-7)
    finally:
        plant.close()
    with pytest.raises(ValueError, match="dome_top_offset_m"):
        PyBulletPlant(model, env, PlantConfig(dome_top_offset_m=(0.6, 0.0)))


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="step_ms"):
        PlantConfig(step_ms=0.0)
    with pytest.raises(ValueError, match="step_ms"):
        PlantConfig(step_ms=1.0000001)
    with pytest.raises(ValueError, match="start_height_m"):
        PlantConfig(start_height_m=-0.05)
    with pytest.raises(ValueError, match="contact_point_m"):
        PlantConfig(contact_point_m=(0.5, 0.0))
    with pytest.raises(ValueError, match="dome_top_offset_m"):
        PlantConfig(dome_top_offset_m=(float("nan"), 0.0))
    with pytest.raises(ValueError, match="tool_axis"):
        PlantConfig(tool_axis="sideways")  # type: ignore[arg-type]
    plant = PyBulletPlant(robot_model("xmate7pro"), Environment(), PlantConfig())
    try:
        with pytest.raises(ValueError, match="qdot"):
            plant.set_joint_velocity_targets(np.zeros(6))
        with pytest.raises(ValueError, match="qdot"):
            plant.set_joint_velocity_targets(np.full(7, np.nan))
    finally:
        plant.close()


def test_step_trace_is_the_truth_s_wrench_and_flags(arm: Arm) -> None:
    """Between published truths the core reads step_trace(), not truth(): same bits."""
    model, kin = arm
    cfg = PlantConfig(start_height_m=0.001, disturbance=DisturbanceConfig(
        enabled=True, sine_amplitude_N=(1.0,), sine_frequency_Hz=(20.0,),
        noise_std_N=(0.2, 0.2, 0.65)))
    plant = PyBulletPlant(model, _env("curved", 1.2e4), cfg, np.random.default_rng(3))
    try:
        v = np.array([0.002, 0.0, -0.01, 0.0, 0.0, 0.0])
        touched = 0
        for _ in range(120):
            _drive(plant, kin, v)
            wrench, at_pos, at_eff = plant.step_trace()
            t = plant.truth()
            assert wrench == tuple(t.wrench_sensor.tolist())
            assert all(type(x) is float for x in wrench)
            assert (at_pos, at_eff) == (t.at_position_limit, t.at_effort_limit)
            touched += t.contact
        assert touched > 0
    finally:
        plant.close()
