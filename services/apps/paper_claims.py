"""The paper's claims and numeric targets, judged on the cases' metrics.

Each claim of the paper's Section 4 is a function of the :class:`CaseMetrics` of
every case that ran, giving a :class:`ClaimVerdict` with the evidence in words;
:func:`check_targets` compares each case's statistics with the paper's tables.
``services.apps.paper`` runs the cases and writes the report.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

__all__ = [
    "CLAIMS",
    "GROUP_TITLES",
    "IMPC_MIN_REDUCTION",
    "OVERSHOOT_MARGIN_N",
    "STATIC_ERROR_N",
    "ZERO_ERROR_BAND_N",
    "CaseMetrics",
    "ClaimVerdict",
    "Verdict",
    "check_claims",
    "check_targets",
    "fmt",
]

Verdict = Literal["agrees", "disagrees", "not run"]

#: A contact overshoot is a peak more than this above F_d (25 % of the paper's 10 N):
#: the same line separates "overshoot" (Group 2) from "no overshoot" (Group 3), and it
#: is issue 7's Group 3 bound (max <= 12.5 N).
OVERSHOOT_MARGIN_N = 2.5
#: NVTS's "zero steady-state error": |mean - F_d| within this (the paper's Groups 2-4
#: means are all within 0.28 N; issue 7's Group 2 band is 0.2 N).
ZERO_ERROR_BAND_N = 0.2
#: A "static error": |mean - F_d| above this, well outside sensor-noise bias.
STATIC_ERROR_N = 0.5
#: "Impc lowers std": by at least this fraction (the paper: 1.90 -> 1.37 N, -28 %),
#: so a seed-to-seed wobble of a few per cent does not count.
IMPC_MIN_REDUCTION = 0.10

GROUP_TITLES = {
    1: "Group 1: different environmental stiffness (UR5, 50 ms sensor; paper Figure 6)",
    2: "Group 2: different geometries (UR5, 50 ms sensor, NVTS; paper Figure 8)",
    3: "Group 3: different robot (Xmate7Pro, 4 ms sensor, NVTS; paper Figure 10)",
    4: "Group 4: polishing tool (Xmate7Pro, NVTS vs NVTS+Impc; paper Figure 12)",
}


@dataclass(frozen=True)
class CaseMetrics:
    """One case's numbers, ours and the paper's (None where undefined or not given).

    max_basis: which of ours the paper's max is compared with (``peak``: whole run,
        ``steady``: over the window; see the module doc).
    """

    name: str
    group: int
    case: str
    controller: str
    k_e_N_per_m: float
    F_d_N: float
    steady_from_s: float
    duration_s: float
    mean_N: float | None
    std_N: float | None
    max_N: float | None
    peak_N: float | None
    peak_time_s: float | None = None
    settle_time_s: float | None = None
    contact_time_s: float | None = None
    kp: float | None = None
    paper_mean_N: float | None = None
    paper_std_N: float | None = None
    paper_max_N: float | None = None
    max_basis: Literal["peak", "steady"] = "steady"
    wall_s: float | None = None
    rtf: float | None = None
    error: str | None = None
    #: Who ran the case: "local" (``--jobs``) or a Dask worker's address (``--cluster``).
    worker: str = "local"
    #: The case was unstable beyond doubt (services/recorder/decided.py) and ended
    #: then (simulated s); None: it ran its full length.
    stopped_early_at_s: float | None = None
    #: What decided it: "peak" (> 3 F_d), "protective_stop", "contact lost 2 times", ...
    stopped_early_why: str | None = None

    @property
    def compared_max_N(self) -> float | None:
        return self.peak_N if self.max_basis == "peak" else self.max_N

    @property
    def abs_error_N(self) -> float | None:
        return None if self.mean_N is None else abs(self.mean_N - self.F_d_N)


@dataclass(frozen=True)
class ClaimVerdict:
    """One qualitative claim of the paper, the rule it was checked by, and the outcome."""

    id: str
    claim: str
    rule: str
    verdict: Verdict
    detail: str
    why: str = ""


def fmt(x: float | None, nd: int = 2) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


# -- the claims ---------------------------------------------------------------------


def _by(ms: Sequence[CaseMetrics], group: int, controller: str | None = None
        ) -> list[CaseMetrics]:
    return [m for m in ms if m.group == group and m.error is None and m.mean_N is not None
            and (controller is None or m.controller == controller)]


def _claim_nvts_most_accurate(ms: Sequence[CaseMetrics]) -> tuple[Verdict, str]:
    rows: list[str] = []
    ok = True
    seen = False
    for case in sorted({m.case for m in _by(ms, 1)}):
        trio = {m.controller: m for m in _by(ms, 1) if m.case == case}
        if not {"ese", "vts", "nvts"} <= set(trio):
            continue
        seen = True
        n = trio["nvts"]
        others = [trio["ese"], trio["vts"]]
        acc = all((n.abs_error_N or 0.0) < (o.abs_error_N or 0.0) for o in others)
        low = all((n.std_N or 0.0) < (o.std_N or math.inf) for o in others)
        ok = ok and acc and low
        rows.append(
            f"({case}) |err| NVTS {fmt(n.abs_error_N)} / ESE {fmt(trio['ese'].abs_error_N)} / "
            f"VTS {fmt(trio['vts'].abs_error_N)} N, "
            f"std {fmt(n.std_N)} / {fmt(trio['ese'].std_N)} / "
            f"{fmt(trio['vts'].std_N)} N: {'yes' if acc and low else 'no'}"
        )
    if not seen:
        return "not run", "needs ESE, VTS and NVTS on at least one Group 1 material"
    return ("agrees" if ok else "disagrees"), "; ".join(rows)


def _claim_vts_static_error(ms: Sequence[CaseMetrics]) -> tuple[Verdict, str]:
    vts = _by(ms, 1, "vts")
    if not vts:
        return "not run", "no Group 1 VTS case"
    ok = all((m.abs_error_N or 0.0) > STATIC_ERROR_N for m in vts)
    return ("agrees" if ok else "disagrees"), "; ".join(
        f"({m.case}) mean {fmt(m.mean_N)} N, error {fmt((m.mean_N or 0.0) - m.F_d_N)} N"
        for m in vts)


def _vts_written_fixed_point(m: CaseMetrics) -> float | None:
    return None if m.kp is None else m.F_d_N * m.kp / (1.0 + m.kp)


def _claim_vts_above(ms: Sequence[CaseMetrics]) -> tuple[Verdict, str]:
    vts = _by(ms, 1, "vts")
    if not vts:
        return "not run", "no Group 1 VTS case"
    ok = all((m.mean_N or 0.0) > m.F_d_N for m in vts)
    return ("agrees" if ok else "disagrees"), "; ".join(
        f"({m.case}) mean {fmt(m.mean_N)} N (eq. 19 as written: F_d·kp/(1+kp) = "
        f"{fmt(_vts_written_fixed_point(m))} N)" for m in vts)


def _claim_ese_fluctuates(ms: Sequence[CaseMetrics]) -> tuple[Verdict, str]:
    ese = sorted(_by(ms, 1, "ese"), key=lambda m: m.k_e_N_per_m)
    if len(ese) < 2:
        return "not run", "needs ESE on at least two Group 1 materials"
    stds = [m.std_N or 0.0 for m in ese]
    ok = all(b > a for a, b in itertools.pairwise(stds))
    return ("agrees" if ok else "disagrees"), ", ".join(
        f"k_e {m.k_e_N_per_m:g}: std {fmt(m.std_N, 3)} N" for m in ese)


def _claim_ur5_overshoot(ms: Sequence[CaseMetrics]) -> tuple[Verdict, str]:
    g2 = _by(ms, 2)
    if not g2:
        return "not run", "no Group 2 case"
    ok = all(m.peak_N is not None and m.peak_N > m.F_d_N + OVERSHOOT_MARGIN_N
             and m.peak_time_s is not None and m.peak_time_s < m.steady_from_s for m in g2)
    return ("agrees" if ok else "disagrees"), "; ".join(
        f"({m.case}) peak {fmt(m.peak_N)} N at {fmt(m.peak_time_s, 1)} s" for m in g2)


def _claim_no_overshoot_xmate(ms: Sequence[CaseMetrics]) -> tuple[Verdict, str]:
    g3 = _by(ms, 3)
    if not g3:
        return "not run", "no Group 3 case"
    ok = all(m.peak_N is not None and m.peak_N <= m.F_d_N + OVERSHOOT_MARGIN_N for m in g3)
    return ("agrees" if ok else "disagrees"), "; ".join(
        f"({m.case}) peak {fmt(m.peak_N)} N at {fmt(m.peak_time_s, 1)} s" for m in g3)


def _claim_impc_curved(ms: Sequence[CaseMetrics]) -> tuple[Verdict, str]:
    pair = {m.controller: m for m in _by(ms, 4) if m.case == "c"}
    if not {"nvts", "nvts_impc"} <= set(pair):
        return "not run", "needs Group 4 (c) with NVTS and NVTS+Impc"
    n, i = pair["nvts"].std_N, pair["nvts_impc"].std_N
    if n is None or i is None or n <= 0:
        return "not run", "no std"
    red = 1.0 - i / n
    ok = red >= IMPC_MIN_REDUCTION
    return ("agrees" if ok else "disagrees"), (
        f"std NVTS {n:.3f} N -> NVTS+Impc {i:.3f} N ({100 * red:+.0f} % reduction; paper 1.90 -> "
        "1.37 N, 28 %)")


def _claim_nvts_zero_error(ms: Sequence[CaseMetrics]) -> tuple[Verdict, str]:
    cases = [m for g in (1, 2, 3) for m in _by(ms, g, "nvts")]
    if not cases:
        return "not run", "no NVTS case in Groups 1-3"
    ok = all((m.abs_error_N or 0.0) <= ZERO_ERROR_BAND_N for m in cases)
    return ("agrees" if ok else "disagrees"), ", ".join(
        f"{m.name} {fmt(m.mean_N)} N" for m in cases)


@dataclass(frozen=True)
class _Claim:
    id: str
    claim: str
    rule: str
    check: Callable[[Sequence[CaseMetrics]], tuple[Verdict, str]]
    why_if_disagrees: str = ""


#: The paper's qualitative claims, in report order.
CLAIMS: tuple[_Claim, ...] = (
    _Claim("nvts_most_accurate_group1",
           "Group 1: NVTS achieves the most accurate tracking force and the minimum standard "
           "deviation among ESE, VTS and NVTS (Section 4.5).",
           "For every material with all three laws run: NVTS has the smallest |mean − F_d| and "
           "the smallest std over t ≥ 60 s.",
           _claim_nvts_most_accurate,
           "NVTS has the most accurate mean on every material, but not the smallest std: VTS "
           "as written (eq. 19) sits at ~2.2-2.9 N, where the same sensor noise and a quieter "
           "loop give a smaller std than NVTS's at 10 N; and ESE, exact in an ideal spring "
           "(eqs. 10-13), overshoots to 29-49 N on the sponge in the emulated loop and can "
           "leave the surface (then its std is that of an unloaded sensor)."),
    _Claim("vts_static_error",
           "Group 1: VTS keeps a static force error (Section 4.1: 'the static force error cannot "
           "be neglected').",
           f"Every Group 1 VTS case has |mean − F_d| > {STATIC_ERROR_N} N.",
           _claim_vts_static_error),
    _Claim("vts_above_fd",
           "Group 1: VTS's force is higher than the desired value (Section 4.1, all three "
           "materials).",
           "Every Group 1 VTS case has mean > F_d.",
           _claim_vts_above,
           "Eq. 19 as written has the fixed point F_p = F_d·kp/(1+kp) (2.86 N for kp 0.4), below "
           "F_d for any units; the paper's 'above F_d' needs the F_d term with the other sign "
           "(17.1 N, notes item 4). We emulate the equation as written, so VTS's mean sits at "
           "or below that fixed point (the detail column prints it beside each mean)."),
    _Claim("ese_fluctuates_with_stiffness",
           "Group 1: ESE fluctuates more as the environmental stiffness rises (Section 4.1: "
           "'several small' -> 'many large' fluctuations).",
           "ESE's std over t ≥ 60 s strictly increases with k_e across the materials run.",
           _claim_ese_fluctuates,
           "ESE's std is dominated by its contact transient, not by k_e. The sensor's noise "
           "(0.2 N) makes the first stiffness estimates k̂_e = F/(x_e - x) 10-40 % noise at "
           "0.5-2 N of contact force; eq. 12's x̂_d then jumps millimetres per sample and eq. "
           "13 adds ẍ_d·Δt (not divided by M_p) to the command: ±10-80 mm/s kicks that the "
           "robot's lag and acceleration limit turn into a net approach, so the sponge peaks "
           "at ~43 N and trips the 50 N protective stop; the robot stays stopped (issue 24: "
           "nobody unlocks it), pressed at ~42.8 N with the sensor's 0.2 N of noise (a "
           "small std at the wrong force; before issue 24 ESE's zero twists re-enabled it "
           "and it held a fixed spring at ~17.6 N). With the noise off the same case "
           "gives 10.02 N, std 0.06, peak 16.3 N (docs/controllers.md has the evidence). "
           "The paper itself warns that 'a small estimation error of x̂_d will lead to a "
           "large fluctuation' (4.1). Two implementation bugs were fixed on the way: the "
           "law anchored on x = 0 before the first robot state, and the derivatives ran "
           "across the step of the first k̂_e."),
    _Claim("ur5_overshoot_at_contact",
           "Group 2: the UR5 overshoots at contact (Section 4.2: F_pmax 15.93 / 14.76 / 14.07 N).",
           f"Every Group 2 case peaks above F_d + {OVERSHOOT_MARGIN_N} N before the steady "
           "window.",
           _claim_ur5_overshoot),
    _Claim("no_overshoot_xmate",
           "Group 3: no overshoot in the contact phase on the Xmate7Pro (Section 4.3).",
           f"Every Group 3 case's whole-run peak is at most F_d + {OVERSHOOT_MARGIN_N} N.",
           _claim_no_overshoot_xmate,
           "A peak above the line late in a scan is not the contact: the 12.9 N at 54.6 s that "
           "group3_slope once had was the tool stalling at the Xmate7Pro's stretched-elbow "
           "singularity when the 0.39 m scan ran along the arm's reach (fixed by the scan "
           "placement, tests/paper/test_scan_paths.py); look at the peak time first."),
    _Claim("impc_lowers_std_curved",
           "Group 4 (c): Impc lowers the standard deviation on the curved surface (1.90 -> "
           "1.37 N, Section 4.5).",
           f"std(NVTS+Impc) ≤ (1 − {IMPC_MIN_REDUCTION:g})·std(NVTS) on group4_curved.",
           _claim_impc_curved,
           "Impc acts only where NVTS runs near its stability margin (notes item 6). In the "
           "notes' 1-D loop (k_e 1.2e4, T_R 7.5 ms) 93 % of NVTS's variance is a lightly "
           "damped ~68 Hz mode that B = 380 N·s/m damps: there Impc lowers the std by ~36 % "
           "with I_imp = Σ|F_p(i) − F_d| and by ~5 % with a1 as written (10·|window mean − "
           "F_d|, the shipped reading; tests/controller/test_impc_notes.py). The emulated "
           "loop is not at that margin: most of its variance is a broad 2-10 Hz resonance "
           "and the 20 Hz vibration the sensor sees directly, which B(t) in [300, 380] "
           "N·s/m shifts but does not damp (docs/paper.md: sensor filter and integrand "
           "ruled out)."),
    _Claim("nvts_zero_steady_error",
           "NVTS tracks with zero steady-state error (Section 5).",
           f"Every NVTS case of Groups 1-3 has |mean − F_d| ≤ {ZERO_ERROR_BAND_N} N.",
           _claim_nvts_zero_error),
)


def check_claims(metrics: Sequence[CaseMetrics]) -> list[ClaimVerdict]:
    """Every claim of :data:`CLAIMS` checked against ``metrics``."""
    out = []
    for c in CLAIMS:
        verdict, detail = c.check(metrics)
        out.append(ClaimVerdict(c.id, c.claim, c.rule, verdict, detail,
                                c.why_if_disagrees if verdict == "disagrees" else ""))
    return out


def check_targets(metrics: Sequence[CaseMetrics]) -> list[dict[str, Any]]:
    """Issue 7's 'done when': Group 2 mean 10 ± 0.2 N, std ≤ 0.5 N, peak in [13, 18] N;
    Group 3 peak ≤ 12.5 N and mean 10 ± 0.1 N (relative to each case's F_d)."""
    rows: list[dict[str, Any]] = []
    for m in metrics:
        if m.group not in (2, 3):
            continue
        checks: dict[str, bool] = {}
        if m.mean_N is None or m.std_N is None or m.peak_N is None:
            rows.append({"name": m.name, "pass": False, "checks": {"ran": False}})
            continue
        if m.group == 2:
            checks["mean within F_d ± 0.2 N"] = abs(m.mean_N - m.F_d_N) <= 0.2
            checks["std ≤ 0.5 N"] = m.std_N <= 0.5
            checks["peak in [13, 18] N"] = 13.0 <= m.peak_N <= 18.0
        else:
            checks["peak ≤ F_d + 2.5 N"] = m.peak_N <= m.F_d_N + OVERSHOOT_MARGIN_N
            checks["mean within F_d ± 0.1 N"] = abs(m.mean_N - m.F_d_N) <= 0.1
        rows.append({"name": m.name, "pass": all(checks.values()), "checks": checks})
    return rows
