"""One paper case on several plants and seeds: how far apart the engines are against the
seed-to-seed spread, and where in the run they part.

Each (plant, seed) runs in-process as ``benchmarks/cross_validate.py`` runs a case (the
decided-run early stop on). Printed per run: mean, std and peak of the pressing force,
where it stopped, and with ``--windows`` (the first seed only: it keeps the recording)
the force's mean / std / min / max per 20 s window and the contact on/off instants
(the criterion's hysteresis: on above 0.5 F_d, off below 0.1 F_d).

    .venv/bin/python benchmarks/case_seeds.py group1_foam_ese --plants spring1d,pybullet,mujoco
        --seeds 1,2,3 [--windows]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

__all__ = ["main", "windows"]


def windows(rec_path: Path, F_d: float, width_s: float = 20.0) -> list[str]:
    """Lines: contact on/off instants, then the pressing force per ``width_s`` window."""
    from protocol import WrenchSample
    from services.recorder.mcap_writer import read_recording
    from services.recorder.metrics import pressing_force

    t, f = pressing_force(read_recording(rec_path, types=[WrenchSample]))
    t, f = np.asarray(t), np.asarray(f)
    on, events = False, []
    for ti, fi in zip(t.tolist(), f.tolist(), strict=True):
        if not on and fi > 0.5 * F_d:
            on = True
            events.append(f"on {ti:.2f} s")
        elif on and fi < 0.1 * F_d:
            on = False
            events.append(f"off {ti:.2f} s")
    out = [f"  contact: {', '.join(events) or 'never'}"]
    if len(t) == 0:
        return out
    a = 0.0
    for _ in range(1000):
        if a > t[-1]:
            break
        w = (t >= a) & (t < a + width_s)
        if w.any():
            out.append(f"  {a:5.0f}-{a + width_s:<5.0f} s: mean {f[w].mean():6.2f}  std "
                       f"{f[w].std():5.2f}  min {f[w].min():6.2f}  max {f[w].max():6.2f} N")
        a += width_s
    return out


def main(argv: list[str] | None = None) -> int:
    from services.apps.suite.criterion import decided_rule
    from services.config.scenario import load_scenario
    from services.launch import run_scenario

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("case")
    ap.add_argument("--plants", default="spring1d,pybullet,mujoco")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--windows", action="store_true")
    args = ap.parse_args(argv)
    seeds = [int(x) for x in args.seeds.split(",") if x]
    for plant in [p for p in args.plants.split(",") if p]:
        for i, seed in enumerate(seeds):
            s = load_scenario(args.case, [f"plant={plant}", f"seed={seed}"])
            with tempfile.TemporaryDirectory() as d:
                m = run_scenario(s, "inprocess", Path(d), quiet=True,
                                 decided=decided_rule(s.desired_force_N))
                stop = m.get("stopped_early_at_s")
                print(f"{args.case} {plant} seed {seed}: mean {m.get('mean_force_N')} "
                      f"std {m.get('std_force_N')} peak {m.get('peak_force_N')} "
                      + (f"stopped at {stop:.2f} s ({m.get('stopped_early_why')})"
                         if stop is not None else "ran to the end"), flush=True)
                if args.windows and i == 0:
                    print("\n".join(windows(Path(d) / "recording.mcap", s.desired_force_N)),
                          flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
