"""Tests of ctr_control.core.ControllerCore: mode I / II through the core, safety rules, and a closed-loop
simulation with a kinematic plant written here (unmodelled exit-angle bias, stage backlash, 10 Hz vision
with noise and latency)."""
import dataclasses
import math
import os
import time
from types import SimpleNamespace

import numpy as np

from ctr_common.contract import JOINT_NAMES
import pytest

from ctr_control import laws
from ctr_control.backlash import BacklashParams
from ctr_control.core import (ControllerCore, ControllerInputs, CoreParams, ForceInput,
                              JacobianInput, ObservationInput)
from ctr_control.modes import Mode
from ctr_control.supervisor import JointLimits
from ctr_control.teleop import OperatorCommand

HERE = os.path.dirname(__file__)
ROBOT_YAML = os.path.join(HERE, "..", "..", "ctr_kinematics", "config", "robot.yaml")
CONTROLLER_YAML = os.path.join(HERE, "..", "config", "controller.yaml")
DRIVER_YAML = os.path.join(HERE, "..", "..", "ctr_sim", "config", "driver.yaml")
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

    def jacobian(self, pose, assumption="frozen_shape"):   # a straight wire: every assumption agrees
        J = np.zeros((3, 6))
        J[:, :3] = np.eye(3)
        J[:, 3] = [math.cos(pose.t1) - pose.l2 / self.r * math.sin(pose.t2),
                   math.sin(pose.t1) + pose.l2 / self.r * math.cos(pose.t2), 0.0]
        J[:, 5] = [math.cos(pose.t2), math.sin(pose.t2), 0.0]
        return J

    def angle_jacobian(self, pose, assumption="frozen_shape"):
        a = np.zeros(6)
        a[3] = 1.0 / self.r
        return a


def world_tip(robot, q):
    pose = robot.forward(dict(zip(JOINT_NAMES, q)))
    return np.asarray(q[:3]) + pose.tip, pose.tip_angle


def test_straight_wire_jacobian_matches_finite_differences():
    rob = StraightWireRobot()
    q = np.array([1e-3, -1e-3, 0.0, 3e-3, 1e-3, 6e-3])
    J = rob.jacobian(rob.forward(dict(zip(JOINT_NAMES, q))))
    h = 1e-7
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        fd = (world_tip(rob, q + dq)[0] - world_tip(rob, q - dq)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, atol=1e-7)


_DEFAULT = object()


NO_BACKLASH = BacklashParams(widths=(0.0, 0.0, 0.0))


def make_core(robot=_DEFAULT, backlash=NO_BACKLASH, **kw):
    """A core from controller.yaml; backlash compensation off unless given (most tests hold q fixed, so a
    take-up would never complete)."""
    p = CoreParams.from_yaml(CONTROLLER_YAML)
    p.backlash = backlash
    for k, v in kw.items():
        setattr(p, k, v)
    return ControllerCore(StraightWireRobot() if robot is _DEFAULT else robot, p, JointLimits.from_yaml(ROBOT_YAML))


Q0 = np.array([0.0, 0.0, 0.0, 1.0e-3, 0.0, 5.0e-3])


