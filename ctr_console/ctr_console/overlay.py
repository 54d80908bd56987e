"""The live view: the microscope frame with vision's observation drawn over it, JPEG-encoded (OpenCV; no rclpy).

Drawn from guidewire/observation (frame O, placed in the picture at the stage encoders, ctr_console.geometry): the
centreline (yellow), A where the wire leaves the angle tube (green), the tip B (red), the x_T line through B along
the operator's vessel direction (magenta), and controller/state's tip reference (cyan cross, W0); plus the line
the operator is dragging, drawn by the page itself.
"""
from __future__ import annotations

import cv2
import numpy as np

from ctr_vision.segment import Calibration

from .geometry import frame_o_calibration

SHIFT = 4                 # sub-pixel drawing: coordinates in 1/16 px
X_T_LINE_M = 2e-3         # [m] half-length of the drawn x_T line


def _pt(uv) -> tuple[int, int]:
    return int(round(uv[0] * 16)), int(round(uv[1] * 16))


def draw(image: np.ndarray, world: Calibration, stage_xy, observation: dict | None, vessel_direction=None,
         tip_reference=None) -> np.ndarray:
    """bgr copy of the mono8 (or bgr) image with the overlay of the module docstring.  observation: the
    ConsoleState dict (exit, tip [m] frame O, centerline (N, 2) [m], valid); stage_xy [m] frame W or None (then
    nothing of frame O is drawn); vessel_direction (3,) frame O; tip_reference (3,) [m] W0.  Non-finite
    inputs are not drawn."""
    bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    aa = cv2.LINE_AA
    if tip_reference is not None and np.all(np.isfinite(tip_reference[:2])):
        cv2.drawMarker(bgr, tuple(v >> SHIFT for v in _pt(world.to_pixel(np.asarray(tip_reference[:2], float)))),
                       (255, 255, 0), cv2.MARKER_CROSS, 14, 1, aa)
    if stage_xy is None or not np.all(np.isfinite(stage_xy)) or not observation or not observation.get("valid"):
        return bgr
    cal = frame_o_calibration(world, stage_xy)
    cl = np.asarray(observation["centerline"], float).reshape(-1, 2)
    if len(cl) >= 2:
        pts = np.round(cal.to_pixel(cl) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(bgr, [pts], False, (0, 255, 255), 1, aa, SHIFT)
    tip = np.asarray(observation["tip"], float)
    if vessel_direction is not None:
        d = np.asarray(vessel_direction, float)[:2]
        a, b = cal.to_pixel(tip - X_T_LINE_M * d), cal.to_pixel(tip + X_T_LINE_M * d)
        cv2.line(bgr, _pt(a), _pt(b), (255, 0, 255), 1, aa, SHIFT)
    for xy, colour in ((observation["exit"], (0, 200, 0)), (tip, (0, 0, 255))):
        cv2.circle(bgr, _pt(cal.to_pixel(np.asarray(xy, float))), 4 * 16, colour, 1, aa, SHIFT)
    return bgr


def jpeg(bgr: np.ndarray, quality: int = 80) -> bytes:
    """JPEG bytes of a bgr image (ValueError when OpenCV cannot encode it)."""
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()
