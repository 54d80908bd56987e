"""Node tests of ctr_kinematics.jacobian_node (in-process): the published Jacobian against StentRobot and against
independent central finite differences of StentRobot.forward; measured_cp = encoder stage + observed tip;
malformed input dropped and counted."""
import math

import numpy as np
import pytest


from ctr_msgs.msg import CtrJacobian, GuideWireObservation, TipForce
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from ctr_common.node_util import SERVO_QOS
from ctr_common.inputs import JointHistory
from ctr_kinematics.jacobian_node import JacobianNode
from ctr_common.contract import JOINT_NAMES
from ctr_kinematics.stent_robot import StentRobot, force_to_load, load_to_force
from ctr_common.validate import InputError

JOINTS = dict(stage_x=1.2e-3, stage_y=-0.7e-3, stage_z=0.3e-3, angle_tube=3.0e-3, stent_pusher=1.0e-3,
              guide_wire=5.0e-3)
LOAD = (1.2e-3, 1.0)  # (P [N], n) in the clamp frame at A


def joint_msg(node, q, stamp=None):
    m = JointState()
    m.header.stamp = stamp or node.get_clock().now().to_msg()
    m.name = list(q)
    m.position = [float(v) for v in q.values()]
    return m


def observation_msg(node, pose, stamp=None):
    m = GuideWireObservation()
    m.header.stamp = stamp or node.get_clock().now().to_msg()
    m.header.frame_id = "ctr_O"
    m.valid = True
    m.confidence = 0.9
    m.exit_angle, m.tip_angle = float(pose.exit_angle), float(pose.tip_angle)
    m.exit.x, m.exit.y = (float(v) for v in pose.exit)
    m.tip.x, m.tip.y = (float(v) for v in pose.tip)
    m.centerline_x = pose.centerline[:, 0].tolist()
    m.centerline_y = pose.centerline[:, 1].tolist()
    return m


def fd_jacobian(robot, q, load_fn, h=1e-7):
    """Central differences of B (forward kinematics) over every joint; load_fn(q) gives the clamp-frame load."""
    J = np.zeros((3, 6))
    for j, name in enumerate(JOINT_NAMES):
        qp, qm = dict(q), dict(q)
        qp[name] += h
        qm[name] -= h
        bp, bm = (robot.forward(x, tip_load=load_fn(x)).tip_world for x in (qp, qm))
        J[:, j] = (bp - bm) / (2 * h)
    return J


@pytest.fixture()
def setup(ros):
    def make(**params):
        node = ros.add_node(JacobianNode(context=ros.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()]))
        pubs = dict(js=ros.publisher(JointState, "measured_js", SERVO_QOS),
                    obs=ros.publisher(GuideWireObservation, "guidewire/observation"),
                    force=ros.publisher(TipForce, "force/estimate"))
        jac = ros.collect(CtrJacobian, "kinematics/jacobian")
        cp = ros.collect(PoseStamped, "measured_cp")
        ros.wait_for_subscribers(pubs["js"])
        ros.wait_for_subscribers(pubs["obs"])
        ros.wait_until(lambda: pubs["obs"].get_subscription_count() >= 1 and node.count_publishers(
            "kinematics/jacobian") >= 1, 5.0, "graph")
        return node, pubs, jac, cp
    return make


def send(ros, node, pubs, q, obs_msg):
    pubs["js"].publish(joint_msg(ros.node, q))
    ros.wait_until(lambda: node.joints.latest() is not None, 5.0, "measured_js at the node")
    pubs["obs"].publish(obs_msg)


