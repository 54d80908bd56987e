"""Vision node (issue 5): guide-wire observations from microscope images, placed in frame O by the stage encoders.

A thin adapter around :class:`ctr_vision.pipeline.VisionPipeline` (no image processing here), which ctr_sim.closed_loop
runs too.

Frames: the microscope is FIXED TO THE WORLD (frame W = stage frame).  Frame O (support-tube tip) is W translated by
the stage position, so frame O moves in the picture when the stage moves.  The calibration parameters describe the
world: ``origin_u_px`` / ``origin_v_px`` is the pixel of W's origin (= of O when the stage reads zero),
``pixel_size_m`` and ``rotation_rad`` as :class:`ctr_vision.segment.Calibration`.  For each image the stage ENCODER
position (stage_x, stage_y) is interpolated from a short measured_js history at the image's stamp and O's pixel is
``origin_px = Calibration(world).to_pixel((stage_x, stage_y))`` (i.e. origin + R(rotation) (x, y) / pixel_size
with v pointing down).  Hence observation.tip + encoder stage position = the camera's world measurement of the tip
(the carriage's backlash included), which is what the controller needs.

Subscribes microscope/image_raw (sensor_msgs/Image mono8, IMAGE_QOS) and measured_js (a deep polled queue,
ctr_common.node_util.JointFeed, taken before each frame is placed).
Publishes
  guidewire/observation (ctr_msgs/GuideWireObservation): header.stamp = the image's stamp, frame_id "ctr_O";
    valid, confidence, exit_angle theta_L1, tip_angle theta_L2 [rad], exit A, tip B, centerline_x/y [m] in frame
    O; in the vessel (``load_in_vessel`` transverse), once the wire is fed on through the hole, hole_valid, the
    hole H [m] (frame O) and the inserted length H..B [m] (NaN without).  The hole is fixed in the tissue, so
    the last frame's H, moved by the stage's motion since, is where the next frame's search for it starts.
    An invalid segmentation is published with valid = false (not dropped); its reason is logged (throttled)
    and counted in diagnostics.
  guidewire/overlay (sensor_msgs/Image bgr8, IMAGE_QOS): the image with the centreline, A, B and both angles [deg]
    drawn, every ``overlay_every`` observations (0 = never).
  diagnostics (1 Hz): drop counters of microscope/image_raw (wrong encoding, empty, bad step, truncated data,
    stale / future stamp) and, apart, of frame_processing (frames well formed but not processed: no or too old
    measured_js at the stamp, segmenter error), invalid segmentations by reason, processing time per frame
    p50/p95 [ms], published rate.
With ``load_in_vessel`` "transverse" it also subscribes controller/state (ctr_common.node_util.ControllerModeWatch):
in ORIENT and ADVANCE, when the tip is through the hole it punctured, the shape fit allows no load along the wire
(GuideWireSegmenter.segment(axial_load=False): the hole's load is transverse; the full model's spurious axial load
put the exit angle up to 4.9 deg off there).  "any" (default) fits every load direction in every mode.
Rate: each frame is processed on arrival (``rate_hz`` 0, the default: the camera sets the rate; > 0 caps it) in a
worker thread of the node's own (ctr_common.worker.LatestWorker); a frame still waiting when a newer one arrives is
skipped (counted, not dropped).  The frames are taken and validated by a thread of their own
(ctr_common.node_util.SubscriptionFeed), not by the executor; with ``worker_realtime_priority`` both run under
SCHED_FIFO.
"""
from __future__ import annotations

import math
import time
from collections import deque

import cv2
import numpy as np
from ctr_msgs.msg import GuideWireObservation
from rclpy.node import Node
from sensor_msgs.msg import Image

from ctr_common.contract import STAGE_JOINTS
from ctr_common.deadline import NormalPriority
from ctr_common.inputs import FRAME_O, JointHistory
from ctr_common.node_util import (DEFAULT_QOS, IMAGE_QOS, ControllerModeWatch, Diagnostics, JointFeed, declare,
                                  SubscriptionFeed, declare_worker_priority, now_seconds, run)