def obs_at(robot, q, t, valid=True):
    """The observation of a perfect camera in frame O (placed at the stage encoders q[:3], docs/architecture.md)."""
    tip, ang = world_tip(robot, q)
    return ObservationInput(tip=tip - np.asarray(q[:3]), tip_angle=ang, stamp=t, valid=valid)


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
        core.step(t, ControllerInputs(q, t, ObservationInput(np.zeros(3), 0.2, t), command=cmd_at(t), jacobian=jac))
    assert core.set_mode(Mode.ORIENT)[0]
    rate = rng.uniform(-0.05, 0.05)
    for _ in range(300):
        t += DT
        qd, st = core.step(t, ControllerInputs(q, t, ObservationInput(np.zeros(3), 0.2, t),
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
        J = rob.jacobian(rob.forward(dict(zip(JOINT_NAMES, q))))
        v = J @ qd
        assert np.linalg.norm(np.cross(v, xT)) <= 1e-12 + 1e-9 * np.linalg.norm(v)
    assert v @ xT == pytest.approx(3e-4, rel=1e-6)


def test_a_no_contact_verdict_with_its_band_releases_a_hold_and_one_without_does_not():
    """The tick hands the supervisor an invalid estimate as a "no contact" band only when its covariance is one
    (finite, symmetric, PSD, not zero): a hold from a high estimate then ends at the first such verdict whose band
    is narrow, and stays with an invalid estimate that carries zeros or a covariance that is not one."""
    rob = StraightWireRobot()
    q = Q0.copy()
    lim = CoreParams().supervisor.force_limit
    outs = {}
    for name, cov in (("band", np.eye(2) * 1e-6), ("zeros", np.zeros((2, 2))),
                      ("not psd", np.array([[1e-6, 0.0], [0.0, -1e-6]]))):
        core = make_core(correction_enabled=False)
        t = settle(core, q)
        xT = np.array([math.cos(q[3] / R_I), math.sin(q[3] / R_I), 0.0])
        assert core.set_mode(Mode.ADVANCE, xT)[0]
        feed = []
        for k in range(60):
            t += DT
            f = ForceInput(np.array([1.2 * lim, 0, 0]), np.eye(2) * 1e-8, t) if k < 20 else \
                ForceInput(np.zeros(3), cov, t, valid=False)
            qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), f, cmd_at(t, feed_rate=3e-4)))
            feed.append(qd[laws.GUIDE_WIRE])
        outs[name] = feed
    assert all(o == 0.0 for o in outs["band"][:20]) and outs["band"][-1] > 0      # 1.645 mN < 0.8 x 15 mN
    assert all(o == 0.0 for o in outs["zeros"]) and all(o == 0.0 for o in outs["not psd"])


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
        # with a robot model the Jacobian topic only replaces the model's J, and the controller node drops a
        # non-finite one at its input: counted, and the tick runs as it would have without it
        twin = make_core()             # the same ticks before this one
        t_twin = settle(twin, q)
        assert twin.set_mode(Mode.ORIENT)[0]
        t_twin = settle(twin, q, t_twin, 5) + DT
        assert t_twin == t
        qd_without, _ = twin.step(t, dataclasses.replace(inp))
        inp.jacobian = JacobianInput(np.full((3, 6), np.nan), np.zeros(6), np.zeros(3), 0.0, q, t)
        qd, st = core.step(t, inp)
        assert core.model_errors == 1 and "finite" in core.last_model_error
        assert np.any(qd) and np.array_equal(qd, qd_without)
        return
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
    between the motor (the encoder the controller reads) and the carriage (an independent play operator:
    the carriage moves only when the motor pushes it at either end of the dead band).  The camera is fixed
    to the world and reports the tip in frame O placed at the stage ENCODERS at the capture time (docs/architecture.md,
    as the vision node does), with noise and latency."""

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
            seen = tip - self.q[:3] + self.rng.normal(scale=self.noise, size=3) * [1, 1, 0]
            self.pending.append(ObservationInput(seen, ang + self.rng.normal(scale=self.angle_noise), t))
        while len(self.pending) > 1 and self.pending[1].stamp + self.latency <= t + 1e-9:
            self.pending.pop(0)
        ob = self.pending[0] if self.pending and self.pending[0].stamp + self.latency <= t + 1e-9 else None
        return ob


def closed_loop_drift(gain, correction, seed=1, duration=4.0, rate=0.05, backlash=0.2e-3, settle_time=1.5,
                      compensate=None, compensation=None, reverse_at=None):
    """Mode I for `duration` s at `rate` rad/s (reversed to -rate from `reverse_at` s if given); the plant has
    `backlash` [m] per stage axis, the controller's backlash model is `compensate` (BacklashParams or None =
    off); compensation: seed eq. 28 matrix.  Returns (peak drift, peak drift after `settle_time` s, turn)."""
    rng = np.random.default_rng(seed)
    core = make_core(estimator_gain=gain, correction_enabled=correction, compensation=compensation,
                     backlash=compensate or NO_BACKLASH)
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
        r = -rate if (reverse_at is not None and k * DT >= reverse_at) else rate
        qd, st = core.step(t, ControllerInputs(plant.q.copy(), t, last_obs, command=cmd_at(t, angle_rate=r)))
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


def test_closed_loop_with_backlash_seed_comparison():
    """Bias + 0.2 mm stage backlash (seed 000 Sec. 6.1), carriages centred at the start.  Seed comparison:
    no correction (the seed's open loop), the seed's eq. 28 matrix diag(0.75, 1, 1), vision correction alone
    (the carriage stands still while the motors cross the dead band: peak set by the backlash), and the
    backlash model with take-up + vision correction, which keeps the whole move within 0.05 mm."""
    open_peak, open_late, _ = closed_loop_drift(gain=0.0, correction=False)
    eq28_peak, _, _ = closed_loop_drift(gain=0.0, correction=False, compensation=laws.SEED_COMPENSATION)
    vis_peak, vis_late, _ = closed_loop_drift(gain=0.5, correction=True)
    comp_peak, comp_late, turn = closed_loop_drift(gain=0.5, correction=True, compensate=BacklashParams())
    print(f"bias + backlash, mode I peak drift: uncorrected {open_peak * 1e3:.4f} mm, eq. 28 {eq28_peak * 1e3:.4f} mm, "
          f"vision {vis_peak * 1e3:.4f} mm, backlash model + vision {comp_peak * 1e3:.4f} mm "
          f"(after 1.5 s: {open_late * 1e3:.4f} / - / {vis_late * 1e3:.4f} / {comp_late * 1e3:.4f} mm)")
    assert turn > 0.15
    assert open_late > 0.05e-3 and vis_peak > 0.05e-3          # without the model the dead band shows
    assert comp_peak <= 0.05e-3
    assert comp_peak < vis_peak and comp_peak < eq28_peak


def test_closed_loop_backlash_rate_reversal():
    """The surgeon reverses the angle rate mid-move: every stage axis reverses, so each crosses its 0.2 mm dead
    band again; with the take-up (tubes held while the carriage stands still) the tip stays within 0.05 mm,
    without the model it does not."""
    vis_peak, _, _ = closed_loop_drift(gain=0.5, correction=True, reverse_at=2.0)
    comp_peak, _, turn = closed_loop_drift(gain=0.5, correction=True, compensate=BacklashParams(), reverse_at=2.0)
    print(f"rate reversal: peak drift vision only {vis_peak * 1e3:.4f} mm, backlash model {comp_peak * 1e3:.4f} mm")
    assert abs(turn) < 0.05                                       # it came back
    assert vis_peak > 0.05e-3
    assert comp_peak <= 0.05e-3


class DriverPlant(Plant):
    """Plant whose six axes are ctr_sim's StageDriverModel (PID at 1 kHz on the encoder, acceleration limits,
    the 0.2 mm stage backlash of ctr_sim/config/driver.yaml): the controller reads the encoders, the world
    sees the carriages."""

    def __init__(self, q, bias, rng, **kw):
        axes = pytest.importorskip("ctr_sim.axes")
        super().__init__(q, bias, 0.0, rng, **kw)
        self.driver = axes.StageDriverModel.from_yaml(ROBOT_YAML, DRIVER_YAML,
                                                      initial_positions=dict(zip(JOINT_NAMES, q)))
        self.backlash = float(self.driver.axes[0].backlash)

    def advance(self, qd, dt):
        self.driver.command(JOINT_NAMES, qd)
        self.driver.step(dt)
        self.q = self.driver.measured()["position"]
        tp = self.driver.true_positions()
        self.carriage = np.array([tp[n] for n in JOINT_NAMES[:3]])


def test_closed_loop_backlash_with_ctr_sim_driver():
    """Acceptance: mode I with ctr_sim's stage driver (0.2 mm backlash, PID lag, acceleration limits) and a
    reversal of the angle rate: the backlash model keeps the true tip within 0.05 mm of its reference (vision
    correction alone does not: test_closed_loop_backlash_rate_reversal, on the kinematic plant)."""
    rng = np.random.default_rng(3)
    core = make_core(backlash=BacklashParams())
    plant = DriverPlant(Q0, bias=math.radians(4.0), rng=rng)
    assert plant.backlash == pytest.approx(0.2e-3)
    t, last = 0.0, None
    for _ in range(1000):
        t += DT
        last = plant.camera(t) or last
        qd, st = core.step(t, ControllerInputs(plant.q.copy(), t, last, command=cmd_at(t)))
        plant.advance(qd, DT)
    assert core.set_mode(Mode.ORIENT)[0]
    ref, theta0 = plant.true_tip()
    peak, takeups = 0.0, 0
    for k in range(3000):
        t += DT
        last = plant.camera(t) or last
        r = 0.05 if k < 1500 else -0.05
        qd, st = core.step(t, ControllerInputs(plant.q.copy(), t, last, command=cmd_at(t, angle_rate=r)))
        assert st.mode == Mode.ORIENT, st.reasons
        takeups += st.backlash_takeup
        plant.advance(qd, DT)
        peak = max(peak, float(np.linalg.norm(plant.true_tip()[0] - ref)))
    print(f"ctr_sim driver, 0.2 mm backlash, rate reversal: peak drift with the backlash model {peak * 1e3:.4f} mm "
          f"({takeups} ticks of take-up)")
    assert takeups > 100                                  # both the start and the reversal needed a take-up
    assert peak <= 0.05e-3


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


def test_observation_frame_uses_the_encoder_at_the_image_stamp():
    """Stage jogging at 0.5 mm/s, vision 50 ms late, frame O placed at the encoders at the capture: with
    filter gain 1 the estimate equals the true tip to rounding (the current encoder would be 25 um off)."""
    rob = StraightWireRobot(bias=0.01)
    core = make_core(estimator_gain=1.0, correction_enabled=False)
    core.estimator.gain = 1.0
    q = Q0.copy()
    v = np.array([0.5e-3, 0.0, 0.0])
    t = 0.0
    history = {}
    for k in range(300):
        t = round(t + DT, 9)
        history[t] = q.copy()
        ob = None
        if k >= 100 and k % 100 == 0:
            ts = round(t - 0.05, 9)
            qs = history[ts]
            tip, ang = world_tip(rob, qs)
            ob = ObservationInput(tip - qs[:3], ang, ts)
        qd, st = core.step(t, ControllerInputs(q.copy(), t, ob, command=cmd_at(t, stage_velocity=v)))
        if ob is not None:
            np.testing.assert_allclose(st.tip_estimate, world_tip(rob, q)[0], atol=1e-12)
        q = q + qd * DT
    assert q[0] > 0.1e-3


def test_force_rule_is_mode_aware():
    """IDLE: the deliberate stage poke may exceed the 15 mN feed limit (puncture ~20 mN) up to
    idle_force_limit; ADVANCE holds at 15 mN (test_force_above_limit_stops_feed_within_two_cycles)."""
    rob = StraightWireRobot()
    core = make_core()
    q = Q0.copy()
    t = settle(core, q)
    S = np.eye(2) * 1e-10
    sp = core.p.supervisor
    for f, moving in ((0.025, True), (sp.idle_force_limit * 1.01, False)):
        t += DT
        qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), ForceInput(np.array([f, 0, 0]), S, t),
                                               cmd_at(t, stage_velocity=np.array([1e-5, 0, 0]))))
        assert (qd[0] > 0) == moving, st.reasons
    assert sp.force_limit < 0.020 < sp.idle_force_limit


def test_no_fault_before_the_first_joint_state():
    """A controller started before its driver waits (zero motion, no FAULT); once joint states came, their
    absence is a FAULT (test_estop_and_stale_joints_fault_and_reset)."""
    core = make_core()
    for k in range(1, 50):
        qd, st = core.step(k * DT, ControllerInputs(np.full(6, np.nan), -math.inf, None, command=cmd_at(k * DT)))
        assert st.mode == Mode.IDLE and not np.any(qd) and "waiting" in st.reasons[0]
    t = 50 * DT
    qd, st = core.step(t, ControllerInputs(Q0, t, None, command=cmd_at(t, stage_velocity=np.array([1e-5, 0, 0]))))
    assert st.mode == Mode.IDLE and qd[0] > 0
    t += 0.05
    qd, st = core.step(t, ControllerInputs(Q0, t - 0.05, None, command=cmd_at(t)))
    assert st.mode == Mode.FAULT and "measured_js" in st.fault


def test_contact_detector_thresholds_hysteresis_and_hold():
    """In contact from the tick the bound reaches force_on (not below it); free again only after the bound has
    stayed below force_off for `hold` seconds; the band between resets that clock; nan (no valid estimate)
    changes nothing: neither contact nor its end, nor the hold's clock."""
    s = laws.FreeOrientGains(force_on=3e-3, force_off=1.5e-3, hold=0.5)
    d = laws.ContactDetector(s)
    assert not d.update(0.0, 0.0)
    assert not d.update(0.1, 3e-3 * (1 - 1e-9))          # just below force_on
    assert d.update(0.2, 3e-3)                            # at force_on
    assert d.update(0.3, 1e-3) and d.update(0.3 + 0.5 - 1e-6, 1e-3)   # below force_off, hold not yet over
    assert not d.update(0.8, 1e-3)                        # hold over
    assert d.update(1.0, 5e-3)
    assert d.update(1.1, float("nan")) and d.update(1.3, 2e-3)        # no estimate, then the band resets the clock
    assert d.update(1.4, 0.0) and d.update(1.6, float("nan")) and d.update(1.8, 0.0)  # 0.4 s below since 1.4 s
    assert not d.update(1.9, 0.0)
    assert not d.update(2.0, float("nan"))               # free stays free
    assert d.update(3.0, 5e-3) and d.update(13.0, float("nan"))       # ten seconds without an estimate: in contact
    with pytest.raises(ValueError):
        laws.FreeOrientGains(force_on=1e-3, force_off=2e-3)
    with pytest.raises(ValueError):
        laws.FreeOrientGains(estimator_gain=1.5)


