"""Guide-wire segmentation in side-view microscope images (pure numpy/OpenCV, no rclpy).

Image conventions (shared with ``ctr_sim.render``, which imports :class:`Calibration` from here):

* Images are mono8 ``numpy.ndarray`` of shape (H, W), dtype uint8, row index v (downwards), column index u
  (to the right); pixel centres sit at integer (u, v).
* Frame O (docs/architecture.md "Robot model"): x_O along the support tube (insertion direction), y_O the bending
  direction, z_O out of the picture, so (x_O, y_O) is right-handed as a person sees the picture.
* A :class:`Calibration` maps frame O [m] to pixels and back; ``rotation`` is the angle of x_O in the
  picture, counter-clockwise as a person sees it.  An angle theta in frame O (counter-clockwise from x_O)
  appears in the picture at theta + rotation (counter-clockwise as seen, i.e. pixel direction
  (cos(theta + r), -sin(theta + r)) in (u, v)).

Seed 000 (Wei & Simaan 2012, Sec. 6.1) only says that MATLAB's image processing toolbox "quantified the guide
wire deflection angle" at 10 Hz; it gives no algorithm.  The method here is our own (documented in
:class:`GuideWireSegmenter`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from ctr_vision import _wire_fit

__all__ = ["Calibration", "GuideWireSegmenter", "SegmentationResult"]


def _finite_array(value, name, shape_tail=None):
    arr = np.asarray(value, dtype=float)
    if shape_tail is not None and (arr.ndim < 1 or arr.shape[-1] != shape_tail):
        raise ValueError(f"{name} must have a last dimension of {shape_tail}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN/inf)")
    return arr


MIN_LINE_PX = 10.0   # shorter lines drawn on the picture are a click, not a direction [px]
TUBE_PROBE_REACH_M = 1.5e-3   # with frame O out of the picture, the tube is sought this far along +x_O [m]


@dataclass(frozen=True)
class Calibration:
    """Microscope calibration between frame O [m] and image pixels (docs/architecture.md ``ctr_vision.segment``).

    Parameters
    ----------
    pixel_size : float
        Size of one pixel in the object plane [m/px], > 0.
    origin_px : (u0, v0)
        Pixel position of frame O's origin (the support-tube tip) [px]; pixel centres are at integers.
    rotation : float
        Angle r of x_O in the picture [rad], counter-clockwise as a person sees the picture.

    A point (x, y) of frame O is at ``u = u0 + (x cos r - y sin r) / pixel_size`` and
    ``v = v0 - (x sin r + y cos r) / pixel_size`` (the minus because v grows downwards).
    """

    pixel_size: float
    origin_px: tuple = (0.0, 0.0)
    rotation: float = 0.0

    def __post_init__(self):
        ps = float(self.pixel_size)
        if not np.isfinite(ps) or ps <= 0.0:
            raise ValueError(f"pixel_size must be finite and > 0 [m/px], got {self.pixel_size!r}")
        origin = np.asarray(self.origin_px, dtype=float)
        if origin.shape != (2,) or not np.all(np.isfinite(origin)):
            raise ValueError(f"origin_px must be two finite numbers (u0, v0) [px], got {self.origin_px!r}")
        rot = float(self.rotation)
        if not np.isfinite(rot):
            raise ValueError(f"rotation must be finite [rad], got {self.rotation!r}")
        object.__setattr__(self, "pixel_size", ps)
        object.__setattr__(self, "origin_px", (float(origin[0]), float(origin[1])))
        object.__setattr__(self, "rotation", rot)

    # -- linear part -------------------------------------------------------------------------------------
    @property
    def _matrix(self) -> np.ndarray:
        """2x2 matrix M with (u - u0, v - v0) = M @ (x, y) [px per m]."""
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        return np.array([[c, -s], [-s, -c]]) / self.pixel_size

    def to_pixel(self, xy) -> np.ndarray:
        """Frame-O points (..., 2) [m] -> pixel coordinates (..., 2) as (u, v) [px]. Vectorised."""
        xy = _finite_array(xy, "xy", 2)
        return xy @ self._matrix.T + np.asarray(self.origin_px)

    def to_frame(self, uv) -> np.ndarray:
        """Pixel coordinates (..., 2) as (u, v) [px] -> frame-O points (..., 2) [m]. Inverse of to_pixel."""
        uv = _finite_array(uv, "uv", 2)
        # M is a scaled reflection-rotation with M^-1 = pixel_size^2 * M^T.
        return (uv - np.asarray(self.origin_px)) @ self._matrix * self.pixel_size**2

    def angle_to_pixel_direction(self, theta) -> np.ndarray:
        """Frame-O angle(s) theta [rad] -> unit pixel direction(s) (..., 2) as (du, dv)."""
        theta = _finite_array(theta, "theta") + self.rotation
        return np.stack([np.cos(theta), -np.sin(theta)], axis=-1)

    def pixel_direction_to_angle(self, duv) -> np.ndarray:
        """Pixel direction(s) (..., 2) as (du, dv) -> frame-O angle(s) [rad] in (-pi, pi]."""
        duv = _finite_array(duv, "duv", 2)
        ang = np.arctan2(-duv[..., 1], duv[..., 0]) - self.rotation
        return np.angle(np.exp(1j * ang))

    def direction_of_line(self, start_uv, end_uv, min_length_px: float = MIN_LINE_PX) -> np.ndarray:
        """Unit direction (3,) in frame O of a line drawn on the picture from start_uv to end_uv, both (u, v) [px].

        How an operator gives the vessel direction x_T (seed 000 Sec. 4.2: read off the microscope image): the
        line points from its start to its end, in the direction the wire is to advance.  The camera is
        orthographic, so the direction depends only on ``rotation``, not on where frame O's origin is: z = 0, in
        the x_O-y_O plane that ADVANCE needs.  ValueError for non-finite points or a line shorter than
        min_length_px [px] (a click, not a direction).
        """
        try:
            p0, p1 = np.asarray(start_uv, float), np.asarray(end_uv, float)
        except (TypeError, ValueError):
            raise ValueError(f"a line needs two finite pixel points (u, v), got {start_uv!r} -> {end_uv!r}") from None
        if p0.shape != (2,) or p1.shape != (2,) or not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))):
            raise ValueError(f"a line needs two finite pixel points (u, v), got {start_uv!r} -> {end_uv!r}")
        length = float(np.hypot(*(p1 - p0)))
        if length < min_length_px:
            raise ValueError(f"a line of {length:.1f} px is shorter than {min_length_px:.0f} px: draw it along "
                             "the vessel")
        angle = float(self.pixel_direction_to_angle(p1 - p0))
        return np.array([math.cos(angle), math.sin(angle), 0.0])


# --------------------------------------------------------------------------------------------------------
# segmentation
# --------------------------------------------------------------------------------------------------------
@dataclass
class SegmentationResult:
    """What the segmenter saw (frame O, SI units).  When ``valid`` is False only ``reason`` (and
    ``confidence`` = 0) is meaningful; the other fields are None.

    exit_angle : theta_L1 [rad], the wire's own tangent where it leaves the tube end face (point A),
                 counter-clockwise from x_O.
    tip_angle  : theta_L2 [rad], the wire's tangent at its tip B (absolute, frame O).
    exit, tip  : A and B, arrays [x, y] [m] in frame O.
    centerline : N x 2 [m] frame O, from A to B.
    hole       : the hole H [x, y] [m] in frame O, where the kinked fit (``segment(axial_load=False)``, a wire
                 fed on through a hole) puts the cantilever's end; None when one elastica explains the wire.
    inserted_length : the straight part's length from H to B [m] (None with ``hole`` None).
    """

    valid: bool
    confidence: float = 0.0
    reason: str = ""
    exit_angle: float | None = None
    tip_angle: float | None = None
    exit: np.ndarray | None = None
    tip: np.ndarray | None = None
    centerline: np.ndarray | None = None
    hole: np.ndarray | None = None
    inserted_length: float | None = None
    debug: dict = field(default_factory=dict, repr=False)


def _invalid(reason: str, **debug) -> SegmentationResult:
    return SegmentationResult(valid=False, confidence=0.0, reason=reason, debug=debug)


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of img at float pixel coordinates (u, v) (any shape); borders replicate."""
    mu, mv = np.asarray(u, np.float32), np.asarray(v, np.float32)
    # one-row maps (reshape copies only what is not contiguous)
    out = cv2.remap(img, mu.reshape(1, -1), mv.reshape(1, -1), interpolation=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(mu.shape)


def _median(x) -> float:
    """Median of all values of x (for an even count the mean of the two middle ones, as numpy.median), without
    numpy.median's overhead (it dominates on the small arrays here)."""
    k = np.size(x) // 2
    part = np.partition(np.ravel(x), k)  # one k: numpy's selection of two (k - 1, k) is several times slower
    if part.size % 2:
        return float(part[k])
    return 0.5 * (float(part[:k].max()) + float(part[k]))  # the lower middle one is the largest below k


def _profiles(img, starts, dirs, offs):
    """Bilinear samples of img (borders replicated) at starts[i] + offs[j] * dirs[i], N x K float32.

    starts : N x 2 pixel points (u, v); dirs : N x 2 pixel directions, or one (2,) for every row; offs : K
    offsets along them [px]."""
    s = np.asarray(starts, np.float32).reshape(-1, 2)
    n = len(s)
    if n == 0:
        return np.zeros((0, len(offs)), np.float32)
    d = np.asarray(dirs, np.float32).reshape(-1, 2)
    o = np.asarray(offs, np.float32)
    return _bilinear(img, s[:, :1] + o * d[:, :1], s[:, 1:] + o * d[:, 1:])


def _edge_pair_centres(prof, offs, width, width_tol=1.5, core_half=3.0, level_from=1.5, level_to=3.0,
                       min_contrast=0.25):
    """Centres of an opaque dark bar in raw grey-level profiles across it, from its two edges (not in the seeds).

    prof : N x K grey levels sampled at ``offs`` (K, ascending, uniform spacing) [px along the profile's normal],
    0 at the current centreline estimate.  Per profile: the core is the darkest sample within ``core_half`` [px]
    of 0 and the bar's level w the mean of it and its two neighbours; on each side the side's OWN background
    level b is the mean of the samples ``level_from`` to ``level_to`` [px] beyond the bar's expected edge
    (``width`` / 2 [px] from the core), and the crossing the first place, going out from the core, where the
    profile reaches (w + b) / 2 (linear between samples).  Returns (centres [px along the normal], the mid-points
    of the two crossings; valid, N bools).  A profile is invalid where a side's level samples leave the profile,
    the bar is not darker than ``min_contrast`` x a side's level (a wider bar - the stent - is dark there too),
    no crossing lies between the core and the level window, or the two crossings are not ``width`` +-
    ``width_tol`` [px] apart (a profile across the stent's end).  Fixed windows about the core (no search for
    the steepest step) keep it to a few gathers: 0.29 ms for 150 profiles (bench machine).

    Why: the darkness centroid on D = 1 - I / background needs the background under the wire, and where the
    wire lies along an edge of the background (the tissue surface, the vessel wall: the procedure's wire in the
    channel) the grey closing cannot know it; the wire merges with the darker side and the closing keeps it
    there, so the darkness on the bright side is lost and the centroid moves a few tenths of a pixel towards the
    tissue (ten times the shift left with the background rendered without the wire).  The half-level crossing of
    a blurred step is at the step for any symmetric blur as long as each level is flat within the blur's reach,
    and an opaque wire (NiTi in transmitted light: the renderer composites it over the background) has the same level w
    whatever lies behind it, so each edge is found against its own side's background and no background under the wire is
    needed."""
    n, k = prof.shape
    step = float(offs[1] - offs[0])
    core = np.nonzero(np.abs(offs) <= core_half)[0]
    k0 = np.argmin(prof[:, core[0]:core[-1] + 1], axis=1) + core[0]
    # in samples from the core: the expected edge (half the width), the side level's window beyond it
    edge = int(round(0.5 * width / step))
    near, far = edge + int(round(level_from / step)), edge + int(round(level_to / step))
    if k < 2 * far + 1:
        return np.zeros(n), np.zeros(n, bool)
    valid = (k0 >= far) & (k0 <= k - 1 - far)
    # flat indices (one gather each, no clipping): rows whose windows would leave the profile are invalid and
    # look at the middle instead
    flat = prof.ravel()
    base = np.arange(n) * k + np.where(valid, k0, k // 2)
    w = (flat[base - 1] + flat[base] + flat[base + 1]) / 3.0
    reach = np.arange(1, near + 1)            # where each side's crossing is looked for
    level = np.arange(near, far + 1)          # each side's own background level
    rows = np.arange(n)
    crossings = []
    for outward in (+1, -1):
        b = flat[base[:, None] + outward * level].mean(axis=1)
        valid &= (b - w) > min_contrast * np.maximum(b, 1e-6)
        half = 0.5 * (b + w)
        seg = flat[base[:, None] + outward * np.concatenate(([0], reach))]   # N x (near + 1), the core first
        beyond = seg[:, 1:] >= half[:, None]
        first = np.argmax(beyond, axis=1)                  # the first sample at or above half (reach index)
        valid &= beyond[rows, first]
        p0, p1 = seg[rows, first], seg[rows, first + 1]   # the one before it (the core when first = 0), it
        dp = p1 - p0
        frac = np.minimum(np.maximum((half - p0) / np.where(np.abs(dp) > 1e-9, dp, 1e-9), 0.0), 1.0)
        crossings.append(offs[k0] + outward * (first + frac) * step)
    valid &= np.abs(crossings[0] - crossings[1] - width) <= width_tol
    return 0.5 * (crossings[0] + crossings[1]), valid


def _lstsq(a, y):
    """Least-squares solution x of a x = y (columns scaled to unit norm first, as numpy's polyfit does; QR)."""
    scale = np.sqrt(np.einsum("ij,ij->j", a, a))
    scale[scale == 0] = 1.0
    _, x = cv2.solve(a / scale, np.asarray(y, float).reshape(-1, 1), flags=cv2.DECOMP_QR)
    return x.ravel() / scale


# derivative-of-Gaussian kernel, sigma 2 samples, truncated at 4 sigma (= scipy gaussian_filter1d(order=1)), used
# for the centreline tangents; a row in ascending x for cv2.filter2D (a correlation)
_DG_CORR = (lambda x: (x * np.exp(-0.5 * (x / 2.0) ** 2)) / np.sum(x * x * np.exp(-0.5 * (x / 2.0) ** 2)))(
    np.arange(-8.0, 9.0)).reshape(1, -1)


def _unit(v):
    """The 2-vector v scaled to unit length (its length floored at 1e-12)."""
    n = max(math.hypot(v[0], v[1]), 1e-12)
    return np.array([v[0] / n, v[1] / n])


def _arc_lengths(pts):
    """Cumulative arc length [px] at each point of the polyline ``pts`` (K x 2 [px]), starting at 0."""
    d = pts[1:] - pts[:-1]
    out = np.zeros(len(pts))
    np.cumsum(np.hypot(d[:, 0], d[:, 1]), out=out[1:])
    return out


def _baseline_operator(offs, lim):
    """The linear map from a profile (samples at the offsets ``offs`` [px]) to its darkness above the baseline on
    the centroid's support, float32: K x K for one profile half-length ``lim`` [px] (a scalar), N x K x K for
    one each.  The baseline is the straight line through the profile's two ends, the means over lim - 1.5 <=
    |offset| <= lim on the negative and on the positive side (a lateral gradient of the background - the tube
    face's blurred darkness, a stain, the tissue edge - would otherwise shift the centroid); the support is
    |offset| <= lim - 1.5 (the other columns are zero)."""
    a = np.abs(offs)
    lim_c = np.asarray(lim, dtype=float)[..., None] if np.ndim(lim) else float(lim)
    edge = (a >= lim_c - 1.5) & (a <= lim_c)
    op = np.eye(len(offs))
    for side, sign in ((offs < 0, -1.0), (offs > 0, 1.0)):
        end = (edge & side).astype(float)
        end /= np.maximum(end.sum(axis=-1, keepdims=True), 1.0)  # the end's mean, as weights
        # the baseline at offset o is b_lo (1 - o / lim) / 2 + b_hi (1 + o / lim) / 2
        op = op - end[..., :, None] * (0.5 + sign * 0.5 * offs / lim_c)[..., None, :]
    return (op * (a <= lim_c - 1.5)[..., None, :]).astype(np.float32)


@functools.lru_cache(maxsize=16)
def _profile_setup(half):
    """For centreline profiles over +-``half`` [px]: the offsets (every 0.5 px), their moment columns (offset,
    1) and the baseline operator of full-length profiles.  Cached and read-only: the node builds a segmenter for
    every frame (its calibration follows the stage)."""
    offs = np.arange(-half, half + 1e-9, 0.5)
    out = (offs, np.stack([offs, np.ones_like(offs)], 1).astype(np.float32), _baseline_operator(offs, half))
    for arr in out:
        arr.flags.writeable = False
    return out


@functools.lru_cache(maxsize=16)
def _closing_rects(k):
    """The elliptic k x k kernel as the centred rectangles (one per row width, odd sizes) whose union it is:
    dilation and erosion by it are the max and the min over them, and rectangles are separable (a closing costs
    about a quarter less than with the elliptic kernel).  Cached (see :func:`_profile_setup`)."""
    widths = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)).sum(axis=1)
    return tuple(np.ones((int(np.count_nonzero(widths >= wd)), int(wd)), np.uint8) for wd in np.unique(widths))


