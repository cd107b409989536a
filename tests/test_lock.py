"""The lock (uv.lock) and pyproject.toml say the same thing.

`scripts/setup.sh` runs `uv sync --locked`, which refuses a stale lock; this test says
so without the network, in the test run itself: every requirement of pyproject.toml
(name, extras, specifier, extra marker) is in the lock's record of the project's
requirements, and nothing else is, and every locked package named there is locked.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pyproject_requirements() -> set[tuple[str, str, str, str]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    out: set[tuple[str, str, str, str]] = set()

    def add(req: str, extra: str) -> None:
        m = re.fullmatch(r"\s*([A-Za-z0-9_.-]+)\s*(\[[^\]]*\])?\s*(.*?)\s*", req)
        assert m, f"cannot read requirement {req!r} in pyproject.toml"
        extras = ",".join(sorted(x.strip() for x in (m.group(2) or "[]")[1:-1].split(",") if x))
        spec = ",".join(sorted(s.strip() for s in m.group(3).split(",") if s.strip()))
        out.add((_norm(m.group(1)), extras, spec, extra))

    for req in project["dependencies"]:
        add(req, "")
    for extra, reqs in project.get("optional-dependencies", {}).items():
        for req in reqs:
            add(req, extra)
    return out


def _locked() -> tuple[set[tuple[str, str, str, str]], set[str]]:
    lock = tomllib.loads((ROOT / "uv.lock").read_text())
    names = {_norm(p["name"]) for p in lock["package"]}
    (root,) = [p for p in lock["package"] if p["name"] == "forcehil"]
    out: set[tuple[str, str, str, str]] = set()
    for req in root["metadata"]["requires-dist"]:
        marker = req.get("marker", "")
        m = re.fullmatch(r"extra == '([^']+)'", marker)
        assert marker == "" or m, f"unexpected marker {marker!r} in uv.lock"
        spec = ",".join(sorted(s.strip() for s in req.get("specifier", "").split(",") if s))
        out.add((_norm(req["name"]), ",".join(sorted(req.get("extras", []))), spec,
                 m.group(1) if m else ""))
    return out, names


def test_lock_records_exactly_pyprojects_requirements() -> None:
    wanted = _pyproject_requirements()
    locked, _ = _locked()
    assert wanted - locked == set(), (
        f"in pyproject.toml, not in uv.lock: {sorted(wanted - locked)}; "
        "run `.venv-tools/bin/uv lock` (docs/development.md)")
    assert locked - wanted == set(), (
        f"in uv.lock, not in pyproject.toml: {sorted(locked - wanted)}; "
        "run `.venv-tools/bin/uv lock` (docs/development.md)")


def test_every_requirement_is_locked_to_a_version() -> None:
    _, names = _locked()
    missing = sorted({r[0] for r in _pyproject_requirements()} - names)
    assert missing == [], f"required but not locked: {missing}"


def test_the_project_version_agrees() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lock = tomllib.loads((ROOT / "uv.lock").read_text())
    (root,) = [p for p in lock["package"] if p["name"] == "forcehil"]
    assert root["version"] == project["version"]
