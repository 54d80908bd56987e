"""In-process tests of ctr_control.teleop_node: Joy -> OperatorCommand at a fixed rate (deadzone closed form),
deadman, silence, mode buttons -> SetMode / auto_orient calls, malformed Joy dropped and counted."""
import math
import time

import pytest
from rclpy.parameter import Parameter

from ctr_control.teleop_node import TeleopNode
from ctr_msgs.msg import OperatorCommand
from ctr_msgs.srv import SetMode
from sensor_msgs.msg import Joy
from std_srvs.srv import Trigger

SCALE = 0.5e-3
DEADZONE = 0.05


@pytest.fixture
def teleop(ros):
    requests = []

    def set_mode(req, resp):
        requests.append(("set_mode", req.mode, (req.vessel_direction.x, req.vessel_direction.y)))
        resp.accepted = req.mode != 2
        resp.message = "ok" if resp.accepted else "refused: not parallel"
        return resp

    def auto(req, resp):
        requests.append(("auto_orient",))
        resp.success, resp.message = True, "auto-orient on"
        return resp

    ros.node.create_service(SetMode, "controller/set_mode", set_mode)
    ros.node.create_service(Trigger, "controller/auto_orient", auto)
    node = ros.add_node(TeleopNode(context=ros.context, parameter_overrides=[
        *(Parameter(f"scale_stage_{c}", value=SCALE) for c in "xyz"), Parameter("deadzone", value=DEADZONE),
        Parameter("vessel_direction", value=[1.0, 0.5, 0.0])]))
    cmds = ros.collect(OperatorCommand, "operator/command")
    pub = ros.publisher(Joy, "joy")
    ros.wait_for_subscribers(pub)
    ros.wait_until(lambda: node._set_mode.service_is_ready() and node._auto.service_is_ready(), 5.0,
                   "the controller services seen by teleop")
    return node, pub, cmds, requests


def joy(axes=(0.0,) * 6, buttons=(0,) * 5):
    return Joy(axes=[float(a) for a in axes], buttons=list(buttons))


def test_rate_deadzone_deadman_and_silence(ros, teleop):
    node, pub, cmds, _ = teleop
    n0, t0 = len(cmds), time.monotonic()
    time.sleep(0.5)
    rate = (len(cmds) - n0) / (time.monotonic() - t0)
    print(f"operator/command: {rate:.1f} msg/s (parameter 50 Hz)")
    assert 20 < rate < 80                              # sanity only: a fixed-rate timer, not a timing test
    assert not cmds[-1].enabled                        # nothing received yet: zero command
    x = 0.5
    expect = SCALE * (x - DEADZONE) / (1 - DEADZONE)   # deadzone with rescale, closed form
    ros.wait_until(lambda: (pub.publish(joy((x, -0.03, 0, 0, 0, 0), (1, 0, 0, 0, 0))) or True) and
                   cmds[-1].enabled, 3.0, "an enabled command")
    m = cmds[-1]
    assert m.stage_velocity[0] == pytest.approx(expect, rel=1e-12)
    assert m.stage_velocity[1] == 0.0                  # inside the deadzone
    # deadman released: zero motion at once
    ros.wait_until(lambda: (pub.publish(joy((x, 0, 0, 0, 0, 0), (0, 0, 0, 0, 0))) or True) and
                   not cmds[-1].enabled, 3.0, "deadman released")
    assert cmds[-1].stage_velocity[0] == 0.0
    # held again, then the joystick goes silent: zero command after timeout_s (100 ms)
    ros.wait_until(lambda: (pub.publish(joy((x, 0, 0, 0, 0, 0), (1, 0, 0, 0, 0))) or True) and
                   cmds[-1].enabled, 3.0, "enabled again")
    t_silent = time.monotonic()
    ros.wait_until(lambda: not cmds[-1].enabled, 2.0, "zero command after the joystick went silent")
    assert time.monotonic() - t_silent >= 0.05
    assert cmds[-1].stage_velocity[0] == 0.0


