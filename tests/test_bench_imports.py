"""The benchmarks under bench/ (`make bench`, not run in CI) still match the packages they measure: every name
they import from a project package, at module level or inside a function, exists there.  A rename in a package
otherwise surfaces only when someone runs `make bench`."""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"
PACKAGES = ("ctr_common", "ctr_kinematics", "ctr_vision", "ctr_force", "ctr_control", "ctr_sim", "ctr_console")


def _project_imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in PACKAGES:
            yield node.module, [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in PACKAGES:
                    yield a.name, [], node.lineno


def _has(mod, module: str, name: str) -> bool:
    """``name`` is an attribute of ``mod`` or a submodule of the package ``module``."""
    if hasattr(mod, name):
        return True
    try:
        return importlib.util.find_spec(f"{module}.{name}") is not None
    except ModuleNotFoundError:  # module is not a package
        return False


@pytest.mark.parametrize("path", sorted(BENCH.glob("*.py")), ids=lambda p: p.name)
def test_every_project_name_a_benchmark_imports_exists(path):
    missing = []
    for module, names, line in _project_imports(path):
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            missing.append(f"{path.name}:{line}: {module} ({exc})")
            continue
        missing += [f"{path.name}:{line}: {module}.{n}" for n in names if not _has(mod, module, n)]
    assert not missing, "\n".join(missing)
