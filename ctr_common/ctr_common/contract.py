"""The names every package shares (pure: no rclpy): the robot's joints and the controller's modes.

``JOINT_NAMES``: the six joints of measured_js / servo_jv (sensor_msgs/JointState name order, docs/architecture.md
"Joints"): the XYZ stage [m] in frame W, then the angle tube, the stent pusher and the guide wire, each its
translation [m] along the support tube.  Every node, the simulator and the harness use this tuple; messages are
matched by name, never by position.

``Mode``: controller/state's mode, the values of ctr_msgs/ControllerState's MODE_* constants: IDLE, ORIENT (seed
000's mode I: the wire angle changes with the tip held still), ADVANCE (mode II: the tip moves along the vessel
direction x_T only), FAULT.  Written out here so that the plain modules need no ROS to import it;
tests/test_contract.py holds them to the message's constants and to the compiled controller's.
"""
from __future__ import annotations

from enum import IntEnum

JOINT_NAMES = ("stage_x", "stage_y", "stage_z", "angle_tube", "stent_pusher", "guide_wire")
STAGE_JOINTS = JOINT_NAMES[:3]


class Mode(IntEnum):
    """ctr_msgs/ControllerState mode values (the message's MODE_* constants)."""

    IDLE = 0
    ORIENT = 1
    ADVANCE = 2
    FAULT = 3


def mode_name(mode) -> str:
    """'IDLE', 'ORIENT', 'ADVANCE' or 'FAULT' for a mode value; the number itself for another value."""
    try:
        return Mode(int(mode)).name
    except (ValueError, TypeError):
        return str(mode)
