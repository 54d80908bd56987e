"""Deterministic closed-loop simulation of the whole stenting system in plain Python (simulated time, no ROS).

Pure module (numpy/scipy/OpenCV, no rclpy, no wall clock).  It runs the same plain cores that the ROS nodes
wrap, in one loop, so that the physics and the scripted procedure can be tuned and tested reproducibly:

    joystick script --(100 Hz)--> ctr_control.teleop.TeleopMapper --> ctr_control.core.ControllerCore (1 kHz)
      --> servo_jv --> ctr_sim.axes.StageDriverModel (1 kHz PID, stage backlash) --> true joints
      --> ctr_sim.world.make_world (100 Hz: the wire against tissue, puncture, vessel, stent; elastica or rod)
      --> ctr_sim.render.MicroscopeRenderer (10 Hz, image defects on, seeded)
      --> ctr_vision.pipeline.VisionPipeline --> observation, Jacobian (ctr_kinematics.stent_robot) and
          tip force (ctr_force.pipeline.ForcePipeline), all delivered to the controller ``latency`` later.
The vision and force pipelines are the objects the vision and force nodes run, built from the same parameters
(force_node.yaml under suite.yaml's ``ctr_force``; the vision node's load_in_vessel), and the controller core's
parameters are the controller node's (controller.yaml with the node's parameters under suite.yaml's
``ctr_controller``, ctr_control.core.node_core_params); tests/test_pipeline_equivalence.py holds them to it.

Frames and times (docs/architecture.md).  W = the world/stage frame; the microscope is fixed to W.  Frame O = W
translated by the TRUE (carriage) stage position; measured_js reports the ENCODER (motor-side) positions, which differ
from the carriage by up to the 0.2 mm backlash (seed 000 Sec. 6.1).  Exactly as the ROS suite does it:
* the image is rendered from the true state: the renderer gets the scene in W coordinates with a fixed
  calibration (frame W's origin at ``microscope.yaml`` origin_px), which is the same picture as frame O with the
  calibration origin at the true stage position;
* the segmenter's Calibration places O from the ENCODER stage position at the image stamp, so the observation's
  tip is in the encoder's frame O, and tip + encoder stage = the camera's measurement of the tip in W.  The
  controller gets the observation in frame O as the controller node does (``observation_moves_with_stage`` true,
  controller.yaml) and adds the encoder stage AT THE STAMP from its joint history (adding the stage at the delivery
  tick instead would add the stage motion during the latency, up to 0.5 mm/s x 30 ms = 15 um); the image's stamp
  is a tick's, so that is the encoder reading the frame was placed with, to the last bit;
* the Jacobian is computed at the observed state as the Jacobian node does: ``StentRobot.pose_from_observation``
  (frozen_shape, seed 000 eq. 20 corrected) with the encoder joints at the stamp, and the controller takes its J
  as the node takes kinematics/jacobian's: ControllerCore runs the controller node's slow side on the node's
  schedule (ctr_control.core.ModelKeeper: the model's forward kinematics at the joints the tick last saw, the
  topic's J in place of the model's while fresh, at each valid observation and at the node's state_rate_hz);
* the force estimate is the force node's (ForcePipeline.estimate of the observation, the encoders' wire length and
  the controller's mode), its force and covariance in frame O passed on as the controller's force input.

Options (ClosedLoopParams): vision correction on/off, the stage compensation matrix (identity / seed eq. 28
diag(0.75, 1, 1)), backlash on/off, the bore-clearance exit-angle bias on/off, ``fast_vision`` (no rendering: the
observation is the ground truth in the camera's frame plus Gaussian noise at the segmenter's measured accuracy,
ctr_sim/test/test_vision_eval.py: tip <= 1 px RMS, tip angle <= 0.3 deg, exit angle 0.77 deg, the tip angle taken
as the segmenter takes it, from a fit over the last 1 mm of the wire (``seen_tip_angle``); for fast tests only, the
acceptance figures use the rendering path), the latency (default 30 ms), the world period (default 10 ms).

Everything is seeded: the same inputs give the same log bit for bit.  SI units (m, rad, N, s) throughout.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
import yaml

from ctr_common.config import config_file
from ctr_common.inputs import Observation as SeenWire
from ctr_common.contract import JOINT_NAMES
from ctr_control.core import (NODE_PARAMETERS as CONTROLLER_NODE_PARAMETERS, ControllerCore, ControllerInputs,
                              ForceInput, JacobianInput, KnownForce, ObservationInput, node_core_params)
from ctr_control.laws import SEED_COMPENSATION
from ctr_control.modes import Mode
from ctr_control.supervisor import JointLimits
from ctr_control.teleop import TeleopMapper, TeleopParams
from ctr_force.pipeline import PARAMETERS as FORCE_PARAMETERS, ForceConfig, ForcePipeline
from ctr_kinematics.jacobian_step import JacobianStep
from ctr_kinematics.stent_robot import StentRobot, default_robot_yaml
from ctr_vision.pipeline import VisionPipeline
from ctr_vision.segment import KINK_MIN_STRAIGHT_PX, Calibration

from .axes import StageDriverModel, load_axes
from .joystick_script import JoystickScript, WatchfulPlayer
from .render import ImageDefects, MicroscopeRenderer, Scene as RenderScene, world_scene
from .report import largest_excursion
from .world import Scene, default_world_scene_path, make_world, scene_document

CONTROLLER_YAML = config_file("ctr_control", "controller.yaml")
FORCE_YAML = config_file("ctr_force", "force_node.yaml")
TELEOP_YAML = config_file("ctr_control", "teleop.yaml")
DRIVER_YAML = config_file("ctr_sim", "driver.yaml")
MICROSCOPE_YAML = config_file("ctr_sim", "microscope.yaml")
DEMO_JOYSTICK_YAML = config_file("ctr_sim", "demo_joystick.yaml")
SUITE_YAML = config_file("ctr_sim", "suite.yaml")
DT = 1e-3  # [s] the 1 kHz control tick (seed 000 Sec. 6.1)


def seen_tip_angle(centerline: np.ndarray, fit_length: float = 1.0e-3) -> float:
    """The tip angle [rad] a segmenter reports for a wire centreline (N x 2 [m], A -> B): the slope at B of
    y = a + b t + c t^3 fitted over the last ``fit_length`` of arc length in the frame of that piece's chord
    (ctr_vision.segment step 7: no t^2 term, a free tip carries no moment).  Exact for a free cantilever's
    tip to the fit's order; for a wire kinked at a vessel entry less than fit_length behind B it is a blend
    of both sides of the kink, as the image shows it."""
    seg = np.hypot(*np.diff(centerline, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    sel = s >= s[-1] - fit_length
    if np.count_nonzero(sel) < 4:  # resample the last piece densely
        ss = np.linspace(max(s[-1] - fit_length, 0.0), s[-1], 8)
        pts = np.column_stack([np.interp(ss, s, centerline[:, 0]), np.interp(ss, s, centerline[:, 1])])
    else:
        pts = centerline[sel]
    chord = pts[-1] - pts[0]
    phi = math.atan2(chord[1], chord[0])
    loc = (pts - pts[-1]) @ _rot(phi)  # t along the chord (<= 0, 0 at B), y across
    t, y = loc[:, 0], loc[:, 1]
    A = np.column_stack([np.ones_like(t), t, t**3])
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    return phi + math.atan(coef[1])


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def vision_output(res) -> dict:
    """What the vision node publishes of a ctr_vision SegmentationResult ``res`` (frame O, SI units) as a dict:
    valid, reason, and when valid exit, tip [m], exit_angle, tip_angle [rad], centerline (N, 2) [m], hole [m] or
    None, inserted_length [m] or None."""
    if not res.valid:
        return dict(valid=False, reason=res.reason)
    return dict(valid=True, reason="", exit=np.asarray(res.exit), tip=np.asarray(res.tip),
                exit_angle=float(res.exit_angle), tip_angle=float(res.tip_angle),
                centerline=np.asarray(res.centerline), hole=res.hole, inserted_length=res.inserted_length)


def seen_wire(ob: Mapping, stamp: float) -> SeenWire:
    """The force node's input (ctr_common.inputs.Observation, frame O, SI units) from what vision saw: ``ob`` a
    valid observation's fields (exit, tip [m], exit_angle, tip_angle [rad], centerline (N, 2) [m], and hole [m] and
    inserted_length [m] or None, as ClosedLoop._observe returns them; a SegmentationResult's fields), stamp [s]."""
    return SeenWire(stamp=stamp, valid=True, confidence=1.0, exit=ob["exit"], tip=ob["tip"],
                    exit_angle=ob["exit_angle"], tip_angle=ob["tip_angle"], centerline=ob["centerline"],
                    hole=ob.get("hole"), inserted_length=ob.get("inserted_length"))


