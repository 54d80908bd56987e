from glob import glob
from pathlib import Path

from pybind11.setup_helpers import Pybind11Extension
from setuptools import setup

_HERE = Path(__file__).resolve().parent

package_name = "ctr_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name],
    package_data={package_name: ["dds/*.xml"]},  # Fast DDS profiles (ctr_common.dds)
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/dds", glob(package_name + "/dds/*.xml")),
        # the C++ plumbing of the compiled real-time ticks (ctr_common.rt_build)
        ("include/" + package_name, glob("include/" + package_name + "/*.hpp")),
    ],
    # the record taps' reader (src/tap.cpp, include/ctr_common/tap.hpp; no ROS library)
    ext_modules=[Pybind11Extension("ctr_common._tap", [str(_HERE / "src" / "tap.cpp")],
                                   include_dirs=[str(_HERE / "include")], cxx_std=17,
                                   extra_compile_args=["-O2", "-Wall"])],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="ctr-stent developers",
    maintainer_email="ctr-stent@example.org",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "topic = ctr_common.topic_tool:main",
            "bag = ctr_common.bag:main",
            "service = ctr_common.service_tool:main",
            "param = ctr_common.param_tool:main",
        ],
    },
)