def test_free_orient_gains_only_in_manual_orient_without_contact():
    """controller.yaml's free_orient gains are in use in ORIENT under the operator's rate with no contact, and
    the base gains in IDLE, in contact (the force bound at force_on), under auto-orient and in ADVANCE.  Without
    contact_relief (with it, contact seen in ORIENT holds until the mode changes: test_orient_with_relief...)."""
    rob = StraightWireRobot()
    core = make_core(contact_relief=None)
    p = core.p
    assert p.free_orient is not None and p.free_orient.estimator_gain != p.estimator_gain
    q = Q0.copy()
    S = np.eye(2) * 1e-12

    def tick(t, force=0.0):
        f = ForceInput(np.array([force, 0.0, 0.0]), S, t)
        return core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), f, cmd_at(t)))[1]

    def gains():
        return core.estimator.gain, core.corrector.gains

    t = settle(core, q)
    st = tick(t)
    assert not st.free_orient_gains and gains() == (p.estimator_gain, p.correction)
    th = q[3] / R_I
    assert core.set_mode(Mode.ORIENT, [math.cos(th), math.sin(th), 0])[0]
    t += DT
    st = tick(t)
    assert st.free_orient_gains and gains() == (p.free_orient.estimator_gain, p.free_orient.correction)
    t += DT
    st = tick(t, force=p.free_orient.force_on)   # the 95 % bound of a near-exact estimate: >= force_on
    assert st.in_contact and not st.free_orient_gains and gains() == (p.estimator_gain, p.correction)
    for _ in range(int(p.free_orient.hold / DT) + 2):
        t += DT
        st = tick(t)
    assert not st.in_contact and st.free_orient_gains
    core.set_auto_orient(True)
    t += DT
    st = tick(t)
    assert not st.free_orient_gains and gains() == (p.estimator_gain, p.correction)
    core.set_auto_orient(False)
    assert core.set_mode(Mode.IDLE)[0]
    xT = np.array([math.cos(th), math.sin(th), 0.0])
    assert core.set_mode(Mode.ADVANCE, xT)[0]
    t += DT
    st = tick(t)
    assert not st.free_orient_gains and gains() == (p.estimator_gain, p.correction)


