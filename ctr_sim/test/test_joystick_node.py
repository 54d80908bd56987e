"""Node-level tests of ctr_sim.joystick_node: the published Joy sequence against JoystickScript.sample at the
published times (the script's own player is tested in test_joystick_script.py), the end of the script, and the
clean exit of the process with exit_when_done."""
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from rclpy.parameter import Parameter
from sensor_msgs.msg import Joy

from ctr_sim.joystick_node import JoystickNode
from ctr_sim.joystick_script import JoystickScript

SCRIPT = {
    "segments": [
        {"name": "hold", "duration": 0.3, "buttons": ["deadman", "mode_idle"]},
        {"name": "ramp", "duration": 0.4, "axes": {"stage_y": -0.8, "wire_angle": 0.0},
         "axes_end": {"stage_y": 0.2, "wire_angle": 1.0}, "buttons": ["deadman"]},
        {"name": "steady", "duration": 0.2, "axes": {"wire_feed": 0.5}, "buttons": ["deadman", "mode_advance"]},
    ]
}


@pytest.fixture
def script_path(tmp_path):
    p = tmp_path / "script.yaml"
    p.write_text(yaml.safe_dump(SCRIPT))
    return str(p)


def stamp(m):
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


def test_joy_sequence_matches_script_at_published_times(ros, script_path):
    got = ros.collect(Joy, "joy")
    rate = 50.0
    node = ros.add_node(JoystickNode(context=ros.context, parameter_overrides=[
        Parameter("script", value=script_path), Parameter("rate_hz", value=rate),
        Parameter("start_delay_s", value=0.3)]))
    script = JoystickScript.from_dict(SCRIPT)
    ros.wait_until(node.done.is_set, 5.0, "the end of the script")
    time.sleep(0.2)  # nothing more may come
    msgs = list(got)
    t = np.array([stamp(m) for m in msgs]) - node.script_origin_s
    assert len(msgs) >= 0.7 * rate * script.duration  # a loaded machine may delay ticks, not lose many
    assert t.min() >= 0.0  # nothing before the (delayed) start
    assert np.all(np.diff(t) > 0)
    for ti, m in zip(t, msgs):
        axes, buttons = script.sample(ti)
        np.testing.assert_allclose(m.axes, axes, atol=1e-6)  # Joy axes are float32
        assert list(m.buttons) == buttons, ti
    # the last one is the all-released message at the end (deadman off), and nothing after it
    assert t[-1] >= script.duration and t[:-1].max() < script.duration
    assert not any(msgs[-1].axes) and not any(msgs[-1].buttons)
    # every segment was played (the comparison above covered ramps and button changes)
    played = {script.segment_at(ti) for ti in t[:-1]}
    assert played == {0, 1, 2}


def test_loop_restarts_the_script(ros, script_path):
    got = ros.collect(Joy, "joy")
    node = ros.add_node(JoystickNode(context=ros.context, parameter_overrides=[
        Parameter("script", value=script_path), Parameter("rate_hz", value=50.0), Parameter("loop", value=True)]))
    script = JoystickScript.from_dict(SCRIPT)
    ros.wait_until(lambda: got and stamp(got[-1]) - node.script_origin_s > script.duration + 0.35, 5.0,
                   "the second pass")
    assert not node.done.is_set()
    for m in list(got):
        axes, buttons = script.sample((stamp(m) - node.script_origin_s) % script.duration)
        np.testing.assert_allclose(m.axes, axes, atol=1e-6)
        assert list(m.buttons) == buttons


def test_wait_for_start_publishes_nothing_until_joystick_start(ros, script_path):
    from std_srvs.srv import Trigger

    got = ros.collect(Joy, "joy")
    node = ros.add_node(JoystickNode(context=ros.context, parameter_overrides=[
        Parameter("script", value=script_path), Parameter("rate_hz", value=50.0),
        Parameter("wait_for_start", value=True), Parameter("start_delay_s", value=0.1)]))
    client = ros.node.create_client(Trigger, "joystick/start")
    assert client.wait_for_service(timeout_sec=5.0)
    time.sleep(0.5)  # 25 ticks: none may publish before the start
    assert not got and not node.done.is_set()

    def start():
        fut = client.call_async(Trigger.Request())
        ros.wait_until(fut.done, 5.0, "the answer of joystick/start")
        return fut.result()

    t_call = node.get_clock().now().nanoseconds * 1e-9
    first = start()
    assert first.success, first.message
    assert 0.1 <= node.script_origin_s - t_call < 0.1 + 1.0  # the call's time + start_delay_s (a slow answer)
    again = start()
    assert not again.success and "started already" in again.message
    ros.wait_until(node.done.is_set, 5.0, "the end of the script")
    # the final all-released Joy is published just before done is set: wait for its delivery too
    ros.wait_until(lambda: len(got) > 0 and not any(got[-1].buttons) and not any(got[-1].axes), 2.0, "the last Joy")
    t = np.array([stamp(m) for m in list(got)]) - node.script_origin_s
    assert t.min() >= 0.0 and t[-1] >= JoystickScript.from_dict(SCRIPT).duration


