"""Tests of ctr_control.core.ControllerCore: mode I / II through the core, safety rules, and a closed-loop
simulation with a kinematic plant written here (unmodelled exit-angle bias, stage backlash, 10 Hz vision
with noise and latency)."""
import math
import os
import time
from types import SimpleNamespace

import numpy as np
import pytest

from ctr_control import laws
from ctr_control.core import (ControllerCore, ControllerInputs, CoreParams, ForceInput,
                              JacobianInput, Observation)
from ctr_control.modes import Mode
from ctr_control.supervisor import JointLimits
from ctr_control.teleop import OperatorCommand

HERE = os.path.dirname(__file__)
ROBOT_YAML = os.path.join(HERE, "..", "..", "ctr_kinematics", "config", "robot.yaml")
CONTROLLER_YAML = os.path.join(HERE, "..", "config", "controller.yaml")
R_I = 9.5493e-3
DT = 1e-3


class StraightWireRobot:
    """Zero-load robot model (the unloaded wire is straight beyond A): tip in frame O, analytic Jacobians."""

    def __init__(self, r=R_I, bias=0.0):
        self.r, self.bias = r, bias

    def forward(self, joints):
        lI, l2 = joints["angle_tube"], joints["guide_wire"]
        t1 = lI / self.r
        t2 = t1 + self.bias
        A = np.array([self.r * math.sin(t1), self.r * (1 - math.cos(t1)), 0.0])
        tip = A + l2 * np.array([math.cos(t2), math.sin(t2), 0.0])
        return SimpleNamespace(tip=tip, tip_angle=t2, t1=t1, t2=t2, l2=l2)

    def jacobian(self, pose):
        J = np.zeros((3, 6))
        J[:, :3] = np.eye(3)
        J[:, 3] = [math.cos(pose.t1) - pose.l2 / self.r * math.sin(pose.t2),
                   math.sin(pose.t1) + pose.l2 / self.r * math.cos(pose.t2), 0.0]
        J[:, 5] = [math.cos(pose.t2), math.sin(pose.t2), 0.0]
        return J

    def angle_jacobian(self, pose):
        a = np.zeros(6)
        a[3] = 1.0 / self.r
        return a


def world_tip(robot, q):
    pose = robot.forward(dict(zip(laws.JOINT_NAMES, q)))
    return np.asarray(q[:3]) + pose.tip, pose.tip_angle


def test_straight_wire_jacobian_matches_finite_differences():
    rob = StraightWireRobot()
    q = np.array([1e-3, -1e-3, 0.0, 3e-3, 1e-3, 6e-3])
    J = rob.jacobian(rob.forward(dict(zip(laws.JOINT_NAMES, q))))
    h = 1e-7
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        fd = (world_tip(rob, q + dq)[0] - world_tip(rob, q - dq)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, atol=1e-7)


_DEFAULT = object()


def make_core(robot=_DEFAULT, **kw):
    p = CoreParams.from_yaml(CONTROLLER_YAML)
    for k, v in kw.items():
        setattr(p, k, v)
    return ControllerCore(StraightWireRobot() if robot is _DEFAULT else robot, p, JointLimits.from_yaml(ROBOT_YAML))


Q0 = np.array([0.0, 0.0, 0.0, 1.0e-3, 0.0, 5.0e-3])


def obs_at(robot, q, t, valid=True):
    tip, ang = world_tip(robot, q)
    return Observation(tip=tip, tip_angle=ang, stamp=t, valid=valid)


def cmd_at(t, **kw):
    return OperatorCommand(enabled=True, stamp=t, **kw)


def settle(core, q, t0=0.0, n=50, **kw):
    """Tick n times at q with a fresh observation every tick; returns the time reached."""
    rob = core.robot or StraightWireRobot()
    t = t0
    for _ in range(n):
        t += DT
        core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), command=cmd_at(t), **kw))
    return t