def _checked_frame(image, hole_hint):
    """hole_hint as a finite [x, y] [m] array (or None); ValueError unless image is a (H, W) uint8 (mono8) numpy
    array of at least 32 x 32 px."""
    if hole_hint is not None:
        hole_hint = np.asarray(hole_hint, float)
        if hole_hint.shape != (2,) or not np.all(np.isfinite(hole_hint)):
            raise ValueError(f"hole_hint must be a finite [x, y] [m], got {hole_hint!r}")
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be mono8 (dtype uint8), got dtype {image.dtype}")
    if image.ndim != 2:
        raise ValueError(f"image must be 2-D (H, W) mono8, got shape {image.shape}")
    h, w = image.shape
    if h < 32 or w < 32:
        raise ValueError(f"image must be at least 32 x 32 px, got {w} x {h}")
    return hole_hint


def _step_to_margin(pu, pv, tu, tv, w, h, margin) -> float:
    """The step [half-res px] from (pu, pv) along the unit (tu, tv) that ends on the border margin of a w x h
    image."""
    lim_u = ((margin - pu) / tu if tu < 0 else (w - 1 - margin - pu) / tu) if tu != 0 else np.inf
    lim_v = ((margin - pv) / tv if tv < 0 else (h - 1 - margin - pv) / tv) if tv != 0 else np.inf
    return min(lim_u, lim_v)


