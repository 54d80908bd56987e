"""Tests of ctr_control.teleop: the joystick map, deadzones, edges, bad input, silence."""
import os

import numpy as np
import pytest

from ctr_control.modes import Mode
from ctr_control.teleop import TeleopMapper, TeleopParams, deadzone

CFG = os.path.join(os.path.dirname(__file__), "..", "config", "teleop.yaml")


def test_yaml_defaults_load():
    p = TeleopParams.from_yaml(CFG)
    assert p.timeout > 0 and 0 <= p.deadzone < 1


def test_axes_map_with_scales_and_deadman():
    p = TeleopParams(scales=dict(stage_x=1e-3, stage_y=1e-3, stage_z=1e-3, angle=0.2, feed=2e-4, stent=3e-4),
                     deadzone=0.0)
    m = TeleopMapper(p)
    out = m.update(0.0, [0.5, -1.0, 0.25, 1.0, -0.5, 0.1], [1, 0, 0, 0, 0])
    c = out.command
    assert c.enabled
    np.testing.assert_allclose(c.stage_velocity, [0.5e-3, -1e-3, 0.25e-3])
    assert c.angle_rate == pytest.approx(0.2) and c.feed_rate == pytest.approx(-1e-4)
    assert c.stent_rate == pytest.approx(3e-5)
    c = m.update(0.01, [0.5, -1.0, 0.25, 1.0, -0.5, 0.1], [0, 0, 0, 0, 0]).command
    assert not c.enabled and c.angle_rate == 0 and not np.any(c.stage_velocity)


def test_deadzone_edges():
    assert deadzone(0.1, 0.1) == 0.0
    assert deadzone(0.1 + 1e-9, 0.1) > 0.0
    assert deadzone(1.0, 0.1) == pytest.approx(1.0) and deadzone(-1.0, 0.1) == pytest.approx(-1.0)
    assert deadzone(-0.55, 0.1) == pytest.approx(-0.5)


def test_buttons_edge_triggered():
    m = TeleopMapper()
    ax = [0.0] * 6
    assert m.update(0.0, ax, [1, 0, 1, 0, 0]).mode_request == Mode.ORIENT
    assert m.update(0.01, ax, [1, 0, 1, 0, 0]).mode_request is None       # still held: no new request
    out = m.update(0.02, ax, [1, 0, 0, 1, 1])
    assert out.mode_request == Mode.ADVANCE and out.auto_orient_toggle
    assert not m.update(0.03, ax, [1, 0, 0, 1, 1]).auto_orient_toggle
    assert m.update(0.04, ax, [0, 1, 0, 0, 0]).mode_request == Mode.IDLE


@pytest.mark.parametrize("axes", [[1.0 + 1e-9, 0, 0, 0, 0, 0], [0, 0, 0, float("nan"), 0, 0],
                                  [0, 0, 0, 0, -1.5, 0], [0, 0, 0, 0, 0]])
def test_bad_axes_rejected(axes):
    m = TeleopMapper()
    with pytest.raises(ValueError, match="axes"):
        m.update(0.0, axes, [1, 0, 0, 0, 0])


