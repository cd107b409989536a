"""The claim checks on synthetic metrics: each can agree, and each can fail."""

from __future__ import annotations

import dataclasses
from typing import Any

from services.apps.paper import CaseMetrics, check_claims, check_targets


def _m(name: str, group: int, case: str, controller: str, mean: float, std: float,
       peak: float, *, k_e: float = 5e3, peak_t: float = 8.0, mx: float | None = None
       ) -> CaseMetrics:
    return CaseMetrics(name=name, group=group, case=case, controller=controller, k_e_N_per_m=k_e,
                       F_d_N=10.0, steady_from_s=60.0 if group == 1 else 40.0,
                       duration_s=90.0 if group == 1 else 60.0, mean_N=mean, std_N=std,
                       max_N=mx if mx is not None else mean + 3 * std, peak_N=peak,
                       peak_time_s=peak_t, kp=0.4 if controller in ("vts", "nvts") else None)


def _papers_world() -> list[CaseMetrics]:
    """Metrics shaped like the paper says: every claim holds."""
    out: list[CaseMetrics] = []
    for case, k, ese_std in (("a", 1e3, 0.2), ("b", 3e3, 0.4), ("c", 8e3, 0.9)):
        out += [_m(f"g1{case}ese", 1, case, "ese", 9.6, ese_std, 12.0, k_e=k),
                _m(f"g1{case}vts", 1, case, "vts", 11.5, 0.6, 14.0, k_e=k),
                _m(f"g1{case}nvts", 1, case, "nvts", 10.01, 0.15, 15.0, k_e=k)]
    out += [_m(f"g2{c}", 2, c, "nvts", 10.05, 0.3, 15.0) for c in "abc"]
    out += [_m(f"g3{c}", 3, c, "nvts", 9.99, 0.4, 11.5, peak_t=50.0) for c in "abc"]
    out += [_m("g4cn", 4, "c", "nvts", 9.7, 1.9, 15.3),
            _m("g4ci", 4, "c", "nvts_impc", 9.7, 1.4, 13.9)]
    return out


def _verdicts(ms: list[CaseMetrics]) -> dict[str, str]:
    return {v.id: v.verdict for v in check_claims(ms)}


_FIELDS = {"mean": "mean_N", "std": "std_N", "peak": "peak_N", "peak_time_s": "peak_time_s"}


def _replace(ms: list[CaseMetrics], name: str, **kw: float) -> list[CaseMetrics]:
    changes: dict[str, Any] = {_FIELDS[k]: v for k, v in kw.items()}
    return [dataclasses.replace(m, **changes) if m.name == name else m for m in ms]


def test_all_claims_agree_in_the_papers_world() -> None:
    v = _verdicts(_papers_world())
    assert set(v.values()) == {"agrees"}, v


def test_nothing_run_is_not_run() -> None:
    assert set(_verdicts([]).values()) == {"not run"}


def test_nvts_not_most_accurate() -> None:
    ms = _replace(_papers_world(), "g1bese", mean=10.0, std=0.1)
    assert _verdicts(ms)["nvts_most_accurate_group1"] == "disagrees"


def test_vts_below_fd_keeps_a_static_error_but_is_not_above() -> None:
    ms = _papers_world()
    for c in "abc":
        ms = _replace(ms, f"g1{c}vts", mean=2.86)
    v = check_claims(ms)
    by = {x.id: x for x in v}
    assert by["vts_static_error"].verdict == "agrees"
    assert by["vts_above_fd"].verdict == "disagrees"
    assert "2.86" in by["vts_above_fd"].detail  # F_d·kp/(1+kp) is reported beside ours
    assert by["vts_above_fd"].why


def test_vts_without_static_error() -> None:
    ms = _replace(_papers_world(), "g1avts", mean=10.2)
    assert _verdicts(ms)["vts_static_error"] == "disagrees"


def test_ese_fluctuation_must_rise_with_stiffness() -> None:
    ms = _replace(_papers_world(), "g1cese", std=0.3)
    assert _verdicts(ms)["ese_fluctuates_with_stiffness"] == "disagrees"


def test_group2_without_overshoot_or_with_a_late_peak() -> None:
    assert _verdicts(_replace(_papers_world(), "g2b", peak=12.2))["ur5_overshoot_at_contact"] \
        == "disagrees"
    assert _verdicts(_replace(_papers_world(), "g2a", peak_time_s=45.0))[
        "ur5_overshoot_at_contact"] == "disagrees"


def test_group3_overshoot() -> None:
    ms = _replace(_papers_world(), "g3c", peak=12.6)
    assert _verdicts(ms)["no_overshoot_xmate"] == "disagrees"


def test_impc_must_lower_std_by_ten_percent() -> None:
    ms = _replace(_papers_world(), "g4ci", std=1.8)  # -5 %: not enough
    assert _verdicts(ms)["impc_lowers_std_curved"] == "disagrees"


def test_nvts_steady_error() -> None:
    ms = _replace(_papers_world(), "g2c", mean=9.75)
    assert _verdicts(ms)["nvts_zero_steady_error"] == "disagrees"


def test_targets() -> None:
    ms = _papers_world()
    assert all(t["pass"] for t in check_targets(ms))
    bad = {t["name"]: t for t in check_targets(_replace(ms, "g2a", peak=18.5))}
    assert not bad["g2a"]["pass"]
    assert bad["g2a"]["checks"]["peak in [13, 18] N"] is False
    bad3 = {t["name"]: t for t in check_targets(_replace(ms, "g3a", mean=9.85))}
    assert not bad3["g3a"]["pass"]


def test_cases_are_reported_in_the_papers_order() -> None:
    """(a) flat, (b) slope, (c) curved, laws ESE, VTS, NVTS, NVTS+Impc; not by file name."""
    from services.apps.paper import _paper_order

    ms = [_m("group3_curved", 3, "c", "nvts", 10, 0.3, 11), _m("group3_flat", 3, "a", "nvts", 10,
          0.3, 11), _m("group3_slope", 3, "b", "nvts", 10, 0.3, 11),
          _m("group4_flat_impc", 4, "a", "nvts_impc", 10, 0.3, 11),
          _m("group4_flat_nvts", 4, "a", "nvts", 10, 0.3, 11),
          _m("group1_sponge_vts", 1, "a", "vts", 3, 0.2, 3),
          _m("group1_sponge_ese", 1, "a", "ese", 10, 0.2, 3)]
    assert [m.name for m in sorted(ms, key=_paper_order)] == [
        "group1_sponge_ese", "group1_sponge_vts", "group3_flat", "group3_slope",
        "group3_curved", "group4_flat_nvts", "group4_flat_impc"]


def test_a_case_that_stopped_early_says_so_in_the_table() -> None:
    from services.apps.paper import PaperRun, render_markdown
    stopped = dataclasses.replace(
        _m("g1aese", 1, "a", "ese", 0.0, 0.0, 31.34, peak_t=31.3),
        mean_N=None, std_N=None, max_N=None, stopped_early_at_s=31.301,
        stopped_early_why="peak")
    full = _m("g1anvts", 1, "a", "nvts", 9.91, 0.78, 16.86)
    md = render_markdown(PaperRun(cases=[stopped, full], claims=[], targets=[], figures=[],
                                  wall_s=1.0, runtime="inprocess", jobs=1, command="x"))
    row = next(ln for ln in md.splitlines() if ln.startswith("| g1aese "))
    assert "unstable (peak > 3 F_d): the run ended at 31.30 s" in row
    assert "31.34 (31.3 s)" in row
    assert "unstable" not in next(ln for ln in md.splitlines() if ln.startswith("| g1anvts "))
