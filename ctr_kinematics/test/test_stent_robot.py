"""Tests of ctr_kinematics.stent_robot: every Jacobian against central finite differences of forward(),
under each assumption, the unloaded closed form, and the printed seed eq. 20 shown wrong."""

import math
from pathlib import Path

import numpy as np

from ctr_common.contract import JOINT_NAMES
import pytest

from ctr_kinematics.beam import solve_cantilever
from ctr_kinematics.stent_robot import (
    StentRobot, default_robot_yaml, force_to_load, load_to_force)

H = 1e-7  # [m] finite-difference step on the joints (joint values are millimetres)


@pytest.fixture(scope="module")
def robot():
    return StentRobot.from_yaml()


def joints(lI=2.5e-3, lII=5e-3, ls=1e-3, stage=(1e-3, -2e-3, 0.5e-3)):
    return dict(stage_x=stage[0], stage_y=stage[1], stage_z=stage[2], angle_tube=lI, stent_pusher=ls, guide_wire=lII)


def bumped(q, name, h):
    out = dict(q)
    out[name] += h
    return out


def _close(J, fd, rtol=1e-6):
    scale = np.abs(fd).max()
    assert np.all(np.abs(J - fd) <= rtol * np.abs(fd) + 1e-7 * scale), f"analytic\n{J}\nFD\n{fd}"


def test_from_yaml_parameters(robot):
    assert default_robot_yaml().name == "robot.yaml"
    assert robot.angle_tube_radius == pytest.approx(9.5493e-3)
    assert robot.wire_EI == pytest.approx(57.85e9 * math.pi * 0.07e-3**4 / 64)
    assert robot.joint_limits["guide_wire"].max == pytest.approx(12e-3)
    assert robot.exit_angle_offset == 0.0


def test_unloaded_forward_closed_form(robot):
    r = robot.angle_tube_radius
    for lI, lII in [(0.0, 5e-3), (2e-3, 3e-3), (5e-3, 12e-3)]:
        pose = robot.forward(joints(lI, lII))
        th1 = lI / r
        A = r * np.array([math.sin(th1), 1 - math.cos(th1)])
        np.testing.assert_allclose(pose.exit, A, rtol=0, atol=1e-15)
        np.testing.assert_allclose(pose.tip, A + lII * np.array([math.cos(th1), math.sin(th1)]), rtol=0, atol=1e-15)
        assert pose.exit_angle == pytest.approx(th1) and pose.tip_angle == pytest.approx(th1)
        np.testing.assert_allclose(pose.centerline[0], A, atol=1e-15)
        np.testing.assert_allclose(pose.centerline[-1], pose.tip, atol=1e-15)
        np.testing.assert_allclose(pose.tip_world, [1e-3 + pose.tip[0], -2e-3 + pose.tip[1], 0.5e-3])
    # full extension reaches about 30 deg (docs/architecture.md default robot)
    assert robot.forward(joints(5e-3)).exit_angle == pytest.approx(math.radians(30), rel=1e-4)


def test_loaded_forward_matches_beam(robot):
    q = joints()
    c = solve_cantilever(5e-3, robot.wire_EI, -0.3, 1.2)
    pose = robot.forward(q, tip_load=(c.P, c.n))
    th1 = q["angle_tube"] / robot.angle_tube_radius
    R = np.array([[math.cos(th1), -math.sin(th1)], [math.sin(th1), math.cos(th1)]])
    np.testing.assert_allclose(pose.tip, pose.exit + R @ c.tip, rtol=1e-10)
    assert pose.tip_angle == pytest.approx(th1 - 0.3, rel=1e-10)
    np.testing.assert_allclose(pose.force, R @ c.force, rtol=1e-10)
    # arc length of the centreline ~ l_II
    seg = np.hypot(*np.diff(pose.centerline, axis=0).T).sum()
    assert seg == pytest.approx(5e-3, rel=1e-3)
    assert force_to_load(pose.force, pose.exit_angle) == pytest.approx((c.P, c.n), rel=1e-12)
    np.testing.assert_allclose(load_to_force(c.P, c.n, th1), pose.force, rtol=1e-13)


