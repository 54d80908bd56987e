"""ctr_console.overlay: frame-O and W0 points placed in the picture like the camera model's formula says."""
import math

import numpy as np

from ctr_console.overlay import jpeg, overlay_pixels
from ctr_vision.segment import Calibration


def test_points_land_where_the_projection_formula_puts_them():
    ps, u0, v0, r = 20e-6, 360.0, 200.0, 0.3
    world = Calibration(ps, (u0, v0), r)
    stage = (0.5e-3, -0.25e-3)

    def px(x, y):     # u = u0 + (x cos r - y sin r) / ps, v = v0 - (x sin r + y cos r) / ps; frame W point
        return [u0 + (x * math.cos(r) - y * math.sin(r)) / ps, v0 - (x * math.sin(r) + y * math.cos(r)) / ps]

    obs = {"valid": True, "exit": (1e-3, 0.2e-3), "tip": (3e-3, 1e-3),
           "centerline": np.array([[1e-3, 0.2e-3], [2e-3, 0.5e-3], [3e-3, 1e-3]])}
    o = overlay_pixels(world, stage, obs, vessel_direction=(1.0, 0.0, 0.0), tip_reference=(3.4e-3, 0.8e-3, 0.0))
    np.testing.assert_allclose(o["tip"], px(3e-3 + stage[0], 1e-3 + stage[1]), atol=0.06)
    np.testing.assert_allclose(o["exit"], px(1e-3 + stage[0], 0.2e-3 + stage[1]), atol=0.06)
    np.testing.assert_allclose(o["tip_reference"], px(3.4e-3, 0.8e-3), atol=0.06)
    np.testing.assert_allclose(o["x_t"][1], px(5e-3 + stage[0], 1e-3 + stage[1]), atol=0.06)
    assert len(o["centerline"]) == 3
    # nothing of frame O without a stage position or a valid observation; NaN is not drawn
    assert overlay_pixels(world, None, obs)["tip"] is None
    assert overlay_pixels(world, stage, {**obs, "valid": False})["centerline"] is None
    assert overlay_pixels(world, stage, obs, tip_reference=(math.nan, 0, 0))["tip_reference"] is None


def test_jpeg_of_a_grey_frame():
    data = jpeg(np.full((48, 64), 128, np.uint8))
    assert data[:2] == b"\xff\xd8" and len(data) < 5000
