"""Node-level tests of ctr_sim.microscope_node: image/ground-truth stamps, image format, seeded repeatability, and
the picture against the ground truth and the closed-form geometry of docs/architecture.md (free wire: a straight line
from A = r_I (sin th1, 1 - cos th1) along the exit angle; the camera fixed to W, frame O shifted by the true stage)."""
import hashlib
import math
import os
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from ctr_msgs.msg import SimGroundTruth
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, JointState

from ctr_common.node_util import IMAGE_QOS, SERVO_QOS
from ctr_sim.microscope_node import MicroscopeNode

HERE = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(HERE, "..", "..", "ctr_kinematics", "config", "robot.yaml")) as fh:
    ROBOT = yaml.safe_load(fh)["robot"]
NAMES = ["stage_x", "stage_y", "stage_z", "angle_tube", "stent_pusher", "guide_wire"]
PX = 20e-6
U0, V0 = 60.0, 200.0
SMALL = dict(width_px=320, height_px=240, origin_u_px=U0, origin_v_px=V0, pixel_size_m=PX)


def start(ros, namespace="", **params):
    params = {**SMALL, **params}
    return ros.add_node(MicroscopeNode(context=ros.context, namespace=namespace,
                                       parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))


def stamp(m):
    return (m.header.stamp.sec, m.header.stamp.nanosec)


class JointFeeder:
    """Publishes sim/true_js (stamped now) on one or more namespaces every 5 ms while waiting."""

    def __init__(self, ros, namespaces=("",)):
        self.ros = ros
        self.pubs = [ros.publisher(JointState, f"{ns}/sim/true_js" if ns else "sim/true_js", SERVO_QOS)
                     for ns in namespaces]
        for p in self.pubs:
            ros.wait_for_subscribers(p)

    def publish(self, joints, names=None, values=None, stamp=None):
        m = JointState(name=list(joints) if names is None else names,
                       position=[float(joints[n]) for n in joints] if values is None else values)
        m.header.stamp = (stamp or self.ros.node.get_clock().now()).to_msg()
        for p in self.pubs:
            p.publish(m)

    def hold(self, joints, until, timeout, what):
        deadline = time.monotonic() + timeout
        while not until():
            assert time.monotonic() < deadline, f"timed out after {timeout} s waiting for {what}"
            self.publish(joints)
            time.sleep(0.005)


def joints(**kw):
    q = dict(stage_x=0.0, stage_y=0.0, stage_z=0.0, angle_tube=2.0e-3, stent_pusher=0.0, guide_wire=5.0e-3)
    q.update(kw)
    return q


def as_array(img):
    return np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.width)


def test_images_and_ground_truth_share_stamps_and_format(ros):
    start(ros, frame_rate_hz=10.0)
    imgs = ros.collect(Image, "microscope/image_raw", IMAGE_QOS)
    gts = ros.collect(SimGroundTruth, "sim/ground_truth")
    feed = JointFeeder(ros)
    time.sleep(0.3)
    assert not imgs and not gts  # nothing before the first true joints
    feed.hold(joints(), lambda: len(imgs) >= 6, 10.0, "6 images")
    time.sleep(0.1)
    gt_stamps = {stamp(g) for g in list(gts)}
    for im in list(imgs):
        assert im.encoding == "mono8" and im.header.frame_id == "ctr_camera"
        assert (im.height, im.width, im.step, len(im.data)) == (240, 320, 320, 240 * 320)
        assert stamp(im) in gt_stamps  # the ground truth of exactly this frame
    # one ground truth per sample used, by the 100 Hz tick or a frame (a loaded machine delays the timer: only
    # "several per frame" is checked; the rate is in the node's diagnostics); the image stamps are 1 / 10 Hz apart
    # (loose)
    t = np.array([s + 1e-9 * n for s, n in sorted(gt_stamps)])
    assert len(t) / (t[-1] - t[0]) > 25.0
    ti = np.array([s + 1e-9 * n for s, n in map(stamp, imgs)])
    assert 0.07 < np.median(np.diff(ti)) < 0.16
    assert all(g.header.frame_id == "ctr_O" for g in list(gts))


