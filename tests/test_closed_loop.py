"""Issue 7 acceptance 2: closed-loop tip accuracy in mode I and mode II, through the REAL vision path (seeded
rendering with image defects -> GuideWireSegmenter -> observation and Jacobian 30 ms later), with the 0.2 mm stage
backlash and the bore-clearance exit-angle bias of the simulator (ctr_sim.closed_loop, ctr_sim.world).

Judged on ground truth in the world frame: the drift of the real tip from the controller's tip reference in mode I,
and the real tip's distance from the x_T line in mode II.  The manoeuvres are short (5.5 s of turning, 2 mm of feed)
to keep the CPU time small; the physics is not shortened.  Measured figures are printed (pytest -s) and reported."""
import dataclasses
import math
import sys

import numpy as np
import pytest

for _name in ("ctr_sim", "ctr_vision", "ctr_control", "ctr_force", "ctr_kinematics"):
    if getattr(sys.modules.get(_name), "__file__", None) is None:  # importlib-mode placeholders
        sys.modules.pop(_name, None)

from ctr_control.modes import Mode  # noqa: E402
from ctr_sim.closed_loop import ClosedLoop, ClosedLoopParams  # noqa: E402
from ctr_sim.world import Scene, World, default_scene_path  # noqa: E402

BOUND = 0.05e-3  # [m] issue 7: tip drift in mode I, lateral error in mode II
# tissue far below the wire: free-space manoeuvres (the seed's Sec. 6.1 mode I experiment, Fig. 17)
SCENE = dataclasses.replace(Scene.from_yaml(default_scene_path()), surface_point=np.array([0.0, -6e-3]),
                            vessel_entry=np.array([0.0, -6e-3]))
ORIENT_ON, ORIENT_OFF = 0.5, 6.0  # [s] full wire-angle rate (0.1 rad/s): the angle tube from 0 to its 30 deg limit


def orient_joystick(t):
    axes, buttons = [0.0] * 6, [1, 0, 0, 0, 0]
    if 0.3 <= t < 0.4:
        buttons[2] = 1  # ORIENT
    if ORIENT_ON <= t < ORIENT_OFF:
        axes[3] = 1.0
    return axes, buttons


def run_orient(**kw):
    cl = ClosedLoop(scene=SCENE, params=ClosedLoopParams(camera_origin_px=(330.0, 200.0), **kw))
    log = cl.run(orient_joystick, ORIENT_OFF + 0.3)
    return cl, log


@pytest.fixture(scope="module")
def orient_runs():
    # the seed's comparison: vision correction on / off, and its eq. 28 stage compensation (open loop as in the seed)
    cases = {"correction on": {}, "correction off": dict(correction=False),
             "eq. 28, correction off": dict(correction=False, compensation="seed_eq28")}
    runs = {name: run_orient(**kw) for name, kw in cases.items()}
    for name, (_cl, log) in runs.items():
        print(f"mode I drift, {name}: {log.orient_drift() * 1e3:.4f} mm")
    return runs


def test_orient_turns_the_wire_through_the_tube_range_on_real_vision(orient_runs):
    cl, log = orient_runs["correction on"]
    assert log.fault == "" and all(o.valid for o in log.observations)
    assert log.events[0][1] == "request ORIENT: accepted"
    tube = log.true_joints[-1, 3] / cl.robot.angle_tube_radius
    assert tube >= math.radians(29.5)   # the angle tube turned to its 30 deg limit
    # the bore-clearance deficit (ctr_sim.world) keeps the real wire below the tube angle: 27.07 deg measured
    assert math.radians(26.0) < log.tip_angle[-1] < tube


def test_orient_drift_ordering_matches_the_seeds_comparison(orient_runs):
    on = orient_runs["correction on"][1].orient_drift()
    off = orient_runs["correction off"][1].orient_drift()
    eq28 = orient_runs["eq. 28, correction off"][1].orient_drift()
    # measured (seed 0): 0.046 mm with correction, 0.250 mm without, 1.07 mm with eq. 28 open loop -- the seed's
    # hand-tuned diag(0.75, 1, 1) fits its bench, not this bore deficit (it scales the stage's x by 3/4)
    assert on < off < eq28
    assert off > 2.0 * on


def test_orient_drift_within_bound_with_vision_correction(orient_runs):
    """controller.yaml as shipped: the free-wire mode I gains (laws.FreeOrientGains: blend 0.8, kp 10/s,
    ki 20/s^2) hold the tip within the bound over the 30 deg turn (measured 0.046 mm)."""
    cl, log = orient_runs["correction on"]
    assert log.orient_drift() <= BOUND


def test_orient_drift_needs_the_free_wire_gains():
    """The same manoeuvre with the base gains everywhere (free_orient: null; blend 0.5, kp 4/s, ki 2/s^2, the
    gains of mode II and of contact): the blend and the correction lag the bore deficit's drift (~0.25 mm/s
    while the tube turns through its first 6 deg) and the tip leaves the bound (measured 0.094 mm)."""
    _, log = run_orient(controller_overrides=dict(free_orient=None))
    drift = log.orient_drift()
    print(f"mode I drift, base gains only: {drift * 1e3:.4f} mm")
    assert log.fault == ""
    assert drift > BOUND


