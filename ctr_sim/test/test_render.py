"""Tests of ctr_sim.render (and the shared Calibration): geometry against closed forms, repeatability."""

import sys

import cv2
import numpy as np
import pytest

# pytest's importlib mode registers a placeholder module "ctr_sim" for this file's folder (ctr_sim/test ->
# "ctr_sim.test.test_render") that shadows the real package; drop it so the real one is imported.
if getattr(sys.modules.get("ctr_sim"), "__file__", None) is None:
    sys.modules.pop("ctr_sim", None)

from ctr_sim.render import (ImageDefects, MicroscopeRenderer, Scene, Stent, Tissue, Vessel, arc_centerline,
                            thick_polyline_coverage)
from ctr_vision.segment import Calibration

PX = 20e-6


def circle_wire(a, theta0, radius, length, n=400):
    """Exact circular arc from a, initial tangent theta0, signed radius (>0 turns counter-clockwise)."""
    s = np.linspace(0.0, length, n)
    th = theta0 + s / radius
    x = a[0] + radius * (np.sin(th) - np.sin(theta0))
    y = a[1] - radius * (np.cos(th) - np.cos(theta0))
    return np.stack([x, y], axis=1)


# ---- calibration ------------------------------------------------------------------------------------------
def test_calibration_closed_form_and_round_trip():
    cal = Calibration(PX, (100.0, 200.0), np.pi / 2)
    # rotation 90 deg: x_O points up in the picture (v decreasing), y_O points left (u decreasing)
    np.testing.assert_allclose(cal.to_pixel([1e-3, 0.0]), [100.0, 150.0], atol=1e-9)
    np.testing.assert_allclose(cal.to_pixel([0.0, 1e-3]), [50.0, 200.0], atol=1e-9)
    rng = np.random.default_rng(1)
    for rot in rng.uniform(-np.pi, np.pi, 5):
        cal = Calibration(PX, tuple(rng.uniform(0, 600, 2)), rot)
        xy = rng.normal(0, 3e-3, (50, 2))
        np.testing.assert_allclose(cal.to_frame(cal.to_pixel(xy)), xy, atol=1e-15)
        th = rng.uniform(-3, 3, 20)
        d = cal.to_pixel(np.stack([np.cos(th), np.sin(th)], 1) * 1e-3) - cal.to_pixel([0.0, 0.0])
        np.testing.assert_allclose(cal.angle_to_pixel_direction(th), d / np.linalg.norm(d, axis=1)[:, None],
                                   atol=1e-12)
        np.testing.assert_allclose(np.exp(1j * cal.pixel_direction_to_angle(d)), np.exp(1j * th), atol=1e-12)


@pytest.mark.parametrize("kw", [dict(pixel_size=0.0), dict(pixel_size=np.nan), dict(origin_px=(1.0,)),
                                dict(origin_px=(np.nan, 1.0)), dict(rotation=np.inf)])
def test_calibration_rejects_bad_input(kw):
    args = dict(pixel_size=PX, origin_px=(0.0, 0.0), rotation=0.0)
    args.update(kw)
    with pytest.raises(ValueError):
        Calibration(**args)


# ---- thick-polyline coverage -------------------------------------------------------------------------------
def _brute_distance(points, q):
    """Distance [px] of every pixel centre q (M x 2) to the polyline ``points``: every chord tried."""
    a, d = points[:-1], np.diff(points, axis=0)
    rel = q[:, None, :] - a[None]
    t = np.clip(np.sum(rel * d, axis=-1) / np.sum(d * d, axis=-1), 0.0, 1.0)
    return np.min(np.linalg.norm(rel - t[..., None] * d, axis=-1), axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_coverage_is_exact_distance_ramp(seed):
    """Round ends: every pixel gets clip(0.5 - (distance to the nearest chord - r), 0, 1), the distance found
    by trying every chord; pixels left out have zero coverage."""
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.uniform(-12.0, 12.0, (12, 2)), axis=0) + [60.0, 50.0]
    radius = rng.uniform(0.7, 9.0)
    shape = (100, 120)
    r, c, a = thick_polyline_coverage(pts, radius, shape, flat_start=False, flat_end=False)
    full = np.zeros(shape)
    full[r, c] = a
    assert len(set(zip(r.tolist(), c.tolist()))) == r.size  # each pixel once
    vv, uu = np.mgrid[0:shape[0], 0:shape[1]]
    q = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(float)
    expect = np.clip(0.5 - (_brute_distance(pts, q) - radius), 0.0, 1.0).reshape(shape)
    np.testing.assert_allclose(full, expect, atol=1e-12)


