"""Tests of ctr_sim.joystick_script: boundaries, ramps (against the hand-computed linear interpolation),
validation errors, and the shipped demo program."""

import os

import pytest
import yaml

from ctr_sim.joystick_script import AXIS_NAMES, BUTTON_NAMES, JoystickScript

HERE = os.path.dirname(os.path.abspath(__file__))
DEMO = os.path.join(HERE, "..", "config", "demo_joystick.yaml")

PROGRAM = {
    "segments": [
        {"name": "a", "duration": 1.0, "axes": {"stage_y": -0.5}, "buttons": ["deadman"]},
        {"name": "b", "duration": 2.0, "axes": {4: 0.0}, "axes_end": {4: 1.0}, "buttons": [0, "mode_advance"]},
        {"name": "c", "duration": 0.5, "axes": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]},
    ]
}


def script():
    return JoystickScript.from_dict(PROGRAM)


def test_boundaries_are_half_open():
    s = script()
    assert s.duration == pytest.approx(3.5)
    assert s.sample(0.0) == ([0.0, -0.5, 0.0, 0.0, 0.0, 0.0], [1, 0, 0, 0, 0])
    assert s.sample(0.999999)[0][1] == -0.5
    axes, buttons = s.sample(1.0)  # the boundary belongs to the next segment
    assert axes == [0.0] * 6 and buttons == [1, 0, 0, 1, 0]
    assert s.sample(3.0) == ([0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [0, 0, 0, 0, 0])
    assert s.sample(3.5) == ([0.0] * 6, [0] * 5)  # after the end: everything released
    assert s.sample(100.0) == ([0.0] * 6, [0] * 5)


def test_ramp_is_linear():
    s = script()
    for t in (1.0, 1.5, 2.0, 2.75, 2.999):
        assert s.sample(t)[0][4] == pytest.approx((t - 1.0) / 2.0, abs=1e-12)
        assert s.sample(t)[0][1] == 0.0


@pytest.mark.parametrize("mutate, match", [
    (lambda p: p["segments"][0].update(duration=-1.0), "duration must be > 0"),
    (lambda p: p["segments"][0].update(duration=0.0), "duration must be > 0"),
    (lambda p: p["segments"][0].update(duration=float("nan")), "finite"),
    (lambda p: p["segments"][0].update(axes={"stage_y": 1.5}), r"outside \[-1, 1\]"),
    (lambda p: p["segments"][1].update(axes_end={4: -1.01}), r"axes_end.*outside"),
    (lambda p: p["segments"][0].update(axes={"warp": 0.1}), "unknown name 'warp'"),
    (lambda p: p["segments"][0].update(axes={6: 0.1}), r"index 6 outside"),
    (lambda p: p["segments"][2].update(axes=[0.0] * 5), "needs 6 values"),
    (lambda p: p["segments"][0].update(buttons=["turbo"]), "unknown name 'turbo'"),
    (lambda p: p["segments"][0].update(colour="red"), "unknown keys"),
    (lambda p: p.update(segments=[]), "non-empty"),
    (lambda p: p["segments"][0].update(operator={"vessel_line_px": [[0, 0], [1]]}), "two finite pixel points"),
    (lambda p: p["segments"][0].update(operator={"vessel_line_px": [[0, 0], [1, float("nan")]]}), "finite"),
    (lambda p: p["segments"][0].update(operator={"vessel_angle": 0.5}), "expected a mapping of"),
    (lambda p: p["segments"][0].update(operator=[1, 2]), "expected a mapping of"),
])
def test_validation_errors(mutate, match):
    prog = yaml.safe_load(yaml.safe_dump(PROGRAM))
    mutate(prog)
    with pytest.raises(ValueError, match=match):
        JoystickScript.from_dict(prog)


def test_bad_yaml_and_bad_time(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("segments: [ {duration: 1.0\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        JoystickScript.from_yaml(str(bad))
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="top level"):
        JoystickScript.from_yaml(str(tmp_path / "list.yaml"))
    with pytest.raises(ValueError, match=">= 0"):
        script().sample(-0.1)
    with pytest.raises(ValueError, match="finite"):
        script().sample(float("nan"))


def test_demo_program_follows_the_seed_procedure():
    s = JoystickScript.from_yaml(DEMO)
    names = [seg.name for seg in s.segments]
    for step in ("approach", "poke", "orient", "advance", "stent_push", "wire_retract", "raise_stage"):
        assert step in names
    assert names.index("poke") < names.index("orient") < names.index("advance") < names.index("stent_push")
    # motion only with the deadman held; released at the end
    for seg in s.segments:
        if any(a != 0.0 for a in seg.axes_start + seg.axes_end):
            assert seg.buttons[BUTTON_NAMES.index("deadman")] == 1, seg.name
    assert s.sample(s.duration - 1e-6)[1][0] == 0
    # mode I turns the wire: by the wire-angle axis, or by the auto-orient button (eq. 25) pressed in ORIENT
    i_orient = names.index("orient")
    orient = s.segments[i_orient]
    by_axis = orient.axes_start[AXIS_NAMES.index("wire_angle")] != 0.0
    orient = s.segments[names.index("mode_orient"):i_orient]
    by_auto = any(seg.buttons[BUTTON_NAMES.index("auto_orient")] for seg in orient)
    assert by_axis or by_auto


def test_operator_inputs_are_given_once_as_their_segment_begins():
    """OperatorInputs: an operator line is due once when the script's clock is in its segment (a clock stopped
    there gives it once), again after the clock goes back (a loop), never for a segment jumped over."""
    prog = yaml.safe_load(yaml.safe_dump(PROGRAM))
    prog["segments"][1]["operator"] = {"vessel_line_px": [[409, 262], [626, 137]]}
    s = JoystickScript.from_dict(prog)
    line = ((409.0, 262.0), (626.0, 137.0))
    assert s.segments[1].vessel_line_px == line and s.segments[0].vessel_line_px is None
    inputs = s.operator_inputs()
    assert inputs.due(0.0) == [] and inputs.due(0.99) == []
    assert inputs.due(1.0) == [("b", line)]
    assert inputs.due(1.0) == [] and inputs.due(2.9) == [] and inputs.due(3.2) == [] and inputs.due(9.0) == []
    assert inputs.due(1.5) == [("b", line)]         # the clock went back (a looping script): given again
    jumped = s.operator_inputs()
    assert jumped.due(0.5) == [] and jumped.due(3.4) == [] and jumped.due(s.duration) == []


def test_demo_operator_marks_the_vessel_before_mode_i():
    """The demo's operator draws its line along the vessel before it asks for ORIENT and auto-orient (which need
    x_T), and only there."""
    s = JoystickScript.from_yaml(DEMO)
    names = [seg.name for seg in s.segments]
    marks = [k for k, seg in enumerate(s.segments) if seg.vessel_line_px is not None]
    assert marks == [names.index("operator_marks_vessel")]
    assert marks[0] < names.index("mode_orient") < names.index("auto_orient_on")


# ---- WatchfulPlayer: the script's clock stops while the controller holds, and a FAULT is reset ------------------
from ctr_common.contract import Mode  # noqa: E402
from ctr_sim.joystick_script import WatchfulPlayer  # noqa: E402

WATCH = {"segments": [
    {"name": "jog", "duration": 1.0, "axes": {"stage_y": -0.5}, "buttons": ["deadman"]},
    {"name": "orient", "duration": 0.2, "buttons": ["deadman", "mode_orient"]},
    {"name": "auto", "duration": 0.2, "buttons": ["deadman", "auto_orient"]},
    {"name": "turn", "duration": 2.0, "axes": {"wire_angle": 0.5}, "buttons": ["deadman"]},
]}
DT = 0.02


def _names(buttons):
    return {BUTTON_NAMES[i] for i, b in enumerate(buttons) if b}


def test_player_without_a_state_plays_the_script_as_written():
    s = JoystickScript.from_dict(WATCH)
    p = WatchfulPlayer(s, hold_reasons=["force sensing lost"], recover=True)
    for k in range(1, 150):
        axes, buttons, t = p.step(DT, None, "")
        assert t == pytest.approx(k * DT)
        assert (axes, buttons) == s.sample(t)
    assert p.paused_s == 0.0 and p.recoveries == 0


def test_player_loop_wraps_the_script_time_and_without_it_the_end_is_released():
    s = JoystickScript.from_dict(WATCH)
    n = int(round(s.duration / DT))
    looped, once = WatchfulPlayer(s, loop=True), WatchfulPlayer(s)
    for _ in range(n + 7):                  # 7 steps past the end
        _, _, t_loop = looped.step(DT)
        axes, buttons, t_once = once.step(DT)
    assert t_loop == pytest.approx(7 * DT, abs=1e-9) and t_loop < s.duration
    assert t_once == pytest.approx((n + 7) * DT) and not any(buttons) and not any(axes)


def test_player_clock_stops_only_for_the_listed_holds_and_at_most_max_pause():
    s = JoystickScript.from_dict(WATCH)
    p = WatchfulPlayer(s, hold_reasons=["force sensing lost"], max_pause_s=0.5, give_up=False)
    for _ in range(10):
        p.step(DT, Mode.IDLE, "")
    t_hold = p.t
    for _ in range(10):   # held: the stick stays where the script was, the clock stands
        axes, buttons, t = p.step(DT, Mode.IDLE, "backlash take-up on stage_y; force sensing lost: no force 0.8 s")
        assert t == t_hold and (axes, buttons) == s.sample(t_hold)
    for _ in range(10):   # a reason not listed does not stop it
        p.step(DT, Mode.IDLE, "acceleration saturation")
    assert p.t == pytest.approx(t_hold + 10 * DT) and p.paused_s == pytest.approx(10 * DT)
    for _ in range(40):   # 0.8 s more of the hold: the clock stands 0.3 s more (0.5 s in all), then plays on
        p.step(DT, Mode.IDLE, "force sensing lost")
    assert p.paused_s == pytest.approx(0.5, abs=1e-9) and p.t == pytest.approx(t_hold + 10 * DT + 0.5, abs=1e-9)
    assert p.gave_up == "" and p.give_ups == 0


def test_player_gives_up_when_its_pause_budget_is_spent():
    """give_up (default): the hold that would stop the clock past max_pause_s ends the procedure, everything
    released (deadman too) from then on, with the reason; with loop the script starts again, budget refilled."""
    s = JoystickScript.from_dict(WATCH)
    for loop in (False, True):
        p = WatchfulPlayer(s, hold_reasons=["force sensing lost"], max_pause_s=0.5, loop=loop)
        for _ in range(10):
            p.step(DT, Mode.IDLE, "")
        t_hold = p.t
        out = [p.step(DT, Mode.IDLE, "force sensing lost: no force 0.8 s") for _ in range(40)]
        # 0.5 s = 25 steps held at t_hold with the script's stick (deadman pressed), then given up at once
        assert all(t == t_hold and b == s.sample(t_hold)[1] and b[0] == 1 for _, b, t in out[:25])
        assert all(not any(a) and not any(b) for a, b, _ in out[25:]) or loop
        assert p.gave_up.startswith("max_pause_s (0.5 s) spent: held (force sensing lost") and p.give_ups >= 1
        if loop:   # a new round from the start, the budget refilled: held again for 0.5 s, then given up again
            assert p.give_ups == 1 and p.t == 0.0 and p.paused_s == pytest.approx(14 * DT, abs=1e-9)
        else:
            assert p.t >= s.duration and p.give_ups == 1
            axes, buttons, _ = p.step(DT, Mode.IDLE, "")   # stays given up: released, clock past the end
            assert not any(axes) and not any(buttons) and p.t >= s.duration
    # a FAULT that is not reset (recover off) holds the clock too, and gives up the same way
    f = WatchfulPlayer(s, max_pause_s=0.1)
    for _ in range(10):
        f.step(DT, Mode.FAULT, "measured_js stale")
    assert "FAULT: measured_js stale" in f.gave_up and f.t >= s.duration


def test_player_resets_a_fault_and_enters_the_scripts_mode_again():
    s = JoystickScript.from_dict(WATCH)
    p = WatchfulPlayer(s, hold_reasons=["force sensing lost"], recover=True, press_s=0.1)
    while p.t < 1.8:      # into "turn": ORIENT was pressed, then auto-orient (toggled on)
        p.step(DT, Mode.ORIENT, "")
    t_fault = p.t
    seq = []
    mode = Mode.FAULT
    for k in range(200):
        axes, buttons, t = p.step(DT, mode, "measured_js stale")
        entry = ("play" if t > t_fault else "recover", frozenset(_names(buttons)))
        names = entry[1]
        if not seq or seq[-1] != entry:
            seq.append(entry)
        if k == 20:
            mode = Mode.IDLE      # the reset reaches the controller after a while
        if "mode_orient" in names:
            mode = Mode.ORIENT
        if t > t_fault + 0.1:
            break
    presses = [names for phase, names in seq if phase == "recover"]
    # reset (mode_idle), wait with the deadman held, then ORIENT and the auto-orient toggle, each released again
    assert presses == [{"deadman", "mode_idle"}, {"deadman"}, {"deadman", "mode_orient"}, {"deadman"},
                       {"deadman", "auto_orient"}, {"deadman"}]
    assert seq[-1] == ("play", frozenset({"deadman"})) and p.recoveries == 1
    assert p.step(DT, Mode.ORIENT, "")[0] == s.sample(p.t)[0]     # the turn goes on where it stood


def test_player_presses_a_refused_reset_again_and_rejects_bad_arguments():
    s = JoystickScript.from_dict(WATCH)
    p = WatchfulPlayer(s, recover=True, press_s=0.1)
    idle_presses = 0
    prev = set()
    for _ in range(100):   # the controller stays in FAULT: the reset is pressed again every retry_s (1 s) + 0.1 s
        names = _names(p.step(DT, Mode.FAULT, "estop")[1])
        idle_presses += "mode_idle" in names and "mode_idle" not in prev
        prev = names
    assert idle_presses == 2 and p.recoveries == 1 and p.t == 0.0
    with pytest.raises(ValueError, match="press_s"):
        WatchfulPlayer(s, press_s=0.0)
    with pytest.raises(ValueError, match="retry_s"):
        WatchfulPlayer(s, retry_s=-1.0)
    with pytest.raises(ValueError, match="max_pause_s"):
        WatchfulPlayer(s, max_pause_s=float("nan"))
    with pytest.raises(ValueError, match="dt"):
        p.step(-1.0)


def test_player_waits_for_a_refused_mode_and_presses_it_again():
    """confirm_modes: at the end of the segment that pressed ORIENT the clock stops while the controller still
    shows IDLE (the request refused); the button is released and pressed again every retry_s; once the
    controller shows ORIENT the script plays on from there.  Without confirm_modes it plays as written."""
    s = JoystickScript.from_dict(WATCH)
    p = WatchfulPlayer(s, confirm_modes=True, press_s=0.1, retry_s=0.5)
    presses, prev, t_seen = 0, set(), []
    for _ in range(100):                       # 2 s, the controller refusing ORIENT throughout
        axes, buttons, t = p.step(DT, Mode.IDLE, "")
        names = _names(buttons)
        presses += "mode_orient" in names and "mode_orient" not in prev
        prev = names
        t_seen.append(t)
    end_orient = 1.2                           # jog 1.0 s + orient 0.2 s
    assert max(t_seen) < end_orient and max(t_seen) == pytest.approx(end_orient, abs=DT + 1e-9)
    # the script's own press, then one every retry_s + press_s (release) while waiting (~0.8 s of 2 s: 1-2 more)
    assert presses >= 2
    assert 0.0 < p.paused_s <= 2.0 - max(t_seen) + 1e-9       # stopped, and the re-presses take the rest
    for _ in range(10):                        # accepted: on to "auto"
        _, buttons, t = p.step(DT, Mode.ORIENT, "")
    assert t > end_orient and s.segments[s.segment_at(t)].name == "auto"
    plain = WatchfulPlayer(s)
    for _ in range(100):
        t = plain.step(DT, Mode.IDLE, "")[2]
    assert t == pytest.approx(2.0)


def test_player_confirms_the_mode_it_enters_again_after_a_reset():
    """recover + confirm_modes: the re-entry after a FAULT reset is refused (ORIENT needs a fresh observation,
    and the stall that faulted the loop also delayed vision): the clock stays stopped, the re-entry presses
    (ORIENT, then the auto-orient toggle) come again every retry_s, and once the controller shows ORIENT the
    turn plays on from where it stood.  (Before, the rest of the turn played in IDLE.)"""
    s = JoystickScript.from_dict(WATCH)
    p = WatchfulPlayer(s, recover=True, confirm_modes=True, press_s=0.1, retry_s=0.5)
    while p.t < 1.8:
        p.step(DT, Mode.ORIENT, "")
    t_fault = p.t
    p.step(DT, Mode.FAULT, "measured_js stale")          # the reset press starts
    orient_presses, auto_presses, prev, times = 0, 0, set(), []
    for _ in range(150):                                  # 3 s: IDLE after the reset, and ORIENT refused throughout
        axes, buttons, t = p.step(DT, Mode.IDLE, "refused: ORIENT needs a valid observation")
        names = _names(buttons)
        orient_presses += "mode_orient" in names and "mode_orient" not in prev
        auto_presses += "auto_orient" in names and "auto_orient" not in prev
        prev = names
        times.append(t)
        assert "mode_orient" in names or "auto_orient" in names or axes == [0.0] * len(axes)
    assert max(times) == t_fault                          # the clock never moved
    # the re-entry, then again every retry_s (0.5 s) after it ended (0.4 s of presses): 3 s -> 3-4 in all
    assert 3 <= orient_presses <= 4 and orient_presses - 1 <= auto_presses <= orient_presses   # (the last may be cut)
    for _ in range(25):                                   # (the presses under way are played out first)
        axes, buttons, t = p.step(DT, Mode.ORIENT, "")
    assert t > t_fault and axes == s.sample(t)[0]         # accepted: the turn goes on
    assert p.recoveries == 1


def test_player_gives_up_an_unconfirmed_mode_press_when_its_budget_is_spent():
    """confirm_modes with a 0.5 s budget: ORIENT pressed (segment 'orient') but the controller stays in IDLE; the
    clock stands at that segment's end while the press is repeated, then the procedure is given up."""
    s = JoystickScript.from_dict(WATCH)
    p = WatchfulPlayer(s, confirm_modes=True, press_s=0.1, retry_s=0.2, max_pause_s=0.5)
    out = [p.step(DT, Mode.IDLE, "refused: ORIENT needs a valid observation") for _ in range(150)]   # 3 s
    assert p.gave_up == "max_pause_s (0.5 s) spent: mode_orient not confirmed by the controller"
    ts = [t for _, _, t in out]
    assert max(t for t in ts if t < s.duration) < 1.2 + 1e-9       # never into 'auto' (1.2 s on) before it gave up
    assert not any(out[-1][0]) and not any(out[-1][1]) and p.t >= s.duration


def test_player_gives_up_a_refused_reentry_when_its_budget_is_spent():
    """recover + confirm_modes with a 1 s budget: a re-entry into ORIENT refused for longer ends the procedure,
    everything released, with the mode named in the reason."""
    s = JoystickScript.from_dict(WATCH)
    p = WatchfulPlayer(s, recover=True, confirm_modes=True, press_s=0.1, retry_s=0.5, max_pause_s=1.0)
    while p.t < 1.8:
        p.step(DT, Mode.ORIENT, "")
    p.step(DT, Mode.FAULT, "measured_js stale")
    out = [p.step(DT, Mode.IDLE, "refused: ORIENT needs a valid observation") for _ in range(250)]   # 5 s (the
    # presses do not count as pauses: about half of each 0.9 s retry cycle does)
    assert p.gave_up == "max_pause_s (1 s) spent: the controller did not re-enter mode_orient after a FAULT reset"
    assert not any(out[-1][0]) and not any(out[-1][1]) and p.t >= s.duration and p.recoveries == 1


def test_player_segment_until_a_condition():
    """A segment with `until`: it ends as soon as the condition is reported true (the clock jumps to its end),
    and when its time is up first the clock stops with the stick held at the segment's end until the condition
    comes (max_pause_s bounds it); without a report it plays as written."""
    prog = {"segments": [
        {"name": "push", "duration": 1.0, "axes": {"stent_pusher": 1.0}, "buttons": ["deadman"],
         "until": "stent_at_target"},
        {"name": "rest", "duration": 1.0, "buttons": ["deadman"]}]}
    s = JoystickScript.from_dict(prog)
    early = WatchfulPlayer(s)
    for k in range(10):
        axes, _, t = early.step(DT, Mode.IDLE, "", {"stent_at_target": k >= 5})
    assert s.segments[s.segment_at(t)].name == "rest" and axes[AXIS_NAMES.index("stent_pusher")] == 0.0
    assert t == pytest.approx(1.0 + 5 * DT)   # jumped to 1.0 s at the 6th step, then played on
    late = WatchfulPlayer(s, max_pause_s=0.6, give_up=False)
    for _ in range(100):                      # 2 s, never reached: 1 s played, then 0.6 s held, then on
        axes, _, t = late.step(DT, Mode.IDLE, "", {"stent_at_target": False})
        if t < 1.0:
            assert axes[AXIS_NAMES.index("stent_pusher")] == 1.0
    assert late.paused_s == pytest.approx(0.6, abs=1e-9) and t == pytest.approx(2.0 - 0.6, abs=1e-9)
    stops = WatchfulPlayer(s, max_pause_s=0.6)  # the default: gives up instead of pushing on blind
    for _ in range(100):
        axes, buttons, t = stops.step(DT, Mode.IDLE, "", {"stent_at_target": False})
    assert not any(axes) and not any(buttons) and t >= s.duration
    assert stops.gave_up.endswith("'stent_at_target' not reached in segment 'push'")
    blind = WatchfulPlayer(s)
    for _ in range(60):
        t = blind.step(DT, Mode.IDLE, "")[2]
    assert t == pytest.approx(1.2) and blind.paused_s == 0.0
    with pytest.raises(ValueError, match="until"):
        JoystickScript.from_dict({"segments": [{"duration": 1.0, "until": "tip_at_target"}]})


def test_demo_retract_pulls_the_wire_until_it_is_out_of_the_vessel():
    """The demo's wire_retract (demo_joystick.yaml) waits for the operator's wire_out_of_vessel: with the tip still
    in the hole when its 7.2 s are up, the wire and the pusher keep being pulled (-1) and the stage is not raised;
    once the tip is out, the next segment (mode IDLE, then the stage's rise) comes; out early, it ends early."""
    s = JoystickScript.from_yaml(DEMO)
    names = [seg.name for seg in s.segments]
    k = names.index("wire_retract")
    assert s.segments[k].until == "wire_out_of_vessel"
    start, end = s.segment_end(k - 1), s.segment_end(k)
    feed, pusher = AXIS_NAMES.index("wire_feed"), AXIS_NAMES.index("stent_pusher")
    late = WatchfulPlayer(s, max_pause_s=60.0)
    late.t = start
    for _ in range(int(round((end - start + 2.0) / DT))):    # 2 s past the segment's time, the tip still in
        axes, buttons, t = late.step(DT, Mode.ADVANCE, "", {"wire_out_of_vessel": False})
        assert axes[feed] == -1.0 and axes[pusher] == -1.0 and _names(buttons) == {"deadman"}
        assert s.segments[s.segment_at(t)].name == "wire_retract"
    assert late.paused_s == pytest.approx(2.0, abs=DT)
    axes, buttons, t = late.step(DT, Mode.ADVANCE, "", {"wire_out_of_vessel": True})
    assert s.segments[s.segment_at(t)].name == "mode_idle" and "mode_idle" in _names(buttons)
    assert axes[feed] == 0.0 and axes[pusher] == 0.0
    early = WatchfulPlayer(s)
    early.t = start
    for i in range(55):                                      # out after 1 s of pulling, then 5 steps on
        axes, buttons, t = early.step(DT, Mode.ADVANCE, "", {"wire_out_of_vessel": i >= 50})
    assert s.segments[s.segment_at(t)].name == "mode_idle" and t == pytest.approx(end + 5 * DT)
    assert early.paused_s == 0.0