def _held_tip_core(contact_orient_correction):
    """A core in ORIENT whose wire tip the tissue holds at H, 40 um across the unloaded model's tip (the
    deflection of a loaded wire), with the force bound at force_on (in contact); the estimate converged onto
    the observed H before the mode change, so H is the tip reference.  Returns (core, robot, q, t, H, force)."""
    rob = StraightWireRobot()
    core = make_core(contact_orient_correction=contact_orient_correction, contact_relief=None)
    q = Q0.copy()
    tip0, ang = world_tip(rob, q)
    H = tip0 + np.array([-math.sin(ang), math.cos(ang), 0.0]) * 40e-6

    def held(t):
        return ObservationInput(tip=H - q[:3], tip_angle=ang, stamp=t)
    force = ForceInput(np.array([0.0, core.p.free_orient.force_on, 0.0]), np.eye(2) * 1e-12, 0.0)
    t = 0.0
    for _ in range(300):
        t += DT
        force.stamp = t
        core.step(t, ControllerInputs(q, t, held(t), force, cmd_at(t)))
    assert core.set_mode(Mode.ORIENT, [math.cos(ang), math.sin(ang), 0.0])[0]
    return core, rob, q, t, H, force, held


@pytest.mark.parametrize("law", ["pivot", "full"])
def test_contact_orient_pivot_places_the_unloaded_wire_through_the_held_tip(law):
    """Mode I in contact, no angle rate, the tip held by the tissue (it does not follow the stage).  "pivot"
    drives the stage until the UNLOADED model's tip lies on the held tip H, i.e. the straight wire through H
    (the deflection taken out), with the tip estimate and the reference left where they were; "full" (the
    blended estimate, already on H) leaves the stage where it is.  Checked on the stage the core drove."""
    core, rob, q, t, H, force, held = _held_tip_core(law)
    q0 = q.copy()
    for _ in range(10000):                     # 10 s (the PI settles with tau 1.7 s), integrating the stage
        t += DT
        force.stamp = t
        qd, st = core.step(t, ControllerInputs(q, t, held(t), force, cmd_at(t)))
        assert st.mode == Mode.ORIENT and st.in_contact
        q[:3] += qd[:3] * DT
        assert np.all(np.abs(qd[3:]) < 1e-15)    # no angle rate asked, the tip where ORIENT found it: the tubes
    model_tip = world_tip(rob, q)[0]           # stand (the feed's hold along the wire sees rounding only)
    if law == "pivot":
        np.testing.assert_allclose(model_tip, H, atol=0.5e-6)
        np.testing.assert_allclose(q[:3] - q0[:3], H - world_tip(rob, q0)[0], atol=0.5e-6)
    else:
        np.testing.assert_allclose(q[:3], q0[:3], atol=1e-6)


