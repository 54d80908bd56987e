"""The Jacobian step: the tip Jacobian of the stenting robot at an OBSERVED state (one home for the Jacobian node
and the closed-loop harness).

For each valid guide-wire observation (ctr_common.inputs.Observation, frame O) and the joints at its stamp, the
pose is built by StentRobot.pose_from_observation (the wire's load fitted to what vision saw: exit A, tip B, the
angles and, when given, the centreline) and its Jacobian by StentRobot.jacobian (seed 000 eq. 23, with the
corrected eq. 20; docs/architecture.md "Robot model"): rows v_B = (vx, vy, vz) in frame O [m/s per joint unit],
columns ctr_common.contract.JOINT_NAMES.

Assumptions (StentRobot.jacobian): ``frozen_shape``, the seed's (the wire's shape is held while the joints move),
or ``constant_force`` (the tip force is held constant in frame O), which needs the load direction n from the
newest valid force estimate no older than ``max_force_age`` [s] around the observation's stamp; without one, or
where the beam model has no solution for that n, the step falls back to frozen_shape and counts it.
"""
from __future__ import annotations

import math

import numpy as np

from ctr_kinematics.stent_robot import ASSUMPTIONS


class JacobianStep:
    """JacobianStep(robot, assumption, max_force_age) -- robot: a ctr_kinematics.stent_robot.StentRobot;
    assumption: one of ASSUMPTIONS; max_force_age [s] > 0 (constant_force only).

    ``force(stamp, n)`` keeps the newest valid force estimate's load direction n [-] (Howell's n_F) at its stamp
    [s]; ``jacobian(obs, q)`` returns (J 3x6, pose) for a valid observation ``obs`` and the joints ``q`` (mapping
    JOINT_NAMES -> [m]) at its stamp, or raises ValueError when the beam model has no solution under frozen_shape
    (the node counts it as model_domain).  ``counts``: jacobians, constant_force_fallbacks."""

    def __init__(self, robot, assumption: str = "frozen_shape", max_force_age: float = 0.5):
        if assumption not in ASSUMPTIONS:
            raise ValueError(f"assumption must be one of {ASSUMPTIONS}, got {assumption!r}")
        if not (isinstance(max_force_age, (int, float)) and math.isfinite(max_force_age) and max_force_age > 0):
            raise ValueError(f"max_force_age must be finite and > 0 [s], got {max_force_age!r}")
        self.robot = robot
        self.assumption = assumption
        self.max_force_age = float(max_force_age)
        self._force_n = None    # (stamp [s], n) of the newest valid force estimate
        self.counts = {"jacobians": 0, "constant_force_fallbacks": 0}

    def force(self, stamp: float, n: float) -> None:
        """A valid force estimate's load direction n [-] (ctr_msgs/TipForce ``direction``) at ``stamp`` [s];
        ValueError when n is not finite."""
        if not math.isfinite(n):
            raise ValueError("force direction n is not finite")
        self._force_n = (float(stamp), float(n))

    def jacobian(self, obs, q) -> tuple[np.ndarray, object]:
        """(J 3x6 frame O, the StentRobot pose) at the valid observation ``obs`` with joints ``q`` (module
        docstring); ValueError outside the beam model's domain under frozen_shape."""
        n = None
        if self.assumption == "constant_force" and self._force_n is not None \
                and abs(obs.stamp - self._force_n[0]) <= self.max_force_age:
            n = self._force_n[1]
        centerline = obs.centerline if len(obs.centerline) else None
        try:
            pose = self.robot.pose_from_observation(obs.exit, obs.tip, obs.exit_angle, obs.tip_angle, centerline,
                                                    joints=q, n=n)
            assumption = self.assumption
            if assumption == "constant_force" and pose.cantilever is None:
                assumption = "frozen_shape"
                self.counts["constant_force_fallbacks"] += 1
            J = self.robot.jacobian(pose, assumption)
        except ValueError:
            if self.assumption != "constant_force":
                raise
            # constant_force outside the beam model's domain for this n: the seed's assumption still holds
            pose = self.robot.pose_from_observation(obs.exit, obs.tip, obs.exit_angle, obs.tip_angle, joints=q)
            J = self.robot.jacobian(pose, "frozen_shape")
            self.counts["constant_force_fallbacks"] += 1
        self.counts["jacobians"] += 1
        return np.asarray(J, dtype=float), pose
