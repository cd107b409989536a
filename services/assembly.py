"""Scenario -> service cores: the one place that knows how the parts are wired.

Every runtime builds its cores here, so ``inprocess``, ``lockstep`` and
``realtime`` (and the compose file's containers) run the same objects with the
same seeds.
"""

from __future__ import annotations

import dataclasses

from services.config.scenario import Scenario, load_scenario, rng_for
from services.controller.core import ControllerCore
from services.core import CORE_NAMES, ServiceCore
from services.ft_sensor.core import FtSensorCore
from services.kinematics import (
    CartesianPointKinematics,
    Kinematics,
    PinocchioKinematics,
)
from services.plant.base import Plant
from services.plant.core import PlantCore
from services.robot_server.core import RobotServerCore

__all__ = ["CORE_NAMES", "build_core", "build_cores", "build_plant", "core_factory"]



def build_plant(s: Scenario) -> Plant:
    """The physics world of ``s`` (PyBullet arm or the paper's 1-D model)."""
    if s.plant == "spring1d":
        from services.plant.spring1d import Spring1DConfig, Spring1DPlant

        # The robot server models the lag T_R, so the 1-D plant must not add its own.
        return Spring1DPlant(Spring1DConfig(
            step_ms=s.physics_step_ms,
            k_e_N_per_m=s.environment.material.k_e_N_per_m,
            damping_N_s_per_m=s.environment.material.damping_N_s_per_m,
            start_height_m=s.motion.start_height_m,
            T_R_s=0.0,
        ))
    from services.models import robot_model
    from services.plant.pybullet_plant import PlantConfig, PyBulletPlant

    return PyBulletPlant(
        robot_model(s.robot.model),
        s.environment,
        PlantConfig(
            step_ms=s.physics_step_ms,
            start_height_m=s.motion.start_height_m,
            contact_point_m=s.contact_point_m,
            dome_top_offset_m=s.dome_top_offset_m,
            disturbance=s.disturbance,
        ),
        rng=rng_for(s.seed, "plant"),
    )


def _kinematics(s: Scenario) -> Kinematics:
    if s.plant == "spring1d":
        return CartesianPointKinematics()
    from services.models import robot_model

    return PinocchioKinematics.from_model(robot_model(s.robot.model))


def build_core(name: str, s: Scenario, runtime: str = "inprocess") -> ServiceCore:
    """One service core of scenario ``s``, seeded from ``s.seed`` and its name.

    In simulated time the plant publishes truth only at the instants the sensor
    and the robot act on (the steps in between ride along as a wrench trace): a
    7x smaller message stream on the UR5, with the same results. In realtime it
    publishes every step, so no consumer waits a period for fresh truth.
    """
    step = s.physics_step_ns
    if name == "plant":
        periods = None if runtime == "realtime" else (
            s.robot.sensor.period_ns, s.robot.server.period_ns)
        return PlantCore(build_plant(s), publish_periods_ns=periods)
    if name == "ft_sensor":
        return FtSensorCore(s.robot.sensor, s.links.sensor, step, rng_for(s.seed, name))
    if name == "robot_server":
        server = dataclasses.replace(
            s.robot.server, command_link=s.links.command, state_link=s.links.state
        )
        return RobotServerCore(server, _kinematics(s), step, rng_for(s.seed, name))
    if name == "controller":
        return ControllerCore(s.controller_config, rng_for(s.seed, name))
    raise ValueError(f"no core named {name!r} (known: {', '.join(CORE_NAMES)})")


def build_cores(s: Scenario, *, with_controller: bool = True,
                runtime: str = "inprocess") -> list[ServiceCore]:
    """All cores of ``s`` in service order (without the controller for a swapped one)."""
    names = CORE_NAMES if with_controller else CORE_NAMES[:-1]
    return [build_core(n, s, runtime) for n in names]


def core_factory(name: str, scenario: str, overrides: list[str] | None = None) -> ServiceCore:
    """``module:callable`` entry for a service host: load the scenario file, build one core."""
    return build_core(name, load_scenario(scenario, overrides or []))