@pytest.mark.parametrize("seed", range(10))
def test_mode_orient_predicted_tip_velocity_zero_random_jacobians(seed):
    """Random configurations and loaded-wire-like Jacobians (random tube block) given as inputs.jacobian."""
    rng = np.random.default_rng(seed)
    core = make_core(robot=None, correction_enabled=False)
    q = np.array([*rng.uniform(-2e-3, 2e-3, 3), rng.uniform(0.5e-3, 4.5e-3), rng.uniform(0, 3e-3),
                  rng.uniform(3e-3, 9e-3)])
    J = np.hstack([np.eye(3), rng.normal(scale=1.5, size=(3, 3))])
    J[2, 3:] = 0.0
    a = np.zeros(6)
    a[3] = rng.uniform(50, 200)
    a[5] = rng.normal(scale=20)
    jac = JacobianInput(J=J, a=a, tip=rng.normal(scale=3e-3, size=3), tip_angle=0.2, q=q, stamp=0.0)
    t = 0.0
    for _ in range(5):
        t += DT
        core.step(t, ControllerInputs(q, t, Observation(np.zeros(3), 0.2, t), command=cmd_at(t), jacobian=jac))
    assert core.set_mode(Mode.ORIENT)[0]
    rate = rng.uniform(-0.05, 0.05)
    for _ in range(300):
        t += DT
        qd, st = core.step(t, ControllerInputs(q, t, Observation(np.zeros(3), 0.2, t),
                                               command=cmd_at(t, angle_rate=rate), jacobian=jac))
        assert st.mode == Mode.ORIENT
        assert np.max(np.abs(J @ qd)) < 1e-9
    assert a @ qd == pytest.approx(rate, rel=1e-6)      # ramped up through the acceleration limit by now


def test_mode_advance_parallel_through_core():
    rob = StraightWireRobot()
    core = make_core(correction_enabled=False)
    q = Q0.copy()
    t = settle(core, q)
    xT = np.array([math.cos(q[3] / R_I), math.sin(q[3] / R_I), 0.0])
    xT = np.array([math.cos(0.1 + q[3] / R_I), math.sin(0.1 + q[3] / R_I), 0.0])
    ok, msg = core.set_mode(Mode.ADVANCE, xT)
    assert not ok and "parallel" in msg                  # 0.1 rad off: refused
    xT = np.array([math.cos(q[3] / R_I + 0.01), math.sin(q[3] / R_I + 0.01), 0.0])
    assert core.set_mode(Mode.ADVANCE, xT)[0]
    for _ in range(100):
        t += DT
        qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), command=cmd_at(t, feed_rate=3e-4)))
        J = rob.jacobian(rob.forward(dict(zip(laws.JOINT_NAMES, q))))
        v = J @ qd
        assert np.linalg.norm(np.cross(v, xT)) <= 1e-12 + 1e-9 * np.linalg.norm(v)
    assert v @ xT == pytest.approx(3e-4, rel=1e-6)


def test_force_above_limit_stops_feed_within_two_cycles():
    rob = StraightWireRobot()
    core = make_core(correction_enabled=False)
    q = Q0.copy()
    t = settle(core, q)
    xT = np.array([math.cos(q[3] / R_I), math.sin(q[3] / R_I), 0.0])
    assert core.set_mode(Mode.ADVANCE, xT)[0]
    lim = core.p.supervisor.force_limit
    S = np.eye(2) * 1e-8
    low = ForceInput(np.array([0.5 * lim, 0, 0]), S, 0.0)
    high = ForceInput(np.array([1.2 * lim, 0, 0]), S, 0.0)
    outs = []
    for k in range(100):
        t += DT
        f = low if k < 60 else high
        f.stamp = t
        qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), f, cmd_at(t, feed_rate=3e-4)))
        outs.append(qd[laws.GUIDE_WIRE])
    assert outs[59] > 0
    assert outs[60] == 0.0 and outs[61] == 0.0 and all(o == 0.0 for o in outs[60:])
    assert any("tip force" in r for r in st.reasons)


def test_stale_command_gives_zero():
    rob = StraightWireRobot()
    core = make_core()
    q = Q0.copy()
    t = settle(core, q)
    cmd = cmd_at(t, stage_velocity=np.array([1e-4, 0, 0]))
    for _ in range(99):
        t += DT
        qd, _ = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), command=cmd))
    assert qd[0] > 0                      # 99 ms old: still moving
    t += 2 * DT
    qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), command=cmd))
    assert not np.any(qd) and any("stale" in r for r in st.reasons)