def test_ground_truth_and_images_carry_the_stamp_of_their_joints(ros):
    """The world is the world AT its joints' instant: every sim/ground_truth and image is stamped with the
    sim/true_js stamp it was computed from (stamped with the node's clock, an update after a stall of the node
    paired old joints with a newer true stage in the demo's report: single-sample mode I "drift" of 47-62 um).
    The joints are stamped 30 ms in the past here, so a node-clock stamp cannot pass for one of them.  The world
    is updated once per sample, by the 100 Hz tick or by a frame, never by both: one ground truth per update,
    each stamp once."""
    node = start(ros, frame_rate_hz=10.0)
    updates = []
    world_update = node.world.update

    def counted(joints, t=None):
        updates.append(t)
        return world_update(joints, t=t)

    node.world.update = counted
    imgs = ros.collect(Image, "microscope/image_raw", IMAGE_QOS)
    gts = ros.collect(SimGroundTruth, "sim/ground_truth")
    feed = JointFeeder(ros)
    sent = set()
    deadline = time.monotonic() + 10.0
    while len(imgs) < 4:
        assert time.monotonic() < deadline, "timed out waiting for 4 images"
        t = ros.node.get_clock().now() - Duration(seconds=0.03)
        msg_stamp = t.to_msg()
        sent.add((msg_stamp.sec, msg_stamp.nanosec))
        feed.publish(joints(), stamp=t)
        time.sleep(0.005)
    time.sleep(0.1)
    assert gts and all(stamp(g) in sent for g in list(gts))
    assert all(stamp(im) in sent for im in list(imgs))
    node.close()   # the camera stopped: no update after the counts below
    time.sleep(0.05)
    gt_stamps = [stamp(g) for g in list(gts)]
    assert len(set(gt_stamps)) == len(gt_stamps)   # no sample's ground truth twice
    assert len(set(updates)) == len(updates)   # no sample updated twice
    assert {stamp(im) for im in list(imgs)} <= set(gt_stamps)


def test_same_seed_gives_byte_identical_images(ros):
    for ns, seed in (("a", 7), ("b", 7), ("c", 8)):
        start(ros, namespace=ns, seed=seed, frame_rate_hz=10.0)
    got = {ns: ros.collect(Image, f"/{ns}/microscope/image_raw", IMAGE_QOS) for ns in "abc"}
    feed = JointFeeder(ros, ("/a", "/b", "/c"))
    feed.hold(joints(stage_y=-0.2e-3), lambda: all(len(v) >= 8 for v in got.values()), 15.0, "8 images each")
    h = {ns: [hashlib.sha256(bytes(m.data)).hexdigest() for m in list(v)] for ns, v in got.items()}
    # frame k of every node is a function of (seed, k, joint states): with constant joints the same seed gives the
    # same sequence (best-effort images may be missed, so compare as sets)
    common = set(h["a"]) & set(h["b"])
    assert len(common) >= 0.5 * min(len(h["a"]), len(h["b"])), (len(common), len(h["a"]), len(h["b"]))
    assert not set(h["c"]) & (set(h["a"]) | set(h["b"]))  # another seed: other stains and noise
    assert len(set(h["a"])) == len(h["a"])  # the noise is new every frame


def tip_pixel(gt, stage):
    """Independent camera model (docs/architecture.md Calibration, rotation 0, camera fixed to W): frame-O point + true
    stage position -> (u, v) = (u0 + x / px, v0 - y / px)."""
    def px(x, y):
        return U0 + (x + stage[0]) / PX, V0 - (y + stage[1]) / PX
    return px


@pytest.fixture
def far_tissue_scene(tmp_path):
    """The installed scene.yaml with the tissue moved out of reach (far below right): the wire stays free."""
    with open(os.path.join(HERE, "..", "config", "scene.yaml")) as fh:
        doc = yaml.safe_load(fh)
    doc["surface"]["point"] = [30.0e-3, -20.0e-3, 0.0]
    doc["vessel"]["entry"] = [30.0e-3, -20.0e-3, 0.0]
    p = tmp_path / "far_scene.yaml"
    p.write_text(yaml.safe_dump(doc))
    return str(p)