def test_coverage_flat_ends_are_faces():
    """A straight horizontal bar with flat ends covers a rectangle: coverage 0.5 on the face columns, none
    beyond, and the area under the coverage is length x 2r."""
    pts = np.array([[20.0, 30.0], [50.0, 30.0], [80.0, 30.0]])
    r, c, a = thick_polyline_coverage(pts, 4.0, (60, 100))
    full = np.zeros((60, 100))
    full[r, c] = a
    assert full[30, 20] == pytest.approx(0.5) and full[30, 80] == pytest.approx(0.5)
    assert full[30, 19] == 0.0 and full[30, 81] == 0.0
    assert np.sum(full) == pytest.approx(60.0 * 8.0, rel=0.02)


def test_coverage_rejects_bad_input():
    with pytest.raises(ValueError, match="two distinct"):
        thick_polyline_coverage(np.array([[1.0, 1.0], [1.0, 1.0]]), 2.0, (10, 10))
    with pytest.raises(ValueError, match="finite"):
        thick_polyline_coverage(np.array([[1.0, 1.0], [np.nan, 1.0]]), 2.0, (10, 10))
    with pytest.raises(ValueError, match="radius"):
        thick_polyline_coverage(np.array([[1.0, 1.0], [5.0, 1.0]]), 0.0, (10, 10))
    with pytest.raises(ValueError, match="N x 2"):
        thick_polyline_coverage(np.zeros((3, 3)), 1.0, (10, 10))
    r, c, a = thick_polyline_coverage(np.array([[500.0, 500.0], [600.0, 500.0]]), 4.0, (60, 100))
    assert r.size == c.size == a.size == 0  # off the picture


# ---- geometry ---------------------------------------------------------------------------------------------
def column_centroids(img, us, v_guess, half=6):
    """Independent centreline measure: darkness-weighted centroid along v in each column u."""
    dark = 210.0 - img.astype(float)
    out = []
    for u, vg in zip(us, v_guess):
        v0 = int(round(vg))
        vs = np.arange(v0 - half, v0 + half + 1)
        wgt = dark[vs, u]
        out.append(np.sum(wgt * vs) / np.sum(wgt))
    return np.array(out)


@pytest.mark.parametrize("rotation", [0.0, 0.3, -0.5])
def test_wire_centreline_sub_pixel(rotation):
    cal = Calibration(PX, (80.0, 380.0), rotation)
    ren = MicroscopeRenderer(cal, defects=ImageDefects.none(), seed=0)
    a = arc_centerline(9.5493e-3, 0.3)[-1]
    wire = circle_wire(a, 0.28, 12e-3, 6e-3)
    img = ren.render(Scene(wire_centerline=wire, angle_tube_angle=0.3))
    uv = cal.to_pixel(wire)
    # columns well inside the free wire (away from the tube face and the tip face), slope < 45 deg
    s = np.linspace(0, 6e-3, len(wire))
    inner = uv[(s > 0.6e-3) & (s < 5.4e-3)]
    us = np.arange(int(np.ceil(inner[:, 0].min())), int(np.floor(inner[:, 0].max())))
    order = np.argsort(uv[:, 0])
    v_true = np.interp(us, uv[order, 0], uv[order, 1])
    v_meas = column_centroids(img, us, v_true)
    err = v_meas - v_true
    # Acceptance: within 1 px; measured max about 0.05 px (edge-ramp aliasing), asserted at 0.15 px.
    assert np.max(np.abs(err)) < 0.15, np.max(np.abs(err))