@pytest.mark.parametrize("what", ["joints", "observation", "force", "jacobian", "command"])
def test_nan_anywhere_gives_zero_and_reason(what):
    rob = StraightWireRobot()
    core = make_core()
    q = Q0.copy()
    t = settle(core, q)
    assert core.set_mode(Mode.ORIENT)[0]
    t = settle(core, q, t, 5)
    t += DT
    inp = ControllerInputs(q.copy(), t, obs_at(rob, q, t), ForceInput(np.zeros(3), np.eye(2) * 1e-8, t),
                           cmd_at(t, angle_rate=0.02))
    if what == "joints":
        inp.joints[4] = np.nan
    elif what == "observation":
        inp.observation.tip[1] = np.nan
    elif what == "force":
        inp.force.force[0] = np.nan
    elif what == "jacobian":
        J = np.full((3, 6), np.nan)
        inp.jacobian = JacobianInput(J, np.zeros(6), np.zeros(3), 0.0, q, t)
    else:
        inp.command.angle_rate = np.nan
    qd, st = core.step(t, inp)
    assert not np.any(qd)
    assert st.reasons, "a reason must be given"


def test_estop_and_stale_joints_fault_and_reset():
    rob = StraightWireRobot()
    core = make_core()
    q = Q0.copy()
    t = settle(core, q)
    t += DT
    qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), command=cmd_at(t), estop=True))
    assert st.mode == Mode.FAULT and st.fault == "estop" and not np.any(qd)
    ok, msg = core.set_mode(Mode.IDLE)
    assert not ok and "estop" in msg
    t = settle(core, q, t, 3)
    assert core.set_mode(Mode.IDLE)[0]
    t += 0.03
    qd, st = core.step(t, ControllerInputs(q, t - 0.021, obs_at(rob, q, t), command=cmd_at(t)))
    assert st.mode == Mode.FAULT and "measured_js" in st.fault


def test_orient_refused_without_observation():
    core = make_core()
    q = Q0.copy()
    core.step(DT, ControllerInputs(q, DT, None, command=cmd_at(DT)))
    ok, msg = core.set_mode(Mode.ORIENT)
    assert not ok and "observation" in msg


def test_auto_orient_reaches_target_and_stops():
    """Perfect plant: auto-orient turns theta_L2 to eq. 25's target and stops within tolerance."""
    rob = StraightWireRobot()
    core = make_core()
    q = Q0.copy()
    t = settle(core, q)
    target = q[3] / R_I + 0.1
    assert core.set_mode(Mode.ORIENT, [math.cos(target), math.sin(target), 0])[0]
    core.set_auto_orient(True)
    for _ in range(4000):
        t += DT
        qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), command=cmd_at(t)))
        q = q + qd * DT
        if st.auto_orient_done:
            break
    assert st.auto_orient_done
    assert abs(world_tip(rob, q)[1] - target) <= core.p.auto_orient_tolerance + 1e-6


class Plant:
    """Kinematic plant: integrates qdot; the true wire leaves the angle tube with a constant extra angle
    `bias` [rad] (seed 000 Sec. 6.1, Fig. 17(e)); each stage axis has a backlash of total width `backlash` [m]
    between the motor (the encoder the controller reads) and the carriage."""

    def __init__(self, q, bias, backlash, rng, noise=5e-6, angle_noise=2e-3, latency=0.05):
        self.q = q.copy()                 # measured joints (motors)
        self.carriage = q[:3].copy()      # true stage position
        self.true_robot = StraightWireRobot(bias=bias)
        self.half = backlash / 2
        self.rng, self.noise, self.angle_noise, self.latency = rng, noise, angle_noise, latency
        self.pending = []

    def advance(self, qd, dt):
        self.q += qd * dt
        gap = self.q[:3] - self.carriage
        self.carriage += np.where(gap > self.half, gap - self.half, np.where(gap < -self.half, gap + self.half, 0.0))

    def true_tip(self):
        qt = self.q.copy()
        qt[:3] = self.carriage
        return world_tip(self.true_robot, qt)

    def camera(self, t):
        """Capture at t every 100 ms; deliver after the latency.  Returns the latest delivered observation."""
        if round(t * 1000) % 100 == 0:
            tip, ang = self.true_tip()
            self.pending.append(Observation(tip + self.rng.normal(scale=self.noise, size=3) * [1, 1, 0],
                                            ang + self.rng.normal(scale=self.angle_noise), t))
        while len(self.pending) > 1 and self.pending[1].stamp + self.latency <= t + 1e-9:
            self.pending.pop(0)
        ob = self.pending[0] if self.pending and self.pending[0].stamp + self.latency <= t + 1e-9 else None
        return ob


