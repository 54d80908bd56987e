"""The shared names of ctr_common.contract against their other definitions: the modes against ctr_msgs'
ControllerState constants and the compiled controller's mode machine, the joint list against robot.yaml."""
from __future__ import annotations

import yaml
from ctr_msgs.msg import ControllerState

from ctr_common.contract import JOINT_NAMES, STAGE_JOINTS, Mode, mode_name
from ctr_control import _core
from ctr_kinematics.stent_robot import default_robot_yaml


def test_modes_are_the_messages_constants():
    constants = {k[len("MODE_"):]: v for k, v in vars(ControllerState).items() if k.startswith("MODE_")}
    assert constants == {m.name: int(m) for m in Mode}
    assert [mode_name(v) for v in (0, 1, 2, 3, 7)] == ["IDLE", "ORIENT", "ADVANCE", "FAULT", "7"]


def test_the_compiled_mode_machine_speaks_the_same_numbers():
    machine = _core.ModeMachine(0.035, 0.3)
    assert int(machine.mode) == ControllerState.MODE_IDLE
    machine.fault("test")
    assert int(machine.mode) == ControllerState.MODE_FAULT


def test_the_joint_list_is_the_robot_descriptions():
    with open(default_robot_yaml(), encoding="utf-8") as fh:
        joints = tuple(yaml.safe_load(fh)["joints"])
    assert JOINT_NAMES == joints
    assert STAGE_JOINTS == ("stage_x", "stage_y", "stage_z")
