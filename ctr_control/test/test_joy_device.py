"""ctr_control.joy_device and joy_node: a real joystick as sensor_msgs/Joy, with ROS joy's parameters and signs."""
import subprocess
import sys

import pytest

from ctr_control.joy_device import JoyParams, JoyState, NoDevice, joy_axis, select_device


def test_axis_sign_deadzone_and_rescale():
    # SDL: +1 = down / right; Joy: +1 = up / left.  A 0.05 dead band, the rest rescaled to reach 1 at the stop
    assert joy_axis(1.0, 0.05) == -1.0 and joy_axis(-1.0, 0.05) == 1.0
    assert joy_axis(0.04, 0.05) == 0.0 and joy_axis(-0.049, 0.05) == 0.0
    assert joy_axis(0.525, 0.05) == pytest.approx(-0.5)            # (0.525 - 0.05) / 0.95
    assert joy_axis(0.3, 0.0) == pytest.approx(-0.3)
    assert joy_axis(-1.0, 0.05) == 1.0                             # a released trigger (SDL rests at -1) reads +1
    assert joy_axis(float("nan"), 0.05) == 0.0 and joy_axis(7.0, 0.05) == -1.0   # clipped, never non-finite


def test_state_coalesces_changes_and_repeats_at_the_autorepeat_rate():
    p = JoyParams(deadzone=0.0, autorepeat_rate=20.0, coalesce_interval_ms=10)
    s = JoyState(p, 2, 3)
    assert s.due(0.0)                        # the first message goes out at once
    s.sent(0.0)
    s.axis(0, 0.5, 0.001)
    s.button(2, True, 0.004)
    assert not s.due(0.008)                  # changes within 10 ms of the first go out together ...
    assert s.due(0.0111)                     # ... once it is 10 ms old
    s.sent(0.0111)
    assert s.axes == [-0.5, 0.0] and s.buttons == [0, 0, 1]
    assert not s.due(0.0111 + 0.049) and s.due(0.0111 + 0.0501)   # unchanged: again after 1 / 20 Hz
    s.button(2, True, 0.07)                  # no change: nothing new to send
    s.sent(0.07)
    assert not s.due(0.08)
    quiet = JoyState(JoyParams(autorepeat_rate=0.0), 1, 1)
    quiet.sent(0.0)
    assert not quiet.due(100.0)              # autorepeat 0: only on change


def test_device_choice_and_the_message_without_one():
    names = ["Microsoft X-Box 360 pad", "Sony Interactive Entertainment Wireless Controller"]
    assert select_device(names, JoyParams(device_id=1)) == 1
    assert select_device(names, JoyParams(device_id=1, device_name="x-box")) == 0      # the name wins
    with pytest.raises(NoDevice, match="device_id 2.*0: 'Microsoft"):
        select_device(names, JoyParams(device_id=2))
    with pytest.raises(NoDevice, match="named like 'logitech'"):
        select_device(names, JoyParams(device_name="logitech"))
    with pytest.raises(NoDevice, match="connected: none"):
        select_device([], JoyParams())
    for bad in (dict(device_id=-1), dict(deadzone=1.0), dict(autorepeat_rate=-1.0), dict(coalesce_interval_ms=-2)):
        with pytest.raises(ValueError):
            JoyParams(**bad)


def test_joy_node_without_a_device_says_so_and_exits_non_zero():
    # this machine has no joystick (a CI runner neither): the node must say which and how, and exit 1
    from ctr_control.joy_device import connected_devices

    if connected_devices():
        pytest.skip("a joystick is connected to this machine")
    from ctr_common.launch import ros_environment   # LOCALHOST discovery, the session's own domain

    r = subprocess.run([sys.executable, "-m", "ctr_control.joy_node", "--ros-args", "-p", "device_id:=0"],
                       capture_output=True, text=True, timeout=60, env=ros_environment())
    assert r.returncode == 1, (r.returncode, r.stderr[-500:])
    assert "no joystick with device_id 0 is connected" in r.stderr and "device_name" in r.stderr
    assert "Traceback" not in r.stderr


class _FakePad:
    """A stand-in device: an Xbox-style pad (LX, LY, LT, RX, RY, RT) with SDL values at rest."""

    name, n_axes, n_buttons = "fake pad", 6, 11

    def __init__(self, rest):
        self.rest = rest

    def initial(self, state, now):
        for i, v in enumerate(self.rest):
            state.axis(i, v, now)

    def poll(self, state, now):
        pass


def test_joy_node_refuses_a_pad_whose_triggers_rest_at_plus_one(ros):
    # SDL reports a released trigger as -1, Joy as +1: teleop's map would read axes 2 and 5 as full deflection
    from ctr_control.joy_node import JoyNode, OffsetAxes, offset_axes

    assert offset_axes([0.0, 0.02, 1.0, 0.0, -0.01, 1.0]) == [2, 5]
    with pytest.raises(OffsetAxes, match=r"axes \[2, 5\].*allow_offset_axes"):
        JoyNode(device=_FakePad([0.0, 0.0, -1.0, 0.0, 0.0, -1.0]), context=ros.context)
    node = JoyNode(device=_FakePad([0.0] * 6), context=ros.context)   # sticks centred, triggers at 0: fine
    node._poll()
    assert node.sent == 1 and node.state.axes == [0.0] * 6
    node.destroy_node()
