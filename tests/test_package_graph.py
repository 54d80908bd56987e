"""The package graph (docs/architecture.md, "Package layers"): no cycles, every edge declared, no rclpy in the
plain modules.  Fast and without ROS: the sources are parsed (ast), nothing is imported.

Every ``import X`` and ``from X import Y`` of every module under ``<package>/<package>/`` (not the tests, not
setup.py, not build/ or .venv) is counted, at module level and inside functions alike:

(a) layering: a package imports only the packages below it in LAYERS (and itself);
(b) declared: every ctr_* package, ROS package and third-party module imported is declared in the importing
    package's package.xml (<exec_depend> or <depend>; THIRD_PARTY maps import names to rosdep keys, and an
    import that is neither in it nor in the standard library fails until it is added there);
(c) ROS-free: a plain module (every module but the ``*_node`` modules and ROS_SIDE_MODULES) imports neither
    rclpy, nor a ROS interface package, nor a ROS-side module (except the IMPORT_SAFE ones), so that the
    mechanics, vision, force-sensing and control-law modules import and run without ROS.
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# lowest first: a package may import only the packages before it (ctr_msgs is the rosidl interface package)
LAYERS = ("ctr_msgs", "ctr_common", "ctr_kinematics", "ctr_vision", "ctr_force", "ctr_control", "ctr_sim",
          "ctr_console")
PYTHON_PACKAGES = LAYERS[1:]

# ROS interface packages (generated message / service modules): ROS-side like rclpy
ROS_INTERFACES = {"ctr_msgs", "std_msgs", "sensor_msgs", "geometry_msgs", "diagnostic_msgs", "rcl_interfaces",
                  "rosgraph_msgs", "std_srvs"}

# import name -> rosdep key of the package.xml dependency that provides it
THIRD_PARTY = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "cv2": "python3-opencv",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "rosbags": "python3-rosbags",
    "mcap": "python3-mcap",
    "pygame": "python3-pygame",
    "aiohttp": "python3-aiohttp",
    "playwright": "python3-playwright",
    "pybind11": "pybind11-dev",
    "rclpy": "rclpy",
    "ament_index_python": "ament_index_python",
    **{name: name for name in ROS_INTERFACES},
}
# keys a <build_depend> satisfies too: pybind11 is imported only by the build helper (ctr_common.rt_build)
BUILD_KEYS = {"pybind11-dev"}

# The ROS-side modules besides the *_node modules: they may import rclpy; a plain module may not import them.
ROS_SIDE_MODULES = {
    "ctr_common.node_util": "the rclpy helpers every node shares (init, QoS, parameters, diagnostics, run)",
    "ctr_common.bag": "the recorder (Recorder, `bag record`) is a node subscribing to the suite's topics",
    "ctr_common.testing": "the in-process rclpy test context and node processes of the tests",
    "ctr_common.cli": "the command-line tools' shell: rclpy without its signal handlers, one node, the graph",
    "ctr_common.topic_tool": "the `topic` command (list, echo, hz, pub) runs a node",
    "ctr_common.service_tool": "the `service` command (list, call) runs a node",
    "ctr_common.param_tool": "the `param` command (list, get, set) calls a node's parameter services",
    "ctr_sim.bringup": "starts the suite and waits for its nodes through a node of its own",
    "ctr_sim.demo": "drives the demo procedure and records it from a node",
}
# ROS-side modules a plain module may still import: importing them loads no ROS (checked below)
IMPORT_SAFE = {
    "ctr_common.bag": "its rclpy and message imports are inside the recorder's functions; the reader "
                      "(decode_messages, info) is what ctr_sim.report imports",
}
# (ctr_common.rt, the Python side of the compiled nodes, and ctr_common.launch, which starts node processes,
# import no rclpy: they are plain.)


@dataclass(frozen=True)
class Import:
    module: str     # the importing module, dotted
    target: str     # the imported module, dotted and absolute (``from X import Y``: X.Y when that is a module)
    line: int
    local: bool     # inside a function (executed when it is called, not when the module is imported)


def module_name(package_dir: Path, path: Path) -> str:
    """Dotted name of the module at ``path`` under the Python package directory ``package_dir``."""
    parts = list(path.relative_to(package_dir.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(source: str, module: str, is_package: bool = False, known=frozenset()) -> list[Import]:
    """Every import statement of ``source`` (module ``module``), function-local ones included.  Relative imports
    are resolved; ``from X import Y`` names X.Y when that is in ``known`` (the modules that exist), else X."""
    tree = ast.parse(source)
    base = module.split(".") if is_package else module.split(".")[:-1]
    out = []

    def visit(node, local):
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                out.extend(Import(module, a.name, child.lineno, local) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    head = base[:len(base) - (child.level - 1)] if child.level > 1 else base
                    src = ".".join(head + ([child.module] if child.module else []))
                else:
                    src = child.module
                for a in child.names:
                    sub = f"{src}.{a.name}"
                    out.append(Import(module, sub if sub in known else src, child.lineno, local))
            visit(child, inner)

    visit(tree, False)
    return out


def is_ros_side(module: str) -> bool:
    return module.rsplit(".", 1)[-1].endswith("_node") or module in ROS_SIDE_MODULES


def check(imports: dict[str, list[Import]], declared: dict[str, dict[str, set[str]]]) -> list[tuple[str, str]]:
    """The graph's violations: (rule, message) with rule "layer" (a), "undeclared" / "unmapped" (b), "ros" (c).

    ``imports``: module -> its imports (imports_of); ``declared``: package -> {rosdep key: {tags}} of its
    package.xml."""
    level = {p: i for i, p in enumerate(LAYERS)}
    stdlib = set(sys.stdlib_module_names)
    found = []
    for module, imps in sorted(imports.items()):
        pkg = module.split(".")[0]
        deps = declared.get(pkg, {})
        for imp in imps:
            top = imp.target.split(".")[0]
            where = f"{module}:{imp.line} imports {imp.target}" + (" (in a function)" if imp.local else "")
            if top == pkg or top in stdlib:
                pass
            elif top.startswith("ctr_"):
                if top not in level or level[top] >= level[pkg]:
                    found.append(("layer", f"{where}: {top} is not below {pkg} in the layers"))
                elif not deps.get(top, set()) & {"exec_depend", "depend"}:
                    found.append(("undeclared", f"{where}: {pkg}/package.xml does not declare <exec_depend>{top}"))
            elif top not in THIRD_PARTY:
                found.append(("unmapped", f"{where}: {top} has no rosdep key in THIRD_PARTY"))
            else:
                key = THIRD_PARTY[top]
                ok = {"exec_depend", "depend"} | ({"build_depend"} if key in BUILD_KEYS else set())
                if not deps.get(key, set()) & ok:
                    tag = "build_depend" if key in BUILD_KEYS else "exec_depend"
                    found.append(("undeclared", f"{where}: {pkg}/package.xml does not declare <{tag}>{key}"))
            if not is_ros_side(module):
                if top == "rclpy" or top in ROS_INTERFACES:
                    found.append(("ros", f"{where}: a plain module imports ROS"))
                elif is_ros_side(imp.target) and imp.target not in IMPORT_SAFE:
                    found.append(("ros", f"{where}: a plain module imports a ROS-side module"))
    return list(dict.fromkeys(found))    # one line names several modules: report it once


def ros_loaded_on_import(imports: dict[str, list[Import]], module: str) -> list[Import]:
    """The module-level imports of ``module`` that load ROS (rclpy, an interface package, a ROS-side module that
    is not import-safe)."""
    return [i for i in imports.get(module, []) if not i.local
            and (i.target.split(".")[0] == "rclpy" or i.target.split(".")[0] in ROS_INTERFACES
                 or (is_ros_side(i.target) and i.target not in IMPORT_SAFE))]


def package_imports(root: Path = ROOT) -> dict[str, list[Import]]:
    """module -> imports for every module of the Python packages under ``root``."""
    files = {}
    for pkg in PYTHON_PACKAGES:
        pdir = root / pkg / pkg
        for path in sorted(pdir.rglob("*.py")):
            files[module_name(pdir, path)] = path
    known = frozenset(files)
    return {m: imports_of(p.read_text(), m, p.name == "__init__.py", known) for m, p in files.items()}


def declared_dependencies(root: Path = ROOT) -> dict[str, dict[str, set[str]]]:
    """package -> {rosdep key: {dependency tags}} from each package.xml."""
    out = {}
    for pkg in LAYERS:
        deps = {}
        for el in ET.parse(root / pkg / "package.xml").getroot():
            if el.tag.endswith("depend") and el.text:
                deps.setdefault(el.text.strip(), set()).add(el.tag)
        out[pkg] = deps
    return out


@pytest.fixture(scope="module")
def graph():
    return package_imports(), declared_dependencies()


@pytest.mark.parametrize("rule", ["layer", "undeclared", "unmapped", "ros"])
def test_package_graph(graph, rule):
    found = [msg for r, msg in check(*graph) if r == rule]
    assert not found, "\n".join(found)


def test_the_scan_sees_every_package(graph):
    imports, _ = graph
    for pkg in PYTHON_PACKAGES:
        assert any(m.split(".")[0] == pkg for m in imports), pkg
    # function-local imports are counted: ctr_sim.vision_eval imports the renderer inside its functions
    assert any(i.local and i.target == "ctr_sim.render" for i in imports["ctr_sim.vision_eval"])


def test_the_ros_allow_lists_are_current(graph):
    """Every ROS-side module listed imports ROS (else it is plain: drop it from the list), and an import-safe one
    loads no ROS when it is imported."""
    imports, _ = graph
    for module in ROS_SIDE_MODULES:
        assert module in imports, f"{module} does not exist"
        assert any(i.target.split(".")[0] == "rclpy" or i.target.split(".")[0] in ROS_INTERFACES
                   or is_ros_side(i.target) for i in imports[module]), f"{module} imports no ROS: it is plain"
    for module in IMPORT_SAFE:
        assert module in ROS_SIDE_MODULES
        assert not ros_loaded_on_import(imports, module), ros_loaded_on_import(imports, module)


def test_the_checker_reports_each_violation():
    """Synthetic modules: an upward import, an undeclared one, rclpy and a node in a plain module, an unmapped
    third-party module; and what is allowed stays unreported."""
    src = {
        "ctr_kinematics.beam": "import numpy\nfrom ctr_common import validate\n\n"
                               "def f():\n    from ctr_vision.segment import Calibration\n    import rclpy\n",
        "ctr_force.sensing": "from ctr_kinematics import beam\n",                         # not declared
        "ctr_control.laws": "import networkx\n\ndef g():\n    from ctr_control.controller_node import X\n",
        "ctr_control.controller_node": "import rclpy\nfrom .laws import JOINT_NAMES\n",    # a node: fine
        "ctr_sim.report": "from ctr_common.bag import info\nfrom ctr_common import node_util\n",
    }
    known = frozenset(src) | {"ctr_common.bag", "ctr_common.node_util", "ctr_common.validate"}
    imports = {m: imports_of(s, m, known=known) for m, s in src.items()}
    declared = {"ctr_kinematics": {"python3-numpy": {"exec_depend"}, "ctr_common": {"exec_depend"}},
                "ctr_force": {"ctr_kinematics": {"test_depend"}},
                "ctr_control": {"rclpy": {"exec_depend"}},
                "ctr_sim": {"ctr_common": {"depend"}}}
    found = check(imports, declared)
    rules = {r for r, _ in found}
    assert rules == {"layer", "undeclared", "unmapped", "ros"}

    def has(rule, text):
        return any(r == rule and text in m for r, m in found)

    assert has("layer", "ctr_kinematics.beam:5 imports ctr_vision.segment (in a function)")
    assert has("undeclared", "ctr_force.sensing:1 imports ctr_kinematics.beam")
    assert has("undeclared", "ctr_kinematics.beam:6 imports rclpy")
    assert has("ros", "ctr_kinematics.beam:6 imports rclpy (in a function): a plain module imports ROS")
    assert has("unmapped", "ctr_control.laws:1 imports networkx")
    assert has("ros", "ctr_control.laws:4 imports ctr_control.controller_node (in a function)")
    assert has("ros", "ctr_sim.report:2 imports ctr_common.node_util")
    assert not any("ctr_sim.report:1" in m for _, m in found)                 # ctr_common.bag is import-safe
    assert not any(m.startswith("ctr_control.controller_node") for _, m in found)
    assert sum(m.startswith("ctr_kinematics.beam:") for _, m in found) == 3   # numpy, validate declared
    # relative imports resolve: "from .laws" in ctr_control.controller_node is ctr_control.laws
    assert [i.target for i in imports["ctr_control.controller_node"]] == ["rclpy", "ctr_control.laws"]
