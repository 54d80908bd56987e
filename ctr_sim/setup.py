import sys
from glob import glob
from pathlib import Path

from pybind11.setup_helpers import Pybind11Extension
from setuptools import setup

package_name = "ctr_sim"

try:
    from ctr_common import rt_build
except ImportError:  # a source tree: ctr_common beside this package
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "ctr_common"))
    from ctr_common import rt_build

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    # the simulated driver's 1 kHz tick (src/driver_core.cpp; ctr_sim.axes documents the model) and the
    # renderer's thick-polyline coverage (src/raster.cpp; ctr_sim.render documents it), the independent world's rod
    # equilibrium (src/rod.cpp; ctr_sim.rod documents it)
    ext_modules=[rt_build.extension("ctr_sim._driver_core",
                                    [str(Path(__file__).resolve().parent / "src" / "driver_core.cpp")],
                                    ["sensor_msgs", "std_msgs"]),
                 Pybind11Extension("ctr_sim._raster", [str(Path(__file__).resolve().parent / "src" / "raster.cpp")],
                                   cxx_std=17, extra_compile_args=["-O2", "-Wall"]),
                 Pybind11Extension("ctr_sim._rod", [str(Path(__file__).resolve().parent / "src" / "rod.cpp")],
                                   cxx_std=17, extra_compile_args=["-O2", "-Wall"])],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="ctr-stent developers",
    maintainer_email="ctr-stent@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            # "<executable> = ctr_sim.<module>:main",  (installed at <prefix>/lib/ctr_sim/<executable>)
            "driver_node = ctr_sim.driver_node:main",
            "joystick_node = ctr_sim.joystick_node:main",
            "microscope_node = ctr_sim.microscope_node:main",
            "bringup = ctr_sim.bringup:main",
            "vision_eval = ctr_sim.vision_eval:main",
        ],
    },
)
