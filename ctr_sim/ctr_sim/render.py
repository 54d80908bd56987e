"""Side-view microscope image renderer with ground truth geometry (pure numpy/OpenCV, no rclpy).

The camera is fixed to the world and looks at the x-y plane of frame O (docs/architecture.md "Robot model"); the
mapping between frame O [m] and pixels is a :class:`ctr_vision.segment.Calibration` (one definition, shared
with the segmenter).  Instruments are dark on a bright background (a shadowgraph, like seed 000 Figs. 17
and 19); tissue is a slightly darker, textured half-plane; a vessel channel is a further darker band.

Geometry is rendered with sub-pixel accuracy: every shape is a thick polyline (or half-plane / band) whose
*signed distance* d [px] from each pixel centre is computed analytically (exact distance to the segments,
flat end caps), and its coverage is ``clip(0.5 - d, 0, 1)`` (a 1-px linear edge ramp, the exact box-filter
coverage of a straight edge that is axis-aligned, and symmetric about the edge for every orientation, so the
rendered centreline is unbiased).  Nothing is drawn with integer ``cv2.line``.

Image formation, per pixel (u, v), all in grey levels (0..255):

    scene = T_bg(u, v) * (1 - a) + t_inst * a          (a = union coverage of tubes, wire, stent)
    T_bg  = 1 - a_tissue * (1 - t_tissue * (1 + texture)) , times (1 - a_vessel * (1 - t_vessel)) in tissue
    I     = level * illumination(u, v) * stains(u, v) * GaussianBlur(scene, blur_sigma_px) + noise

with ``t_inst = 1 - contrast * (1 - instrument_level / background_level)``.  Illumination (a linear gradient
plus radial vignetting), the stains (soft dark discs on the lens) and the tissue texture are drawn once per
renderer from its seed, so they are static across frames (as seed 000 Sec. 6.1 uses the lens stains as fixed
references).  The noise of frame k comes from ``numpy.random.default_rng([seed, k])``: the same seed, scene
and frame index always give a byte-identical image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import cv2
import numpy as np

from ctr_vision.segment import Calibration
from ctr_sim import _raster

__all__ = [
    "Calibration",
    "ImageDefects",
    "MicroscopeRenderer",
    "Scene",
    "Stent",
    "Tissue",
    "Vessel",
    "arc_centerline",
    "polyline_arc_length",
    "point_at_arc_length",
]

BAND_ROWS = 32  # [px] height of the bands render redraws per frame (fewer, larger windows: less per-call overhead)
MOTION_SAMPLES = 5  # positions averaged over the exposure of a moving instrument (ImageDefects.motion_blur)
DISTORTION_STEP_PX = 4.0  # [px] a polyline is resampled at least this finely before the lens distorts it


# --------------------------------------------------------------------------------------------------------
# scene description (frame O, metres)
# --------------------------------------------------------------------------------------------------------
@dataclass
class Stent:
    """Stent tube riding on the wire: from arc length ``start`` to ``end`` [m] measured from the wire's first
    centreline point (A), outer diameter [m] (seed 000 Sec. 6.2 mock-up: 0.2 mm OD, 1 mm long)."""

    start: float
    end: float
    outer_diameter: float = 0.2e-3


@dataclass
class Tissue:
    """Tissue half-plane: boundary line through ``point`` [m, frame O] along ``direction``; the tissue lies on
    the LEFT of ``direction`` (its +90 deg counter-clockwise normal, in frame O)."""

    point: tuple
    direction: tuple


@dataclass
class Vessel:
    """Vessel channel inside the tissue: a band of ``diameter`` [m] centred on the line through ``point``
    along ``direction`` (x_T, frame O)."""

    point: tuple
    direction: tuple
    diameter: float = 1.0e-3


@dataclass
class Scene:
    """What the microscope sees, in frame O [m].

    support tube : straight, ends at ``support_tube_end`` pointing along ``support_tube_direction`` and comes
                   from beyond the image border (it is drawn 1 m long).
    angle tube   : either ``angle_tube_centerline`` (N x 2, from O to A) or the circular arc of radius
                   ``angle_tube_radius`` r_I turned by ``angle_tube_angle`` theta_L1 [rad] >= 0,
                   A = r_I (sin th1, 1 - cos th1) (docs/architecture.md).  Flat end face at A.
    wire         : ``wire_centerline`` N x 2 from its exit point to its tip B (None: no wire).  It is drawn
                   with a flat tip face at B and continued 0.2 mm backwards into the tube along its first
                   chord (hidden by the tube) so it leaves the end face without a gap.
    """

    wire_centerline: np.ndarray | None = None
    wire_diameter: float = 70e-6
    angle_tube_angle: float = 0.0
    angle_tube_radius: float = 9.5493e-3
    angle_tube_centerline: np.ndarray | None = None
    angle_tube_diameter: float = 0.55e-3
    support_tube_end: tuple = (0.0, 0.0)
    support_tube_direction: tuple = (1.0, 0.0)
    support_tube_diameter: float = 0.9e-3
    stent: Stent | None = None
    tissue: Tissue | None = None
    vessel: Vessel | None = None


@dataclass
class ImageDefects:
    """Image defects (all optional; zero disables).

    noise_std             Gaussian sensor noise [grey levels], new every frame.
    blur_sigma_px         defocus, Gaussian sigma [px].
    illumination_gradient peak-to-peak fractional change of illumination across the image diagonal (0..1).
    illumination_angle    direction of the gradient in the picture [rad]; None: drawn from the seed.
    vignetting            fractional darkening at the image corners (0..1), quadratic in radius.
    stain_count           number of seeded lens stains (static per renderer).
    stain_radius_px       (min, max) stain radius [px].
    stain_opacity         (min, max) stain opacity (0..1, fraction of light removed at the centre).
    stains                explicit extra stains ((u, v, radius_px, opacity), ...).
    contrast              instrument contrast multiplier (1 nominal, 0 invisible, (0, 1]).
    distortion_k1         radial lens distortion: a point at normalised radius r (its distance from the image
                          centre over half the image diagonal) is seen at r (1 + k1 r^2); < 0 barrel, > 0
                          pincushion, |k1| < 0.2.  The calibration (and so vision) knows nothing of it.
    motion_blur           the exposure as a fraction [0, 1) of the time between two frames: an instrument that
                          moved since the previous frame is drawn as the mean of MOTION_SAMPLES positions over
                          the last ``motion_blur`` of that motion (frames rendered in sequence).
    """

    noise_std: float = 2.0
    blur_sigma_px: float = 0.7
    illumination_gradient: float = 0.15
    illumination_angle: float | None = None
    vignetting: float = 0.2
    stain_count: int = 3
    stain_radius_px: tuple = (6.0, 20.0)
    stain_opacity: tuple = (0.1, 0.35)
    stains: tuple = ()
    contrast: float = 1.0
    distortion_k1: float = 0.0
    motion_blur: float = 0.0

    def validate(self) -> "ImageDefects":
        for name in ("noise_std", "blur_sigma_px", "illumination_gradient", "vignetting"):
            val = float(getattr(self, name))
            if not np.isfinite(val) or val < 0:
                raise ValueError(f"defects.{name} must be finite and >= 0, got {val!r}")
        for name in ("illumination_gradient", "vignetting"):
            if float(getattr(self, name)) >= 1.0:
                raise ValueError(f"defects.{name} must be < 1, got {getattr(self, name)!r}")
        if not (0.0 < float(self.contrast) <= 1.0):
            raise ValueError(f"defects.contrast must be in (0, 1], got {self.contrast!r}")
        if int(self.stain_count) < 0:
            raise ValueError(f"defects.stain_count must be >= 0, got {self.stain_count!r}")
        rr = np.asarray(self.stain_radius_px, float)
        oo = np.asarray(self.stain_opacity, float)
        if rr.shape != (2,) or not np.all(np.isfinite(rr)) or rr[0] <= 0 or rr[1] < rr[0]:
            raise ValueError(f"defects.stain_radius_px must be (min, max) with 0 < min <= max, got {rr}")
        if oo.shape != (2,) or not np.all(np.isfinite(oo)) or oo[0] < 0 or oo[1] > 1 or oo[1] < oo[0]:
            raise ValueError(f"defects.stain_opacity must be (min, max) within [0, 1], got {oo}")
        for st in self.stains:
            st = np.asarray(st, float)
            if st.shape != (4,) or not np.all(np.isfinite(st)) or st[2] <= 0 or not 0 <= st[3] <= 1:
                raise ValueError(f"defects.stains entries must be (u, v, radius_px > 0, opacity in [0,1]), got {st}")
        if self.illumination_angle is not None and not np.isfinite(float(self.illumination_angle)):
            raise ValueError("defects.illumination_angle must be finite or None")
        if not (np.isfinite(float(self.distortion_k1)) and abs(float(self.distortion_k1)) < 0.2):
            raise ValueError(f"defects.distortion_k1 must be finite with |k1| < 0.2, got {self.distortion_k1!r}")
        if not (np.isfinite(float(self.motion_blur)) and 0.0 <= float(self.motion_blur) < 1.0):
            raise ValueError(f"defects.motion_blur must be in [0, 1), got {self.motion_blur!r}")
        return self

    @classmethod
    def none(cls) -> "ImageDefects":
        """A perfect microscope: no noise, blur, illumination change, vignetting or stains."""
        return cls(noise_std=0.0, blur_sigma_px=0.0, illumination_gradient=0.0, vignetting=0.0, stain_count=0)

    @classmethod
    def from_dict(cls, d: dict | None) -> "ImageDefects":
        if d is None:
            return cls()
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown defect field(s) {sorted(unknown)}; known: {sorted(names)}")
        return cls(**d)


# --------------------------------------------------------------------------------------------------------
# polyline helpers (frame O or pixels, any units)
# --------------------------------------------------------------------------------------------------------
def arc_centerline(radius: float, angle: float, n: int = 64) -> np.ndarray:
    """Centreline (n x 2) [m, frame O] of the angle tube: circle of radius r_I [m] leaving O along +x_O and
    bending towards +y_O, turned through ``angle`` = theta_L1 [rad]: p(phi) = r_I (sin phi, 1 - cos phi),
    phi in [0, theta_L1] (docs/architecture.md "Robot model")."""
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"angle tube radius must be finite and > 0 [m], got {radius!r}")
    if not (np.isfinite(angle) and 0.0 <= angle <= np.pi):
        raise ValueError(f"angle tube angle theta_L1 must be in [0, pi] rad, got {angle!r}")
    phi = np.linspace(0.0, angle, max(int(n), 2))
    return radius * np.stack([np.sin(phi), 1.0 - np.cos(phi)], axis=1)


def polyline_arc_length(points: np.ndarray) -> np.ndarray:
    """Cumulative chord length (N,) of an N x 2 polyline, starting at 0 (units of the points)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def point_at_arc_length(points: np.ndarray, s) -> np.ndarray:
    """Points (..., 2) on a polyline at chord arc lengths ``s`` (linear interpolation, clipped to the ends)."""
    cum = polyline_arc_length(points)
    s = np.asarray(s, float)
    return np.stack([np.interp(s, cum, points[:, 0]), np.interp(s, cum, points[:, 1])], axis=-1)