def test_buttons_call_the_controller_services(ros, teleop):
    node, pub, cmds, requests = teleop
    pub.publish(joy(buttons=(1, 0, 1, 0, 0)))          # ORIENT pressed
    ros.wait_until(lambda: any(r[0] == "set_mode ORIENT" for r in node.requests), 3.0, "the ORIENT answer")
    pub.publish(joy(buttons=(1, 0, 1, 0, 0)))          # still held: no second request (edge-triggered)
    pub.publish(joy(buttons=(1, 0, 0, 1, 1)))          # ADVANCE + auto-orient pressed
    ros.wait_until(lambda: len(node.requests) >= 3, 3.0, "the ADVANCE and auto-orient answers")
    time.sleep(0.1)
    assert [r for r in requests if r[0] == "set_mode"] == [("set_mode", 1, (1.0, 0.5)), ("set_mode", 2, (1.0, 0.5))]
    assert ("auto_orient",) in requests
    answers = {r[0]: r[1:] for r in node.requests}
    assert answers["set_mode ORIENT"] == (True, "ok")
    assert answers["set_mode ADVANCE"] == (False, "refused: not parallel")
    assert answers["auto_orient toggle"] == (True, "auto-orient on")


def test_malformed_joy_dropped_and_counted(ros, teleop):
    node, pub, cmds, _ = teleop
    good = joy((0.5, 0, 0, 0, 0, 0), (1, 0, 0, 0, 0))
    bad = [joy((math.nan, 0, 0, 0, 0, 0), (1, 0, 0, 0, 0)), joy((1.5, 0, 0, 0, 0, 0), (1, 0, 0, 0, 0)),
           Joy(axes=[0.0] * 3, buttons=[1] * 5), Joy(axes=[0.0] * 6, buttons=[1, 0])]
    c = node.diag.counter("joy")

    def published_and_counted():
        # repeated: a message written right after discovery may still be lost (ENVIRONMENT pitfall 7)
        for m in bad:
            pub.publish(m)
        time.sleep(0.02)
        return (c.counts.get("non_finite", 0) >= 1 and c.counts.get("out_of_range", 0) >= 1 and
                c.counts.get("too_few", 0) >= 2)

    ros.wait_until(published_and_counted, 3.0, f"the drops counted ({c.counts})")
    assert not cmds[-1].enabled                          # nothing malformed passed on
    ros.wait_until(lambda: (pub.publish(good) or True) and cmds[-1].enabled, 3.0, "a good message still works")


def test_an_xbox_pad_with_its_triggers_released_moves_nothing_and_its_estop_button_publishes(ros):
    # teleop_xbox.yaml through the node's teleop_config: the deadman (RB) held, sticks centred, both triggers at
    # +1 (released, ROS joy's sign): zero motion; Back pressed: estop true
    from ament_index_python.packages import get_package_share_directory
    from std_msgs.msg import Bool

    cfg = f"{get_package_share_directory('ctr_control')}/config/teleop_xbox.yaml"
    node = ros.add_node(TeleopNode(context=ros.context, parameter_overrides=[Parameter("teleop_config", value=cfg)]))
    cmds = ros.collect(OperatorCommand, "operator/command")
    estops = ros.collect(Bool, "estop")
    pub = ros.publisher(Joy, "joy")
    ros.wait_for_subscribers(pub)
    axes = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    held = [0] * 11
    held[5] = 1
    ros.wait_until(lambda: (pub.publish(Joy(axes=axes, buttons=held)) or True) and cmds and cmds[-1].enabled, 3.0,
                   "an enabled command from the pad")
    m = cmds[-1]
    assert m.feed_rate == m.stent_rate == m.angle_rate == 0.0 and not any(m.stage_velocity)
    back = list(held)
    back[6] = 1
    ros.wait_until(lambda: (pub.publish(Joy(axes=axes, buttons=back)) or True) and estops and estops[-1].data, 3.0,
                   "estop true")
    assert node.mapper.params.n_axes == 8 and node.mapper.params.n_buttons == 7