def test_process_exits_with_code_zero_when_done(node_procs, script_path):
    proc = node_procs.start("ctr_sim", "joystick_node",
                            parameters={"script": script_path, "exit_when_done": True, "rate_hz": 50.0})
    deadline = time.monotonic() + 20.0
    while proc.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not proc.alive(), "joystick_node did not exit at the end of its script:\n" + proc.log()
    assert proc.popen.returncode == 0, proc.log()
    assert "script finished after" in proc.log()


def test_bad_script_is_a_clear_error(ros, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({"segments": [{"duration": -1.0}]}))
    with pytest.raises(ValueError, match="duration must be > 0"):
        JoystickNode(context=ros.context, parameter_overrides=[Parameter("script", value=str(p))])


def _play_until(ros, tmp_path, axis: str, value: float, until: str, topic: str, waiting, done: float):
    """A node playing a 0.2 s segment (``axis`` at ``value``, ``until``) then a 0.3 s rest, with watch_controller:
    ``topic`` (std_msgs/Float64) is published at each of ``waiting``'s values for 0.6 s (the axis must stay at
    ``value`` past the segment's time), then at ``done`` until the script ends (the rest must have released it)."""
    from std_msgs.msg import Float64

    from ctr_sim.joystick_script import AXIS_NAMES

    p = tmp_path / "until.yaml"
    p.write_text(yaml.safe_dump({"segments": [
        {"name": "wait", "duration": 0.2, "axes": {axis: value}, "buttons": ["deadman"], "until": until},
        {"name": "rest", "duration": 0.3, "buttons": ["deadman"]}]}))
    got = ros.collect(Joy, "joy")
    pub = ros.node.create_publisher(Float64, topic, 10)
    node = ros.add_node(JoystickNode(context=ros.context, parameter_overrides=[
        Parameter("script", value=str(p)), Parameter("watch_controller", value=True),
        Parameter("max_pause_s", value=10.0)]))
    k = AXIS_NAMES.index(axis)
    for depth in waiting:
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:
            pub.publish(Float64(data=depth))
            time.sleep(0.02)
    n_wait = len(got)
    assert n_wait > 20 and all(m.axes[k] == pytest.approx(value) for m in list(got)[5:]) and not node.done.is_set()

    def ended():
        pub.publish(Float64(data=done))
        return node.done.is_set()
    ros.wait_until(ended, 5.0, f"the script's end after {until}")
    rest = [m for m in list(got)[n_wait:] if m.buttons and m.buttons[0]]
    assert rest and rest[-1].axes[k] == 0.0       # the next segment played: the axis released


def test_until_segment_pushes_until_the_stent_depth_reaches_the_target(ros, tmp_path):
    """watch_controller and a segment with `until: stent_at_target`: the pusher axis stays on past the segment's
    time while sim/stent_depth is short of scene.yaml's target, and the next segment comes once it is reached."""
    from ctr_sim.world import Scene, default_scene_path

    target = Scene.from_yaml(default_scene_path()).stent_target_depth
    _play_until(ros, tmp_path, "stent_pusher", 1.0, "stent_at_target", "sim/stent_depth", (0.5 * target,) * 2,
                target)


def test_until_segment_pulls_until_the_wire_depth_shows_the_tip_out_of_the_hole(ros, tmp_path):
    """A segment with `until: wire_out_of_vessel`: the feed axis stays at -1 past the segment's time while
    sim/wire_depth has the tip in the hole (+0.3 mm) or at its lip (0.05 mm out), and the next segment comes once
    the tip is 0.2 mm out (past the world's 0.1 mm margin)."""
    _play_until(ros, tmp_path, "wire_feed", -1.0, "wire_out_of_vessel", "sim/wire_depth", (0.3e-3, -0.05e-3),
                -0.2e-3)


