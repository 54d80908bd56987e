"""The stenting robot of docs/architecture.md "Robot model" (seed 000 Sec. 4): forward kinematics and Jacobians.

Frames and joints (docs/architecture.md): frame O at the support-tube tip, x_O the insertion direction, y_O the
bending direction, z_O out of the image; frame W (stage) has parallel axes and its origin where O is at
zero stage joints, so O = (stage_x, stage_y, stage_z) in W.  Joints [m]: stage_x, stage_y, stage_z,
angle_tube = l_I, stent_pusher = l_s, guide_wire = l_II.  SI units, angles [rad] counter-clockwise
about z_O.

Model:
* Angle tube: circular arc of radius r_I bending towards +y_O; its tip A = r_I (sin tau, 1 - cos tau),
  tube tangent tau = l_I / r_I.  The guide wire leaves A at the exit angle theta_L1 = tau + offset,
  where ``exit_angle_offset`` is a calibrated bias of the wire's exit direction against the tube tip
  (what seed eq. 28 compensates; default 0).  A itself stays on the tube arc.
* Guide wire: exact cantilever (ctr_kinematics.beam) of free length l_II clamped at A along theta_L1,
  loaded at its tip B by F = P(-n, 1) in the clamp frame at A (Howell's sign).  theta_L2 is the
  absolute tip angle in frame O.
* The stent pusher does not move B (its Jacobian column is zero).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ctr_common.config import config_file
from ctr_common.contract import JOINT_NAMES

from .beam import Cantilever, _finite, cantilever_from_load, solve_cantilever

__all__ = [
    "JointLimit",
    "RobotPose",
    "StentRobot",
    "default_robot_yaml",
    "force_to_load",
    "load_to_force",
]

ASSUMPTIONS = ("frozen_shape", "constant_force")


@dataclass(frozen=True)
class JointLimit:
    """Position limits [m] (and, for the controller, velocity [m/s] / acceleration [m/s^2] bounds)."""

    min: float
    max: float
    max_velocity: float = math.inf
    max_acceleration: float = math.inf


def _rot(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def load_to_force(P, n, exit_angle):
    """Tip force in frame O [N] (array [Fx, Fy]) of the clamp-frame load F_A = P(-n, 1) at exit angle theta_L1."""
    return _rot(_finite("exit_angle", exit_angle)) @ np.array([-_finite("n", n) * _finite("P", P), float(P)])


def force_to_load(force_O, exit_angle):
    """Clamp-frame load (P, n) of a tip force given in frame O [N] (inverse of :func:`load_to_force`).

    ``F_A = R(-theta_L1) F_O``, ``P = F_A,y``, ``n = -F_A,x / F_A,y``.  A zero force gives (0, 0).  A force
    along the wire's clamp tangent (F_A,y = 0, F_A,x != 0) has no (P, n): ValueError.
    """
    f = np.asarray(force_O, dtype=float).reshape(-1)
    if f.shape != (2,) or not np.all(np.isfinite(f)):
        raise ValueError(f"force_O must be 2 finite numbers [N], got {force_O!r}")
    fa = _rot(-_finite("exit_angle", exit_angle)) @ f
    if fa[1] == 0.0:
        if fa[0] == 0.0:
            return 0.0, 0.0
        raise ValueError("force_O is along the clamp tangent at A: F = P(-n, 1) cannot represent it (P = 0, |n| = inf)")
    return float(fa[1]), float(-fa[0] / fa[1])


@dataclass(frozen=True)
class RobotPose:
    """Robot state in frame O (SI).  Built by :meth:`StentRobot.forward` or :meth:`StentRobot.pose_from_observation`.

    exit: A [m] (array [x, y]); tip: B [m]; exit_angle: theta_L1 [rad] (wire tangent at A, offset included);
    tip_angle: theta_L2 [rad] (absolute, frame O); centerline: (N, 2) array from A to B [m];
    tube_angle: tau = l_I / r_I [rad] (tube-tip tangent, the direction in which A moves);
    wire_length: l_II [m]; load: (P, n) in the clamp frame at A or None (unloaded / unknown);
    cantilever: the wire's :class:`~ctr_kinematics.beam.Cantilever` in the clamp frame (None if unknown;
    the "constant_force" Jacobians need it); joints: the joint values used (dict) or None;
    tip_world: B in frame W [m] (3,) or None.
    """

    exit: np.ndarray
    tip: np.ndarray
    exit_angle: float
    tip_angle: float
    centerline: np.ndarray
    tube_angle: float
    wire_length: float | None = None
    load: tuple | None = None
    cantilever: Cantilever | None = None
    joints: dict | None = None
    tip_world: np.ndarray | None = None
    force: np.ndarray | None = field(default=None)  # tip force in frame O [N] (None if unknown)


def default_robot_yaml():
    """Path of this package's robot.yaml (ctr_common.config.config_file)."""
    return Path(config_file("ctr_kinematics", "robot.yaml"))


