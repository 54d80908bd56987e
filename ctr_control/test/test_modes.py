"""Tests of ctr_control.modes: every guarded transition accepted at its bound and refused past it."""
import math

import pytest

from ctr_control.modes import Mode, ModeContext, ModeMachine

TOL = math.radians(2.0)
XT = (math.cos(0.3), math.sin(0.3), 0.0)


def ctx(**kw):
    base = dict(observation_valid=True, observation_age=0.05, tip_angle=0.3, inputs_healthy=True)
    base.update(kw)
    return ModeContext(**base)


def test_values_match_controller_state_msg():
    assert [Mode.IDLE, Mode.ORIENT, Mode.ADVANCE, Mode.FAULT] == [0, 1, 2, 3]


def test_orient_needs_fresh_valid_observation():
    m = ModeMachine(observation_max_age=0.3)
    ok, msg = m.request(Mode.ORIENT, context=ctx(observation_valid=False))
    assert not ok and "observation" in msg and m.mode == Mode.IDLE
    ok, _ = m.request(Mode.ORIENT, context=ctx(observation_age=0.3 + 1e-9))
    assert not ok
    ok, _ = m.request(Mode.ORIENT, context=ctx(observation_age=0.3 - 1e-9))
    assert ok and m.mode == Mode.ORIENT


def test_advance_needs_direction_and_parallel_wire():
    m = ModeMachine(parallel_tolerance=TOL)
    ok, msg = m.request(Mode.ADVANCE, None, ctx())
    assert not ok and "vessel direction" in msg
    ok, msg = m.request(Mode.ADVANCE, XT, ctx(tip_angle=0.3 + TOL + 1e-9))
    assert not ok and "parallel" in msg and m.mode == Mode.IDLE
    ok, _ = m.request(Mode.ADVANCE, XT, ctx(tip_angle=0.3 - TOL + 1e-9))
    assert ok and m.mode == Mode.ADVANCE
    assert m.vessel_direction == pytest.approx(XT)
    # zero keeps the current direction
    ok, _ = m.request(Mode.ADVANCE, (0.0, 0.0, 0.0), ctx())
    assert ok and m.vessel_direction == pytest.approx(XT)


def test_bad_direction_and_mode_refused():
    m = ModeMachine()
    assert not m.request(Mode.ADVANCE, (math.nan, 1, 0), ctx())[0]
    assert not m.request(Mode.ADVANCE, (0, 0, 1), ctx())[0]
    assert not m.request(7, None, ctx())[0]
    assert m.mode == Mode.IDLE


def test_fault_only_reset_to_idle_with_healthy_inputs():
    m = ModeMachine()
    m.request(Mode.ORIENT, XT, ctx())
    m.fault("estop")
    assert m.mode == Mode.FAULT and m.fault_reason == "estop"
    m.fault("later")
    assert m.fault_reason == "estop"
    for mode in (Mode.ORIENT, Mode.ADVANCE):
        ok, msg = m.request(mode, XT, ctx())
        assert not ok and "only a reset to IDLE" in msg
    ok, msg = m.request(Mode.IDLE, None, ctx(inputs_healthy=False, problem="measured_js stale"))
    assert not ok and "measured_js stale" in msg and m.mode == Mode.FAULT
    ok, _ = m.request(Mode.IDLE, None, ctx())
    assert ok and m.mode == Mode.IDLE and m.fault_reason == ""


def test_fault_request_and_changed_flag():
    m = ModeMachine()
    assert m.request(Mode.FAULT)[0] and m.mode == Mode.FAULT and m.changed


def test_the_wire_through_hole_modes_are_the_controllers_orient_and_advance():
    """ctr_common.inputs.wire_through_hole (the vision and force nodes' in-vessel rule) names the controller's own
    mode values: ctr_control.modes.Mode and ctr_msgs/ControllerState."""
    from ctr_msgs.msg import ControllerState

    from ctr_common.inputs import MODE_ADVANCE, MODE_ORIENT, wire_through_hole
    from ctr_control.modes import Mode

    assert (MODE_ORIENT, MODE_ADVANCE) == (Mode.ORIENT, Mode.ADVANCE)
    assert (MODE_ORIENT, MODE_ADVANCE) == (ControllerState.MODE_ORIENT, ControllerState.MODE_ADVANCE)
    assert [wire_through_hole(m) for m in (Mode.IDLE, Mode.ORIENT, Mode.ADVANCE, Mode.FAULT, None)] == \
        [False, True, True, False, False]
