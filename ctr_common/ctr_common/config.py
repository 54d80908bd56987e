"""Where a package's configuration files are (pure: no rclpy): the one lookup of the nodes, the tools, the
closed-loop harness and the tests.

``config_file(package, name)`` is ``<share>/<package>/config/<name>`` as colcon installs it (found through the
ament index, as ``ros2 run`` finds the package), else the ``config/<name>`` beside the package's Python sources
(a checkout, or colcon's build tree, used without an install).  Every ctr-stent package keeps its YAML files in
its own ``config/`` directory.
"""
from __future__ import annotations

import importlib.util
import os


def config_file(package: str, name: str) -> str:
    """Path of ``package``'s configuration file ``name`` (e.g. ("ctr_control", "controller.yaml")): the installed
    one, else the one beside the sources.  FileNotFoundError naming every place looked at."""
    tried = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            tried.append(os.path.join(get_package_share_directory(package), "config", name))
        except PackageNotFoundError:
            pass
    except ImportError:  # ament_index_python absent: a checkout without ROS
        pass
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.submodule_search_locations:
        src = os.path.dirname(os.path.abspath(list(spec.submodule_search_locations)[0]))
        tried.append(os.path.join(src, "config", name))
    for path in tried:
        if os.path.isfile(path):
            return path
    raise FileNotFoundError(f"{package}'s config/{name} not found (looked at: {', '.join(tried) or 'nowhere: '}"
                            f"{'' if tried else f'{package} is neither installed nor importable'})")
