"""Force sensing end to end: render loaded wires, segment them, estimate the tip force, compare with the truth.

    python -m ctr_sim.force_eval --frames 200 --seed 1 [--calibration-frames 40] [--json out.json]

Scenes come from ctr_sim.vision_eval.draw_frame (H3's generator: stage offset, angle-tube extension, the wire's
exit tilt and lateral offset in the bore, stent, tissue, vessel, renderer seed; renderer default defects).  Only
its wire is replaced by a loaded one in the seed's range (seed 000 Sec. 5): the robot's free length l_II
(robot.yaml wire_free_length), the exact shape of ctr_kinematics.beam.solve_cantilever for a relative tip angle
|theta_L| uniform in [5, 30] deg and a load direction from one of two families, alternately:
  "n_interval": n uniform in [tan 30 deg, tan 60 deg] (the seed's own interval), bending side random
                (a wire bent towards -y is the mirror image: n -> -n; the prior interval mirrors with it);
  "contact":    the load direction uniform in the friction cone (mu = 0.3) about a tissue surface normal
                (frame O, pointing from the surface towards the wire, drawn within 20 deg of -y_O), which the
                prior then knows.
Frames whose wire is not entirely inside the picture (8 px margin) are drawn again.

Each image is segmented by ctr_vision.segment.GuideWireSegmenter; the observation goes to the clamp frame at A
by ctr_force.sensing.observation_to_clamp_frame (the force node's conversion, written once), with l_II the true
free length (as the node takes it from measured_js), and estimate_force runs with the direction prior of its
family and the segmenter's measured noise: a separate calibration run (its own seed) measures the RMS normal
distance of the observed centreline points from the true wire in the clamp frame (the exit-angle error
included), the RMS error of the relative tip angle and the RMS tip position error, and those are the noise_std.

Printed: the segmenter's measured noise; the normal force component's relative error p50 / p95 over frames with
|F_normal| > 0.5 mN (goal p95 <= 10 %), from the shape alone and under the prior; |F| under the prior (posterior
median) p50 / p95 relative error and the 95 % interval coverage, per family; the valid fraction and its reasons.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from ctr_force.sensing import NoiseStd, estimate_force, observation_to_clamp_frame

N_MIN, N_MAX = math.tan(math.radians(30)), math.tan(math.radians(60))
MU = 0.3
REL_RANGE_DEG = (5.0, 30.0)
FN_MIN = 0.5e-3          # [N] the normal component above which the relative error is scored
MARGIN_PX = 8


def _rot(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def draw_loaded_frame(rng, robot, EI, family):
    """One frame of draw_frame's scene with a loaded wire of the given family (see the module docstring).

    Returns (scene, calibration, truth, renderer seed); truth holds frame-O exit, exit_angle, tip, tip_angle,
    length, rel_tip_angle, n, force_O [N], force_A [N] (clamp frame), normal_force [N], magnitude [N] and the
    prior (estimate_force's option, clamp frame).
    """
    from ctr_kinematics.beam import solve_cantilever
    from ctr_sim.vision_eval import HEIGHT, WIDTH, draw_frame, rotate_wire

    length = robot["wire_free_length"]
    for _ in range(200):
        scene, cal, base, rseed = draw_frame(rng, robot, EI)
        if "exit" not in base:
            continue
        start, th_exit = np.asarray(base["exit"], float), float(base["exit_angle"])
        rel = math.radians(rng.uniform(*REL_RANGE_DEG))
        if family == "n_interval":
            side = 1.0 if rng.random() < 0.5 else -1.0
            n = side * rng.uniform(N_MIN, N_MAX)
            rel *= side
            prior = ("n_interval", N_MIN, N_MAX) if side > 0 else ("n_interval", -N_MAX, -N_MIN)
        else:
            normal_o = _rot(math.radians(rng.uniform(-20.0, 20.0))) @ np.array([0.0, -1.0])
            phi = math.atan2(normal_o[1], normal_o[0]) + rng.uniform(-math.atan(MU), math.atan(MU))
            f_a = _rot(-th_exit) @ np.array([math.cos(phi), math.sin(phi)])   # unit load, clamp frame
            if abs(f_a[1]) < 0.2:
                continue
            side = math.copysign(1.0, f_a[1])
            n = -f_a[0] / f_a[1]             # F = P (-n, 1): n = -F_x / F_y
            rel *= side
            prior = ("contact", _rot(-th_exit) @ normal_o, MU)
        try:
            cant = solve_cantilever(length, EI, rel, n)
        except ValueError:
            continue
        theta, x, y = cant.shape(np.linspace(0.0, length, 160))
        pts, theta_o = rotate_wire(theta, x, y, start, th_exit)
        uv = cal.to_pixel(pts)
        if not (np.all(uv >= MARGIN_PX) and np.all(uv[:, 0] <= WIDTH - 1 - MARGIN_PX)
                and np.all(uv[:, 1] <= HEIGHT - 1 - MARGIN_PX)):
            continue
        scene.wire_centerline = pts
        if scene.stent is not None and scene.stent.end > length:
            scene.stent = None
        force_a = np.asarray(cant.force, float)
        truth = dict(exit=pts[0], exit_angle=float(theta_o[0]), tip=pts[-1], tip_angle=float(theta_o[-1]),
                     centerline=pts, length=length, rel_tip_angle=rel, n=n, family=family, prior=prior,
                     force_A=force_a, force_O=_rot(th_exit) @ force_a, magnitude=float(cant.magnitude),
                     normal_force=float(force_a @ np.array([-math.sin(rel), math.cos(rel)])))
        return scene, cal, truth, rseed
    raise RuntimeError("could not draw a visible loaded wire in 200 tries")


def _segment(scene, cal, rseed, k):
    from ctr_sim.render import MicroscopeRenderer
    from ctr_sim.vision_eval import HEIGHT, WIDTH
    from ctr_vision.segment import GuideWireSegmenter

    img = MicroscopeRenderer(cal, WIDTH, HEIGHT, seed=rseed).render(scene, frame=k)
    return GuideWireSegmenter(cal).segment(img)


def _distance_to_polyline(points, line):
    """Distance [m] of each point to the polyline (exact, segment by segment)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("pij,ij->pi", points[:, None, :] - a[None], ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    proj = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None, :] - proj, axis=2), axis=1)


