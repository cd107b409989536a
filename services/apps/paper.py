"""``forcehil paper``: run the paper's Section 4 cases and compare with what it reports.

Every ``configs/scenarios/group{1,2,3,4}_*.yaml`` is one case. Each runs through
:func:`services.launch.run_scenario` (its outputs go to ``OUT/cases/<name>/``),
N at a time in worker processes. The report ``OUT/paper.md`` / ``OUT/paper.json``
has, per case, our eq. 34 statistics beside the paper's published numbers and the
difference; the paper's qualitative claims, each checked by a precise rule
(:data:`CLAIMS`, documented in ``docs/paper.md``) with a verdict; issue 7's
numeric targets for Groups 2 and 3; one figure per group (``groupN.png``, like
the paper's Figures 6, 8, 10, 12); and the wall times.

Which maximum is compared: the paper's Group 2 ``F_pmax`` is the contact
overshoot (Section 4.2: "obvious overshoots exist in the contact phase ... the
corresponding maximum force"), so it is compared with our whole-run peak; in
Groups 3 and 4 it lies in the steady window (Section 4.3: "not caused by the
overshoot but by random disturbances"), so it is compared with our maximum over
``t >= steady_from_s``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from services.apps.cluster import cluster_address, make_executor, paper_case_dir, paper_lost_case
from services.apps.paper_claims import (
    CLAIMS,
    GROUP_TITLES,
    OVERSHOOT_MARGIN_N,
    CaseMetrics,
    ClaimVerdict,
    Verdict,
    check_claims,
    check_targets,
    fmt,
)
from services.config.scenario import Scenario, config_dir, load_scenario

__all__ = [
    "CLAIMS",
    "OVERSHOOT_MARGIN_N",
    "CaseMetrics",
    "ClaimVerdict",
    "Verdict",
    "case_metrics",
    "check_claims",
    "check_targets",
    "expected_cost",
    "paper_command",
    "paper_scenarios",
    "render_markdown",
    "run_paper",
]




# -- running ------------------------------------------------------------------------


def paper_scenarios(only: Sequence[str] = ()) -> list[str]:
    """Names of the paper's case files (``group[1-4]_*``), or ``only`` after checking them."""
    names = sorted(p.stem for p in (config_dir() / "scenarios").glob("group[1234]_*.yaml"))
    if not only:
        return names
    unknown = [n for n in only if n not in names]
    if unknown:
        raise ValueError(f"--only: not a paper case: {', '.join(unknown)} "
                         f"(known: {', '.join(names)})")
    return [n for n in names if n in set(only)]


def case_metrics(s: Scenario, m: Mapping[str, Any], *, wall_s: float | None = None,
                 error: str | None = None, worker: str = "local") -> CaseMetrics:
    """A :class:`CaseMetrics` from a scenario and its run's metrics dict."""
    ref = s.reference
    group = ref.group if ref else 0
    return CaseMetrics(
        name=s.name, group=group, case=ref.case if ref else "",
        controller=s.controller.type, k_e_N_per_m=s.environment.material.k_e_N_per_m,
        F_d_N=s.desired_force_N, steady_from_s=s.steady_from_s, duration_s=s.duration_s,
        mean_N=m.get("mean_force_N"), std_N=m.get("std_force_N"), max_N=m.get("max_force_N"),
        peak_N=m.get("peak_force_N"), peak_time_s=m.get("peak_time_s"),
        settle_time_s=m.get("settle_time_s"), contact_time_s=m.get("contact_time_s"),
        kp=getattr(s.controller.params, "kp", None),  # a law without kp: none
        paper_mean_N=ref.mean_N if ref else None, paper_std_N=ref.std_N if ref else None,
        paper_max_N=ref.max_N if ref else None,
        max_basis="peak" if group == 2 else "steady",
        wall_s=wall_s if wall_s is not None else m.get("wall_s"), rtf=m.get("rtf"), error=error,
        worker=worker, stopped_early_at_s=m.get("stopped_early_at_s"),
        stopped_early_why=m.get("stopped_early_why"),
    )