def _ridge_profile(dark, qu, qv, tu, tv, offs) -> list:
    """The darkness across the march's step end q = (qu, qv) [half-res px] (bilinear samples, borders replicated):
    a len(offs) x 1 affine warp whose column j samples q + offs[j] * (-tv, tu)."""
    return cv2.warpAffine(dark, np.array([[-tv, 0.0, qu - offs[0] * tv], [tu, 0.0, qv + offs[0] * tu]]),
                          (len(offs), 1), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE).ravel().tolist()


def _gap_darkness(dark, last, new, t) -> float:
    """The least darkness between the march's last point and a new one [half-res px] (23 samples between them,
    each the darkest of the line and two lines 1 px to either side along the direction t)."""
    (lu, lv), (nu, nv), (tu, tv) = last, new, t
    gu = np.linspace(lu, nu, 25)[1:-1]
    gv = np.linspace(lv, nv, 25)[1:-1]
    gap = np.max([_bilinear(dark, gu + o * tv, gv - o * tu) for o in (-1.0, 0.0, 1.0)], axis=0)
    return float(gap.min())


# Gaussian blur of the half-res image, sigma 0.7 px: the 7 taps cv2.GaussianBlur takes for it in float
_BLUR_KERNEL = cv2.getGaussianKernel(7, 0.7, cv2.CV_32F)


