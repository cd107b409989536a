"""Force plots in the style of the paper's Figures 6, 8, 10 and 12.

Figures are drawn on a bare :class:`matplotlib.figure.Figure` with the Agg
canvas: no pyplot, no GUI backend, no global figure state, so plotting works
headless and from any thread.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["DPI", "FORCE_FIGSIZE", "FORCE_VELOCITY_FIGSIZE", "GROUP_PANEL_SIZE", "plot_force",
           "plot_group"]

DPI = 100
#: force.png is FORCE_FIGSIZE * DPI pixels (800 x 450) ...
FORCE_FIGSIZE = (8.0, 4.5)
#: ... and 800 x 650 with its second panel, the commanded normal velocity.
FORCE_VELOCITY_FIGSIZE = (8.0, 6.5)
#: Each panel of a group figure (inches); the figure is ncols x nrows of them.
GROUP_PANEL_SIZE = (5.0, 3.2)

_PANEL_LETTERS = "abcdefghijklmnopqrstuvwxyz"


def _steady_stats(t: np.ndarray, f: np.ndarray, steady_from_s: float
                  ) -> tuple[float, float, float] | None:
    steady = f[t >= steady_from_s]
    if len(steady) < 2:
        return None
    return float(np.mean(steady)), float(np.std(steady, ddof=1)), float(np.max(steady))


def _legend_outside(ax: Axes) -> None:
    """The legend right of the axes: it never covers the trace."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=7)


