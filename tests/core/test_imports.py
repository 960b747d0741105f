"""The package's import structure: no import cycle anywhere (function-level imports included), each
artifact of ``decovln.pipeline.graph`` imports only the artifacts upstream of it, and core, the
pipeline and deployment depend one way."""

from __future__ import annotations

import ast
from pathlib import Path

import decovln

ROOT = Path(decovln.__file__).parent
# The artifact graph, upstream first (decovln/pipeline/graph/__init__.py); ``selection`` is part of sft's.
GRAPH_ORDER = ("episodes", "encoder", "rollouts", "demos", "selection", "sft", "vlqa", "correction", "ecf", "policy", "eval")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """``module -> the decovln modules it imports`` (anywhere in the file)."""
    modules = {module_name(p): p for p in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                targets = [base, *(f"{base}.{a.name}" for a in node.names)]
            else:
                continue
            graph[name].update(t for t in targets if t in modules and t != name)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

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
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle():
    assert cycles(import_graph()) == []


def test_the_cycle_finder_finds_one():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_each_artifact_imports_only_upstream_artifacts():
    graph = import_graph()
    prefix = "decovln.pipeline.graph."
    assert {m[len(prefix):] for m in graph if m.startswith(prefix)} == set(GRAPH_ORDER)
    for i, name in enumerate(GRAPH_ORDER):
        imported = {m[len(prefix):] for m in graph[prefix + name] if m.startswith(prefix)}
        assert imported <= set(GRAPH_ORDER[:i]), f"graph.{name} imports downstream {imported - set(GRAPH_ORDER[:i])}"


def test_the_graph_and_the_framework_never_import_stages_or_plugins_by_name():
    graph = import_graph()
    for name, imported in graph.items():
        if name.startswith(("decovln.core.", "decovln.pipeline.")) and not name.startswith("decovln.pipeline.stages"):
            stages_or_plugins = ("decovln.pipeline.stages", "decovln.serve.stages", "decovln.plugins")
            bad = {m for m in imported if m.startswith(stages_or_plugins)}
            assert not bad, f"{name} imports {bad}"


def test_core_pipeline_and_deployment_depend_one_way():
    """core ◄── pipeline ◄── serve ◄── decovln.run: core imports neither the pipeline nor deployment (nor
    a plugin), and the pipeline never imports deployment (``decovln.run`` registers the stages of both)."""
    graph = import_graph()
    forbidden = {"decovln.core": ("decovln.pipeline", "decovln.serve", "decovln.plugins", "decovln.run"),
                 "decovln.pipeline": ("decovln.serve", "decovln.run")}
    for name, imported in graph.items():
        for layer, above in forbidden.items():
            if name == layer or name.startswith(layer + "."):
                bad = {m for m in imported if m.startswith(above)}
                assert not bad, f"{name} imports {bad}"


def test_no_module_of_core_or_the_pipeline_only_forwards():
    """Each concept has one home: no module of core or the pipeline is only imports (a re-export)."""
    for path in sorted((ROOT / "core").rglob("*.py")) + sorted((ROOT / "pipeline").rglob("*.py")):
        body = [n for n in ast.parse(path.read_text()).body
                if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))
                and not (isinstance(n, ast.ImportFrom) and n.module == "__future__")
                and not (isinstance(n, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in n.targets))]
        assert not body or not all(isinstance(n, (ast.Import, ast.ImportFrom)) for n in body), \
            f"{path.relative_to(ROOT.parent)} only forwards what other modules define"
