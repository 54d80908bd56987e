"""Node tests of ctr_vision.vision_node (in-process): frames rendered by ctr_sim.render of a known wire (exact beam
shape), placed in the picture by a stage offset; the observation against the rendered ground truth; rate limiting;
malformed images dropped and counted while good frames around them are processed."""
import math
import time

import numpy as np
import pytest

from ctr_msgs.msg import GuideWireObservation
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, JointState

from ctr_common.node_util import IMAGE_QOS, SERVO_QOS
from ctr_kinematics.beam import solve_cantilever
from ctr_kinematics.stent_robot import StentRobot
from ctr_sim.render import ImageDefects, MicroscopeRenderer, Scene
from ctr_vision.segment import Calibration
from ctr_vision.vision_node import VisionNode

PX = 20e-6
ORIGIN_W = (80.0, 380.0)          # pixel of the world origin (the node's default calibration)
STAGE = (0.5e-3, -0.3e-3)         # encoder stage position = true stage position here [m]
TH1 = 0.3                         # exit angle theta_L1 [rad]
REL, N_DIR, LENGTH = 0.25, 1.0, 5.0e-3   # relative tip angle [rad], load direction, free length [m]
# Accuracy bounds: 1 px for the tip (the brief); angles: the segmenter's evaluation goals
# (ctr_sim.vision_eval: tip angle p99 <= 1 deg, exit angle rms <= 0.5 deg), taken at 1 deg for one frame.
TIP_PX, TIP_DEG, EXIT_DEG = 1.0, 1.0, 1.0


@pytest.fixture(scope="module")
def truth():
    robot = StentRobot.from_yaml()
    r = robot.angle_tube_radius
    a = r * np.array([math.sin(TH1), 1 - math.cos(TH1)])
    _, x, y = solve_cantilever(LENGTH, robot.wire_EI, REL, N_DIR).shape(np.linspace(0, LENGTH, 200))
    c, s = math.cos(TH1), math.sin(TH1)
    pts = a + np.column_stack([c * x - s * y, s * x + c * y])
    # the renderer's camera sees frame O where the TRUE stage puts it
    o_px = Calibration(PX, ORIGIN_W).to_pixel(np.array(STAGE))
    cal = Calibration(PX, tuple(o_px))
    scene = Scene(wire_centerline=pts, angle_tube_angle=TH1, angle_tube_radius=r)
    frames = {}
    for name, defects in (("clean", ImageDefects.none()), ("default", None)):
        ren = MicroscopeRenderer(cal, defects=defects, seed=7)
        frames[name] = [ren.render(scene, frame=k) for k in range(3)]
    return dict(pts=pts, exit=pts[0], tip=pts[-1], tip_angle=TH1 + REL, frames=frames)


def image_msg(node, img, stamp=None, encoding="mono8"):
    m = Image()
    m.header.stamp = stamp or node.get_clock().now().to_msg()
    m.header.frame_id = "ctr_microscope"
    m.height, m.width = img.shape
    m.encoding = encoding
    m.step = img.shape[1]
    m.data = img.tobytes()
    return m


def joints_msg(node):
    m = JointState()
    m.header.stamp = node.get_clock().now().to_msg()
    m.name = ["stage_x", "stage_y", "stage_z", "angle_tube", "stent_pusher", "guide_wire"]
    m.position = [STAGE[0], STAGE[1], 0.0, TH1 * 9.5493e-3, 0.0, LENGTH]
    return m


@pytest.fixture()
def vision(ros):
    def make(**params):
        node = ros.add_node(VisionNode(context=ros.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()]))
        img_pub = ros.publisher(Image, "microscope/image_raw", IMAGE_QOS)
        js_pub = ros.publisher(JointState, "measured_js", SERVO_QOS)
        obs = ros.collect(GuideWireObservation, "guidewire/observation")
        overlays = ros.collect(Image, "guidewire/overlay", IMAGE_QOS)
        ros.wait_for_subscribers(img_pub)
        ros.wait_for_subscribers(js_pub)
        ros.wait_until(lambda: node.count_subscribers("guidewire/observation") >= 1, 5.0, "observation subscriber")
        return node, img_pub, js_pub, obs, overlays
    return make


def feed_joints(ros, node, js_pub):
    js_pub.publish(joints_msg(ros.node))
    ros.wait_until(lambda: node.joints.latest() is not None, 5.0, "measured_js at the node")


