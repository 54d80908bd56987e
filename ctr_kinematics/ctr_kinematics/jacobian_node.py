"""Jacobian node (issue 3): the tip Jacobian of the stenting robot at the OBSERVED state, and the tip pose.

A thin adapter around :class:`ctr_kinematics.jacobian_step.JacobianStep` (the closed-loop harness runs the same
step) and :class:`ctr_kinematics.stent_robot.StentRobot` (docs/architecture.md "Robot model"); no mechanics here.

Subscribes
  guidewire/observation (ctr_msgs/GuideWireObservation, DEFAULT_QOS): what vision saw, frame O.
  measured_js (sensor_msgs/JointState; a deep polled queue, ctr_common.node_util.JointFeed): the joint encoders
    (the stage ENCODER position).
  force/estimate (ctr_msgs/TipForce, DEFAULT_QOS): only with assumption = constant_force, for the load direction n.
Publishes
  kinematics/jacobian (ctr_msgs/CtrJacobian): on every valid observation, StentRobot.jacobian (seed eq. 23 with
    the corrected eq. 20) at the pose built by StentRobot.pose_from_observation from the observation and the
    joints; header = the observation's stamp, frame_id "ctr_O"; columns JOINT_NAMES; rows v_B = (vx, vy, vz) in
    frame O [m/s per joint unit].
  measured_cp (geometry_msgs/PoseStamped, frame_id "ctr_world"): the tip B in the world = the stage ENCODER
    position interpolated at the observation's stamp + the observed tip (frame O, whose axes are the world's);
    orientation = rotation about z by the observed tip angle theta_L2.
  kinematics/jacobian_model (ctr_msgs/CtrJacobian, only when model_rate_hz > 0): a MODEL-ONLY Jacobian from
    measured_js alone (StentRobot.forward with an unloaded, straight wire, frozen_shape), published at
    model_rate_hz while no valid observation is more recent than observation_timeout_s; header = the joints'
    stamp.  What the controller should do with it: nothing that closes a loop on the tip.  It ignores any tip
    load (a loaded wire's tip is elsewhere), so use it only to keep joint-space motions and the operator display
    going while vision is out (e.g. to scale or limit commanded rates, or to retract), never as a substitute
    for kinematics/jacobian in mode I/II, which should stop (or fault) on a stale observation as usual.
  diagnostics (1 Hz): drop counters per input topic and per cause, observations used, fallbacks.

Malformed input (docs/architecture.md "Topics") is dropped, counted and logged once per cause (throttled): NaN /
infinite values, centreline x/y of different lengths, a frame_id other than "ctr_O", a stale or future stamp, joint
states with missing / duplicate / non-finite joints or mismatched arrays.  An observation with valid = false is
not malformed: it is counted (observations_invalid) and nothing is published for it.

The helpers it shares with the vision and force nodes live in ctr_common (inputs.JointHistory,
inputs.parse_observation, node_util.JointFeed, node_util.declare).
"""
from __future__ import annotations

import math

import numpy as np
from ctr_msgs.msg import CtrJacobian, GuideWireObservation, TipForce
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.time import Time

from ctr_common.inputs import FRAME_O, FRAME_WORLD, JointHistory, Observation, parse_observation
from ctr_common.node_util import DEFAULT_QOS, Diagnostics, JointFeed, declare, now_seconds, run
from ctr_common.validate import InputError, stamp_seconds
from ctr_common.contract import JOINT_NAMES
from ctr_kinematics.jacobian_step import JacobianStep
from ctr_kinematics.stent_robot import ASSUMPTIONS, StentRobot

OBSERVATION_TOPIC = "guidewire/observation"
JOINTS_TOPIC = "measured_js"
FORCE_TOPIC = "force/estimate"


