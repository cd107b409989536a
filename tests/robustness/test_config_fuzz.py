"""Broken scenario files: one clear ConfigError naming file and field, never a traceback."""

from __future__ import annotations

import contextlib
import io
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.apps.cli import main
from services.config.validate import validate_file

REPO = Path(__file__).resolve().parents[2]
SCEN = sorted((REPO / "configs/scenarios").glob("*.yaml"))
BAD_VALUES: list[Any] = ["x", -1, 0, 1e308, -1e308, float("nan"), None, True, [], {}, [1, "a"],
                         {"k": 1}, "1.0.0", 10**30, ".inf"]


def _paths(d: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def broken(draw: st.DrawFn) -> tuple[str, str]:
    src = draw(st.sampled_from(SCEN))
    text = src.read_text()
    op = draw(st.sampled_from(["value", "unknown", "delete", "yaml", "toplevel"]))
    if op == "yaml":
        cut = draw(st.integers(0, len(text)))
        junk = draw(st.sampled_from([": : :", "\t- [", "{", "'", "a: *x", "? ? ?", "]\n"]))
        return op, text[:cut] + junk + text[cut:]
    data = yaml.safe_load(text)
    if op == "toplevel":
        return op, yaml.safe_dump(draw(st.sampled_from([[1, 2], "scenario", 3, None])))
    paths = _paths(data)
    path = draw(st.sampled_from(paths))
    parent: Any = data
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    if op == "value":
        parent[last] = draw(st.sampled_from(BAD_VALUES))
    elif op == "unknown":
        target = parent[last] if isinstance(parent[last], dict) else parent
        if isinstance(target, dict):
            target[draw(st.sampled_from(["bogus", "Robot", "duration", "sede"]))] = 1
        else:
            parent[last] = {"bogus": 1}
    else:
        if isinstance(parent, dict):
            del parent[last]
        else:
            parent.pop(last)
    return op, yaml.safe_dump(data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True)
@given(broken())
def test_broken_scenarios_give_one_clear_error(case: tuple[str, str]) -> None:
    op, text = case
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "broken_case.yaml"
        f.write_text(text)
        err, out = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                rc = main(["validate", str(f)])
            except SystemExit as exc:  # argparse only; never expected here
                raise AssertionError(f"SystemExit {exc.code}") from None
        # either the mutation happened to keep a valid file, or exit 2 with one message
        if rc == 0:
            validate_file(str(f))  # really valid
            return
        msg = err.getvalue()
        assert rc == 2, (op, rc, msg)
        assert "Traceback" not in msg
        lines = msg.strip().splitlines()
        assert len(lines) == 1, msg
        assert lines[0].startswith("forcehil: error: ")
        # names the file (the broken one, or the referenced part file it broke)
        assert "broken_case.yaml" in lines[0] or "configs/" in lines[0] or "--set" in lines[0], msg


def test_cli_validate_subprocess_exit_2_single_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    text, n = re.subn(r"(?m)^duration_s: .*$", "duration_s: sixty",
                      (REPO / "configs/scenarios/default.yaml").read_text())
    assert n == 1
    f.write_text(text)
    r = subprocess.run([sys.executable, "-m", "services.apps.cli", "validate", str(f)],
                       capture_output=True, text=True, cwd=REPO, env=dict(os.environ), timeout=60)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "bad.yaml" in r.stderr and "duration_s" in r.stderr
