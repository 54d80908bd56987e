"""Node tests of ctr_force.force_node (in-process): observations made from an exact beam shape with a known load
(ctr_kinematics.beam) in a rotated clamp frame (exit angle != 0); the published force in frame O against the load;
rotation invariance; invalid -> valid=false; malformed observations dropped and counted."""
import math

import numpy as np
import pytest

from ctr_common.inputs import wire_through_hole
from ctr_msgs.msg import GuideWireObservation, TipForce
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ctr_common.node_util import SERVO_QOS
from ctr_force.force_node import ForceNode
from ctr_kinematics.beam import solve_cantilever
from ctr_kinematics.stent_robot import StentRobot

LENGTH = 5.0e-3
REL, N_TRUE = 0.35, 1.0           # relative tip angle [rad], Howell direction (inside the default prior interval)
EI = StentRobot.from_yaml().wire_EI


def rot(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def observation_of(node, pts, exit_angle, tip_angle, hole=None, inserted_length=None):
    """A valid observation (frame O) of the centreline pts (N, 2) [m] from A to B with the given angles [rad]; with
    ``hole`` (frame O [m]) and ``inserted_length`` [m], what vision's kinked fit saw of the hole."""
    m = GuideWireObservation()
    m.header.stamp = node.get_clock().now().to_msg()
    m.header.frame_id = "ctr_O"
    m.valid = True
    m.confidence = 1.0
    m.exit_angle, m.tip_angle = exit_angle, tip_angle
    m.exit.x, m.exit.y = (float(v) for v in pts[0])
    m.tip.x, m.tip.y = (float(v) for v in pts[-1])
    m.centerline_x, m.centerline_y = pts[:, 0].tolist(), pts[:, 1].tolist()
    m.hole_valid = hole is not None
    m.hole.x, m.hole.y = (float(v) for v in hole) if hole is not None else (math.nan, math.nan)
    m.inserted_length = float(inserted_length) if hole is not None else math.nan
    return m


def make_observation(node, exit_angle, exit_pt=(1.0e-3, 0.2e-3), rel=REL, n=N_TRUE):
    """Observation (frame O) of the exact cantilever clamped at exit_pt along exit_angle; and its F_O [N]."""
    cant = solve_cantilever(LENGTH, EI, rel, n)
    _, x, y = cant.shape(np.linspace(0.0, LENGTH, 64))
    pts = np.asarray(exit_pt) + np.column_stack([x, y]) @ rot(exit_angle).T
    return observation_of(node, pts, exit_angle, exit_angle + rel), rot(exit_angle) @ cant.force


def first_estimate(ros, pub, est, m):
    """Publish the observation m and wait for the node's first force/estimate."""
    pub.publish(m)
    ros.wait_until(lambda: est, 10.0, "an estimate")
    return est[0]


@pytest.fixture()
def force(ros):
    def make(**params):
        node = ros.add_node(ForceNode(context=ros.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()]))
        js = ros.publisher(JointState, "measured_js", SERVO_QOS)
        obs = ros.publisher(GuideWireObservation, "guidewire/observation")
        est = ros.collect(TipForce, "force/estimate")
        cf = ros.collect(WrenchStamped, "measured_cf")
        ros.wait_for_subscribers(js)
        ros.wait_for_subscribers(obs)
        ros.wait_until(lambda: node.count_subscribers("force/estimate") >= 1, 5.0, "estimate subscriber")
        m = JointState()
        m.header.stamp = ros.node.get_clock().now().to_msg()
        m.name, m.position = ["guide_wire", "angle_tube"], [LENGTH, 0.0]
        js.publish(m)
        ros.wait_until(lambda: node.joints.latest() is not None, 5.0, "measured_js at the node")
        return node, obs, est, cf
    return make


def normal_component(f, tip_angle):
    return float(np.asarray(f) @ np.array([-math.sin(tip_angle), math.cos(tip_angle)]))