@dataclass
class VisionNoise:
    """1-sigma noise of the synthetic (fast_vision) observation: positions [m] per axis, angles [rad].

    Defaults are the segmenter's measured accuracy (ctr_sim/test/test_vision_eval.py acceptance: tip position
    RMS <= 1 px = 20 um over both axes, tip angle RMS <= 0.3 deg, exit position <= 0.6 px, exit angle 0.77 deg)."""

    tip: float = 10e-6
    tip_angle: float = math.radians(0.3)
    exit: float = 8e-6
    exit_angle: float = math.radians(0.77)
    centerline: float = 5e-6
    inserted_length: float = 30e-6   # the kinked fit's H along the wire (ctr_vision/test/test_through_hole_frames.py)


@dataclass
class ClosedLoopParams:
    """Harness options.  Times [s].  ``compensation``: "identity", "seed_eq28" (seed 000 eq. 28) or a 3x3 array.

    initial_joints: joint -> position [m] (missing joints: stage 0, angle tube 0, stent pusher 0, guide wire the
    robot's free length).  vessel_direction: x_T (frame O = frame W axes) sent with every ORIENT / ADVANCE request,
    as a teleop node with its ``vessel_direction`` parameter set does (None: none; the operator gives x_T through
    the script's ``operator: vessel_line_px`` step, as in the demo, and without it auto-orient and ADVANCE are
    refused)."""

    correction: bool = True
    compensation: object = "identity"
    backlash: bool = True
    bore_bias: bool = True
    fast_vision: bool = False
    force_sensing: bool = True
    vision_load_in_vessel: str = "transverse"  # the vision node's load_in_vessel (suite.yaml): any | transverse
    latency: float = 0.03
    camera_period: float = 0.1
    world_period: float = 0.01
    joy_period: float = 0.01
    defects: bool = True
    seed: int = 0
    vision_noise: VisionNoise = field(default_factory=VisionNoise)
    initial_joints: Mapping[str, float] | None = None
    vessel_direction: object = None
    controller_yaml: str = CONTROLLER_YAML
    controller_overrides: Mapping | None = None  # CoreParams field -> value, applied after controller.yaml and the
    #                                              controller node's parameters (controller_node_parameters)
    teleop_yaml: str = TELEOP_YAML
    driver_yaml: str = DRIVER_YAML
    microscope_yaml: str = MICROSCOPE_YAML
    camera_origin_px: tuple | None = None  # pixel of W's origin (None: microscope.yaml origin_px)
    force_yaml: str = FORCE_YAML           # the force node's defaults; suite.yaml's ctr_force parameters over them
    force_overrides: Mapping | None = None  # force parameter (ctr_force.pipeline.PARAMETERS) -> value, applied last
    keep_images: bool = False

    def __post_init__(self):
        for name in ("latency", "camera_period", "world_period", "joy_period"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"ClosedLoopParams.{name} must be finite and >= 0 [s], got {v!r}")
        for name in ("camera_period", "world_period", "joy_period"):
            v = getattr(self, name)
            n = round(v / DT)
            if n < 1 or abs(n * DT - v) > 1e-12:
                raise ValueError(f"ClosedLoopParams.{name} must be a whole multiple of {DT} s, got {v!r}")