def _run_one(scenario: Scenario, runtime: str, out_dir: str) -> dict[str, Any]:
    """Worker: run one case; return its metrics and its pressing-force series.

    It gets the parent's loaded scenario, so the report describes exactly what ran
    even if a file changes mid-run."""
    import dataclasses

    from protocol import WrenchSample
    from services.apps.suite.criterion import decided_rule
    from services.launch import run_scenario
    from services.recorder.mcap_writer import read_recording
    from services.recorder.metrics import pressing_force

    name = scenario.name
    # Each case its own rig, so parallel networked runs never hear each other.
    s = dataclasses.replace(scenario, rig=f"paper-{name.replace('_', '-')}")
    case_dir = Path(out_dir) / "cases" / name
    t0 = time.monotonic()
    try:
        # An unstable case (the suite's final conditions) ends when that is certain.
        m = run_scenario(s, runtime, case_dir, quiet=True,
                         decided=decided_rule(s.desired_force_N))
        rec = read_recording(case_dir / "recording.mcap", types=[WrenchSample])
        t, f = pressing_force(rec)
        err = None
    except Exception as exc:  # a failed case is reported, not fatal to the others
        m, t, f, err = {}, np.zeros(0), np.zeros(0), f"{type(exc).__name__}: {exc}"
    wall = time.monotonic() - t0
    return {"name": name, "metrics": m, "t": t.tolist(), "f": f.tolist(), "wall_s": wall,
            "error": err}


@dataclass
class PaperRun:
    """What :func:`run_paper` produced."""

    cases: list[CaseMetrics]
    claims: list[ClaimVerdict]
    targets: list[dict[str, Any]]
    figures: list[str]
    wall_s: float
    runtime: str
    jobs: int
    command: str
    cluster: str | None = None
    series: dict[str, tuple[list[float], list[float]]] = field(default_factory=dict)


def _case_line(r: Mapping[str, Any]) -> str:
    """What one finished case's progress line says about it."""
    if r.get("error"):
        return f"FAILED {str(r['error']).splitlines()[0] if r['error'] else ''}"
    m = r.get("metrics") or {}
    stopped = m.get("stopped_early_at_s")
    early = (f" (unstable: {m.get('stopped_early_why')}, stopped at {stopped:.2f} s)"
             if stopped is not None else "")
    return f"mean {fmt(m.get('mean_force_N'))} N, std {fmt(m.get('std_force_N'))} N{early}"


def expected_cost(s: Scenario) -> float:
    """A case's cost, relative: its simulated seconds times the work of one, which the
    robot server's rate sets (a 1 kHz Xmate7Pro case costs about 3x a 125 Hz UR5 one
    of the same length; measured, docs/BENCHMARKS.md)."""
    robot_hz = 1000.0 / s.robot.server.period_ms
    return s.duration_s * (1.0 + robot_hz / 500.0)


def run_paper(names: Sequence[str], *, runtime: str, jobs: int, out: Path | str,
              duration_s: float | None = None, command: str = "", cluster: str | None = None,
              fetch_recordings: bool = False,
              progress: Callable[[str], None] | None = None) -> PaperRun:
    """Run ``names`` (``jobs`` at a time, or on the Dask scheduler ``cluster``) and write
    paper.md, paper.json and the figures.

    progress: called with one line per finished case (``[3/14] name: ..., ETA ...``)."""
    # Long: the run loop (sequential, pooled or on a cluster) and the figures share the
    # results.
    from services.apps.progress import Progress
    from services.recorder.plots import plot_group

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scenarios = {n: load_scenario(n, duration_s=duration_s) for n in names}
    t0 = time.monotonic()
    results: dict[str, dict[str, Any]] = {}
    count = Progress(len(names))

    def finished(r: dict[str, Any]) -> None:
        results[r["name"]] = r
        if progress is not None:
            progress(count.finished(r["name"], _case_line(r), float(r["wall_s"])))

    if not cluster and (jobs <= 1 or len(names) <= 1):
        for n in names:
            finished(_run_one(scenarios[n], runtime, str(out)))
    else:
        pool = make_executor(jobs, cluster, on_failure=paper_lost_case,
                             fetch_dir=paper_case_dir if fetch_recordings else None)
        try:
            # Longest first, so no long case is left running alone at the end while
            # the other workers idle (results are reported in the paper's order anyway).
            futs = {pool.submit(_run_one, scenarios[n], runtime, str(out)): n
                    for n in sorted(names, key=lambda n: -expected_cost(scenarios[n]))}
            for fut in concurrent.futures.as_completed(futs):
                finished(fut.result())
        except BaseException:
            pool.interrupt()
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
    wall = time.monotonic() - t0
    cases = sorted((case_metrics(scenarios[n], results[n]["metrics"], wall_s=results[n]["wall_s"],
                                 error=results[n]["error"],
                                 worker=results[n].get("worker", "local"))
                    for n in names), key=_paper_order)
    figures: list[str] = []
    for g in sorted({c.group for c in cases}):
        members = [c for c in cases if c.group == g and results[c.name]["t"]]
        if not members:
            continue
        p = plot_group(
            [(f"{c.name} ({_law_label(c.controller)})", results[c.name]["t"],
              results[c.name]["f"]) for c in members],
            out / f"group{g}.png", F_d=members[0].F_d_N,
            steady_from_s=members[0].steady_from_s, title=GROUP_TITLES.get(g, f"Group {g}"),
            ncols=3 if g == 1 else 2)
        figures.append(p.name)
    run = PaperRun(cases=cases, claims=check_claims(cases), targets=check_targets(cases),
                   figures=figures, wall_s=wall, runtime=runtime, jobs=jobs,
                   command=command or f"forcehil paper --runtime {runtime} --jobs {jobs}",
                   cluster=cluster,
                   series={n: (results[n]["t"], results[n]["f"]) for n in names})
    (out / "paper.json").write_text(json.dumps(_to_json(run), indent=2), encoding="utf-8")
    (out / "paper.md").write_text(render_markdown(run), encoding="utf-8")
    return run