@pytest.mark.parametrize("in_contact", [True, False])
def test_advance_entered_in_contact_holds_the_stage(in_contact):
    """Mode II with x_T 1.5 deg off the wire (within the 2 deg that ADVANCE accepts): entered free, the law (seed
    eqs. 26-27) moves the stage to keep the model tip on x_T (feed * |x_T - wire direction|); entered in contact
    (the tip through the vessel wall), the stage
    holds and only the wire feeds ("guided": the vessel guides the tip), for the whole interval even when the
    force estimate then falls below force_off or fails (without contact_relief)."""
    rob = StraightWireRobot()
    core = make_core(contact_relief=None)
    q = Q0.copy()
    ang = world_tip(rob, q)[1]
    f_on = core.p.free_orient.force_on if in_contact else 0.0
    t = 0.0
    for _ in range(300):
        t += DT
        core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), ForceInput(np.array([0, f_on, 0]), np.eye(2) * 1e-12, t),
                                      cmd_at(t)))
    xT = np.array([math.cos(ang + math.radians(1.5)), math.sin(ang + math.radians(1.5)), 0.0])
    assert core.set_mode(Mode.ADVANCE, xT)[0]
    feed = 0.2e-3
    for k in range(200):
        t += DT
        f = ForceInput(np.zeros(3), np.eye(2) * 1e-12, t, valid=k % 2 == 0)   # near zero, or no estimate
        qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), f, cmd_at(t, feed_rate=feed)))
    assert st.mode == Mode.ADVANCE and qd[5] == pytest.approx(feed)
    stage = np.linalg.norm(qd[:3])
    if in_contact:
        assert stage == 0.0
    else:
        assert stage == pytest.approx(feed * 2 * math.sin(math.radians(0.75)), rel=0.05)  # |x_T - wire direction|


def test_guided_advance_survives_a_re_entry_until_the_wire_is_pulled_back_or_the_robot_moves():
    """A re-entry into ADVANCE after IDLE (a FAULT reset) stays guided while the wire has not been pulled back
    past its length at the first guided entry (minus GUIDED_RETRACT_MARGIN), even with the contact detector free
    by then (the estimate of a wire fed on reads low); not after the pull-back, nor after an IDLE stage jog."""
    from ctr_control.core import GUIDED_RETRACT_MARGIN

    rob = StraightWireRobot()
    core = make_core(contact_relief=None)
    q = Q0.copy()
    ang = world_tip(rob, q)[1]
    xT = np.array([math.cos(ang + math.radians(1.5)), math.sin(ang + math.radians(1.5)), 0.0])
    S = np.eye(2) * 1e-12
    t = 0.0

    def tick(force, **cmd):
        nonlocal t
        t += DT
        return core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), ForceInput(np.array([0, force, 0]), S, t),
                                             cmd_at(t, **cmd)))

    for _ in range(300):
        tick(core.p.free_orient.force_on)            # in contact
    assert core.set_mode(Mode.ADVANCE, xT)[0]
    qd, st = tick(0.0, feed_rate=0.2e-3)
    assert np.all(qd[:3] == 0.0)                      # guided
    for _ in range(int(core.p.free_orient.hold / DT) + 5):
        qd, st = tick(0.0, feed_rate=0.2e-3)          # valid near-zero estimates: the detector goes free
    assert not st.in_contact

    def re_enter():
        assert core.set_mode(Mode.IDLE)[0]
        tick(0.0)
        assert core.set_mode(Mode.ADVANCE, xT)[0]
        return tick(0.0, feed_rate=0.2e-3)[0]
    assert np.all(re_enter()[:3] == 0.0)              # still through the hole: guided
    q[5] -= GUIDED_RETRACT_MARGIN * 0.5
    assert np.all(re_enter()[:3] == 0.0)              # pulled back less than the margin
    q[5] -= GUIDED_RETRACT_MARGIN
    assert np.linalg.norm(re_enter()[:3]) > 0.0       # pulled back past it: the law again
    # an IDLE stage jog forgets it too
    q[5] += 2 * GUIDED_RETRACT_MARGIN
    for _ in range(300):
        tick(core.p.free_orient.force_on)
    assert core.set_mode(Mode.IDLE)[0] and core.set_mode(Mode.ADVANCE, xT)[0]
    for _ in range(50):                               # (the acceleration limit ramps the last stage motion down)
        qd = tick(core.p.free_orient.force_on, feed_rate=0.2e-3)[0]
    assert np.all(qd[:3] == 0.0)
    for _ in range(int(core.p.free_orient.hold / DT) + 5):
        tick(0.0, feed_rate=0.2e-3)
    assert core.set_mode(Mode.IDLE)[0]
    tick(0.0, stage_velocity=np.array([1e-5, 0.0, 0.0]))
    assert core.set_mode(Mode.ADVANCE, xT)[0]
    assert np.linalg.norm(tick(0.0, feed_rate=0.2e-3)[0][:3]) > 0.0


RELIEF = laws.ContactRelief(stiffness=60.0, time_constant=0.3, max_speed=0.3e-3, max_age=0.3, band=0.5e-3)


def _relief_core(mode, **kw):
    """A core with the contact relief (and ``kw`` CoreParams fields), in contact (the force bound at force_on
    across the wire), then put in ``mode`` along the wire.  Returns (core, robot, q, t, wire angle, unit normal n
    to the wire)."""
    rob = StraightWireRobot()
    core = make_core(**{"contact_relief": RELIEF, **kw})
    q = Q0.copy()
    ang = world_tip(rob, q)[1]
    n = np.array([-math.sin(ang), math.cos(ang), 0.0])
    t = 0.0
    for _ in range(300):
        t += DT
        f = ForceInput(n * core.p.free_orient.force_on, np.eye(2) * 1e-12, t)
        core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), f, cmd_at(t)))
    assert core.set_mode(mode, [math.cos(ang), math.sin(ang), 0.0])[0]
    return core, rob, q, t, ang, n


