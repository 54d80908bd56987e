"""Segmenter accuracy under each image defect separately (rendered frames, truth from ctr_kinematics.beam).

Bounds are the measured worst case over the three poses below (seeded) with a margin of about 2x; the
measured figures are in the comments."""

import sys

import numpy as np
import pytest

[sys.modules.pop(m) for m in ("ctr_sim", "ctr_vision")  # drop pytest importlib-mode placeholder packages
 if m in sys.modules and getattr(sys.modules[m], "__file__", None) is None]

from ctr_sim.render import ImageDefects, MicroscopeRenderer, Scene, Stent  # noqa: E402
from ctr_sim.vision_eval import load_robot, rotate_wire, wire_EI, wire_shape  # noqa: E402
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
                    abs(np.degrees(res.exit_angle - truth["exit_angle"])),
                    np.linalg.norm(res.exit - truth["exit"]) / PX))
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


def _bar_profile(offs, centre, width, level, left, right, sigma):
    """Closed form of an opaque bar (grey ``level``, ``width`` [px] about ``centre``) hiding a background step
    (``left`` grey before it, ``right`` after), blurred by a Gaussian of ``sigma`` [px]: the erf of each edge."""
    from scipy.special import ndtr

    lo, hi = centre - 0.5 * width, centre + 0.5 * width
    return (left * ndtr((lo - offs) / sigma) + level * (ndtr((hi - offs) / sigma) - ndtr((lo - offs) / sigma))
            + right * ndtr((offs - hi) / sigma)).astype(np.float32)


def test_edge_pair_centre_of_an_opaque_bar_over_a_background_step():
    """_edge_pair_centres against the closed-form profile: the mid-point of the bar's two edges to 0.02 px for
    any background step hidden under it (measured 0.014 px at most: linear interpolation between samples 0.5 px
    apart on an edge of sigma 0.7 px), where the darkness centroid (the same profile against a flat
    background, as the grey closing makes it there) moves by tenths of a pixel."""
    from ctr_vision.segment import _edge_pair_centres

    offs = np.arange(-8.0, 8.001, 0.5)
    rng = np.random.default_rng(4)
    centres = rng.uniform(-1.5, 1.5, 40)
    rows = [_bar_profile(offs, c, 3.5, 30.0, *rng.permutation([210.0, rng.uniform(120.0, 200.0)]), 0.7)
            for c in centres]
    got, valid = _edge_pair_centres(np.array(rows), offs, 3.5)
    assert valid.all()
    np.testing.assert_allclose(got, centres, atol=0.02)
    # the centroid of 1 - I / 210 (flat background) over the same profiles is off by far more: the method matters
    dark = 1.0 - np.array(rows) / 210.0
    dark -= np.minimum(dark[:, :3].mean(axis=1), dark[:, -3:].mean(axis=1))[:, None]
    cen = (np.clip(dark, 0, None) * offs).sum(axis=1) / np.clip(dark, 0, None).sum(axis=1)
    assert np.max(np.abs(cen - centres)) > 0.2
    # a bar too wide for its side levels to fit in the profile (the stent) and a bar without contrast: invalid
    wide = _bar_profile(offs, 0.2, 10.0, 30.0, 210.0, 210.0, 0.7)
    faint = _bar_profile(offs, 0.2, 3.5, 200.0, 210.0, 210.0, 0.7)
    _, valid = _edge_pair_centres(np.array([wide, faint]), offs, 3.5)
    assert not valid.any()
    # any profile at all (noise, flat, a bar at the profile's end) gives finite numbers or invalid, never raises
    junk = np.vstack([rng.uniform(0, 255, (200, len(offs))), np.full((1, len(offs)), 90.0),
                      _bar_profile(offs, 7.5, 3.5, 30.0, 210.0, 210.0, 0.7)[None]]).astype(np.float32)
    got, valid = _edge_pair_centres(junk, offs, 3.5)
    assert got.shape == valid.shape == (len(junk),) and np.isfinite(got[valid]).all() and not valid[-2:].any()


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_wire_lying_along_the_tissue_edge(side):
    """The procedure's wire in the channel lies along the agar surface (ctr_sim.world): a straight wire with the
    tissue's edge through its centreline, tissue on either side.  The grey closing merges the wire with the
    tissue, so darkness centroids moved towards it (measured before the edge pairs: 0.17-0.23 px, tip angle
    errors up to 0.75 deg; with them 0.014 px and 0.053 deg at most); the wire's own edges do not depend on
    what lies under it."""
    from ctr_sim.render import Tissue

    errs, offsets = [], []
    for k, th in enumerate((0.15, 0.35, 0.5)):
        scene, truth = scene_truth(th, 0.0, 0.0, 3.0e-3)   # no load: straight from the exit
        pts = truth["pts"]
        t = pts[-1] - pts[0]
        scene.tissue = Tissue(tuple(pts[len(pts) // 3]), tuple(side * t / np.linalg.norm(t)))
        img = MicroscopeRenderer(CAL, defects=with_(noise_std=2.0, blur_sigma_px=0.7), seed=k).render(scene)
        res = GuideWireSegmenter(CAL).segment(img)
        assert res.valid, res.reason
        errs.append(np.degrees(res.tip_angle - truth["tip_angle"]))
        # lateral offset of the measured centreline from the true line, beyond the first third (on the edge)
        uv, a, b = CAL.to_pixel(res.centerline), CAL.to_pixel(pts[len(pts) // 3]), CAL.to_pixel(pts[-1])
        n = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
        along = (uv - a) @ (b - a) / np.linalg.norm(b - a) ** 2
        offsets.append(np.mean(((uv - a) @ n)[(along > 0.1) & (along < 0.9)]))
    print("tissue side", side, "tip angle errors [deg]", np.round(errs, 3), "mean offsets [px]", np.round(offsets, 3))
    assert np.max(np.abs(errs)) < 0.15
    assert np.max(np.abs(offsets)) < 0.08