def _sub_polyline(points: np.ndarray, s0: float, s1: float) -> np.ndarray:
    cum = polyline_arc_length(points)
    inner = points[(cum > s0) & (cum < s1)]
    return np.vstack([point_at_arc_length(points, s0), inner, point_at_arc_length(points, s1)])


def _clip_segment(p0, p1, lo, hi):
    """Clip the segment p0-p1 to the box lo..hi (Liang-Barsky); None when it misses the box."""
    d = p1 - p0
    t0, t1 = 0.0, 1.0
    for k in range(2):
        for pk, qk in ((-d[k], p0[k] - lo[k]), (d[k], hi[k] - p0[k])):
            if pk == 0:
                if qk < 0:
                    return None
                continue
            t = qk / pk
            if pk < 0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
    if t0 > t1:
        return None
    return np.stack([p0 + t0 * d, p0 + t1 * d])


def thick_polyline_coverage(points_px: np.ndarray, radius_px: float, shape: tuple, flat_start=True,
                            flat_end=True):
    """Anti-aliased coverage of a thick polyline (compiled: ctr_sim/src/raster.cpp).

    points_px : N x 2 (u, v) [px] centreline, pixel (row r, column c) centred at (u, v) = (c, r);
    radius_px : half thickness [px]; shape : (H, W).
    Returns (rows, cols, alpha): the pixels the shape touches, each once, and their coverage
    clip(0.5 - d, 0, 1), where d is the exact signed distance [px] of the pixel centre to the thick polyline
    (distance to the nearest chord minus the radius; at an end asked to be flat, a face perpendicular to the
    end chord instead of the round cap).  The coverage is area-true to first order: across a straight edge the
    ramp integrates to the covered area.  ValueError on a non-finite or malformed polyline, fewer than two
    distinct points, or a radius that is not finite and > 0.
    """
    pts = np.asarray(points_px, float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be N x 2 (u, v) [px], got shape {pts.shape}")
    h, w = (int(x) for x in shape)
    return _raster.thick_polyline_coverage(pts, float(radius_px), h, w, bool(flat_start), bool(flat_end))


# --------------------------------------------------------------------------------------------------------
# the renderer
# --------------------------------------------------------------------------------------------------------
class MicroscopeRenderer:
    """Render mono8 microscope frames of a :class:`Scene`.

    Parameters
    ----------
    calibration : Calibration   frame O [m] <-> pixels (see ctr_vision.segment).
    width, height : int         image size [px] (default 640 x 480 at 20 um/px, a 12.8 x 9.6 mm field).
    defects : ImageDefects | dict | None   image defects (None: ImageDefects() defaults).
    seed : int                  seeds the static stains / illumination / texture and the per-frame noise.
    background_level, instrument_level : grey levels of the bright field and of an opaque instrument at
                                contrast 1 (before illumination and stains).
    tissue_transmission, vessel_transmission, tissue_texture : relative darkness of tissue and vessel, and
                                the tissue texture's relative standard deviation.
    """

    def __init__(self, calibration: Calibration, width: int = 640, height: int = 480, defects=None,
                 seed: int = 0, background_level: float = 210.0, instrument_level: float = 30.0,
                 tissue_transmission: float = 0.86, vessel_transmission: float = 0.88,
                 tissue_texture: float = 0.025):
        if not isinstance(calibration, Calibration):
            raise ValueError("calibration must be a ctr_vision.segment.Calibration")
        width, height = int(width), int(height)
        if width < 16 or height < 16:
            raise ValueError(f"image size must be at least 16 x 16 px, got {width} x {height}")
        if not (0 < instrument_level < background_level <= 255):
            raise ValueError("need 0 < instrument_level < background_level <= 255 [grey levels]")
        for name, val in (("tissue_transmission", tissue_transmission), ("vessel_transmission", vessel_transmission)):
            if not (0 < val <= 1):
                raise ValueError(f"{name} must be in (0, 1], got {val!r}")
        if not (0 <= tissue_texture < 0.5):
            raise ValueError(f"tissue_texture must be in [0, 0.5), got {tissue_texture!r}")
        if isinstance(defects, dict) or defects is None:
            defects = ImageDefects.from_dict(defects)
        self.defects = defects.validate()
        self.calibration = calibration
        self.width, self.height = width, height
        self.seed = int(seed)
        self.background_level = float(background_level)
        self.instrument_level = float(instrument_level)
        self.tissue_transmission = float(tissue_transmission)
        self.vessel_transmission = float(vessel_transmission)
        self.tissue_texture = float(tissue_texture)
        self.frame_index = 0
        self._ahead = None   # (frame, background, noise, base image) made ahead by prepare_noise
        self._lit_of = self._lit = None   # the background the lit image was made of, and that image
        self._clean_of = self._clean = None   # the same for the noise-free mono8 image without instruments
        self._shape_cache = []   # per instrument shape of the last frame: (its pixel geometry, its coverage)
        self._prev_pts = []   # per instrument shape of the last frame: its pixel points (motion blur)
        self._build_static()

    # static, seeded fields ------------------------------------------------------------------------------
    def _build_static(self):
        h, w = self.height, self.width
        rng = np.random.default_rng([self.seed, 0])
        d = self.defects
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
        self._uu, self._vv = uu, vv
        ang = float(d.illumination_angle) if d.illumination_angle is not None else rng.uniform(0, 2 * np.pi)
        cu, cv_ = (w - 1) / 2.0, (h - 1) / 2.0
        half_diag = 0.5 * np.hypot(w, h)
        ramp = ((uu - cu) * np.cos(ang) - (vv - cv_) * np.sin(ang)) / half_diag  # -1..1 along the diagonal
        illum = 1.0 + 0.5 * d.illumination_gradient * ramp
        illum *= 1.0 - d.vignetting * (((uu - cu) ** 2 + (vv - cv_) ** 2) / half_diag**2)
        # Lens stains: soft dark discs, transmission 1 - opacity * profile.
        stains = []
        for _ in range(int(d.stain_count)):
            stains.append((rng.uniform(0, w - 1), rng.uniform(0, h - 1), rng.uniform(*d.stain_radius_px),
                           rng.uniform(*d.stain_opacity)))
        stains.extend(tuple(map(float, s)) for s in d.stains)
        self.stains = tuple(stains)
        trans = np.ones((h, w), np.float32)
        for su, sv, sr, so in self.stains:
            rad = np.hypot(uu - su, vv - sv)
            edge = 0.25 * sr + 1.0
            trans *= 1.0 - so * 0.5 * (1.0 - np.tanh((rad - sr) / edge))
        self._gain = (self.background_level * illum * trans).astype(np.float32)
        # Tissue texture: smooth, zero mean, unit standard deviation, static.
        tex = rng.standard_normal((h, w)).astype(np.float32)
        tex = cv2.GaussianBlur(tex, (0, 0), 3.0)
        self._texture = (tex / max(float(tex.std()), 1e-12)).astype(np.float32)
        contrast = float(d.contrast)
        self._t_inst = 1.0 - contrast * (1.0 - self.instrument_level / self.background_level)
        self._lens_centre, self._lens_radius = np.array([cu, cv_]), float(half_diag)
        self._undistort = None
        k1 = float(d.distortion_k1)
        if k1:  # for each seen pixel, where it is in the undistorted picture: r_u (1 + k1 r_u^2) = r_d
            r2_d = ((uu - cu) ** 2 + (vv - cv_) ** 2) / half_diag**2
            scale = np.ones_like(r2_d)
            for _ in range(8):   # fixed point s = 1 / (1 + k1 r_d^2 s^2); |k1| < 0.2 contracts
                scale = 1.0 / (1.0 + k1 * r2_d * scale * scale)
            self._undistort = ((cu + (uu - cu) * scale).astype(np.float32),
                               (cv_ + (vv - cv_) * scale).astype(np.float32))

    def lens(self, pts_px: np.ndarray) -> np.ndarray:
        """Where the lens shows pixel points (N, 2) [px] of the undistorted picture (ImageDefects.distortion_k1):
        c + (p - c)(1 + k1 r^2), r = |p - c| / half the image diagonal; the polyline resampled to
        DISTORTION_STEP_PX first, so that its chords bend with the lens.  The identity when k1 = 0."""
        k1 = float(self.defects.distortion_k1)
        if not k1:
            return pts_px
        pts = _resample(np.asarray(pts_px, float), DISTORTION_STEP_PX)
        d = pts - self._lens_centre
        r2 = np.sum(d * d, axis=1, keepdims=True) / self._lens_radius**2
        return self._lens_centre + d * (1.0 + k1 * r2)

    # geometry --------------------------------------------------------------------------------------------
    def _signed_line_distance_px(self, point, direction):
        """Signed distance [px] of every pixel centre from a frame-O line, > 0 on its left (frame O)."""
        cal = self.calibration
        p = cal.to_pixel(np.asarray(point, float))
        dvec = np.asarray(direction, float)
        if dvec.shape != (2,) or not np.all(np.isfinite(dvec)) or np.linalg.norm(dvec) == 0:
            raise ValueError(f"line direction must be a finite non-zero 2-vector, got {direction!r}")
        th = np.arctan2(dvec[1], dvec[0])
        t = cal.angle_to_pixel_direction(th)  # unit (du, dv)
        # Left in frame O is +90 deg counter-clockwise as seen: pixel normal (t_v, -t_u) rotated, i.e.
        # n = angle_to_pixel_direction(th + pi/2) = (-sin(th+r), -cos(th+r)) = (t[1], -t[0]).
        n = np.array([t[1], -t[0]], np.float32)
        return (self._uu - np.float32(p[0])) * n[0] + (self._vv - np.float32(p[1])) * n[1]

    def _instrument_coverage(self, scene: Scene) -> tuple[np.ndarray, list]:
        """(alpha, touched): the union coverage (H x W float32) of the tubes, wire and stent, and per shape the
        extent of its pixels (alpha > 0) row by row: (rows, first column, last column) [px]."""
        cal = self.calibration
        shape = (self.height, self.width)
        alpha = np.zeros(shape, np.float32)
        alpha_flat = alpha.reshape(-1)   # a view
        touched, keys = [], []

        blur = float(self.defects.motion_blur)
        seen = []

        def add(points_m, diameter, flat_start=True, flat_end=True):
            if not (np.isfinite(diameter) and diameter > 0):
                raise ValueError(f"instrument diameter must be finite and > 0 [m], got {diameter!r}")
            pts, radius = self.lens(cal.to_pixel(points_m)), 0.5 * diameter / cal.pixel_size
            slot = len(keys)
            prev = self._prev_pts[slot] if slot < len(self._prev_pts) else None
            seen.append(pts)
            moving = blur > 0 and prev is not None and prev.shape == pts.shape and not np.array_equal(prev, pts)
            # the same shape as in the last frame (a tube while only the wire moves): its last coverage
            key = (pts.shape, pts.tobytes(), radius, flat_start, flat_end, prev.tobytes() if moving else None)
            keys.append(key)
            if not (slot < len(self._shape_cache) and self._shape_cache[slot][0] == key):
                if moving:
                    r, c, a = _exposure_coverage(prev, pts, blur, radius, shape, flat_start, flat_end)
                else:
                    r, c, a = thick_polyline_coverage(pts, radius, shape, flat_start, flat_end)
                del self._shape_cache[slot:]
                self._shape_cache.append((key, (r * shape[1] + c, a.astype(np.float32), _row_extents(r, c, shape))))
            flat, a, extents = self._shape_cache[slot][1]
            if flat.size:  # the pixels are unique within one shape; the first shape is drawn on zeros
                alpha_flat[flat] = np.maximum(alpha_flat[flat], a) if touched else a
                touched.append(extents)

        # support tube (from far outside the picture to its end face at O)
        end = _finite_vec(scene.support_tube_end, "scene.support_tube_end")
        sdir = _finite_vec(scene.support_tube_direction, "scene.support_tube_direction")
        sdir = sdir / np.linalg.norm(sdir)
        seg_px = cal.to_pixel(np.stack([end - 1.0 * sdir, end]))
        pad = 0.5 * scene.support_tube_diameter / cal.pixel_size + 4.0
        seg_px = _clip_segment(seg_px[0], seg_px[1], np.array([-pad, -pad]),
                               np.array([self.width - 1 + pad, self.height - 1 + pad]))
        if seg_px is not None and np.linalg.norm(seg_px[1] - seg_px[0]) > 1e-6:
            # the far end is clipped outside the picture (its face is never seen); the end face at O is kept
            add(cal.to_frame(seg_px), scene.support_tube_diameter)
        # angle tube
        tube = self.angle_tube_centerline(scene)
        if tube is not None:
            add(tube, scene.angle_tube_diameter)
        # wire (+ stent)
        if scene.wire_centerline is not None:
            wire = _wire_array(scene.wire_centerline)
            t0 = wire[1] - wire[0]
            t0 = t0 / np.linalg.norm(t0)
            add(np.vstack([wire[0] - 0.2e-3 * t0, wire]), scene.wire_diameter)
            if scene.stent is not None:
                st = scene.stent
                length = polyline_arc_length(wire)[-1]
                if not (np.isfinite(st.start) and np.isfinite(st.end) and 0 <= st.start < st.end <= length):
                    raise ValueError(f"stent start/end must satisfy 0 <= start < end <= wire length "
                                     f"({length:.6g} m), got {st.start!r}, {st.end!r}")
                add(_sub_polyline(wire, st.start, st.end), st.outer_diameter)
        elif scene.stent is not None:
            raise ValueError("scene.stent needs scene.wire_centerline")
        self._prev_pts = seen
        return alpha, touched

    @staticmethod
    def angle_tube_centerline(scene: Scene) -> np.ndarray | None:
        """The angle tube's centreline (N x 2, frame O) for a scene, None when it has zero length."""
        if scene.angle_tube_centerline is not None:
            return _wire_array(scene.angle_tube_centerline, "scene.angle_tube_centerline")
        if scene.angle_tube_angle == 0.0:
            return None
        return arc_centerline(scene.angle_tube_radius, scene.angle_tube_angle, 64)

    def render_scene_transmission(self, scene: Scene) -> np.ndarray:
        """Noise-free, unblurred, uniformly lit transmission (H x W float32, 1 = background)."""
        alpha, _ = self._instrument_coverage(scene)
        return self._composite(self._background(scene), alpha)

    def _composite(self, bg: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """The scene's transmission bg * (1 - a) + t_inst * a (float32, any matching window of the frame)."""
        return bg * (1.0 - alpha) + np.float32(self._t_inst) * alpha

    def _background(self, scene: Scene) -> np.ndarray:
        """Tissue and vessel transmission (cached: tissue is fixed to the world, like the camera)."""
        key = repr((scene.tissue, scene.vessel))
        if getattr(self, "_bg_key", None) == key:
            return self._bg_cache
        bg = np.ones((self.height, self.width), np.float32)
        if scene.tissue is not None:
            dist = self._signed_line_distance_px(scene.tissue.point, scene.tissue.direction)
            a_t = np.clip(0.5 + dist, 0.0, 1.0)
            t_tis = self.tissue_transmission * (1.0 + self.tissue_texture * self._texture)
            bg = 1.0 - a_t * (1.0 - t_tis)
            if scene.vessel is not None:
                vd = float(scene.vessel.diameter)
                if not (np.isfinite(vd) and vd > 0):
                    raise ValueError(f"vessel diameter must be finite and > 0 [m], got {vd!r}")
                dv = self._signed_line_distance_px(scene.vessel.point, scene.vessel.direction)
                a_v = np.clip(0.5 + 0.5 * vd / self.calibration.pixel_size - np.abs(dv), 0.0, 1.0) * a_t
                bg = bg * (1.0 - a_v * (1.0 - self.vessel_transmission))
        elif scene.vessel is not None:
            raise ValueError("scene.vessel needs scene.tissue (the vessel is a channel in the tissue)")
        if self._undistort is not None:   # the lens bends the tissue's edge and the vessel as it bends the wire
            bg = cv2.remap(bg, *self._undistort, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        self._bg_key, self._bg_cache = key, bg
        return bg

    def _static_frame(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """(background, lit): the tissue and vessel transmission (H x W float32) and its image without
        instruments, GaussianBlur(background) * gain [grey levels] before noise and rounding (cached with the
        background: the camera and the tissue are fixed to the world)."""
        bg = self._background(scene)
        if self._lit_of is not bg:
            sigma = float(self.defects.blur_sigma_px)
            blurred = cv2.GaussianBlur(bg, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE) if sigma > 0 else bg
            self._lit_of, self._lit = bg, blurred * self._gain
        return bg, self._lit

    def _base_image(self, lit: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        """The mono8 image of ``lit`` plus ``noise`` (None: none) with the round-half-up and clip of render."""
        img = lit + noise if noise is not None else lit + np.float32(0.0)
        img += np.float32(0.5)  # round half up on the truncating cast below
        np.clip(img, 0.0, 255.0, out=img)
        return img.astype(np.uint8)

    def _noise_for(self, frame: int) -> np.ndarray:
        """The sensor noise of frame ``frame`` (H, W) float32 [grey levels], N(0, noise_std^2) per pixel.
        OpenCV's generator is several times faster than numpy's normal sampler here; it is re-seeded from
        (seed, frame), so the noise is reproducible and differs frame to frame (this resets the calling
        thread's cv2 RNG state)."""
        cv2.setRNGSeed(int(np.random.SeedSequence([self.seed, 1, frame]).generate_state(1)[0] & 0x7FFFFFFF))
        noise = np.empty((self.height, self.width), np.float32)
        cv2.randn(noise, 0.0, float(self.defects.noise_std))
        return noise

    def prepare_noise(self, frame: int) -> None:
        """Draw frame ``frame``'s sensor noise now and add it to the image without instruments of the last
        rendered background, so that render(..., frame) only redraws the instruments' bands (a camera calls it
        after publishing a frame, for the next one: the full-frame work is then off the path from exposure to
        image).  The image is the same either way."""
        self._ahead = None
        if self.defects.noise_std > 0 and int(frame) >= 0 and self._lit_of is not None:
            noise = self._noise_for(int(frame))
            self._ahead = (int(frame), self._lit_of, noise, self._base_image(self._lit, noise))

    def _dirty_bands(self, touched: list, reach: int) -> list:
        """The windows (r0, r1, c0, c1) [px, half-open] whose blurred image the instruments change: bands of at
        most BAND_ROWS rows, each spanning the columns of the touched pixels within ``reach`` px (Chebyshev:
        the blur kernel's radius) of its rows, widened by ``reach``."""
        h, w = self.height, self.width
        first = np.full(h, w, np.int64)
        last = np.full(h, -1, np.int64)
        for rows, lo, hi in touched:   # rows unique within one shape
            first[rows] = np.minimum(first[rows], lo)
            last[rows] = np.maximum(last[rows], hi)
        if reach:  # a touched pixel changes the rows within reach of its own
            lo, hi = first.copy(), last.copy()
            for k in range(1, min(reach, h - 1) + 1):
                np.minimum(lo[:-k], first[k:], out=lo[:-k])
                np.minimum(lo[k:], first[:-k], out=lo[k:])
                np.maximum(hi[:-k], last[k:], out=hi[:-k])
                np.maximum(hi[k:], last[:-k], out=hi[k:])
            first, last = lo, hi
        nb = -(-h // BAND_ROWS)
        lo = np.full(nb * BAND_ROWS, w, np.int64)
        hi = np.full(nb * BAND_ROWS, -1, np.int64)
        lo[:h], hi[:h] = first, last
        lo, hi = lo.reshape(nb, BAND_ROWS), hi.reshape(nb, BAND_ROWS)
        dirty = hi >= 0
        top = dirty.argmax(1)
        bottom = BAND_ROWS - dirty[:, ::-1].argmax(1)
        c0 = np.maximum(lo.min(1) - reach, 0)
        c1 = np.minimum(hi.max(1) + reach + 1, w)
        bands = [(j * BAND_ROWS + int(top[j]), j * BAND_ROWS + int(bottom[j]), int(c0[j]), int(c1[j]))
                 for j in np.flatnonzero(dirty.any(1))]
        return bands

    def render(self, scene: Scene, frame: int | None = None) -> np.ndarray:
        """Render one frame: (H, W) uint8 mono8.  ``frame`` selects the noise realisation (default: an
        internal counter that starts at 0 and increments on every call without ``frame``).

        Only what the instruments change is drawn per frame.  The blur is linear and local (BORDER_REPLICATE,
        kernel radius at most ceil(4 sigma) + 1 px), so outside the instruments' coverage dilated by that
        radius the image is the cached one without instruments (lit background, plus noise, rounded).  Inside,
        each dirty band is composited and blurred over a window one radius wider on every side that the frame
        does not end (a window ending at the frame's edge replicates the same edge pixels as the full frame),
        and its core replaces the cached image's: pixel for pixel the arithmetic of the full-frame formula
        (module docstring), so the image is the same.  (OpenCV's float32 Gaussian kernel has
        cvRound(8 sigma + 1) | 1 taps, a radius of at most 4 sigma + 1.25 px.)"""
        if frame is None:
            frame = self.frame_index
            self.frame_index += 1
        frame = int(frame)
        if frame < 0:
            raise ValueError(f"frame index must be >= 0, got {frame}")
        alpha, touched = self._instrument_coverage(scene)
        bg, lit = self._static_frame(scene)
        d = self.defects
        ahead, self._ahead = self._ahead, None
        noise = None
        if d.noise_std > 0 and ahead is not None and ahead[0] == frame and ahead[1] is bg:
            noise, img = ahead[2], ahead[3]
        elif d.noise_std > 0:
            noise = self._noise_for(frame)
            img = self._base_image(lit, noise)
        else:
            if self._clean_of is not bg:
                self._clean_of, self._clean = bg, self._base_image(lit, None)
            img = self._clean.copy()
        sigma = float(d.blur_sigma_px)
        reach = int(math.ceil(4.0 * sigma)) + 1 if sigma > 0 else 0
        h, w = self.height, self.width
        for r0, r1, c0, c1 in self._dirty_bands(touched, reach):
            wr0, wr1, wc0, wc1 = max(0, r0 - reach), min(h, r1 + reach), max(0, c0 - reach), min(w, c1 + reach)
            win = self._composite(bg[wr0:wr1, wc0:wc1], alpha[wr0:wr1, wc0:wc1])
            if sigma > 0:
                win = cv2.GaussianBlur(win, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
            core = win[r0 - wr0:r1 - wr0, c0 - wc0:c1 - wc0] * self._gain[r0:r1, c0:c1]
            if noise is not None:
                core += noise[r0:r1, c0:c1]
            core += np.float32(0.5)  # round half up on the truncating cast below
            np.clip(core, 0.0, 255.0, out=core)
            img[r0:r1, c0:c1] = core.astype(np.uint8)
        return img


def _resample(pts: np.ndarray, step: float) -> np.ndarray:
    """The polyline (N, 2) with every chord longer than ``step`` split evenly (its points kept)."""
    seg = np.hypot(*np.diff(pts, axis=0).T)
    parts = np.maximum(np.ceil(seg / step).astype(int), 1)
    if np.all(parts == 1):
        return pts
    out = [pts[:1]]
    for k, n in enumerate(parts):
        f = (np.arange(1, n + 1) / n)[:, None]
        out.append(pts[k] + f * (pts[k + 1] - pts[k]))
    return np.vstack(out)


def _exposure_coverage(prev: np.ndarray, pts: np.ndarray, blur: float, radius: float, shape: tuple,
                       flat_start: bool, flat_end: bool) -> tuple:
    """(rows, cols, coverage) of a thick polyline that moved from ``prev`` to ``pts`` (N, 2) [px] since the last
    frame, exposed over the last ``blur`` of that motion: the mean coverage of MOTION_SAMPLES positions evenly
    spaced over it (the image integrates the light over the exposure)."""
    w = shape[1]
    flats, vals = [], []
    for j in range(MOTION_SAMPLES):
        f = 1.0 - blur * (1.0 - j / (MOTION_SAMPLES - 1))
        r, c, a = thick_polyline_coverage(prev + f * (pts - prev), radius, shape, flat_start, flat_end)
        flats.append(r * w + c)
        vals.append(a)
    flat, inverse = np.unique(np.concatenate(flats), return_inverse=True)
    cover = np.bincount(inverse, weights=np.concatenate(vals)) / MOTION_SAMPLES
    keep = cover > 0
    flat, cover = flat[keep], cover[keep]
    return flat // w, flat % w, cover


def _row_extents(rows: np.ndarray, cols: np.ndarray, shape: tuple) -> tuple:
    """(rows, first, last): the rows [px] that hold any of the pixels (rows, cols), each once, and the first
    and last column [px] of those pixels in each."""
    h, w = shape
    first = np.full(h, w, np.int64)
    last = np.full(h, -1, np.int64)
    np.minimum.at(first, rows, cols)
    np.maximum.at(last, rows, cols)
    held = np.flatnonzero(last >= 0)
    return held, first[held], last[held]


def _finite_vec(v, name):
    arr = np.asarray(v, float)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite 2-vector, got {v!r}")
    return arr


def _wire_array(pts, name="scene.wire_centerline"):
    arr = np.asarray(pts, float)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 2:
        raise ValueError(f"{name} must be an N x 2 array with N >= 2, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN/inf)")
    if np.linalg.norm(arr[1] - arr[0]) == 0:
        raise ValueError(f"{name}: the first two points coincide (no exit tangent)")
    return arr


def world_scene(state, world_scene_params, robot_desc) -> Scene:
    """The Scene, in frame W [m], that the microscope sees of one world state: the wire (its centreline moved by
    the TRUE stage, frame O's origin in W), the stent on it while it is on the wire, the angle tube (none while it
    is in: zero length), the support tube's end, the agar surface and the channel below it.  The one rule of what
    is drawn: the microscope node and the closed-loop harness both render through it.

    state: ctr_sim.world.WorldState (frame O); world_scene_params: ctr_sim.world.Scene (frame W);
    robot_desc: robot.yaml's `robot` mapping (diameters [m]).
    """
    o = np.asarray(state.origin_in_world, float)[:2]  # frame O's origin in W: the TRUE stage (x, y)
    sc = world_scene_params
    tube = np.asarray(state.angle_tube_centerline, float).reshape(-1, 2)
    if len(tube):   # points closer than 1 nm to the previous kept one are one point (a tube all but in)
        keep = [0]
        for k in range(1, len(tube)):
            if np.linalg.norm(tube[k] - tube[keep[-1]]) > 1e-9:
                keep.append(k)
        tube = tube[keep]
    has_tube = len(tube) >= 2
    wire = np.asarray(state.centerline, float) + o
    wire_length = float(polyline_arc_length(wire)[-1])  # the renderer's own measure of the wire (its check)
    stent = None
    sigma = float(state.stent_position)
    if 0.0 <= sigma < wire_length - 1e-9:
        stent = Stent(start=sigma, end=min(sigma + sc.stent_length, wire_length),
                      outer_diameter=float(robot_desc["stent_pusher_outer_diameter"]))
    n = np.asarray(sc.surface_normal, float)
    return Scene(
        wire_centerline=wire,
        wire_diameter=float(robot_desc["wire_diameter"]),
        angle_tube_angle=0.0,
        angle_tube_centerline=tube + o if has_tube else None,
        angle_tube_diameter=float(robot_desc["angle_tube_outer_diameter"]),
        support_tube_end=tuple(o),
        support_tube_direction=(1.0, 0.0),
        support_tube_diameter=float(robot_desc["support_tube_outer_diameter"]),
        stent=stent,
        tissue=Tissue(point=tuple(sc.surface_point), direction=(-n[1], n[0])),
        vessel=Vessel(point=tuple(np.asarray(sc.vessel_entry) - sc.vessel_depth * n),
                      direction=tuple(sc.vessel_direction), diameter=sc.vessel_diameter),
    )