def test_bounds_accepted_and_few_buttons_rejected():
    m = TeleopMapper()
    m.update(0.0, [1.0, -1.0, 0, 0, 0, 0], [1, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="buttons"):
        m.update(0.0, [0] * 6, [1, 0])


def test_silence_gives_zero_at_timeout():
    p = TeleopParams(timeout=0.1, deadzone=0.0)
    m = TeleopMapper(p)
    m.update(1.0, [0, 0, 0, 1.0, 0, 0], [1, 0, 0, 0, 0])
    assert m.command(1.0 + 0.1 - 1e-9).angle_rate == pytest.approx(p.scales["angle"])
    c = m.command(1.0 + 0.1 + 1e-9)
    assert not c.enabled and c.angle_rate == 0.0


CONFIG_DIR = os.path.join(os.path.dirname(__file__), "..", "config")
DEVICE_YAMLS = sorted(f for f in os.listdir(CONFIG_DIR) if f.startswith("teleop") and f.endswith(".yaml")
                      and f != "teleop_node.yaml")


@pytest.mark.parametrize("name", DEVICE_YAMLS)
def test_every_shipped_map_loads_and_rests_at_zero(name):
    # each shipped map: valid, its sizes derived from it, and a device at rest (sticks 0, triggers +1 = released,
    # ROS joy's sign) with the deadman held commands no motion; full deflection of each mapped axis moves exactly
    # its own command, by its scale
    p = TeleopParams.from_yaml(os.path.join(CONFIG_DIR, name))
    m = TeleopMapper(p)
    rest = [1.0 if i in p.trigger_axes else 0.0 for i in range(p.n_axes)]
    held = [0] * p.n_buttons
    held[p.enable_button] = 1
    c = m.update(0.0, rest, held).command
    assert c.enabled and c.angle_rate == c.feed_rate == c.stent_rate == 0.0 and not np.any(c.stage_velocity)
    for k, (cmd, idx) in enumerate(p.axes.items()):
        if idx < 0:
            continue
        ax = list(rest)
        ax[idx] = -1.0 if idx in p.trigger_axes else 1.0      # a trigger fully pressed reads -1
        c = m.update(0.01 * (k + 1), ax, held).command
        got = dict(stage_x=c.stage_velocity[0], stage_y=c.stage_velocity[1], stage_z=c.stage_velocity[2],
                   angle=c.angle_rate, feed=c.feed_rate, stent=c.stent_rate)
        assert got[cmd] == pytest.approx(p.scales[cmd]) and all(v == 0.0 for o, v in got.items() if o != cmd), \
            (name, cmd, got)


def test_the_xbox_triggers_released_give_zero_motion_and_an_undeclared_trigger_would_not():
    # issue: ROS joy reports released triggers as +1; the old fixed map sent axes 2 and 5 to stage z and the pusher
    p = TeleopParams.from_yaml(os.path.join(CONFIG_DIR, "teleop_xbox.yaml"))
    held = [0] * p.n_buttons
    held[p.enable_button] = 1
    axes = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    c = TeleopMapper(p).update(0.0, axes, held).command
    assert c.enabled and c.stent_rate == 0.0 and not np.any(c.stage_velocity)
    # the same axes mapped as plain axes (the hazard the trigger declaration removes): full speed
    naive = TeleopParams(axes=dict(stage_x=0, stage_y=1, stage_z=2, angle=3, feed=4, stent=5))
    c = TeleopMapper(naive).update(0.0, axes[:6], [1, 0, 0, 0, 0]).command
    assert c.stage_velocity[2] == pytest.approx(naive.scales["stage_z"]) and c.stent_rate == pytest.approx(
        naive.scales["stent"])
    # a trigger as a command's axis counts 0 released, 1 pressed
    t = TeleopParams(axes=dict(stage_x=-1, stage_y=-1, stage_z=-1, angle=-1, feed=5, stent=-1), trigger_axes=(5,),
                     deadzone=0.0)
    m = TeleopMapper(t)
    b = [1, 0, 0, 0, 0]
    assert m.update(0.1, [0.0, 0, 0, 0, 0, 1.0], b).command.feed_rate == 0.0                     # released
    assert m.update(0.2, [0.0, 0, 0, 0, 0, 0.0], b).command.feed_rate == pytest.approx(0.5 * t.scales["feed"])
    assert m.update(0.3, [0.0, 0, 0, 0, 0, -1.0], b).command.feed_rate == pytest.approx(t.scales["feed"])


def test_map_errors_are_named():
    with pytest.raises(ValueError, match="axis of its own"):
        TeleopParams(axes=dict(stage_x=0, stage_y=0))
    with pytest.raises(ValueError, match="unknown name"):
        TeleopParams(axes=dict(yaw=0))
    with pytest.raises(ValueError, match="scales.feed"):
        TeleopParams(scales=dict(feed=0.0))
    with pytest.raises(ValueError, match="used twice"):
        TeleopParams(buttons=dict(idle=0))          # the enable button's
    m = TeleopMapper(TeleopParams(buttons=dict(estop=7)))
    with pytest.raises(ValueError, match="need at least 8 buttons"):
        m.update(0.0, [0.0] * 6, [1, 0, 0, 0, 0])
    assert m.update(0.0, [0.0] * 6, [1, 0, 0, 0, 0, 0, 0, 1]).estop