def test_guided_advance_with_relief_moves_the_stage_by_the_law_and_holds_without_an_estimate():
    """Mode II through the hole with contact_relief: the stage moves as laws.contact_relief says for the estimate
    (4 mN across the wire, 0.1 mN std; once the acceleration limit has let it reach that speed) while the wire
    feeds; with no valid estimate for max_age (invalid ones, or stale), it stops and the tick says why.  A load
    inside the confidence band moves nothing, nor do two estimates in a row that disagree."""
    core, rob, q, t, ang, n = _relief_core(Mode.ADVANCE)
    S = np.eye(2) * 1e-8
    F = n * 4e-3
    feed = 0.2e-3
    expect = laws.contact_relief(F[:2], S, ang, RELIEF, z=core.p.supervisor.force_z)
    assert expect @ n > 1e-4                              # along the load, m/s

    def run(ticks, force_of_t):
        nonlocal t
        for _ in range(ticks):
            t += DT
            qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), force_of_t(t), cmd_at(t, feed_rate=feed)))
        return qd, st
    qd, st = run(200, lambda t: ForceInput(F, S, t))
    assert st.mode == Mode.ADVANCE and qd[5] == pytest.approx(feed)
    np.testing.assert_allclose(qd[:3], expect, rtol=1e-9, atol=1e-15)
    cases = ((lambda t: ForceInput(F, S, t, valid=False), True), (lambda t: ForceInput(F, S, t - 0.5), False))
    for force, still in cases:
        qd, st = run(200, lambda t: ForceInput(F, S, t))
        assert np.linalg.norm(qd[:3]) > 0
        if still:                                 # invalid frames: the last valid one, 0.25 s old, still acts
            qd, st = run(250, force)
            np.testing.assert_allclose(qd[:3], expect, rtol=1e-9, atol=1e-15)
        qd, st = run(350, force)                  # older than max_age: the stage holds
        assert np.all(qd[:3] == 0.0) and qd[5] == pytest.approx(feed)
        assert any("contact relief: no valid force estimate" in r for r in st.reasons), st.reasons
    qd, st = run(200, lambda t: ForceInput(n * 6.0e-4, S, t))   # inside 1.645 sigma + the 0.5 mN band
    assert np.all(qd[:3] == 0.0)
    # it acts on two estimates in a row that agree: an estimate whose sign flips every frame moves nothing, and
    # of two that agree the smaller is taken
    count = iter(range(10**6))
    qd, st = run(200, lambda t: ForceInput(F if next(count) % 2 else -F, S, t))
    assert np.all(qd[:3] == 0.0) and any("disagree" in r for r in st.reasons), st.reasons
    count = iter(range(10**6))
    qd, st = run(200, lambda t: ForceInput(F if next(count) % 2 else 3 * F, S, t))
    np.testing.assert_allclose(qd[:3], expect, rtol=1e-9, atol=1e-15)


def test_orient_with_relief_moves_the_held_tip_with_the_stage():
    """Mode I through the hole with contact_relief: the relief adds its velocity to the pivot law's stage rates and
    moves the held tip reference with it (so the pivot correction does not undo the relief): over 0.5 s of a
    constant 4 mN load the reference moves by the law's velocity x time, across the wire; the contact latch holds
    when the load then falls below the detector's force_off for longer than its hold."""
    core, rob, q, t, ang, n = _relief_core(Mode.ORIENT)
    S = np.eye(2) * 1e-8
    F = n * 4e-3
    expect = laws.contact_relief(F[:2], S, ang, RELIEF, z=core.p.supervisor.force_z)
    ref0 = None
    for _ in range(500):
        t += DT
        qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), ForceInput(F, S, t), cmd_at(t)))
        if ref0 is None:
            ref0 = np.array(st.tip_reference)
    shift = np.array(st.tip_reference) - ref0
    np.testing.assert_allclose(shift, expect * 499 * DT, rtol=1e-9, atol=1e-15)
    assert qd[:3] @ n > 0
    for _ in range(int(core.p.free_orient.hold / DT) + 100):   # relieved: estimates near zero
        t += DT
        qd, st = core.step(t, ControllerInputs(q, t, obs_at(rob, q, t), ForceInput(np.zeros(3), S, t), cmd_at(t)))
    assert not st.in_contact and not st.free_orient_gains   # detector free, the latch keeps the contact law


def _exit_point(rob, q):
    """A in frame O for the straight-wire robot (the angle tube's arc of radius r, l_I along it)."""
    t1 = q[3] / rob.r
    return np.array([rob.r * math.sin(t1), rob.r * (1 - math.cos(t1)), 0.0])


def _clearance_core(mode, height, **kw):
    """_relief_core's core, set in ``mode`` with x_T turned from the wire so that A lies ``height`` [m] above the
    line along x_T through the tip B (the tick's tissue surface).  Returns (core, robot, q, t, unit normal n_w to
    the wire, unit normal n to x_T on A's side, the true height of A above that line as a function of q)."""
    core, rob, q, t, ang, n_w = _relief_core(Mode.ORIENT, **kw)
    l2 = float(q[5])
    d = math.asin(height / l2)
    u = np.array([math.cos(ang + d), math.sin(ang + d), 0.0])
    n = np.array([-u[1], u[0], 0.0])
    assert core.set_mode(Mode.IDLE)[0] and core.set_mode(mode, u)[0]
    b0 = world_tip(rob, q)[0]
    height_of = lambda q: float(n @ (q[:3] + _exit_point(rob, q) - b0))   # noqa: E731
    assert height_of(q) == pytest.approx(height, rel=1e-6)
    return core, rob, q, t, n_w, n, height_of