def _frozen_fd(robot, q, pose):
    """FD of the rigidly carried wire shape: B = A(l_I) + R(theta_L1(l_I)) p_rel(l_II), p_rel frozen."""
    cant = pose.cantilever

    def carried(lI, p_rel):
        A, tau = robot.exit_point(lI)
        t = tau + robot.exit_angle_offset
        return A + np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]) @ p_rel

    lI, L = q["angle_tube"], q["guide_wire"]
    col_i = (carried(lI + H, cant.tip) - carried(lI - H, cant.tip)) / (2 * H)

    def p_rel(s):  # the frozen curve at arc length s <= L (3-point one-sided difference at the tip)
        _, x, y = cant.shape(s)
        return np.array([float(x), float(y)])

    h = 1e-5 * L
    dprel = (3 * p_rel(L) - 4 * p_rel(L - h) + p_rel(L - 2 * h)) / (2 * h)
    th = lambda s: float(cant.shape(s)[0])  # noqa: E731
    dth = (3 * th(L) - 4 * th(L - h) + th(L - 2 * h)) / (2 * h)
    t1 = pose.exit_angle
    col_ii = np.array([[math.cos(t1), -math.sin(t1)], [math.sin(t1), math.cos(t1)]]) @ dprel
    return col_i, col_ii, 1.0 / robot.angle_tube_radius, dth


@pytest.mark.parametrize("load", [None, (2e-3, 1.5), (-1e-3, 0.4), (3e-3, -0.5)])
@pytest.mark.parametrize("offset", [0.0, 0.05])
def test_frozen_shape_jacobian_vs_fd(load, offset):
    robot = StentRobot.from_yaml(exit_angle_offset=offset)
    q = joints()
    pose = robot.forward(q, tip_load=load)
    ci, cii, gi, gii = _frozen_fd(robot, q, pose)
    J = robot.tube_jacobian(pose, "frozen_shape")
    _close(J[:2], np.column_stack([ci, cii]))
    np.testing.assert_array_equal(J[2], 0.0)
    row = robot.angle_jacobian(pose, "frozen_shape")
    assert row[3] == pytest.approx(gi, rel=1e-12)
    assert abs(row[5] - gii) < 1e-6 * gi  # the tip curvature is zero: no tip moment


def _constant_force_fd(robot, q, pose, name):
    """FD of forward() at a tip force held fixed in frame O (the clamp-frame load re-derived each time)."""
    out = []
    for h in (H, -H):
        qq = bumped(q, name, h)
        th1 = qq["angle_tube"] / robot.angle_tube_radius + robot.exit_angle_offset
        p = robot.forward(qq, tip_load=force_to_load(pose.force, th1))
        out.append(np.array([*p.tip, p.tip_angle, *p.tip_world]))
    return (out[0] - out[1]) / (2 * H)


@pytest.mark.parametrize("load", [(2e-3, 1.5), (-1e-3, 0.4), (3e-3, -0.5), (1e-4, 0.0)])
def test_constant_force_jacobians_vs_fd(robot, load):
    q = joints()
    pose = robot.forward(q, tip_load=load)
    J = robot.jacobian(pose, "constant_force")
    row = robot.angle_jacobian(pose, "constant_force")
    fd = np.column_stack([_constant_force_fd(robot, q, pose, n) for n in JOINT_NAMES])
    # rows: B in frame O (2), theta_L2, B in W (3); stage columns move B only in W
    _close(J[:2, 3:], fd[:2, 3:])
    _close(row[3:], fd[2, 3:])
    np.testing.assert_allclose(row[:3], fd[2, :3], atol=1e-9)
    _close(J, fd[3:])  # v_B in W = O axes: stage identity + tube columns
    T = robot.tube_jacobian(pose, "constant_force")
    np.testing.assert_array_equal(T, J[:, [3, 5]])
    np.testing.assert_array_equal(J[:, 4], 0.0)


def test_unloaded_assumptions_agree(robot):
    pose = robot.forward(joints())
    np.testing.assert_allclose(robot.jacobian(pose, "constant_force"), robot.jacobian(pose, "frozen_shape"), atol=1e-12)


