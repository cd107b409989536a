"""The emulated robot velocity server: kinematics, speedl pipeline, safety, core.

See ``docs/robot_server.md``.
"""

from services.kinematics import (
    CartesianPointKinematics,
    IkConfig,
    Kinematics,
    PinocchioKinematics,
    dls_inverse,
    scale_to_joint_limits,
)
from services.robot_server.config import RobotServerConfig, WorkspaceBox
from services.robot_server.core import RobotServerCore
from services.robot_server.server import VelocityShaper, clamp_twist, rate_limit

__all__ = [
    "CartesianPointKinematics",
    "IkConfig",
    "Kinematics",
    "PinocchioKinematics",
    "RobotServerConfig",
    "RobotServerCore",
    "VelocityShaper",
    "WorkspaceBox",
    "clamp_twist",
    "dls_inverse",
    "rate_limit",
    "scale_to_joint_limits",
]
