"""The mode I / mode II laws (ctr_control.laws, seed 000 eqs. 24-27) on ctr_kinematics.stent_robot.StentRobot,
checked against central finite differences of the robot's forward kinematics (not its Jacobians):

* mode I: the tip velocity of the commanded joint rates is zero (<= 1e-9 m/s) for any angle rate, and
  theta_L2 turns at the commanded rate;
* mode II: the tip velocity is parallel to x_T (lateral part <= 1e-9 m/s) at the commanded feed;
under both Jacobian assumptions, each against the motion it models:
  frozen_shape   - an unloaded (straight) wire, for which it is exact, and a loaded wire carried rigidly with
                   the clamp frame and lengthened along its tip tangent (the seed's Leibniz step), built here;
  constant_force - a loaded wire re-solved at every configuration with the tip force held fixed in frame O.
"""
import math

import numpy as np
import pytest

from ctr_common.contract import JOINT_NAMES
from ctr_control import laws
from ctr_kinematics.stent_robot import StentRobot, force_to_load

JOINTS = JOINT_NAMES
H = 1e-3            # [s] central-difference step along the joint-rate vector (joint steps ~1e-6 m)


@pytest.fixture(scope="module")
def robot():
    return StentRobot.from_yaml(centerline_points=2, enforce_limits=False)   # FD steps may cross a limit by 1 um


def q_dict(q):
    return dict(zip(JOINTS, (float(x) for x in q)))


def exit_angle(robot, q):
    return q[3] / robot.angle_tube_radius + robot.exit_angle_offset


def world_tip_unloaded(robot, q):
    p = robot.forward(q_dict(q))
    return np.array([q[0] + p.tip[0], q[1] + p.tip[1], q[2]]), p.tip_angle


def world_tip_constant_force(robot, F_O):
    def f(q):
        p = robot.forward(q_dict(q), tip_load=force_to_load(F_O, exit_angle(robot, q)))
        return np.array([q[0] + p.tip[0], q[1] + p.tip[1], q[2]]), p.tip_angle
    return f


def world_tip_frozen(robot, q0, F_O):
    """The frozen-shape motion, built from the base shape: B = A(l_I) + R(theta_L1) (b0 + (l_II - l_II0) t0),
    with b0 the loaded wire's tip and t0 its tip tangent in the clamp frame at q0; theta_L2 = theta_L1 +
    theta_L(wire at q0)."""
    p0 = robot.forward(q_dict(q0), tip_load=force_to_load(F_O, exit_angle(robot, q0)))
    th_rel = p0.tip_angle - p0.exit_angle
    R0 = np.array([[math.cos(p0.exit_angle), math.sin(p0.exit_angle)],
                   [-math.sin(p0.exit_angle), math.cos(p0.exit_angle)]])
    b0 = R0 @ (np.asarray(p0.tip) - np.asarray(p0.exit))
    t0 = np.array([math.cos(th_rel), math.sin(th_rel)])

    def f(q):
        A, _ = robot.exit_point(q[3])
        th1 = exit_angle(robot, q)
        R = np.array([[math.cos(th1), -math.sin(th1)], [math.sin(th1), math.cos(th1)]])
        B = A + R @ (b0 + (q[5] - q0[5]) * t0)
        return np.array([q[0] + B[0], q[1] + B[1], q[2]]), th1 + th_rel
    return f, p0


def fd_rates(f, q, qdot):
    """Central differences of (tip_W, theta_L2) along q + s qdot at s = 0: (v [m/s], angle rate [rad/s])."""
    (bp, ap), (bm, am) = f(q + H * qdot), f(q - H * qdot)
    return (bp - bm) / (2 * H), (ap - am) / (2 * H)


CONFIGS = [np.array([0.0, 0.0, 0.0, 1.0e-3, 0.0, 5.0e-3]),
           np.array([1e-3, -2e-3, 0.5e-3, 2.5e-3, 1e-3, 4.0e-3]),
           np.array([-1e-3, 1e-3, 0.0, 4.5e-3, 2e-3, 7.0e-3])]
FORCE = np.array([-0.4e-3, -0.9e-3])     # [N] frame O, about 1 mN pressing the tip back and down


def cases(robot):
    """(name, assumption, pose, motion f) for every configuration."""
    out = []
    for q in CONFIGS:
        p = robot.forward(q_dict(q))
        out.append(("unloaded", "frozen_shape", p, lambda x: world_tip_unloaded(robot, x), q))
        f, p0 = world_tip_frozen(robot, q, FORCE)
        out.append(("loaded frozen", "frozen_shape", p0, f, q))
        pc = robot.forward(q_dict(q), tip_load=force_to_load(FORCE, exit_angle(robot, q)))
        out.append(("constant force", "constant_force", pc, world_tip_constant_force(robot, FORCE), q))
    return out


@pytest.mark.parametrize("rate", [-0.1, -0.013, 0.05, 0.1])
def test_mode_orient_holds_the_tip(robot, rate):
    worst = 0.0
    for name, assumption, pose, f, q in cases(robot):
        J = robot.jacobian(pose, assumption)
        a = robot.angle_jacobian(pose, assumption)
        qdot = laws.mode_orient(J, a, rate)
        assert qdot[laws.GUIDE_WIRE] == 0.0 and qdot[laws.STENT_PUSHER] == 0.0
        v, w = fd_rates(f, q, qdot)
        worst = max(worst, float(np.abs(v).max()))
        assert np.abs(v).max() <= 1e-9, (name, q, v)
        assert w == pytest.approx(rate, rel=1e-6, abs=1e-9), name
    print(f"mode I, angle rate {rate} rad/s: largest finite-difference tip speed {worst:.2e} m/s")


@pytest.mark.parametrize("feed,stent", [(3e-4, 0.0), (-2e-4, 1e-4), (1e-3, -5e-4)])
def test_mode_advance_moves_along_x_T(robot, feed, stent):
    for name, assumption, pose, f, q in cases(robot):
        J = robot.jacobian(pose, assumption)
        for dx in (0.0, 0.05, -0.1):                     # x_T at the tip angle and off it (the law does not care)
            ang = pose.tip_angle + dx
            xT = np.array([math.cos(ang), math.sin(ang), 0.0])
            qdot = laws.mode_advance(J, xT, feed, stent)
            assert qdot[laws.GUIDE_WIRE] == feed and qdot[laws.STENT_PUSHER] == stent
            v, _ = fd_rates(f, q, qdot)
            lateral = v - (v @ xT) * xT
            assert np.abs(lateral).max() <= 1e-9, (name, q, lateral)
            assert v @ xT == pytest.approx(feed, abs=1e-9), name


def test_the_reference_tells_the_assumptions_apart(robot):
    """The check above can fail: mode I built on the frozen-shape Jacobian, moved with the tip force held
    constant (the physics of a loaded wire), lets the tip move by far more than 1e-9 m/s."""
    q = CONFIGS[1]
    pc = robot.forward(q_dict(q), tip_load=force_to_load(FORCE, exit_angle(robot, q)))
    qdot = laws.mode_orient(robot.jacobian(pc, "frozen_shape"), robot.angle_jacobian(pc, "frozen_shape"), 0.05)
    v, _ = fd_rates(world_tip_constant_force(robot, FORCE), q, qdot)
    print(f"frozen-shape law on the constant-force wire: tip speed {np.linalg.norm(v):.3e} m/s")
    assert np.linalg.norm(v) > 1e-6
