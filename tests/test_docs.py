"""The docs say what the code does: the env keyword table of docs/environment.md and the env's
docstring are made from its keyword list and match its signature; the README's and the pages' examples run."""

import inspect
import pathlib

import pytest

from cspr_gym.envs.keywords import keyword_entries, markdown_table, readme_block
from cspr_gym.envs.tracking import CsprTrackingEnv

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
ENVIRONMENT = (ROOT / "docs" / "environment.md").read_text()
DEPLOYMENT = (ROOT / "docs" / "deployment.md").read_text()


def _value(text: str):
    if text in ("None", "True", "False"):
        return {"None": None, "True": True, "False": False}[text]
    if text.startswith('"'):
        return text.strip('"')
    return float(text)


def test_the_docstrings_keyword_list_is_the_env_signature():
    """Every keyword of the signature, and only those, in CsprTrackingEnv's docstring, each with
    its real default."""
    documented = {n: d for names, defaults, _ in keyword_entries() for n, d in zip(names, defaults)}
    params = {k: p.default for k, p in inspect.signature(CsprTrackingEnv.__init__).parameters.items() if k != "self"}
    assert sorted(documented) == sorted(params)
    for name, text in documented.items():
        if name == "trajectory":  # each registered id sets its own family
            assert text == "family of the id"
            continue
        assert _value(text) == params[name], name


def test_the_keyword_readers_agree_with_the_signature():
    """defaults(), settable_keywords() and noise_keywords(), which config loading, sweeps, evaluate
    and robustness ask instead of the signature, give the signature's own names and defaults."""
    from cspr_gym.envs.keywords import NOT_SETTABLE, defaults, noise_keywords, settable_keywords

    params = {k: p.default for k, p in inspect.signature(CsprTrackingEnv.__init__).parameters.items() if k != "self"}
    d = defaults()
    assert sorted(d) == sorted(params) and d.pop("trajectory") is None
    assert all(d[k] == params[k] for k in d), [k for k in d if d[k] != params[k]]
    assert settable_keywords() == set(params) - set(NOT_SETTABLE)
    assert set(noise_keywords()) == {k for k in params if "noise" in k}


def test_readme_keyword_table_is_made_from_the_docstring():
    assert readme_block(ENVIRONMENT) == markdown_table()


def test_the_docstring_check_and_table_come_from_one_list():
    """The docstring's list reads back as KEYWORDS; every keyword has an entry (and a check, or
    a note that it is checked where used), and a bad value of each checked one is refused by
    name before the env is built."""
    from cspr_gym.envs.keywords import KEYWORDS

    assert keyword_entries(CsprTrackingEnv.__doc__) == keyword_entries()
    assert all(kw.allowed and kw.meaning for kw in KEYWORDS)
    for kw in KEYWORDS:
        checks = kw.checks * len(kw.names) if len(kw.checks) == 1 else kw.checks
        for name, check in zip(kw.names, checks):
            if check is None or name == "trajectory":
                continue
            with pytest.raises(ValueError, match=name):
                CsprTrackingEnv(**{name: object()})


def test_the_table_is_written_between_the_markers(tmp_path):
    """--write fills the README's block (also an empty one) and keeps the rest; a file without
    the markers is refused by name, unchanged."""
    from cspr_gym.envs.keywords import BEGIN, END, main

    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\n{BEGIN}\n{END}\n\nafter\n")
    assert main(["--write", str(readme)]) == 0
    assert readme.read_text() == f"# title\n\n{BEGIN}\n{markdown_table()}\n{END}\n\nafter\n"
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    with pytest.raises(ValueError, match="the README has no keyword-table markers"):
        main(["--write", str(bare)])
    assert bare.read_text() == "no markers\n"


def test_a_keyword_entry_out_of_form_is_refused():
    with pytest.raises(ValueError, match="keyword entry not of the form"):
        keyword_entries("    Keywords:\n      kp 150: the gain\n")
    with pytest.raises(ValueError, match="has 1 defaults for 2 names|has 3 defaults for 2 names"):
        keyword_entries("      kp, kd [1, 2, 3]: gains\n")


