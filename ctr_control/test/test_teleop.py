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
    p = TeleopParams(stage_scale=1e-3, angle_scale=0.2, feed_scale=2e-4, stent_scale=3e-4, deadzone=0.0)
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
    assert m.command(1.0 + 0.1 - 1e-9).angle_rate == pytest.approx(p.angle_scale)
    c = m.command(1.0 + 0.1 + 1e-9)
    assert not c.enabled and c.angle_rate == 0.0