#: Column order of the laws within one case, as in the paper's figures and Table 3.
_LAW_ORDER = ("ese", "vts", "nvts", "nvts_impc")


def _paper_order(c: CaseMetrics) -> tuple[int, str, int, str]:
    """The paper's order: group, case letter ((a) flat, (b) slope, (c) curved), law."""
    law = _LAW_ORDER.index(c.controller) if c.controller in _LAW_ORDER else len(_LAW_ORDER)
    return c.group, c.case, law, c.name


def _law_label(controller: str) -> str:
    return {"nvts": "NVTS", "nvts_impc": "NVTS+Impc", "ese": "ESE", "vts": "VTS"}.get(
        controller, controller)


def _diff(ours: float | None, paper: float | None) -> float | None:
    return None if ours is None or paper is None else ours - paper


def _to_json(run: PaperRun) -> dict[str, Any]:
    def case(c: CaseMetrics) -> dict[str, Any]:
        d = asdict(c)
        d["compared_max_N"] = c.compared_max_N
        d["diff"] = {"mean_N": _diff(c.mean_N, c.paper_mean_N),
                     "std_N": _diff(c.std_N, c.paper_std_N),
                     "max_N": _diff(c.compared_max_N, c.paper_max_N)}
        return d

    return {
        "command": run.command, "runtime": run.runtime, "jobs": run.jobs,
        "cluster": run.cluster,
        "wall_s": run.wall_s, "sim_s": sum(c.duration_s for c in run.cases),
        "cases": [case(c) for c in run.cases],
        "claims": [asdict(v) for v in run.claims],
        "targets": run.targets,
        "figures": run.figures,
    }


def _decided_label(why: str | None) -> str:
    """services/recorder/decided.py's reason, as the table says it."""
    return {"peak": "peak > 3 F_d", None: "decided"}.get(why, str(why).replace("_", " "))


