"""Console geometry (no rclpy): where frame O and W0 points are in the microscope picture, and the vessel
direction x_T from a line the operator drags along the vessel on the live view (Calibration.direction_of_line, the
one home of that rule: the demo's scripted operator draws its line through it too).

The microscope is fixed to the world (docs/architecture.md "Robot model"); its calibration is that of frame W
(ctr_vision.segment.Calibration: pixel size [m/px], the pixel of W's origin, the rotation of x_O in the picture
[rad]).  Frame O is W translated by the stage encoder position, so a frame-O point p is at
``world.to_pixel(stage_xy + p)``; a W0 point (ControllerState's tip reference and estimate, W with its origin where
O is at zero stage) is at ``world.to_pixel(p)``.  The camera is orthographic (one pixel size, no perspective), so
a direction in the picture depends only on the rotation: a dragged line gives x_T in the x_O-y_O plane (z = 0), the
plane the controller's ADVANCE needs, whatever the stage position.
"""
from __future__ import annotations

import math

import numpy as np

from ctr_vision.segment import Calibration


def frame_o_calibration(world: Calibration, stage_xy) -> Calibration:
    """The calibration of frame O with the stage encoders at stage_xy [m] (frame W)."""
    origin = world.to_pixel(np.asarray(stage_xy, float)[:2])
    return Calibration(world.pixel_size, (float(origin[0]), float(origin[1])), world.rotation)


def angle_between_deg(a, b) -> float:
    """Angle between two 3-vectors [deg] (NaN when either is zero)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = np.linalg.norm(a) * np.linalg.norm(b)
    if not n > 0:
        return math.nan
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) / n))))
