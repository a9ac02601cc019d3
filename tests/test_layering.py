"""Imports flow one way, downstream: raw -> perception -> dataset -> plugins/pipeline ->
metrics/evaluation -> runs -> commands.  Lazy (function-level) imports count too."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "t2fpv_bench"

#: Layer of each top-level module or subpackage; a module may import only its own layer or
#: lower ones.
LAYERS = {
    **dict.fromkeys(("constants", "errors", "seeds", "atomic", "arrays", "jsonio", "tables",
                     "interp", "batch"), 0),
    **dict.fromkeys(("raw", "fetch"), 1),
    "perception": 2,
    "dataset": 3,
    **dict.fromkeys(("api", "nn", "registry", "imputers", "correctors", "predictors",
                     "pipeline", "testing"), 4),
    **dict.fromkeys(("metrics", "predictions", "evaluation"), 5),
    **dict.fromkeys(("training", "runs", "grid", "reports", "leaderboard", "ablation"), 6),
    **dict.fromkeys(("commands", "cli", "__main__"), 7),
}
#: Deliberate upward imports ((importer, imported) -> reason); none today.
ALLOWED: dict[tuple[str, str], str] = {}


def _top(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "t2fpv_bench" and len(parts) > 1 else None


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return found


def test_every_module_has_a_layer() -> None:
    tops = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
            if (p.suffix == ".py" or (p / "__init__.py").exists()) and p.name != "__init__.py"}
    assert tops <= set(LAYERS), f"no layer for {sorted(tops - set(LAYERS))}"


def test_imports_flow_downstream() -> None:
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        here = rel.parts[0].removesuffix(".py")
        if here == "__init__":
            continue
        for module in _imports(path):
            top = _top(module)
            if top is None or top not in LAYERS or top == here:
                continue
            if LAYERS[top] > LAYERS[here] and (here, top) not in ALLOWED:
                bad.append(f"{rel} imports {module} ({here} is layer {LAYERS[here]}, "
                           f"{top} layer {LAYERS[top]})")
    assert not bad, "\n".join(bad)