# ------------------------------------------------------------------------------------------------------------
# the node
# ------------------------------------------------------------------------------------------------------------
class JacobianNode(Node):
    """kinematics/jacobian and measured_cp from guidewire/observation + measured_js (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("jacobian_node", **kwargs)
        p = lambda *a: declare(self, *a)  # noqa: E731
        robot_yaml = p("robot_yaml", "", "path of robot.yaml ('' = ctr_kinematics' own config/robot.yaml)")
        self.assumption = p("assumption", "frozen_shape",
                            "Jacobian assumption: frozen_shape (seed 000's Leibniz step) or constant_force "
                            "(tip force held constant in frame O; needs force/estimate for n)")
        self.max_obs_age = p("max_observation_age_s", 0.5, "observations older than this are dropped [s]")
        self.max_js_age = p("max_joint_age_s", 0.5, "measured_js messages older than this are dropped [s]")
        self.max_js_gap = p("joint_max_gap_s", 0.1,
                            "largest gap [s] between the observation's stamp and the measured_js used")
        self.max_force_age = p("max_force_age_s", 0.5,
                               "constant_force: newest valid force/estimate may be this old [s], else frozen_shape")
        self.model_rate = p("model_rate_hz", 0.0, "rate of the model-only Jacobian [Hz]; 0 = off")
        self.obs_timeout = p("observation_timeout_s", 0.5,
                             "model-only Jacobian only when no valid observation is newer than this [s]")
        if self.assumption not in ASSUMPTIONS:
            raise ValueError(f"parameter assumption must be one of {ASSUMPTIONS}, got {self.assumption!r}")
        for name in ("max_observation_age_s", "max_joint_age_s", "joint_max_gap_s", "max_force_age_s",
                     "observation_timeout_s"):
            if not self.get_parameter(name).value > 0:
                raise ValueError(f"parameter {name} must be > 0 [s]")
        if not (math.isfinite(self.model_rate) and self.model_rate >= 0):
            raise ValueError("parameter model_rate_hz must be >= 0 [Hz]")
        # Joint limits are the supervisor's business: the Jacobian is defined outside them too.
        self.robot = StentRobot.from_yaml(robot_yaml or None, enforce_limits=False)
        self.joints = JointHistory(JOINT_NAMES)
        self.step = JacobianStep(self.robot, self.assumption, self.max_force_age)   # the harness's too
        self._last_obs_wall = -math.inf
        self._counts = {"observations_invalid": 0, "model_jacobians": 0}
        self.diag = Diagnostics(self, status_fn=self._status)
        self.pub_jac = self.create_publisher(CtrJacobian, "kinematics/jacobian", DEFAULT_QOS)
        self.pub_cp = self.create_publisher(PoseStamped, "measured_cp", DEFAULT_QOS)
        self.joint_feed = JointFeed(self, self.joints, self.max_js_age)
        self.create_subscription(GuideWireObservation, OBSERVATION_TOPIC, self._on_observation, DEFAULT_QOS)
        if self.assumption == "constant_force":
            self.create_subscription(TipForce, FORCE_TOPIC, self._on_force, DEFAULT_QOS)
        self.pub_model = None
        if self.model_rate > 0:
            self.pub_model = self.create_publisher(CtrJacobian, "kinematics/jacobian_model", DEFAULT_QOS)
            self.create_timer(1.0 / self.model_rate, self._on_model_timer)

    def close(self):
        """Before destroy_node: the joint feed's polled subscription."""
        self.joint_feed.close()

    def _status(self):
        return 0, "ok", dict(self._counts, **self.step.counts, assumption=self.assumption)

    # --- inputs -------------------------------------------------------------------------------------------------
    def _on_force(self, msg: TipForce):
        if not msg.valid:
            return
        try:
            self.step.force(stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec), float(msg.direction))
        except ValueError as err:
            self.diag.drop(FORCE_TOPIC, InputError("non_finite", str(err)))
            return
        self.diag.counter(FORCE_TOPIC).ok()

    def _on_observation(self, msg: GuideWireObservation):
        try:
            obs = parse_observation(msg, now_seconds(self), self.max_obs_age)
            if not obs.valid:
                self._counts["observations_invalid"] += 1
                self.diag.counter(OBSERVATION_TOPIC).ok()
                return
            self.joint_feed.update()
            q = self.joints.at(obs.stamp, self.max_js_gap)
        except InputError as err:
            self.diag.drop(OBSERVATION_TOPIC, err)
            return
        try:
            jac, _ = self.step.jacobian(obs, q)
        except ValueError as err:
            self.diag.drop(OBSERVATION_TOPIC, InputError("model_domain", str(err)))
            return
        self.diag.counter(OBSERVATION_TOPIC).ok()
        self.pub_jac.publish(self._jacobian_msg(msg.header.stamp, jac))
        self.pub_cp.publish(self._tip_pose_msg(msg.header.stamp, q, obs))
        self._last_obs_wall = now_seconds(self)

    def _on_model_timer(self):
        if now_seconds(self) - self._last_obs_wall < self.obs_timeout:
            return
        self.joint_feed.update()
        latest = self.joints.latest()
        if latest is None or now_seconds(self) - latest[0] > self.max_js_age:
            return
        stamp, q = latest
        try:
            jac = self.robot.jacobian(self.robot.forward(q), "frozen_shape")
        except ValueError as err:
            self.diag.drop(JOINTS_TOPIC, InputError("model_domain", str(err)))
            return
        self.pub_model.publish(self._jacobian_msg(Time(nanoseconds=int(round(stamp * 1e9))).to_msg(), jac))
        self._counts["model_jacobians"] += 1

    # --- outputs ------------------------------------------------------------------------------------------------
    @staticmethod
    def _jacobian_msg(stamp, jac: np.ndarray) -> CtrJacobian:
        m = CtrJacobian()
        m.header.stamp = stamp
        m.header.frame_id = FRAME_O
        m.joint_names = list(JOINT_NAMES)
        m.rows, m.cols = jac.shape
        m.data = np.ascontiguousarray(jac, dtype=float).ravel().tolist()
        return m

    @staticmethod
    def _tip_pose_msg(stamp, q: dict, obs: Observation) -> PoseStamped:
        m = PoseStamped()
        m.header.stamp = stamp
        m.header.frame_id = FRAME_WORLD
        m.pose.position.x = q["stage_x"] + float(obs.tip[0])
        m.pose.position.y = q["stage_y"] + float(obs.tip[1])
        m.pose.position.z = q["stage_z"]
        m.pose.orientation.z = math.sin(0.5 * obs.tip_angle)
        m.pose.orientation.w = math.cos(0.5 * obs.tip_angle)
        return m


def main(args=None):
    return run(JacobianNode, args=args)


if __name__ == "__main__":
    main()