def test_maximum_likelihood_force_in_frame_O_matches_the_load(ros, force):
    node, pub, est, cf = force(prior="none")
    m, f_true = make_observation(ros.node, 0.3)
    pub.publish(m)
    ros.wait_until(lambda: est and cf, 10.0, "an estimate")
    e = est[0]
    assert e.valid and e.header.stamp == m.header.stamp and e.header.frame_id == "ctr_O"
    f = np.array([e.force.x, e.force.y])
    # noise-free exact shape: the whole force is recovered (the fit is exact), in frame O after rotation
    np.testing.assert_allclose(f, f_true, rtol=0, atol=1e-4 * np.linalg.norm(f_true))
    assert e.direction == pytest.approx(N_TRUE, abs=1e-3)
    assert e.magnitude == pytest.approx(np.linalg.norm(f_true), rel=1e-4)
    assert e.magnitude == pytest.approx(abs(e.vertical) * math.hypot(1, e.direction), rel=1e-12)
    np.testing.assert_allclose([cf[0].wrench.force.x, cf[0].wrench.force.y], f, rtol=1e-12)
    assert cf[0].header.frame_id == "ctr_O" and cf[0].header.stamp == m.header.stamp
    cov = np.array(e.covariance).reshape(2, 2)
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    # the poorly observed direction is along the wire (near the tip tangent), in frame O
    w, v = np.linalg.eigh(cov)
    big = v[:, 1]
    assert abs(big @ np.array([math.cos(m.tip_angle), math.sin(m.tip_angle)])) > 0.8


def test_rotating_the_clamp_rotates_force_and_covariance(ros, force):
    node, pub, est, _ = force(prior="none", warm_start=False)
    m0, _ = make_observation(ros.node, 0.0, exit_pt=(0.0, 0.0))
    pub.publish(m0)
    ros.wait_until(lambda: len(est) == 1, 10.0, "estimate 1")
    m1, _ = make_observation(ros.node, 0.45, exit_pt=(0.8e-3, 0.3e-3))
    pub.publish(m1)
    ros.wait_until(lambda: len(est) == 2, 10.0, "estimate 2")
    f0, f1 = (np.array([e.force.x, e.force.y]) for e in est)
    c0, c1 = (np.array(e.covariance).reshape(2, 2) for e in est)
    r = rot(0.45)
    np.testing.assert_allclose(f1, r @ f0, rtol=0, atol=1e-6 * np.linalg.norm(f0))
    np.testing.assert_allclose(c1, r @ c0 @ r.T, rtol=1e-4, atol=1e-6 * np.abs(c0).max())
    assert est[1].direction == pytest.approx(est[0].direction, abs=1e-6)


def test_default_prior_normal_component_within_tolerance(ros, force):
    node, pub, est, _ = force()  # default: n_interval [tan 30 deg, tan 60 deg]
    m, f_true = make_observation(ros.node, 0.3)
    pub.publish(m)
    ros.wait_until(lambda: est, 10.0, "an estimate")
    e = est[0]
    assert e.valid
    f = np.array([e.force.x, e.force.y])
    fn_true = normal_component(f_true, m.tip_angle)
    # ctr_force.sensing's acceptance: the normal component within 3 % (test_sensing_noise.py)
    assert normal_component(f, m.tip_angle) == pytest.approx(fn_true, rel=0.03)
    assert math.tan(math.radians(30)) <= e.direction <= math.tan(math.radians(60))
    # the published fields are one consistent load: F_O = R(theta_L1) P (-n, 1)
    np.testing.assert_allclose(f, rot(0.3) @ (e.vertical * np.array([-e.direction, 1.0])), rtol=1e-12)
    assert e.magnitude == pytest.approx(np.linalg.norm(f), rel=1e-12)


