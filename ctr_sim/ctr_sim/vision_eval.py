"""Vision evaluation: render random robot poses with ctr_sim.render, segment them, compare with ground truth.

    python -m ctr_sim.vision_eval --frames 500 --seed 1 [--json out.json]

Each frame draws (seeded): a stage offset (frame O's pixel position), the angle-tube extension l_I
(theta_L1 = l_I / r_I, docs/architecture.md), the wire's own exit tilt below theta_L1 (0..3 deg, bore clearance) and its
lateral offset in the bore (|e| <= (ID - d) / 2), the free wire length l_II, a tip load (the relative tip angle
and the direction n of ctr_kinematics.beam.solve_cantilever, Howell's sign), a stent (half the frames), tissue
with a vessel (half the frames), no wire at all (8 % of the frames), and a renderer seed (stains, illumination).
Image defects are the renderer defaults (ctr_sim/config/microscope.yaml).

Ground truth: exit = the wire centreline's first point (on the tube's end face), exit angle = its tangent
there, tip = the last point, tip angle = theta_exit + the cantilever's relative tip angle.  A frame's wire is
"visible" when every centreline point is at least 8 px inside the picture, "cut" when a point lies outside it,
"marginal" otherwise (not counted either way).  Statistics are over the visible, valid frames.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
import yaml

from ctr_common.config import config_file
from ctr_vision.segment import Calibration, GuideWireSegmenter

ROBOT_YAML = config_file("ctr_kinematics", "robot.yaml")
PX = 20e-6
WIDTH, HEIGHT = 640, 480
BASE_ORIGIN = (80.0, 380.0)


def load_robot(path: str = ROBOT_YAML) -> dict:
    """The ``robot`` section of robot.yaml with every value as float (PyYAML reads ``57.85e9`` as a string)."""
    with open(path) as fh:
        return {k: float(v) for k, v in yaml.safe_load(fh)["robot"].items()}


def wire_EI(robot: dict) -> float:
    """Bending stiffness E I [N m^2] of the guide wire, I = pi d^4 / 64 (docs/architecture.md)."""
    return robot["wire_youngs_modulus"] * np.pi * robot["wire_diameter"] ** 4 / 64.0


def rotate_wire(theta, x, y, start, exit_angle):
    """Clamp-frame cantilever shape -> frame O: rotate by the exit angle, translate to the start point."""
    c, s = np.cos(exit_angle), np.sin(exit_angle)
    pts = np.stack([start[0] + c * x - s * y, start[1] + s * x + c * y], axis=1)
    return pts, theta + exit_angle


def wire_shape(length, EI, rel_tip_angle, n, points=160):
    """Wire shape in its clamp frame from ctr_kinematics.beam (theta, x, y), or raises ValueError."""
    from ctr_kinematics.beam import solve_cantilever

    cant = solve_cantilever(length, EI, rel_tip_angle, n)
    return cant.shape(np.linspace(0.0, length, points))


def draw_frame(rng, robot, EI):
    """One random frame: returns (scene, calibration, truth dict, renderer seed)."""
    from ctr_sim.render import Scene, Stent, Tissue, Vessel

    r_i = robot["angle_tube_radius"]
    d = robot["wire_diameter"]
    clearance = 0.5 * (robot["angle_tube_inner_diameter"] - d)
    origin = (BASE_ORIGIN[0] + rng.uniform(-30, 30), BASE_ORIGIN[1] + rng.uniform(-40, 40))
    cal = Calibration(PX, origin, 0.0)
    th1 = rng.uniform(0.0, 5.0e-3) / r_i
    a = r_i * np.array([np.sin(th1), 1.0 - np.cos(th1)])
    normal = np.array([-np.sin(th1), np.cos(th1)])
    truth = dict(visible=False, cut=False)
    scene = Scene(angle_tube_angle=th1, angle_tube_radius=r_i,
                  angle_tube_diameter=robot["angle_tube_outer_diameter"],
                  support_tube_diameter=robot["support_tube_outer_diameter"], wire_diameter=d)
    if rng.random() >= 0.08:
        for _ in range(50):
            length = rng.uniform(0.8e-3, 7.0e-3)
            rel = rng.uniform(-0.6, 0.6)
            n = rng.uniform(-1.0, 2.0)
            try:
                theta, x, y = wire_shape(length, EI, rel, n)
                break
            except ValueError:
                continue
        exit_angle = th1 - np.radians(rng.uniform(0.0, 3.0))
        start = a + rng.uniform(-clearance, clearance) * normal
        pts, theta_o = rotate_wire(theta, x, y, start, exit_angle)
        scene.wire_centerline = pts
        if length > 1.8e-3 and rng.random() < 0.5:
            s0 = rng.uniform(0.0, length - 1.5e-3)
            scene.stent = Stent(s0, s0 + robot["stent_length"], robot["stent_pusher_outer_diameter"])
        uv = cal.to_pixel(pts)
        inside = (uv[:, 0] >= 8) & (uv[:, 0] <= WIDTH - 9) & (uv[:, 1] >= 8) & (uv[:, 1] <= HEIGHT - 9)
        outside = (uv[:, 0] < 0) | (uv[:, 0] > WIDTH - 1) | (uv[:, 1] < 0) | (uv[:, 1] > HEIGHT - 1)
        truth = dict(visible=bool(np.all(inside)), cut=bool(np.any(outside)), exit=pts[0], tip=pts[-1],
                     exit_angle=float(theta_o[0]), tip_angle=float(theta_o[-1]),
                     length=float(length), rel_tip_angle=float(rel), n=float(n), stent=scene.stent is not None)
    if rng.random() < 0.5:
        # tissue above the instruments (towards +y_O), its surface 1.5..6 mm above A
        y_s = a[1] + rng.uniform(1.5e-3, 6e-3)
        scene.tissue = Tissue((0.0, y_s), (1.0, rng.uniform(-0.15, 0.15)))
        if rng.random() < 0.7:
            scene.vessel = Vessel((0.0, y_s + rng.uniform(0.6e-3, 1.5e-3)), (1.0, rng.uniform(-0.2, 0.2)), 1e-3)
    return scene, cal, truth, int(rng.integers(0, 2**31 - 1))


def draw_through_hole_frame(rng, robot, EI, inserted=(0.04e-3, 0.12e-3), with_hole: bool = False):
    """One rendered wire loaded through a hole (the procedure's modes I and II), built independently of the
    segmenter: between the exit A and the hole H the exact cantilever of ctr_kinematics.beam with its load
    transverse to the wire at H (Howell's n = tan of the relative end angle: F = P (-n, 1) is then normal to the
    end tangent), beyond H a straight piece of l_in (``inserted`` range [m]) along the channel, turned 1-6 deg
    from the end tangent, a stent on the wire near A, the agar and the channel behind (as ctr_sim.microscope_node
    places them).  Returns (image, calibration, the true exit angle [rad], the channel's direction [rad]), frame O;
    ``with_hole`` True appends the hole H [x, y] [m] (frame O) and the inserted length l_in [m]."""
    from ctr_kinematics.beam import solve_cantilever
    from ctr_sim.render import MicroscopeRenderer, Scene, Stent, Tissue, Vessel

    r_i = robot["angle_tube_radius"]
    th1 = math.radians(rng.uniform(2.0, 26.0))
    a = r_i * np.array([math.sin(th1), 1.0 - math.cos(th1)])
    exit_angle = th1 - math.radians(rng.uniform(0.0, 3.0))             # bore deficit
    s_h = rng.uniform(1.3e-3, 1.7e-3)
    rel = math.radians(rng.uniform(2.0, 9.0)) * rng.choice([-1.0, 1.0])
    theta, x, y = solve_cantilever(s_h, EI, rel, math.tan(rel)).shape(np.linspace(0.0, s_h, 120))
    pts, theta_o = rotate_wire(theta, x, y, a, exit_angle)
    l_in = rng.uniform(*inserted)
    u = theta_o[-1] + math.radians(rng.uniform(1.0, 6.0))              # the channel's direction, turned from it
    inner = pts[-1] + np.outer(np.linspace(0.0, l_in, 6)[1:], [math.cos(u), math.sin(u)])
    wire = np.vstack([pts, inner])
    sigma = rng.uniform(0.45e-3, 0.65e-3)
    nrm = np.array([-math.sin(u), math.cos(u)])   # the agar surface runs along the channel; A is on this side
    scene = Scene(angle_tube_angle=th1, angle_tube_radius=r_i, angle_tube_diameter=robot["angle_tube_outer_diameter"],
                  support_tube_diameter=robot["support_tube_outer_diameter"], wire_diameter=robot["wire_diameter"],
                  wire_centerline=wire,
                  stent=Stent(sigma, min(sigma + robot["stent_length"], s_h + l_in * 0.999),
                              robot["stent_pusher_outer_diameter"]),
                  tissue=Tissue(tuple(pts[-1]), (-math.cos(u), -math.sin(u))),     # as ctr_sim.microscope_node
                  vessel=Vessel(tuple(pts[-1] - 0.5e-3 * nrm), (math.cos(u), math.sin(u)), 1e-3))
    cal = Calibration(20e-6, (200.0 + rng.uniform(-20, 20), 300.0 + rng.uniform(-20, 20)), 0.0)
    img = MicroscopeRenderer(cal, 640, 480, seed=int(rng.integers(0, 2**31 - 1))).render(scene, frame=0)
    return (img, cal, exit_angle, u, pts[-1].copy(), l_in) if with_hole else (img, cal, exit_angle, u)


def run_evaluation(frames: int = 500, seed: int = 1, progress: bool = True, defects=None) -> dict:
    """Render, segment and compare ``frames`` random frames; returns the statistics (angles in deg,
    positions in px) and the raw per-frame errors."""
    from ctr_sim.render import MicroscopeRenderer

    robot = load_robot()
    EI = wire_EI(robot)
    rng = np.random.default_rng(seed)
    rows = []
    counts = dict(visible=0, cut=0, absent=0, marginal=0, visible_invalid=0, not_visible_valid=0)
    reasons = {}
    seg_times = []
    t_start = time.perf_counter()
    for k in range(frames):
        scene, cal, truth, rseed = draw_frame(rng, robot, EI)
        ren = MicroscopeRenderer(cal, WIDTH, HEIGHT, defects=defects, seed=rseed)
        img = ren.render(scene, frame=k)
        t0 = time.perf_counter()
        res = GuideWireSegmenter(cal).segment(img)
        seg_times.append(time.perf_counter() - t0)
        if "exit" not in truth:
            counts["absent"] += 1
            kind = "absent"
        elif truth["visible"]:
            counts["visible"] += 1
            kind = "visible"
        elif truth["cut"]:
            counts["cut"] += 1
            kind = "cut"
        else:
            counts["marginal"] += 1
            kind = "marginal"
        if kind == "visible":
            if not res.valid:
                counts["visible_invalid"] += 1
                reasons[res.reason] = reasons.get(res.reason, 0) + 1
            else:
                rows.append((np.degrees(_wrap(res.tip_angle - truth["tip_angle"])),
                             np.linalg.norm(res.tip - truth["tip"]) / PX,
                             np.degrees(_wrap(res.exit_angle - truth["exit_angle"])),
                             np.linalg.norm(res.exit - truth["exit"]) / PX))
        elif kind in ("absent", "cut") and res.valid:
            counts["not_visible_valid"] += 1
        if progress and (k + 1) % max(1, frames // 10) == 0:
            print(f"  {k + 1}/{frames} frames ({time.perf_counter() - t_start:.1f} s)", file=sys.stderr, flush=True)
    err = np.array(rows).reshape(-1, 4)
    stats = dict(counts)
    stats.update(
        frames=frames, seed=seed, valid_visible=len(err), invalid_reasons=reasons,
        tip_angle_rms_deg=_rms(err[:, 0]), tip_angle_p99_deg=_p(np.abs(err[:, 0]), 99),
        tip_angle_max_deg=_p(np.abs(err[:, 0]), 100),
        tip_position_rms_px=_rms(err[:, 1]), tip_position_p99_px=_p(err[:, 1], 99),
        exit_angle_rms_deg=_rms(err[:, 2]), exit_angle_p99_deg=_p(np.abs(err[:, 2]), 99),
        exit_position_rms_px=_rms(err[:, 3]),
        segment_time_median_ms=1e3 * float(np.median(seg_times)) if seg_times else float("nan"),
    )
    stats["errors"] = err.tolist()
    return stats


def _wrap(a):
    return float(np.angle(np.exp(1j * a)))


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def _p(x, q):
    return float(np.percentile(x, q)) if len(x) else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None, help="write the statistics (and per-frame errors) here")
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames must be >= 1")
    stats = run_evaluation(args.frames, args.seed, progress=True)
    goals = dict(tip_angle_rms_deg=0.3, tip_angle_p99_deg=1.0, tip_position_rms_px=1.0, exit_angle_rms_deg=0.5)
    print(f"vision evaluation: {args.frames} frames, seed {args.seed}")
    print(f"  frames: visible {stats['visible']}, cut by border {stats['cut']}, no wire {stats['absent']}, "
          f"marginal {stats['marginal']}")
    for key in ("tip_angle_rms_deg", "tip_angle_p99_deg", "tip_angle_max_deg", "tip_position_rms_px",
                "tip_position_p99_px", "exit_angle_rms_deg", "exit_angle_p99_deg", "exit_position_rms_px",
                "segment_time_median_ms"):
        goal = f"(goal <= {goals[key]})" if key in goals else ""
        print(f"  {key:26s} {stats[key]:8.4f} {goal}")
    print(f"  visible wire but invalid: {stats['visible_invalid']} (goal 0) {stats['invalid_reasons']}")
    print(f"  no visible wire but valid: {stats['not_visible_valid']} (goal 0)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(stats, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