from ctr_common.validate import DropCounter, InputError, check_stamp, stamp_seconds
from ctr_common.worker import LatestWorker
from ctr_vision.pipeline import VisionPipeline
from ctr_vision.segment import Calibration

IMAGE_TOPIC = "microscope/image_raw"
# the counter of frames taken for processing: a frame already counted accepted on IMAGE_TOPIC (its message was
# well formed) that cannot be processed (no measured_js at its stamp, the segmenter raised) is dropped here, so
# that each message is counted once on its topic (accepted + dropped never exceeds what was received)
PROCESSING = "frame_processing"
STAGE_XY = STAGE_JOINTS[:2]  # the stage x, y [m] that place frame O in the image


def image_to_array(msg: Image) -> np.ndarray:
    """The (H, W) uint8 view of a mono8 sensor_msgs/Image; InputError('encoding'/'empty'/'bad_step'/'bad_size')."""
    if msg.encoding != "mono8":
        raise InputError("encoding", f"encoding '{msg.encoding}', expected 'mono8'")
    if msg.height == 0 or msg.width == 0:
        raise InputError("empty", f"image is {msg.width} x {msg.height} px")
    if msg.step != msg.width:
        raise InputError("bad_step", f"step {msg.step} != width {msg.width} (mono8, unpadded rows)")
    n = len(msg.data)
    if n != msg.step * msg.height:
        raise InputError("bad_size", f"{n} data bytes, expected step * height = {msg.step * msg.height}")
    return np.frombuffer(msg.data, dtype=np.uint8).reshape(msg.height, msg.width)


