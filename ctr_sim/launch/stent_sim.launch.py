"""ROS 2 launch file for users with a full ROS 2 Jazzy install (launch / launch_ros; not available in the
project's own environment, where `ctr-run ctr_sim bringup` starts the same processes).

    ros2 launch ctr_sim stent_sim.launch.py                    # simulated bench + scripted joystick
    ros2 launch ctr_sim stent_sim.launch.py joystick:=false    # drive it with your own `joy` publisher
    ros2 launch ctr_sim stent_sim.launch.py simulator:=false   # hardware: your driver and camera instead

The node list mirrors ctr_sim.bringup.CONFIGS; parameters come from share/ctr_sim/config/suite.yaml.
Remember ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless you mean to run across hosts (README).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# (package, executable, node name, launched when)
NODES = [
    ("ctr_sim", "driver_node", "ctr_driver", "simulator"),
    ("ctr_sim", "microscope_node", "ctr_microscope", "simulator"),
    ("ctr_vision", "vision_node", "ctr_vision", None),
    ("ctr_kinematics", "jacobian_node", "ctr_kinematics", None),
    ("ctr_force", "force_node", "ctr_force", None),
    ("ctr_control", "controller_node", "ctr_controller", None),
    ("ctr_control", "teleop_node", "ctr_teleop", None),
    ("ctr_sim", "joystick_node", "ctr_joystick", "joystick"),
]


def generate_launch_description():
    params = os.path.join(get_package_share_directory("ctr_sim"), "config", "suite.yaml")
    args = [DeclareLaunchArgument("simulator", default_value="true", description="start the simulated bench"),
            DeclareLaunchArgument("joystick", default_value="true", description="play the scripted joystick"),
            DeclareLaunchArgument("params", default_value=params, description="the suite's parameters file")]
    nodes = [Node(package=pkg, executable=exe, name=name, parameters=[LaunchConfiguration("params")],
                  output="screen", condition=IfCondition(LaunchConfiguration(cond)) if cond else None)
             for pkg, exe, name, cond in NODES]
    return LaunchDescription(args + nodes)