def render_markdown(run: PaperRun) -> str:
    """The report: per-case table, claim verdicts, targets, figures, wall time."""
    lines = [
        "# forcehil vs the paper (Section 4)", "",
        f"Command: `{run.command}`  ",
        f"Runtime: {run.runtime}, "
        f"{f'on the Dask cluster {run.cluster}' if run.cluster else f'{run.jobs} worker(s)'}; "
        f"total wall time {run.wall_s:.1f} s.", "",
        "Ours: eq. 34 over t ≥ steady_from_s (mean, std, max) and the whole-run peak. The "
        "paper's F_pmax is compared with our peak in Group 2 (its contact overshoot) and with "
        "our in-window max in Groups 3-4 (marked *). A case that is unstable beyond doubt "
        "(a peak above 3 F_d, a protective stop, a second contact loss) ends there, "
        "and its peak is the peak up to then.", "",
        "| case | law | k_e (N/m) | mean ours / paper (Δ) | std ours / paper (Δ) | "
        "max ours / paper (Δ) | peak (t) | wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def cell(o: float | None, p: float | None) -> str:
        d = _diff(o, p)
        return f"{fmt(o)} / {fmt(p)}" + ("" if d is None else f" ({d:+.2f})")

    for c in run.cases:
        if c.error:
            lines.append(f"| {c.name} | {_law_label(c.controller)} | {c.k_e_N_per_m:g} | "
                         f"failed: {c.error} | | | | {fmt(c.wall_s, 1)} |")
            continue
        if c.stopped_early_at_s is not None:
            # No window statistics to show: a blank would read as a missing number.
            lines.append(
                f"| {c.name} | {_law_label(c.controller)} | {c.k_e_N_per_m:g} | "
                f"unstable ({_decided_label(c.stopped_early_why)}): the run ended at "
                f"{c.stopped_early_at_s:.2f} s, before its window | | | {fmt(c.peak_N)} "
                f"({fmt(c.peak_time_s, 1)} s) | {fmt(c.wall_s, 1)} |")
            continue
        star = "*" if c.max_basis == "steady" and c.paper_max_N is not None else ""
        lines.append(
            f"| {c.name} | {_law_label(c.controller)} | {c.k_e_N_per_m:g} | "
            f"{cell(c.mean_N, c.paper_mean_N)} | {cell(c.std_N, c.paper_std_N)} | "
            f"{cell(c.compared_max_N, c.paper_max_N)}{star} | {fmt(c.peak_N)} "
            f"({fmt(c.peak_time_s, 1)} s) | {fmt(c.wall_s, 1)} |")
    lines += ["", "## The paper's claims", "",
              "| claim | rule | verdict | ours |", "|---|---|---|---|"]
    for v in run.claims:
        lines.append(f"| {v.claim} | {v.rule} | **{v.verdict}** | {v.detail} |")
    why = [v for v in run.claims if v.why]
    if why:
        lines += ["", "Where we disagree, and why:", ""]
        lines += [f"- `{v.id}`: {v.why}" for v in why]
    if run.targets:
        lines += ["", "## Numeric targets (Groups 2-3)", "", "| case | pass | checks |",
                  "|---|---|---|"]
        for t in run.targets:
            checks = ", ".join(f"{k}: {'ok' if ok else 'MISSED'}" for k, ok in t["checks"].items())
            lines.append(f"| {t['name']} | {'yes' if t['pass'] else 'no'} | {checks} |")
    if run.figures:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in run.figures]
    return "\n".join(lines) + "\n"


def paper_command(args: argparse.Namespace) -> int:
    """``forcehil paper [--runtime R] [--jobs N] [--out DIR] [--only NAME ...]``."""
    try:
        names = paper_scenarios(args.only)
    except ValueError as exc:
        print(f"forcehil paper: {exc}", file=sys.stderr)
        return 2
    duration = getattr(args, "duration", None)
    cmd = f"forcehil paper --runtime {args.runtime} --jobs {args.jobs} --out {args.out}" + "".join(
        f" --only {n}" for n in args.only) + (f" --duration {duration:g}" if duration else "")
    cluster = cluster_address(getattr(args, "cluster", None))
    if cluster:
        cmd += f" --cluster {cluster}"
    from services.apps.progress import LinePrinter

    printer = LinePrinter(sys.stderr)
    printer.message(f"forcehil paper: {len(names)} cases, "
                    f"{f'on {cluster}' if cluster else f'{max(1, args.jobs)} at a time'} "
                    f"({args.runtime}) -> {args.out}")
    try:
        run = run_paper(names, runtime=args.runtime, jobs=max(1, args.jobs), out=args.out,
                        duration_s=duration, command=cmd, cluster=cluster,
                        fetch_recordings=bool(getattr(args, "fetch_recordings", False)),
                        progress=printer)
    finally:
        printer.close()
    for c in run.cases:
        print(f"{c.name}: mean {fmt(c.mean_N)} std {fmt(c.std_N)} max {fmt(c.max_N)} "
              f"peak {fmt(c.peak_N)} N" + (f"  FAILED {c.error}" if c.error else ""))
    for v in run.claims:
        print(f"[{v.verdict}] {v.id}")
    print(f"wrote {args.out}/paper.md, paper.json ({run.wall_s:.1f} s wall)")
    return 1 if any(c.error for c in run.cases) else 0