@dataclass
class ObservationRecord:
    """One camera frame: capture stamp and delivery time [s], what vision reported (frame O of the encoders and
    W = camera), the force estimate (frame O), and the ground truth at the stamp."""

    stamp: float
    delivered: float
    valid: bool
    reason: str
    tip_world: np.ndarray  # camera measurement of B in W [m] (nan if invalid)
    tip_angle: float
    exit_angle: float
    force: np.ndarray  # [N] frame O (nan if no valid estimate)
    force_cov: np.ndarray  # 2x2 [N^2]
    force_valid: bool
    true_tip_world: np.ndarray
    true_tip_angle: float
    true_force: np.ndarray
    in_contact: bool


@dataclass
class ClosedLoopLog:
    """Per-tick arrays (index k at time t[k]; the world columns hold the latest world update, <= 10 ms old).

    t [s]; mode (ctr_control Mode values); qdot (n, 6) servo_jv [m/s]; encoder, true_joints (n, 6) [m];
    tip_world (n, 2) ground-truth B in W [m]; tip_o (n, 2) B in (true) frame O; tip_angle, exit_angle [rad];
    force_true (n, 2) [N] frame O; in_contact, punctured, stent_in_vessel (bool); stent_position [m] from A;
    stent_world (n, 2) the stent's proximal end in W [m]; hole_world (n, 2) the puncture H in W (nan before);
    tip_reference, tip_estimate (n, 3) W0 = W [m];
    tip_angle_estimate [rad]; force_bound [N] (the supervisor's upper bound of the image-based estimate);
    joint_velocity, effort (n, 6) measured_js velocities [m/s] and drive forces [N]; feed_load_true (n,) the
    world's axial load on the guide wire's actuator [N] (WorldState.feed_load); feed_load, feed_bound (n,) the
    controller's estimate of it [N] (nan without) and its bound in the force hold [N] (0 without); observations:
    ObservationRecord
    list; events: (t, text) of mode requests and faults; reasons: (t, text) of controller/state's fault text
    (holds, refusals, saturations; what the operator reads) at each change; fault: the first fault reason ('' if
    none)."""

    t: np.ndarray
    mode: np.ndarray
    qdot: np.ndarray
    encoder: np.ndarray
    true_joints: np.ndarray
    tip_world: np.ndarray
    tip_o: np.ndarray
    tip_angle: np.ndarray
    exit_angle: np.ndarray
    force_true: np.ndarray
    in_contact: np.ndarray
    punctured: np.ndarray
    stent_in_vessel: np.ndarray
    stent_on_wire: np.ndarray
    stent_position: np.ndarray
    stent_world: np.ndarray
    hole_world: np.ndarray
    tip_reference: np.ndarray
    tip_estimate: np.ndarray
    tip_angle_estimate: np.ndarray
    force_bound: np.ndarray
    joint_velocity: np.ndarray
    effort: np.ndarray
    feed_load_true: np.ndarray
    feed_load: np.ndarray
    feed_bound: np.ndarray
    observations: list = field(default_factory=list)
    events: list = field(default_factory=list)
    reasons: list = field(default_factory=list)
    fault: str = ""
    images: list = field(default_factory=list)

    # ---- figures (ground truth, world frame) -----------------------------------------------------------
    def mode_mask(self, mode) -> np.ndarray:
        return self.mode == int(mode)

    def orient_drift(self, mask=None) -> float:
        """Largest |B_true - tip_reference| [m] (W) over the ticks of ``mask`` (default: every ORIENT tick)."""
        m = self.mode_mask(Mode.ORIENT) if mask is None else mask
        if not np.any(m):
            return math.nan
        d = self.tip_world[m] - self.tip_reference[m, :2]
        return float(np.max(np.hypot(d[:, 0], d[:, 1])))

    def orient_tip_drift(self) -> float:
        """Largest displacement [m] (W) of B_true from its position at the start of each ORIENT interval: the
        demo summary's mode_orient_tip_drift_m (ctr_sim.report), from the ground truth alone (orient_drift
        measures from the controller's reference instead, which is its own estimate of the tip)."""
        runs = self.mode_runs(Mode.ORIENT)
        if not runs:
            return math.nan
        return max(largest_excursion(self.tip_world[k]) for k in runs)

    def mode_runs(self, mode) -> list:
        """The tick indices of each interval spent in ``mode`` (one array per run of consecutive ticks), in
        order."""
        idx = np.flatnonzero(self.mode_mask(mode))
        return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []

    def orient_pivot(self) -> dict:
        """Mode I through the hole, split into what the physics forces and what control leaves: over each ORIENT
        interval that starts with the wire through the hole H (punctured), with B0 the true tip and theta0 its
        angle at the interval's start, the inserted length |B0 - H| [m], the largest turn |theta - theta0|
        [rad], the swing L_in 2 sin(turn / 2) [m] (how far a straight, unloaded wire turning about H must carry
        its tip: holding the tip instead bends the wire between the exit and H, and loads the tissue by about
        2 EI turn / s^2, tens of mN for s = 1.5 mm), and the pivot error [m]: the largest distance of the true
        tip from H + R(theta - theta0) (B0 - H), its place had the wire turned rigidly about H.  All in W; the
        largest over the intervals; nan without such an interval."""
        nan = math.nan
        out = dict(inserted=nan, turn=nan, swing=nan, pivot_error=nan)
        for k in self.mode_runs(Mode.ORIENT):
            h = self.hole_world[k[0]]
            if not (self.punctured[k[0]] and np.all(np.isfinite(h))):
                continue
            r0 = self.tip_world[k[0]] - h
            dth = self.tip_angle[k] - self.tip_angle[k[0]]
            c, s_ = np.cos(dth), np.sin(dth)
            rigid = h + np.column_stack([c * r0[0] - s_ * r0[1], s_ * r0[0] + c * r0[1]])
            turn = float(np.max(np.abs(dth)))
            vals = dict(inserted=float(np.hypot(*r0)), turn=turn,
                        swing=float(np.hypot(*r0) * 2.0 * math.sin(turn / 2.0)),
                        pivot_error=float(np.max(np.hypot(*(self.tip_world[k] - rigid).T))))
            out = {key: v if not math.isfinite(out[key]) else max(out[key], v) for key, v in vals.items()}
        return out

    def mode_order(self) -> list:
        """The modes (ctr_control Mode values) in the order they were entered, each run of ticks once."""
        m = np.asarray(self.mode)
        return [int(v) for i, v in enumerate(m) if i == 0 or v != m[i - 1]]

    def first_advance_stretch(self, x_T) -> np.ndarray:
        """Tick mask of the first ADVANCE interval from its entry to the tip's farthest point along x_T (the
        retraction that follows is in ADVANCE too): where mode II fed the wire along the vessel; all False
        without ADVANCE."""
        m = np.zeros(len(self.t), bool)
        runs = self.mode_runs(Mode.ADVANCE)
        if runs:
            first = runs[0]
            u = np.asarray(x_T, dtype=float)[:2]
            along = (self.tip_world[first] - self.tip_world[first[0]]) @ (u / np.linalg.norm(u))
            m[first[: int(np.argmax(along)) + 1]] = True
        return m

    def advance_lateral_error(self, x_T, mask=None) -> float:
        """Largest distance [m] of B_true from the line (tip_reference, x_T) over ``mask`` (default ADVANCE)."""
        m = self.mode_mask(Mode.ADVANCE) if mask is None else mask
        if not np.any(m):
            return math.nan
        u = np.asarray(x_T, dtype=float)[:2]
        u = u / np.linalg.norm(u)
        d = self.tip_world[m] - self.tip_reference[m, :2]
        return float(np.max(np.abs(d[:, 0] * u[1] - d[:, 1] * u[0])))

    def stent_depth(self, x_T, k: int = -1) -> float:
        """Distance [m] along x_T of the stent's proximal end from the (last known) hole H at tick k."""
        holes = np.flatnonzero(np.isfinite(self.hole_world[: (k % len(self.t)) + 1, 0]))
        if holes.size == 0:
            return math.nan
        u = np.asarray(x_T, dtype=float)[:2]
        return float((self.stent_world[k] - self.hole_world[holes[-1]]) @ (u / np.linalg.norm(u)))

    def first_time(self, mask) -> float:
        idx = np.flatnonzero(mask)
        return float(self.t[idx[0]]) if idx.size else math.nan


