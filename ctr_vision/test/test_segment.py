"""Tests of ctr_vision.segment on rendered frames whose truth comes from ctr_kinematics.beam (exact Howell
cantilever) placed at the angle tube's tip; errors are measured against that truth, not the code itself."""

import sys

import numpy as np
import pytest

for _name in ("ctr_sim", "ctr_vision"):  # pytest importlib-mode placeholders shadow the real packages
    if getattr(sys.modules.get(_name), "__file__", None) is None:
        sys.modules.pop(_name, None)

from ctr_sim.render import ImageDefects, MicroscopeRenderer, Scene  # noqa: E402
from ctr_vision.evaluate import load_robot, rotate_wire, wire_EI, wire_shape  # noqa: E402
from ctr_vision.segment import Calibration, GuideWireSegmenter  # noqa: E402

PX = 20e-6
ROBOT = load_robot()
EI = wire_EI(ROBOT)
R_I = ROBOT["angle_tube_radius"]


def frame(th1=0.3, rel=0.3, n=0.5, length=4e-3, tilt=np.radians(1.5), offset=40e-6, rotation=0.0,
          origin=(80.0, 380.0)):
    a = R_I * np.array([np.sin(th1), 1 - np.cos(th1)])
    start = a + offset * np.array([-np.sin(th1), np.cos(th1)])
    theta, x, y = wire_shape(length, EI, rel, n)
    pts, th = rotate_wire(theta, x, y, start, th1 - tilt)
    cal = Calibration(PX, origin, rotation)
    scene = Scene(wire_centerline=pts, angle_tube_angle=th1)
    return cal, scene, dict(exit=pts[0], tip=pts[-1], exit_angle=th[0], tip_angle=th[-1])


def errors(res, truth):
    return (np.degrees(res.tip_angle - truth["tip_angle"]), np.linalg.norm(res.tip - truth["tip"]) / PX,
            np.degrees(res.exit_angle - truth["exit_angle"]), np.linalg.norm(res.exit - truth["exit"]) / PX)


@pytest.mark.parametrize("rel", [0.45, 0.15, -0.2, -0.4])
def test_bending_both_ways(rel):
    cal, scene, truth = frame(rel=rel, th1=0.35 if rel > 0 else 0.15)
    res = GuideWireSegmenter(cal).segment(MicroscopeRenderer(cal, seed=2).render(scene))
    assert res.valid, res.reason
    tip_a, tip_p, exit_a, exit_p = errors(res, truth)
    # measured (default defects): |tip angle| < 0.15 deg, tip < 0.15 px, exit angle up to 1.1 deg (single
    # frames; the exit angle is the weak output), exit point < 0.5 px
    assert abs(tip_a) < 0.3 and tip_p < 0.5 and abs(exit_a) < 1.5 and exit_p < 1.0
    assert 0.0 < res.confidence <= 1.0
    # the centreline runs from A to B, in frame O
    assert np.allclose(res.centerline[0], res.exit) and np.allclose(res.centerline[-1], res.tip)


@pytest.mark.parametrize("rotation", [0.0, 0.7, -1.2, np.pi])
def test_rotated_calibration(rotation):
    # put O so that the wire stays in the picture for every rotation
    c, s = np.cos(rotation), np.sin(rotation)
    centre = np.array([4.5e-3, 1.5e-3])  # near the middle of the instruments in frame O
    uc = 320.0 - (centre[0] * c - centre[1] * s) / PX
    vc = 240.0 + (centre[0] * s + centre[1] * c) / PX
    cal, scene, truth = frame(rotation=rotation, origin=(uc, vc), length=3.5e-3)
    res = GuideWireSegmenter(cal).segment(MicroscopeRenderer(cal, seed=5).render(scene))
    assert res.valid, res.reason
    tip_a, tip_p, exit_a, exit_p = errors(res, truth)
    assert abs(tip_a) < 0.3 and tip_p < 0.5 and abs(exit_a) < 1.5 and exit_p < 1.0


def test_absent_wire_invalid():
    cal = Calibration(PX, (80.0, 380.0))
    img = MicroscopeRenderer(cal, seed=1).render(Scene(angle_tube_angle=0.3))
    res = GuideWireSegmenter(cal).segment(img)
    assert not res.valid and "wire" in res.reason and res.confidence == 0.0


def test_blank_image_invalid():
    cal = Calibration(PX, (80.0, 380.0))
    res = GuideWireSegmenter(cal).segment(np.full((480, 640), 200, np.uint8))
    assert not res.valid and res.reason


def test_wire_cut_by_border_invalid():
    # a long wire that leaves the picture at the right border
    cal, scene, _ = frame(th1=0.05, rel=0.05, n=0.0, length=12e-3, origin=(80.0, 300.0))
    res = GuideWireSegmenter(cal).segment(MicroscopeRenderer(cal, seed=1).render(scene))
    assert not res.valid and "border" in res.reason
    # and one that ends just inside the picture is valid
    cal, scene, _ = frame(th1=0.05, rel=0.05, n=0.0, length=9.5e-3, origin=(80.0, 300.0))
    res = GuideWireSegmenter(cal).segment(MicroscopeRenderer(cal, seed=1).render(scene))
    assert res.valid, res.reason


def test_wrong_input_raises():
    seg = GuideWireSegmenter(Calibration(PX, (80.0, 380.0)))
    with pytest.raises(ValueError, match="uint8"):
        seg.segment(np.zeros((480, 640), np.float32))
    with pytest.raises(ValueError, match="2-D"):
        seg.segment(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ValueError, match="numpy"):
        seg.segment([[0, 1], [2, 3]])
    with pytest.raises(ValueError, match="wire_diameter"):
        GuideWireSegmenter(Calibration(PX, (0.0, 0.0)), wire_diameter=np.nan)