def test_invalid_and_malformed_observations(ros, force):
    node, pub, est, cf = force()
    m, _ = make_observation(ros.node, 0.3)
    m.valid = False
    pub.publish(m)
    ros.wait_until(lambda: est, 5.0, "the invalid observation's estimate")
    e = est[0]
    assert not e.valid and e.header.stamp == m.header.stamp
    assert (e.force.x, e.force.y, e.force.z, e.magnitude, e.vertical, e.direction) == (0.0,) * 6
    # a straight wire: no contact -> valid=false, and measured_cf reports zero force
    s = np.linspace(0.0, LENGTH, 40)
    straight, _ = make_observation(ros.node, 0.3)
    straight.tip_angle = 0.3
    straight.centerline_x = (1.0e-3 + s * math.cos(0.3)).tolist()
    straight.centerline_y = (0.2e-3 + s * math.sin(0.3)).tolist()
    straight.tip.x, straight.tip.y = straight.centerline_x[-1], straight.centerline_y[-1]
    pub.publish(straight)
    ros.wait_until(lambda: len(est) == 2 and cf, 10.0, "the straight wire's estimate")
    assert not est[1].valid and (cf[0].wrench.force.x, cf[0].wrench.force.y) == (0.0, 0.0)
    assert node.invalid.counts["observation invalid"] == 1 and node.invalid.counts["no contact"] == 1
    # malformed: dropped (no output), counted
    bad = []
    for field, value in (("tip_angle", float("nan")), ("exit_angle", float("inf"))):
        b, _ = make_observation(ros.node, 0.3)
        setattr(b, field, value)
        bad.append(b)
    b, _ = make_observation(ros.node, 0.3)
    b.centerline_x = b.centerline_x[:-3]
    bad.append(b)
    b, _ = make_observation(ros.node, 0.3)
    b.header.stamp.sec -= 3
    bad.append(b)
    for b in bad:
        pub.publish(b)
    good, _ = make_observation(ros.node, 0.3)
    pub.publish(good)
    ros.wait_until(lambda: len(est) == 3, 10.0, "the good observation's estimate")
    assert est[2].valid and est[2].header.stamp == good.header.stamp
    assert node.diag.counter("guidewire/observation").counts == {"non_finite": 2, "bad_size": 1, "stale": 1}


def test_a_straight_wire_is_known_free_even_when_the_prior_cone_has_no_load_for_it(ros, force):
    # contact prior with the surface normal -y (the default): its friction cone holds no load that bends the wire
    # towards +y, so the prior itself raises for a wire on that side; the shape alone still says "no contact"
    # (the noise-free straight wire has zero normal force), which is published as measured_cf = 0 (the
    # controller's "force sensing lost" rule counts it as a known force)
    node, pub, est, cf = force(prior="contact")
    exit_angle, exit_pt = 0.3, np.array([1.0e-3, 0.2e-3])
    s = np.linspace(0.0, LENGTH, 64)
    pts = exit_pt + np.outer(s, [math.cos(exit_angle), math.sin(exit_angle)])
    pts[1:-1, 1] += 1e-7                          # a hair towards +y: the cone's far side (normal force ~ 0)
    m = GuideWireObservation(valid=True, confidence=1.0, exit_angle=exit_angle, tip_angle=exit_angle + 1e-5)
    m.header.stamp = ros.node.get_clock().now().to_msg()
    m.header.frame_id = "ctr_O"
    m.exit.x, m.exit.y = (float(v) for v in pts[0])
    m.tip.x, m.tip.y = (float(v) for v in pts[-1])
    m.centerline_x, m.centerline_y = pts[:, 0].tolist(), pts[:, 1].tolist()
    pub.publish(m)
    ros.wait_until(lambda: est, 10.0, "an estimate")
    assert not est[0].valid
    ros.wait_until(lambda: cf, 3.0, "measured_cf = 0 for the free wire")
    assert cf[0].wrench.force.x == 0.0 and cf[0].wrench.force.y == 0.0
    assert stamp_ns(cf[0].header) == stamp_ns(m.header)
    counts = node.invalid.counts
    assert counts.get("no contact", 0) == 1 and counts.get("estimate_force", 0) == 1, counts


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def test_hole_prior_in_orient_reads_a_transverse_tip_load(ros, force):
    # a cantilever loaded transversely at its tip (n = tan theta_L: F perpendicular to the tip tangent, the load a
    # hole carries; exact closed form, ctr_kinematics.beam).  The surface-contact prior (normal -y, the default)
    # has no load for a wire bent towards +y: invalid.  With controller/state in ORIENT the hole prior applies.
    from ctr_common.node_util import LATCHED_QOS
    from ctr_msgs.msg import ControllerState

    node, pub, est, cf = force(prior="contact", prior_in_vessel="hole", hole_friction=0.1)
    state_pub = ros.publisher(ControllerState, "controller/state", LATCHED_QOS)
    n_hole = math.tan(REL)
    m, f_true = make_observation(ros.node, 0.3, n=n_hole)
    assert abs(float(f_true @ [math.cos(0.3 + REL), math.sin(0.3 + REL)])) < 1e-12 * np.linalg.norm(f_true)
    pub.publish(m)
    ros.wait_until(lambda: est, 10.0, "an estimate without a controller state")
    assert not est[0].valid                      # the surface cone: nothing bends the wire this way
    ros.wait_for_subscribers(state_pub)
    state_pub.publish(ControllerState(mode=ControllerState.MODE_ORIENT))
    ros.wait_until(lambda: wire_through_hole(node._mode()), 5.0, "ORIENT at the force node")
    m, _ = make_observation(ros.node, 0.3, n=n_hole)
    pub.publish(m)
    ros.wait_until(lambda: len(est) >= 2, 10.0, "an estimate in ORIENT")
    e = est[1]
    assert e.valid
    # the posterior mean over the +-5.7 deg cone (mu 0.1): |F| within 0.5 % (1 / cos 5.7 deg - 1) of the truth
    assert e.magnitude == pytest.approx(float(np.linalg.norm(f_true)), rel=6e-3)
    assert abs(math.atan(e.direction) - REL) <= math.atan(0.1) + 1e-9
    # IDLE: the surface prior again
    state_pub.publish(ControllerState(mode=ControllerState.MODE_IDLE))
    ros.wait_until(lambda: not wire_through_hole(node._mode()), 5.0, "IDLE at the force node")


