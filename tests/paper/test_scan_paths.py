"""Every scanning paper case stays inside its arm's comfortable workspace.

The nominal tool path (start pose from the plant's IK, then the scan velocity along
the surface for the whole run) is followed by resolved-rate kinematics (min-norm
J⁺ with a small position correction), as a robot server drives the arm. Placed along
the Xmate7Pro's reach (y = 0), the 0.39 m Group 3/4 scans stretched the elbow to its
singularity at 49-59 s and the tool stalled there (the 12.9 N late peak of
group3_slope, docs/paper.md); these bounds catch such a placement.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.assembly import build_plant
from services.config.scenario import Scenario, load_scenario
from services.kinematics import PinocchioKinematics
from services.plant.pybullet_plant import PyBulletPlant

SCANS = [f"group{g}_{s}" for g in (2, 3) for s in ("flat", "slope", "curved")] + [
    f"group4_{s}_{c}" for s in ("flat", "slope", "curved") for c in ("nvts", "impc")]
#: Smallest singular value of the 6 x n TCP Jacobian allowed along the path (the
#: robot server's damped inverse starts damping at 0.04).
MIN_SIGMA = 0.1
#: Smallest distance of any joint from its position limit (rad).
MIN_LIMIT_MARGIN_RAD = 0.2


def _surface_rate(s: Scenario, offset: np.ndarray, v: np.ndarray) -> float:
    """dz/dt of the surface under the tool (the scan is horizontal, the tool follows)."""
    g = s.environment.geometry
    if g.kind == "slope":
        return float(v[0] * math.tan(math.radians(g.angle_deg)))
    if g.kind == "curved":
        u = offset[:2] - np.array(s.dome_top_offset_m)
        return float(-(u @ v[:2]) / math.sqrt(g.radius_m**2 - float(u @ u)))
    return 0.0


def _surface_dz(s: Scenario, offset: np.ndarray) -> float:
    g = s.environment.geometry
    if g.kind == "slope":
        return float(offset[0] * math.tan(math.radians(g.angle_deg)))
    if g.kind == "curved":
        top = np.array(s.dome_top_offset_m)
        u = offset[:2] - top
        return math.sqrt(g.radius_m**2 - float(u @ u)) - math.sqrt(g.radius_m**2 - float(top @ top))
    return 0.0


@pytest.mark.slow
@pytest.mark.parametrize("name", SCANS)
def test_scan_path_stays_in_the_workspace(name: str) -> None:
    s = load_scenario(name)
    plant = build_plant(s)
    assert isinstance(plant, PyBulletPlant)
    try:
        q = plant.truth().q.copy()
        kin = PinocchioKinematics.from_model(plant.robot)
    finally:
        plant.close()
    p0, _ = kin.pose(q)
    v_scan = np.array(s.motion.tangential_velocity_m_s, dtype=float)
    dt = 0.05
    worst_sigma, worst_margin = math.inf, math.inf
    for i in range(round(s.duration_s / dt)):
        offset = v_scan * (i * dt)
        target = p0 + np.array([offset[0], offset[1], _surface_dz(s, offset)])
        v = v_scan.copy()
        v[2] = _surface_rate(s, offset, v_scan)
        p, _ = kin.pose(q)
        twist = np.concatenate([v + 5.0 * (target - p), np.zeros(3)])
        q = q + kin.qdot_for_twist(q, twist) * dt
        sigma = float(np.linalg.svd(kin.jacobian(q), compute_uv=False)[-1])
        worst_sigma = min(worst_sigma, sigma)
        worst_margin = min(worst_margin, float(np.min(np.minimum(q - kin.lower, kin.upper - q))))
        assert np.linalg.norm(kin.pose(q)[0] - target) < 1e-3, \
            f"{name}: path lost at {i * dt:.1f} s"
    assert worst_sigma >= MIN_SIGMA, f"{name}: sigma_min {worst_sigma:.3f} (singular pose)"
    assert worst_margin >= MIN_LIMIT_MARGIN_RAD, (
        f"{name}: joint limit margin {worst_margin:.3f} rad")