def _new_log(n: int) -> ClosedLoopLog:
    """A ClosedLoopLog of n ticks, every column zero (False)."""
    z = lambda *shape: np.zeros((n, *shape))  # noqa: E731
    return ClosedLoopLog(t=np.arange(n) * DT, mode=np.zeros(n, int), qdot=z(6), encoder=z(6), true_joints=z(6),
                         tip_world=z(2), tip_o=z(2), tip_angle=z(), exit_angle=z(), force_true=z(2),
                         in_contact=np.zeros(n, bool), punctured=np.zeros(n, bool),
                         stent_in_vessel=np.zeros(n, bool), stent_on_wire=np.zeros(n, bool),
                         stent_position=z(), stent_world=z(2), hole_world=z(2), tip_reference=z(3),
                         tip_estimate=z(3),
                         tip_angle_estimate=z(), force_bound=z(), joint_velocity=z(6), effort=z(6),
                         feed_load_true=z(), feed_load=z(), feed_bound=z())


def _log_tick(log: ClosedLoopLog, k: int, st, cs, qdot, js, true_joints) -> None:
    """Row k of the log: the controller's output and state ``cs``, the measured joints ``js`` (the driver's
    measured(): encoders, velocities, drive forces), the true joints, and the world state ``st`` (frame O; world
    frame W = O + the stage's origin)."""
    log.mode[k] = int(cs.mode)
    log.qdot[k] = qdot
    log.encoder[k] = js["position"]
    log.joint_velocity[k] = js["velocity"]
    log.effort[k] = js["effort"]
    log.feed_load_true[k] = st.feed_load
    log.feed_load[k] = cs.feed_load
    log.feed_bound[k] = cs.feed_bound
    log.true_joints[k] = true_joints
    o = st.origin_in_world[:2]
    log.tip_world[k] = st.tip + o
    log.tip_o[k] = st.tip
    log.tip_angle[k] = st.tip_angle
    log.exit_angle[k] = st.exit_angle
    log.force_true[k] = st.tip_force
    log.in_contact[k] = st.in_contact
    log.punctured[k] = st.punctured
    log.stent_in_vessel[k] = st.stent_in_vessel
    log.stent_on_wire[k] = st.stent_on_wire
    log.stent_position[k] = st.stent_position
    log.stent_world[k] = st.stent_point + o
    log.hole_world[k] = st.hole + o if st.hole is not None else np.nan
    log.tip_reference[k] = cs.tip_reference
    log.tip_estimate[k] = cs.tip_estimate
    log.tip_angle_estimate[k] = cs.tip_angle_estimate
    log.force_bound[k] = cs.force_bound