class GuideWireSegmenter:
    """Find the guide wire, its exit point A and tip B and their tangents in a mono8 microscope image.

    Parameters (all lengths in metres, converted with the calibration's pixel size)
    ----------
    calibration : Calibration
    wire_diameter : wire diameter (robot.yaml ``wire_diameter``, 70 um).
    stent_diameter : largest object riding on the wire (the stent, 0.2 mm); sets the background kernel.
    min_wire_length : a wire shorter than this is reported invalid ("wire not found").
    exit_fit_length, tip_fit_length : lengths of the centreline used for the local fits at A and at B.
    border_margin_px : a wire reaching within this many pixels of the image border is "cut by the border".

    Method (classical; seed 000 gives none):

    1. Background normalisation: grey closing with an elliptic kernel wider than the stent removes the wire and
       the stent but keeps illumination, vignetting, stains, tissue and the (wide) tubes; the darkness
       D = 1 - I / closing(I) is then ~0 everywhere except on thin dark objects, whatever the illumination.
    2. Tube: the closed image, relative to its own large-scale bright level, is dark on the tubes; the
       component that contains frame O's support tube (known from the calibration) is the tube mask.
    3. Wire: thresholded D (threshold from a robust noise estimate), connected components; the component
       leaving the tube mask is the wire (none: invalid; two comparable ones: ambiguous, invalid).
    4. Tracking: march along the ridge of D in steps of 6 half-resolution px from the tube, re-centring on the
       darkness centroid across the ridge (the stent, coaxial with the wire, is tracked through).  A hit must
       be at least 0.4 x the mean darkness of the ridge so far; after one missed step the ridge is only taken
       up again if the darkness between does not fall below half of it (a stain in line with the tip).  A
       ridge still present at the border margin: invalid (cut); one ending before it: valid.
    5. Sub-pixel centreline: across the ridge along normals (bilinear samples), the mid-point of the wire's two
       half-level edges in the raw image, each against its own side's background (:func:`_edge_pair_centres`),
       where the profile holds both edges of a bar as wide as the wire; elsewhere (the stent, profiles
       shortened by the end face) the darkness-weighted centroid with a linear baseline between the profile's
       two ends subtracted.  The edges need no background under the wire, which the grey closing gets wrong
       where the wire lies along a background edge, as the procedure's wire in the channel lies along the agar
       surface: the edges halve the tip angle's error there, and lower the tip and exit angle errors on the
       random evaluation frames too (ctr_sim.vision_eval; its time per frame: bench/bench_vision.py).  One pass
       at 2 px spacing (centroids only), one more along the centreline trimmed at the tip (:meth:`_exit_and_tip`); for
       the fit, the centreline is continued to 3 px from the end face and re-centred once at 1 px spacing with
       profiles shortened to stay 2.5 px in front of the face (:meth:`_observations`).
    6. A: the tube's end face, found on two lines parallel to the wire (one each side, outside the wire but
       inside the tube) as the half-way crossing between tube and background levels; the line through both
       crossings is the face (square to the tube, not to the wire).  B: the half-way crossing of the darkness
       along the wire axis at its flat tip (exact for any symmetric blur).
    7. Angles: a fit of the exact tip-loaded elastica (no tip moment, :func:`_elastica_fit`) to the whole
       observed centreline and the tip B gives both the exit angle (at the model's crossing of the end face)
       and the tip angle.  Initial guess and fallback (fit diverged or residual > 0.25 px): local fits, a
       cubic over the first ``exit_fit_length`` at A and y = a + b t + c t^3 (no t^2 term: zero curvature at
       the free tip) over the last ``tip_fit_length`` at B.
       ``segment(image, axial_load=False)`` fits the load across the A-B chord only.  For a wire whose tip
       went through a hole (the procedure's modes I and II after the puncture) the hole carries a load
       transverse to the wire; the full model then explains the few pixels beyond the kink at the hole and
       the centroid's bias at the stent's ends with a spurious axial load and a wrong exit angle, where the
       shape of a short bent wire hardly fixes the angle: on through-hole frames the exit angle's error without
       the axial load is about half the full model's (ctr_vision/test/test_through_hole_frames.py); on the
       random evaluation frames, whose loads have any direction, the full model is the right one, its exit angle
       error a fraction of the chord-only fit's (ctr_sim.vision_eval).  Once the wire is fed on into the channel
       the one elastica cannot follow it at all (its moment vanishes at H, not at B) and
       :func:`_kinked_fit` fits the cantilever to H and a line beyond it when that explains the centreline with
       at most 0.3 of one elastica's squared misfit, the line being at least 30 px long (rendered test wires fed
       0.8-2.5 mm on: tip angle RMS 0.13 deg against 0.99 deg, exit angle 0.39 deg).
    """

    def __init__(self, calibration: Calibration, wire_diameter: float = 70e-6, stent_diameter: float = 0.2e-3,
                 min_wire_length: float = 0.3e-3, exit_fit_length: float = 1.0e-3,
                 tip_fit_length: float = 1.0e-3, border_margin_px: float = 3.0):
        if not isinstance(calibration, Calibration):
            raise ValueError("calibration must be a ctr_vision.segment.Calibration")
        for name, val in (("wire_diameter", wire_diameter), ("stent_diameter", stent_diameter),
                          ("min_wire_length", min_wire_length), ("exit_fit_length", exit_fit_length),
                          ("tip_fit_length", tip_fit_length)):
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be finite and > 0 [m], got {val!r}")
        if not (np.isfinite(border_margin_px) and border_margin_px >= 0):
            raise ValueError(f"border_margin_px must be finite and >= 0, got {border_margin_px!r}")
        self.calibration = calibration
        ps = calibration.pixel_size
        self.wire_radius_px = 0.5 * wire_diameter / ps
        self.stent_radius_px = 0.5 * stent_diameter / ps
        self.min_wire_px = min_wire_length / ps
        self.exit_fit_px = exit_fit_length / ps
        self.tip_fit_px = tip_fit_length / ps
        self.border_margin_px = float(border_margin_px)
        # contrast-to-noise ratio (wire darkness / noise, half resolution) above which the centreline is
        # continued to 3 px from the end face; below it, the points closest to the face are too noisy
        self.extend_min_cnr = 25.0
        # half-resolution kernels: the closing must remove the stent (radius stent_radius_px / 2 there)
        k = int(2 * np.ceil(0.75 * self.stent_radius_px) + 1)
        self._close_rects = _closing_rects(k)
        self._ring_inner = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
        self._ring_outer = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (11, 11))
        # where the support tube must be dark: 8 px behind frame O's origin along -x_O, half-res pixel; with O out
        # of the picture (the stage backed off to its left edge), the first point along +x_O within the first
        # TUBE_PROBE_REACH_M that is: the angle tube leaves O along x_O and, of radius r_I ~ 10 mm, stays within a
        # few um of that line over it, well inside its own 0.275 mm radius
        x_dir = np.asarray(calibration.angle_to_pixel_direction(0.0), float)
        origin_half = np.asarray(calibration.origin_px) / 2.0 - 0.25
        steps = np.arange(-8.0, TUBE_PROBE_REACH_M / calibration.pixel_size + 1e-9, 4.0)
        self._tube_probes = [(int(round(q[0])), int(round(q[1])))
                             for q in origin_half[None, :] + 0.5 * steps[:, None] * x_dir[None, :]]
        self._half_profile = max(4.0, self.stent_radius_px + 2.0)
        # sample offsets [px]: along the wire axis about its end (tip face), along the lines beside it (end face)
        self._tip_axis = np.arange(-16.0, 30.0, 0.25)
        self._face_axis = np.arange(-14.0, 14.0, 0.25)
        # the centreline profiles across the ridge: offsets [px] along the normal, every 0.5 px
        self._profile_half = self._half_profile + 1.0
        self._profile_offs, self._profile_moments, self._full_baseline = _profile_setup(self._profile_half)

    # ------------------------------------------------------------------------------------------------------
    def segment(self, image: np.ndarray, axial_load: bool = True, hole_hint=None) -> SegmentationResult:
        """Segment one frame.  ``image``: (H, W) uint8 mono8 numpy array; anything else -> ValueError.
        ``axial_load`` False: the exact fit of step 7 has no load along the wire's chord (a wire loaded through
        a hole, see the class docstring), and the kinked fit may find the hole H (result ``hole``).
        ``hole_hint``: H of an earlier frame, [x, y] [m] in THIS frame's frame O (the hole is fixed in the
        tissue: the caller moves it by the stage's motion since), where the kink's search starts; a wrong hint
        only costs time (the whole search runs when the minimum is not found near it)."""
        hole_hint = _checked_frame(image, hole_hint)
        h, w = image.shape
        cal = self.calibration
        bgs, dark = self._darkness(image)
        tube = self._tube_mask(bgs)
        if isinstance(tube, str):
            return _invalid(tube)
        found = self._wire_start(dark, *tube)
        if isinstance(found[0], str):
            return _invalid(found[0], threshold=found[1])
        start, t0, thr, noise = found

        # -- tracking (half resolution) ---------------------------------------------------------------------------
        march = self._march(dark, tube[0], start, t0, thr)
        if isinstance(march, str):
            return _invalid(march, threshold=thr)
        pts = 2.0 * march + 0.5  # back to full resolution

        # ---- full-resolution work in a region of interest around the wire -----------------------------------
        roi, dark_raw, off = self._roi_darkness(image, bgs, pts)
        # centroids only: this first pass seeds the tip search and the trimmed pass in _exit_and_tip, which takes
        # the edges (with them here too: no gain in accuracy, 0.5 ms more)
        fine = self._refine(dark_raw, roi, pts - off, edges=False)
        peak = _median(_bilinear(dark, march[:, 0], march[:, 1]))
        cnr = peak / max(noise, 1e-3)
        hint_uv = None if hole_hint is None else cal.to_pixel(hole_hint) - off
        res = self._exit_and_tip(roi, dark_raw, fine, extend=cnr >= self.extend_min_cnr, axial_load=axial_load,
                                 hole_hint=hint_uv)
        if isinstance(res, str):
            return _invalid(res, threshold=thr)
        return self._result(res, off, (w, h), cnr, dict(threshold=thr, noise=noise, peak=peak))

    def _darkness(self, image):
        """Step 1 at half resolution (full-res pixel u <-> half-res u / 2 - 0.25): (the closed, i.e. background,
        image bgs in grey levels >= 1, the darkness D = 1 - I / closing(I) >= 0), both float32 (hh, hw)."""
        h, w = image.shape
        hw, hh = w // 2, h // 2
        small = cv2.resize(image, (hw, hh), interpolation=cv2.INTER_AREA)
        gs = cv2.sepFilter2D(small, cv2.CV_32F, _BLUR_KERNEL, _BLUR_KERNEL)  # float32 from uint8
        # the closing in 16 bit (1/256 grey level steps: the same to 0.002 grey levels, and faster than in float)
        closed = self._closing(cv2.multiply(gs, 256.0, dtype=cv2.CV_16U))
        bgs = cv2.max(closed, 256).astype(np.float32)  # >= 1 grey level
        bgs *= 1.0 / 256.0
        dark = gs / bgs
        np.subtract(1.0, dark, out=dark)  # >= 0 because the closing is extensive
        return bgs, dark

    def _tube_mask(self, bgs):
        """Step 2: (the tube mask, 255 on the tube (hh, hw) uint8, its bounding box (x0, y0, w, h) [half-res px]),
        or the reason there is none: the closed image is dark on the (wide) tubes relative to its large-scale
        bright level; the component at frame O's support tube (the calibration's probe) is the mask."""
        hh, hw = bgs.shape
        tiny = cv2.resize(bgs, (max(hw // 4, 4), max(hh // 4, 4)), interpolation=cv2.INTER_AREA)
        # >= 1 like bgs: area averages, maxima and bilinear interpolation of values >= 1
        bright = cv2.resize(cv2.dilate(tiny, np.ones((9, 9), np.uint8)), (hw, hh), interpolation=cv2.INTER_LINEAR)
        inside = [(u, v) for u, v in self._tube_probes if 2 <= u < hw - 2 and 2 <= v < hh - 2]
        if not inside:
            return "support tube end (frame O origin) is outside the image"
        pu, pv = inside[0]
        patch = np.s_[max(pv - 1, 0):pv + 2, max(pu - 1, 0):pu + 2]
        d_inst = _median(1.0 - bgs[patch] / bright[patch])
        if d_inst < 0.08:
            return f"no dark support tube at frame O's origin (darkness {d_inst:.3f})"
        # tube darkness 1 - bgs / bright > d_inst / 2, without dividing the whole frame
        bright *= 1.0 - 0.5 * d_inst
        tube_bin = cv2.compare(bgs, bright, cv2.CMP_LT)
        if not tube_bin[pv, pu]:
            return "support tube not found at frame O's origin"
        # the tube mask: the 8-connected component of tube_bin at the probe (flood fill), 255 on the tube
        fill = np.zeros((hh + 2, hw + 2), np.uint8)
        _, _, _, bbox = cv2.floodFill(tube_bin, fill, (pu, pv), 0, 0, 0, 8 | cv2.FLOODFILL_MASK_ONLY | (255 << 8))
        return fill[1:-1, 1:-1], bbox

    def _wire_start(self, dark, tube, bbox):
        """Step 3: (the wire's start on the ring round the tube [half-res px], its unit direction there, the
        darkness threshold, the robust noise of D), or (the reason it was not found, the threshold): D above a
        threshold 6 noise std over its median, outside the tube's neighbourhood; the component leaving the tube
        is the wire (none, or only small blobs: invalid; two comparable ones: ambiguous, invalid)."""
        x0, y0, bw, bh = bbox
        sub = dark[::3, ::3]
        med = _median(sub)
        noise = 1.4826 * _median(np.abs(sub - med))
        thr = max(0.06, med + 6.0 * noise)
        # the tube's neighbourhood (dilated within its bounding box grown by the larger kernel's radius: zero
        # beyond) and the ring around it; 0/255 masks, and subtracting saturates, so a - b is "a and not b"
        r = self._ring_outer.shape[0] // 2
        box = np.s_[max(y0 - r, 0):y0 + bh + r, max(x0 - r, 0):x0 + bw + r]
        near_tube, ring = np.zeros_like(tube), np.zeros_like(tube)
        near_tube[box] = cv2.dilate(tube[box], self._ring_inner)
        ring[box] = cv2.subtract(cv2.dilate(tube[box], self._ring_outer), near_tube[box])
        wire_bin = cv2.subtract(cv2.compare(dark, thr, cv2.CMP_GT), near_tube)
        n_c, comp = cv2.connectedComponents(wire_bin, connectivity=8)
        # the (sparse) candidate pixels (u, v), their components and whether they lie on the ring
        pix = cv2.findNonZero(wire_bin)
        pix = np.zeros((0, 2), np.int32) if pix is None else pix.reshape(-1, 2)
        pix_comp = comp[pix[:, 1], pix[:, 0]]
        on_ring = ring[pix[:, 1], pix[:, 0]] > 0
        touching = np.unique(pix_comp[on_ring])
        if touching.size == 0:
            return "no wire leaving the tube", thr
        areas = np.bincount(pix_comp, minlength=n_c)[touching]
        order = np.argsort(areas)[::-1]
        main = int(touching[order[0]])
        min_area = 0.25 * self.min_wire_px * self.wire_radius_px
        if areas[order[0]] < min_area:
            return "no wire leaving the tube (only small dark blobs)", thr
        if len(order) > 1 and areas[order[1]] > max(0.5 * areas[order[0]], min_area):
            return "ambiguous: two wire-like objects leave the tube", thr
        in_main = pix_comp == main
        start = pix[in_main & on_ring].mean(axis=0)
        pix = pix[in_main].astype(float)
        dist0 = np.hypot(pix[:, 0] - start[0], pix[:, 1] - start[1])
        near = pix[(dist0 > 2.0) & (dist0 < 8.0)]
        if len(near) < 3:
            return "wire too short", thr
        return start, _unit(near.mean(axis=0) - start), thr, noise

    def _roi_darkness(self, image, bgs, pts):
        """(the raw region of interest around the tracked points ``pts`` [full-res px] as float32, its darkness
        1 - I / background, the ROI's offset [px]): the background at full resolution is the half-res block
        around the ROI (one pixel more on each side, the image border replicated as needed) up-sampled x 2; its
        pixel j is the full-res pixel 2 (block start) + j."""
        h, w = image.shape
        hh, hw = bgs.shape
        pad = int(np.ceil(self._half_profile + 20))
        lo = np.maximum(np.floor(pts.min(axis=0)).astype(int) - pad, 0)
        hi = np.minimum(np.ceil(pts.max(axis=0)).astype(int) + pad, [w - 1, h - 1])
        roi = image[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1].astype(np.float32)
        b_lo, b_hi = lo // 2 - 1, hi // 2 + 1
        block = cv2.copyMakeBorder(
            bgs[max(b_lo[1], 0):min(b_hi[1], hh - 1) + 1, max(b_lo[0], 0):min(b_hi[0], hw - 1) + 1],
            max(-b_lo[1], 0), max(b_hi[1] - hh + 1, 0), max(-b_lo[0], 0), max(b_hi[0] - hw + 1, 0),
            cv2.BORDER_REPLICATE)
        up = cv2.resize(block, (2 * block.shape[1], 2 * block.shape[0]), interpolation=cv2.INTER_LINEAR)
        bg_roi = up[lo[1] - 2 * b_lo[1]:hi[1] - 2 * b_lo[1] + 1, lo[0] - 2 * b_lo[0]:hi[0] - 2 * b_lo[0] + 1]
        dark_raw = roi / bg_roi
        np.subtract(1.0, dark_raw, out=dark_raw)
        return roi, dark_raw, lo.astype(float)

    def _result(self, res, off, size, cnr, debug) -> SegmentationResult:
        """The SegmentationResult (frame O [m], rad) of _exit_and_tip's answer ``res`` (ROI pixels, offset
        ``off``) in a frame of ``size`` (W, H) px; invalid when the wire is too short or cut by the image border.
        Confidence: the contrast-to-noise ratio from 3 to 15 times (1 - fit residual / 0.5 px), each in [0, 1]."""
        w, h = size
        cal = self.calibration
        a_uv, t_exit, b_uv, t_tip, cl_uv, resid, hole = res
        a_uv, b_uv, cl_uv = a_uv + off, b_uv + off, cl_uv + off
        length = float(_arc_lengths(cl_uv)[-1])
        if length < self.min_wire_px:
            return _invalid("wire too short", threshold=debug["threshold"])
        m = self.border_margin_px + self.wire_radius_px
        if b_uv[0] < m or b_uv[1] < m or b_uv[0] > w - 1 - m or b_uv[1] > h - 1 - m:
            return _invalid("wire cut by the image border")
        conf = float(np.clip((cnr - 3.0) / 12.0, 0.0, 1.0) * np.clip(1.0 - resid / 0.5, 0.0, 1.0))
        return SegmentationResult(
            valid=True, confidence=conf, reason="",
            exit_angle=float(cal.pixel_direction_to_angle(t_exit)),
            tip_angle=float(cal.pixel_direction_to_angle(t_tip)),
            exit=cal.to_frame(a_uv), tip=cal.to_frame(b_uv), centerline=cal.to_frame(cl_uv),
            hole=None if hole is None else cal.to_frame(hole[0] + off),
            inserted_length=None if hole is None else hole[1] * cal.pixel_size,
            debug=dict(threshold=debug["threshold"], noise=debug["noise"], fit_residual_px=resid,
                       peak=debug["peak"]))

    def _closing(self, img):
        """Grey closing of img by the elliptic kernel (dilation, then erosion; borders replicated)."""
        out = img
        for op, combine in ((cv2.dilate, cv2.max), (cv2.erode, cv2.min)):
            src, out = out, None
            for rect in self._close_rects:
                part = op(src, rect, borderType=cv2.BORDER_REPLICATE)
                out = part if out is None else combine(out, part)
        return out

    # ------------------------------------------------------------------------------------------------------
    def _march(self, dark, tube, start, t0, thr):
        """Follow the ridge of ``dark`` (half resolution) from ``start`` along ``t0``.

        Returns K x 2 (u, v) half-resolution points, or a reason string (cut by the border, ambiguous)."""
        h, w = dark.shape
        step = 6.0
        offs = np.arange(-4.0, 4.01, 1.0).tolist()
        sel_half = 1.6
        # for each darkest sample k, the samples within sel_half of it (the re-centring window)
        windows = [[j for j, o in enumerate(offs) if abs(o - ok) <= sel_half] for ok in offs]
        margin = 0.5 * self.border_margin_px + 0.5
        pu, pv = float(start[0]), float(start[1])
        tu, tv = float(t0[0]), float(t0[1])
        pts = [(pu, pv)]
        peak_sum, peak_n = float(_bilinear(dark, np.array([pu]), np.array([pv]))[0]), 1
        misses = 0
        just_missed = False
        max_steps = int(4 * (h + w) / step)
        for _ in range(max_steps):
            qu, qv = pu + step * tu, pv + step * tv
            at_border = qu < margin or qv < margin or qu > w - 1 - margin or qv > h - 1 - margin
            if at_border:
                # shorten the step to end on the margin; the wire is cut only if the ridge is still there
                st = _step_to_margin(pu, pv, tu, tv, w, h, margin)
                if st < 0.5:
                    return "wire cut by the image border"
                qu, qv = pu + st * tu, pv + st * tv
            prof = _ridge_profile(dark, qu, qv, tu, tv, offs)
            k = prof.index(max(prof))
            # a hit must be dark like the wire so far, not just above the noise (tissue texture, debris)
            thr_hit = max(thr, 0.4 * peak_sum / peak_n)
            if at_border:
                if prof[k] >= thr_hit:
                    return "wire cut by the image border"
                break
            if prof[k] < thr_hit:
                misses += 1
                if misses > 1:
                    break
                just_missed = True
                pu, pv = qu, qv
                continue
            # re-centre on the darkness centroid within sel_half of the darkest sample
            wgt = [(max(prof[j] - 0.5 * thr, 0.0), offs[j]) for j in windows[k]]
            c = sum(wt * o for wt, o in wgt) / max(sum(wt for wt, _ in wgt), 1e-12)
            nu, nv = qu - c * tv, qv + c * tu
            lu, lv = pts[-1]
            if just_missed:
                # a ridge found again after a miss: accept it only if the darkness does not drop to half the
                # wire's between the two points (a real gap: a stain or debris in line with the tip)
                if _gap_darkness(dark, (lu, lv), (nu, nv), (tu, tv)) < 0.5 * peak_sum / peak_n:
                    break
                just_missed = False
            peak_sum += prof[k]
            peak_n += 1
            du, dv = nu - lu, nv - lv
            dn = (du * du + dv * dv) ** 0.5
            if dn < 1e-9:
                break
            du, dv = du / dn, dv / dn
            if du * tu + dv * tv < 0.5:
                return "ambiguous: the ridge turns sharply"
            tu, tv = tu + du, tv + dv
            tn = (tu * tu + tv * tv) ** 0.5
            tu, tv = tu / tn, tv / tn
            pts.append((nu, nv))
            pu, pv = nu, nv
            if len(pts) > 4 and tube[int(round(pv)), int(round(pu))]:
                return "ambiguous: the wire runs back into the tube"
        else:
            return "ambiguous: the ridge does not end"
        pts = np.array(pts)
        if len(pts) < 3:
            return "wire too short"
        return pts

    @staticmethod
    def _resample(pts, spacing):
        """Points every ``spacing`` [px] of arc length along the polyline ``pts`` (K x 2, [px])."""
        cum = _arc_lengths(pts)
        s = np.arange(0.0, cum[-1] + 1e-9, spacing)
        out = np.empty((len(s), 2))
        out[:, 0] = np.interp(s, cum, pts[:, 0])
        out[:, 1] = np.interp(s, cum, pts[:, 1])
        return out

    @staticmethod
    def _normals(pts):
        """Unit normals (K x 2, the tangent turned by +90 deg in (u, v)) of the polyline ``pts`` [px]: tangents
        by the derivative-of-Gaussian kernel (edges replicated), or central differences for <= 5 points."""
        if len(pts) > 5:  # u and v as the two rows of an image, filtered along the rows
            du, dv = cv2.filter2D(np.ascontiguousarray(pts.T), -1, _DG_CORR, borderType=cv2.BORDER_REPLICATE)
        else:
            du, dv = np.gradient(pts, axis=0).T
        n = np.maximum(np.hypot(du, dv), 1e-12)
        return np.stack([-dv / n, du / n], axis=1)

    def _refine(self, dark_raw, raw, pts, spacing=2.0, face=None, edges=True):
        """Sub-pixel centres across the ridge at ``spacing`` [px] along the current centreline (class docstring,
        step 5): the wire's edge pair in ``raw`` (the grey ROI) where it is found (``edges`` True), else the
        darkness centroid in ``dark_raw`` (D = 1 - I / background, the same ROI).

        ``face`` = (point, direction along the wire) of the tube's end face, or None: with it, each profile is
        shortened so that it stays >= 2.5 px in front of the face (the blurred face would otherwise pull the
        centroids of points close to it, by a few tenths of a pixel at 3 px from the face on strongly bent wires);
        points whose profile would be shorter than the wire's radius + 2 px are dropped."""
        pts = self._resample(pts, spacing)
        nrm = self._normals(pts)
        short = None
        if face is not None:
            dist = pts @ face[1] - (float(face[0] @ face[1]) + 2.5)
            slope = np.abs(nrm @ face[1])
            lim = np.minimum(self._profile_half, dist / np.maximum(slope, 1e-6))
            ok = lim >= self.wire_radius_px + 2.0
            if not ok.all():
                pts, nrm, lim = pts[ok], nrm[ok], lim[ok]
            short = np.nonzero(lim < self._profile_half)[0]
        prof = _profiles(dark_raw, pts, nrm, self._profile_offs)
        c = self._centroids(prof, self._full_baseline)
        if short is not None and short.size:  # the few profiles shortened by the face, one operator each
            c[short] = self._centroids(prof[short], _baseline_operator(self._profile_offs, lim[short]))
        # the wire's own two edges in the raw image where they fit in the profile (_edge_pair_centres: a wire along
        # a background edge); the centroid on the stent (too wide) and on profiles shortened by the face
        if edges:
            ce, ok = _edge_pair_centres(_profiles(raw, pts, nrm, self._profile_offs), self._profile_offs,
                                        2.0 * self.wire_radius_px)
            if short is not None and short.size:
                ok[short] = False
            c = np.where(ok, ce, c)
        return pts + c[:, None] * nrm

    def _centroids(self, prof, op):
        """Darkness centroids [px along the normal] of the profiles ``prof`` (N x K float32, sampled at
        ``self._profile_offs``): the darkness above the baseline (``op`` from :func:`_baseline_operator`),
        clipped at 0, is the weight.  A profile with nothing darker than its baseline gives 0."""
        wgt = np.maximum(prof @ op if op.ndim == 2 else np.einsum("ij,ijk->ik", prof, op), 0.0)
        moments = wgt @ self._profile_moments  # sum(w o), sum(w)
        return np.where(moments[:, 1] > 0, moments[:, 0] / np.maximum(moments[:, 1], 1e-12), 0.0)

    def _observations(self, dark_raw, raw, body, origin, edir, en, face_nrm, start=3.0, count=10):
        """The centreline for the exact fit: ``body`` (points >= 4 px beyond the end face) continued back to
        ``start`` [px] from the face along a quadratic y(x) of its first ``count`` points in the face frame
        (origin on the face, x along ``edir``), resampled at 1 px and re-centred on the ridge (once).  Starting 1.5 px
        instead of 4-6 px from the face shortens the fit's extrapolation to A, which dominates the exit-angle
        error of short wires (ctr_sim.vision_eval's evaluation frames show it)."""
        first = body[:count] - origin
        x, y = first @ edir, first @ en
        if len(x) >= 4 and x[0] > start + 1.0:
            c = _lstsq(x[:, None] ** np.arange(3), y)
            xs = np.arange(start, x[0] - 0.5, 1.0)
            ext = origin + xs[:, None] * edir + (c[0] + c[1] * xs + c[2] * xs**2)[:, None] * en
            body = np.vstack([ext, body])
        # one pass: the edge pairs land on the wire from any start within the core window.  The centroids' three
        # passes (a centroid over a shortened profile only moves part of the way) bought little with them and
        # cost 1.3 ms, over issue 5's 5 ms goal: evaluation frames, seeds 1 / 3, tip 0.023 / 0.050 deg and exit
        # 0.16 / 0.25 deg with one pass; 0.023 / 0.050 and 0.16 / 0.22 deg with three
        body = self._refine(dark_raw, raw, body, spacing=1.0, face=(origin, face_nrm))
        return body

    def _exit_and_tip(self, f, dark_raw, fine, extend=True, axial_load=True, hole_hint=None):
        """Exit face A, tip B, their tangents, the final centreline (A..B), the fit residual [px] and the hole
        (H [px] and the straight length H..B [px], or None when no kink was fitted); hole_hint: H [px, ROI]."""
        tip = self._tip_face(dark_raw, fine)
        if isinstance(tip, str):
            return tip
        fine, b_guess, tdir, nrm = tip
        # centred once more along the trimmed centreline: the march's last point, re-centred on the tip face's
        # blur, can kink the first one by up to 0.8 px and tilt the normals of the points before it; re-centring
        # halves the tip angle's scatter over noise on a free wire with the stent up to its tip
        fine = self._refine(dark_raw, f, fine)
        if len(fine) < 6:
            return "wire too short"
        along_fine = (fine - b_guess) @ tdir
        face = self._exit_face(f, fine)
        if isinstance(face, str):
            return face
        s_face, edir, en, face_dir, face_nrm = face
        # ---- local fits ---------------------------------------------------------------------------------------
        along0 = (fine - fine[0]) @ edir
        skip = 4.0 + 0.0 * self.wire_radius_px
        local = self._local_exit_fit(fine, along0, s_face, edir, en, skip)
        if isinstance(local, str):
            return local
        a_uv, t_exit, resid_e, origin_e = local
        b_uv, t_tip, resid_t = self._local_tip_fit(fine, b_guess, tdir, nrm)
        body = fine[(along0 > s_face) & (along_fine < -3.0)]
        resid = max(resid_e, resid_t)
        # ---- global fit of the exact tip-loaded cantilever (elastica) for the exit -------------------------------
        obs = self._observations(dark_raw, f, fine[along0 >= s_face + skip], origin_e, edir, en, face_nrm,
                                 start=3.0 if extend else skip)
        if len(obs) > 120:  # long wires: every 2nd point beyond the first 30 px (half the fit's cost)
            obs = np.vstack([obs[:30], obs[30::2]])
        th_e0, th_t0 = float(np.arctan2(t_exit[1], t_exit[0])), float(np.arctan2(t_tip[1], t_tip[0]))
        fit = _elastica_fit(obs, origin_e, face_dir, th_e0, b_uv, th_t0, axial=axial_load)
        kink = None if axial_load or fit is None else _kinked_fit(obs, origin_e, face_dir, th_e0, b_uv, th_t0, fit,
                                                                  hint=hole_hint)
        hole = None
        if kink is not None:
            a_uv, th0, thl, resid_g, h_uv, straight = kink
            hole = (h_uv, straight)
            t_exit = np.array([np.cos(th0), np.sin(th0)])
            t_tip = np.array([np.cos(thl), np.sin(thl)])
            resid = resid_g
        elif fit is not None and fit[4] < 0.25:
            a_uv, th0, thl, _, resid_g = fit
            t_exit = np.array([np.cos(th0), np.sin(th0)])
            t_tip = np.array([np.cos(thl), np.sin(thl)])
            resid = max(resid_g, resid_t)
        cl = np.vstack([a_uv, body, b_uv])
        return a_uv, t_exit, b_uv, t_tip, cl, resid, hole

    def _tip_face(self, dark_raw, fine):
        """Step 6, B: (the centreline ``fine`` [px, ROI] trimmed to 3 px short of the tip face, B's first guess,
        the tip direction, its normal), or the reason it was not found: the half-way crossing of the darkness
        along the wire axis (and two lines 0.6 px to either side, averaged) at its flat tip."""
        cum = _arc_lengths(fine)
        # provisional tip direction from the last 12 px (the free tip is straight: no moment there); a longer
        # chord of a bent wire tilts the axial line off the centreline and finds the tip face early
        i_tip = min(int(np.searchsorted(cum, cum[-1] - 12.0)), max(len(fine) - 4, 0))  # at least 4 points
        tdir = _unit(fine[-1] - fine[i_tip])
        ta = self._tip_axis
        nrm = np.array([-tdir[1], tdir[0]])
        p_end = fine[-1]
        axial = _profiles(dark_raw, p_end + np.array([[-0.6], [0.0], [0.6]]) * nrm, tdir, ta).mean(axis=0)
        plateau = _median(axial[(ta >= -12.0) & (ta <= -6.0)])
        if plateau <= 0:
            return "no contrast at the wire tip"
        below = np.nonzero((axial < 0.5 * plateau) & (ta > -6.0))[0]
        if below.size == 0:
            return "wire tip not found"
        j = below[0]
        a0, a1 = axial[j - 1], axial[j]
        t_cross = ta[j - 1] + (a0 - 0.5 * plateau) / max(a0 - a1, 1e-12) * (ta[j] - ta[j - 1])
        # keep centreline points short of the tip face, then put B on the local tip fit
        b_guess = p_end + t_cross * tdir
        along_b = (fine - b_guess) @ tdir
        keep = along_b < -3.0
        fine = fine[keep]
        if len(fine) < 2:
            return "wire too short"
        return fine, b_guess, tdir, nrm

    def _exit_face(self, f, fine):
        """Step 6, A: (the face's position s_face [px] along the exit direction from fine[0], the exit direction
        edir, its normal en, the face's direction and its normal towards the wire), or the reason it was not
        found: the half-way crossing between tube and background levels on two lines parallel to the wire (one
        each side, outside the wire but inside the tube); the line through both crossings is the face."""
        cum = _arc_lengths(fine)
        # the exit direction from the chord over the first 12 px (at least to the next point)
        i_first = max(int(np.searchsorted(cum, min(12.0, cum[-1]), side="right")) - 1, 1)
        edir = _unit(fine[i_first] - fine[0])
        en = np.array([-edir[1], edir[0]])
        off_line = self.wire_radius_px + 5.5
        sa = self._face_axis
        # the two lines' profiles (rows), each smoothed along itself (sigma 2 samples, OpenCV's 17 taps)
        lines = cv2.GaussianBlur(_profiles(f, fine[0] + np.array([[-1.0], [1.0]]) * off_line * en, edir, sa),
                                 (17, 1), 2.0)
        cross = []
        for prof in lines:
            lo_lvl, hi_lvl = _median(prof[:12]), _median(prof[-12:])
            if hi_lvl - lo_lvl < 5.0:
                return "tube end face not found"
            mid = 0.5 * (lo_lvl + hi_lvl)
            # last dark -> bright transition before the bright side
            idx = np.nonzero((prof[:-1] <= mid) & (prof[1:] > mid))[0]
            if idx.size == 0:
                return "tube end face not found"
            i = idx[-1]
            cross.append(sa[i] + (mid - prof[i]) / max(prof[i + 1] - prof[i], 1e-12) * (sa[i + 1] - sa[i]))
        s_face = 0.5 * (cross[0] + cross[1])
        # the face line through both crossings (it is square to the tube, not to the wire: exit tilt, bend)
        face_dir = _unit((cross[1] - cross[0]) * edir + 2.0 * off_line * en)
        face_nrm = np.array([face_dir[1], -face_dir[0]]) * np.sign(face_dir @ en)
        return s_face, edir, en, face_dir, face_nrm

    def _local_exit_fit(self, fine, along0, s_face, edir, en, skip):
        """Step 7's initial guess at A: (A [px], the exit tangent, the fit's rms residual [px], the face's point on
        the wire's exit line), or the reason there are too few points: a cubic (a line when short) y(x) over the
        first ``exit_fit_length`` beyond ``skip`` px from the face (x along edir)."""
        sel_e = (along0 >= s_face + skip) & (along0 <= s_face + self.exit_fit_px)
        if np.count_nonzero(sel_e) < 6:
            sel_e = along0 >= s_face + skip
            sel_e &= np.cumsum(sel_e) <= 12
        if np.count_nonzero(sel_e) < 4:
            return "wire too short for the exit fit"
        origin_e = fine[0] + s_face * edir
        loc = fine[sel_e] - origin_e
        xe, ye = loc @ edir, loc @ en
        deg = 3 if np.count_nonzero(sel_e) >= 10 and xe.max() > 20 else 1
        ae = xe[:, None] ** np.arange(deg + 1)
        ce = _lstsq(ae, ye)
        a_uv = origin_e + ce[0] * en
        t_exit = _unit(edir + ce[1] * en)
        resid_e = float(np.sqrt(np.mean((ae @ ce - ye) ** 2)))
        return a_uv, t_exit, resid_e, origin_e

    def _local_tip_fit(self, fine, b_guess, tdir, nrm):
        """Step 7's initial guess at B: (B [px], the tip tangent, the fit's rms residual [px]) from y = a + b t +
        c t^3 about the tip (zero curvature at the free end; a line when short) over the last ``tip_fit_length``."""
        along_t = (fine - b_guess) @ tdir
        sel_t = along_t >= -self.tip_fit_px
        if np.count_nonzero(sel_t) < 4:
            sel_t = np.arange(len(fine)) >= len(fine) - 4
        loc = fine[sel_t] - b_guess
        xt, yt = loc @ tdir, loc @ nrm
        if np.count_nonzero(sel_t) >= 10 and -xt.min() > 20:
            A = np.stack([np.ones_like(xt), xt, xt**3], axis=1)
        else:
            A = np.stack([np.ones_like(xt), xt], axis=1)
        ct = _lstsq(A, yt)
        b_uv = b_guess + ct[0] * nrm
        t_tip = _unit(tdir + ct[1] * nrm)
        resid_t = float(np.sqrt(np.mean((A @ ct - yt) ** 2)))
        return b_uv, t_tip, resid_t


KINK_MIN_STRAIGHT_PX = 30.0   # the straight end beyond the hole must be this long [px] to be fitted as a line
KINK_MAX_SSE_RATIO = 0.3     # ... and explain the centreline with at most this fraction of one elastica's misfit
KINK_HINT_WINDOW = 4          # with the previous frame's hole: this many observed points either side of it [count]
KINK_HINT_MAX_PX = 10.0       # ... used when the wire passes within this distance of it [px]
KINK_GRID = 8                 # without a usable hint: this many kink positions spread over the candidates, then a
                              # descent to the misfit's local minimum from the best of them [count]


def _kink_trial(pts, obs, k, face_point, face_dir, theta_init, tip_theta_init):
    """(SSE [px^2], A, theta_A, the line's unit direction) with the kink at obs[k] (_kinked_fit): the elastica
    without axial load from the face to obs[k], the total-least-squares line through pts[k:] (the observed points
    and the tip); None when the elastica fit fails."""
    line = pts[k:]
    c = line.mean(axis=0)
    _, sv, vt = np.linalg.svd(line - c, full_matrices=False)
    u = vt[0] * np.sign(vt[0] @ (line[-1] - line[0]))
    sse_line = float(sv[1] ** 2) if len(sv) > 1 else 0.0
    f = _elastica_fit(obs[:k + 1], face_point, face_dir, theta_init, obs[k], tip_theta_init, axial=False)
    if f is None:
        return None
    return f[4] ** 2 * (k + 1) + sse_line, f[0], f[1], u


def _kinked_fit(obs, face_point, face_dir, theta_init, tip, tip_theta_init, whole, hint=None):
    """The wire through a hole H with its end fed on into the channel (not in the seeds): the exact elastica without
    axial load from the face to H (H its load point), a straight line from H to the tip B beyond it. The kink's
    position is searched over the observed points: with ``hint`` (H of the previous frame [px], same pixel frame as
    obs: the hole is fixed in the tissue, so it stays put in the picture) the KINK_HINT_WINDOW points either side of
    the observation nearest to it, kept when the best one lies inside the window; else (no hint, a hint more than
    KINK_HINT_MAX_PX from the wire, or a minimum on the window's edge) a grid of KINK_GRID, then a descent from the
    best of them. Inside the hint's window the search descends from the point nearest the hint to a local minimum of
    the misfit (``descend``). Returns (A [px], theta_A, theta_B [rad, pixel frame], rms residual [px], H [px], the
    straight part's length H..B [px]) when the line is at least KINK_MIN_STRAIGHT_PX long and the two explain the
    points with at most KINK_MAX_SSE_RATIO of ``whole``'s (the one-elastica fit, _elastica_fit's return) squared
    misfit; else None. The turn at H may be small (the cantilever's end tangent meets the channel within a degree
    once the wire is fed): what one elastica cannot follow is its moment, which vanishes at H and stays zero along
    the straight part, not at the tip B."""
    pts = np.vstack([obs, tip[None, :]])
    s = _arc_lengths(pts)
    n_obs = len(obs)
    sse_whole = whole[4] ** 2 * n_obs
    cands = np.nonzero((s[:n_obs] <= s[-1] - KINK_MIN_STRAIGHT_PX) & (np.arange(n_obs) >= 8))[0]
    if cands.size == 0:
        return None

    results = {}

    def best_of(ks):
        for k in ks:
            if int(k) not in results:
                results[int(k)] = _kink_trial(pts, obs, int(k), face_point, face_dir, theta_init, tip_theta_init)
        return min((int(k) for k in ks if results[int(k)] is not None), key=lambda k: results[k][0], default=None)

    def sse_of(k):
        r = results.get(int(k))
        return math.inf if r is None else r[0]

    def descend(ks, j):
        """From ks[j], step to the better neighbour while it lowers the misfit: the window's minimum in 2-5
        fits where the misfit falls towards it (near the last frame's hole it does), not all of them."""
        best_of(ks[j:j + 1])
        while True:
            nbrs = [m for m in (j - 1, j + 1) if 0 <= m < len(ks)]
            best_of(ks[nbrs])
            m = min(nbrs, key=lambda q: sse_of(ks[q]), default=j)
            if sse_of(ks[m]) >= sse_of(ks[j]):
                break
            j = m
        return None if math.isinf(sse_of(ks[j])) else int(ks[j])

    best = None
    if hint is not None and np.all(np.isfinite(hint)):
        d = np.hypot(*(obs[cands] - np.asarray(hint, float)).T)
        i = int(np.argmin(d))
        if d[i] <= KINK_HINT_MAX_PX:
            lo = max(i - KINK_HINT_WINDOW, 0)
            window = cands[lo: i + KINK_HINT_WINDOW + 1]
            best = descend(window, i - lo)
            # a minimum on the window's edge (not the candidates' own end) means the hint was off: search it all
            if best is not None and ((best == window[0] and window[0] != cands[0])
                                     or (best == window[-1] and window[-1] != cands[-1])):
                best = None
    if best is None:
        best = best_of(np.unique(cands[np.linspace(0, cands.size - 1, min(KINK_GRID, cands.size)).astype(int)]))
        if best is None:
            return None
        best = descend(cands, int(np.searchsorted(cands, best)))
        if best is None:
            return None
    sse, a_uv, th0, u = results[best]
    if sse > KINK_MAX_SSE_RATIO * sse_whole:
        return None
    return a_uv, th0, float(math.atan2(u[1], u[0])), math.sqrt(sse / len(pts)), obs[best].copy(), float(s[-1] - s[best])


def _elastica_fit(obs, face_point, face_dir, theta_init, tip, tip_theta_init=None, iters=10, axial=True):
    """Fit the exact tip-loaded cantilever (no tip moment) to an observed centreline; pixel frame throughout.

    Model (seed 000 Appendix, eq. A1 with only a tip force F; Howell's elastica): the bending moment at r(s) is
    (B - r(s)) x F, so EI theta'(s) is linear in the moment arm B - r(s) and vanishes at the tip B.  Taking the
    arms from the observed points, theta(s) = theta0 + alpha I_t(s) + beta I_n(s) (I_t, I_n the integrated
    arms along and across the A-B chord, i.e. the transverse and axial parts of F / EI) is linear in
    (theta0, alpha, beta) and r(s) = r0 + int_0^s (cos theta, sin theta) ds.  Gauss-Newton on the five
    parameters (r0 [2], theta0, alpha, beta) against the observed points (at their arc lengths) and the tip B.

    The model's start r0 is free (not pinned to ``face_point``): pinning it makes the arc length from the face to the
    first observation a hard constraint, so a 0.25 px error of the found face turns into degrees of exit angle on short,
    bent wires (on the evaluation frames of ctr_sim.vision_eval, about three times the RMS error of the free start).
    Instead the model's start tangent is intersected with the face line (``face_point`` + c ``face_dir``) and the angle
    is taken there, so a face error delta only costs kappa(A) delta.  The moment arm at s = 0 is the first observation
    extrapolated back to the face along the first chord (not the first observation itself, which would bias the exit
    curvature on short wires).

    obs : K x 2 centreline points [px] from near A towards B; face_point, face_dir : the tube's end-face line;
    theta_init : initial exit angle [rad, pixel frame, atan2(dv, du)]; tip : B [px]; tip_theta_init : initial tip
    angle [rad, pixel frame] or None (the start then has no load; with it, the transverse load that turns one into
    the other: a Gauss-Newton step fewer on most frames); axial : False fixes beta (the load along the chord) at 0
    and fits the other four parameters.
    Returns (A [px], theta_A, theta_B [rad, pixel frame], params, rms residual [px]) or None.
    Compiled (src/wire_fit.cpp, the GIL released): the kinked fit runs it about ten times a frame.
    """
    t = math.nan if tip_theta_init is None else float(tip_theta_init)
    return _wire_fit.elastica_fit(np.asarray(obs, float), np.asarray(face_point, float), np.asarray(face_dir, float),
                                  float(theta_init), np.asarray(tip, float), t, int(iters), bool(axial))
