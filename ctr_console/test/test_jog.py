"""ctr_console.jog: the page's jog messages, refused when malformed, and the Joy layout that the teleop node's own
mapper (ctr_control.teleop.TeleopMapper, every shipped map) turns back into exactly the jog asked for."""
import math
from pathlib import Path

import pytest

from ctr_console.jog import JogState, joy_layout, parse_message
from ctr_control.teleop import COMMANDS, TeleopMapper, TeleopParams

MAPS = sorted((Path(__file__).resolve().parents[2] / "ctr_control" / "config").glob("teleop*.yaml"))
MAPS = [m for m in MAPS if m.name != "teleop_node.yaml"]


def _command_of(out, name):
    c = out.command
    return {"angle": c.angle_rate, "feed": c.feed_rate, "stent": c.stent_rate, "stage_x": c.stage_velocity[0],
            "stage_y": c.stage_velocity[1], "stage_z": c.stage_velocity[2]}[name]


@pytest.mark.parametrize("path", MAPS, ids=lambda p: p.name)
def test_every_map_gives_back_the_jog(path):
    params = TeleopParams.from_yaml(path)
    for name in COMMANDS:
        for d in (1.0, -1.0, 0.5):
            axes, buttons = joy_layout(params, True, {name: d})
            out = TeleopMapper(params).update(0.0, axes, buttons)
            assert out.command.enabled or not params.require_enable_button
            idx = params.axes[name]
            if idx < 0 or (idx in params.trigger_axes and d * math.copysign(1, params.scales[name]) < 0):
                want = 0.0          # no axis for it, or a trigger asked to go below its rest
            else:
                dz = params.deadzone
                want = math.copysign((abs(d) - dz) / (1 - dz), d) * abs(params.scales[name])
            assert _command_of(out, name) == pytest.approx(want, rel=1e-9, abs=1e-15), (name, d)
            for other in COMMANDS:
                if other != name:
                    assert _command_of(out, other) == 0.0, (name, other)
        # deadman released: nothing moves, whatever is deflected
        axes, buttons = joy_layout(params, False, {name: 1.0})
        out = TeleopMapper(params).update(0.0, axes, buttons)
        assert all(_command_of(out, c) == 0.0 for c in COMMANDS)
        assert out.mode_request is None and not out.estop and not out.auto_orient_toggle


@pytest.mark.parametrize("text,why", [("{", "malformed JSON"), ("[1, 2]", "JSON object"), ('{"a": 1}', "type"),
                                      ("x" * 5000, "at most"), (b"\xff\xfe", "malformed JSON")])
def test_malformed_messages_are_refused_with_a_reason(text, why):
    with pytest.raises(ValueError, match=why):
        parse_message(text)


@pytest.mark.parametrize("msg,why", [({"type": "jog"}, "deadman"),
                                     ({"type": "jog", "deadman": True, "axes": {"stage_x": float("nan")}}, "finite"),
                                     ({"type": "jog", "deadman": True, "axes": {"stage_x": 1.5}}, "outside"),
                                     ({"type": "jog", "deadman": True, "axes": {"warp": 1}}, "unknown"),
                                     ({"type": "jog", "deadman": 1, "axes": {}}, "deadman"),
                                     ({"type": "jog", "deadman": True, "axes": {"feed": True}}, "finite")])
def test_bad_jogs_leave_the_state_as_it_was(msg, why):
    s = JogState(timeout=0.25)
    s.update(1.0, {"type": "jog", "deadman": True, "axes": {"feed": 0.5}})
    with pytest.raises(ValueError, match=why):
        s.update(1.1, msg)
    assert s.deadman and s.deflection == {"feed": 0.5} and s.received == 1.0


def test_a_silent_page_releases_the_deadman():
    s = JogState(timeout=0.25)
    s.update(10.0, {"type": "jog", "deadman": True, "axes": {"stage_x": 1.0}})
    assert s.active(10.2) and not s.active(10.26)
    s.update(10.3, {"type": "jog", "deadman": False})
    assert not s.active(10.3)