def test_the_operator_gives_up_when_its_pause_budget_is_spent(ros, tmp_path):
    """A segment `until: stent_at_target` that never comes, with a 0.3 s pause budget: the node stops the script
    (done), its last Joy releases everything (deadman too) and the diagnostics say why (WatchfulPlayer give_up)."""
    from std_msgs.msg import Float64

    from ctr_sim.joystick_script import AXIS_NAMES
    from ctr_sim.world import Scene, default_scene_path

    target = Scene.from_yaml(default_scene_path()).stent_target_depth
    p = tmp_path / "never.yaml"
    p.write_text(yaml.safe_dump({"segments": [
        {"name": "push", "duration": 0.2, "axes": {"stent_pusher": 1.0}, "buttons": ["deadman"],
         "until": "stent_at_target"},
        {"name": "retract", "duration": 5.0, "axes": {"stent_pusher": -1.0}, "buttons": ["deadman"]}]}))
    from diagnostic_msgs.msg import DiagnosticArray

    got = ros.collect(Joy, "joy")
    diags = ros.collect(DiagnosticArray, "diagnostics")
    pub = ros.node.create_publisher(Float64, "sim/stent_depth", 10)
    node = ros.add_node(JoystickNode(context=ros.context, parameter_overrides=[
        Parameter("script", value=str(p)), Parameter("watch_controller", value=True),
        Parameter("max_pause_s", value=0.3)]))

    def given_up():
        pub.publish(Float64(data=0.5 * target))   # short of the target, always
        return node.done.is_set()
    ros.wait_until(given_up, 5.0, "the give-up")
    # published at once (a demo's joystick exits right after; its 1 Hz status would come too late for the report)
    ros.wait_until(lambda: any(st.message.startswith("gave up") for a in list(diags) for st in a.status), 0.5,
                   "the give-up on diagnostics")
    assert node.player.gave_up.endswith("'stent_at_target' not reached in segment 'push'")
    level, text, values = node._status()
    assert text.startswith("gave up: max_pause_s (0.3 s) spent") and values["give_ups"] == 1
    ros.wait_until(lambda: len(got) > 0 and not any(got[-1].buttons), 2.0, "the released Joy")
    last = got[-1]
    assert not any(last.axes) and not any(last.buttons)
    k = AXIS_NAMES.index("stent_pusher")
    assert not any(m.axes[k] < 0.0 for m in got)   # the next segment (the retract) never played blind
    assert node.player.t >= node.script.duration


def test_the_operators_line_goes_to_set_mode_as_x_t_and_is_sent_again_until_accepted(ros, tmp_path):
    """A segment with ``operator: vessel_line_px``: the node sends controller/set_mode with x_T = the line's
    direction through its calibration (rotated camera: the line drawn along +u is x_O at -rotation) and the mode
    IDLE (no controller state known); a refusal is answered by sending it again about a second later, and nothing
    more is sent once it was accepted."""
    import math

    from ctr_msgs.srv import SetMode

    calls = []

    def serve(request, response):
        calls.append((time.monotonic(), int(request.mode),
                      (request.vessel_direction.x, request.vessel_direction.y, request.vessel_direction.z)))
        response.accepted = len(calls) >= 2
        response.message = "IDLE" if response.accepted else "refused: a test"
        return response

    ros.node.create_service(SetMode, "controller/set_mode", serve)
    p = tmp_path / "mark.yaml"
    p.write_text(yaml.safe_dump({"segments": [
        {"name": "mark", "duration": 0.2, "buttons": ["deadman"],
         "operator": {"vessel_line_px": [[100, 200], [300, 200]]}},
        {"name": "rest", "duration": 2.5, "buttons": ["deadman"]}]}))
    rotation = 0.3
    node = ros.add_node(JoystickNode(context=ros.context, parameter_overrides=[
        Parameter("script", value=str(p)), Parameter("rotation_rad", value=rotation),
        Parameter("start_delay_s", value=0.5)]))
    ros.wait_until(node.done.is_set, 8.0, "the end of the script")
    assert len(calls) == 2, calls
    assert 0.8 <= calls[1][0] - calls[0][0] <= 1.6
    for _, mode, x_t in calls:
        assert mode == 0
        np.testing.assert_allclose(x_t, (math.cos(-rotation), math.sin(-rotation), 0.0), atol=1e-12)
    status = node._status()[2]
    assert status["operator_inputs"] == 2 and status["vessel_direction"].startswith("(0.9553, -0.2955")