def test_wire_darkness_integral_equals_diameter():
    """Coverage is area-true: the integrated darkness across a straight wire is its diameter / cos(slope)."""
    cal = Calibration(PX, (80.0, 380.0), 0.0)
    ren = MicroscopeRenderer(cal, defects=ImageDefects.none(), seed=0)
    slope = np.radians(17.0)
    a = np.array([1e-3, 1e-3])
    wire = np.stack([a + s * np.array([np.cos(slope), np.sin(slope)]) for s in np.linspace(0, 6e-3, 50)])
    img = ren.render(Scene(wire_centerline=wire, angle_tube_angle=0.0, support_tube_diameter=0.9e-3,
                           support_tube_end=(0.0, 0.0)))
    trans = (img.astype(float) - 30.0) / (210.0 - 30.0)  # 1 background, 0 opaque
    uv = cal.to_pixel(wire)
    us = np.arange(int(uv[5, 0]), int(uv[-5, 0]))
    v_c = np.interp(us, uv[:, 0], uv[:, 1])
    widths = [np.sum(1.0 - trans[int(vc) - 8:int(vc) + 9, u]) for u, vc in zip(us, v_c)]
    expected = 70e-6 / PX / np.cos(slope)
    # rounding to uint8 (1/180 of the step per pixel) limits this to about 0.03 px
    assert abs(np.mean(widths) - expected) < 0.03
    assert np.max(np.abs(np.array(widths) - expected)) < 0.1


def test_tip_face_position():
    """Along a straight horizontal wire the darkness falls to half exactly at the flat tip face."""
    cal = Calibration(PX, (80.0, 380.0), 0.0)
    ren = MicroscopeRenderer(cal, defects=ImageDefects(noise_std=0, blur_sigma_px=1.5, illumination_gradient=0,
                                                       vignetting=0, stain_count=0), seed=0)
    tip_x = 7.0137e-3
    wire = np.array([[1e-3, 2e-3], [tip_x, 2e-3]])
    img = ren.render(Scene(wire_centerline=wire))
    v = int(round(cal.to_pixel([0, 2e-3])[1]))
    row = 210.0 - img[v, :].astype(float)
    plateau = np.median(row[300:380])
    u_tip = cal.to_pixel([tip_x, 2e-3])[0]
    us = np.arange(len(row))
    cross = us[(row < 0.5 * plateau) & (us > 300)][0]
    u_half = cross - 1 + (row[cross - 1] - 0.5 * plateau) / (row[cross - 1] - row[cross])
    assert abs(u_half - u_tip) < 0.1


# ---- repeatability ----------------------------------------------------------------------------------------
def make_scene():
    a = arc_centerline(9.5493e-3, 0.4)[-1]
    wire = circle_wire(a, 0.37, 15e-3, 5e-3)
    return Scene(wire_centerline=wire, angle_tube_angle=0.4, stent=Stent(1e-3, 2e-3),
                 tissue=Tissue((0.0, 6.5e-3), (1.0, 0.1)), vessel=Vessel((0.0, 7.5e-3), (1.0, 0.05), 1e-3))


