"""Every paper case file loads, validates and says what the paper's Section 4 says."""

from __future__ import annotations

import pytest

from services.apps.paper import paper_scenarios
from services.config.scenario import PaperReference, load_scenario

GROUP1 = [f"group1_{m}_{c}" for m in ("sponge", "foam", "leather") for c in ("ese", "vts", "nvts")]
GROUP23 = [f"group{g}_{s}" for g in (2, 3) for s in ("flat", "slope", "curved")]
GROUP4 = [f"group4_{s}_{c}" for s in ("flat", "slope", "curved") for c in ("nvts", "impc")]
ALL = GROUP1 + GROUP23 + GROUP4


def test_the_case_list_is_the_papers() -> None:
    assert paper_scenarios() == sorted(ALL)


def test_only_rejects_unknown_names() -> None:
    assert paper_scenarios(["group2_flat"]) == ["group2_flat"]
    with pytest.raises(ValueError, match="not a paper case"):
        paper_scenarios(["group2_flta"])


@pytest.mark.parametrize("name", ALL)
def test_case_validates(name: str) -> None:
    s = load_scenario(name)
    ref = s.reference
    assert ref is not None
    group = int(name[5])
    assert ref.group == group
    assert s.desired_force_N == 10.0
    assert s.plant == "pybullet"
    robot = "ur5" if group <= 2 else "xmate7pro"
    assert s.robot.model == robot
    assert s.robot.sensor.period_ms == (50.0 if group <= 2 else 4.0)
    assert s.steady_from_s == (60.0 if group == 1 else 40.0)
    assert s.duration_s >= s.steady_from_s + 15.0
    assert s.disturbance.enabled == (group == 4)
    law = {"ese": "ese", "vts": "vts", "nvts": "nvts", "impc": "nvts_impc"}
    expect = law[name.rsplit("_", 1)[1]] if group in (1, 4) else "nvts"
    assert s.controller.type == expect
    if group == 1:
        # Table 3 is missing from the text: Group 1 has claims, no numbers.
        assert ref.mean_N is None and ref.std_N is None and ref.max_N is None
        assert ref.claims
    else:
        assert ref.mean_N is not None and ref.std_N is not None and ref.max_N is not None


def test_scan_speeds_are_the_papers() -> None:
    # Speeds; the slopes are scanned downhill (-x; Groups 3-4 keep Group 2's settings,
    # docs/paper.md), the others along +x.
    v = {n: load_scenario(n).motion.tangential_velocity_m_s[0] for n in GROUP23 + GROUP4}
    assert all((v[n] < 0.0) == ("slope" in n) for n in v)
    v = {n: abs(x) for n, x in v.items()}
    assert v["group2_flat"] == v["group2_slope"] == 0.005
    assert v["group2_curved"] == 0.002
    assert all(v[n] == 0.0065 for n in v if not n.startswith("group2"))


def test_group1_stiffness_rises_with_the_material() -> None:
    k = [load_scenario(f"group1_{m}_nvts").environment.material.k_e_N_per_m
         for m in ("sponge", "foam", "leather")]
    assert k[0] < k[1] < k[2]


def test_published_numbers() -> None:
    got: dict[str, PaperReference] = {}
    for n in GROUP23 + GROUP4:
        ref = load_scenario(n).reference
        assert ref is not None
        got[n] = ref
    assert (got["group2_flat"].mean_N, got["group2_flat"].std_N, got["group2_flat"].max_N) == (
        10.04, 0.25, 15.93)
    assert got["group3_slope"].max_N == 11.30
    assert (got["group4_curved_nvts"].std_N, got["group4_curved_impc"].std_N) == (1.90, 1.37)


def test_the_1khz_cases_are_started_first() -> None:
    """The pool gets the costly Xmate7Pro cases (1 kHz robot server) before the UR5 ones."""
    from services.apps.paper import expected_cost

    names = paper_scenarios()
    by_cost = sorted(names, key=lambda n: -expected_cost(load_scenario(n)))
    xmate = [n for n in names if n.startswith(("group3", "group4"))]
    assert len(xmate) == 9 and set(by_cost[:9]) == set(xmate)