@pytest.mark.parametrize("kind", ["clean", "default"])
def test_observation_matches_rendered_truth(ros, vision, truth, kind):
    node, img_pub, js_pub, obs, overlays = vision(rate_hz=0.0)
    feed_joints(ros, node, js_pub)
    sent = []
    for img in truth["frames"][kind]:
        js_pub.publish(joints_msg(ros.node))
        m = image_msg(ros.node, img)
        sent.append(m.header.stamp)
        img_pub.publish(m)
        time.sleep(0.08)
    ros.wait_until(lambda: len(obs) >= 2, 10.0, "observations")
    for o in obs:
        assert o.header.frame_id == "ctr_O" and o.header.stamp in sent
        assert o.valid and 0.0 < o.confidence <= 1.0
        tip = np.array([o.tip.x, o.tip.y])
        assert np.linalg.norm(tip - truth["tip"]) / PX < TIP_PX
        assert abs(math.degrees(o.tip_angle - truth["tip_angle"])) < TIP_DEG
        assert abs(math.degrees(o.exit_angle - TH1)) < EXIT_DEG
        assert np.linalg.norm(np.array([o.exit.x, o.exit.y]) - truth["exit"]) / PX < 1.5
        cl = np.column_stack([o.centerline_x, o.centerline_y])
        # every observed centreline point lies on the rendered wire (distance to its dense polyline)
        d = np.min(np.linalg.norm(cl[:, None, :] - truth["pts"][None, :, :], axis=2), axis=1)
        assert np.max(d) / PX < 1.0
    ros.wait_until(lambda: overlays, 5.0, "an overlay")
    ov = overlays[0]
    assert ov.encoding == "bgr8" and ov.step == 3 * ov.width and len(ov.data) == ov.step * ov.height
    assert ov.header.stamp in sent


def test_rate_limited_to_about_10_hz(ros, vision, truth):
    node, img_pub, js_pub, obs, _ = vision(rate_hz=10.0, overlay_every=0)
    feed_joints(ros, node, js_pub)
    # 45 frames at 30 Hz in, on an absolute schedule (a relative sleep loop fell to ~24 Hz at load 5-7)
    n_in, t0 = 45, time.monotonic()
    for k in range(n_in):
        delay = t0 + k / 30 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        js_pub.publish(joints_msg(ros.node))
        img_pub.publish(image_msg(ros.node, truth["frames"]["clean"][k % 3]))
    time.sleep(0.3)
    stamps = [o.header.stamp.sec + 1e-9 * o.header.stamp.nanosec for o in obs]
    # ~10 Hz out: the observations' image stamps span (N - 1) periods of ~0.1 s (30 Hz frames: +- 1/30 s each)
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    # upper bound: the limit (+ stamp quantisation); lower bound loose: the 2 cores are shared with other jobs
    assert 5.0 <= rate <= 10.8, (rate, len(stamps))
    assert 8 <= len(obs) <= 17, len(obs)
    assert np.median(np.diff(stamps)) > 0.09  # the newest frame every ~0.1 s, not bursts
    assert node.worker.skipped >= n_in - len(obs) - 2


def test_malformed_images_dropped_and_counted(ros, vision, truth):
    node, img_pub, js_pub, obs, _ = vision(rate_hz=0.0, overlay_every=0)
    diags = ros.collect(DiagnosticArray, "diagnostics")
    good = truth["frames"]["clean"][0]
    # no measured_js yet: a well-formed message (accepted on its topic) whose frame cannot be processed
    img_pub.publish(image_msg(ros.node, good))
    ros.wait_until(lambda: node.diag.counter("frame_processing").counts.get("no_joints") == 1, 5.0,
                   "the no-joints drop")
    feed_joints(ros, node, js_pub)
    bad = []
    bad.append(image_msg(ros.node, good, encoding="rgb8"))
    m = image_msg(ros.node, good)
    m.step = m.width + 1
    bad.append(m)
    m = image_msg(ros.node, good)
    m.data = good.tobytes()[:-100]
    bad.append(m)
    m = image_msg(ros.node, good)
    m.height = m.width = m.step = 0
    m.data = b""
    bad.append(m)
    m = image_msg(ros.node, good)
    m.header.stamp.sec -= 2
    bad.append(m)
    m = image_msg(ros.node, good)
    m.header.stamp.sec += 2
    bad.append(m)
    sent_good = []
    for b in bad:  # a bad frame, then a good one whose observation we wait for
        js_pub.publish(joints_msg(ros.node))
        img_pub.publish(b)
        time.sleep(0.02)
        g = image_msg(ros.node, good)
        sent_good.append(g.header.stamp)
        img_pub.publish(g)
        ros.wait_until(lambda: len(obs) >= len(sent_good), 10.0, "the good frame's observation")
    topic = node.diag.counter("microscope/image_raw")
    assert topic.counts == {"encoding": 1, "bad_step": 1, "bad_size": 1, "empty": 1, "stale": 1, "future": 1}
    # each message counted once on its topic: 1 + 6 good frames accepted, the 6 bad ones dropped
    assert (topic.accepted, topic.dropped) == (1 + len(sent_good), len(bad))
    processing = node.diag.counter("frame_processing")
    assert processing.counts == {"no_joints": 1} and processing.accepted == len(sent_good)
    assert [o.header.stamp for o in obs] == sent_good and all(o.valid for o in obs)

    def has(key):
        return any(kv.key == key for d in diags for s in d.status for kv in s.values)
    ros.wait_until(lambda: has("microscope/image_raw.dropped_bad_step") and has("processing_ms_p95"), 3.0,
                   "diagnostics with drops and processing time")