def test_same_seed_byte_identical_and_noise_per_frame():
    cal = Calibration(PX, (80.0, 380.0), 0.2)
    scene = make_scene()
    r1 = MicroscopeRenderer(cal, seed=7)
    r2 = MicroscopeRenderer(cal, seed=7)
    f0, f1 = r1.render(scene), r1.render(scene)
    g0, g1 = r2.render(scene), r2.render(scene)
    assert f0.dtype == np.uint8 and f0.shape == (480, 640)
    assert np.array_equal(f0, g0) and np.array_equal(f1, g1)
    assert np.array_equal(r1.render(scene, frame=1), f1)
    assert not np.array_equal(f0, f1)  # noise differs frame to frame
    diff = f0.astype(float) - f1.astype(float)
    # frame-to-frame difference is pure noise: std sqrt(2) * noise_std (2 grey levels), zero mean
    assert abs(diff.std() - np.sqrt(2) * 2.0) < 0.2
    assert abs(diff.mean()) < 0.05
    r3 = MicroscopeRenderer(cal, seed=8)
    assert not np.array_equal(r3.render(scene, frame=0), f0)
    # noise drawn ahead (prepare_noise, as the camera does after each frame) gives the same image; noise drawn
    # for another frame is not used
    r4 = MicroscopeRenderer(cal, seed=7)
    r4.prepare_noise(1)
    assert np.array_equal(r4.render(scene, frame=1), f1)
    r4.prepare_noise(5)
    assert np.array_equal(r4.render(scene, frame=0), f0)


def full_frame_reference(ren, scene, noise):
    """The image formation of the module docstring over the whole frame, as one formula: the transmission
    blurred in full (BORDER_REPLICATE), times the gain, plus ``noise`` (H x W grey levels, None: none), rounded
    half up, clipped (also bench/bench_render.py's figure of the full-frame render)."""
    d = ren.defects
    img = ren.render_scene_transmission(scene)
    if d.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(d.blur_sigma_px), borderType=cv2.BORDER_REPLICATE)
    img = img * ren._gain
    if noise is not None:
        img += noise
    return np.clip(img + np.float32(0.5), 0.0, 255.0).astype(np.uint8)


def reference_frame(ren, scene, frame):
    """full_frame_reference with the renderer's noise of frame ``frame`` (when it has noise)."""
    return full_frame_reference(ren, scene, ren._noise_for(frame) if ren.defects.noise_std > 0 else None)


def border_scenes():
    """Scenes whose instruments reach the image's edges: the wire leaving through the top, the right and a
    corner, the tubes cut by the left edge, and one with nothing in view."""
    a = arc_centerline(9.5493e-3, 0.4)[-1]
    tissue, vessel = Tissue((0.0, 6.5e-3), (1.0, 0.1)), Vessel((0.0, 7.5e-3), (1.0, 0.05), 1e-3)
    up = Scene(wire_centerline=circle_wire(a, 1.2, 40e-3, 9e-3), angle_tube_angle=0.4, tissue=tissue, vessel=vessel)
    right = Scene(wire_centerline=circle_wire(a, 0.05, -60e-3, 12e-3), angle_tube_angle=0.4,
                  stent=Stent(10e-3, 11e-3), tissue=tissue)
    corner = Scene(wire_centerline=circle_wire(a, 0.55, 1e3, 16e-3), angle_tube_angle=0.4)
    away = Scene(support_tube_end=(-0.5, 0.0), angle_tube_angle=0.0, tissue=tissue, vessel=vessel)
    return [make_scene(), up, right, corner, away, Scene()]


@pytest.mark.parametrize("defects", [ImageDefects(), ImageDefects(noise_std=0.0), ImageDefects(blur_sigma_px=0.0),
                                     ImageDefects.none(), ImageDefects(blur_sigma_px=2.3, noise_std=5.0)],
                         ids=["default", "no_noise", "no_blur", "none", "wide_blur"])