def measure_segmenter_noise(frames=40, seed=1001):
    """The segmenter's accuracy on loaded wires (both families): returns (NoiseStd, details dict).

    All in the clamp frame, as estimate_force receives them: the segmented observation converted with its own
    (segmented) exit point and angle, against the true wire in the true clamp frame, so that the exit-angle
    error (a rotation of the whole observed wire about A) is part of the measured scatter.  centerline: RMS
    distance of the observed centreline points from the true wire (their position along the wire is a
    nuisance anyway); tip_angle: RMS error of the relative tip angle theta_L2 - theta_L1; tip: RMS tip
    position error, isotropic per coordinate (/ sqrt 2).  The errors are spatially correlated (a rotation,
    blur), which a per-point std does not describe; the interval coverage shows the consequence.
    """
    from ctr_sim.vision_eval import load_robot, wire_EI

    robot = load_robot()
    EI = wire_EI(robot)
    rng = np.random.default_rng(seed)
    dist, d_angle, d_tip, d_exit = [], [], [], []
    for k in range(frames):
        scene, cal, truth, rseed = draw_loaded_frame(rng, robot, EI, ("n_interval", "contact")[k % 2])
        res = _segment(scene, cal, rseed, k)
        if not res.valid:
            continue
        # the error the estimator sees: observed points in the clamp frame of the SEGMENTED exit, against
        # the true wire in the clamp frame of the true exit (so the exit-angle error is included)
        _, tip_a, cl_a = observation_to_clamp_frame(res.exit, res.exit_angle, res.tip_angle, res.tip,
                                                    res.centerline)
        true_a = (truth["centerline"] - truth["exit"]) @ _rot(truth["exit_angle"])
        dist.append(_distance_to_polyline(cl_a, true_a))
        d_angle.append((res.tip_angle - res.exit_angle) - truth["rel_tip_angle"])
        d_exit.append(res.exit_angle - truth["exit_angle"])
        d_tip.append(np.linalg.norm(tip_a - true_a[-1]))
    if not d_angle:
        raise RuntimeError("no valid segmentation in the calibration run")
    dist = np.concatenate(dist)
    noise = NoiseStd(centerline=float(np.sqrt(np.mean(dist ** 2))),
                     tip_angle=float(np.sqrt(np.mean(np.square(d_angle)))),
                     tip=float(np.sqrt(np.mean(np.square(d_tip)) / 2.0)))
    details = dict(frames=frames, valid=len(d_angle), centerline_rms_m=noise.centerline,
                   rel_tip_angle_rms_rad=noise.tip_angle, tip_rms_m=float(np.sqrt(np.mean(np.square(d_tip)))),
                   exit_angle_rms_rad=float(np.sqrt(np.mean(np.square(d_exit)))),
                   rel_tip_angle_bias_rad=float(np.mean(d_angle)))
    return noise, details


