"""The package's import graph, function-level imports included: no cycle, and evaluation,
export and videos read agents without importing the trainer."""

import ast
import pathlib

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "cspr_gym"


def _graph() -> dict[str, set[str]]:
    graph = {}
    for f in PACKAGE.rglob("*.py"):
        name = ".".join(f.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):  # every import, at any depth
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cspr_gym"):
                deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith("cspr_gym"))
        graph[name] = deps
    return graph


def test_no_import_cycle():
    graph = _graph()
    state, cycles = {}, []

    def visit(u, path):
        state[u] = "open"
        for v in sorted(graph.get(u, ())):
            if v not in graph:
                continue
            if state.get(v) == "open":
                cycles.append(path[path.index(v):] + [v])
            elif v not in state:
                visit(v, path + [v])
        state[u] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, cycles
    assert "cspr_gym.training.train" in graph and len(graph) > 30  # the walk saw the package


def test_evaluation_export_and_videos_import_no_trainer():
    graph = _graph()

    def reach(u, seen=None):
        seen = set() if seen is None else seen
        for v in graph.get(u, ()):
            if v in graph and v not in seen:
                seen.add(v)
                reach(v, seen)
        return seen

    for module in ("cspr_gym.evaluation.evaluate", "cspr_gym.training.export", "cspr_gym.evaluation.video",
                   "cspr_gym.training.agents", "cspr_gym.evaluation.scoreboard"):
        assert "cspr_gym.training.train" not in reach(module), module


def test_the_old_evaluation_paths_still_import_with_a_deprecation_warning():
    """cspr_gym.training.{scoreboard, evaluate, robustness, tuning, video} moved to
    cspr_gym.evaluation; for one release the old names are the new modules, with a warning."""
    import importlib
    import sys
    import warnings

    for name in ("scoreboard", "evaluate", "robustness", "tuning", "video"):
        sys.modules.pop(f"cspr_gym.training.{name}", None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            old = importlib.import_module(f"cspr_gym.training.{name}")
        assert old is importlib.import_module(f"cspr_gym.evaluation.{name}")
        assert any(issubclass(w.category, DeprecationWarning) and f"cspr_gym.evaluation.{name}" in str(w.message)
                   for w in caught), name