class VisionNode(Node):
    """guidewire/observation and guidewire/overlay from microscope/image_raw + measured_js (module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("vision_node", **kwargs)
        p = lambda *a: declare(self, *a)  # noqa: E731
        threads = int(p("opencv_threads", 1, "OpenCV's worker threads [count] (cv2.setNumThreads; 0 = OpenCV's "
                         "default, one per core): 1 keeps a frame's work on this node's thread, where OpenCV's pool "
                         "waits for a core the rest of the suite holds"))
        if threads < 0:
            raise ValueError(f"parameter opencv_threads must be >= 0, got {threads}")
        cv2.setNumThreads(threads if threads else -1)
        self.rate_hz = p("rate_hz", 0.0, "process the newest frame at most this often [Hz]; 0 = every frame, on "
                         "arrival (the camera sets the rate)")
        self.overlay_every = p("overlay_every", 1, "publish an overlay every N observations [count]; 0 = off")
        pixel = p("pixel_size_m", 20e-6, "microscope pixel size in the object plane [m/px]")
        ou = p("origin_u_px", 80.0, "image column u of the world origin W (= of frame O at zero stage) [px]")
        ov = p("origin_v_px", 380.0, "image row v of the world origin W (= of frame O at zero stage) [px]")
        rot = p("rotation_rad", 0.0, "angle of x_O in the picture, counter-clockwise as seen [rad]")
        self.max_age = p("max_image_age_s", 0.5, "images older than this (ROS time) are dropped [s]")
        self.max_js_gap = p("joint_max_gap_s", 0.1,
                            "largest gap between the image stamp and the measured_js used to place O [s]")
        self.max_js_age = p("max_joint_age_s", 0.5, "measured_js messages older than this are dropped [s]")
        self.wire_diameter = p("wire_diameter_m", 70e-6, "guide-wire diameter [m] (robot.yaml wire_diameter)")
        self.stent_diameter = p("stent_diameter_m", 0.2e-3, "largest object on the wire (the stent) [m]")
        self.load_in_vessel = p("load_in_vessel", "any", "tip load the shape fit allows in ORIENT/ADVANCE "
                                "(controller/state): any | transverse (the hole's load; segment axial_load=False)")
        if not (math.isfinite(self.rate_hz) and self.rate_hz >= 0):
            raise ValueError("parameter rate_hz must be >= 0 [Hz]")
        if self.overlay_every < 0:
            raise ValueError("parameter overlay_every must be >= 0")
        for name in ("max_image_age_s", "joint_max_gap_s", "max_joint_age_s"):
            if not self.get_parameter(name).value > 0:
                raise ValueError(f"parameter {name} must be > 0 [s]")
        # ValueError names a bad field
        self.pipeline = VisionPipeline(Calibration(pixel, (ou, ov), rot), self.wire_diameter, self.stent_diameter,
                                       self.load_in_vessel)
        self.joints = JointHistory(STAGE_XY)
        self.invalid = DropCounter()
        self._times = deque(maxlen=100)        # processing time per frame [s]
        self._published = deque(maxlen=200)    # monotonic times of published observations
        self._counts = {"frames_received": 0, "observations": 0, "overlays": 0, "holes": 0}
        self.diag = Diagnostics(self, status_fn=self._status)
        self.pub_obs = self.create_publisher(GuideWireObservation, "guidewire/observation", DEFAULT_QOS)
        self.pub_overlay = self.create_publisher(Image, "guidewire/overlay", IMAGE_QOS)
        self.joint_feed = JointFeed(self, self.joints, self.max_js_age)
        prio = declare_worker_priority(self)
        on_error = lambda exc: self.diag.drop(PROCESSING, InputError("processing_error", repr(exc)))  # noqa: E731
        self.worker = LatestWorker(lambda frame: self._process(*frame), "vision-worker", self.rate_hz,
                                   on_error=on_error, realtime_priority=prio)
        # the frames are taken by a thread of their own at the worker's priority, not by the executor
        self.image_feed = SubscriptionFeed(self, Image, IMAGE_TOPIC, IMAGE_QOS, self._on_image, "vision-images",
                                           realtime_priority=prio, on_error=on_error)
        self.mode_watch = ControllerModeWatch(self, self.diag) if self.load_in_vessel == "transverse" else None

    def close(self):
        """Stop the image feed and the worker thread, then close the joint feed's polled subscription (before
        destroy_node)."""
        self.image_feed.close()
        self.worker.close()
        self.joint_feed.close()

    # --- inputs ---------------------------------------------------------------------------------------------
    def _on_image(self, msg: Image):
        self._counts["frames_received"] += 1
        try:
            img = image_to_array(msg)
            stamp = stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)
            check_stamp(stamp, now_seconds(self), self.max_age)
        except InputError as err:
            self.diag.drop(IMAGE_TOPIC, err)
            return
        self.diag.counter(IMAGE_TOPIC).ok()
        self.worker.submit((img, msg.header, stamp))

    # --- worker (LatestWorker thread) ----------------------------------------------------------------------
    def _process(self, img: np.ndarray, header, stamp: float):
        try:
            self.joint_feed.update()
            stage = self.joints.at(stamp, self.max_js_gap)
        except InputError as err:
            self.diag.drop(PROCESSING, err)
            return
        stage_xy = np.array([stage["stage_x"], stage["stage_y"]])
        t0 = time.perf_counter()
        try:
            res = self.pipeline.process(img, stage_xy, None if self.mode_watch is None else self.mode_watch.mode())
        except ValueError as err:
            self.diag.drop(PROCESSING, InputError("bad_image", str(err)))
            return
        self._times.append(time.perf_counter() - t0)
        obs = GuideWireObservation()
        obs.header.stamp = header.stamp
        obs.header.frame_id = FRAME_O
        obs.valid = bool(res.valid)
        obs.hole_valid = bool(res.valid and res.hole is not None)
        obs.hole.x = obs.hole.y = obs.inserted_length = math.nan
        if obs.hole_valid:
            obs.hole.x, obs.hole.y = (float(v) for v in res.hole)
            obs.inserted_length = float(res.inserted_length)
            self._counts["holes"] += 1
        if res.valid:
            obs.confidence = float(res.confidence)
            obs.exit_angle, obs.tip_angle = float(res.exit_angle), float(res.tip_angle)
            obs.exit.x, obs.exit.y = (float(v) for v in res.exit)
            obs.tip.x, obs.tip.y = (float(v) for v in res.tip)
            obs.centerline_x = res.centerline[:, 0].tolist()
            obs.centerline_y = res.centerline[:, 1].tolist()
        else:
            cause = res.reason.split(" (")[0]
            if self.invalid.drop(cause):
                self.get_logger().warning(f"segmentation invalid: {res.reason} (published with valid=false; "
                                          "counted in diagnostics; logged at most every 5 s per reason)")
        self.diag.counter(PROCESSING).ok()
        self.pub_obs.publish(obs)
        self._published.append(time.monotonic())
        self._counts["observations"] += 1
        if self.overlay_every and self._counts["observations"] % self.overlay_every == 0:
            # at normal priority: the observation's readers (force, the controller's taker, the recorder) run first
            with NormalPriority():
                self.pub_overlay.publish(self._overlay(img, header, self.pipeline.calibration_at(stage_xy), res))
            self._counts["overlays"] += 1

    @staticmethod
    def _overlay(img, header, cal: Calibration, res) -> Image:
        """bgr8 picture with the detected centreline (yellow), A (green), B (red) and the angles [deg]."""
        bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        o = np.round(np.asarray(cal.origin_px) * 16).astype(np.int32)
        cv2.drawMarker(bgr, (int(o[0]) >> 4, int(o[1]) >> 4), (255, 128, 0), cv2.MARKER_CROSS, 12, 1)
        if res.valid:
            shift = 4  # sub-pixel drawing, 1/16 px
            pts = np.round(cal.to_pixel(res.centerline) * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(bgr, [pts], False, (0, 255, 255), 1, cv2.LINE_AA, shift)
            for xy, colour in ((res.exit, (0, 200, 0)), (res.tip, (0, 0, 255))):
                c = np.round(cal.to_pixel(xy) * 16).astype(np.int32)
                cv2.circle(bgr, (int(c[0]), int(c[1])), 4 * 16, colour, 1, cv2.LINE_AA, shift)
            text = (f"exit {math.degrees(res.exit_angle):6.2f} deg  tip {math.degrees(res.tip_angle):6.2f} deg  "
                    f"conf {res.confidence:.2f}")
            colour = (0, 160, 0)
        else:
            text, colour = f"invalid: {res.reason}", (0, 0, 255)
        cv2.putText(bgr, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
        out = Image()
        out.header = header
        out.height, out.width = bgr.shape[:2]
        out.encoding = "bgr8"
        out.is_bigendian = 0
        out.step = 3 * out.width
        out.data = bgr.tobytes()
        return out

    def _status(self):
        t = np.array(self._times) * 1e3
        now = time.monotonic()
        recent = [x for x in self._published if now - x <= 2.0]
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 2 and recent[-1] > recent[0] else 0.0
        extra = dict(self._counts, frames_skipped=self.worker.skipped, worker_realtime=self.worker.realtime)
        extra.update(processing_ms_p50=f"{np.percentile(t, 50):.2f}" if t.size else "nan",
                     processing_ms_p95=f"{np.percentile(t, 95):.2f}" if t.size else "nan",
                     published_rate_hz=f"{rate:.2f}")
        extra["segmentation_invalid"] = self.invalid.dropped
        extra.update({f"segmentation_invalid.{k}": v for k, v in sorted(self.invalid.counts.items())})
        return 0, "ok", extra


def main(args=None):
    return run(VisionNode, args=args)


if __name__ == "__main__":
    main()