def run_evaluation(frames=200, seed=1, calibration_frames=40, noise=None, progress=False):
    """Render, segment and estimate ``frames`` loaded wires; returns the statistics (see the module docstring)."""
    from ctr_sim.vision_eval import load_robot, wire_EI

    robot = load_robot()
    EI = wire_EI(robot)
    details = {}
    if noise is None:
        noise, details = measure_segmenter_noise(calibration_frames, seed=seed + 100003)
    rng = np.random.default_rng(seed)
    rows, reasons, times = [], {}, []
    seg_invalid = 0
    t_start = time.perf_counter()
    for k in range(frames):
        family = ("n_interval", "contact")[k % 2]
        scene, cal, truth, rseed = draw_loaded_frame(rng, robot, EI, family)
        res = _segment(scene, cal, rseed, k)
        if not res.valid:
            seg_invalid += 1
            reasons["segmentation: " + res.reason] = reasons.get("segmentation: " + res.reason, 0) + 1
            continue
        theta_l, tip_a, cl_a = observation_to_clamp_frame(res.exit, res.exit_angle, res.tip_angle, res.tip,
                                                          res.centerline)
        t0 = time.perf_counter()
        try:
            est = estimate_force(truth["length"], EI, theta_l, tip=tip_a, centerline=cl_a, noise_std=noise,
                                 prior=truth["prior"])
        except ValueError as err:
            reasons[f"estimate_force: {err}"] = reasons.get(f"estimate_force: {err}", 0) + 1
            continue
        times.append(time.perf_counter() - t0)
        if not est.valid:
            key = est.reason.split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
        pm = est.prior_magnitude
        rows.append(dict(family=family, valid=bool(est.valid), fn_true=truth["normal_force"],
                         fn=est.normal_force, fn_prior=pm.normal_mean, mag_true=truth["magnitude"],
                         mag=pm.median, lo=pm.interval95[0], hi=pm.interval95[1]))
        if progress and (k + 1) % max(1, frames // 10) == 0:
            print(f"  {k + 1}/{frames} frames ({time.perf_counter() - t_start:.1f} s)", file=sys.stderr, flush=True)
    return _statistics(rows, frames, seg_invalid, reasons, noise, details, times)


def _statistics(rows, frames, seg_invalid, reasons, noise, details, times):
    def pct(x, q):
        return float(np.percentile(x, q)) if len(x) else float("nan")

    valid = [r for r in rows if r["valid"]]
    scored = [r for r in valid if abs(r["fn_true"]) > FN_MIN]
    rel = [abs(r["fn"] - r["fn_true"]) / abs(r["fn_true"]) for r in scored]
    rel_prior = [abs(r["fn_prior"] - r["fn_true"]) / abs(r["fn_true"]) for r in scored]
    out = dict(frames=frames, segmentation_invalid=seg_invalid, estimates=len(rows), valid=len(valid),
               scored=len(scored), invalid_reasons=reasons,
               noise_std=dict(centerline=noise.centerline, tip_angle=noise.tip_angle, tip=noise.tip),
               noise_calibration=details,
               normal_rel_p50=pct(rel, 50), normal_rel_p95=pct(rel, 95),
               normal_prior_rel_p50=pct(rel_prior, 50), normal_prior_rel_p95=pct(rel_prior, 95),
               estimate_time_median_ms=1e3 * float(np.median(times)) if times else float("nan"))
    for fam in ("n_interval", "contact"):
        sel = [r for r in valid if r["family"] == fam]
        mag = [abs(r["mag"] - r["mag_true"]) / r["mag_true"] for r in sel]
        cover = [r["lo"] <= r["mag_true"] <= r["hi"] for r in sel]
        out[f"{fam}_count"] = len(sel)
        out[f"{fam}_magnitude_rel_p50"] = pct(mag, 50)
        out[f"{fam}_magnitude_rel_p95"] = pct(mag, 95)
        out[f"{fam}_coverage95"] = float(np.mean(cover)) if cover else float("nan")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--calibration-frames", type=int, default=40)
    ap.add_argument("--json", default=None, help="write the statistics here")
    args = ap.parse_args(argv)
    if args.frames < 1 or args.calibration_frames < 1:
        ap.error("--frames and --calibration-frames must be >= 1")
    st = run_evaluation(args.frames, args.seed, args.calibration_frames, progress=True)
    ns, cal = st["noise_std"], st["noise_calibration"]
    print(f"force sensing end to end: {args.frames} frames, seed {args.seed}")
    print(f"  segmenter noise (measured on {cal.get('valid')} calibration frames): centreline "
          f"{ns['centerline'] * 1e6:.2f} um, relative tip angle {math.degrees(ns['tip_angle']):.3f} deg "
          f"(bias {math.degrees(cal.get('rel_tip_angle_bias_rad', float('nan'))):.3f} deg), tip {ns['tip'] * 1e6:.2f} "
          f"um/axis; exit angle RMS {math.degrees(cal.get('exit_angle_rms_rad', float('nan'))):.3f} deg")
    print(f"  estimates {st['estimates']}, valid {st['valid']}, segmentation invalid {st['segmentation_invalid']}; "
          f"invalid reasons {st['invalid_reasons']}")
    print(f"  normal force, |F_n| > 0.5 mN ({st['scored']} frames): shape alone p50 {100 * st['normal_rel_p50']:.2f} %"
          f" p95 {100 * st['normal_rel_p95']:.2f} %; under the prior p50 {100 * st['normal_prior_rel_p50']:.2f} % "
          f"p95 {100 * st['normal_prior_rel_p95']:.2f} %   (goal p95 <= 10 %)")
    for fam in ("n_interval", "contact"):
        print(f"  |F| under the {fam} prior ({st[f'{fam}_count']} frames): p50 "
              f"{100 * st[f'{fam}_magnitude_rel_p50']:.2f} % p95 {100 * st[f'{fam}_magnitude_rel_p95']:.2f} %, "
              f"95 % interval coverage {100 * st[f'{fam}_coverage95']:.1f} %")
    print(f"  estimate_force with the prior: median {st['estimate_time_median_ms']:.2f} ms")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(st, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
