"""ctr_console.geometry and ctr_vision.segment.Calibration.direction_of_line: the dragged line -> x_T in frame O,
checked against the camera model's own projection
formula (ctr_vision.segment.Calibration's docstring, written out here) and against a rendered vessel."""
import math

import cv2
import numpy as np
import pytest

from ctr_console.geometry import angle_between_deg, frame_o_calibration
from ctr_sim.render import ImageDefects, MicroscopeRenderer, Scene, Tissue, Vessel
from ctr_vision.segment import Calibration


def project(p, ps, u0, v0, r):
    """u = u0 + (x cos r - y sin r) / ps, v = v0 - (x sin r + y cos r) / ps: the orthographic microscope; z
    (out of the picture) does not show."""
    x, y = p[0], p[1]
    return np.array([u0 + (x * math.cos(r) - y * math.sin(r)) / ps, v0 - (x * math.sin(r) + y * math.cos(r)) / ps])


@pytest.mark.parametrize("rotation", [0.0, 0.35, -2.0])
@pytest.mark.parametrize("deg", [30.0, -75.0, 160.0])
def test_a_projected_3d_direction_is_recovered_within_1_deg(rotation, deg):
    ps, u0, v0 = 20e-6, 360.0, 200.0
    d3 = np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg)), 0.4])   # a z part the camera drops
    stage = np.array([0.4e-3, -0.2e-3])
    p0 = np.array([1.0e-3, -0.5e-3, 0.0]) + np.r_[stage, 0.0]     # frame W
    a, b = project(p0, ps, u0, v0, rotation), project(p0 + 2e-3 * d3, ps, u0, v0, rotation)
    x_t = Calibration(ps, (u0, v0), rotation).direction_of_line(a, b)
    expected = np.r_[d3[:2], 0.0]
    assert angle_between_deg(x_t, expected) < 1.0
    assert np.linalg.norm(x_t) == pytest.approx(1.0) and x_t[2] == 0.0
    # frame O at the stage: the frame-O point (p0 - stage) is where p0 is
    cal_o = frame_o_calibration(Calibration(ps, (u0, v0), rotation), stage)
    np.testing.assert_allclose(cal_o.to_pixel(p0[:2] - stage), a, atol=1e-9)


def test_a_line_along_a_rendered_vessel_gives_the_scenes_direction():
    """The vessel band of ctr_sim's renderer, found in the picture by OpenCV (fitLine on the band's pixels) and
    dragged along, is the scene's x_T within 1 deg (rotated camera)."""
    cal = Calibration(20e-6, (300.0, 220.0), 0.25)
    direction = (math.cos(math.radians(30)), math.sin(math.radians(30)))
    tissue = Tissue(point=(1.6e-3, -0.3e-3), direction=(-0.8660254, -0.5))   # tissue below the surface
    ren = MicroscopeRenderer(cal, 640, 480, defects=ImageDefects.none(), tissue_texture=0.0)
    with_vessel = ren.render(Scene(tissue=tissue, vessel=Vessel((1.0e-3, -1.2e-3), direction, 0.5e-3)), 0)
    without = ren.render(Scene(tissue=tissue), 0)
    mask = (without.astype(int) - with_vessel.astype(int)) > 3
    v, u = np.nonzero(mask)
    assert len(u) > 1000
    du, dv, uc, vc = cv2.fitLine(np.column_stack([u, v]).astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    if du < 0:                       # a line has no sense: drag towards +x in the picture, as this vessel runs
        du, dv = -du, -dv
    x_t = cal.direction_of_line((uc - 100 * du, vc - 100 * dv), (uc + 100 * du, vc + 100 * dv))
    assert angle_between_deg(x_t, (*direction, 0.0)) < 1.0


@pytest.mark.parametrize("start,end", [((0, 0), (3, 4)), ((math.nan, 0), (50, 50)), ((0, 0), (math.inf, 1)),
                                       ((0, 0, 0), (50, 50)), ("ab", (1, 2))])
def test_bad_drags_are_refused_with_a_reason(start, end):
    with pytest.raises(ValueError, match="line"):
        Calibration(20e-6).direction_of_line(start, end)
