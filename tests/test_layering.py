"""Imports flow one way, downstream: raw -> perception -> dataset (format, loader, assembly) ->
card (the perception's evaluation) -> the builder -> plugins/pipeline -> metrics/evaluation ->
runs/grid/reports -> commands; and no two modules import each other, directly or round a
cycle.  Lazy (function-level) imports count too."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "t2fpv_bench"

#: Layer of each top-level module or subpackage, or of a module inside one (the longest
#: matching dotted name wins); a module may import only its own layer or lower ones.
LAYERS = {
    **dict.fromkeys(("constants", "errors", "seeds", "atomic", "arrays", "jsonio", "tables",
                     "interp", "batch", "progress"), 0),
    **dict.fromkeys(("raw", "fetch"), 1),
    "perception": 2,
    "dataset": 3,
    "card": 4,
    # the builder writes the card into the manifest; the cache builds on demand
    **dict.fromkeys(("dataset.build", "dataset.cache"), 5),
    **dict.fromkeys(("api", "nn", "registry", "imputers", "correctors", "predictors",
                     "pipeline", "testing"), 6),
    **dict.fromkeys(("metrics", "predictions", "evaluation", "weights"), 7),
    **dict.fromkeys(("training", "runs", "grid", "reports", "leaderboard"), 8),
    **dict.fromkeys(("commands", "cli", "__main__"), 9),
}
#: Deliberate upward imports ((importer, imported) -> reason); none today.
ALLOWED: dict[tuple[str, str], str] = {}


def _module_names() -> dict[str, Path]:
    """Every module of the package by dotted name (``t2fpv_bench.dataset`` for its
    ``__init__``)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = ("t2fpv_bench", *path.relative_to(PACKAGE).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return found


def _layer_key(module: str) -> str | None:
    """The key of :data:`LAYERS` that places ``module`` (a dotted ``t2fpv_bench.`` name)."""
    parts = module.split(".")[1:]
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in LAYERS:
            return ".".join(parts[:n])
    return None


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the package modules it imports (``from m import name`` counts as importing
    ``m.name`` where that is a module, else ``m``); a module importing its own package's
    ``__init__`` for a submodule does not count that ``__init__`` twice."""
    graph = {}
    for name, path in modules.items():
        deps = set()
        for imp in _imports(path):
            if not imp.startswith("t2fpv_bench"):
                continue
            while imp and imp not in modules:
                imp = imp.rpartition(".")[0]
            if imp and imp != name:
                deps.add(imp)
        graph[name] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (``[a, b, ..., a]``), or None.  Importing a parent
    package from its own submodule (``t2fpv_bench.dataset.plan`` -> ``t2fpv_bench.dataset``)
    is an edge like any other."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return [*stack[stack.index(dep):], dep]
            if dep not in state and (found := visit(dep)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_every_module_has_a_layer() -> None:
    unplaced = sorted(m for m in _module_names() if m != "t2fpv_bench" and _layer_key(m) is None)
    assert not unplaced, f"no layer for {unplaced}"


def test_imports_flow_downstream() -> None:
    bad = []
    for name, path in _module_names().items():
        if name == "t2fpv_bench":
            continue
        here = _layer_key(name)
        for module in _imports(path):
            there = _layer_key(module) if module.startswith("t2fpv_bench.") else None
            if there is None or there == here:
                continue
            if LAYERS[there] > LAYERS[here] and (here, there) not in ALLOWED:
                bad.append(f"{path.relative_to(PACKAGE)} imports {module} ({here} is layer "
                           f"{LAYERS[here]}, {there} layer {LAYERS[there]})")
    assert not bad, "\n".join(bad)


def test_no_import_cycles() -> None:
    cycle = find_cycle(import_graph(_module_names()))
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_find_cycle_sees_a_planted_cycle() -> None:
    """The detector itself: a lazy import back from kit to checks closes a cycle."""
    graph = {"a.checks": {"a.subject"}, "a.kit": {"a.checks", "a.subject"}, "a.subject": set()}
    assert find_cycle(graph) is None
    graph["a.checks"].add("a.kit")
    assert find_cycle(graph) == ["a.checks", "a.kit", "a.checks"]