def _seen(rob, q, t):
    """A perfect camera's observation with A."""
    ob = obs_at(rob, q, t)
    ob.exit = _exit_point(rob, q)
    ob.exit_angle = q[3] / rob.r
    return ob


@pytest.mark.parametrize("frame_ticks", [1, 100])
def test_guided_relief_stops_the_angle_tube_end_at_the_tissue_clearance(frame_ticks):
    """Mode II through the hole with the relief driving the stage towards the tissue (a 4 mN load across the wire):
    A starts 100 um above the surface line.  The stage, integrated from the commanded rates, stops with A's true
    height (from the joints' geometry) within the stopping distance of the 40 um clearance, and the tick says why;
    a load the other way still moves the stage, away.  With a camera frame every 100 ticks (10 Hz) the stop falls
    between frames: the tick carries the last measurement on with the encoders."""
    clearance = 40e-6
    core, rob, q, t, n_w, n, height = _clearance_core(Mode.ADVANCE, 100e-6, tissue_clearance=clearance)
    S = np.eye(2) * 1e-8
    ticks_done, seen = 0, None

    def run(ticks, F):
        nonlocal t, ticks_done, seen
        for _ in range(ticks):
            t += DT
            if ticks_done % frame_ticks == 0:
                seen = _seen(rob, q, t)
            ticks_done += 1
            qd, st = core.step(t, ControllerInputs(q.copy(), t, seen, ForceInput(F, S, t), cmd_at(t)))
            q[:3] += np.asarray(qd[:3]) * DT
        return qd, st
    qd, st = run(2000, -n_w * 4e-3)
    assert height(q) == pytest.approx(clearance, abs=2e-6)
    assert np.all(qd[:3] == 0.0)
    assert any("tissue clearance" in r for r in st.reasons), st.reasons
    h0 = height(q)
    qd, st = run(300, n_w * 4e-3)                     # the load the other way: the relief lifts A
    assert qd[:3] @ n > 0 and height(q) > h0 + 10e-6


@pytest.mark.parametrize("tolerance, max_travel", [(30e-6, 1.5e-3), (0.0, 1.5e-3), (30e-6, 0.2e-3)])
def test_guided_advance_backs_the_stage_off_until_the_straight_wire_keeps_to_the_x_T_line(tolerance, max_travel):
    """Mode II through the hole, no load (the relief still), A 100 um above the x_T line through B0 (the tip where
    the stretch first saw it) and d0 = sqrt(l2^2 - h^2) = 5 mm behind B0 along x_T.  Fed 2 mm, the tip lies L =
    2 mm cos(delta) beyond B0, and a straight wire from A through B0 would hold it L h / d = 40 um off the line: the
    advance line (tolerance 30 um, 5 /s, 0.3 mm/s) commands the stage along -x_T at its speed limit.  Integrated,
    the stage backs off (the tip with it: this robot has no hole) until L h / d, from the joints' geometry here, is
    the tolerance: x = (L0 h - tol d0) / (h + tol) = 0.385 mm of travel; A's height does not change.  With the
    tolerance 0 (the law off) the stage does not move; with a travel limit of 0.2 mm it stops there, saying so."""
    h = 100e-6
    core, rob, q, t, n_w, n, height = _clearance_core(Mode.ADVANCE, h, advance_line_tolerance=tolerance,
                                                      advance_line_gain=5.0, advance_line_max_speed=0.3e-3,
                                                      advance_line_max_travel=max_travel)
    u = np.array([n[1], -n[0], 0.0])
    if u @ (world_tip(rob, q)[0] - (q[:3] + _exit_point(rob, q))) < 0:
        u = -u                                           # x_T from A towards the tip
    S = np.eye(2) * 1e-8
    seen = None

    def run(ticks, move):
        nonlocal t, seen
        for k in range(ticks):
            t += DT
            if k % 100 == 0:
                seen = _seen(rob, q, t)
            qd, st = core.step(t, ControllerInputs(q.copy(), t, seen, ForceInput(n_w * 0.0, S, t), cmd_at(t)))
            if move:
                q[:3] += np.asarray(qd[:3]) * DT
        return np.asarray(qd), st
    run(300, False)                                      # B0 and A measured, the wire not fed yet: no motion
    b0 = world_tip(rob, q)[0]
    q[5] += 2.0e-3
    qd, st = run(300, False)
    geometry = lambda q: ((world_tip(rob, q)[0] - b0) @ u, height(q), -(q[:3] + _exit_point(rob, q) - b0) @ u)  # noqa
    L0, h_now, d0 = geometry(q)
    assert L0 * h_now / d0 == pytest.approx(40e-6, rel=0.01)
    if tolerance == 0.0:
        assert np.all(qd[:3] == 0.0)
        return
    np.testing.assert_allclose(qd[:3], -0.3e-3 * u, atol=1e-12)
    assert any("advance line" in r for r in st.reasons), st.reasons
    stage0 = q[:3].copy()
    qd, st = run(4000, True)
    L, h_end, d = geometry(q)
    travel = q[:3] - stage0
    assert h_end == pytest.approx(h, abs=1e-9)
    if max_travel < 0.385e-3:
        assert travel @ -u == pytest.approx(max_travel, abs=1e-6)
        assert L * h_end / d == pytest.approx((L0 - max_travel) * h / (d0 + max_travel), rel=1e-3)   # > tolerance
        assert any("its limit" in r for r in st.reasons), st.reasons
    else:
        assert L * h_end / d == pytest.approx(tolerance, abs=0.3e-6)
        assert travel @ -u == pytest.approx((L0 * h - tolerance * d0) / (h + tolerance), rel=1e-3)
    assert abs(travel @ n) < 1e-9
    assert np.linalg.norm(qd[:3]) < 1e-6