@pytest.mark.parametrize("stage", [(0.0, 0.0), (1.0e-3, -0.6e-3)])
def test_picture_and_ground_truth_agree_with_the_closed_form_free_wire(ros, stage, far_tissue_scene):
    start(ros, frame_rate_hz=10.0, width_px=400, height_px=300, scene_yaml=far_tissue_scene)
    imgs = ros.collect(Image, "microscope/image_raw", IMAGE_QOS)
    gts = ros.collect(SimGroundTruth, "sim/ground_truth")
    feed = JointFeeder(ros)
    q = joints(stage_x=stage[0], stage_y=stage[1], angle_tube=2.5e-3, guide_wire=2.0e-3)
    feed.hold(q, lambda: len(imgs) >= 2, 10.0, "2 images")
    im = imgs[-1]
    # the node publishes each frame's ground truth just after the frame: on a loaded machine the test's executor may
    # deliver the image first
    ros.wait_until(lambda: any(stamp(g) == stamp(im) for g in list(gts)), 5.0, "the frame's ground truth")
    gt = next(g for g in list(gts) if stamp(g) == stamp(im))
    # ground truth vs the closed form: A on the angle tube's arc, free wire straight along the exit angle
    r, th1 = ROBOT["angle_tube_radius"], q["angle_tube"] / ROBOT["angle_tube_radius"]
    np.testing.assert_allclose([gt.exit.x, gt.exit.y], [r * math.sin(th1), r * (1 - math.cos(th1))], atol=1e-12)
    th = gt.exit_angle
    assert 0.0 < th <= th1 and not gt.in_contact and not gt.punctured
    np.testing.assert_allclose(gt.tip_angle, th, atol=1e-9)
    np.testing.assert_allclose([gt.tip.x, gt.tip.y],
                               [gt.exit.x + q["guide_wire"] * math.cos(th), gt.exit.y + q["guide_wire"] * math.sin(th)],
                               atol=1e-9)
    assert (gt.tip_force.x, gt.tip_force.y) == (0.0, 0.0)
    # the picture: dark on the wire 0.15 mm back from the tip, bright 0.25 mm beside it and 0.25 mm beyond the tip
    a = as_array(im).astype(float)
    px = tip_pixel(gt, stage)
    t, n = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    tip = np.array([gt.tip.x, gt.tip.y])

    def grey(p):
        u, v = px(*p)
        return a[int(round(v)), int(round(u))]
    on_wire = min(grey(tip - 0.15e-3 * t + d * n) for d in (-10e-6, 0.0, 10e-6))
    assert on_wire < 100, on_wire
    for p in (tip - 0.15e-3 * t + 0.25e-3 * n, tip - 0.15e-3 * t - 0.25e-3 * n, tip + 0.25e-3 * t):
        assert grey(p) > 120, (p, grey(p))
    # the support tube ends at the true stage position: dark just behind it, bright just in front below the arc
    assert grey(np.array([-0.1e-3, 0.0])) < 100
    assert grey(np.array([0.1e-3, -0.6e-3])) > 120


def test_malformed_true_js_dropped_and_counted(ros):
    node = start(ros, frame_rate_hz=10.0)
    diag = ros.collect(DiagnosticArray, "diagnostics")
    gts = ros.collect(SimGroundTruth, "sim/ground_truth")
    from std_msgs.msg import Float64
    depths = ros.collect(Float64, "sim/stent_depth")
    wire_depths = ros.collect(Float64, "sim/wire_depth")
    feed = JointFeeder(ros)
    good = joints()
    feed.hold(good, lambda: len(gts) >= 3, 10.0, "ground truth")
    now = ros.node.get_clock().now()
    bad = [("non_finite", dict(names=NAMES, values=[0.0, 0.0, 0.0, 2e-3, math.nan, 5e-3])),
           ("missing_joint", dict(names=NAMES[:5], values=[0.0] * 5)),
           ("bad_size", dict(names=NAMES, values=[0.0] * 5)),
           ("stale", dict(names=None, values=None, stamp=now - Duration(seconds=2.0)))]
    for cause, kw in bad:
        feed.publish(good, **kw)
        ros.wait_until(lambda: node.diag.counter("sim/true_js").counts.get(cause, 0) >= 1, 3.0, cause)
    n0 = len(gts)
    feed.hold(good, lambda: len(gts) >= n0 + 5, 5.0, "ground truth after the bad ones")

    def counted():
        for arr in list(diag):
            for st in arr.status:
                v = {kv.key: kv.value for kv in st.values}
                if all(int(v.get(f"sim/true_js.dropped_{c}", 0)) >= 1 for c, _ in bad):
                    return True
        return False
    ros.wait_until(counted, 3.0, "the drops in diagnostics")
    assert all(math.isfinite(g.stent_position) for g in list(gts))
    # the world's delivery status (the demo's summary reads it): not delivered, stent not in a vessel
    last = [{kv.key: kv.value for kv in st.values}
            for arr in list(diag) for st in arr.status if "microscope" in st.name]
    assert last and last[-1]["stent_delivered"] == "false" and last[-1]["stent_depth_m"] == "nan"
    assert depths and all(math.isnan(d.data) for d in list(depths))   # with each world update: not in a vessel
    assert wire_depths and all(math.isnan(d.data) for d in list(wire_depths))   # and no hole punctured


