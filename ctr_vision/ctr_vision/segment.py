"""Guide-wire segmentation in side-view microscope images (pure numpy/OpenCV, no rclpy).

Image conventions (shared with ``ctr_sim.render``, which imports :class:`Calibration` from here):

* Images are mono8 ``numpy.ndarray`` of shape (H, W), dtype uint8, row index v (downwards), column index u
  (to the right); pixel centres sit at integer (u, v).
* Frame O (DESIGN.md "Robot model"): x_O along the support tube (insertion direction), y_O the bending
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

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["Calibration", "GuideWireSegmenter", "SegmentationResult"]


def _finite_array(value, name, shape_tail=None):
    arr = np.asarray(value, dtype=float)
    if shape_tail is not None and (arr.ndim < 1 or arr.shape[-1] != shape_tail):
        raise ValueError(f"{name} must have a last dimension of {shape_tail}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN/inf)")
    return arr


@dataclass(frozen=True)
class Calibration:
    """Microscope calibration between frame O [m] and image pixels (DESIGN.md ``ctr_vision.segment``).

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
    """

    valid: bool
    confidence: float = 0.0
    reason: str = ""
    exit_angle: float | None = None
    tip_angle: float | None = None
    exit: np.ndarray | None = None
    tip: np.ndarray | None = None
    centerline: np.ndarray | None = None
    debug: dict = field(default_factory=dict, repr=False)


def _invalid(reason: str, **debug) -> SegmentationResult:
    return SegmentationResult(valid=False, confidence=0.0, reason=reason, debug=debug)


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of img at float pixel coordinates (u, v) (any shape); borders replicate."""
    shp = np.shape(u)
    mu = np.ascontiguousarray(np.asarray(u, np.float32).reshape(1, -1))
    mv = np.ascontiguousarray(np.asarray(v, np.float32).reshape(1, -1))
    out = cv2.remap(img, mu, mv, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(shp)


# derivative-of-Gaussian kernel, sigma 2 samples, truncated at 4 sigma (= scipy gaussian_filter1d(order=1), for
# np.convolve: reversed x), used for the centreline tangents
_DG_HALF = 8
_DG_KERNEL = (lambda x: (x * np.exp(-0.5 * (x / 2.0) ** 2)) / np.sum(x * x * np.exp(-0.5 * (x / 2.0) ** 2)))(
    np.arange(_DG_HALF, -_DG_HALF - 1, -1.0))


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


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

    1. Background normalisation: grey closing with a square kernel wider than the stent removes the wire and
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
    5. Sub-pixel centreline: darkness-weighted centroids across the ridge along normals (bilinear samples,
       linear baseline between the profile's two ends subtracted), two passes at 2 px spacing; for the fit,
       the centreline is continued to 3 px from the end face and re-centred three times at 1 px spacing with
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
        self._close_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        self._ring_inner = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
        self._ring_outer = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (11, 11))
        self._step = max(2.0, 2.0 * self.wire_radius_px)
        self._half_profile = max(4.0, self.stent_radius_px + 2.0)

    # ------------------------------------------------------------------------------------------------------
    def segment(self, image: np.ndarray) -> SegmentationResult:
        """Segment one frame.  ``image``: (H, W) uint8 mono8 numpy array; anything else -> ValueError."""
        if not isinstance(image, np.ndarray):
            raise ValueError(f"image must be a numpy array, got {type(image).__name__}")
        if image.dtype != np.uint8:
            raise ValueError(f"image must be mono8 (dtype uint8), got dtype {image.dtype}")
        if image.ndim != 2:
            raise ValueError(f"image must be 2-D (H, W) mono8, got shape {image.shape}")
        h, w = image.shape
        if h < 32 or w < 32:
            raise ValueError(f"image must be at least 32 x 32 px, got {w} x {h}")
        cal = self.calibration
        # ---- detection at half resolution (full-res pixel u <-> half-res u / 2 - 0.25) -------------------------
        hw, hh = w // 2, h // 2
        small = cv2.resize(image, (hw, hh), interpolation=cv2.INTER_AREA).astype(np.float32)
        gs = cv2.GaussianBlur(small, (0, 0), 0.7)
        bgs = cv2.morphologyEx(gs, cv2.MORPH_CLOSE, self._close_kernel, borderType=cv2.BORDER_REPLICATE)
        np.maximum(bgs, 1.0, out=bgs)
        dark = 1.0 - gs / bgs  # >= 0 because the closing is extensive

        # -- tube mask: the closed image is dark on the (wide) tubes relative to its large-scale bright level
        tiny = cv2.resize(bgs, (max(hw // 4, 4), max(hh // 4, 4)), interpolation=cv2.INTER_AREA)
        bright = cv2.resize(cv2.dilate(tiny, np.ones((9, 9), np.uint8)), (hw, hh), interpolation=cv2.INTER_LINEAR)
        tube_dark = 1.0 - bgs / np.maximum(bright, 1.0)
        x_dir = cal.angle_to_pixel_direction(0.0)
        probe = (np.asarray(cal.origin_px) - 8.0 * x_dir) / 2.0 - 0.25
        pu, pv = int(round(probe[0])), int(round(probe[1]))
        if not (0 <= pu < hw and 0 <= pv < hh):
            return _invalid("support tube end (frame O origin) is outside the image")
        d_inst = float(np.median(tube_dark[max(pv - 1, 0):pv + 2, max(pu - 1, 0):pu + 2]))
        if d_inst < 0.08:
            return _invalid(f"no dark support tube at frame O's origin (darkness {d_inst:.3f})")
        tube_bin = (tube_dark > 0.5 * d_inst).astype(np.uint8)
        _, labels = cv2.connectedComponents(tube_bin, connectivity=8)
        lab_o = labels[pv, pu]
        if lab_o == 0:
            return _invalid("support tube not found at frame O's origin")
        tube = (labels == lab_o).astype(np.uint8)

        # -- wire candidates --------------------------------------------------------------------------------------
        sub = dark[::3, ::3]
        med = float(np.median(sub))
        noise = 1.4826 * float(np.median(np.abs(sub - med)))
        thr = max(0.06, med + 6.0 * noise)
        near_tube = cv2.dilate(tube, self._ring_inner) > 0
        wire_bin = (dark > thr).astype(np.uint8)
        wire_bin[near_tube] = 0
        n_c, comp, stats, _ = cv2.connectedComponentsWithStats(wire_bin, connectivity=8)
        ring = (cv2.dilate(tube, self._ring_outer) > 0) & ~near_tube
        touching = np.unique(comp[ring & (comp > 0)])
        if touching.size == 0:
            return _invalid("no wire leaving the tube", threshold=thr)
        areas = stats[touching, cv2.CC_STAT_AREA]
        order = np.argsort(areas)[::-1]
        main = int(touching[order[0]])
        min_area = 0.25 * self.min_wire_px * self.wire_radius_px
        if areas[order[0]] < min_area:
            return _invalid("no wire leaving the tube (only small dark blobs)", threshold=thr)
        if len(order) > 1 and areas[order[1]] > max(0.5 * areas[order[0]], min_area):
            return _invalid("ambiguous: two wire-like objects leave the tube", threshold=thr)
        x0, y0, bw, bh = stats[main, :4]
        cmask = comp[y0:y0 + bh, x0:x0 + bw] == main
        cr, cc = np.nonzero(cmask & ring[y0:y0 + bh, x0:x0 + bw])
        start = np.array([cc.mean() + x0, cr.mean() + y0])
        yy, xx = np.nonzero(cmask)
        pix = np.stack([xx + x0, yy + y0], axis=1).astype(float)
        dist0 = np.hypot(pix[:, 0] - start[0], pix[:, 1] - start[1])
        near = pix[(dist0 > 2.0) & (dist0 < 8.0)]
        if len(near) < 3:
            return _invalid("wire too short", threshold=thr)
        t0 = _unit(near.mean(axis=0) - start)

        # -- tracking (half resolution) ---------------------------------------------------------------------------
        march = self._march(dark, tube, start, t0, thr)
        if isinstance(march, str):
            return _invalid(march, threshold=thr)
        pts = 2.0 * march + 0.5  # back to full resolution

        # ---- full-resolution work in a region of interest around the wire -----------------------------------
        pad = int(np.ceil(self._half_profile + 20))
        lo = np.maximum(np.floor(pts.min(axis=0)).astype(int) - pad, 0)
        hi = np.minimum(np.ceil(pts.max(axis=0)).astype(int) + pad, [w - 1, h - 1])
        roi = image[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1].astype(np.float32)
        v_idx, u_idx = np.mgrid[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1].astype(np.float32)
        bg_roi = cv2.remap(bgs, u_idx * 0.5 - 0.25, v_idx * 0.5 - 0.25, cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
        dark_raw = 1.0 - roi / bg_roi
        off = lo.astype(float)
        fine = self._refine(dark_raw, pts - off)
        fine = self._refine(dark_raw, fine)
        peak = float(np.median(_bilinear(dark, march[:, 0], march[:, 1])))
        cnr = peak / max(noise, 1e-3)
        res = self._exit_and_tip(roi, dark_raw, fine, extend=cnr >= self.extend_min_cnr)
        if isinstance(res, str):
            return _invalid(res, threshold=thr)
        a_uv, t_exit, b_uv, t_tip, cl_uv, resid = res
        a_uv, b_uv, cl_uv = a_uv + off, b_uv + off, cl_uv + off
        length = float(np.sum(np.linalg.norm(np.diff(cl_uv, axis=0), axis=1)))
        if length < self.min_wire_px:
            return _invalid("wire too short", threshold=thr)
        m = self.border_margin_px + self.wire_radius_px
        if b_uv[0] < m or b_uv[1] < m or b_uv[0] > w - 1 - m or b_uv[1] > h - 1 - m:
            return _invalid("wire cut by the image border")
        conf = float(np.clip((cnr - 3.0) / 12.0, 0.0, 1.0) * np.clip(1.0 - resid / 0.5, 0.0, 1.0))
        return SegmentationResult(
            valid=True, confidence=conf, reason="",
            exit_angle=float(cal.pixel_direction_to_angle(t_exit)),
            tip_angle=float(cal.pixel_direction_to_angle(t_tip)),
            exit=cal.to_frame(a_uv), tip=cal.to_frame(b_uv), centerline=cal.to_frame(cl_uv),
            debug=dict(threshold=thr, noise=noise, fit_residual_px=resid, peak=peak))

    # ------------------------------------------------------------------------------------------------------
    def _march(self, dark, tube, start, t0, thr):
        """Follow the ridge of ``dark`` (half resolution) from ``start`` along ``t0``.

        Returns K x 2 (u, v) half-resolution points, or a reason string (cut by the border, ambiguous)."""
        h, w = dark.shape
        step = 6.0
        offs = np.arange(-4.0, 4.01, 1.0)
        sel_half = 1.6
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
            if qu < margin or qv < margin or qu > w - 1 - margin or qv > h - 1 - margin:
                # shorten the step to end on the margin; the wire is cut only if the ridge is still there
                lim_u = ((margin - pu) / tu if tu < 0 else (w - 1 - margin - pu) / tu) if tu != 0 else np.inf
                lim_v = ((margin - pv) / tv if tv < 0 else (h - 1 - margin - pv) / tv) if tv != 0 else np.inf
                st = min(lim_u, lim_v)
                if st < 0.5:
                    return "wire cut by the image border"
                qu, qv = pu + st * tu, pv + st * tv
                at_border = True
            else:
                at_border = False
            su = qu - offs * tv
            sv = qv + offs * tu
            # bilinear samples (all inside: the margin keeps q and the profile within the image +- 4 px)
            su = np.clip(su, 0.0, w - 1.001)
            sv = np.clip(sv, 0.0, h - 1.001)
            iu = su.astype(np.intp)
            iv = sv.astype(np.intp)
            fu = su - iu
            fv = sv - iv
            prof = ((dark[iv, iu] * (1 - fu) + dark[iv, iu + 1] * fu) * (1 - fv)
                    + (dark[iv + 1, iu] * (1 - fu) + dark[iv + 1, iu + 1] * fu) * fv)
            k = int(np.argmax(prof))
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
            sel = np.abs(offs - offs[k]) <= sel_half
            wgt = np.maximum(prof[sel] - 0.5 * thr, 0.0)
            c = float(np.dot(wgt, offs[sel]) / max(float(wgt.sum()), 1e-12))
            nu, nv = qu - c * tv, qv + c * tu
            lu, lv = pts[-1]
            if just_missed:
                # a ridge found again after a miss: accept it only if the darkness does not drop to half the
                # wire's between the two points (a real gap: a stain or debris in line with the tip)
                gu = np.linspace(lu, nu, 25)[1:-1]
                gv = np.linspace(lv, nv, 25)[1:-1]
                gap = np.max([_bilinear(dark, gu + o * tv, gv - o * tu) for o in (-1.0, 0.0, 1.0)], axis=0)
                if float(gap.min()) < 0.5 * peak_sum / peak_n:
                    break
                just_missed = False
            peak_sum += float(prof[k])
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

    def _resample(self, pts, spacing):
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        s = np.arange(0.0, cum[-1] + 1e-9, spacing)
        return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1)

    def _normals(self, pts):
        if len(pts) > 5:
            padded = np.pad(pts, ((_DG_HALF, _DG_HALF), (0, 0)), mode="edge")
            tang = _unit(np.stack([np.convolve(padded[:, 0], _DG_KERNEL, mode="valid"),
                                   np.convolve(padded[:, 1], _DG_KERNEL, mode="valid")], axis=1))
        else:
            tang = _unit(np.gradient(pts, axis=0))
        return tang, np.stack([-tang[:, 1], tang[:, 0]], axis=1)

    def _refine(self, dark_raw, pts, spacing=2.0, face=None):
        """Sub-pixel centroids across the ridge at ``spacing`` [px] along the current centreline.

        ``face`` = (point, direction along the wire) of the tube's end face, or None: with it, each profile is
        shortened so that it stays >= 2.5 px in front of the face (the blurred face would otherwise pull the
        centroids of points close to it: measured 0.2-0.4 px at 3 px from the face on strongly bent wires);
        points whose profile would be shorter than the wire's radius + 2 px are dropped."""
        pts = self._resample(pts, spacing)
        _, nrm = self._normals(pts)
        half = self._half_profile + 1.0
        offs = np.arange(-half, half + 1e-9, 0.5)
        if face is not None:
            dist = (pts - face[0]) @ face[1] - 2.5
            slope = np.abs(nrm @ face[1])
            lim = np.minimum(half, dist / np.maximum(slope, 1e-6))
            ok = lim >= self.wire_radius_px + 2.0
            pts, nrm, lim = pts[ok], nrm[ok], lim[ok]
        else:
            lim = np.full(len(pts), half)
        su = pts[:, 0:1] + offs[None, :] * nrm[:, 0:1]
        sv = pts[:, 1:2] + offs[None, :] * nrm[:, 1:2]
        prof = _bilinear(dark_raw, su, sv)
        a = np.abs(offs)[None, :]
        edge = (a >= lim[:, None] - 1.5) & (a <= lim[:, None])
        # linear baseline between the two ends of the profile (a lateral gradient of the background - the
        # tube face's blurred darkness, a stain, the tissue edge - would otherwise shift the centroid)
        e_lo, e_hi = edge & (offs < 0)[None, :], edge & (offs > 0)[None, :]
        b_lo = (prof * e_lo).sum(axis=1) / np.maximum(e_lo.sum(axis=1), 1)
        b_hi = (prof * e_hi).sum(axis=1) / np.maximum(e_hi.sum(axis=1), 1)
        base = (0.5 * (b_lo + b_hi))[:, None] + (0.5 * (b_hi - b_lo) / lim)[:, None] * offs[None, :]
        inner = a <= lim[:, None] - 1.5
        wgt = np.maximum(prof - base, 0.0) * inner
        sw = wgt.sum(axis=1)
        c = (wgt * offs[None, :]).sum(axis=1) / np.maximum(sw, 1e-12)
        c = np.where(sw > 0, c, 0.0)
        return pts + c[:, None] * nrm

    def _observations(self, dark_raw, body, origin, edir, en, face_nrm, start=3.0, count=10):
        """The centreline for the exact fit: ``body`` (points >= 4 px beyond the end face) continued back to
        ``start`` [px] from the face along a quadratic y(x) of its first ``count`` points in the face frame
        (origin on the face, x along ``edir``), resampled at 1 px and re-centred on the ridge.  Starting 1.5 px
        instead of 4-6 px from the face shortens the fit's extrapolation to A, which dominates the exit-angle
        error of short wires (measured on the evaluation frames)."""
        first = body[:count] - origin
        x, y = first @ edir, first @ en
        if len(x) >= 4 and x[0] > start + 1.0:
            c = np.polynomial.polynomial.polyfit(x, y, 2)
            xs = np.arange(start, x[0] - 0.5, 1.0)
            ext = origin + xs[:, None] * edir + np.polynomial.polynomial.polyval(xs, c)[:, None] * en
            body = np.vstack([ext, body])
        # three passes: a centroid over a shortened profile only moves part of the way towards the ridge
        for _ in range(3):
            body = self._refine(dark_raw, body, spacing=1.0, face=(origin, face_nrm))
        return body

    def _exit_and_tip(self, f, dark_raw, fine, extend=True):
        """Exit face A, tip B, their tangents, the final centreline (A..B) and the fit residual [px]."""
        rw = self.wire_radius_px
        # ---- tip -------------------------------------------------------------------------------------------
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))])
        total = cum[-1]
        # provisional tip direction from the last 12 px (the free tip is straight: no moment there); a longer
        # chord of a bent wire tilts the axial line off the centreline and finds the tip face early
        sel_tip = cum >= total - 12.0
        if np.count_nonzero(sel_tip) < 4:
            sel_tip = np.arange(len(fine)) >= max(len(fine) - 4, 0)
        tip_pts = fine[sel_tip]
        tdir = _unit(tip_pts[-1] - tip_pts[0])
        ta = np.arange(-16.0, 30.0, 0.25)
        lat = np.array([-0.6, 0.0, 0.6])
        nrm = np.array([-tdir[1], tdir[0]])
        p_end = fine[-1]
        su = p_end[0] + ta[None, :] * tdir[0] + lat[:, None] * nrm[0]
        sv = p_end[1] + ta[None, :] * tdir[1] + lat[:, None] * nrm[1]
        axial = _bilinear(dark_raw, su, sv).mean(axis=0)
        plateau = float(np.median(axial[(ta >= -12.0) & (ta <= -6.0)]))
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
        if len(fine) < 6:
            return "wire too short"
        # ---- exit face (half-way crossing on two lines parallel to the wire) --------------------------------
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))])
        first = fine[cum <= min(12.0, cum[-1])]
        edir = _unit(first[-1] - first[0]) if len(first) > 1 else _unit(fine[1] - fine[0])
        en = np.array([-edir[1], edir[0]])
        off_line = rw + 5.5
        sa = np.arange(-14.0, 14.0, 0.25)
        cross = []
        for side in (-1.0, 1.0):
            su = fine[0, 0] + sa * edir[0] + side * off_line * en[0]
            sv = fine[0, 1] + sa * edir[1] + side * off_line * en[1]
            prof = cv2.GaussianBlur(_bilinear(f, su, sv).reshape(1, -1), (0, 0), 2.0).ravel()
            lo_lvl = float(np.median(prof[:12]))
            hi_lvl = float(np.median(prof[-12:]))
            if hi_lvl - lo_lvl < 5.0:
                return "tube end face not found"
            mid = 0.5 * (lo_lvl + hi_lvl)
            up = np.nonzero(prof > mid)[0]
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
        # ---- local fits ---------------------------------------------------------------------------------------
        along0 = (fine - fine[0]) @ edir
        skip = 4.0 + 0.0 * rw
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
        ce = np.polynomial.polynomial.polyfit(xe, ye, deg)
        a_uv = origin_e + ce[0] * en
        t_exit = _unit(edir + ce[1] * en)
        resid_e = float(np.sqrt(np.mean((np.polynomial.polynomial.polyval(xe, ce) - ye) ** 2)))
        # tip: y = a + b t + c t^3 about the tip (zero curvature at the free end)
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
        ct, *_ = np.linalg.lstsq(A, yt, rcond=None)
        b_uv = b_guess + ct[0] * nrm
        t_tip = _unit(tdir + ct[1] * nrm)
        resid_t = float(np.sqrt(np.mean((A @ ct - yt) ** 2)))
        body = fine[(along0 > s_face) & (along_b[keep] < -3.0)]
        resid = max(resid_e, resid_t)
        # ---- global fit of the exact tip-loaded cantilever (elastica) for the exit -------------------------------
        obs = self._observations(dark_raw, fine[along0 >= s_face + skip], origin_e, edir, en, face_nrm,
                                 start=3.0 if extend else skip)
        if len(obs) > 120:  # long wires: every 2nd point beyond the first 30 px (half the fit's cost)
            obs = np.vstack([obs[:30], obs[30::2]])
        fit = _elastica_fit(obs, origin_e, face_dir, float(np.arctan2(t_exit[1], t_exit[0])), b_uv)
        if fit is not None and fit[4] < 0.25:
            a_uv, th0, thl, _, resid_g = fit
            t_exit = np.array([np.cos(th0), np.sin(th0)])
            t_tip = np.array([np.cos(thl), np.sin(thl)])
            resid = max(resid_g, resid_t)
        cl = np.vstack([a_uv, body, b_uv])
        return a_uv, t_exit, b_uv, t_tip, cl, resid


