"""Simulated microscope node: owner of the world model (ctr_sim.world.World) and the camera (ctr_sim.render).

* Subscribes ``sim/true_js`` (the driver's CARRIAGE positions [m], backlash included: the simulator's hidden
  truth; SERVO_QOS).  Until the first valid one arrives nothing is published.
* The world is updated once per valid sim/true_js sample, by whichever comes first: the 100 Hz timer
  (``world_rate_hz``) or the camera's exposure (below).  Each update publishes ``sim/ground_truth``
  (ctr_msgs/SimGroundTruth, docs/architecture.md; frame O, header.frame_id "ctr_O", stamp = the sim/true_js stamp of
  the joints it was computed from: the world at that instant) and ``sim/stent_depth`` (std_msgs/Float64 [m]:
  World.stent_depth, the stent's proximal end from the hole along x_T; nan while it is not in the vessel) and
  ``sim/wire_depth`` (std_msgs/Float64 [m]: World.wire_depth, the wire tip's depth in the hole, negative once it
  is back out; nan before the puncture), what the scripted operator watches (ctr_sim.joystick_node) as a surgeon
  watches the stent and the wire in the image; and ``sim/joint_loads`` (sensor_msgs/JointState, DEFAULT_QOS, same
  stamp; ``effort`` [N] of ``guide_wire``: WorldState.feed_load, the wire's axial load on its actuator), which the
  simulated driver applies to its plant (ctr_sim.driver_node).
* The 100 Hz tick skips an update when the newest sim/true_js has been used already (by the last tick or by a
  frame): the same state with a newer stamp would pair with a newer stage in the report, and the same update twice
  is wasted work.
* A render thread at ``frame_rate_hz`` (default 10 Hz, seed 000 Sec. 6.1; at most 30 Hz) waits at each frame
  for the next true joint sample (at most ``EXPOSURE_WAIT_S``): the exposure.  It updates World to that sample
  itself unless the 100 Hz tick has already done so (then it takes the tick's state: the world is never updated
  twice for one sample, and the update, the render and the publication follow the sample without waiting for the
  executor's next tick).  It renders that state with MicroscopeRenderer and publishes it on
  ``microscope/image_raw`` (sensor_msgs/Image mono8, IMAGE_QOS, header.frame_id "ctr_camera") with the sample's
  stamp t (the instant the image shows; a few ms before the exposure's clock time), then the state's
  sim/ground_truth, sim/stent_depth and sim/wire_depth when the frame made the update: every image has a
  ground truth of identical stamp.

Camera and frames.  The camera is fixed to the world: its calibration (``pixel_size_m``, ``origin_u_px`` /
``origin_v_px`` = the pixel of the WORLD origin W, ``rotation_rad``; the mapping of ctr_vision.segment.Calibration
applied to frame-W points) does not change when the stage moves.  The world model works in frame O = W translated
by the TRUE stage position (x, y); the node draws the scene in frame W: support tube ending at the true stage
position, angle tube, wire and stent shifted by it, tissue surface and vessel where scene.yaml puts them in W.
A vision node given the same calibration parameters must shift its origin by the stage ENCODER position of
measured_js (the backlash between the two is the error the seed's vision feedback removes).  stage_z (out of the
image plane) does not change the picture (no focus model).

Scene: tissue = the half-plane behind scene.yaml's surface line (outward normal n: the tissue lies on the left of
the direction (-n_y, n_x)); vessel = a channel of scene.yaml's diameter along x_T whose axis is ``vessel.depth``
below the surface through ``vessel.entry``; stent = the sleeve on the wire from sigma to sigma + stent_length
(robot.yaml stent_pusher_outer_diameter, the stent being cut from that tube), clipped to the wire; a stent that has
left the wire is not drawn.  Instrument diameters from robot.yaml.

Everything random is seeded by ``seed``: the renderer's static stains, illumination and tissue texture, and the
noise of frame k (k counts this node's published frames from 0), so the same seed and the same joint states give
byte-identical images.

Malformed sim/true_js (zero, stale or future stamp, missing joint, length mismatch, NaN) is dropped and counted; a
world update that fails (joints outside the model's domain, no equilibrium found) is counted under ``world`` and
the last good state is kept.
"""
from __future__ import annotations

import math
import threading
import time

import cv2
import numpy as np
import yaml
from ctr_msgs.msg import SimGroundTruth
from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import Float64
from geometry_msgs.msg import Point, Vector3
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState

from ctr_common.node_util import DEFAULT_QOS, IMAGE_QOS, SERVO_QOS, Diagnostics, now_seconds, run
from ctr_common.validate import InputError, check_stamp, joint_map, stamp_seconds
from ctr_kinematics.stent_robot import StentRobot
from ctr_common.contract import JOINT_NAMES
from ctr_common.deadline import DeadlineLoop
from ctr_common.config import config_file
from ctr_common.node_util import declare, declare_worker_priority
from ctr_sim.render import ImageDefects, MicroscopeRenderer, world_scene
from ctr_sim.world import default_world_scene_path, make_world
from ctr_vision.segment import Calibration

MAX_FRAME_RATE_HZ = 30.0


EXPOSURE_WAIT_S = 0.012  # [s] longest wait of a frame for a fresh sim/true_js (its period is 10 ms at 100 Hz)


def joint_loads_msg(state, stamp) -> JointState:
    """sim/joint_loads: the world's load on the actuators [N] at ``stamp`` (the joints' sample), for the simulated
    driver's plant: the guide wire's axial load (WorldState.feed_load) in ``effort``."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = ["guide_wire"]
    msg.effort = [state.feed_load]
    return msg


def ground_truth_msg(state, stamp) -> SimGroundTruth:
    """SimGroundTruth of a WorldState (frame O, SI units) with the given builtin_interfaces/Time stamp."""
    m = SimGroundTruth()
    m.header.stamp = stamp
    m.header.frame_id = "ctr_O"
    m.exit_angle = float(state.exit_angle)
    m.tip_angle = float(state.tip_angle)
    m.exit = Point(x=float(state.exit[0]), y=float(state.exit[1]), z=0.0)
    m.tip = Point(x=float(state.tip[0]), y=float(state.tip[1]), z=0.0)
    m.tip_force = Vector3(x=float(state.tip_force[0]), y=float(state.tip_force[1]), z=0.0)
    m.in_contact = bool(state.in_contact)
    m.punctured = bool(state.punctured)
    m.stent_position = float(state.stent_position)
    return m


class MicroscopeNode(Node):
    """The simulated microscope and world (module docstring).  Parameters: see ``config/microscope_node.yaml``."""

    def __init__(self, **kwargs):
        super().__init__("microscope", **kwargs)
        robot_yaml = declare(self, "robot_yaml", "", "robot description YAML (SI units); '' = "
                             "share/ctr_kinematics/config/robot.yaml") or config_file("ctr_kinematics", "robot.yaml")
        scene_yaml = declare(self, "scene_yaml", "", "tissue scene YAML (frame W, SI units); '' = "
                             "share/ctr_sim/config/scene_rod.yaml (the independent world)") \
            or default_world_scene_path()
        micro_yaml = declare(self, "microscope_yaml", "", "renderer levels and image defects YAML (grey levels, "
                             "px); '' = share/ctr_sim/config/microscope.yaml") \
            or config_file("ctr_sim", "microscope.yaml")
        with open(micro_yaml, "r", encoding="utf-8") as fh:
            micro = yaml.safe_load(fh) or {}
        cam = dict(micro.get("microscope") or {})
        width = int(declare(self, "width_px", int(cam.get("width", 640)), "image width [px]"))
        height = int(declare(self, "height_px", int(cam.get("height", 480)), "image height [px]"))
        pixel_size = declare(self, "pixel_size_m", float(cam.get("pixel_size", 20e-6)),
                             "object-plane pixel size [m/px]")
        u0, v0 = (float(c) for c in cam.get("origin_px", (80.0, 380.0)))
        u0 = declare(self, "origin_u_px", u0, "pixel column u of the world origin W (camera fixed to W) [px]")
        v0 = declare(self, "origin_v_px", v0, "pixel row v of the world origin W [px]")
        rotation = declare(self, "rotation_rad", float(cam.get("rotation", 0.0)),
                           "angle of x_W in the picture, counter-clockwise as seen [rad]")
        threads = int(declare(self, "opencv_threads", 1, "OpenCV's worker threads [count] (cv2.setNumThreads; 0 = "
                              "OpenCV's default, one per core): 1 keeps a frame's work on this node's thread, where "
                              "OpenCV's pool waits for a core the rest of the suite holds"))
        if threads < 0:
            raise ValueError(f"parameter opencv_threads must be >= 0, got {threads}")
        cv2.setNumThreads(threads if threads else -1)
        self.frame_rate = declare(self, "frame_rate_hz", float(cam.get("frame_rate", 10.0)),
                                  f"image rate [Hz], at most {MAX_FRAME_RATE_HZ:g}")
        world_rate = declare(self, "world_rate_hz", 100.0, "world update and sim/ground_truth rate [Hz]")
        seed = int(declare(self, "seed", int(cam.get("seed", 0)), "seed of every random image feature (int)"))
        self._max_age = declare(self, "max_joint_age_s", 0.5, "sim/true_js older than this is dropped [s]")
        if not (math.isfinite(self.frame_rate) and 0.0 < self.frame_rate <= MAX_FRAME_RATE_HZ):
            raise ValueError(f"parameter frame_rate_hz must be in (0, {MAX_FRAME_RATE_HZ:g}] Hz, "
                             f"got {self.frame_rate!r}")
        if not (math.isfinite(world_rate) and 0.0 < world_rate <= 1000.0):
            raise ValueError(f"parameter world_rate_hz must be in (0, 1000] Hz, got {world_rate!r}")
        if not (math.isfinite(self._max_age) and self._max_age > 0.0):
            raise ValueError(f"parameter max_joint_age_s must be finite and > 0 s, got {self._max_age!r}")

        with open(robot_yaml, "r", encoding="utf-8") as fh:
            self._robot_desc = yaml.safe_load(fh)["robot"]
        self.world = make_world(StentRobot.from_yaml(robot_yaml), scene_yaml)
        self.calibration = Calibration(pixel_size, (u0, v0), rotation)
        levels = {k: float(cam[k]) for k in ("background_level", "instrument_level", "tissue_transmission",
                                             "vessel_transmission", "tissue_texture") if k in cam}
        self.renderer = MicroscopeRenderer(self.calibration, width, height,
                                           defects=ImageDefects.from_dict(micro.get("defects")), seed=seed,
                                           **levels)
        self._world_lock = threading.Lock()
        self._joints = None  # newest valid true joints: (dict, their header stamp), replaced atomically
        self._fresh_joints = threading.Event()  # set by each valid sim/true_js (the camera's exposure waits for one)
        self._updated_joints = None  # the joints of the last world update (by the 100 Hz tick or a frame)
        self._updated = None  # its (state, stamp, (stent depth, wire depth) [m]); None: it failed
        self.state = None  # newest WorldState
        self._world_errors = 0
        self.frames = 0
        self._render_s = []  # render times of the last frames [s]

        self._pub_gt = self.create_publisher(SimGroundTruth, "sim/ground_truth", DEFAULT_QOS)
        self._pub_depth = self.create_publisher(Float64, "sim/stent_depth", DEFAULT_QOS)
        self._pub_wire_depth = self.create_publisher(Float64, "sim/wire_depth", DEFAULT_QOS)
        self._pub_loads = self.create_publisher(JointState, "sim/joint_loads", DEFAULT_QOS)
        self._pub_image = self.create_publisher(Image, "microscope/image_raw", IMAGE_QOS)
        self.create_subscription(JointState, "sim/true_js", self._on_joints, SERVO_QOS)
        self.diag = Diagnostics(self, status_fn=self._status)
        self.create_timer(1.0 / world_rate, self._world_tick)
        self.camera = DeadlineLoop(1.0 / self.frame_rate, self._frame_tick, name="microscope-camera", spin_s=0.0,
                                   max_catchup=1, on_error=self._camera_error,
                                   realtime_priority=declare_worker_priority(self))
        self.camera.start()

    # ------------------------------------------------------------------ input
    def _on_joints(self, msg: JointState) -> None:
        try:
            check_stamp(stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec), now_seconds(self),
                        self._max_age)
            joints = joint_map(msg.name, msg.position, JOINT_NAMES, field="position")
        except InputError as err:
            self.diag.drop("sim/true_js", err)
            return
        self.diag.counter("sim/true_js").ok()
        self._joints = (joints, msg.header.stamp)
        self._fresh_joints.set()

    # ------------------------------------------------------------------ world
    def _update_world(self):
        """Advance World to the newest joints, once per sample: (state, the joints' stamp, (stent depth, wire depth)
        [m], fresh) or None (no joints yet, or the update for them failed: counted once, the last good state kept).
        ``fresh`` is True for the caller that made the update (it publishes the state), False when the newest joints had
        been used already (the state is that update's).  Taking the newest joints and updating happen under one
        lock, so the updates are in sample order whichever thread makes them.  The state is the world AT the
        joints' stamp: stamped with the node's clock instead, an update after a stall of this node (the camera
        thread runs while the executor that takes sim/true_js is held) paired a stage up to 180 ms old with a
        newer true stage in the report."""
        with self._world_lock:
            latest = self._joints
            if latest is None:
                return None
            if latest is self._updated_joints:
                return None if self._updated is None else (*self._updated, False)
            joints, stamp = latest
            self._updated_joints, self._updated = latest, None
            try:
                state = self.world.update(joints, t=stamp.sec + stamp.nanosec * 1e-9)
            except (ValueError, RuntimeError) as exc:
                self._world_errors += 1
                self.diag.drop("world", "update_failed", str(exc))
                return None
            self.state = state
            self._updated = (state, stamp, (self.world.stent_depth, self.world.wire_depth))
            return (*self._updated, True)

    def _publish_state(self, state, stamp, depths) -> None:
        """sim/ground_truth, then what the scripted operator watches: ``depths`` = (stent depth, wire depth) [m]."""
        self._pub_gt.publish(ground_truth_msg(state, stamp))
        self._pub_loads.publish(joint_loads_msg(state, stamp))
        self._pub_depth.publish(Float64(data=depths[0]))
        self._pub_wire_depth.publish(Float64(data=depths[1]))

    def _world_tick(self) -> None:
        out = self._update_world()
        if out is not None and out[3]:
            self._publish_state(*out[:3])

    # ------------------------------------------------------------------ camera (its own thread)
    def _frame_tick(self, _periods: int) -> None:
        # the exposure waits for the next true joint sample (at most EXPOSURE_WAIT_S): the image and its ground truth
        # then show the world as of a sample ~1 ms old, not of one up to a sim/true_js period old (the image's
        # stamp is that sample's, so its age counts in the latency from image stamp to observation)
        self._fresh_joints.clear()
        self._fresh_joints.wait(EXPOSURE_WAIT_S)
        out = self._update_world()
        if out is None:
            return
        state, stamp, depths, fresh = out
        t0 = time.perf_counter()
        img = self.renderer.render(world_scene(state, self.world.scene, self._robot_desc), frame=self.frames)
        self._render_s = (self._render_s + [time.perf_counter() - t0])[-50:]
        msg = Image(height=img.shape[0], width=img.shape[1], encoding="mono8", is_bigendian=0, step=img.shape[1])
        msg.header.stamp = stamp
        msg.header.frame_id = "ctr_camera"
        msg.data = img.tobytes()
        self._pub_image.publish(msg)
        if fresh:   # after the image: it waits for no one (else the tick that made the update published it)
            self._publish_state(state, stamp, depths)
        self.frames += 1
        self.renderer.prepare_noise(self.frames)   # the next frame's noise, off its path from exposure to image

    def _camera_error(self, exc: Exception) -> None:
        self.diag.drop("camera", "render_failed", repr(exc))

    # ------------------------------------------------------------------ diagnostics
    def _status(self):
        rate, p99 = self.camera.stats()
        r = np.asarray(self._render_s)
        values = {"frames": self.frames, "frame_rate_hz": f"{rate:.2f}", "frame_period_p99_s": f"{p99:.4f}",
                  "render_time_mean_s": f"{r.mean():.4f}" if r.size else "nan",
                  "render_time_max_s": f"{r.max():.4f}" if r.size else "nan",
                  "world_errors": self._world_errors, "mode": self.state.mode if self.state else "-",
                  "stent_depth_m": f"{self.world.stent_depth:.6g}", "wire_depth_m": f"{self.world.wire_depth:.6g}",
                  "stent_delivered": str(self.world.stent_delivered).lower()}
        if self._joints is None:
            return DiagnosticStatus.WARN, "waiting for sim/true_js", values
        return DiagnosticStatus.OK, "ok", values

    def close(self) -> None:
        """Stop the camera thread (called by ctr_common.node_util.run and the test fixture)."""
        self.camera.stop(timeout=5.0)


def main(args=None):
    return run(MicroscopeNode, args=args)


if __name__ == "__main__":
    main()
