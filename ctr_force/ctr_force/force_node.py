"""Force node: the guide wire's tip force from each observation, by ctr_force.pipeline.ForcePipeline.

A thin adapter (no mechanics here): the pipeline's parameters (ctr_force.pipeline.PARAMETERS, the same table
ctr_sim.closed_loop builds its pipeline from), topics, QoS and a worker thread.

Subscribes guidewire/observation (ctr_msgs/GuideWireObservation, frame O), measured_js (a deep polled queue,
ctr_common.node_util.JointFeed; joint guide_wire = l_II, the wire's free length, which is the observed arc length
from A to B) and, when the vessel changes the model (``prior_in_vessel`` or ``through_hole`` set), controller/state
(ctr_common.node_util.ControllerModeWatch; older than 1 s counts as none).
Each observation is taken and validated by a thread of its own (ctr_common.node_util.SubscriptionFeed, not the
executor) and estimated on a thread of the node's own
(ctr_common.worker.LatestWorker): an observation that arrives while the one before still waits replaces it (counted
in diagnostics as observations_skipped), so an estimate is never more than one fit older than its observation.
Publishes (stamp = the observation's, frame_id "ctr_O")
  force/estimate (ctr_msgs/TipForce): valid, force (frame O), magnitude |F|, vertical P, direction n_F, covariance,
    residual, and reason: the model that produced a valid estimate ("whole wire", "through hole", "free clamp"),
    or why it is invalid.  An invalid estimate carries zeros elsewhere; its reason is logged (throttled) and
    counted in diagnostics.
  measured_cf (geometry_msgs/WrenchStamped, force only): the same force, published when the estimate is valid, and
    as zero when the estimate is invalid for "no contact" (no normal force above contact_sigma std: a straight
    wire) unless the shape is also unexplained ("residual too large").  For any other failure nothing is
    published, so a consumer's staleness watchdog notices.
The models, priors and re-estimates: ctr_force.pipeline's docstring.
"""
from __future__ import annotations

import math
import re

import numpy as np
from ctr_msgs.msg import GuideWireObservation, TipForce
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node

from ctr_common.inputs import FRAME_O, JointHistory, parse_observation
from ctr_common.node_util import (DEFAULT_QOS, ControllerModeWatch, Diagnostics, JointFeed, declare, now_seconds,
                                  SubscriptionFeed, declare_worker_priority, run)
from ctr_common.validate import DropCounter, InputError
from ctr_common.worker import LatestWorker
from ctr_force.pipeline import PARAMETERS, ForceConfig, ForceOutput, ForcePipeline
from ctr_kinematics.stent_robot import StentRobot

# the counter of estimations that raised (an observation already counted accepted on its topic)
ESTIMATION = "force_estimation"