def _cumtrapz(y: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """Cumulative trapezoid integral of y (K, ...) over the K - 1 steps ds, starting at 0."""
    out = np.empty_like(y)
    out[0] = 0.0
    np.cumsum(0.5 * (y[1:] + y[:-1]) * ds.reshape((-1,) + (1,) * (y.ndim - 1)), axis=0, out=out[1:])
    return out


def _elastica_fit(obs, face_point, face_dir, theta_init, tip, tip_weight=1.0, iters=10):
    """Fit the exact tip-loaded cantilever (no tip moment) to an observed centreline; pixel frame throughout.

    Model (seed 000 Appendix, eq. A1 with only a tip force F; Howell's elastica): the bending moment at r(s) is
    (B - r(s)) x F, so EI theta'(s) is linear in the moment arm B - r(s) and vanishes at the tip B.  Taking the
    arms from the observed points, theta(s) = theta0 + alpha I_t(s) + beta I_n(s) (I_t, I_n the integrated
    arms along and across the A-B chord, i.e. the transverse and axial parts of F / EI) is linear in
    (theta0, alpha, beta) and r(s) = r0 + int_0^s (cos theta, sin theta) ds.  Gauss-Newton on the five
    parameters (r0 [2], theta0, alpha, beta) against the observed points (at their arc lengths) and the tip B
    (weight ``tip_weight``).

    The model's start r0 is free (not pinned to ``face_point``): pinning it makes the arc length from the face
    to the first observation a hard constraint, so a 0.25 px error of the measured face turns into degrees of
    exit angle on short, bent wires (measured: RMS 1.7 deg vs 0.6 deg on the evaluation frames).  Instead the
    model's start tangent is intersected with the face line (``face_point`` + c ``face_dir``) and the angle is
    taken there, so a face error delta only costs kappa(A) delta.  The moment arm at s = 0 is the first
    observation extrapolated back to the face along the first chord (not the first observation itself, which
    would bias the exit curvature on short wires).

    obs : K x 2 centreline points [px] from near A towards B; face_point, face_dir : the tube's end-face line;
    theta_init : initial exit angle [rad, pixel frame, atan2(dv, du)]; tip : B [px].
    Returns (A [px], theta_A, theta_B [rad, pixel frame], params, rms residual [px]) or None."""
    if len(obs) < 4:
        return None
    seg = np.linalg.norm(np.diff(obs, axis=0), axis=1)
    t_first = _unit(obs[min(3, len(obs) - 1)] - obs[0])
    nf = np.array([-face_dir[1], face_dir[0]])
    tn = float(t_first @ nf)
    if abs(tn) < 0.5:  # the wire must leave the face at less than 60 deg from its normal
        return None
    s0 = max(float((obs[0] - face_point) @ nf) / tn, 0.0)
    s_obs = np.concatenate([[0.0], np.cumsum(seg)]) + s0
    s_tip = s_obs[-1] + float(np.linalg.norm(tip - obs[-1]))
    a0 = obs[0] - s0 * t_first
    knots = np.concatenate([[0.0], s_obs, [s_tip]])
    arms_k = np.vstack([a0, obs, tip[None, :]])
    # integration grid: the knots and their mid-points (the arms are linear in between)
    nk = len(knots)
    grid = np.empty(2 * nk - 1)
    grid[0::2], grid[1::2] = knots, 0.5 * (knots[1:] + knots[:-1])
    arms = np.empty((2 * nk - 1, 2))
    arms[0::2], arms[1::2] = arms_k, 0.5 * (arms_k[1:] + arms_k[:-1])
    idx = np.arange(2, 2 * nk - 2, 2)  # grid rows of the observations
    chord = _unit(tip - a0)
    rel = tip[None, :] - arms
    arm_t = rel @ chord
    arm_n = rel @ np.array([-chord[1], chord[0]])
    ds = np.diff(grid)
    scale = max(s_tip, 1.0) ** 2
    basis = np.stack([np.ones_like(grid), _cumtrapz(arm_t, ds) / scale, _cumtrapz(arm_n, ds) / scale], axis=1)
    n_obs = len(obs)
    p = np.array([a0[0], a0[1], theta_init, 0.0, 0.0])
    jac = np.zeros((2 * n_obs + 2, 5))
    jac[0::2, 0] = 1.0
    jac[1::2, 1] = 1.0
    jac[-2:, :2] *= tip_weight
    res = np.empty(2 * n_obs + 2)
    for _ in range(iters):
        th = basis @ p[2:]
        c, sn = np.cos(th), np.sin(th)
        integ = np.concatenate([np.stack([c, sn], axis=1), -sn[:, None] * basis, c[:, None] * basis], axis=1)
        cum = _cumtrapz(integ, ds)
        rows = np.concatenate([idx, [len(grid) - 1]])
        model = p[:2] + cum[rows, :2]
        target = np.vstack([obs, tip[None, :]])
        r = target - model
        r[-1] *= tip_weight
        res[:] = r.ravel()
        jac[0::2, 2:] = cum[rows, 2:5]
        jac[1::2, 2:] = cum[rows, 5:8]
        jac[-2:, 2:] *= tip_weight
        # normal equations with column scaling (5 x 5; cheaper than an SVD per iteration)
        col = np.sqrt(np.einsum("ij,ij->j", jac, jac)) + 1e-12
        js = jac / col
        try:
            dp = np.linalg.solve(js.T @ js, js.T @ res) / col
        except np.linalg.LinAlgError:
            return None
        p = p + dp
        if not np.all(np.isfinite(p)):
            return None
        if np.max(np.abs(dp[:2])) < 1e-4 and np.max(np.abs(dp[2:])) < 1e-7:
            break
    th = basis @ p[2:]
    rms = float(np.sqrt(np.mean(res[:-2] ** 2)))
    t0 = np.array([np.cos(th[0]), np.sin(th[0])])
    # intersect the model's start tangent with the face line: r0 + s t0 = face_point + c face_dir
    m = np.stack([t0, -face_dir], axis=1)
    if abs(np.linalg.det(m)) < 0.5:
        return None
    s_face, _ = np.linalg.solve(m, face_point - p[:2])
    kappa0 = (th[1] - th[0]) / max(ds[0], 1e-9)
    return p[:2] + s_face * t0, float(th[0] + kappa0 * s_face), float(th[-1]), p, rms
