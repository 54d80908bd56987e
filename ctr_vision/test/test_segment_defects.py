"""Segmenter accuracy under each image defect separately (rendered frames, truth from ctr_kinematics.beam).

Bounds are the measured worst case over the three poses below (seeded) with a margin of about 2x; the
measured figures are in the comments."""

import sys

import numpy as np
import pytest

[sys.modules.pop(m) for m in ("ctr_sim", "ctr_vision")  # drop pytest importlib-mode placeholder packages
 if m in sys.modules and getattr(sys.modules[m], "__file__", None) is None]

from ctr_sim.render import ImageDefects, MicroscopeRenderer, Scene, Stent, point_at_arc_length  # noqa: E402
from ctr_vision.evaluate import load_robot, rotate_wire, wire_EI, wire_shape  # noqa: E402
from ctr_vision.segment import Calibration, GuideWireSegmenter  # noqa: E402

PX = 20e-6
ROBOT = load_robot()
EI = wire_EI(ROBOT)
R_I = ROBOT["angle_tube_radius"]
CAL = Calibration(PX, (80.0, 380.0))
POSES = [(0.35, 0.35, 0.5, 4.5e-3), (0.2, -0.25, 1.0, 3.5e-3), (0.45, 0.15, -0.5, 5.5e-3)]


def scene_truth(th1, rel, n, length, stent=None):
    a = R_I * np.array([np.sin(th1), 1 - np.cos(th1)])
    theta, x, y = wire_shape(length, EI, rel, n)
    pts, th = rotate_wire(theta, x, y, a + 30e-6 * np.array([-np.sin(th1), np.cos(th1)]), th1 - 0.02)
    return Scene(wire_centerline=pts, angle_tube_angle=th1, stent=stent), dict(
        exit=pts[0], tip=pts[-1], exit_angle=th[0], tip_angle=th[-1], pts=pts)


def worst(defects, stent_at=None, stain_on_wire=False, seed=0):
    """Largest |errors| over POSES: (tip angle deg, tip px, exit angle deg, exit px)."""
    out = []
    for k, pose in enumerate(POSES):
        stent = Stent(stent_at, stent_at + 1e-3) if stent_at is not None else None
        scene, truth = scene_truth(*pose, stent=stent)
        d = defects
        if stain_on_wire:  # two strong stains centred on the wire, one mid-way, one near the tip
            cl = CAL.to_pixel(truth["pts"])
            s = np.linspace(0, 1, len(cl))
            p1, p2 = cl[np.searchsorted(s, 0.5)], cl[np.searchsorted(s, 0.85)]
            d = ImageDefects(**{**defects.__dict__, "stains": ((p1[0], p1[1], 18.0, 0.45), (p2[0], p2[1], 10.0, 0.4))})
        img = MicroscopeRenderer(CAL, defects=d, seed=seed + k).render(scene)
        res = GuideWireSegmenter(CAL).segment(img)
        assert res.valid, (pose, res.reason)
        out.append((abs(np.degrees(res.tip_angle - truth["tip_angle"])), np.linalg.norm(res.tip - truth["tip"]) / PX,
                    abs(np.degrees(res.exit_angle - truth["exit_angle"])), np.linalg.norm(res.exit - truth["exit"]) / PX))
    return np.max(np.array(out), axis=0)


CLEAN = ImageDefects.none()


def with_(**kw):
    return ImageDefects(**{**CLEAN.__dict__, **kw})


# (defects, bounds (tip angle deg, tip px, exit angle deg, exit px)); measured maxima in the comments
CASES = {  # measured maxima (tip angle deg, tip px, exit angle deg, exit px) over POSES:
    "none": (CLEAN, (0.06, 0.15, 0.15, 0.12)),                          # 0.026 0.058 0.060 0.047
    "noise_4": (with_(noise_std=4.0), (0.15, 0.15, 0.25, 0.1)),          # 0.064 0.071 0.104 0.038
    # 4x the default noise: single-frame exit angles are noise-dominated (one pose 3.9 deg; 2.2 deg with the
    # older 2-px-spaced centreline and mean baseline, which was worse on the default-defect evaluation)
    "noise_8": (with_(noise_std=8.0), (0.6, 0.3, 6.0, 1.0)),             # 0.289 0.132 3.945 0.574
    "blur_1.5": (with_(blur_sigma_px=1.5), (0.1, 0.15, 0.3, 0.1)),      # 0.040 0.067 0.131 0.045
    "illumination": (with_(illumination_gradient=0.4, vignetting=0.4), (0.06, 0.15, 0.15, 0.1)),  # .024 .056 .066 .046
    "low_contrast_0.4": (with_(contrast=0.4, noise_std=2.0), (0.2, 0.2, 0.3, 0.12)),  # 0.088 0.093 0.148 0.060
}


@pytest.mark.parametrize("name", list(CASES))
def test_defect(name):
    defects, bounds = CASES[name]
    err = worst(defects)
    print(name, np.round(err, 3))
    assert np.all(err < np.array(bounds)), (name, err, bounds)


def test_stains_over_the_wire():
    err = worst(with_(noise_std=2.0), stain_on_wire=True)
    print("stains", np.round(err, 3))
    assert np.all(err < np.array((0.1, 0.2, 0.1, 0.08))), err  # measured 0.050 0.097 0.041 0.038


@pytest.mark.parametrize("stent_at", [0.0, 1.2e-3, 2.4e-3])
def test_stent_over_the_wire(stent_at):
    err = worst(with_(noise_std=2.0, blur_sigma_px=0.7), stent_at=stent_at)
    print("stent", stent_at, np.round(err, 3))
    assert np.all(err < np.array((0.1, 0.2, 0.35, 0.1))), err  # measured max 0.049 0.086 0.178 0.054