def test_orient_through_the_hole_holds_only_the_turn_that_lowers_the_angle_tube_end():
    """Mode I through the hole with A 10 um above the surface line (clearance 40 um): of the operator's two turn
    directions, the one whose joint rates (without the rule) move A towards the surface, by A's kinematics
    v_A = v_stage + dl_I/dt (cos theta_L1, sin theta_L1), is held whole (stage, angle tube and feed); the other
    passes unchanged."""
    rates = {}
    for clearance in (0.0, 40e-6):
        for sign in (1.0, -1.0):
            core, rob, q, t, n_w, n, _ = _clearance_core(Mode.ORIENT, 10e-6, tissue_clearance=clearance,
                                                         contact_relief=None)
            for _ in range(300):
                t += DT
                qd, st = core.step(t, ControllerInputs(q, t, _seen(rob, q, t), ForceInput(
                    n_w * core.p.free_orient.force_on, np.eye(2) * 1e-12, t), cmd_at(t, angle_rate=sign * 0.02)))
            rates[clearance, sign] = np.asarray(qd), st, n
    t1 = Q0[3] / R_I
    e1 = np.array([math.cos(t1), math.sin(t1), 0.0])
    down = [s for s in (1.0, -1.0) if (rates[0.0, s][0][:3] + rates[0.0, s][0][3] * e1) @ rates[0.0, s][2] < 0]
    assert len(down) == 1
    held, st, _ = rates[40e-6, down[0]]
    assert np.all(held[[0, 1, 2, 3, 5]] == 0.0) and any("tissue clearance" in r for r in st.reasons)
    np.testing.assert_array_equal(rates[40e-6, -down[0]][0], rates[0.0, -down[0]][0])


@pytest.mark.parametrize("shift_um, want_um_s", [(20.0, -100.0), (-20.0, 100.0), (200.0, -500.0)])
def test_orient_through_the_hole_feeds_the_tip_back_along_the_wire(shift_um, want_um_s):
    """Mode I through the hole: the camera sees the tip ``shift_um`` further along the wire than where ORIENT
    found it (the wire slid through the hole); once the estimate has taken the observation in, the guide wire
    feeds at -gain x shift (gain 5 /s), limited to 0.5 mm/s.  A shift across the wire (the swing about the hole)
    feeds nothing; out of contact nothing either (the free wire's tip is held by the stage)."""
    core, rob, q, t, ang, n = _relief_core(Mode.ORIENT, contact_orient_feed_gain=5.0,
                                           contact_orient_feed_max_speed=0.5e-3)
    along = np.array([math.cos(ang), math.sin(ang), 0.0])
    S = np.eye(2) * 1e-8
    F = n * 4e-3

    def run(ticks, offset, force):
        nonlocal t
        for _ in range(ticks):
            t += DT
            ob = obs_at(rob, q, t)
            ob.tip = ob.tip + offset
            qd, st = core.step(t, ControllerInputs(q, t, ob, ForceInput(force, S, t), cmd_at(t)))
        return qd, st
    qd, st = run(50, np.zeros(3), F)                   # ORIENT holds the tip where it began
    assert abs(qd[5]) < 1e-9
    qd, st = run(1500, shift_um * 1e-6 * along, F)
    assert st.mode == Mode.ORIENT and st.in_contact
    assert qd[5] == pytest.approx(want_um_s * 1e-6, rel=1e-3)
    qd, st = run(1500, 30e-6 * n, F)                    # across the wire: no feed
    assert abs(qd[5]) < 1e-9


def test_orient_feeds_nothing_with_the_wire_free():
    core = make_core(contact_relief=RELIEF, contact_orient_feed_gain=5.0)
    rob = StraightWireRobot()
    q = Q0.copy()
    ang = world_tip(rob, q)[1]
    t = settle(core, q)
    assert core.set_mode(Mode.ORIENT, [math.cos(ang), math.sin(ang), 0.0])[0]
    for _ in range(1000):
        t += DT
        ob = obs_at(rob, q, t)
        ob.tip = ob.tip + 20e-6 * np.array([math.cos(ang), math.sin(ang), 0.0])
        qd, st = core.step(t, ControllerInputs(q, t, ob, ForceInput(np.zeros(3), np.eye(2) * 1e-12, t), cmd_at(t)))
    assert not st.in_contact and qd[5] == 0.0


def test_orient_feed_parameters_are_checked():
    from dataclasses import replace

    p = CoreParams.from_yaml(CONTROLLER_YAML)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="contact_orient_feed_gain"):
            replace(p, contact_orient_feed_gain=bad)


def test_model_keeper_refreshes_at_each_check_of_its_period_despite_jitter_and_at_once_for_a_new_jacobian():
    from ctr_control.core import ModelKeeper

    keeper = ModelKeeper(0.02, 5e-3, check_period=0.02)
    rng = np.random.default_rng(1)
    q = np.array(Q0, dtype=float)
    checks = 0.02 * np.arange(1, 51) + rng.uniform(-1e-3, 1e-3, 50)   # a 50 Hz timer with +-1 ms of jitter
    due = []
    for t in checks:
        q[3] += 1e-5                    # the tube joints move between checks
        due.append(keeper.due(t, q))
    assert all(due)                     # each check refreshes (equal periods: none skipped for being early)
    t = checks[-1]
    assert not keeper.due(t + 1e-3, q)                               # nothing new within the period
    assert keeper.due(t + 2e-3, q, jacobian_stamp=7.0)               # a new Jacobian message: at once
    assert not keeper.due(t + 3e-3, q, jacobian_stamp=7.0)           # the same one again: not
    assert keeper.due(t + 4e-3, q, new_observation=True)             # a new observation: at once
    still = ModelKeeper(0.02, 5e-3, check_period=0.02)
    assert still.due(0.02, q) and not still.due(0.04, q)             # joints unchanged: no refresh at the period
