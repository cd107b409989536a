"""PyBullet vs MuJoCo plant: the paper's cases side by side, plus the contact checks.

Runs every paper case (``group[1-4]_*``) in-process once with ``plant=pybullet`` and
once with ``plant=mujoco`` (same scenario, same seed), and prints one markdown table:
mean, std and peak of the pressing force for both engines, the paper's numbers, and
the difference between the engines; then the static F = k_e·δ, the sliding friction
ratio and the spring1d agreement of both. These are the tables in docs/plant.md.

    .venv/bin/python benchmarks/cross_validate.py [--jobs 2] [--only NAME ...] [--rows FILE]

Each finished run is appended to ``--rows`` (JSON lines) as it ends, and runs already
there are not run again: an interrupted comparison resumes, and ``--table`` prints
the table of what the file holds (cases missing an engine are marked; a row with a
``source`` was carried over from an earlier measurement and is marked with it). A
case runs as ``forcehil paper`` runs it: one whose verdict is final (unstable:
``services/recorder/decided.py``) stops there, and the table says when and why.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import io
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from services.apps.paper import paper_scenarios
from services.config.scenario import load_scenario

__all__ = ["contact_checks", "main", "run_case", "spring_agreement"]

PLANTS = ("pybullet", "mujoco")


def run_case(name: str, plant: str) -> dict[str, Any]:
    """One paper case in-process on ``plant``: its metrics."""
    from services.apps.suite.criterion import decided_rule
    from services.launch import run_scenario

    s = load_scenario(name, [f"plant={plant}"])
    with tempfile.TemporaryDirectory() as d:
        # As `forcehil paper` runs a case: an unstable one ends when that is certain.
        m = run_scenario(s, "inprocess", Path(d), quiet=True,
                         decided=decided_rule(s.desired_force_N))
    ref = s.reference
    return {"name": name, "plant": plant, "mean": m.get("mean_force_N"),
            "std": m.get("std_force_N"), "peak": m.get("peak_force_N"),
            "max": m.get("max_force_N"), "rtf": m.get("rtf"), "wall_s": m.get("wall_s"),
            "stopped_early_at_s": m.get("stopped_early_at_s"),
            "stopped_early_why": m.get("stopped_early_why"),
            "paper": (ref.mean_N, ref.std_N, ref.max_N) if ref else (None, None, None)}


def _cls(plant: str) -> Any:
    if plant == "mujoco":
        from services.plant.mujoco_plant import MuJoCoPlant

        return MuJoCoPlant
    from services.plant.pybullet_plant import PyBulletPlant

    return PyBulletPlant


def contact_checks(plant: str) -> dict[str, float]:
    """Static F/(k_e δ) after 0.3 s pressed 1 mm into 1e4 N/m, and the friction
    ratio |F_t|/F_n sliding at 5 mm/s on mu 0.3 (UR5, flat)."""
    from services.kinematics import PinocchioKinematics
    from services.models import robot_model
    from services.plant.environment import Environment, Geometry, Material
    from services.plant.pybullet_config import PlantConfig

    model = robot_model("ur5")
    kin = PinocchioKinematics.from_model(model)
    env = Environment(name="check", material=Material("check", 1e4, 20.0, 0.3),
                      geometry=Geometry(kind="flat"))
    p = _cls(plant)(model, env, PlantConfig(start_height_m=-0.001))
    for _ in range(300):
        p.step()
    t = p.truth()
    static = float(t.wrench_base[2] / (1e4 * t.penetration_m))
    pen = t.penetration_m
    v = np.array([0.005, 0.0, 0.0, 0.0, 0.0, 0.0])
    ratios = []
    for i in range(300):
        p.set_joint_velocity_targets(kin.qdot_for_twist(p.truth().q, v))
        p.step()
        if i >= 50:
            f = p.truth().wrench_base
            ratios.append(float(np.hypot(f[0], f[1]) / f[2]))
    p.close()
    return {"static": static, "penetration_m": float(pen), "friction": float(np.median(ratios))}


def _f(x: float | None, nd: int = 2) -> str:
    return "—" if x is None else f"{x:.{nd}f}"


def _order(name: str) -> tuple[int, str]:
    # The cases the paper's tolerances check first (Groups 2 and 3), then 4, then 1.
    g = int(name[5]) if name.startswith("group") and name[5].isdigit() else 9
    return ({2: 0, 3: 1, 4: 2, 1: 3}.get(g, 4), name)


def _table(names: list[str], by: dict[tuple[str, str], dict[str, Any]]) -> None:
    print("| case | mean PB / MJ (N) | std PB / MJ (N) | peak PB / MJ (N) | paper mean / std / max "
          "| Δmean, Δstd, Δpeak (MJ − PB) |")
    print("|---|---|---|---|---|---|")
    sources: list[str] = []
    for n in names:
        a, b = by.get((n, "pybullet")), by.get((n, "mujoco"))
        if a is None or b is None:
            miss = 'not run' if a is None and b is None else \
                f"not run on {'PyBullet' if a is None else 'MuJoCo'}"
            print(f"| {n} | {miss} | | | | |")
            continue
        d = [None if a[k] is None or b[k] is None else b[k] - a[k] for k in ("mean", "std", "peak")]
        pm, ps, px = a["paper"]
        mark = ""
        src = a.get("source") or b.get("source")
        if src:  # a row carried over from an earlier measurement, not run by this file
            if src not in sources:
                sources.append(src)
            mark = " " + "†" * (sources.index(src) + 1)
        early = [f"{r['plant']} stopped at {r['stopped_early_at_s']:.1f} s "
                 f"({r['stopped_early_why']})"
                 for r in (a, b) if r.get("stopped_early_at_s") is not None]
        note = f" (unstable: {'; '.join(early)})" if early else ""
        print(f"| {n}{mark}{note} | {_f(a['mean'])} / {_f(b['mean'])} "
              f"| {_f(a['std'], 3)} / {_f(b['std'], 3)} "
              f"| {_f(a['peak'])} / {_f(b['peak'])} | {_f(pm)} / {_f(ps)} / {_f(px)} "
              f"| {_f(d[0], 3)}, {_f(d[1], 3)}, {_f(d[2], 2)} |")
    for i, src in enumerate(sources):
        print(f"\n{'†' * (i + 1)} {src}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", action="append", default=[])
    ap.add_argument("--rows", default="out/cross_validate.jsonl")
    ap.add_argument("--table", action="store_true", help="print the table of --rows only")
    args = ap.parse_args(argv)
    names = sorted(paper_scenarios(args.only), key=_order)
    rows_path = Path(args.rows)
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    by: dict[tuple[str, str], dict[str, Any]] = {}
    if rows_path.is_file():
        for line in rows_path.read_text(encoding="utf-8").splitlines():
            r = json.loads(line)
            by[(r["name"], r["plant"])] = r
    if not args.table:
        jobs = [(n, p) for n in names for p in PLANTS if (n, p) not in by]
        with concurrent.futures.ProcessPoolExecutor(args.jobs) as pool:
            futs = [pool.submit(run_case, n, p) for n, p in jobs]
            for fut in concurrent.futures.as_completed(futs):
                r = fut.result()
                by[(r["name"], r["plant"])] = r
                with rows_path.open("a", encoding="utf-8") as f:
                    f.write(json.dumps(r) + "\n")
    _table(names, by)
    if args.table:
        return 0
    print()
    for p in PLANTS:
        c = contact_checks(p)
        print(f"{p}: static F/(k_e δ) = {c['static']:.6f} at δ = {c['penetration_m'] * 1e3:.5f} mm "
              f"(commanded 1 mm); sliding friction ratio {c['friction']:.4f} (mu 0.3)")
    print()
    spring_agreement()
    return 0


def spring_agreement(k_es: tuple[float, ...] = (2e3, 1e4)) -> None:
    """The spring1d table: the settled F_z of ``tests/plant/test_plants_agree.py``'s
    press-then-hold (2 mm/s for 2 s, then hold) on spring1d and both arms."""
    from tests.plant.test_plants_agree import settled_force

    print("| k_e (N/m) | spring1d | PyBullet | MuJoCo |")
    print("|---|---:|---:|---:|")
    for k in k_es:
        with contextlib.redirect_stdout(io.StringIO()):  # its own line per run
            f1 = settled_force("spring1d", k)
            arms = [settled_force(p, k) for p in PLANTS]
        cells = " | ".join(f"{f:.5f} N ({100 * (f - f1) / f1:+.4f} %)" for f in arms)
        print(f"| {k:g} | {f1:.5f} N | {cells} |")


if __name__ == "__main__":
    raise SystemExit(main())
