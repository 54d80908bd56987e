"""Build settings of the compiled real-time ticks (setup.py of ctr_control and ctr_sim; pure, no rclpy).

The 1 kHz ticks are C++17 pybind11 extension modules that call the rcl C API and the messages' C structs
(ctr_common/include/ctr_common/rt.hpp).  They compile against the ROS 2 installation that AMENT_PREFIX_PATH
names (the project's .venv, or /opt/ros/jazzy on a ROS install): every ROS package keeps its headers one level
down, in <prefix>/include/<package>, and its libraries in <prefix>/lib.
"""
from __future__ import annotations

import os
from pathlib import Path

# the ROS packages whose headers the real-time code includes (directly or through rcl's own headers)
ROS_HEADER_PACKAGES = ("rcl", "rcutils", "rmw", "rcl_yaml_param_parser", "rosidl_runtime_c",
                       "rosidl_typesupport_interface", "rosidl_dynamic_typesupport", "type_description_interfaces",
                       "service_msgs", "rcl_interfaces", "builtin_interfaces", "std_msgs", "sensor_msgs",
                       "geometry_msgs", "ctr_msgs")
COMMON_LIBRARIES = ("rcl", "rmw", "rcutils", "rosidl_runtime_c")


def ros_prefixes() -> list[Path]:
    """The ROS install prefixes of AMENT_PREFIX_PATH (or CMAKE_PREFIX_PATH); ValueError when none is set."""
    raw = os.environ.get("AMENT_PREFIX_PATH") or os.environ.get("CMAKE_PREFIX_PATH") or ""
    out = [Path(p) for p in raw.split(os.pathsep) if p]
    if not out:
        raise ValueError("AMENT_PREFIX_PATH is not set: source the ROS environment (. .venv/bin/activate, or "
                         "/opt/ros/jazzy/setup.bash) before building the real-time extensions")
    return out


def common_include() -> Path:
    """ctr_common's C++ headers: beside this file's package in a source tree, else <prefix>/include/ctr_common."""
    here = Path(__file__).resolve().parent.parent / "include"
    if (here / "ctr_common" / "rt.hpp").is_file():
        return here
    for prefix in ros_prefixes():
        if (prefix / "include" / "ctr_common" / "rt.hpp").is_file():
            return prefix / "include"
    raise ValueError("ctr_common/rt.hpp not found beside ctr_common nor under AMENT_PREFIX_PATH/include")


def extension(name: str, sources: list[str], message_libraries: list[str]):
    """A pybind11 Extension for ``name`` (e.g. ctr_sim._driver_core) linked against rcl and the C code of
    ``message_libraries`` (e.g. ["sensor_msgs", "std_msgs"]: lib<pkg>__rosidl_generator_c)."""
    from pybind11.setup_helpers import Pybind11Extension

    include, libdirs = [str(common_include())], []
    for prefix in ros_prefixes():
        for pkg in ROS_HEADER_PACKAGES:
            d = prefix / "include" / pkg
            if d.is_dir():
                include.append(str(d))
        if (prefix / "lib").is_dir():
            libdirs.append(str(prefix / "lib"))
    # the C type support too: the record tap serializes JointStates itself (rmw_serialize)
    libs = [*COMMON_LIBRARIES, *(f"{m}__rosidl_generator_c" for m in message_libraries),
            *(f"{m}__rosidl_typesupport_c" for m in message_libraries)]
    return Pybind11Extension(name, sources, include_dirs=include, library_dirs=libdirs, libraries=libs,
                             runtime_library_dirs=libdirs, cxx_std=17, extra_compile_args=["-O2", "-Wall"])
