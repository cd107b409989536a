"""The ROS 2 front door's parts that need no ROS: names, command lines, availability."""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys

import pytest

from services.apps.cli import build_parser, main
from services.config import ConfigError
from services.config.ros2 import Ros2Config
from services.config.scenario import load_scenario
from services.launch import RunFailed, run_scenario
from services.launch.children import command_argv
from services.ros2 import ROS2_INSTALL, bridge_command, bridged_command, rclpy_missing


def test_defaults_are_the_ur_driver_and_servo_names() -> None:
    c = load_scenario("default").ros2
    assert c.wrench_topic == "/force_torque_sensor_broadcaster/wrench"
    assert c.twist_topic == "/servo_node/delta_twist_cmds"
    assert c.pose_topic == "/tcp_pose_broadcaster/pose"
    assert c.joint_states_topic == "/joint_states" and c.clock_topic == "/clock"
    assert c.unlock_service == "/dashboard_client/unlock_protective_stop"


@pytest.mark.parametrize(("override", "field"), [
    ("ros2.twist_topic=servo/no_slash", "ros2.twist_topic"),
    ("ros2.wrench_topic=/a//b", "ros2.wrench_topic"),
    ("ros2.pose_topic=/1st/pose", "ros2.pose_topic"),
    ("ros2.twist_topic=/joint_states", "ros2.twist_topic"),  # the same as another name
    ("ros2.base_frame=my frame", "ros2.base_frame"),
    ("ros2.qos_depth=0", "ros2.qos_depth"),
    ("ros2.node_wait_s=.nan", "ros2.node_wait_s"),
    ("ros2.wrench_topics=/x", "ros2.wrench_topics"),  # unknown key
])
def test_a_bad_ros2_section_is_one_error_naming_the_field(override: str, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_scenario("default", [override])


def test_renamed_topics_reach_the_config() -> None:
    s = load_scenario("default", ["ros2.twist_topic=/my_servo/twist", "ros2.sensor_frame=ft"])
    assert s.ros2 == Ros2Config(twist_topic="/my_servo/twist", sensor_frame="ft")


def test_bridge_command_lines_parse_as_forcehil_commands() -> None:
    argv = shlex.split(bridge_command("out/x/scenario.resolved.yaml"))
    assert argv[:4] == [sys.executable, "-m", "services.apps.cli", "ros2-bridge"]
    args = build_parser().parse_args(argv[3:])
    assert args.scenario == "out/x/scenario.resolved.yaml" and args.runtime is None
    assert build_parser().parse_args(shlex.split(bridge_command(None))[3:]).scenario is None
    both = bridged_command("ros2 run pkg node --ros-args -p a:=1", "default")
    # One shell command: the bridge in the background, the node beside it.
    assert command_argv(both)[:2] == ["/bin/sh", "-c"]
    assert both.endswith("& ros2 run pkg node --ros-args -p a:=1")
    with pytest.raises(ValueError, match="empty"):
        bridged_command("  ")


def test_rclpy_is_in_this_environment_and_missing_elsewhere() -> None:
    assert rclpy_missing() is None  # the ros2 extra is part of the locked set-up
    system = shutil.which("python3", path="/usr/bin:/bin")
    if system is None or subprocess.run([system, "-c", "import rclpy"],
                                        capture_output=True).returncode == 0:
        pytest.skip("no system python3 without rclpy to compare with")
    why = rclpy_missing(system)
    assert why is not None and ROS2_INSTALL in why and "pip install" in why


def test_one_controller_per_run() -> None:
    s = load_scenario("default", ["plant=spring1d"], duration_s=1.0)
    with pytest.raises(RunFailed, match="one controller"):
        run_scenario(s, "lockstep", None, controller_cmd="x", ros2_controller_cmd="y")
    with pytest.raises(RunFailed, match="networked runtime"):
        run_scenario(s, "inprocess", None, ros2_controller_cmd="y")


def test_check_controller_needs_exactly_one_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-controller"]) == 2
    assert main(["check-controller", "a", "--ros2-controller", "b"]) == 2
    assert "one" in capsys.readouterr().err


def test_the_bridge_subscribes_to_the_wrench_and_state_and_not_the_truth() -> None:
    import zenoh

    from protocol import Topic, key
    from services.ros2.keys import NEEDED, rig_keys

    sub = zenoh.KeyExpr(rig_keys("r1"))
    got = {t for t in Topic
           if sub.intersects(zenoh.KeyExpr(key("r1", t))) or
           sub.intersects(zenoh.KeyExpr(key("r1", t, "x")))}
    assert set(NEEDED) <= got
    # Joint targets come along (125 a second, dropped); nothing else of the rig does.
    assert got == {*NEEDED, Topic.JOINT_TARGETS}, got
    assert not sub.intersects(zenoh.KeyExpr(key("r2", Topic.WRENCH)))
