from glob import glob

from setuptools import setup

package_name = "ctr_sim"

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
    install_requires=["setuptools"],
    zip_safe=True,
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
        ],
    },
)
