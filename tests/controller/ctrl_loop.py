"""A small closed loop for controller tests: Spring1DPlant, sample-and-hold sensor, a law.

The sensor samples the plant truth every ``t_p`` (no noise) and the controller
answers each sample at once; its twist is the plant's velocity target until
the next answer. The plant lag T_R models the robot's G_R (eq. 26).

An optional disturbance (a force in N, one value per millisecond) enters either
the sensor reading only (``"sensor"``: added to the pressing force the sensor
reports, the contact is untouched) or the contact (``"surface"``: the surface is
displaced towards the tool by d/k_e, so the true force and the sensor both carry
it, clipped at 0 out of contact). Without one the loop is exactly the plain one.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from protocol import RobotState, WrenchSample
from services.controller.base import Controller, ControlOutput
from services.plant.spring1d import Spring1DConfig, Spring1DPlant

__all__ = ["DisturbanceEntry", "LoopResult", "run_loop", "sample_from", "state_from"]

#: Where a disturbance enters the loop (module doc).
DisturbanceEntry = Literal["sensor", "surface"]


@dataclass
class LoopResult:
    """Per-step true force and per-sample outputs of one run."""

    t_s: np.ndarray
    force_N: np.ndarray
    outputs: list[ControlOutput] = field(default_factory=list)
    first_contact_s: float | None = None

    def window(self, t0_s: float, t1_s: float | None = None) -> np.ndarray:
        """True force over [t0, t1)."""
        end = self.t_s[-1] + 1.0 if t1_s is None else t1_s
        return self.force_N[(self.t_s >= t0_s) & (self.t_s < end)]


def sample_from(plant: Spring1DPlant, seq: int) -> WrenchSample:
    truth = plant.truth()
    return WrenchSample(
        seq=seq,
        stamp_ns=truth.sim_ns,
        source="ft_sensor",
        sample_ns=truth.sim_ns,
        force_N=tuple(float(v) for v in truth.wrench_sensor[:3]),
        torque_Nm=tuple(float(v) for v in truth.wrench_sensor[3:]),
    )


def state_from(plant: Spring1DPlant, seq: int) -> RobotState:
    truth = plant.truth()
    return RobotState(
        seq=seq,
        stamp_ns=truth.sim_ns,
        source="robot_server",
        measured_ns=truth.sim_ns,
        mode="running",
        q_rad=tuple(float(v) for v in truth.q),
        qdot_rad_s=tuple(float(v) for v in truth.qdot),
        tool_position_m=tuple(float(v) for v in truth.tool_position_m),
        tool_orientation_xyzw=tuple(float(v) for v in truth.tool_orientation_xyzw),
        tool_twist=tuple(float(v) for v in truth.tool_twist),
        commanded_twist=(0.0,) * 6,
    )


def run_loop(
    controller: Controller,
    *,
    duration_s: float,
    t_p_ms: int,
    k_e_N_per_m: float = 5000.0,
    T_R_s: float = 0.05,
    start_height_m: float = 0.002,
    with_state: bool = True,
    disturbance_N: np.ndarray | None = None,
    disturbance_entry: DisturbanceEntry = "sensor",
) -> LoopResult:
    """Run the loop for ``duration_s`` with 1 ms physics steps.

    disturbance_N: optional pressing-force disturbance (N), ``round(duration_s *
    1000) + 1`` values, entry j at t = j ms; enters as ``disturbance_entry`` says.
    ``force_N`` is then the true contact force (with the displaced surface for
    ``"surface"``) and each output's ``pressing_force_N`` what the sensor read.
    """
    if disturbance_entry not in ("sensor", "surface"):
        raise ValueError(f"disturbance_entry: {disturbance_entry!r} must be 'sensor' or 'surface'")
    plant = Spring1DPlant(
        Spring1DConfig(
            step_ms=1.0, k_e_N_per_m=k_e_N_per_m, T_R_s=T_R_s, start_height_m=start_height_m
        )
    )
    n_steps = round(duration_s * 1000)
    d: np.ndarray | None = None
    if disturbance_N is not None:
        d = np.asarray(disturbance_N, dtype=np.float64)
        if d.shape != (n_steps + 1,) or not np.all(np.isfinite(d)):
            raise ValueError(f"disturbance_N: must be {n_steps + 1} finite values, one per ms")
    t = np.empty(n_steps)
    f = np.empty(n_steps)
    result = LoopResult(t_s=t, force_N=f)
    seq = 0
    for k in range(n_steps):
        if k % t_p_ms == 0:
            state = state_from(plant, seq) if with_state else None
            sample = sample_from(plant, seq)
            if d is not None:
                sample = _disturbed(sample, plant, float(d[k]), disturbance_entry)
            out = controller.update(sample, state)
            seq += 1
            assert out is not None
            result.outputs.append(out)
            if out.in_contact and result.first_contact_s is None:
                result.first_contact_s = plant.sim_ns * 1e-9
            plant.set_joint_velocity_targets(np.array(out.twist[:3]))
        plant.step()
        t[k] = plant.sim_ns * 1e-9
        if d is not None and disturbance_entry == "surface":
            f[k] = _surface_force(plant, float(d[k + 1]))
        else:
            f[k] = plant.contact_force_N
    return result


def _surface_force(plant: Spring1DPlant, d_N: float) -> float:
    """The contact force with the surface displaced towards the tool by d/k_e (N, >= 0)."""
    cfg = plant.config
    truth = plant.truth()
    depth = cfg.surface_height_m + d_N / cfg.k_e_N_per_m - float(truth.q[2])
    if depth <= 0.0:
        return 0.0
    return max(0.0, cfg.k_e_N_per_m * depth - cfg.damping_N_s_per_m * float(truth.qdot[2]))


def _disturbed(
    sample: WrenchSample, plant: Spring1DPlant, d_N: float, entry: DisturbanceEntry
) -> WrenchSample:
    """``sample`` with the disturbance in it (sensor z = -base z: a press reads negative)."""
    fx, fy, fz = sample.force_N
    if entry == "sensor":
        return replace(sample, force_N=(fx, fy, fz - d_N))
    return replace(sample, force_N=(fx, fy, -_surface_force(plant, d_N)))
