"""Cost of one PyBullet plant step in contact, with the ground-truth extraction.

Prints, per robot: median and p90 microseconds per step (``PyBulletPlant.step()``:
PyBullet's step and the reads every step makes; the full truth is built only when
asked), the same with the truth and its GroundTruth message built (what a plant
publishing every step does), and the faster-than-real-time factor (physics step /
median cost). The arm slides at
5 mm/s in contact on a flat 5e3 N/m surface, driven through precomputed joint
velocities so the figures are the plant's own (no Jacobian solve).

Then the MuJoCo plant against the PyBullet plant (``--engines``, the default when
mujoco is installed): the same UR5 scenario (flat, in contact, sliding), steps
interleaved in blocks of 50 so both see the same machine load, medians and their
ratio; and the in-process UR5 default (20 simulated s) with each plant, alternated
twice: the run loop's rtf (the metrics' ``rtf``) and the whole run's wall time (with
set-up, metrics and the force plot), medians and their ratios.

    .venv/bin/python benchmarks/bench_plant.py [--steps N] [--no-engines]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from services.models import robot_model
from services.plant.core import ground_truth_message
from services.plant.environment import load_environment
from services.plant.pybullet_plant import PlantConfig, PyBulletPlant

__all__ = ["main", "measure"]


def measure(name: str, steps: int = 3000) -> dict[str, float]:
    """Median µs of one 1 ms plant step in contact: ``step_us`` (PyBullet's step and
    the reads the plant makes every step), ``truth_us`` (that plus the full truth: what
    a step cost before the truth was built lazily, issue 16's "plant alone"),
    ``truth_msg_us`` (plus its GroundTruth message, what a plant publishing every step
    does), ``p90_us`` (of ``step_us``)."""
    plant = PyBulletPlant(robot_model(name), load_environment("flat_iron_box_shell"),
                          PlantConfig(start_height_m=-0.002))
    try:
        qdot = plant.kin.qdot_for_twist(plant.truth().q, np.array([0.005, 0, 0, 0, 0, 0]))
        plant.set_joint_velocity_targets(qdot)
        for _ in range(200):
            plant.step()
        per_step = []
        per_truth = []
        per_msg = []
        for i in range(steps):
            t0 = time.perf_counter_ns()
            plant.step()
            t1 = time.perf_counter_ns()
            truth = plant.truth()
            t2 = time.perf_counter_ns()
            ground_truth_message(truth, i, plant.sim_ns)
            t3 = time.perf_counter_ns()
            per_step.append((t1 - t0) / 1e3)
            per_truth.append((t2 - t0) / 1e3)
            per_msg.append((t3 - t0) / 1e3)
        assert plant.truth().contact
        return {"step_us": statistics.median(per_step),
                "p90_us": statistics.quantiles(per_step, n=10)[-1],
                "truth_us": statistics.median(per_truth),
                "truth_msg_us": statistics.median(per_msg), "dt_us": plant.step_ns / 1e3}
    finally:
        plant.close()


def _bench(name: str, steps: int) -> None:
    m = measure(name, steps)
    print(f"{name:10s} step median {m['step_us']:6.1f} us  p90 {m['p90_us']:6.1f} us  "
          f"+truth {m['truth_us']:6.1f} us  +GroundTruth msg {m['truth_msg_us']:6.1f} us  "
          f"faster than real time x{m['dt_us'] / m['step_us']:5.1f} "
          f"(x{m['dt_us'] / m['truth_us']:5.1f} with truth)")


def compare_engines(steps: int = 3000, block: int = 50) -> dict[str, float]:
    """Median µs of ``step()`` of each plant (same UR5 scenario, interleaved blocks)."""
    from services.plant.mujoco_plant import MuJoCoPlant

    env = load_environment("flat_iron_box_shell")
    plants = {cls.__name__: cls(robot_model("ur5"), env, PlantConfig(start_height_m=-0.002))
              for cls in (PyBulletPlant, MuJoCoPlant)}
    times: dict[str, list[float]] = {k: [] for k in plants}
    for p in plants.values():
        p.set_joint_velocity_targets(
            p.kin.qdot_for_twist(p.truth().q, np.array([0.005, 0, 0, 0, 0, 0])))
        for _ in range(200):
            p.step()
    for _ in range(max(1, steps // block)):
        for k, p in plants.items():
            for _ in range(block):
                t0 = time.perf_counter_ns()
                p.step()
                times[k].append((time.perf_counter_ns() - t0) / 1e3)
    for p in plants.values():
        assert p.truth().contact
        p.close()
    return {k: statistics.median(v) for k, v in times.items()}


def compare_inprocess(duration_s: float = 20.0, rounds: int = 2) -> dict[str, float]:
    """The in-process UR5 default with each plant, alternated ``rounds`` times: median
    wall s of the whole ``run_scenario`` (``<plant>``: set-up, the run, the recording's
    metrics and plot) and median rtf of the run loop (``<plant>_rtf``: the metrics'
    ``rtf``, simulated s over the loop's wall s, the issue's "in-process rtf")."""
    import tempfile

    from services.config.scenario import load_scenario
    from services.launch import run_scenario

    walls: dict[str, list[float]] = {"pybullet": [], "mujoco": []}
    rtfs: dict[str, list[float]] = {"pybullet": [], "mujoco": []}
    for _ in range(rounds):
        for plant in walls:
            s = load_scenario("default", [f"plant={plant}"], duration_s=duration_s)
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                m = run_scenario(s, "inprocess", d, quiet=True)
                walls[plant].append(time.perf_counter() - t0)
                rtfs[plant].append(float(m["rtf"]))
    out = {k: statistics.median(v) for k, v in walls.items()}
    out.update({f"{k}_rtf": statistics.median(v) for k, v in rtfs.items()})
    return out


def main() -> None:
    import importlib.util

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--no-engines", action="store_true")
    args = ap.parse_args()
    steps = max(10, min(args.steps, 1_000_000))
    for name in ("ur5", "xmate7pro"):
        _bench(name, steps)
    if args.no_engines or importlib.util.find_spec("mujoco") is None:
        return
    m = compare_engines(steps)
    pb, mj = m["PyBulletPlant"], m["MuJoCoPlant"]
    print(f"ur5 plant step, interleaved: PyBullet {pb:6.1f} us  MuJoCo {mj:6.1f} us  "
          f"MuJoCo/PyBullet {mj / pb:.3f} (target <= 0.2)")
    w = compare_inprocess()
    print(f"ur5 default in-process, 20 s simulated: loop rtf PyBullet {w['pybullet_rtf']:.2f}  "
          f"MuJoCo {w['mujoco_rtf']:.2f}  speed-up x{w['mujoco_rtf'] / w['pybullet_rtf']:.2f} "
          f"(target >= 2); whole run (set-up, metrics, plot) PyBullet {w['pybullet']:.1f} s  "
          f"MuJoCo {w['mujoco']:.1f} s wall  x{w['pybullet'] / w['mujoco']:.2f}")


if __name__ == "__main__":
    main()
