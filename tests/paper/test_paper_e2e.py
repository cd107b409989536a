"""``forcehil paper --only A --only B`` end to end, short: paper.md, paper.json, figures."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pytest

from services.apps.paper import paper_command


def test_two_cases_short(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "paper"
    args = argparse.Namespace(runtime="inprocess", jobs=2, out=str(out),
                              only=["group2_flat", "group1_sponge_nvts"], duration=2.0)
    assert paper_command(args) == 0
    # Progress on stderr, not a TTY here: the plan, then one line per finished case.
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("forcehil paper: 2 cases, 2 at a time")
    runs = [ln for ln in err if ln.startswith("[")]
    assert len(runs) == 2, err
    assert re.match(r"\[1/2\] group\S+: mean [-\d.]+ N, std [\d.]+ N, [\d.]+ s, ETA \d+ s$",
                    runs[0]), runs[0]
    assert re.match(r"\[2/2\] group\S+: mean [-\d.]+ N, std [\d.]+ N, [\d.]+ s$", runs[1])
    report = json.loads((out / "paper.json").read_text())
    names = [c["name"] for c in report["cases"]]
    assert names == ["group1_sponge_nvts", "group2_flat"]
    for c in report["cases"]:
        assert c["error"] is None
        assert c["mean_N"] is not None and c["peak_N"] is not None
    g2 = report["cases"][1]
    assert g2["paper_mean_N"] == 10.04
    assert g2["diff"]["mean_N"] == g2["mean_N"] - 10.04
    assert {v["id"] for v in report["claims"]} >= {"ur5_overshoot_at_contact",
                                                  "impc_lowers_std_curved"}
    verdicts = {v["id"]: v["verdict"] for v in report["claims"]}
    assert verdicts["impc_lowers_std_curved"] == "not run"
    assert report["wall_s"] > 0
    md = (out / "paper.md").read_text()
    assert "group2_flat" in md and "10.04" in md and "wall time" in md
    assert (out / "group1.png").stat().st_size > 0 and (out / "group2.png").stat().st_size > 0