def test_printed_eq20_is_wrong(robot):
    """Seed eq. 20 as printed: first column (-y_B/A / r_I, x_B/A / r_I) - misses A's own translation."""
    q = joints()
    pose = robot.forward(q, tip_load=(2e-3, 1.0))
    r = robot.angle_tube_radius
    rel = pose.tip - pose.exit
    printed = np.array([-rel[1] / r, rel[0] / r])
    fd, _, _, _ = _frozen_fd(robot, q, pose)
    ours = robot.tube_jacobian(pose)[:2, 0]
    np.testing.assert_allclose(ours, fd, rtol=1e-6)
    assert np.linalg.norm(printed - fd) > 0.5 * np.linalg.norm(fd)  # off by the unit vector (cos tau, sin tau)
    np.testing.assert_allclose(fd - printed, [math.cos(pose.tube_angle), math.sin(pose.tube_angle)], rtol=1e-6)
    # and under a constant force its second column (cos theta_L2, sin theta_L2) is not the derivative either
    cf = robot.tube_jacobian(pose, "constant_force")[:2, 1]
    assert np.linalg.norm(cf - [math.cos(pose.tip_angle), math.sin(pose.tip_angle)]) > 1e-2


def test_pose_from_observation_reproduces_forward_jacobians(robot):
    q = joints()
    c = solve_cantilever(q["guide_wire"], robot.wire_EI, 0.25, 0.8)
    pose = robot.forward(q, tip_load=(c.P, c.n))
    obs = robot.pose_from_observation(pose.exit, [*pose.tip, 0.0], pose.exit_angle, pose.tip_angle,
                                      centerline=pose.centerline, joints=q, n=c.n)
    for a in ("frozen_shape", "constant_force"):
        np.testing.assert_allclose(robot.jacobian(obs, a), robot.jacobian(pose, a), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(robot.angle_jacobian(obs, a), robot.angle_jacobian(pose, a), rtol=1e-9, atol=1e-12)
    bare = robot.pose_from_observation(pose.exit, pose.tip, pose.exit_angle, pose.tip_angle)
    np.testing.assert_allclose(robot.jacobian(bare), robot.jacobian(pose), rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="constant_force"):
        robot.jacobian(bare, "constant_force")


@pytest.mark.parametrize(
    "change,match",
    [
        (lambda q: q.pop("guide_wire"), "guide_wire"),
        (lambda q: q.pop("stage_z"), "stage_z"),
        (lambda q: q.update(angle_tube=float("nan")), "angle_tube"),
        (lambda q: q.update(stent_pusher="a"), "stent_pusher"),
        (lambda q: q.update(guide_wire=20e-3), "guide_wire"),
        (lambda q: q.update(angle_tube=-1e-3), "angle_tube"),
    ],
)
def test_bad_joints(robot, change, match):
    q = joints()
    change(q)
    with pytest.raises(ValueError, match=match):
        robot.forward(q)


def test_bad_inputs():
    with pytest.raises(ValueError, match="angle_tube_radius"):
        StentRobot(angle_tube_radius=0.0, wire_EI=1.0)
    with pytest.raises(ValueError, match="wire_EI"):
        StentRobot(angle_tube_radius=1e-2, wire_EI=float("nan"))
    r = StentRobot(angle_tube_radius=1e-2, wire_EI=1e-7, enforce_limits=False)
    with pytest.raises(ValueError, match="guide_wire"):
        r.forward(joints(lII=0.0))
    with pytest.raises(ValueError, match="mapping"):
        r.forward([1, 2, 3])
    with pytest.raises(ValueError, match="assumption"):
        r.jacobian(r.forward(joints()), "rigid")
    with pytest.raises(ValueError, match="tip_load"):
        r.forward(joints(), tip_load=3.0)
    with pytest.raises(ValueError, match="clamp tangent"):
        force_to_load([1.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="pi/2"):  # load outside the beam's domain
        r.forward(joints(), tip_load=(10.0, 1.0))


def test_robot_yaml_numbers_are_numbers():
    """PyYAML (YAML 1.1) reads '57.85e9' as a string; every value of the shared description must be a number."""
    import yaml

    from ctr_kinematics.stent_robot import StentRobot  # noqa: F401  (the module that owns the file)

    path = Path(__file__).resolve().parents[1] / "config" / "robot.yaml"
    doc = yaml.safe_load(path.read_text())

    def walk(node, where):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{where}.{k}")
        else:
            assert isinstance(node, (int, float)) and not isinstance(node, bool), f"{where} = {node!r}"

    walk(doc, "robot.yaml")
