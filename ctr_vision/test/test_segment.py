"""Tests of ctr_vision.segment on rendered frames whose truth comes from ctr_kinematics.beam (exact Howell
cantilever) placed at the angle tube's tip; errors are measured against that truth, not the code itself."""

import sys

import numpy as np
import pytest

for _name in ("ctr_sim", "ctr_vision"):  # pytest importlib-mode placeholders shadow the real packages
    if getattr(sys.modules.get(_name), "__file__", None) is None:
        sys.modules.pop(_name, None)

from ctr_sim.render import MicroscopeRenderer, Scene  # noqa: E402
from ctr_sim.vision_eval import load_robot, rotate_wire, wire_EI, wire_shape  # noqa: E402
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


@pytest.mark.parametrize("rel,n,length", [(0.0, 0.0, 3e-3), (0.5, 0.0, 1.0e-3), (-0.5, 1.5, 0.9e-3),
                                          (0.4, -0.8, 5e-3), (0.3, 1.0, 2e-3)])
def test_elastica_fit_recovers_beam_shapes(rel, n, length):
    # noise-free points of the exact Howell cantilever (ctr_kinematics.beam, an independent closed form),
    # placed in the picture at an exit angle of 0.3 rad, A on a face line tilted 2 deg from square
    from ctr_vision.segment import _elastica_fit
    theta, x, y = wire_shape(length, EI, rel, n, points=2000)
    th0 = -0.3  # pixel-frame angle (v down)
    c, s = np.cos(th0), np.sin(th0)
    a_px = np.array([100.0, 200.0])
    pts = a_px + np.stack([c * x - s * y, s * x + c * y], axis=1) / PX
    arc = np.linspace(0.0, length / PX, len(pts))
    keep = (arc >= 3.0) & (arc <= arc[-1] - 3.0)
    obs = pts[keep][::int(1.0 / (arc[1] - arc[0]))]  # ~1 px spacing, as the segmenter gives
    face_dir = np.array([-np.sin(th0 + 0.035), np.cos(th0 + 0.035)])
    fit = _elastica_fit(obs, a_px + 0.7 * face_dir, face_dir, th0 + 0.05, pts[-1])
    assert fit is not None
    a_fit, th_a, th_b, _, rms = fit
    # measured: rms <= 1e-4 px, |A| <= 2e-4 px, exit <= 0.054 deg (0.9 mm, -0.5 rad, n 1.5: the trapezoid
    # integration of the moment arms on the ~1 px grid), tip <= 0.001 deg
    assert rms < 1e-3                                             # px
    assert np.linalg.norm(a_fit - a_px) < 2e-3                    # px
    assert abs(th_a - th0) < np.radians(0.1)
    assert abs(th_b - (th0 + theta[-1])) < np.radians(0.01)       # pixel frame: same rotation sense as x, y
    if rel == 0.0:
        assert abs(th_b - th_a) < 1e-6                            # zero load: a straight wire


def test_elastica_fit_refuses_bad_input():
    # the compiled fit (src/wire_fit.cpp): wrong shapes are a clear error, non-finite points no result
    from ctr_vision.segment import _elastica_fit
    obs = np.stack([np.linspace(10.0, 60.0, 20), np.full(20, 5.0)], axis=1)
    face, tip = np.array([0.0, 1.0]), np.array([70.0, 5.0])
    # a straight wire: A where the line meets the face, both angles 0; with the axial load free the normal
    # equations are singular (no moment arm across the chord), which is no result rather than a guess
    a, th_a, th_b, _, rms = _elastica_fit(obs, np.array([5.0, 5.0]), face, 0.0, tip, axial=False)
    assert np.allclose(a, [5.0, 5.0], atol=1e-9) and abs(th_a) < 1e-12 and abs(th_b) < 1e-12 and rms < 1e-9
    assert _elastica_fit(obs, np.array([5.0, 5.0]), face, 0.0, tip) is None
    with pytest.raises(ValueError, match="K x 2"):
        _elastica_fit(obs.T, np.array([5.0, 5.0]), face, 0.0, tip)
    with pytest.raises(ValueError, match="tip"):
        _elastica_fit(obs, np.array([5.0, 5.0]), face, 0.0, np.array([1.0, 2.0, 3.0]))
    bad = obs.copy()
    bad[7, 1] = np.nan
    assert _elastica_fit(bad, np.array([5.0, 5.0]), face, 0.0, tip) is None
    assert _elastica_fit(obs[:3], np.array([5.0, 5.0]), face, 0.0, tip) is None   # fewer than 4 points