# ---- the frame-W scene of the node (pure: no ROS) ------------------------------------------------------------
def test_world_scene_tissue_vessel_stent_and_stage_shift():
    from types import SimpleNamespace

    from ctr_sim.render import ImageDefects, MicroscopeRenderer, world_scene
    from ctr_sim.world import Scene as WorldScene
    from ctr_vision.segment import Calibration

    nrm = np.array([0.0, 1.0])  # flat tissue below y = -2 mm, outward normal +y
    sc = WorldScene.from_dict({
        "surface": {"point": [0.0, -2.0e-3, 0.0], "normal": [0.0, 1.0, 0.0], "friction": 0.3},
        "puncture": {"force_threshold": 0.01},
        "vessel": {"entry": [0.0, -2.0e-3, 0.0], "direction": [1.0, 0.0, 0.0], "diameter": 1.0e-3, "depth": 1.0e-3,
                   "friction_coefficient": 100.0},
        "bore": {"inner_diameter": 0.25e-3, "inner_pair_diameter": 0.2e-3, "deficit_gain": 0.0},
        "stent": {"length": 1.0e-3, "initial_position": 0.5e-3}})
    stage = np.array([0.5e-3, 0.4e-3, 0.0])
    wire_o = np.column_stack([np.linspace(1e-3, 3e-3, 20), np.full(20, 0.5e-3)])  # 2 mm straight, frame O
    state = SimpleNamespace(origin_in_world=stage, angle_tube_centerline=np.zeros((5, 2)), centerline=wire_o,
                            stent_position=1.5e-3)
    s = world_scene(state, sc, ROBOT)
    np.testing.assert_allclose(s.wire_centerline, wire_o + stage[:2])  # frame O -> W by the true stage position
    assert s.support_tube_end == (stage[0], stage[1]) and s.angle_tube_centerline is None  # zero-length tube
    assert (s.stent.start, s.stent.end) == (1.5e-3, pytest.approx(2.0e-3))  # clipped to the wire's end
    state.stent_position = 2.2e-3
    assert world_scene(state, sc, ROBOT).stent is None  # left the wire: not drawn
    # a curved wire (many chords): the clipped stent end must pass the renderer's own length check exactly
    phi = np.linspace(0.0, 0.7, 25)  # with 25 points a plain sum of the chords exceeds the cumulative one by 1 ulp
    curved = SimpleNamespace(origin_in_world=np.zeros(3), angle_tube_centerline=np.zeros((2, 2)), stent_position=1.3e-3,
                             centerline=1e-3 + 2.1e-3 * np.column_stack([np.sin(phi), 1 - np.cos(phi)]) / 0.7)
    MicroscopeRenderer(Calibration(PX, (20.0, 200.0)), 320, 240).render(world_scene(curved, sc, ROBOT))
    # an angle tube all but in (its first points coincide: the rod world's tube at a few nm of extension) is drawn
    # from its distinct points, and renders (the renderer refuses a tube without an exit tangent)
    tube = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [2e-6, 1e-7]])
    almost_in = SimpleNamespace(origin_in_world=stage, angle_tube_centerline=tube, centerline=wire_o,
                                stent_position=1.5e-3)
    s = world_scene(almost_in, sc, ROBOT)
    np.testing.assert_allclose(s.angle_tube_centerline, tube[[0, 3]] + stage[:2])
    MicroscopeRenderer(Calibration(PX, (20.0, 200.0)), 320, 240).render(s)
    # the picture (no defects): tissue on the -normal side, transmission from microscope.yaml; vessel axis 1 mm deep
    with open(os.path.join(HERE, "..", "config", "microscope.yaml")) as fh:
        cam = yaml.safe_load(fh)["microscope"]
    cal = Calibration(PX, (20.0, 60.0))
    ren = MicroscopeRenderer(cal, 320, 240, defects=ImageDefects.none(), tissue_texture=0.0,
                             tissue_transmission=cam["tissue_transmission"],
                             vessel_transmission=cam["vessel_transmission"])
    img = ren.render(s).astype(float)

    def grey(x, y):
        u, v = cal.to_pixel(np.array([x, y]))
        return img[int(round(v)), int(round(u))]
    outside = grey(4e-3, -2e-3 + 0.5e-3 * nrm[1])
    tissue = grey(4e-3, -2e-3 - 0.25e-3)  # between the surface and the vessel's top wall (0.5 mm deep)
    vessel = grey(4e-3, -2e-3 - 1.0e-3)
    np.testing.assert_allclose(tissue / outside, cam["tissue_transmission"], atol=0.01)
    np.testing.assert_allclose(vessel / outside, cam["tissue_transmission"] * cam["vessel_transmission"], atol=0.01)
    assert grey(*(wire_o[10] + stage[:2])) < 100 < grey(*(wire_o[10] + stage[:2] - [0.0, 0.3e-3]))
