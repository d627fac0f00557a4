"""The floors of the package (docs/design.md), checked by walking every import with ``ast``, the
ones inside functions too: no import cycle between modules, and the lower floors never import the
upper ones."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def _modules() -> dict[str, Path]:
    out = {}
    for path in (SRC / "dualgrasp").rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module ``name`` refers to (a module, or the package holding a name)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str) -> set[str]:
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            names = [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for n in names:
            if n.startswith("dualgrasp"):
                target = _resolve(n)
                if target and target != module:
                    found.add(target)
    return found


GRAPH = {m: _imports(m) for m in MODULES}


def _floor(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "dualgrasp"


def _reaches(src_floor: str, dst_floor: str) -> list[str]:
    return sorted(f"{m} -> {t}" for m, ts in GRAPH.items() for t in ts
                  if _floor(m) == src_floor and _floor(t) == dst_floor)


def test_the_walker_sees_the_imports_it_must():
    assert "dualgrasp.robot.kinematics" in GRAPH["dualgrasp.planning.choose"]
    assert "dualgrasp.robot.description" in GRAPH["dualgrasp.sim.world"]
    assert "dualgrasp.planning.plan" in GRAPH["dualgrasp.plan_directory"]


def test_no_import_cycles():
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert cycles == []


@pytest.mark.parametrize("lower, upper", [
    ("planning", "sim"), ("sim", "planning"),
    ("io", "planning"), ("io", "report"), ("io", "sim"), ("io", "evaluation"),
    ("robot", "planning"), ("robot", "sim"), ("robot", "reasoning"), ("robot", "report"), ("robot", "evaluation"),
    ("geometry", "planning"), ("geometry", "sim"), ("geometry", "robot"), ("geometry", "reasoning"),
    ("grasps", "planning"), ("grasps", "robot"), ("reasoning", "planning"), ("reasoning", "robot"),
    ("report", "evaluation"), ("report", "planning"), ("report", "sim"),
])
def test_lower_floors_do_not_import_upper_ones(lower, upper):
    assert _reaches(lower, upper) == []


def test_the_cli_is_the_top_floor():
    assert sorted(m for m, ts in GRAPH.items() if "dualgrasp.cli" in ts) == []


def test_the_plan_directory_writer_stands_above_planning_io_and_report():
    """Only the shells over the library (the CLI, the benchmark) write plan directories."""
    users = {_floor(m) for m, ts in GRAPH.items() if "dualgrasp.plan_directory" in ts}
    assert users <= {"cli", "evaluation"}, users