def test_advance_two_millimetres_stays_on_the_vessel_line():
    q0 = dict(angle_tube=2.5e-3, guide_wire=3.0e-3)
    home = dict(stage_x=0.0, stage_y=0.0, stage_z=0.0, stent_pusher=0.0, **q0)
    cl0 = ClosedLoop(scene=SCENE)
    st = World(cl0.robot, SCENE).update(home)
    # x_T: the wire's real direction (the operator aligns the vessel direction with the wire on the image)
    x_t = np.array([math.cos(st.tip_angle), math.sin(st.tip_angle), 0.0])

    def joystick(t):
        axes, buttons = [0.0] * 6, [1, 0, 0, 0, 0]
        if 0.3 <= t < 0.4:
            buttons[3] = 1  # ADVANCE
        if 0.5 <= t < 5.0:
            axes[4] = 1.0   # full feed, 0.5 mm/s
        return axes, buttons

    cl = ClosedLoop(scene=SCENE, params=ClosedLoopParams(camera_origin_px=(150.0, 300.0), initial_joints=q0,
                                                         vessel_direction=x_t))
    log = cl.run(joystick, 5.3)
    assert log.fault == "" and all(o.valid for o in log.observations)
    adv = np.flatnonzero(log.mode == Mode.ADVANCE)
    feed = log.true_joints[adv[-1], 5] - log.true_joints[adv[0], 5]
    along = (log.tip_world[adv[-1]] - log.tip_world[adv[0]]) @ x_t[:2]
    lateral = log.advance_lateral_error(x_t)
    print(f"mode II: feed {feed * 1e3:.3f} mm, along x_T {along * 1e3:.3f} mm, lateral error {lateral * 1e3:.4f} mm")
    assert feed >= 2.0e-3 and along >= 1.95e-3
    assert lateral <= BOUND


def test_vision_measures_the_real_tip_through_the_encoder_frame(orient_runs):
    """The harness places frame O from the ENCODER stage (as the vision node): observation + encoder stage is the
    camera's measurement of the real tip, whatever the backlash between encoder and carriage."""
    _, log = orient_runs["correction on"]
    err = max(float(np.hypot(*(o.tip_world - o.true_tip_world))) for o in log.observations)
    play = float(np.max(np.abs(log.encoder[:, :2] - log.true_joints[:, :2])))
    print(f"vision tip error (world) max {err * 1e6:.1f} um while encoder - carriage reached {play * 1e6:.0f} um")
    assert play > 0.09e-3          # the backlash was really there (0.2 mm dead band, centred at the start)
    assert err < 25e-6             # ~1 px: the segmenter's accuracy, not the backlash


def test_x_t_is_the_operators_line_and_advance_waits_for_it():
    """Without the operator's line (and no vessel_direction in the params) the controller has no x_T and refuses
    ADVANCE for it; the script's ``operator: vessel_line_px`` step sets x_T to the line's direction through the
    harness camera's calibration (the vessel drawn at 30 deg in the picture here: u right, v down)."""
    from ctr_sim.joystick_script import JoystickScript

    press = lambda name, d=0.2: {"name": name, "duration": d, "buttons": ["deadman", name]}   # noqa: E731
    hold = {"name": "hold", "duration": 0.2, "buttons": ["deadman"]}
    line = [[200, 300], [200 + 173.2, 300 - 100]]        # 200 px long at 30 deg above the u axis
    base = [hold, press("mode_orient"), hold, press("mode_advance"), hold]
    marked = [hold, {"name": "mark", "duration": 0.2, "buttons": ["deadman"], "operator": {"vessel_line_px": line}},
              *base[1:]]
    for segs, expect in ((base, None), (marked, 30.0)):
        cl = ClosedLoop(scene=SCENE, params=ClosedLoopParams(fast_vision=True, camera_origin_px=(330.0, 200.0)))
        log = cl.run(JoystickScript.from_dict({"segments": segs}), 1.2)
        texts = [e for _, e in log.events]
        assert "request ORIENT: accepted" in texts, texts
        x_t = cl.core.machine.vessel_direction
        if expect is None:
            assert x_t is None
            refusal = "request ADVANCE: refused: ADVANCE needs a vessel direction x_T, and the operator has not set one"
            assert refusal in texts, texts
        else:
            assert math.degrees(math.atan2(x_t[1], x_t[0])) == pytest.approx(expect, abs=0.01)
            assert any(e.startswith("operator (mark): x_T = (0.8660, 0.5000, 0)") and e.endswith("accepted")
                       for e in texts), texts
            assert not any("needs a vessel direction" in e for e in texts), texts


def test_harness_is_deterministic_and_validates_its_input():
    def joystick(t):
        return [0.0, -0.5, 0.0, 0.0, 0.0, 0.0], [1, 0, 0, 0, 0]
    logs = [ClosedLoop(scene=SCENE, params=ClosedLoopParams(fast_vision=True, seed=3)).run(joystick, 0.5)
            for _ in range(2)]
    for field in ("encoder", "true_joints", "tip_world", "tip_estimate", "qdot"):
        np.testing.assert_array_equal(getattr(logs[0], field), getattr(logs[1], field))
    assert logs[0].true_joints[-1, 1] < -0.05e-3  # it moved (IDLE stage jog)
    with pytest.raises(ValueError, match="camera_period"):
        ClosedLoopParams(camera_period=0.0105)
    with pytest.raises(ValueError, match="latency"):
        ClosedLoopParams(latency=float("nan"))
    with pytest.raises(ValueError, match="through_hole"):   # the force pipeline's own check
        ClosedLoop(scene=SCENE, params=ClosedLoopParams(fast_vision=True, force_overrides={"through_hole": "magic"}))
    with pytest.raises(ValueError, match="unknown force parameter"):
        ClosedLoop(scene=SCENE, params=ClosedLoopParams(fast_vision=True, force_overrides={"thru_hole": "off"}))
    with pytest.raises(ValueError, match="duration"):
        ClosedLoop(scene=SCENE, params=ClosedLoopParams(fast_vision=True)).run(joystick, -1.0)
    with pytest.raises(ValueError, match="initial_joints"):
        ClosedLoop(scene=SCENE, params=ClosedLoopParams(initial_joints={"elbow": 0.0}))
