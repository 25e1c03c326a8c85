"""The house as a newcomer sees it: imports point one way (no circle, function-level imports
included), the simulator is imported only by its commands and headpose training, and the
library neither prints nor exits (the click layer does)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "headadapt_cli"
#: modules outside sim/ that may import it: the simulator's commands, the estimator's training
#: and the held-out head family (its depth camera model only)
SIM_USERS = {"headadapt_cli.commands.simulate", "headadapt_cli.commands.demo",
             "headadapt_cli.commands.sample_logs",
             "headadapt_cli.headpose.scenes", "headadapt_cli.headpose.simshape",
             "headadapt_cli.headpose.trainset", "headadapt_cli.headpose.heldout",
             "headadapt_cli.headpose.widen"}


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports anywhere in its text."""
    mods = _modules()

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            names: list[str] = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for n in names:
                target = resolve(n) if n.startswith("headadapt_cli") else None
                if target and target != m and not m.startswith(target + "."):
                    graph[m].add(target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    assert cycles(import_graph()) == []


def test_the_cycle_finder_finds_one():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_only_the_simulators_commands_and_training_import_it():
    bad = sorted((m, t) for m, ts in import_graph().items() for t in ts
                 if t.startswith("headadapt_cli.sim") and not m.startswith("headadapt_cli.sim")
                 and m not in SIM_USERS)
    assert bad == []


def test_the_library_neither_prints_nor_exits():
    found = []
    for name, path in _modules().items():
        if name == "headadapt_cli.cli" or name.startswith("headadapt_cli.commands"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                f = node.func
                if isinstance(f, ast.Name) and f.id == "print" or (
                        isinstance(f, ast.Attribute) and f.attr == "exit"
                        and isinstance(f.value, ast.Name) and f.value.id == "sys"):
                    found.append(f"{name}:{node.lineno}")
    assert found == []