def test_frozen_shape_jacobian_matches_robot_and_finite_differences(ros, setup):
    node, pubs, jac, cp = setup()
    robot = StentRobot.from_yaml(enforce_limits=False)
    truth = robot.forward(JOINTS, tip_load=LOAD)
    obs = observation_msg(ros.node, truth)
    send(ros, node, pubs, JOINTS, obs)
    ros.wait_until(lambda: jac and cp, 5.0, "a Jacobian and a tip pose")
    m = jac[0]
    assert list(m.joint_names) == list(JOINT_NAMES) and (m.rows, m.cols) == (3, 6)
    assert m.header.frame_id == "ctr_O" and m.header.stamp == obs.header.stamp
    J = np.array(m.data).reshape(3, 6)
    # 1. the library at the same observed state
    ref = robot.jacobian(robot.pose_from_observation(truth.exit, truth.tip, truth.exit_angle, truth.tip_angle,
                                                     truth.centerline, joints=JOINTS))
    np.testing.assert_allclose(J, ref, rtol=0, atol=1e-14)
    # 2. independent: frozen shape = the clamp-frame load carried with the clamp -> finite differences of
    # forward() at a fixed clamp-frame load for every column but guide_wire, whose frozen-shape column is
    # the tip tangent (cos theta_L2, sin theta_L2, 0) (seed eq. 20's Leibniz step)
    fd = fd_jacobian(robot, JOINTS, lambda q: LOAD)
    keep = [0, 1, 2, 3, 4]
    np.testing.assert_allclose(J[:, keep], fd[:, keep], rtol=0, atol=1e-6)
    th2 = truth.tip_angle
    np.testing.assert_allclose(J[:, 5], [math.cos(th2), math.sin(th2), 0.0], atol=1e-14)
    # measured_cp: encoder stage + observed tip; orientation about z by theta_L2
    p = cp[0]
    assert p.header.frame_id == "ctr_world" and p.header.stamp == obs.header.stamp
    np.testing.assert_allclose([p.pose.position.x, p.pose.position.y, p.pose.position.z],
                               [JOINTS["stage_x"] + truth.tip[0], JOINTS["stage_y"] + truth.tip[1],
                                JOINTS["stage_z"]], atol=1e-15)
    np.testing.assert_allclose(p.pose.position.x, truth.tip_world[0], atol=1e-15)
    np.testing.assert_allclose([p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                                p.pose.orientation.w], [0, 0, math.sin(th2 / 2), math.cos(th2 / 2)], atol=1e-15)


def test_straight_wire_guide_wire_column_is_finite_difference(ros, setup):
    node, pubs, jac, _ = setup()
    robot = StentRobot.from_yaml(enforce_limits=False)
    truth = robot.forward(JOINTS)  # unloaded: frozen shape and constant force coincide
    send(ros, node, pubs, JOINTS, observation_msg(ros.node, truth))
    ros.wait_until(lambda: jac, 5.0, "a Jacobian")
    J = np.array(jac[0].data).reshape(3, 6)
    np.testing.assert_allclose(J, fd_jacobian(robot, JOINTS, lambda q: None), rtol=0, atol=1e-6)


def test_constant_force_jacobian_holds_the_frame_O_force(ros, setup):
    node, pubs, jac, _ = setup(assumption="constant_force")
    robot = StentRobot.from_yaml(enforce_limits=False)
    truth = robot.forward(JOINTS, tip_load=LOAD)
    f_o = load_to_force(*LOAD, truth.exit_angle)
    fm = TipForce()
    fm.header.stamp = ros.node.get_clock().now().to_msg()
    fm.header.frame_id = "ctr_O"
    fm.valid = True
    fm.direction = LOAD[1]
    ros.wait_for_subscribers(pubs["force"])
    pubs["force"].publish(fm)
    ros.wait_until(lambda: node.diag.counter("force/estimate").accepted == 1, 5.0, "force estimate at the node")
    send(ros, node, pubs, JOINTS, observation_msg(ros.node, truth))
    ros.wait_until(lambda: jac, 5.0, "a Jacobian")
    J = np.array(jac[0].data).reshape(3, 6)
    # independent: finite differences of forward() with the tip force fixed in frame O (the clamp turns
    # with l_I, so its clamp-frame load is re-derived for every perturbed joint vector)
    fd = fd_jacobian(robot, JOINTS,
                     lambda q: force_to_load(f_o, robot.forward(q).exit_angle))
    np.testing.assert_allclose(J, fd, rtol=0, atol=2e-6)
    assert node.step.counts["constant_force_fallbacks"] == 0


