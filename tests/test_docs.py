"""The documentation: it states the project's targets in its own words."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_docs_state_targets_in_their_own_words_not_by_pointing_at_an_issue():
    pattern = re.compile(r"\(issue\)|of the issue\b|the issue's", re.IGNORECASE)
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("**/*.md"))]:
        for number, line in enumerate(page.read_text().splitlines(), 1):
            assert not pattern.search(line), f"{page.relative_to(ROOT)}:{number}: {line}"


def _resolves(dotted: str) -> bool:
    import importlib

    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for name in parts[cut:]:
                obj = getattr(obj, name)
        except AttributeError:
            return False
        return True
    return False


def test_every_cmffc_name_the_docs_show_exists():
    import warnings

    pattern = re.compile(r"`(cmffc(?:\.[A-Za-z_][A-Za-z0-9_]*)+)")
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    missing = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # an old path shown on purpose
        for page in pages:
            for dotted in set(pattern.findall(page.read_text())):
                if not _resolves(dotted.rstrip(".")):
                    missing.append(f"{page.name}: {dotted}")
    assert missing == []


def test_every_import_the_docs_show_works():
    import importlib
    import warnings

    pattern = re.compile(r"^\s*from (cmffc[\w.]*) import ([\w, ]+)$", re.MULTILINE)
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        for page in pages:
            for module, names in pattern.findall(page.read_text()):
                imported = importlib.import_module(module)
                for name in (n.strip() for n in names.split(",")):
                    # a submodule is an attribute only once imported: the order of the
                    # tests (and xdist's split of them) must not decide
                    found = hasattr(imported, name) or _is_submodule(module, name)
                    assert found, f"{page.name}: from {module} import {name}"


def _is_submodule(module: str, name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(f"{module}.{name}") is not None


def _docstrings():
    import ast

    for path in sorted((ROOT / "src" / "cmffc").rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
                doc = ast.get_docstring(node, clean=False)
                if doc:
                    yield path, getattr(node, "lineno", 1), doc


def test_no_docstring_puts_a_bracket_right_after_a_bracket():
    # "[m/s] [N]" and "[m/s][N]" are Markdown reference links to mkdocs-autorefs: the API
    # pages would show a broken link (and `mkdocs build --strict` fails) instead of two units.
    # Inline code (``…`` or `…`) is left alone: a command line there may show "[--quick] [-n N]".
    code = re.compile(r"``.*?``|`[^`\n]*`", re.DOTALL)
    adjacent = re.compile(r"\][ \t]*\[")
    found = []
    for path, line, doc in _docstrings():
        for match in adjacent.finditer(code.sub("", doc)):
            start = max(0, match.start() - 30)
            found.append(
                f"{path.relative_to(ROOT)}:{line}: …{code.sub('', doc)[start : match.end() + 10]}…"
            )
    assert found == [], "\n".join(found)


def test_the_bracket_check_sees_units_side_by_side_and_leaves_code_alone():
    code = re.compile(r"``.*?``|`[^`\n]*`", re.DOTALL)
    adjacent = re.compile(r"\][ \t]*\[")
    assert adjacent.search(code.sub("", "δ̇ = ``rate`` [m/s] [N]."))
    assert adjacent.search(code.sub("", "a rate [m/s][N]"))
    assert not adjacent.search(code.sub("", "``cmffc benchmark [--quick] [--workers N]``"))
    assert not adjacent.search(code.sub("", "a rate [m/s] and a force [N]"))
