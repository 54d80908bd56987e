"""No function in a package's source is over MAX_LINES lines (issue 20, acceptance 3), unless docs/architecture.md
lists it under "Long functions" with its reason.  Fast and without ROS: the sources are parsed (ast).

A function's length is ``end_lineno - lineno + 1`` of its ``def`` (decorators excluded, docstring and nested
functions included), for every function and method of every module under ``<package>/<package>/`` (not the
tests, not setup.py).  The allowed list is read from the doc, so the doc and the check cannot drift: each entry
is a bullet ``- `module:qualname` (n lines): reason``, and an entry whose function is gone or no longer long
fails too, so the list stays short.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "architecture.md"
MAX_LINES = 80
PACKAGES = ("ctr_common", "ctr_kinematics", "ctr_vision", "ctr_force", "ctr_control", "ctr_sim", "ctr_console")
SECTION = "## Long functions"
ENTRY = re.compile(r"^- `(?P<name>[\w.]+:[\w.]+)`[^:]*:\s*(?P<reason>\S.*)$")


def function_lengths(source: str, module: str) -> dict[str, int]:
    """``module:qualname`` -> length in lines of every function of ``source`` (methods and nested functions
    named by their dotted path, e.g. ``ctr_vision.segment:GuideWireSegmenter.segment``)."""
    out = {}

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    out[f"{module}:{name}"] = child.end_lineno - child.lineno + 1
                visit(child, name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return out


def package_function_lengths(root: Path = ROOT) -> dict[str, int]:
    """``module:qualname`` -> lines for every function of the packages' sources under ``root``."""
    out = {}
    for pkg in PACKAGES:
        pdir = root / pkg / pkg
        for path in sorted(pdir.rglob("*.py")):
            parts = list(path.relative_to(pdir.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out.update(function_lengths(path.read_text(), ".".join(parts)))
    return out


def allowed_long_functions(doc: Path = DOC) -> dict[str, str]:
    """``module:qualname`` -> reason, from the "Long functions" section of the doc (its bullets)."""
    text = doc.read_text()
    assert SECTION in text, f"{doc.name} has no '{SECTION}' section"
    body = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    allowed = {}
    for line in body.splitlines():
        m = ENTRY.match(line.strip())
        if m:
            allowed[m["name"]] = m["reason"]
    return allowed


def too_long(lengths: dict[str, int], allowed: dict[str, str], limit: int = MAX_LINES) -> list[str]:
    """The functions over ``limit`` lines that ``allowed`` does not list."""
    return [f"{name}: {n} lines (over {limit}; split it, or list it with its reason under '{SECTION}' in "
            f"docs/architecture.md)" for name, n in sorted(lengths.items()) if n > limit and name not in allowed]


@pytest.fixture(scope="module")
def lengths():
    return package_function_lengths()


def test_no_function_over_the_limit(lengths):
    found = too_long(lengths, allowed_long_functions())
    assert not found, "\n".join(found)


def test_every_listed_function_is_long_and_has_a_reason(lengths):
    allowed = allowed_long_functions()
    stale = [f"{name}: " + ("no such function" if name not in lengths else f"only {lengths[name]} lines")
             for name in allowed if lengths.get(name, 0) <= MAX_LINES]
    assert not stale, "listed under 'Long functions' but not over the limit (remove the entry):\n" + "\n".join(stale)
    assert all(reason.strip() for reason in allowed.values())


def test_the_scan_sees_every_package(lengths):
    for pkg in PACKAGES:
        assert any(name.startswith(pkg + ".") for name in lengths), pkg


def test_the_check_catches_a_long_function():
    source = "def f():\n" + "    x = 1\n" * MAX_LINES + "\n\nclass C:\n    def g(self):\n        return 1\n"
    lengths = function_lengths(source, "m")
    assert lengths == {"m:f": MAX_LINES + 1, "m:C.g": 2}
    assert too_long(lengths, {}) and not too_long(lengths, {"m:f": "a reason"})