@pytest.mark.parametrize("rotation", [0.0, 0.9])
def test_render_equals_the_full_frame_formula(defects, rotation):
    """render redraws only the instruments' bands; the image is the full-frame formula's, byte for byte
    (the windows do the same float32 arithmetic per pixel), on scenes that reach every edge, with and without
    blur and noise, noise drawn ahead or not, the background changing between frames."""
    cal = Calibration(PX, (80.0, 380.0), rotation)
    ren = MicroscopeRenderer(cal, defects=defects, seed=5)
    ref_ren = MicroscopeRenderer(cal, defects=defects, seed=5)
    for k, scene in enumerate(border_scenes() * 2):
        if k % 3 == 1:
            ren.prepare_noise(k)  # as the camera does after each frame, for the next one
        got = ren.render(scene, frame=k)
        ref = reference_frame(ref_ren, scene, k)
        diff = np.abs(got.astype(int) - ref.astype(int))
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 1e-4 * diff.size, (k, diff.max(), np.count_nonzero(diff))
        assert np.array_equal(got, ref), (k, np.count_nonzero(diff))


def test_render_small_frame_every_band_touches_an_edge():
    cal = Calibration(PX, (5.0, 30.0), 0.3)
    for defects in (ImageDefects(), ImageDefects(blur_sigma_px=3.0)):
        ren = MicroscopeRenderer(cal, width=40, height=36, defects=defects, seed=2)
        for k, scene in enumerate(border_scenes()):
            assert np.array_equal(ren.render(scene, frame=k), reference_frame(ren, scene, k))


def test_stains_static_across_frames():
    cal = Calibration(PX, (80.0, 380.0), 0.0)
    d = ImageDefects(noise_std=3.0, stain_count=4, stain_radius_px=(15.0, 25.0), stain_opacity=(0.3, 0.4))
    ren = MicroscopeRenderer(cal, defects=d, seed=3)
    scene = Scene()  # tubes only
    frames = np.stack([ren.render(scene).astype(float) for _ in range(16)])
    clean = MicroscopeRenderer(cal, defects=ImageDefects(**{**d.__dict__, "noise_std": 0.0}), seed=3)
    mean = frames.mean(axis=0)
    ref = clean.render(scene).astype(float)
    for su, sv, _sr, _so in ren.stains:
        iu, iv = int(round(su)), int(round(sv))
        if 2 <= iu < 638 and 2 <= iv < 478:
            # averaged noisy frames agree with the noise-free one at each stain (noise std / 4 ~ 0.75)
            assert abs(mean[iv - 2:iv + 3, iu - 2:iu + 3].mean() - ref[iv - 2:iv + 3, iu - 2:iu + 3].mean()) < 1.0
            # and the stain really is there: darker than it would be without stains
    nostain = MicroscopeRenderer(cal, defects=ImageDefects(**{**d.__dict__, "noise_std": 0.0, "stain_count": 0}),
                                 seed=3).render(scene).astype(float)
    assert np.sum(ref < nostain - 20) > 100
    assert ren.stains == MicroscopeRenderer(cal, defects=d, seed=3).stains
    assert ren.stains != MicroscopeRenderer(cal, defects=d, seed=4).stains


# ---- bad input --------------------------------------------------------------------------------------------
def test_bad_input():
    cal = Calibration(PX, (80.0, 380.0))
    ren = MicroscopeRenderer(cal)
    with pytest.raises(ValueError, match="wire_centerline"):
        ren.render(Scene(wire_centerline=np.array([[0.0, 0.0], [np.nan, 1e-3]])))
    with pytest.raises(ValueError, match="wire_centerline"):
        ren.render(Scene(wire_centerline=np.zeros((5, 3))))
    with pytest.raises(ValueError, match="stent"):
        ren.render(Scene(wire_centerline=np.array([[0.0, 0.0], [1e-3, 0.0]]), stent=Stent(0.5e-3, 2e-3)))
    with pytest.raises(ValueError, match="contrast"):
        MicroscopeRenderer(cal, defects=dict(contrast=0.0))
    with pytest.raises(ValueError, match="unknown defect"):
        MicroscopeRenderer(cal, defects=dict(nosie_std=1.0))
    with pytest.raises(ValueError, match="frame"):
        ren.render(Scene(), frame=-1)