def test_invalid_segmentation_is_published_not_dropped(ros, vision):
    node, img_pub, js_pub, obs, _ = vision(rate_hz=0.0, overlay_every=1)
    feed_joints(ros, node, js_pub)
    blank = np.full((480, 640), 200, np.uint8)  # no tube, no wire
    img_pub.publish(image_msg(ros.node, blank))
    ros.wait_until(lambda: obs, 5.0, "an observation")
    assert not obs[0].valid
    assert node.invalid.dropped == 1 and node.diag.counter("microscope/image_raw").dropped == 0


def frame_in_mode(ros, node, state_pub, js_pub, img_pub, img, mode, grows):
    """Publish controller/state ``mode`` (None: none) and wait until the node holds it, then a joint state and the
    frame ``img``; wait until the list ``grows`` gains an entry (a segmentation or an observation)."""
    from ctr_msgs.msg import ControllerState

    if mode is not None:
        state_pub.publish(ControllerState(mode=mode))
        ros.wait_until(lambda: node.mode_watch._mode is not None and node.mode_watch._mode[0] == mode, 5.0,
                       "the state at the node")
    n = len(grows)
    js_pub.publish(joints_msg(ros.node))
    img_pub.publish(image_msg(ros.node, img))
    ros.wait_until(lambda: len(grows) > n, 5.0, "the frame's result")


def test_load_in_vessel_fits_without_axial_load_in_orient_and_advance(ros, vision, truth, monkeypatch):
    """load_in_vessel "transverse": the segmenter is asked for the fit without axial load while controller/state
    says ORIENT or ADVANCE (the tip through the hole), with every load direction in IDLE and with no state."""
    from ctr_msgs.msg import ControllerState

    from ctr_common.node_util import LATCHED_QOS
    from ctr_vision import pipeline as vn

    calls = []
    real = vn.GuideWireSegmenter.segment

    def spy(self, image, axial_load=True, hole_hint=None):
        calls.append(axial_load)
        return real(self, image, axial_load=axial_load, hole_hint=hole_hint)
    monkeypatch.setattr(vn.GuideWireSegmenter, "segment", spy)
    node, img_pub, js_pub, obs, _ = vision(rate_hz=0.0, load_in_vessel="transverse")
    state_pub = ros.publisher(ControllerState, "controller/state", LATCHED_QOS)
    feed_joints(ros, node, js_pub)
    img = truth["frames"]["clean"][0]
    for mode, want in ((None, True), (ControllerState.MODE_ORIENT, False), (ControllerState.MODE_ADVANCE, False),
                       (ControllerState.MODE_IDLE, True)):
        frame_in_mode(ros, node, state_pub, js_pub, img_pub, img, mode, calls)
        assert calls[-1] is want, (mode, calls)
    with pytest.raises(ValueError, match="load_in_vessel"):
        VisionNode(context=ros.context, parameter_overrides=[Parameter("load_in_vessel", value="axial")])


def test_the_hole_is_published_in_advance_and_tracked_from_frame_to_frame(ros, vision):
    """A wire fed 1-2 mm on through a hole (ctr_sim.vision_eval.draw_through_hole_frame, the truth built with
    ctr_kinematics.beam), the controller in ADVANCE: the observation carries hole_valid, H within 70 um of the
    truth (frame O: the picture's H less the stage) and the inserted length within 70 um; the next frame (H
    kept in frame W as the search's start) finds the same hole to 3 px.  In IDLE the same frame carries no hole
    (hole_valid false, NaN fields)."""
    from ctr_msgs.msg import ControllerState

    from ctr_common.node_util import LATCHED_QOS
    from ctr_sim.vision_eval import draw_through_hole_frame, load_robot, wire_EI

    robot = load_robot()
    img, cal, _, _, hole, l_in = draw_through_hole_frame(np.random.default_rng(4), robot, wire_EI(robot),
                                                         inserted=(1e-3, 2e-3), with_hole=True)
    # the node's world calibration puts frame O (at the encoders' STAGE) where the frame's calibration has it
    u0, v0 = cal.origin_px[0] - STAGE[0] / PX, cal.origin_px[1] + STAGE[1] / PX
    node, img_pub, js_pub, obs, _ = vision(rate_hz=0.0, load_in_vessel="transverse", origin_u_px=u0,
                                           origin_v_px=v0)
    state_pub = ros.publisher(ControllerState, "controller/state", LATCHED_QOS)
    feed_joints(ros, node, js_pub)
    got = []
    for mode in (ControllerState.MODE_ADVANCE, ControllerState.MODE_ADVANCE, ControllerState.MODE_IDLE):
        frame_in_mode(ros, node, state_pub, js_pub, img_pub, img, mode, obs)
        got.append(obs[-1])
    first, second, idle = got
    assert first.valid and first.hole_valid, "no hole in ADVANCE"
    h1 = np.array([first.hole.x, first.hole.y])
    assert np.hypot(*(h1 - hole)) <= 70e-6 and abs(first.inserted_length - l_in) <= 70e-6, (h1, hole, l_in)
    assert second.hole_valid and np.hypot(second.hole.x - h1[0], second.hole.y - h1[1]) <= 3.1 * PX
    assert idle.valid and not idle.hole_valid
    assert math.isnan(idle.hole.x) and math.isnan(idle.hole.y) and math.isnan(idle.inserted_length)
