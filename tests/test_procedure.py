"""The whole scripted stent delivery (ctr_sim/config/demo_joystick.yaml, seed 000 Fig. 5 / Sec. 6.2) in the
deterministic closed-loop harness ctr_sim.closed_loop, with the fast (synthetic, noisy) vision path.

Everything is judged on the WORLD's ground truth (ctr_sim.world), not on what the controller believes: the wire
punctured the channel at its entry, was turned parallel to the vessel, advanced >= 2 mm along it, the stent lies
inside the vessel at its target depth after the wire left the hole, the controller never faulted, and the true tip
force stayed below the supervisor's limit in ADVANCE."""
import math
import sys

import numpy as np
import pytest
import yaml

for _name in ("ctr_sim", "ctr_vision", "ctr_control", "ctr_force", "ctr_kinematics"):
    if getattr(sys.modules.get(_name), "__file__", None) is None:  # importlib-mode placeholders
        sys.modules.pop(_name, None)

from ctr_common.config import config_file  # noqa: E402
from ctr_control.core import CoreParams  # noqa: E402
from ctr_control.modes import Mode  # noqa: E402
from ctr_sim.closed_loop import CONTROLLER_YAML, DEMO_JOYSTICK_YAML, procedure_settings, run_procedure  # noqa: E402
from ctr_sim.joystick_script import JoystickScript  # noqa: E402
from ctr_sim.world import default_scene_path  # noqa: E402


@pytest.fixture(scope="module", params=[(True, 0, "scene.yaml"), (True, 1, "scene.yaml"), (False, 0, "scene.yaml"),
                                        (True, 0, "scene_rod.yaml")],
                ids=lambda p: f"{'synthetic' if p[0] else 'rendered'}_vision_seed{p[1]}_{p[2].split('.')[0]}")
def run(request):
    """The procedure as the demo plays it (run_procedure's default: the demo's watching operator), for two
    seeds of the synthetic vision noise and once with rendered images and the real segmenter: one tuned seed is
    not a procedure (before the contact laws of ctr_control.core, seeds 1-3 left the wire jammed or out of the
    hole); and once on the independent world (scene_rod.yaml: ctr_sim.rod_world), whose mechanics the
    estimators do not share."""
    script = JoystickScript.from_yaml(DEMO_JOYSTICK_YAML)
    fast, seed, scene = request.param
    cl, log = run_procedure(scene_yaml=config_file("ctr_sim", scene), fast_vision=fast, seed=seed)
    with open(default_scene_path()) as fh:
        scene_doc = yaml.safe_load(fh)
    return cl, log, script, scene_doc


def test_procedure_fits_the_demo_budget(run):
    _, log, script, _ = run
    assert script.duration <= 90.0          # the ROS demo must finish in < 3 min with start-up
    # the watching operator played it to its end (its waits and the stent push's early end included) in time:
    # run_procedure stops when the script has ended, else at duration + max_pause_s
    assert log.t[-1] <= 90.0 and log.mode[-1] == Mode.IDLE


def test_every_mode_request_is_accepted_and_nothing_faults(run):
    _, log, _, _ = run
    assert log.fault == ""
    assert not np.any(log.mode == int(Mode.FAULT))
    requests = [text for _, text in log.events if text.startswith("request")]
    accepted = [text.split()[1].rstrip(":") for text in requests if text.endswith("accepted")]
    assert accepted == ["IDLE", "ORIENT", "ADVANCE", "IDLE"], log.events
    # the only refusals: ADVANCE pressed while auto-orient was still turning the wire (the operator presses again)
    refused = [text for text in requests if not text.endswith("accepted")]
    assert all(text.startswith("request ADVANCE: refused: wire not parallel") for text in refused), refused
    assert len(refused) <= 10, refused
    # the seed's order: IDLE (poke) -> ORIENT -> ADVANCE -> IDLE
    assert log.mode_order() == [Mode.IDLE, Mode.ORIENT, Mode.ADVANCE, Mode.IDLE]


