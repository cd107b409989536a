"""The suite's outputs: ``suite.json`` (everything), ``suite.md`` (for people), two plots.

Plots: ``latency.png`` — force deviation against sensor-link latency (whole-run
peak minus F_d, steady |mean - F_d| and steady std; unstable points marked), with
every bisection probe of the sensor link on it, and a second panel with the
command-link and total-loop probes;
``stability_map.png`` — sensor period x sensor-link latency, stable / unstable
cells annotated with the peak force.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from services.apps.suite.bisect import BisectResult
from services.apps.suite.criterion import DEFAULT_CRITERION, StabilityCriterion
from services.apps.suite.suite import SuiteResult
from services.apps.suite.sweeps import AXIS_SPECS, PointResult

__all__ = ["plot_latency", "plot_stability_map", "suite_to_dict", "write_report"]


def _bisect_dict(b: BisectResult | None,
                 points: list[tuple[float, PointResult]] | None = None) -> dict[str, Any] | None:
    if b is None:
        return None
    return {"probe_points": [{"value": x, "stable": p.stable,
                              "reasons": list(p.verdict.get("reasons", ())),
                              "out_dir": p.out_dir} for x, p in points or ()],
            "lo": b.lo, "hi": b.hi, "resolution": b.resolution, "stable_side": b.stable_side,
            "boundaries": [{"stable_at": x.stable_at, "unstable_at": x.unstable_at,
                            "estimate": x.estimate, "stable_above": x.stable_above}
                           for x in b.boundaries],
            "last_stable": b.last_ok, "first_unstable": b.first_bad, "critical": b.critical,
            "bound": b.bound, "converged": b.converged,
            "probes": [[x, ok] for x, ok in b.probes]}


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def suite_to_dict(r: SuiteResult, criterion: StabilityCriterion = DEFAULT_CRITERION
                  ) -> dict[str, Any]:
    """The JSON document of a suite run."""
    from dataclasses import asdict

    d = {
        "scenario": r.scenario, "runtime": r.runtime, "controller": r.controller,
        "info": r.info, "criterion": asdict(criterion), "runs": r.runs, "wall_s": r.wall_s,
        "partial": r.partial, "finished_runs": r.finished_runs,
        "passed": None if r.partial else r.passed,
        "baseline": r.baseline.to_dict() if r.baseline is not None else None,
        "sweeps": {a: [{"value": x, "unit": AXIS_SPECS[a].unit, **p.to_dict()} for x, p in pts]
                   for a, pts in r.sweeps.items()},
        "stability_map": [{"period_ms": p, "latency_ms": lat, **pt.to_dict()}
                          for (p, lat), pt in sorted(r.stability_map.items())],
        "critical_latency_ms": _bisect_dict(r.critical_latency,
                                            r.probe_points.get("latency.sensor")),
        "critical_sensor_period_ms": _bisect_dict(r.critical_period,
                                                  r.probe_points.get("period.sensor")),
        "bisections": {a: _bisect_dict(b, r.probe_points.get(a)) for a, b in r.critical.items()},
        "warnings": list(r.info.get("warnings", ())),
        "requirements": [q.to_dict() for q in r.requirements],
    }
    return _clean(d)  # type: ignore[no-any-return]


def _num(x: Any, fmt: str = ".2f") -> str:
    return "-" if x is None else format(float(x), fmt)


def _row(label: str, p: PointResult) -> str:
    v = p.verdict
    verdict = "stable" if p.stable else "**UNSTABLE**"
    why = "; ".join(v.get("reasons", ())) if not p.stable else ""
    stops = ", ".join(f"{k} x{n}" for k, n in sorted(dict(v.get("stops", {})).items()) if n)
    return (f"| {label} | {verdict} | {_num(v.get('mean_force_N'))} | {_num(v.get('std_force_N'))}"
            f" | {_num(v.get('max_force_N'))} | {_num(v.get('peak_force_N'))} | "
            f"{_num(v.get('settle_time_s'), '.1f')} | {stops or '-'} | {why} |")


_HEAD = ("| value | verdict | mean N | std N | max N | peak N | settle s | stops | why |\n"
         "|---|---|---|---|---|---|---|---|---|")


#: How the critical values name their parameter (plural, for "stable for ... >= ~12 ms").
CRITICAL_WHAT = {"critical sensor-link latency": "sensor-link latencies",
                 "critical command-link latency": "command-link latencies",
                 "critical total loop latency": "total loop latencies",
                 "critical sensor period": "sensor periods"}
#: The critical value's name of each bisected axis, in report order.
CRITICAL_NAME = {"latency.sensor": "critical sensor-link latency",
                 "latency.command": "critical command-link latency",
                 "latency.loop": "critical total loop latency",
                 "period.sensor": "critical sensor period"}


def _crit_line(name: str, b: BisectResult | None, unit: str) -> str:
    if b is None:
        return f"- {name}: not searched"
    conv = "" if b.converged else " (not converged within the iteration bound)"
    return (f"- {name}: {b.stated(unit, CRITICAL_WHAT.get(name, 'values'))} — scan of the "
            f"sweep points and bisection over [{b.lo:g}, {b.hi:g}] {unit}, "
            f"resolution {b.resolution:g} {unit}, {len(b.probes)} points probed (sweep points "
            f"included){conv}")


def _warning_lines(r: SuiteResult) -> list[str]:
    warnings = list(r.info.get("warnings", ()))
    if not warnings:
        return []
    return ["## Warnings", "", *[f"- **{w}**" for w in warnings], ""]


def suite_markdown(r: SuiteResult, criterion: StabilityCriterion = DEFAULT_CRITERION) -> str:
    c = criterion
    i = r.info
    partial = [
        f"**PARTIAL: the suite was interrupted.** {r.finished_runs} of {r.runs} runs had "
        "finished; only those are below, the requirements were not checked, and a "
        "bisection that had not ended is missing.", ""] if r.partial else []
    lines = [
        f"# forcehil suite: {r.scenario}" + (" (partial)" if r.partial else ""),
        "",
        *partial,
        f"Controller: `{r.controller}`; runtime `{r.runtime}`; {r.runs} runs in "
        f"{r.wall_s:.0f} s.",
        f"Rig: robot {i.get('robot')}, plant {i.get('plant')}, k_e {i.get('k_e_N_per_m'):g} N/m, "
        f"T_R {i.get('T_R_s'):g} s, sensor period {i.get('sensor_period_ms'):g} ms, robot period "
        f"{i.get('robot_period_ms'):g} ms, F_d {i.get('F_d_N'):g} N, {i.get('duration_s'):g} s "
        f"(steady window t >= {i.get('steady_from_s'):g} s), seed {i.get('seed')}."
        + (f" Base overrides: `{' '.join(i['base_overrides'])}`." if i.get("base_overrides")
           else ""),
        "",
        "Stable = peak <= "
        f"{c.peak_factor:g} F_d, no {' / '.join(c.fail_stops)}, fewer than "
        f"{c.max_contact_losses} contact losses after first contact, steady amplitude <= "
        f"{c.amplitude_factor:g} F_d, |mean - F_d| <= {c.mean_tol_factor:g} F_d, std <= "
        f"{c.std_factor:g} F_d (docs/suite.md).",
        "",
        *_warning_lines(r),
        "## Critical values",
        "",
        *[_crit_line(name, r.critical.get(axis), "ms") for axis, name in CRITICAL_NAME.items()
          if axis in r.critical or axis in ("latency.sensor", "period.sensor")],
        "",
    ]
    if r.requirements:
        lines += ["## Requirements", ""]
        for q in r.requirements:
            mark = "PASS" if q.passed else "FAIL"
            lines.append(f"- {mark} `{q.requirement.text}` ({q.checked} points)")
            lines += [f"  - {f}" for f in q.failures]
        lines.append("")
    lines += ["## Baseline", "", _HEAD,
              _row("scenario as is", r.baseline) if r.baseline is not None
              else "| scenario as is | not finished | | | | | | | |", ""]
    for axis, pts in r.sweeps.items():
        spec = AXIS_SPECS[axis]
        lines += [f"## {axis} ({spec.what}, {spec.unit})", "", _HEAD]
        lines += [_row(f"{x:g} {spec.unit}", p) for x, p in pts]
        lines.append("")
    for axis, name in CRITICAL_NAME.items():
        probes = r.probe_points.get(axis)
        if probes:
            unit = AXIS_SPECS[axis].unit
            lines += [f"## Bisection probes: {axis} ({name})", "",
                      "Every value the bisection probed (the sweep's points included), "
                      "each with its verdict and, if unstable, why.", "", _HEAD]
            lines += [_row(f"{x:g} {unit}", p) for x, p in probes]
            lines.append("")
    if r.stability_map:
        periods = sorted({p for p, _ in r.stability_map})
        lats = sorted({lat for _, lat in r.stability_map})
        lines += ["## Stability map (sensor period x sensor-link latency; peak N)", "",
                  "| period \\ latency | " + " | ".join(f"{x:g} ms" for x in lats) + " |",
                  "|---" * (len(lats) + 1) + "|"]
        for p in periods:
            cells = []
            for lat in lats:
                pt = r.stability_map.get((p, lat))
                if pt is None:
                    cells.append("")
                else:
                    pk = _num(pt.verdict.get("peak_force_N"), ".1f")
                    cells.append(f"ok {pk}" if pt.stable else f"**X** {pk}")
            lines.append(f"| {p:g} ms | " + " | ".join(cells) + " |")
        lines += ["", "![stability map](stability_map.png)", ""]
    if "latency.sensor" in r.sweeps or r.probe_points.get("latency.sensor"):
        lines += ["![force deviation vs latency, every probe](latency.png)", ""]
    return "\n".join(lines)


def _deviation(p: PointResult, F_d: float) -> float:
    """Whole-run peak minus F_d of a point (-F_d when the run has no peak: failed)."""
    pk = p.verdict.get("peak_force_N")
    return (float(pk) if pk is not None else 0.0) - F_d


def _plot_probes(ax: Any, pts: list[tuple[float, PointResult]], F_d: float, color: str,
                 label: str) -> None:
    """Every bisection probe: a filled dot if stable, a cross if not."""
    ok = [(x, _deviation(p, F_d)) for x, p in pts if p.stable]
    bad = [(x, _deviation(p, F_d)) for x, p in pts if not p.stable]
    if ok:
        ax.plot([a for a, _ in ok], [b for _, b in ok], "o", color=color, mfc="none", ms=8,
                label=f"{label} probes: stable")
    if bad:
        ax.plot([a for a, _ in bad], [b for _, b in bad], "x", color=color, ms=9, mew=2,
                label=f"{label} probes: unstable")


def plot_latency(r: SuiteResult, path: Path) -> Path | None:
    """Force deviation against sensor-link latency, every bisection probe marked; a
    second panel for the command-link and total-loop bisections when they ran."""
    pts = r.sweeps.get("latency.sensor")
    probes = r.probe_points.get("latency.sensor", [])
    others = {a: r.probe_points[a] for a in ("latency.command", "latency.loop")
              if r.probe_points.get(a)}
    if not pts and not probes:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    F_d = float(r.info.get("F_d_N") or 1.0)
    fig, axes = plt.subplots(2 if others else 1, 1, figsize=(8, 7.5 if others else 4.5),
                             squeeze=False)
    ax = axes[0][0]
    if pts:
        xs = [x for x, _ in pts]

        def series(key: str, f: Any) -> list[float]:
            out = []
            for _, p in pts:
                v = p.verdict.get(key)
                out.append(float("nan") if v is None else f(float(v)))
            return out

        ax.plot(xs, series("peak_force_N", lambda v: v - F_d), "o-", label="peak - F_d")
        ax.plot(xs, series("mean_force_N", lambda v: abs(v - F_d)), "s-",
                label="|steady mean - F_d|")
        ax.plot(xs, series("std_force_N", lambda v: v), "^-", label="steady std")
        bad = [(x, _deviation(p, F_d)) for x, p in pts if not p.stable]
        if bad:
            ax.plot([b[0] for b in bad], [b[1] for b in bad], "rx", ms=12, mew=2,
                    label="sweep: unstable")
    _plot_probes(ax, probes, F_d, "k", "bisection (peak - F_d)")
    if r.critical_latency is not None:
        for bd in r.critical_latency.boundaries:
            side = "above" if bd.stable_above else "below"
            ax.axvline(bd.estimate, color="r", ls="--", lw=1,
                       label=f"boundary ~{bd.estimate:.3g} ms (stable {side})")
    ax.set_xlabel("sensor-link latency (ms)")
    ax.set_title(f"{r.scenario}: force deviation vs sensor-link latency")
    panels = [ax]
    if others:
        ax2 = axes[1][0]
        for (axis, pp), color in zip(others.items(), ("tab:purple", "tab:green"), strict=False):
            _plot_probes(ax2, pp, F_d, color, axis)
            b = r.critical.get(axis)
            for bd in b.boundaries if b is not None else ():
                ax2.axvline(bd.estimate, color=color, ls="--", lw=1,
                            label=f"{axis} boundary ~{bd.estimate:.3g} ms")
        ax2.set_xlabel("latency (ms)")
        ax2.set_title("command-link and total loop latency: bisection probes (peak - F_d)")
        panels.append(ax2)
    for a in panels:
        a.set_xscale("log")
        a.set_ylabel("force deviation (N)")
        a.grid(True, which="both", alpha=0.3)
        # Outside the axes: a legend never covers a point.
        a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_stability_map(r: SuiteResult, path: Path) -> Path | None:
    """Stable / unstable cells over sensor period x sensor-link latency."""
    if not r.stability_map:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    periods = sorted({p for p, _ in r.stability_map})
    lats = sorted({lat for _, lat in r.stability_map})
    fig, ax = plt.subplots(figsize=(1.2 * len(lats) + 2, 0.8 * len(periods) + 1.5))
    for i, p in enumerate(periods):
        for j, lat in enumerate(lats):
            pt = r.stability_map.get((p, lat))
            if pt is None:
                continue
            color = "#7fc97f" if pt.stable else "#f0027f"
            ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color=color, alpha=0.8))
            pk = pt.verdict.get("peak_force_N")
            ax.text(j, i, "-" if pk is None else f"{float(pk):.1f} N", ha="center", va="center",
                    fontsize=8)
    ax.set_xlim(-0.5, len(lats) - 0.5)
    ax.set_ylim(-0.5, len(periods) - 0.5)
    ax.set_xticks(range(len(lats)), [f"{x:g}" for x in lats])
    ax.set_yticks(range(len(periods)), [f"{x:g}" for x in periods])
    ax.set_xlabel("sensor-link latency (ms)")
    ax.set_ylabel("sensor period (ms)")
    ax.set_title(f"{r.scenario}: stable (green) / unstable (red), peak force")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(r: SuiteResult, out_dir: Path,
                 criterion: StabilityCriterion = DEFAULT_CRITERION) -> dict[str, Path]:
    """Write suite.json, suite.md, latency.png and stability_map.png; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    pj = out_dir / "suite.json"
    pj.write_text(json.dumps(suite_to_dict(r, criterion), indent=2, allow_nan=False) + "\n")
    paths["json"] = pj
    pl = plot_latency(r, out_dir / "latency.png")
    if pl:
        paths["latency_png"] = pl
    pm = plot_stability_map(r, out_dir / "stability_map.png")
    if pm:
        paths["map_png"] = pm
    md = out_dir / "suite.md"
    md.write_text(suite_markdown(r, criterion) + "\n")
    paths["md"] = md
    return paths
