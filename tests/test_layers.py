"""The layers as DESIGN.md draws them: the core imports no Prefect, DVC, tasks or flows, and
its modules import one another without a cycle."""

from __future__ import annotations

from pathlib import Path

from tasks.caching import imported_modules

ROOT = Path(__file__).resolve().parents[1]
CORE = sorted((ROOT / "damwatch").rglob("*.py"))
FORBIDDEN = ("prefect", "dvc", "tasks", "flows", "cli")


def _name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _graph() -> dict[str, set[str]]:
    modules = {_name(p): p for p in CORE}
    return {name: imported_modules(path, name) & modules.keys() - {name} for name, path in modules.items()}


def test_the_core_imports_no_orchestration() -> None:
    for path in CORE:
        bad = {m for m in imported_modules(path, _name(path)) if m.split(".")[0] in FORBIDDEN}
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_the_core_import_graph_is_acyclic() -> None:
    graph = _graph()
    assert len(graph) > 40  # the walk sees the core
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = [*path[path.index(nxt) :], nxt]
                raise AssertionError("import cycle: " + " → ".join(cycle))
            if nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