# ---- lens distortion and motion blur ---------------------------------------------------------------------
def _darkness(ren, wire, frame=0):
    """Background minus image (float), a perfect microscope's picture of the wire alone."""
    return ren.background_level - ren.render(Scene(wire_centerline=wire), frame=frame).astype(float)


def test_lens_distortion_moves_the_wire_radially_by_k1_r_squared():
    """A straight wire off the image centre is seen where c + (p - c)(1 + k1 r^2) puts each of its points: its
    darkness-weighted row in every column, measured, against that closed form (r = |p - c| / half diagonal)."""
    cal = Calibration(PX, (0.0, 0.0), 0.0)
    k1 = -0.08
    ren = MicroscopeRenderer(cal, defects=dict(ImageDefects.none().__dict__, distortion_k1=k1), seed=0)
    v0 = 100.0                                           # the wire's row in the undistorted picture [px]
    wire = cal.to_frame(np.array([[-50.0, v0], [700.0, v0]]))
    dark = _darkness(ren, wire)
    cu, cv, half = 319.5, 239.5, 0.5 * np.hypot(640, 480)
    for u_seen in (60, 160, 320, 480, 580):
        col = dark[:, u_seen]
        rows = np.arange(len(col))
        near = np.abs(rows - v0) < 12
        v_seen = float(np.sum(rows[near] * col[near]) / np.sum(col[near]))
        # the undistorted point (u, v0) seen at column u_seen: solve u_seen = cu + (u - cu)(1 + k1 r^2)
        u = float(u_seen)
        for _ in range(50):
            r2 = ((u - cu) ** 2 + (v0 - cv) ** 2) / half**2
            u = cu + (u_seen - cu) / (1 + k1 * r2)
        r2 = ((u - cu) ** 2 + (v0 - cv) ** 2) / half**2
        assert v_seen == pytest.approx(cv + (v0 - cv) * (1 + k1 * r2), abs=0.05)
    plain = MicroscopeRenderer(cal, defects=ImageDefects.none(), seed=0)
    col = _darkness(plain, wire)[:, 60]
    assert np.sum(np.arange(len(col)) * col) / np.sum(col) == pytest.approx(v0, abs=0.01)   # no lens: unmoved


def test_motion_blur_spreads_a_moving_wire_over_the_exposure_and_keeps_its_darkness():
    """A wire moved 10 px across since the last frame, exposed over the last half of that motion: its darkness
    is spread over the positions 5-10 px along (centroid 7.5 px, the mean of the sampled positions) and its
    integral is the still wire's (the exposure averages the light, it does not add to it)."""
    cal = Calibration(PX, (0.0, 0.0), 0.0)
    ren = MicroscopeRenderer(cal, defects=dict(ImageDefects.none().__dict__, motion_blur=0.5), seed=0)
    wire_at = lambda v: cal.to_frame(np.array([[100.0, v], [500.0, v]]))  # noqa: E731
    still = _darkness(ren, wire_at(200.0), 0)
    again = _darkness(ren, wire_at(200.0), 1)
    np.testing.assert_array_equal(still, again)              # not moving: no blur
    moved = _darkness(ren, wire_at(210.0), 2)
    col_s, col_m = still[:, 300], moved[:, 300]
    rows = np.arange(len(col_s))
    assert np.sum(col_m) == pytest.approx(np.sum(col_s), rel=1e-3)
    centroid = np.sum(rows * col_m) / np.sum(col_m) - np.sum(rows * col_s) / np.sum(col_s)
    assert centroid == pytest.approx(7.5, abs=0.02)
    width = lambda c: np.count_nonzero(c > 0.5)  # noqa: E731
    assert width(col_m) > width(col_s) + 3


def test_lens_and_motion_blur_out_of_range_are_errors():
    for bad in (dict(distortion_k1=0.3), dict(distortion_k1=float("nan")), dict(motion_blur=1.0),
                dict(motion_blur=-0.1)):
        with pytest.raises(ValueError):
            ImageDefects(**bad).validate()