def test_poke_punctures_the_channel_at_its_entry(run):
    cl, log, _, _ = run
    k = int(np.argmax(log.punctured))
    assert log.punctured[k] and log.mode[k] == Mode.IDLE  # by the stage poke, before mode I
    sc = cl.scene
    tangent = np.array([-sc.surface_normal[1], sc.surface_normal[0]])
    hole = log.hole_world[k]
    assert abs((hole - sc.surface_point) @ sc.surface_normal) < 1e-9          # on the agar surface
    assert abs((hole - sc.vessel_entry) @ tangent) <= 0.5 * sc.vessel_diameter  # over the channel
    # with the short wire, below its buckling load pi^2 EI / (4 l^2) (scene.yaml): the poke is physical
    l2 = log.true_joints[k, 5]
    assert sc.puncture_force < math.pi**2 * cl.robot.wire_EI / (4.0 * l2**2) / 3.0


def test_mode_one_turns_the_wire_parallel_to_the_vessel(run):
    cl, log, _, _ = run
    orient = log.mode == Mode.ORIENT
    last = np.flatnonzero(orient)[-1]
    target = math.atan2(cl.scene.vessel_direction[1], cl.scene.vessel_direction[0])
    # the wire's exit direction was turned by (nearly) the vessel angle, the tip stayed in the hole
    assert log.exit_angle[last] - log.exit_angle[np.flatnonzero(orient)[0]] > math.radians(20.0)
    assert log.punctured[orient].all()
    # ADVANCE was accepted, i.e. the estimate was within 2 deg; the true exit angle is limited by the bore deficit
    assert abs(log.tip_angle_estimate[last] - target) <= math.radians(2.0)


def test_mode_two_advances_the_wire_two_millimetres_along_the_vessel(run):
    """From the ADVANCE entry to the tip's farthest point along x_T (the retraction that follows is in ADVANCE
    too; the operator's waits shift the script's segments in time, so the stretch is found from the modes): at
    least 2 mm along the vessel, through the hole all the way, within 50 um of the x_T line (the tip's largest
    distance across it from where ADVANCE started)."""
    cl, log, script, _ = run
    xt = cl.scene.vessel_direction
    m = log.first_advance_stretch(xt)
    idx = np.flatnonzero(m)
    assert (log.tip_world[idx[-1]] - log.tip_world[idx[0]]) @ xt >= 2.0e-3   # the stretch ends at the farthest
    assert log.punctured[idx].all()
    lateral = log.advance_lateral_error(np.array([xt[0], xt[1], 0.0]), mask=m)
    assert lateral <= 0.05e-3
    if cl.scene.model != "elastica":
        # the independent world's channel is 1 mm wide and the relieved wire in it runs straight on from A through
        # the hole: the advance line (controller.yaml advance_line_tolerance) backs the stage off along -x_T until
        # that line keeps the tip within 30 um of x_T, and the relief moves it across by little; the stage moves
        # (the lateral figure measures control, not a held stage), and the tip stays between the channel's walls
        stage = log.true_joints[idx, :2] - log.true_joints[idx[0], :2]
        assert np.max(np.abs(stage[:, 0] * xt[1] - stage[:, 1] * xt[0])) <= 0.05e-3
        assert np.max(np.hypot(*stage.T)) >= 0.3e-3
        hole = log.hole_world[int(np.argmax(log.punctured))]
        depth = (log.tip_world[idx] - hole) @ cl.scene.surface_normal
        assert np.all(depth <= 1e-6) and np.all(depth >= -cl.scene.vessel_diameter - 1e-6)


def test_tip_force_stays_below_the_limit_in_advance(run):
    _, log, _, _ = run
    limit = CoreParams.from_yaml(CONTROLLER_YAML).supervisor.force_limit
    adv = log.mode == Mode.ADVANCE
    f = np.hypot(log.force_true[adv, 0], log.force_true[adv, 1])
    assert f.max() < limit, f"largest true tip force in ADVANCE {f.max():.4g} N >= limit {limit} N"