def test_malformed_input_is_dropped_and_counted(ros, setup):
    node, pubs, jac, _ = setup()
    diags = ros.collect(DiagnosticArray, "diagnostics")
    robot = StentRobot.from_yaml(enforce_limits=False)
    truth = robot.forward(JOINTS, tip_load=LOAD)
    bad_js = joint_msg(ros.node, dict(JOINTS, angle_tube=float("nan")))
    pubs["js"].publish(bad_js)
    ros.wait_until(lambda: node.diag.counter("measured_js").counts.get("non_finite") == 1, 5.0, "NaN joint drop")
    # no joints yet -> observation dropped
    pubs["obs"].publish(observation_msg(ros.node, truth))
    ros.wait_until(lambda: node.diag.counter("guidewire/observation").counts.get("no_joints") == 1, 5.0,
                   "no-joints drop")
    pubs["js"].publish(joint_msg(ros.node, JOINTS))
    ros.wait_until(lambda: node.joints.latest() is not None, 5.0, "joints")
    nan_obs = observation_msg(ros.node, truth)
    nan_obs.tip.x = float("nan")
    short = observation_msg(ros.node, truth)
    short.centerline_y = short.centerline_y[:-1]
    frame = observation_msg(ros.node, truth)
    frame.header.frame_id = "ctr_world"
    stale = observation_msg(ros.node, truth)
    stale.header.stamp.sec -= 5
    invalid = observation_msg(ros.node, truth)
    invalid.valid = False
    for m in (nan_obs, short, frame, stale, invalid):
        pubs["obs"].publish(m)
    good = observation_msg(ros.node, truth)
    pubs["obs"].publish(good)
    ros.wait_until(lambda: jac, 5.0, "the good observation's Jacobian")
    c = node.diag.counter("guidewire/observation").counts
    assert c == {"no_joints": 1, "non_finite": 1, "bad_size": 1, "bad_frame": 1, "stale": 1}
    assert len(jac) == 1 and jac[0].header.stamp == good.header.stamp
    assert node._counts["observations_invalid"] == 1
    ros.wait_until(lambda: any(kv.key == "guidewire/observation.dropped_stale" for d in diags
                               for s in d.status for kv in s.values), 3.0, "diagnostics with the drops")


def test_model_only_jacobian_when_no_observation(ros, setup):
    node, pubs, _, _ = setup(model_rate_hz=20.0)
    model = ros.collect(CtrJacobian, "kinematics/jacobian_model")
    pubs["js"].publish(joint_msg(ros.node, JOINTS))
    ros.wait_until(lambda: model, 5.0, "a model-only Jacobian")
    robot = StentRobot.from_yaml(enforce_limits=False)
    np.testing.assert_allclose(np.array(model[0].data).reshape(3, 6),
                               fd_jacobian(robot, JOINTS, lambda q: None), atol=1e-6)


def test_joint_history_interpolates_and_bounds():
    h = JointHistory(("a",))
    with pytest.raises(InputError, match="no_joints"):
        h.at(1.0, 0.1)
    h.add(1.0, {"a": 0.0})
    h.add(1.1, {"a": 1.0})
    assert h.at(1.025, 0.2)["a"] == pytest.approx(0.25, abs=1e-12)
    assert h.at(1.15, 0.1)["a"] == 1.0
    with pytest.raises(InputError, match="joints_stale"):
        h.at(1.3, 0.1)
    with pytest.raises(InputError, match="joints_too_old"):
        h.at(0.5, 0.1)
    with pytest.raises(InputError, match="joints_gap"):
        h.at(1.05, 0.05)
    with pytest.raises(InputError, match="out_of_order"):
        h.add(1.05, {"a": 2.0})