def test_readme_onnx_example_runs(tmp_path, monkeypatch):
    """The README's ONNX example, as printed there, on a policy exported by cspr export-policy."""
    import pytest

    pytest.importorskip("onnxruntime")
    from cspr_gym.cli import main

    assert main(["export-policy", "agents/ellipse", "--out", str(tmp_path / "policy.onnx")]) == 0
    code = DEPLOYMENT.split("A controller needs numpy and\nonnxruntime alone:\n\n```python\n", 1)[1].split("```", 1)[0]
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


def test_the_readmes_ten_line_example_runs(capsys):
    """The README's example, as printed there: an episode of the task-space PI alone."""
    code = README.split("## In ten lines\n\n```python\n", 1)[1].split("```", 1)[0]
    assert len(code.strip().splitlines()) <= 12
    exec(compile(code, "README example", "exec"), {})
    reason, error = capsys.readouterr().out.split()
    assert reason == "None" and 0 < float(error) < 50  # truncated at the end, not terminated


def test_every_page_the_readme_links_exists():
    import re

    for link in re.findall(r"\]\(((?:docs|models)/[^)#]+)\)", README):
        assert (ROOT / link).is_file(), link
    for page in (ROOT / "docs").glob("*.md"):
        for link in re.findall(r"\]\(([^)#:]+)\)", page.read_text()):
            assert (page.parent / link).exists(), f"{page.name}: {link}"


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    import re

    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_every_section_the_readme_and_the_docs_link_exists():
    """A link to a page's section (page.md#anchor, or #anchor on the same page) names a heading
    the page has: a renamed heading breaks no link unnoticed."""
    import re

    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target, anchor in re.findall(r"\]\(([^)#\s]*)#([^)\s]+)\)", page.read_text()):
            dest = page.parent / target if target else page
            assert dest.is_file(), f"{page.name}: {target}"
            headings = {_slug(h) for h in re.findall(r"^#+ (.+)$", dest.read_text(), re.M)}
            assert anchor in headings, f"{page.name}: {target}#{anchor} names no heading of {dest.name}"


def test_a_keyword_added_in_process_reaches_every_reader(monkeypatch):
    """The recipe above: an entry of KEYWORDS (and the env's parameter, and its use). With a dummy
    entry registered in-process, the keyword table, the docstring's list, the check, the readers
    of config loading, --set and sweeps, and the defaults all have it, and nothing else changes."""
    import cspr_gym.envs.keywords as keywords
    from cspr_gym.envs.keywords import (
        Keyword,
        check_keywords,
        check_settable,
        defaults,
        keyword_docstring,
        settable_keywords,
    )
    from cspr_gym.training.sweep_grid import resolve_key

    entry = Keyword(("dummy_gain",), ("1.5",), "a number >= 0", "a test's dummy gain",
                    (lambda k, v: keywords.check_range(k, v, low=0.0),))
    monkeypatch.setattr(keywords, "KEYWORDS", keywords.KEYWORDS + (entry,))
    assert "| `dummy_gain` | 1.5 | a number >= 0 | a test's dummy gain |" in markdown_table().splitlines()
    assert "dummy_gain [1.5]: a test's dummy gain" in keyword_docstring()
    assert defaults()["dummy_gain"] == 1.5 and "dummy_gain" in settable_keywords()
    check_settable({"dummy_gain": 2.0})
    assert resolve_key("dummy_gain", "cspr_gym/Ellipse-v0") == ("cspr_gym/Ellipse-v0", "env_kwargs", "dummy_gain")
    values = {**defaults(), "trajectory": "ellipse", "dummy_gain": -1.0}
    with pytest.raises(ValueError, match=r"dummy_gain must be in \[0, inf\); got -1"):
        check_keywords(values)
