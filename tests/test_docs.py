"""The README says what the code does: its env keyword table is the env's signature."""

import inspect
import pathlib
import re

from cspr_gym.envs.tracking import CsprTrackingEnv

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _cell_value(text: str):
    text = text.strip().strip("`")
    if text in ("None", "True", "False"):
        return {"None": None, "True": True, "False": False}[text]
    if text.startswith('"'):
        return text.strip('"')
    return float(text)


def test_readme_keyword_table_is_the_env_signature():
    table = README.split("**Keywords**", 1)[1].split("\n\n", 2)[1]
    documented = {}
    for row in table.splitlines()[2:]:
        names_cell, defaults_cell = row.split(" | ")[0:2]
        names = re.findall(r"`(\w+)`", names_cell)
        defaults = [d for d in re.split(r",\s*", defaults_cell.strip())]
        if len(defaults) == 1:
            defaults *= len(names)
        assert len(defaults) == len(names), row
        documented.update(zip(names, defaults))
    params = {k: p.default for k, p in inspect.signature(CsprTrackingEnv.__init__).parameters.items() if k != "self"}
    assert set(documented) == set(params)
    for name, cell in documented.items():
        if name == "trajectory":  # "family of the id": each registered id sets its own
            assert cell.startswith("family of the id")
            continue
        assert _cell_value(cell) == params[name], name


def test_readme_onnx_example_runs(tmp_path, monkeypatch):
    """The README's ONNX example, as printed there, on a policy exported by cspr export-policy."""
    import pytest

    pytest.importorskip("onnxruntime")
    from cspr_gym.cli import main

    assert main(["export-policy", "agents/ellipse", "--out", str(tmp_path / "policy.onnx")]) == 0
    code = README.split("A controller needs numpy and\nonnxruntime alone:\n\n```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README example", "exec"), {})


def test_every_public_function_and_class_has_a_docstring():
    import ast

    missing = []
    for path in sorted((ROOT / "cspr_gym").rglob("*.py")):
        def walk(nodes, prefix="", path=path):
            for node in nodes:
                if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
                    if not ast.get_docstring(node):
                        missing.append(f"{path.relative_to(ROOT)}:{node.lineno} {prefix}{node.name}")
                    if isinstance(node, ast.ClassDef):
                        walk(node.body, f"{node.name}.")
        walk(ast.parse(path.read_text()).body)
    assert not missing, missing