class StentRobot:
    """Planar stenting robot (docs/architecture.md "Robot model").

    Parameters (SI): angle_tube_radius r_I [m] > 0; wire_EI [N m^2] > 0; exit_angle_offset [rad]
    (default 0); wire_free_length [m] (nominal l_II, informative); joint_limits: mapping joint name ->
    JointLimit or dict(min=, max=, ...) (default: none); enforce_limits: forward() refuses joint values
    outside the limits (by more than 1e-9 m) with a ValueError naming the joint; centerline_points (N).
    """

    def __init__(
        self,
        angle_tube_radius,
        wire_EI,
        exit_angle_offset=0.0,
        wire_free_length=5.0e-3,
        joint_limits=None,
        enforce_limits=True,
        centerline_points=64,
        wire_diameter=None,
    ):
        # [m] the wire's diameter (robot.yaml), for what needs its section (the simulator's wire weight); None:
        # not known.  The kinematics use wire_EI only.
        self.wire_diameter = None if wire_diameter is None else _finite("wire_diameter", wire_diameter)
        self.angle_tube_radius = _finite("angle_tube_radius", angle_tube_radius)
        if self.angle_tube_radius <= 0.0:
            raise ValueError(f"angle_tube_radius must be > 0 m, got {self.angle_tube_radius!r}")
        self.wire_EI = _finite("wire_EI", wire_EI)
        if self.wire_EI <= 0.0:
            raise ValueError(f"wire_EI must be > 0 N m^2, got {self.wire_EI!r}")
        self.exit_angle_offset = _finite("exit_angle_offset", exit_angle_offset)
        self.wire_free_length = _finite("wire_free_length", wire_free_length)
        limits = {}
        for name, lim in (joint_limits or {}).items():
            if name not in JOINT_NAMES:
                raise ValueError(f"joint_limits: unknown joint {name!r} (known: {', '.join(JOINT_NAMES)})")
            if not isinstance(lim, JointLimit):
                lim = JointLimit(**{k: float(v) for k, v in dict(lim).items()})
            if not (math.isfinite(lim.min) and math.isfinite(lim.max) and lim.min <= lim.max):
                raise ValueError(f"joint_limits[{name!r}]: need finite min <= max, got {lim}")
            limits[name] = lim
        self.joint_limits = limits
        self.enforce_limits = bool(enforce_limits)
        self.centerline_points = int(centerline_points)
        if self.centerline_points < 2:
            raise ValueError("centerline_points must be >= 2")

    @classmethod
    def from_yaml(cls, path=None, **overrides):
        """Robot from robot.yaml (default :func:`default_robot_yaml`): r_I, EI = E pi d^4 / 64, limits."""
        import yaml

        p = Path(path) if path is not None else default_robot_yaml()
        with open(p, encoding="utf-8") as fh:
            desc = yaml.safe_load(fh)
        try:
            rob = desc["robot"]
            d = float(rob["wire_diameter"])
            E = float(rob["wire_youngs_modulus"])
            params = dict(
                angle_tube_radius=float(rob["angle_tube_radius"]),
                wire_EI=E * math.pi * d**4 / 64.0,
                wire_diameter=d,
                exit_angle_offset=float(rob.get("exit_angle_offset", 0.0)),
                wire_free_length=float(rob.get("wire_free_length", 5.0e-3)),
                joint_limits={k: v for k, v in (desc.get("joints") or {}).items() if k in JOINT_NAMES},
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{p}: missing or malformed robot description field: {exc}") from None
        params.update(overrides)
        return cls(**params)

    # ------------------------------------------------------------------------------------------
    def _joints(self, joints):
        if not isinstance(joints, Mapping):
            raise ValueError(f"joints must be a mapping from joint names to values, got {type(joints).__name__}")
        q = {}
        for name in JOINT_NAMES:
            if name not in joints:
                raise ValueError(f"joint {name!r} is missing (need {', '.join(JOINT_NAMES)})")
            try:
                v = float(joints[name])
            except (TypeError, ValueError):
                raise ValueError(f"joint {name!r} must be a finite number, got {joints[name]!r}") from None
            if not math.isfinite(v):
                raise ValueError(f"joint {name!r} must be finite, got {v!r}")
            lim = self.joint_limits.get(name)
            if self.enforce_limits and lim is not None and not (lim.min - 1e-9 <= v <= lim.max + 1e-9):
                raise ValueError(f"joint {name!r} = {v!r} m is outside its limits [{lim.min!r}, {lim.max!r}] m")
            q[name] = v
        if q["guide_wire"] <= 0.0:
            raise ValueError(f"joint 'guide_wire' (free wire length) must be > 0 m, got {q['guide_wire']!r}")
        return q

    def exit_point(self, angle_tube):
        """A = r_I (sin tau, 1 - cos tau) [m] and tau = l_I / r_I [rad] for the extension l_I [m]."""
        r = self.angle_tube_radius
        tau = float(angle_tube) / r
        return np.array([r * math.sin(tau), 2.0 * r * math.sin(0.5 * tau) ** 2]), tau

    def forward(self, joints, tip_load=None):
        """Forward kinematics in frame O.

        joints: mapping with all of JOINT_NAMES [m].  tip_load: (P [N], n) in the clamp frame at A
        (F = P(-n, 1), Howell's sign), None = unloaded (straight wire).  Returns a :class:`RobotPose`:
        A, tau = l_I/r_I, theta_L1 = tau + offset, the wire as beam.cantilever_from_load(l_II, EI, P, n),
        B = A + R(theta_L1) tip, theta_L2 = theta_L1 + theta_L(wire), centerline A..B.
        ValueError for missing / non-finite / out-of-limit joints or a load outside the beam's domain.
        """
        q = self._joints(joints)
        A, tau = self.exit_point(q["angle_tube"])
        th1 = tau + self.exit_angle_offset
        L = q["guide_wire"]
        if tip_load is None:
            cant = solve_cantilever(L, self.wire_EI, 0.0, 0.0)
            load = None
        else:
            try:
                P, n = tip_load
            except (TypeError, ValueError):
                raise ValueError(f"tip_load must be (P, n) or None, got {tip_load!r}") from None
            cant = cantilever_from_load(L, self.wire_EI, P, n)
            load = (cant.P, cant.n)
        return self._pose(q, A, tau, th1, cant, load)

    def _pose(self, q, A, tau, th1, cant, load):
        R = _rot(th1)
        B = A + R @ cant.tip
        _, x, y = cant.shape(np.linspace(0.0, cant.length, self.centerline_points))
        cl = A + np.column_stack([x, y]) @ R.T
        cl[-1] = B
        world = np.array([q["stage_x"] + B[0], q["stage_y"] + B[1], q["stage_z"]])
        force = R @ cant.force if load is not None else np.zeros(2)
        return RobotPose(
            exit=A, tip=B, exit_angle=th1, tip_angle=th1 + cant.tip_angle, centerline=cl, tube_angle=tau,
            wire_length=cant.length, load=load, cantilever=cant, joints=q, tip_world=world, force=force,
        )

    def pose_from_observation(self, exit, tip, exit_angle, tip_angle, centerline=None, joints=None, n=None):
        """A :class:`RobotPose` from what vision saw (ctr_msgs/GuideWireObservation, frame O, SI).

        exit A, tip B [m] (2 numbers each; a z component is ignored), exit_angle theta_L1, tip_angle
        theta_L2 [rad].  The "frozen_shape" Jacobians need only these (and tau, taken from
        joints['angle_tube'] / r_I when joints are given, else exit_angle - exit_angle_offset).
        For "constant_force" also give joints (for l_II) and the load direction n: the wire is then
        solve_cantilever(l_II, EI, theta_L2 - theta_L1, n) (P follows from the observed angle).
        """
        A = np.asarray(exit, dtype=float).reshape(-1)[:2]
        B = np.asarray(tip, dtype=float).reshape(-1)[:2]
        if A.shape != (2,) or B.shape != (2,) or not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ValueError("exit and tip must be finite points with at least x, y [m]")
        th1 = _finite("exit_angle", exit_angle)
        th2 = _finite("tip_angle", tip_angle)
        q = self._joints(joints) if joints is not None else None
        tau = q["angle_tube"] / self.angle_tube_radius if q is not None else th1 - self.exit_angle_offset
        cl = np.asarray(centerline, dtype=float).reshape(-1, 2) if centerline is not None else np.vstack([A, B])
        cant = load = force = None
        L = None
        if q is not None:
            L = q["guide_wire"]
            if n is not None:
                cant = solve_cantilever(L, self.wire_EI, th2 - th1, n)
                load = (cant.P, cant.n)
                force = _rot(th1) @ cant.force
        world = np.array([q["stage_x"] + B[0], q["stage_y"] + B[1], q["stage_z"]]) if q is not None else None
        return RobotPose(
            exit=A, tip=B, exit_angle=th1, tip_angle=th2, centerline=cl, tube_angle=tau, wire_length=L,
            load=load, cantilever=cant, joints=q, tip_world=world, force=force,
        )

    # ------------------------------------------------------------------------------------------
    def _rates(self, pose, assumption):
        """(dB/dl_I, dB/dl_II, dtheta_L2/dl_I, dtheta_L2/dl_II) in frame O under the assumption."""
        if assumption not in ASSUMPTIONS:
            raise ValueError(f"assumption must be one of {ASSUMPTIONS}, got {assumption!r}")
        r = self.angle_tube_radius
        tau = pose.tube_angle
        a_dot = np.array([math.cos(tau), math.sin(tau)])  # A moves along the tube tangent
        rel = np.asarray(pose.tip, dtype=float) - np.asarray(pose.exit, dtype=float)  # B - A in frame O
        w_cross = np.array([-rel[1], rel[0]]) / r  # omega_A x (B - A), omega_A = 1/r_I per unit l_I
        if assumption == "frozen_shape":
            th2 = pose.tip_angle
            return a_dot + w_cross, np.array([math.cos(th2), math.sin(th2)]), 1.0 / r, 0.0
        cant = pose.cantilever
        if cant is None:
            raise ValueError("assumption 'constant_force' needs pose.cantilever (forward() with joints, or n given)")
        Jl = cant.jacobian_load()  # rows (theta_L, a, b); cols (P, n, length)
        P, n = cant.P, cant.n
        # F fixed in frame O while the clamp turns by d theta_L1 = d l_I / r_I:
        # dP/dtheta_L1 = n P, dn/dtheta_L1 = -(1 + n^2)
        d_load = np.array([n * P, -(1.0 + n * n), 0.0]) / r
        R = _rot(pose.exit_angle)
        col_i = a_dot + w_cross + R @ (Jl[1:] @ d_load)
        col_ii = R @ Jl[1:, 2]
        return col_i, col_ii, 1.0 / r + float(Jl[0] @ d_load), float(Jl[0, 2])

    def tube_jacobian(self, pose, assumption="frozen_shape"):
        """3x2 tube Jacobian: columns (angle_tube, guide_wire), rows v_B = (vx, vy, vz) in frame O [m/m].

        Seed eq. 20 CORRECTED.  Eq. 17 omits the translation of A: when the angle tube extends, A moves
        along its own tangent (cos tau, sin tau).  With x_B/A, y_B/A the components of B - A in frame O:
          column angle_tube = (cos tau - y_B/A / r_I, sin tau + x_B/A / r_I, 0)
        (the printed eq. 20 has only the rotation part (-y_B/A / r_I, x_B/A / r_I)).
        assumption="frozen_shape": the paper's Leibniz step; the wire's shape relative to the clamp frame
          is carried rigidly and extending the wire adds length along its tip tangent:
          column guide_wire = (cos theta_L2, sin theta_L2, 0).
        assumption="constant_force": the tip force is held constant in frame O while the joints move and
          the wire re-equilibrates (exact beam derivatives, beam.Cantilever.jacobian_load): the clamp-frame
          load changes by dP = n P dtheta_L1, dn = -(1 + n^2) dtheta_L1, and
          column angle_tube = A' + omega x (B - A) + R(theta_L1) d tip/d(P, n) . d(P, n)/dl_I,
          column guide_wire = R(theta_L1) d tip/d l_II at fixed (P, n).  Needs pose.cantilever.
        """
        ci, cii, _, _ = self._rates(pose, assumption)
        J = np.zeros((3, 2))
        J[:2, 0] = ci
        J[:2, 1] = cii
        return J

    def jacobian(self, pose, assumption="frozen_shape"):
        """3x6 Jacobian of v_B (frame O, rows vx, vy, vz) over JOINT_NAMES (seed eq. 23).

        J_R is the identity on translation and W R_O = I (Cartesian stage, no rotation), so the stage
        columns are the identity; the angle_tube / guide_wire columns are :meth:`tube_jacobian`; the
        stent pusher column is zero.
        """
        J = np.zeros((3, 6))
        J[:, :3] = np.eye(3)
        T = self.tube_jacobian(pose, assumption)
        J[:, 3] = T[:, 0]
        J[:, 5] = T[:, 1]
        return J

    def angle_jacobian(self, pose, assumption="frozen_shape"):
        """Length-6 row d theta_L2 / dq over JOINT_NAMES [rad/m] (mode I commands the wire angle rate).

        frozen_shape: (0, 0, 0, 1/r_I, 0, 0) - the carried shape turns with the clamp, and extending the
        wire along its tip tangent keeps the tip angle (the tip curvature is zero: no tip moment).
        constant_force: d theta_L2/dl_I = 1/r_I + dtheta_L/d(P, n) . d(P, n)/dl_I and
        d theta_L2/dl_II = dtheta_L/dl_II at fixed (P, n).
        """
        _, _, gi, gii = self._rates(pose, assumption)
        return np.array([0.0, 0.0, 0.0, gi, 0.0, gii])