class ClosedLoop:
    """ClosedLoop(robot=None, scene=None, params=None): robot a StentRobot (default robot.yaml), scene a
    ctr_sim.world.Scene or a path (default scene.yaml), params ClosedLoopParams.  ``run(source, duration)``;
    ``state`` the world's latest update (ctr_sim.world.WorldState; None before a run)."""

    def __init__(self, robot: StentRobot | None = None, scene=None, params: ClosedLoopParams | None = None):
        self.p = p = params or ClosedLoopParams()
        robot_yaml = str(default_robot_yaml())
        # the controller's and the Jacobian glue's model: limits are the supervisor's job, not the model's
        self.robot = robot or StentRobot.from_yaml(robot_yaml)
        self.model = StentRobot(self.robot.angle_tube_radius, self.robot.wire_EI, self.robot.exit_angle_offset,
                                self.robot.wire_free_length, enforce_limits=False)
        sc = scene if isinstance(scene, Scene) else Scene.from_yaml(scene or default_world_scene_path())
        if not p.bore_bias:
            sc = dataclasses.replace(sc, deficit_gain=0.0)
        self.scene = sc
        self.world = make_world(self.robot, sc)
        jp = suite_parameters(config_file("ctr_kinematics", "jacobian_node.yaml"), "jacobian_node", "ctr_kinematics")
        self.jacobian_step = JacobianStep(self.model, jp.get("assumption", "frozen_shape"),
                                          float(jp.get("max_force_age_s", 0.5)))
        self.state = None
        axes = load_axes(robot_yaml, p.driver_yaml)
        if not p.backlash:
            axes = [dataclasses.replace(a, backlash=0.0) for a in axes]
        with open(p.driver_yaml, encoding="utf-8") as fh:
            timeout = float((yaml.safe_load(fh) or {}).get("command_timeout", 0.05))
        q0 = dict(stage_x=0.0, stage_y=0.0, stage_z=0.0, angle_tube=0.0, stent_pusher=0.0,
                  guide_wire=self.robot.wire_free_length)
        for k, v in (p.initial_joints or {}).items():
            if k not in q0:
                raise ValueError(f"initial_joints: unknown joint {k!r}")
            q0[k] = float(v)
        self.driver = StageDriverModel(axes, command_timeout=timeout, initial_positions=q0)
        cp = node_core_params(p.controller_yaml, controller_node_parameters())
        cp.correction_enabled = bool(p.correction)
        comp = p.compensation
        if isinstance(comp, str):
            presets = {"identity": None, "seed_eq28": SEED_COMPENSATION}
            if comp not in presets:
                raise ValueError(f"compensation: unknown preset {comp!r} (identity, seed_eq28)")
            comp = presets[comp]
        cp.compensation = None if comp is None else np.asarray(comp, dtype=float)
        if not p.backlash and hasattr(cp, "backlash"):  # the controller knows its stage: no play to take up
            cp.backlash = dataclasses.replace(cp.backlash, widths=(0.0, 0.0, 0.0))
        for key, value in (p.controller_overrides or {}).items():
            if not hasattr(cp, key):
                raise ValueError(f"controller_overrides: unknown CoreParams field {key!r}")
            setattr(cp, key, value)
        self.core = ControllerCore(self.model, cp, JointLimits.from_yaml(robot_yaml))
        self.teleop = TeleopMapper(TeleopParams.from_yaml(p.teleop_yaml))
        self.vessel_direction = None
        if p.vessel_direction is not None:
            xt = np.asarray(p.vessel_direction, float)[:2]
            self.vessel_direction = np.array([xt[0], xt[1], 0.0]) / math.hypot(xt[0], xt[1])
        with open(p.microscope_yaml, encoding="utf-8") as fh:
            mdoc = yaml.safe_load(fh)
        m = mdoc["microscope"]
        origin = m["origin_px"] if p.camera_origin_px is None else p.camera_origin_px
        self.calibration_w = Calibration(float(m["pixel_size"]), tuple(origin), float(m.get("rotation", 0.0)))
        self._image_size = (int(m["width"]), int(m["height"]))
        self.renderer = None
        if not p.fast_vision:
            defects = ImageDefects.from_dict(mdoc.get("defects")) if p.defects else ImageDefects.none()
            keys = ("background_level", "instrument_level", "tissue_transmission", "vessel_transmission",
                    "tissue_texture")
            self.renderer = MicroscopeRenderer(self.calibration_w, *self._image_size, defects=defects,
                                               seed=int(m.get("seed", 0)) + p.seed,
                                               **{k: float(m[k]) for k in keys if k in m})
        rob_doc = yaml.safe_load(open(robot_yaml, encoding="utf-8"))["robot"]
        self._robot_desc = rob_doc
        self.wire_diameter = float(rob_doc["wire_diameter"])
        self.stent_diameter = float(rob_doc["stent_pusher_outer_diameter"])
        self.rng = np.random.default_rng([p.seed, 7])
        self.vision = VisionPipeline(self.calibration_w, self.wire_diameter, self.stent_diameter,
                                     p.vision_load_in_vessel)
        self.force = ForcePipeline(ForceConfig.from_parameters(force_parameters(p.force_yaml, p.force_overrides),
                                                               self.robot.wire_EI, self.robot.angle_tube_radius))

    # ------------------------------------------------------------------ camera / vision
    def render_scene(self, st) -> RenderScene:
        """What the microscope sees of the world state ``st`` (ctr_sim.world.WorldState): the renderer's Scene in
        frame W [m] (the renderer's calibration is W's), by the microscope node's own rule (render.world_scene)."""
        return world_scene(st, self.scene, self._robot_desc)

    def _observe(self, st, q_enc: np.ndarray, frame: int):
        """Vision in the encoders' frame O: dict(valid, reason, exit, tip, exit_angle, tip_angle, centerline)."""
        stage_enc = q_enc[:2]
        if self.p.fast_vision:
            nz = self.p.vision_noise
            shift = st.origin_in_world[:2] - stage_enc  # true O in the encoders' O
            r = self.rng
            cl = st.centerline[:: max(1, len(st.centerline) // 30)] + shift
            ob = dict(valid=True, reason="", exit=st.exit + shift + r.normal(0, nz.exit, 2),
                      tip=st.tip + shift + r.normal(0, nz.tip, 2),
                      exit_angle=st.exit_angle + r.normal(0, nz.exit_angle),
                      tip_angle=seen_tip_angle(st.centerline) + r.normal(0, nz.tip_angle),
                      centerline=cl + r.normal(0, nz.centerline, cl.shape), hole=None, inserted_length=None)
            # the hole, as the kinked fit sees it once the straight part beyond it is long enough (in the vessel)
            l_in = float(q_enc[5]) - st.beam_length if st.hole is not None else 0.0
            if not self.vision.axial_load(self.core.machine.mode) and \
                    l_in >= KINK_MIN_STRAIGHT_PX * self.calibration_w.pixel_size:
                e = r.normal(0, nz.inserted_length)
                u = np.array([math.cos(ob["tip_angle"]), math.sin(ob["tip_angle"])])
                ob.update(hole=st.hole + shift - e * u, inserted_length=l_in + e)
            return ob
        img = self.renderer.render(self.render_scene(st), frame=frame)
        if self.p.keep_images:
            self._images.append(img)
        return vision_output(self.vision.process(img, stage_enc, self.core.machine.mode))

    # ------------------------------------------------------------------ the loop
    def run(self, source, duration: float, until=None) -> ClosedLoopLog:
        """Run for ``duration`` [s] of simulated time.  ``source``: a JoystickScript, a path to its YAML, a
        WatchfulPlayer (it sees the controller's state of the previous tick, as the joystick node sees
        controller/state), or a function t [s] -> (axes, buttons) (sensor_msgs/Joy content, ctr_control.teleop map).
        ``until``: optional function () -> bool, asked at every joystick sample; true ends the run there.  Returns
        the log.
        Raises ValueError for a bad source or duration; RuntimeError from the world (equilibrium not found)."""
        seen = {"mode": None, "text": ""}   # what a watching operator sees: the latest controller state
        sample, operator = self._sampler(source, seen)
        lines = []    # operator lines not sent yet (the controller in FAULT)
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be finite and > 0 [s], got {duration!r}")
        p = self.p
        n = int(round(duration / DT))
        every_world = round(p.world_period / DT)
        every_cam = round(p.camera_period / DT)
        every_joy = round(p.joy_period / DT)
        log = _new_log(n)
        self._images = log.images
        names = list(JOINT_NAMES)
        drv, core, world = self.driver, self.core, self.world
        st = self.state = world.update(drv.true_positions(), 0.0)
        drv.set_loads({"guide_wire": st.feed_load})    # the microscope node's sim/joint_loads
        pending = deque()
        obs_in = force_in = jac_in = known_in = None
        cmd = None
        frame = 0
        for k in range(n):
            t = k * DT
            if k % every_joy == 0:
                if until is not None and until():
                    n = k
                    break
                axes, buttons, script_t = sample(t)
                self._joystick(t, axes, buttons, log)
                if operator is not None:
                    lines += operator.due(script_t)
                    lines = self._operator_lines(t, lines, log)
            cmd = self.teleop.command(t)
            while pending and pending[0][0] <= t + 1e-12:
                _, o_, f_, j_, k_ = pending.popleft()
                known_in = k_ if k_ is not None else known_in
                obs_in = o_ if o_ is not None else obs_in
                force_in = f_ if f_ is not None else force_in
                jac_in = j_ if j_ is not None else jac_in
            js = drv.measured()     # measured_js: encoder positions, velocities and drive forces
            q_enc = js["position"]
            qdot, cs = core.step(t, ControllerInputs(joints=q_enc, joints_stamp=t, joint_velocity=js["velocity"],
                                                     joint_effort=js["effort"], observation=obs_in,
                                                     force=force_in, command=cmd, jacobian=jac_in,
                                                     known_force=known_in))
            seen["mode"] = int(cs.mode)     # controller/state's mode and fault text (controller_node)
            if cs.fault_text() != seen["text"]:
                log.reasons.append((t, cs.fault_text()))
            seen["text"] = cs.fault_text()
            if cs.fault and not log.fault:
                log.fault = cs.fault
                log.events.append((t, "FAULT: " + cs.fault))
            tj = drv.true_positions()
            _log_tick(log, k, st, cs, qdot, js, [tj[nm] for nm in names])
            drv.command(names, qdot, t)
            drv.step(DT)
            t1 = (k + 1) * DT
            if (k + 1) % every_world == 0 or (k + 1) % every_cam == 0:
                st = self.state = world.update(drv.true_positions(), t1)
                drv.set_loads({"guide_wire": st.feed_load})
            if (k + 1) % every_cam == 0:
                pending.append(self._frame(st, drv.measured()["position"], t1, frame, log))
                frame += 1
        for f in dataclasses.fields(log):   # an early end: the ticks run so far
            col = getattr(log, f.name)
            if isinstance(col, np.ndarray) and len(col) > n:
                setattr(log, f.name, col[:n])
        return log

    def _sampler(self, source, seen: dict):
        """run's joystick: (t [s] -> (axes, buttons, script time [s]), OperatorInputs or None) of ``source`` (a
        JoystickScript, its YAML path, a WatchfulPlayer stepped by joy_period with ``seen``'s mode and fault text and
        the world's operator conditions, or a function t -> (axes, buttons), which has no operator inputs);
        ValueError for anything else."""
        if isinstance(source, str):
            source = JoystickScript.from_yaml(source)
        if isinstance(source, WatchfulPlayer):
            player = source
            return (lambda t: player.step(self.p.joy_period, seen["mode"], seen["text"],
                                          self.world.operator_conditions()),
                    player.script.operator_inputs())
        if isinstance(source, JoystickScript):
            return (lambda t: (*source.sample(t), t)), source.operator_inputs()
        if not callable(source):
            raise ValueError("source must be a JoystickScript, a YAML path or a function t -> (axes, buttons)")
        return (lambda t: (*source(t), t)), None

    def _operator_lines(self, t: float, lines: list, log: ClosedLoopLog) -> list:
        """The operator's lines along the vessel (a script's ``operator: vessel_line_px``; (segment name, line
        [px])) at t [s]: each one's x_T in frame O through the microscope's calibration, sent with the
        controller's current mode, as the joystick node and the console send it, and logged.  In FAULT they wait
        (the list returned), so that drawing a line never resets a FAULT."""
        if Mode(self.core.machine.mode) == Mode.FAULT:
            return lines
        for name, line in lines:
            x_t = self.calibration_w.direction_of_line(*line)
            ok, msg = self.core.set_mode(self.core.machine.mode, x_t)
            log.events.append((t, f"operator ({name}): x_T = ({x_t[0]:.4f}, {x_t[1]:.4f}, 0) from the line "
                                  f"{line[0]} -> {line[1]} px: {'accepted' if ok else msg}"))
        return []

    def _joystick(self, t: float, axes, buttons, log: ClosedLoopLog) -> None:
        """One joystick sample at t [s] through the teleop map: its mode request (with ``vessel_direction`` for ORIENT
        and ADVANCE when the params give one, as the teleop node's parameter) and auto-orient toggle applied to the
        core, each logged as an event."""
        core = self.core
        out = self.teleop.update(t, axes, buttons)
        if out.mode_request is not None:
            xt = self.vessel_direction if out.mode_request in (Mode.ORIENT, Mode.ADVANCE) else None   # None: kept
            ok, msg = core.set_mode(out.mode_request, xt)
            log.events.append((t, f"request {out.mode_request.name}: {'accepted' if ok else msg}"))
        if out.auto_orient_toggle:
            core.set_auto_orient(not core.auto_orient)
            log.events.append((t, f"auto-orient {'on' if core.auto_orient else 'off'}"))

    def _frame(self, st, q_enc, stamp, frame, log):
        """Capture at ``stamp`` [s] (the world state ``st`` and encoders ``q_enc`` of that instant): returns the
        delivery tuple (time, ObservationInput | None, ForceInput | None, JacobianInput | None, KnownForce | None):
        what the vision, force and Jacobian nodes publish for the frame (an invalid observation gets an invalid
        force estimate, as the force node answers it; measured_cf, the known force, follows a valid estimate and
        a "no contact" with the shape explained)."""
        ob = self._observe(st, q_enc, frame)
        due = stamp + self.p.latency
        o = st.origin_in_world[:2]
        truth = dict(true_tip_world=st.tip + o, true_tip_angle=st.tip_angle, true_force=st.tip_force.copy(),
                     in_contact=st.in_contact)
        if not ob["valid"]:
            log.observations.append(ObservationRecord(stamp, due, False, ob["reason"], np.full(2, np.nan), math.nan,
                                                      math.nan, np.full(2, np.nan), np.full((2, 2), np.nan), False,
                                                      **truth))
            force = ForceInput(np.zeros(3), np.zeros((2, 2)), stamp, False) if self.p.force_sensing else None
            return due, ObservationInput(np.full(3, np.nan), math.nan, stamp, valid=False), force, None, None
        # frame O, as vision publishes it: the core places it with the encoders at the stamp (module docstring)
        obs = ObservationInput(np.array([ob["tip"][0], ob["tip"][1], 0.0]), ob["tip_angle"], stamp, True,
                               np.array([ob["exit"][0], ob["exit"][1], 0.0]), ob["exit_angle"])
        tip_w0 = ob["tip"] + q_enc[:2]   # the camera's measurement of B in W (the log's)
        joints = dict(zip(JOINT_NAMES, (float(x) for x in q_enc)))
        # the Jacobian node's step (kinematics/jacobian carries J and its stamp; the controller's slow side takes
        # nothing else of it); outside the beam model's domain the node drops the observation
        try:
            J, pose = self.jacobian_step.jacobian(seen_wire(ob, stamp), joints)
            jac = JacobianInput(J, np.zeros(6), np.array([*pose.tip, 0.0]), pose.tip_angle,
                                np.array(q_enc, dtype=float), stamp)
        except ValueError:
            jac = None
        force = known = None
        f, cov, fv = np.full(3, np.nan), np.full((2, 2), np.nan), False
        if self.p.force_sensing:
            out = self.force.estimate(seen_wire(ob, stamp), float(q_enc[5]), self.core.machine.mode, float(q_enc[3]))
            fv = bool(out.valid)
            if fv:
                f, cov = np.array([*out.force, 0.0]), out.covariance
                self.jacobian_step.force(stamp, float(out.direction))   # the next frame's n (constant_force)
            # as the force node publishes it: a "no contact" verdict carries the band of its known zero
            band = out.covariance if out.free else np.zeros((2, 2))
            force = ForceInput(f if fv else np.zeros(3), cov if fv else band, stamp, fv)
            if fv or out.free:   # the force node's measured_cf (a zero force is "no contact", as the taker reads)
                known = KnownForce(stamp, bool(fv and np.any(f[:2] != 0.0)))
        log.observations.append(ObservationRecord(stamp, due, True, "", tip_w0[:2].copy(), ob["tip_angle"],
                                                  ob["exit_angle"], f[:2].copy(), cov, fv, **truth))
        return due, obs, force, jac, known


def suite_parameters(node_yaml: str | None, node_key: str, suite_key: str) -> dict:
    """A node's ROS parameters as the suite runs it: ``node_yaml``'s ``node_key`` defaults (None: none) under
    suite.yaml's ``suite_key`` ones (both ``ros__parameters``)."""
    params = {}
    for path, key in ((node_yaml, node_key), (SUITE_YAML, suite_key)):
        if path is None:
            continue
        with open(path, encoding="utf-8") as fh:
            params.update(((yaml.safe_load(fh) or {}).get(key) or {}).get("ros__parameters") or {})
    return params


def force_parameters(force_yaml: str = FORCE_YAML, overrides: Mapping | None = None) -> dict:
    """The force node's pipeline parameters as the suite runs it: ``force_yaml``'s (force_node.yaml) under
    suite.yaml's ``ctr_force`` ones, then ``overrides``; only ctr_force.pipeline.PARAMETERS' names (the node's
    others, topics and ages, are not the pipeline's)."""
    params = suite_parameters(force_yaml, "force_node", "ctr_force")
    unknown = set(overrides or {}) - set(FORCE_PARAMETERS)
    if unknown:
        raise ValueError(f"force_overrides: unknown force parameter(s) {sorted(unknown)}")
    params = {k: v for k, v in params.items() if k in FORCE_PARAMETERS}
    params.update(overrides or {})
    return params


def controller_node_parameters() -> dict:
    """The controller node's parameters that change its core's configuration (ctr_control.core.NODE_PARAMETERS) as
    the suite runs it: their defaults under suite.yaml's ``ctr_controller`` values (the suite passes the node
    suite.yaml alone)."""
    params = {k: d for k, (d, _) in CONTROLLER_NODE_PARAMETERS.items()}
    suite = suite_parameters(None, "", "ctr_controller")
    params.update({k: v for k, v in suite.items() if k in CONTROLLER_NODE_PARAMETERS})
    return params


def procedure_settings(scene_yaml: str | None = None) -> dict:
    """The ``procedure`` and stent-target entries of scene.yaml: initial_joints (joint -> m), camera_origin_px
    (u, v) [px] or None, target_depth and target_tolerance [m] (the stent's proximal end from the hole along x_T)."""
    path = scene_yaml or default_world_scene_path()
    doc = scene_document(path)
    proc = doc.get("procedure") or {}
    scene = Scene.from_dict(doc, source=str(path))    # the stent target as the world judges delivery by it
    out = dict(initial_joints={k: float(v) for k, v in (proc.get("initial_joints") or {}).items()},
               camera_origin_px=tuple(float(x) for x in proc["camera_origin_px"]) if "camera_origin_px" in proc
               else None,
               target_depth=scene.stent_target_depth, target_tolerance=scene.stent_target_tolerance)
    return out


def demo_operator(script: JoystickScript) -> WatchfulPlayer:
    """The demo's scripted operator: a WatchfulPlayer with the joystick node's settings in the suite
    (suite.yaml ``ctr_joystick`` over joystick_node.yaml's defaults: hold reasons, FAULT recovery, mode
    confirmation, pause budget, give-up), so that the harness plays the script as `make demo` does."""
    params = suite_parameters(config_file("ctr_sim", "joystick_node.yaml"), "joystick", "ctr_joystick")
    return WatchfulPlayer.from_settings(script, params.get("watch_controller", False),
                                        params.get("hold_reasons", ()), params.get("recover_from_fault", False),
                                        params.get("confirm_modes", False), params.get("max_pause_s", 60.0),
                                        give_up=params.get("give_up", True))


def procedure_loop(scene_yaml: str | None = None, **overrides) -> ClosedLoop:
    """The harness of the scripted procedure, not yet run: a ClosedLoop on scene.yaml (or ``scene_yaml``) from its
    ``procedure`` start (initial joints, camera placement), ``overrides`` ClosedLoopParams fields.  run_procedure
    runs it; tests/test_pipeline_equivalence.py feeds its vision and force pipelines recorded inputs."""
    ps = procedure_settings(scene_yaml)
    kw = dict(initial_joints=ps["initial_joints"], camera_origin_px=ps["camera_origin_px"])
    kw.update(overrides)
    return ClosedLoop(scene=scene_yaml or default_world_scene_path(), params=ClosedLoopParams(**kw))


def run_procedure(script: str = DEMO_JOYSTICK_YAML, scene_yaml: str | None = None, duration: float | None = None,
                  watchful: bool = True, stop=None, **overrides) -> tuple[ClosedLoop, ClosedLoopLog]:
    """The scripted stent delivery (demo_joystick.yaml) in the harness, from scene.yaml's ``procedure`` start
    (initial joints, camera placement; scene_yaml default scene.yaml, e.g. scene_blocked.yaml).  watchful: play it
    with the demo's operator (demo_operator), else as a time-based script.  stop: optional function
    (ClosedLoop) -> bool, asked at every joystick sample; true ends the run there (e.g. on a true load far past
    any limit, before the world leaves its model's domain).  overrides: ClosedLoopParams fields.  duration
    default: the script's plus the operator's pause budget (max_pause_s), after which it gives up (everything
    released, the script at its end)."""
    js = JoystickScript.from_yaml(script)
    cl = procedure_loop(scene_yaml, **overrides)
    extra = (lambda: False) if stop is None else (lambda: bool(stop(cl)))
    if not watchful:
        return cl, cl.run(js, duration or js.duration, until=extra)
    player = demo_operator(js)
    return cl, cl.run(player, duration or js.duration + player.max_pause_s,
                      until=lambda: player.t >= js.duration or extra())