@pytest.mark.parametrize("mode", ["off", "fallback"])
def test_free_clamp_fallback_explains_a_wrong_exit_angle(ros, force, mode):
    # the exact cantilever (ctr_kinematics.beam), observed with its exit angle read 2 deg too high: with the
    # clamp fixed at that angle the shape has no tip-load explanation; the fallback turns the clamp back
    node, pub, est, cf = force(prior="none", free_clamp=mode)
    m, f_true = make_observation(ros.node, 0.3)
    m.exit_angle += math.radians(2.0)
    e = first_estimate(ros, pub, est, m)
    if mode == "off":
        assert not e.valid
        return
    assert e.valid and node.pipeline.counts.get("free_clamp") == 1 and e.reason == "free clamp"
    tip_dir = 0.3 + REL                         # the true tip tangent in frame O
    nu = np.array([-math.sin(tip_dir), math.cos(tip_dir)])
    fn_true = float(f_true @ nu)
    fn = float(np.array([e.force.x, e.force.y]) @ nu)
    var_n = float(nu @ np.asarray(e.covariance).reshape(2, 2) @ nu)
    assert abs(fn - fn_true) <= 3.0 * math.sqrt(var_n) and abs(fn - fn_true) <= 0.03 * abs(fn_true), \
        (fn, fn_true, math.sqrt(var_n))


