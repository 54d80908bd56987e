from glob import glob
from pathlib import Path

from pybind11.setup_helpers import Pybind11Extension
from setuptools import setup

package_name = "ctr_vision"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    # the elastica fit of the centreline (src/wire_fit.cpp; ctr_vision.segment._elastica_fit documents it)
    ext_modules=[Pybind11Extension("ctr_vision._wire_fit",
                                   [str(Path(__file__).resolve().parent / "src" / "wire_fit.cpp")],
                                   cxx_std=17, extra_compile_args=["-O2", "-Wall"])],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="ctr-stent developers",
    maintainer_email="ctr-stent@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "vision_node = ctr_vision.vision_node:main",
        ],
    },
)