def _draw_force(ax: Axes, t: np.ndarray, f: np.ndarray, F_d: float, steady_from_s: float,
                title: str, legend_outside: bool = False) -> tuple[float, float, float] | None:
    ax.plot(t, f, color="tab:blue", linewidth=1.0, label="$F_p$")
    ax.axhline(F_d, color="tab:red", linestyle="--", linewidth=1.0, label="$F_d$")
    end = float(t[-1]) if len(t) else steady_from_s
    if end > steady_from_s:
        ax.axvspan(steady_from_s, end, color="0.85", alpha=0.6, zorder=0,
                   label=f"steady ($t \\geq {steady_from_s:g}$ s)")
    stats = _steady_stats(t, f, steady_from_s)
    if stats is not None:
        mean, std, mx = stats
        ax.text(0.98, 0.04,
                f"$\\bar{{F}}_p$ = {mean:.2f} N\n$s_p$ = {std:.2f} N\n$F_{{pmax}}$ = {mx:.2f} N",
                transform=ax.transAxes, ha="right", va="bottom", fontsize=8,
                bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.85})
    ax.set_xlabel("time (s)")
    ax.set_ylabel("force (N)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, linewidth=0.4, alpha=0.6)
    if legend_outside:
        _legend_outside(ax)
    else:
        ax.legend(loc="upper right", fontsize=7)
    return stats


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    # No bbox_inches="tight": the pixel size must be exactly figsize * dpi.
    fig.savefig(p, dpi=DPI, format="png")
    return p


def plot_force(
    times_s: Sequence[float] | np.ndarray,
    force_N: Sequence[float] | np.ndarray,
    F_d: float,
    path: str | os.PathLike[str],
    title: str,
    steady_from_s: float,
    velocity: tuple[Sequence[float] | np.ndarray, Sequence[float] | np.ndarray] | None = None,
) -> Path:
    """Force vs time with ``F_d`` dashed, the steady window shaded and eq. 34 annotated;
    the legend outside the axes. ``velocity``: (times s, m/s) of the commanded velocity
    along the force axis, drawn in a second panel on the same time axis."""
    t = np.asarray(times_s, dtype=float)
    f = np.asarray(force_N, dtype=float)
    if t.shape != f.shape:
        raise ValueError(f"times and forces differ in shape: {t.shape} vs {f.shape}")
    size = FORCE_FIGSIZE if velocity is None else FORCE_VELOCITY_FIGSIZE
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    if velocity is None:
        _draw_force(fig.add_subplot(1, 1, 1), t, f, F_d, steady_from_s, title, True)
        return _save(fig, path)
    tv, v = (np.asarray(x, dtype=float) for x in velocity)
    if tv.shape != v.shape:
        raise ValueError(f"velocity times and values differ in shape: {tv.shape} vs {v.shape}")
    ax_f, ax_v = fig.subplots(2, 1, sharex=True, height_ratios=(2.2, 1.0))
    _draw_force(ax_f, t, f, F_d, steady_from_s, title, True)
    ax_f.set_xlabel("")
    ax_v.step(tv, v * 1e3, where="post", color="tab:green", linewidth=0.9,
              label="commanded $v_n$\n(+ away from\nthe surface)")
    ax_v.axhline(0.0, color="0.4", linewidth=0.6)
    ax_v.set_xlabel("time (s)")
    ax_v.set_ylabel("$v_n$ (mm/s)")
    ax_v.grid(True, linewidth=0.4, alpha=0.6)
    _legend_outside(ax_v)
    return _save(fig, path)


def plot_group(
    cases: Sequence[tuple[str, Sequence[float] | np.ndarray, Sequence[float] | np.ndarray]],
    path: str | os.PathLike[str],
    *,
    F_d: float,
    steady_from_s: float,
    title: str = "",
    ncols: int = 2,
) -> Path:
    """One panel per ``(label, times_s, force_N)`` case, (a), (b), ..., like the
    paper's group figures, plus a last panel comparing the cases' mean force
    (bar), standard deviation (error bar) and maximum force (marker) as in the
    figures' panel (d).
    """
    if not cases:
        raise ValueError("cases: need at least one (label, times_s, force_N)")
    if ncols < 1:
        raise ValueError("ncols: must be >= 1")
    n_panels = len(cases) + 1
    nrows = -(-n_panels // ncols)
    fig = Figure(figsize=(GROUP_PANEL_SIZE[0] * ncols, GROUP_PANEL_SIZE[1] * nrows), dpi=DPI,
                 layout="constrained")
    if title:
        fig.suptitle(title)
    labels: list[str] = []
    stats: list[tuple[float, float, float] | None] = []
    for i, (label, t, f) in enumerate(cases):
        ta, fa = np.asarray(t, dtype=float), np.asarray(f, dtype=float)
        if ta.shape != fa.shape:
            raise ValueError(f"case {label!r}: times and forces differ in shape")
        ax = fig.add_subplot(nrows, ncols, i + 1)
        stats.append(_draw_force(ax, ta, fa, F_d, steady_from_s,
                                 f"({_PANEL_LETTERS[i % 26]}) {label}"))
        labels.append(label)
    ax = fig.add_subplot(nrows, ncols, n_panels)
    x = np.arange(len(cases))
    means = [s[0] if s else np.nan for s in stats]
    stds = [s[1] if s else 0.0 for s in stats]
    maxes = [s[2] if s else np.nan for s in stats]
    ax.bar(x, means, yerr=stds, capsize=4, color="tab:blue", alpha=0.7,
           label="$\\bar{F}_p \\pm s_p$")
    ax.scatter(x, maxes, color="tab:orange", marker="^", zorder=3, label="$F_{pmax}$")
    ax.axhline(F_d, color="tab:red", linestyle="--", linewidth=1.0, label="$F_d$")
    for xi, m, s in zip(x, means, stds, strict=True):
        if np.isfinite(m):
            ax.text(float(xi), m / 2, f"{m:.2f}\n±{s:.2f}", ha="center", va="center", fontsize=7)
    ax.set_xticks(x, [f"({_PANEL_LETTERS[i % 26]})" for i in range(len(cases))])
    ax.set_ylabel("force (N)")
    ax.set_title(f"({_PANEL_LETTERS[len(cases) % 26]}) statistics, $t \\geq {steady_from_s:g}$ s",
                 fontsize=10)
    finite_max = [v for v in maxes if np.isfinite(v)]
    top = max([F_d, *finite_max]) * 1.3 if finite_max or F_d > 0 else 1.0
    if top > 0:
        ax.set_ylim(0.0, top)  # headroom so the legend sits above the bars
    ax.legend(loc="upper center", fontsize=7, ncol=3)
    ax.grid(True, axis="y", linewidth=0.4, alpha=0.6)
    return _save(fig, path)