@pytest.mark.parametrize("mode", ["off", "fallback"])
def test_through_hole_fallback_reads_the_load_at_the_hole_in_advance(ros, force, mode):
    # the wire as ctr_sim.world has it in the vessel: the exact cantilever A..H (ctr_kinematics.beam) loaded
    # transversely at H, then 1 mm straight beyond H, kinked 10 deg from the cantilever's end; the observed tip
    # angle is the straight part's.  The whole-wire fit cannot explain it; the fallback, in ADVANCE, can.
    from ctr_common.node_util import LATCHED_QOS
    from ctr_msgs.msg import ControllerState

    node, pub, est, cf = force(prior="none", prior_in_vessel="hole", through_hole=mode)
    state_pub = ros.publisher(ControllerState, "controller/state", LATCHED_QOS)
    ros.wait_for_subscribers(state_pub)
    state_pub.publish(ControllerState(mode=ControllerState.MODE_ADVANCE))
    ros.wait_until(lambda: wire_through_hole(node._mode()), 5.0, "ADVANCE at the force node")
    exit_angle, l_in, kink = 0.3, 1.0e-3, math.radians(-10.0)
    s_h = LENGTH - l_in
    cant = solve_cantilever(s_h, EI, REL, math.tan(REL))
    _, x, y = cant.shape(np.linspace(0.0, s_h, 60))
    body = np.column_stack([x, y])
    u = np.array([math.cos(REL + kink), math.sin(REL + kink)])
    tail = body[-1] + np.outer(np.linspace(0.0, l_in, 13)[1:], u)
    pts = np.asarray((1.0e-3, 0.2e-3)) + np.vstack([body, tail]) @ rot(exit_angle).T
    f_true = rot(exit_angle) @ cant.force
    e = first_estimate(ros, pub, est, observation_of(ros.node, pts, exit_angle, exit_angle + REL + kink))
    if mode == "off":
        assert not e.valid
        return
    assert e.valid and node.pipeline.counts["through_hole"] == 1 and e.reason == "through hole"
    assert np.array([e.force.x, e.force.y]) == pytest.approx(f_true, rel=0.02, abs=0.02 * np.linalg.norm(f_true))


def test_a_straight_wire_in_orient_skips_the_re_estimates(ros, force, monkeypatch):
    """A free wire oriented in mode I (ORIENT counts as in the vessel): the whole-wire fit explains the straight
    shape with no load (free; n at its bound), so neither the free clamp nor the through-hole search is run
    (they would only delay the stream); the wires of the two tests above still get them."""
    import ctr_force.pipeline as fn
    from ctr_common.node_util import LATCHED_QOS
    from ctr_msgs.msg import ControllerState

    calls = []
    for name in ("estimate_force_in_vessel", "estimate_force_free_clamp"):
        real = getattr(fn, name)
        monkeypatch.setattr(fn, name, lambda *a, _real=real, _name=name, **k: calls.append(_name) or _real(*a, **k))
    node, pub, est, cf = force(prior="none", prior_in_vessel="hole", through_hole="fallback", free_clamp="fallback")
    state_pub = ros.publisher(ControllerState, "controller/state", LATCHED_QOS)
    ros.wait_for_subscribers(state_pub)
    state_pub.publish(ControllerState(mode=ControllerState.MODE_ORIENT))
    ros.wait_until(lambda: wire_through_hole(node._mode()), 5.0, "ORIENT at the force node")
    exit_angle = 0.3
    pts = np.asarray((1.0e-3, 0.2e-3)) + np.outer(np.linspace(0.0, LENGTH, 64),
                                                  [math.cos(exit_angle), math.sin(exit_angle)])
    # vision's noise, 1 um (0.05 px) across the wire: n runs to its bound, as on the recorded free wire
    pts += np.outer(np.random.default_rng(0).normal(0.0, 1e-6, len(pts)), [-math.sin(exit_angle), math.cos(exit_angle)])
    e = first_estimate(ros, pub, est, observation_of(ros.node, pts, exit_angle, exit_angle + 1e-4))
    counts = node.pipeline.counts
    assert not e.valid and calls == [] and counts["through_hole"] == counts["free_clamp"] == 0
    ros.wait_until(lambda: cf, 3.0, "measured_cf = 0 for the free wire")
    assert cf[0].wrench.force.x == 0.0 and cf[0].wrench.force.y == 0.0


