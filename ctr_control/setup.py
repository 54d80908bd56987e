import sys
from glob import glob
from pathlib import Path

from setuptools import setup

try:
    from ctr_common import rt_build
except ImportError:  # a source tree: ctr_common beside this package
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "ctr_common"))
    from ctr_common import rt_build

package_name = "ctr_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    # the controller's 1 kHz tick (src/core.cpp: laws, supervisor, backlash, mode machine, the real-time thread)
    ext_modules=[rt_build.extension("ctr_control._core", [str(Path(__file__).resolve().parent / "src" / "core.cpp")],
                                    ["sensor_msgs", "std_msgs", "geometry_msgs", "ctr_msgs"])],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="ctr-stent developers",
    maintainer_email="ctr-stent@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller_node = ctr_control.controller_node:main",
            "teleop_node = ctr_control.teleop_node:main",
            "joy_node = ctr_control.joy_node:main",
        ],
    },
)