def closed_loop_drift(gain, correction, seed=1, duration=4.0, rate=0.05, backlash=0.2e-3, settle_time=1.5):
    """Mode I for `duration` s at `rate` rad/s; returns (peak drift, peak drift after `settle_time` s, turn)."""
    rng = np.random.default_rng(seed)
    core = make_core(estimator_gain=gain, correction_enabled=correction)
    core.estimator.gain = gain
    plant = Plant(Q0, bias=math.radians(4.0), backlash=backlash, rng=rng)
    t, last_obs = 0.0, None
    for _ in range(2000):            # IDLE for 2 s: the filter learns the model's offset
        t += DT
        last_obs = plant.camera(t) or last_obs
        qd, st = core.step(t, ControllerInputs(plant.q.copy(), t, last_obs, command=cmd_at(t)))
        plant.advance(qd, DT)
    ok, msg = core.set_mode(Mode.ORIENT)
    assert ok, msg
    ref = plant.true_tip()[0]
    drift, late, theta0 = 0.0, 0.0, plant.true_tip()[1]
    for k in range(int(duration / DT)):
        t += DT
        last_obs = plant.camera(t) or last_obs
        qd, st = core.step(t, ControllerInputs(plant.q.copy(), t, last_obs, command=cmd_at(t, angle_rate=rate)))
        assert st.mode == Mode.ORIENT, st.reasons
        plant.advance(qd, DT)
        e = float(np.linalg.norm(plant.true_tip()[0] - ref))
        drift = max(drift, e)
        if k * DT >= settle_time:
            late = max(late, e)
    return drift, late, plant.true_tip()[1] - theta0


def test_closed_loop_vision_correction_bounds_mode_one_drift():
    """Exit-angle bias only: the whole mode-I move stays within 0.05 mm with the vision correction (filter
    gain 0.5), not without it (gain 0, no correction: the seed's open loop)."""
    open_drift, _, open_turn = closed_loop_drift(gain=0.0, correction=False, backlash=0.0)
    closed_drift, _, closed_turn = closed_loop_drift(gain=0.5, correction=True, backlash=0.0)
    print(f"bias only: mode I drift uncorrected {open_drift * 1e3:.4f} mm, corrected {closed_drift * 1e3:.4f} mm")
    assert open_turn > 0.15 and closed_turn > 0.15        # the wire really turned (about 0.2 rad)
    assert open_drift > 0.05e-3
    assert closed_drift < 0.05e-3


def test_closed_loop_with_backlash():
    """Bias + 0.2 mm stage backlash (seed 000 Sec. 6.1) starting centred: while the motors cross the dead band
    the carriage does not move, so the peak drift is set by the backlash (no backlash model here); after the
    take-up (1.5 s) the corrected loop is back within 0.05 mm and the uncorrected one is not."""
    open_peak, open_late, _ = closed_loop_drift(gain=0.0, correction=False)
    peak, late, _ = closed_loop_drift(gain=0.5, correction=True)
    print(f"bias + backlash: peak uncorrected {open_peak * 1e3:.4f} mm, corrected {peak * 1e3:.4f} mm; "
          f"after 1.5 s uncorrected {open_late * 1e3:.4f} mm, corrected {late * 1e3:.4f} mm")
    assert open_late > 0.05e-3
    assert late < 0.05e-3
    assert peak <= open_peak


def test_step_cost_report():
    """Reports the mean tick cost (no timing assertion: the machine is shared)."""
    rob = StraightWireRobot()
    core = make_core()
    q = Q0.copy()
    t = settle(core, q)
    core.set_mode(Mode.ORIENT)
    ob = obs_at(rob, q, t)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        t += DT
        core.step(t, ControllerInputs(q, t, ob if t - ob.stamp < 0.1 else obs_at(rob, q, t),
                                      command=cmd_at(t, angle_rate=0.02)))
    print(f"ControllerCore.step: {(time.perf_counter() - t0) / n * 1e6:.1f} us per tick (ORIENT)")