class ForceNode(Node):
    """force/estimate and measured_cf from guidewire/observation + measured_js (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("force_node", **kwargs)
        p = lambda *a: declare(self, *a)  # noqa: E731
        robot_yaml = p("robot_yaml", "", "path of robot.yaml ('' = ctr_kinematics' own config/robot.yaml)")
        values = {name: p(name, default, text) for name, (default, text) in PARAMETERS.items()}
        self.max_obs_age = p("max_observation_age_s", 0.5, "observations older than this are dropped [s]")
        self.max_js_age = p("max_joint_age_s", 0.5, "measured_js messages older than this are dropped [s]")
        self.max_js_gap = p("joint_max_gap_s", 0.5, "largest gap between an observation and the l_II used [s]")
        for name in ("max_observation_age_s", "max_joint_age_s", "joint_max_gap_s"):
            if not self.get_parameter(name).value > 0:
                raise ValueError(f"parameter {name} must be > 0 [s]")
        robot = StentRobot.from_yaml(robot_yaml or None)
        self.config = ForceConfig.from_parameters(values, robot.wire_EI, robot.angle_tube_radius)
        self.pipeline = ForcePipeline(self.config)
        self.joints = JointHistory(("guide_wire", "angle_tube"))   # the free length; the exit-angle track
        self.invalid = DropCounter()
        self.diag = Diagnostics(self, status_fn=self._status)
        self.pub_est = self.create_publisher(TipForce, "force/estimate", DEFAULT_QOS)
        self.pub_cf = self.create_publisher(WrenchStamped, "measured_cf", DEFAULT_QOS)
        self.joint_feed = JointFeed(self, self.joints, self.max_js_age)
        # the fit (1-50 ms, more on a loaded machine) runs on a thread of its own, for the newest observation
        prio = declare_worker_priority(self)
        on_error = lambda exc: self.diag.drop(ESTIMATION, InputError("processing_error", repr(exc)))  # noqa: E731
        self.worker = LatestWorker(lambda job: self._estimate(*job), "force-worker", on_error=on_error,
                                   realtime_priority=prio)
        # the observations are taken by a thread of their own at the worker's priority, not by the executor
        self.obs_feed = SubscriptionFeed(self, GuideWireObservation, "guidewire/observation", DEFAULT_QOS,
                                         self._on_observation, "force-observations", realtime_priority=prio,
                                         on_error=on_error)
        cfg = self.config
        self.mode_watch = (ControllerModeWatch(self, self.diag)
                           if cfg.prior_in_vessel or cfg.through_hole != "off" else None)

    def close(self):
        """Before destroy_node: the observation feed, the estimation thread, then the joint feed's polled
        subscription."""
        self.obs_feed.close()
        self.worker.close()
        self.joint_feed.close()

    def _status(self):
        extra = dict(self.pipeline.counts, prior=self.config.prior, estimates_invalid=self.invalid.dropped,
                     observations_skipped=self.worker.skipped, worker_realtime=self.worker.realtime)
        extra.update({f"estimates_invalid.{k}": v for k, v in sorted(self.invalid.counts.items())})
        extra.update({f"refits_failed.{k}": v for k, v in sorted(self.pipeline.failures.items())})
        return 0, "ok", extra

    # --- inputs -------------------------------------------------------------------------------------------------
    def _mode(self):
        """The controller's mode (ControllerState.MODE_*), None without a recent controller/state or a watch."""
        return None if self.mode_watch is None else self.mode_watch.mode()

    def _on_observation(self, msg: GuideWireObservation):
        try:
            obs = parse_observation(msg, now_seconds(self), self.max_obs_age)
            if obs.valid:
                self.joint_feed.update()
            joints = self.joints.at(obs.stamp, self.max_js_gap) if obs.valid else None
            length = joints["guide_wire"] if joints is not None else None
            if length is not None and not length > 0:
                raise InputError("bad_wire_length", f"guide_wire = {length!r} m must be > 0")
            angle_tube = joints["angle_tube"] if joints is not None else None
        except InputError as err:
            self.diag.drop("guidewire/observation", err)
            return
        self.diag.counter("guidewire/observation").ok()
        self.worker.submit((msg.header, obs, length, angle_tube))

    def _estimate(self, header, obs, length, angle_tube=None):
        """The estimate for one validated observation (worker thread; the newest one waiting), published; the angle
        tube's joint [m] at its stamp feeds the pipeline's exit-angle track."""
        out = self.pipeline.estimate(obs, length if length is not None else math.nan, self._mode(), angle_tube)
        if not out.valid:
            self._publish_invalid(header, out)
            return
        msg = TipForce()
        msg.header = header
        msg.valid = True
        msg.force.x, msg.force.y = float(out.force[0]), float(out.force[1])
        msg.magnitude, msg.vertical, msg.direction = out.magnitude, out.vertical, out.direction
        msg.covariance = [float(v) for v in out.covariance.ravel()]
        msg.residual = out.residual
        msg.reason = out.reason
        self.pub_est.publish(msg)
        self._publish_wrench(header, out.force)

    # --- outputs ------------------------------------------------------------------------------------------------
    def _publish_invalid(self, header, out: ForceOutput):
        """force/estimate with valid = false and its reason; out.free ("no contact" with an explained shape) also
        publishes measured_cf = 0, the known zero force."""
        reason = out.reason
        # one count per stated reason, keyed by its words (numbers removed)
        causes = [" ".join(w for w in part.split(":")[0].split(" (")[0].split() if not re.search(r"\d", w))
                  for part in reason.split("; ")]
        log = [self.invalid.drop(c) for c in causes]
        if any(log):
            self.get_logger().warning(f"force estimate invalid: {reason} (published with valid=false; counted in "
                                      "diagnostics; logged at most every 5 s per reason)")
        msg = TipForce()
        msg.header = header
        msg.valid = False
        msg.reason = reason
        if out.free:   # the band of the known zero force (ForcePipeline._invalid)
            msg.covariance = [float(v) for v in out.covariance.ravel()]
            msg.residual = float(out.residual)
        self.pub_est.publish(msg)
        if out.free:
            self._publish_wrench(header, np.zeros(2))

    def _publish_wrench(self, header, force):
        w = WrenchStamped()
        w.header.stamp = header.stamp
        w.header.frame_id = FRAME_O
        w.wrench.force.x, w.wrench.force.y = float(force[0]), float(force[1])
        self.pub_cf.publish(w)


def main(args=None):
    return run(ForceNode, args=args)


if __name__ == "__main__":
    main()
