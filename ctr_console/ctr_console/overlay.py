"""The live view's overlay in picture pixels, and the frame's JPEG (OpenCV; no rclpy).

The server sends the microscope frame as it is (grey JPEG: the cheapest to encode, ~0.4 ms at 640 x 480) and,
with each state update, where vision's observation lies in the picture; the page draws it over the frame: the
centreline (yellow), A where the wire leaves the angle tube (green), the tip B (red), the x_T line through B along
the operator's vessel direction (magenta) and controller/state's tip reference (cyan cross).  Frame O points are
placed with the stage encoders, W0 points with the world calibration (ctr_console.geometry).
"""
from __future__ import annotations

import cv2
import numpy as np

from ctr_vision.segment import Calibration

from .geometry import frame_o_calibration

X_T_LINE_M = 2e-3         # [m] half-length of the drawn x_T line


def _uv(cal: Calibration, xy) -> list | None:
    xy = np.asarray(xy, float)
    if not np.all(np.isfinite(xy)):
        return None
    return np.round(cal.to_pixel(xy), 1).tolist()


def overlay_pixels(world: Calibration, stage_xy, observation: dict | None, vessel_direction=None,
                   tip_reference=None) -> dict:
    """The overlay's picture coordinates (u, v) [px]: centerline (N x 2), exit (A), tip (B), x_t (two end points),
    tip_reference; an entry is None when it cannot be placed (no valid observation, no stage position, a
    non-finite value).  observation: ConsoleState's dict (exit, tip [m] frame O, centerline (N, 2) [m], valid);
    stage_xy [m] frame W; vessel_direction (3,) frame O; tip_reference (3,) [m] W0."""
    out = {"centerline": None, "exit": None, "tip": None, "x_t": None,
           "tip_reference": None if tip_reference is None else _uv(world, np.asarray(tip_reference, float)[:2])}
    if stage_xy is None or not np.all(np.isfinite(stage_xy)) or not observation or not observation.get("valid"):
        return out
    cal = frame_o_calibration(world, stage_xy)
    cl = np.asarray(observation["centerline"], float).reshape(-1, 2)
    if len(cl) >= 2 and np.all(np.isfinite(cl)):
        out["centerline"] = np.round(cal.to_pixel(cl[:: max(1, len(cl) // 60)]), 1).tolist()
    out["exit"], out["tip"] = _uv(cal, observation["exit"]), _uv(cal, observation["tip"])
    if vessel_direction is not None and out["tip"] is not None:
        d, tip = np.asarray(vessel_direction, float)[:2], np.asarray(observation["tip"], float)
        a, b = _uv(cal, tip - X_T_LINE_M * d), _uv(cal, tip + X_T_LINE_M * d)
        out["x_t"] = [a, b] if a is not None and b is not None else None
    return out


def jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    """JPEG bytes of a mono8 (H, W) or bgr8 (H, W, 3) image (ValueError when OpenCV cannot encode it)."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()
