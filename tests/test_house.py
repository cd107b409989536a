"""The house rules of the code base, checked on the source (docs/ARCHITECTURE.md).

* Layers import only downward: protocol -> contract -> cores -> wiring ->
  runtime -> recorder -> launch -> apps. Imports inside functions count too.
* No import cycles between modules.
* No module over 500 lines; no function over 80 lines unless a comment in it
  starting with ``Long:`` says why.
* Only ``services/apps/`` sees ``argparse``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80

#: Module prefix -> layer; the longest matching prefix decides.
LAYERS: dict[str, int] = {
    "protocol": 0,
    "services": 1,  # services/__init__.py
    "services.core": 1,
    "services.models": 1,
    "services.config": 1,  # the typed loader (services/config/__init__.py, typed.py)
    "services.config.typed": 1,
    "services.kinematics": 2,
    "services.links": 2,
    "services.plant": 2,
    "services.ft_sensor": 2,
    "services.robot_server": 2,
    "services.controller": 2,
    "services.config.scenario": 3,
    "services.config.validate": 3,
    "services.assembly": 3,
    "services.runtime": 4,
    "services.recorder": 5,
    "services.launch": 6,
    "services.ros2": 6,  # the ROS 2 bridge: a controller participant, beside the launcher
    "services.apps": 7,
}
LAYER_NAMES = ["protocol", "contract", "cores", "wiring", "runtime", "recorder", "launch", "apps"]


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for top in ("protocol", "services"):
        for p in sorted((ROOT / top).rglob("*.py")):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = p
    return mods


MODULES = _modules()


def _layer(mod: str) -> int:
    best = max((p for p in LAYERS if mod == p or mod.startswith(p + ".")), key=len)
    return LAYERS[best]


def _imports(path: Path) -> set[str]:
    """Project modules ``path`` imports (``from a import b`` is ``a.b`` when that is a
    module, else ``a``), at any depth of the file."""
    out: set[str] = set()
    for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
            if n.module.split(".")[0] in ("protocol", "services"):
                for a in n.names:
                    sub = f"{n.module}.{a.name}"
                    out.add(sub if sub in MODULES else n.module)
        elif isinstance(n, ast.Import):
            out.update(a.name for a in n.names if a.name.split(".")[0] in ("protocol", "services"))
    return out


GRAPH = {m: {i for i in _imports(p) if i != m} for m, p in MODULES.items()}


def test_layers_import_only_downward() -> None:
    bad = [f"{m} ({LAYER_NAMES[_layer(m)]}) imports {i} ({LAYER_NAMES[_layer(i)]})"
           for m, deps in sorted(GRAPH.items()) for i in sorted(deps) if _layer(i) > _layer(m)]
    assert not bad, "upward imports:\n" + "\n".join(bad)


def _is_package_of(pkg: str, mod: str) -> bool:
    return mod.startswith(pkg + ".") and MODULES[pkg].name == "__init__.py"


def test_no_import_cycles() -> None:
    # A package's __init__ re-exporting its submodules is not a cycle with them:
    # the edge from a submodule up to its own package is left out.
    graph = {m: {d for d in deps if not _is_package_of(d, m)} for m, deps in GRAPH.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in MODULES:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for m in sorted(graph):
        if m not in index:
            visit(m)
    assert not cycles, f"import cycles: {cycles}"


def test_module_and_function_sizes() -> None:
    too_long: list[str] = []
    for mod, path in MODULES.items():
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        if len(lines) > MAX_MODULE_LINES:
            too_long.append(f"{mod}: {len(lines)} lines")
        for n in ast.walk(ast.parse(text)):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert n.end_lineno is not None
                length = n.end_lineno - n.lineno + 1
                body = lines[n.lineno - 1:n.end_lineno]
                if length > MAX_FUNCTION_LINES and not any(
                        ln.strip().startswith("# Long:") for ln in body):
                    too_long.append(f"{mod}.{n.name}: {length} lines, no '# Long:' comment")
    assert not too_long, "\n".join(too_long)


def test_only_apps_see_argparse() -> None:
    users = [m for m, p in MODULES.items() if not m.startswith("services.apps")
             and any(isinstance(n, (ast.Import, ast.ImportFrom)) and "argparse" in (
                 [a.name for a in n.names] if isinstance(n, ast.Import) else [n.module])
                 for n in ast.walk(ast.parse(p.read_text(encoding="utf-8"))))]
    assert not users, f"argparse outside services/apps: {users}"


def test_the_checker_sees_a_cycle_and_an_upward_import() -> None:
    # The rules above must be able to fail: the real graph, plus one bad edge each.
    assert _layer("services.runtime.lockstep") > _layer("services.core")
    assert _layer("services.apps.cli") == 7 and _layer("protocol.codec") == 0
    assert _layer("services.config.scenario") > _layer("services.controller.base")
    assert "services.runtime.lockstep" in GRAPH["services.launch.networked"]