def test_contact_relief_spares_the_tissue_in_advance(run):
    """After the puncture, mode II with the force-guided relief (controller.yaml contact_relief): the true load
    on the tissue at most 1.5 mN on average and 3 mN at most while the wire is fed and pulled back, against
    6.3 mN through all of ADVANCE with the stage held."""
    _, log, _, _ = run
    adv = (log.mode == Mode.ADVANCE) & log.punctured
    f = np.hypot(log.force_true[adv, 0], log.force_true[adv, 1])
    assert f.size > 1000
    assert f.mean() <= 1.5e-3 and f.max() <= 3.0e-3, (f.mean(), f.max())


def test_stent_is_delivered_and_stays_after_retraction(run):
    cl, log, _, scene_doc = run
    ps = procedure_settings()
    assert not log.punctured[-1]               # the wire is out of the vessel
    assert log.stent_in_vessel[-1] and not log.stent_on_wire[-1]
    depth = log.stent_depth(cl.scene.vessel_direction)
    assert abs(depth - ps["target_depth"]) <= ps["target_tolerance"], depth
    assert cl.world.stent_delivered and cl.world.stent_depth == pytest.approx(depth, abs=1e-9)  # the demo's flag
    # the whole 1 mm stent lies inside the channel: proximal end past the hole, distal end within the drawn vessel
    assert depth > 0.0
    # it did not move while the wire was pulled back
    out = np.flatnonzero(~log.punctured & (log.t > log.first_time(log.punctured)))
    np.testing.assert_allclose(log.stent_world[out], np.broadcast_to(log.stent_world[-1], (len(out), 2)), atol=1e-12)


def test_the_demo_operators_line_is_the_scene_vessel_through_the_suites_calibration():
    """x_T is the operator's input: the demo script's line along the vessel on the microscope view, through the
    calibration the suite gives the joystick node, is scene.yaml's vessel direction within 0.5 deg (drawn to whole
    pixels, as by hand). That calibration is the microscope's, the vision node's and the console's, and the
    harness's camera (scene.yaml procedure.camera_origin_px); the suite's teleop sends no x_T of its own."""
    from ctr_sim.bringup import default_params_file
    from ctr_vision.segment import Calibration

    with open(default_params_file()) as fh:
        suite = yaml.safe_load(fh)
    with open(default_scene_path()) as fh:
        scene = yaml.safe_load(fh)
    assert "vessel_direction" not in suite["ctr_teleop"]["ros__parameters"]
    keys = ("pixel_size_m", "origin_u_px", "origin_v_px", "rotation_rad")
    cams = {node: tuple(float(suite[node]["ros__parameters"][k]) for k in keys)
            for node in ("ctr_microscope", "ctr_vision", "ctr_console", "ctr_joystick")}
    assert len(set(cams.values())) == 1, cams
    pixel, u0, v0, rotation = cams["ctr_joystick"]
    assert (u0, v0) == tuple(scene["procedure"]["camera_origin_px"])
    script = JoystickScript.from_yaml(DEMO_JOYSTICK_YAML)
    (line,) = [seg.vessel_line_px for seg in script.segments if seg.vessel_line_px is not None]
    x_t = Calibration(pixel, (u0, v0), rotation).direction_of_line(*line)
    want = np.asarray(scene["vessel"]["direction"], float)
    want /= np.linalg.norm(want)
    assert math.degrees(math.acos(min(1.0, float(x_t @ want)))) < 0.5
    # both ends of the line lie on the drawn vessel: within its radius of the axis (frame W = the camera's)
    axis = np.asarray(scene["vessel"]["entry"], float)[:2] - scene["vessel"]["depth"] * np.asarray(
        scene["surface"]["normal"], float)[:2]
    for p in Calibration(pixel, (u0, v0), rotation).to_frame(np.asarray(line, float)):
        off = p - axis
        assert abs(off[0] * want[1] - off[1] * want[0]) < scene["vessel"]["diameter"] / 2
