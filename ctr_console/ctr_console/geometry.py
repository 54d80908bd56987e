"""Console geometry (no rclpy): where frame O and W0 points are in the microscope picture, and the vessel
direction x_T from a line the operator drags along the vessel on the live view.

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

MIN_DRAG_PX = 10.0   # shorter drags are a click, not a direction [px]


def frame_o_calibration(world: Calibration, stage_xy) -> Calibration:
    """The calibration of frame O with the stage encoders at stage_xy [m] (frame W)."""
    origin = world.to_pixel(np.asarray(stage_xy, float)[:2])
    return Calibration(world.pixel_size, (float(origin[0]), float(origin[1])), world.rotation)


def vessel_direction_from_drag(start_uv, end_uv, world: Calibration, min_length_px: float = MIN_DRAG_PX):
    """Unit x_T (3,) in frame O from a drag on the picture from start_uv to end_uv, both (u, v) [px].

    The direction points from the start to the end: the operator drags along the vessel in the direction the
    wire is to advance.  ValueError for non-finite points or a drag shorter than min_length_px [px].
    """
    try:
        p0, p1 = np.asarray(start_uv, float), np.asarray(end_uv, float)
    except (TypeError, ValueError):
        raise ValueError(f"drag needs two finite pixel points (u, v), got {start_uv!r} -> {end_uv!r}") from None
    if p0.shape != (2,) or p1.shape != (2,) or not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))):
        raise ValueError(f"drag needs two finite pixel points (u, v), got {start_uv!r} -> {end_uv!r}")
    length = float(np.hypot(*(p1 - p0)))
    if length < min_length_px:
        raise ValueError(f"drag of {length:.1f} px is shorter than {min_length_px:.0f} px: drag along the vessel")
    angle = float(world.pixel_direction_to_angle(p1 - p0))
    return np.array([math.cos(angle), math.sin(angle), 0.0])


def angle_between_deg(a, b) -> float:
    """Angle between two 3-vectors [deg] (NaN when either is zero)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = np.linalg.norm(a) * np.linalg.norm(b)
    if not n > 0:
        return math.nan
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) / n))))