@pytest.mark.parametrize("mode", ["fallback", "every_frame"])
def test_a_wire_fed_on_far_reads_the_hole_load_only_with_every_frame(ros, force, mode):
    """The procedure's mode II: a 1.5 mm cantilever loaded transversely at H, 2 mm fed on straight with a 1 deg
    kink (exact cantilever, ctr_kinematics.beam; 1 um noise).  The whole-wire fit passes and reads the load ~70 %
    low, so "fallback" keeps it; "every_frame" takes the through-hole estimate (within 15 %), and says so."""
    from ctr_common.node_util import LATCHED_QOS
    from ctr_msgs.msg import ControllerState

    s_h, l_in, rel, kink = 1.5e-3, 2.0e-3, 0.1, math.radians(1.0)
    node, pub, est, cf = force(prior="none", prior_in_vessel="hole", through_hole=mode)
    state_pub = ros.publisher(ControllerState, "controller/state", LATCHED_QOS)
    ros.wait_for_subscribers(state_pub)
    state_pub.publish(ControllerState(mode=ControllerState.MODE_ADVANCE))
    ros.wait_until(lambda: wire_through_hole(node._mode()), 5.0, "ADVANCE at the force node")
    js = ros.publisher(JointState, "measured_js", SERVO_QOS)
    ros.wait_for_subscribers(js)
    m = JointState()
    m.header.stamp = ros.node.get_clock().now().to_msg()
    m.name, m.position = ["guide_wire", "angle_tube"], [s_h + l_in, 0.0]
    js.publish(m)
    ros.wait_until(lambda: abs(node.joints.latest()[1]["guide_wire"] - (s_h + l_in)) < 1e-12, 5.0, "the fed length")
    cant = solve_cantilever(s_h, EI, rel, math.tan(rel))
    _, x, y = cant.shape(np.append(np.arange(20e-6, s_h, 20e-6), s_h))
    body = np.column_stack([x, y])
    u = np.array([math.cos(rel + kink), math.sin(rel + kink)])
    pts = np.vstack([body, body[-1] + np.outer(np.arange(20e-6, l_in + 1e-12, 20e-6), u)])
    pts = pts + np.random.default_rng(0).normal(0.0, 1e-6, pts.shape)
    exit_angle = 0.3
    pts = np.asarray((1.0e-3, 0.2e-3)) + pts @ rot(exit_angle).T
    # vision saw the hole, 25 um off along the wire (its kinked fit: ~30 um RMS)
    hole = np.asarray((1.0e-3, 0.2e-3)) + rot(exit_angle) @ (body[-1] + 25e-6 * u)
    e = first_estimate(ros, pub, est, observation_of(ros.node, pts, exit_angle, exit_angle + rel + kink, hole=hole,
                                                     inserted_length=l_in - 25e-6))
    rel_err = e.magnitude / float(np.linalg.norm(cant.force)) - 1.0
    print(f"\n{mode}: |F| {e.magnitude * 1e3:.2f} mN for {np.linalg.norm(cant.force) * 1e3:.2f} mN ({rel_err:+.2f})")
    assert e.valid
    if mode == "fallback":
        assert rel_err < -0.4 and node.pipeline.counts["through_hole"] == 0 and e.reason == "whole wire"
    else:
        assert abs(rel_err) <= 0.15 and node.pipeline.counts["through_hole"] == 1 and e.reason == "through hole"


def test_a_free_clamp_with_an_unknown_delta_effect_is_not_published(ros, force, monkeypatch):
    # estimate_force_free_clamp returns an infinite normal-force variance when its slope is not finite: the node
    # must not publish that estimate (its covariance would be infinite); the fixed-clamp verdict stands
    import ctr_force.pipeline as fn
    from ctr_force import sensing

    def unknown_delta(*a, **k):
        res = sensing.estimate_force_free_clamp(*a, **k)
        return sensing.FreeClampResult(res.estimate, res.delta, res.delta_std, math.inf)

    monkeypatch.setattr(fn, "estimate_force_free_clamp", unknown_delta)
    node, pub, est, cf = force(prior="none", free_clamp="fallback")
    m, _ = make_observation(ros.node, 0.3)
    m.exit_angle += math.radians(2.0)              # the fixed clamp fails (as in the fallback test above)
    e = first_estimate(ros, pub, est, m)
    assert not e.valid and node.pipeline.counts["free_clamp"] == 0
    assert node.pipeline.failures.get("free clamp: delta's uncertainty not finite") == 1
    assert all(math.isfinite(v) for v in e.covariance)
