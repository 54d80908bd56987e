"""`make paper`: seed 000's experiments (Wei & Simaan 2012) reproduced as one Markdown table, docs/paper.md.

    python bench/paper.py [--out docs/paper.md] [--quick]

Rows (seed 000 numbering; docs/seeds.md holds the errata the code follows):
  1. Example 1 (Sec. 3.1, Figs. 7 and 9): the exact cantilever (ctr_kinematics.beam, eqs. A2-A9), the cubic of eqs.
     1-4 and its end point by eqs. 5-7, the interpolated beam of Sec. 3.3 (eqs. 8-11).
  2. Table 1 (Sec. 3.4): wall-time medians of our beam and force routines and of the seed's method as
     bench/bench_beam.py and bench/bench_force.py define it, measured in this run; the seed's MATLAB figures
     beside them as context only (another machine, another language).
  3. Table 2 (Sec. 5): the force from the tip (the seed's scan over n_F, Fig. 11, and our fit,
     ctr_force.sensing.estimate_force) against the elliptic-integral theory.
  4. Table 3 (Sec. 6.3): a 100 mm NiTi tube (OD 0.89 mm, ID 0.76 mm, E = 57.85 GPa: robot.yaml's NiTi modulus,
     which seed Sec. 6.3 also states for this tube) loaded by 118 mN in the 15 "actual" directions of seed Table 3;
     each loaded shape from a world (loaded_shape), the force estimated from the tip pose alone (the seed's scan
     and our fit) and from the whole centreline (our fit), noise-free and with tracker noise (TRACKER_NOISE).
  5. Fig. 17 (Sec. 6.1): the mode I tip error of the closed-loop harness (ctr_sim.closed_loop, real rendering and
     segmentation, 0.2 mm backlash, bore-clearance deficit) with no compensation, with eq. 28, with vision correction.
  6. Fig. 19 a-l (Sec. 6.2): the whole delivery as the demo plays it (demo_joystick.yaml, the demo's operator) in
     the harness on each world's shipped scene, panel by panel, with what differs from the seed and why.

Every world-dependent row takes the world's model name: "elastica" (today's ctr_sim.world.World: the exact
cantilever of ctr_kinematics.beam, the very model our estimators fit, so that column checks the plumbing rather than
the physics) or "rod" (the independent world: the discretised Kirchhoff rod of ctr_sim.rod, and for the harness
ctr_sim.rod_world on scene_rod.yaml, with the bore's clearance, the wire's stiffness error, precurvature and weight,
friction along the wire and at the hole, the channel's width).

Conventions (docs/architecture.md "Robot model"): clamp frame at the clamp, x along the clamp tangent, y towards the
bending side, angles counter-clockwise from +x [rad]; tip load F = P (-n, 1) (Howell's sign, n > 0 points back
towards the clamp), |F| = |P| sqrt(1 + n^2); a load direction in degrees is atan(n), the angle of F from +y towards
-x (seed Table 2: n_F = 1.50 is 56.3 deg).  SI units inside; the table prints mm, mN, deg, us where it says so.
Progress lines go to stderr; the last stdout line is a JSON summary of every number in the table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import quad

_ROOT = Path(__file__).resolve().parents[1]
for _p in (_ROOT / "bench", _ROOT / "ctr_kinematics", _ROOT / "ctr_force"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import bench_beam as bb  # noqa: E402
import bench_force as bf  # noqa: E402
from ctr_force.sensing import NoiseStd, estimate_force, seed_scan_estimate  # noqa: E402
from ctr_kinematics.beam import cantilever_from_load, solve_cantilever  # noqa: E402
from ctr_sim.rod import static_cantilever  # noqa: E402
from ctr_kinematics.interpolation import (InterpolatedCantilever, cubic_reference, cubic_tangent_angles,  # noqa: E402
                                          integrate_angles)

MODELS = ("elastica", "rod")
WORLD_POINTS = 401            # points of a world's loaded centreline (clamp to tip)
T0 = time.monotonic()

# seed 000 Sec. 3.1, Example 1: L = 100 mm, E = 71.7 GPa, I = 7.85e-13 m^4, theta_L = 1 rad, n_F = 0
EX1_L, EX1_E, EX1_I, EX1_THETA = 0.1, 71.7e9, 7.85e-13, 1.0
# seed 000 Sec. 5, example 2 (Table 2): L = 5 mm, E = 57.85 GPa, I = 1.18e-18 m^4, tip observed at (4.84, 1.14) mm
# with theta_L = 20 deg, n_F in [tan 30 deg, tan 60 deg], the interpolation over theta_L in [0, 30 deg]
EX2_L, EX2_E, EX2_I = 5e-3, 57.85e9, 1.18e-18
EX2_THETA, EX2_N = math.radians(20.0), 1.5
EX2_TIP_PRINTED = np.array([4.84e-3, 1.14e-3])
EX2_N_RANGE = (math.tan(math.pi / 6), math.tan(math.pi / 3))
EX2_THETA_RANGE = (0.0, math.radians(30.0))
# seed 000 Sec. 6.3, Table 3: 100 mm NiTi tube, ID 0.76 mm, OD 0.89 mm, 118 mN
TUBE_L, TUBE_E, TUBE_LOAD = 0.1, 57.85e9, 0.118
TUBE_I = math.pi / 64.0 * ((0.89e-3) ** 4 - (0.76e-3) ** 4)           # [m^4] annulus
SEED_T3 = np.array([   # seed Table 3: sensed direction [deg], actual direction [deg], sensed magnitude [mN]
    (13.6, 15.0, 117.3), (24.1, 21.3, 115.8), (28.9, 30.0, 117.1), (35.6, 37.5, 119.2), (36.4, 44.0, 116.2),
    (19.6, 16.8, 116.1), (22.4, 24.3, 119.0), (31.6, 33.8, 119.4), (36.0, 41.3, 117.7), (46.2, 47.2, 117.9),
    (23.2, 15.7, 114.1), (24.3, 24.3, 117.9), (33.1, 33.4, 119.5), (37.2, 41.0, 118.6), (44.9, 48.0, 117.0)])
# the optical tracker's noise we assume for Table 3 (the seed states none): 1 sigma per axis of the tip [m], of the
# tip angle [rad], and of each centreline point [m] (a camera over the 100 mm tube, 50 points)
TRACKER_NOISE = NoiseStd(centerline=0.1e-3, tip_angle=math.radians(0.25), tip=0.1e-3)
FINE_NOISE = NoiseStd(centerline=0.02e-3, tip_angle=math.radians(0.05), tip=0.02e-3)   # a 5x better tracker
T3_POINTS = 50


def progress(text: str) -> None:
    """One progress line on stderr, stamped with the seconds since the start."""
    print(f"[paper {time.monotonic() - T0:6.1f} s] {text}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------------------------
# The worlds
# ---------------------------------------------------------------------------------------------------------------
def loaded_shape(model: str, E: float, I: float, length: float, force_vec) -> tuple:  # noqa: E741 (the beam's I)
    """Static shape of a straight cantilever loaded at its tip only, in a world of the given model.

    model "elastica": ctr_kinematics.beam.cantilever_from_load (seed 000 eqs. A2-A9, Howell's closed form), what
    ctr_sim.world.World uses for the wire (World._beam); "rod": ctr_sim.rod.static_cantilever (the discretised
    Kirchhoff rod, 100 segments, no weight, no precurvature).  E [Pa], I [m^4], length [m]; force_vec (Fx, Fy) [N]
    on the tip in the clamp frame (clamp at the origin, tangent +x; Fy > 0 bends towards +y; Howell's P = Fy,
    n = -Fx / Fy).  Returns (centerline (N, 2) [m] from the clamp to the tip, tip tangent angle [rad]).  KeyError
    for an unknown model.
    """
    fx, fy = (float(v) for v in force_vec)
    if model == "elastica":
        beam = cantilever_from_load(length, E * I, fy, -fx / fy)
        _, x, y = beam.shape(np.linspace(0.0, length, WORLD_POINTS))
        return np.column_stack([x, y]), float(beam.tip_angle)
    if model == "rod":
        cl, th = static_cantilever(length, E * I, np.array([fx, fy]))
        return cl, float(th)
    raise KeyError(f"unknown world model {model!r} (elastica, rod)")


def shape_error(cl_world: np.ndarray, x, y, s, length: float) -> float:
    """Largest distance between points (x, y) [m] at arc lengths s [m] and the world's centreline at the same arc
    lengths (its cumulative chord length from the clamp), divided by length (seed Figs. 7 and 9's normalised error)."""
    seg = np.hypot(*np.diff(cl_world, axis=0).T)
    sw = np.concatenate([[0.0], np.cumsum(seg)])
    xw, yw = np.interp(s, sw, cl_world[:, 0]), np.interp(s, sw, cl_world[:, 1])
    return float(np.max(np.hypot(np.asarray(x) - xw, np.asarray(y) - yw)) / length)


def _mm(p) -> str:
    return f"({p[0] * 1e3:.3f}, {p[1] * 1e3:.3f}) mm"


def _line(label, seed, ours, worlds):
    return dict(label=label, seed=seed, ours=ours, worlds=worlds)


# ---------------------------------------------------------------------------------------------------------------
# Row 1: Example 1 and the cubic (seed 000 Sec. 3.1, Figs. 7 and 9)
# ---------------------------------------------------------------------------------------------------------------
def cubic_shape(tip, tip_angle: float, length: float, n: int = 1001) -> tuple:
    """The seed's cubic (eqs. 1-4, normalised coordinates, docs/seeds.md erratum) through tip [m] with tip_angle
    [rad], walked by its own arc length (eq. 7) and integrated back (eqs. 5-6): (s [m], x [m], y [m], c3, c2)."""
    c3, c2 = cubic_reference(np.asarray(tip) / length, tip_angle)
    sigma = np.linspace(0.0, 1.0, n)
    x, y = integrate_angles(cubic_tangent_angles(c3, c2, sigma), length)
    return sigma * length, x, y, c3, c2


def example1_ours() -> dict:
    """Example 1 by our model: P and the tip of eqs. A2-A9 at theta_L = 1 rad, n = 0 (beam.solve_cantilever), the
    cubic's coefficients, its end point and largest point error / L (eqs. 1-7, Fig. 7), and Fig. 9's interpolated
    beam (grid [0.1, 1] rad x [0, 1], queried at theta_L = 0.6 rad, n = 0.5): its largest point error / L."""
    L, EI = EX1_L, EX1_E * EX1_I
    beam = solve_cantilever(L, EI, EX1_THETA, 0.0)
    s, x, y, c3, c2 = cubic_shape(beam.tip, EX1_THETA, L)
    _, xe, ye = beam.shape(s)
    interp = InterpolatedCantilever((0.1, 1.0), (0.0, 1.0))
    return dict(P=float(beam.P), tip=beam.tip.tolist(), c3=c3, c2=c2, cubic_tip=[x[-1], y[-1]],
                cubic_offset=float(np.hypot(x[-1] - beam.tip[0], y[-1] - beam.tip[1]) / L),
                cubic_shape_error=float(np.max(np.hypot(x - xe, y - ye)) / L),
                fig9_error=float(interp.error(0.6, 0.5)))


def example1_world(model: str, ours: dict) -> tuple:
    """Example 1 against a world: the world's loaded shape under our P (n = 0) -- its tip and tip angle against
    ours, the cubic built from the world's tip pose and its offsets, Fig. 9's interpolated beam against the world's
    shape under the load of (theta_L = 0.6 rad, n = 0.5).  Returns (cells of the six sub-rows, numbers)."""
    L, EI = EX1_L, EX1_E * EX1_I
    cl, th = loaded_shape(model, EX1_E, EX1_I, L, (0.0, ours["P"]))
    tip = cl[-1]
    d_tip = float(np.hypot(*(tip - np.asarray(ours["tip"]))))
    s, x, y, c3, c2 = cubic_shape(tip, th, L)
    offset = float(np.hypot(x[-1] - tip[0], y[-1] - tip[1]) / L)
    cubic_err = shape_error(cl, x, y, s, L)
    b9 = solve_cantilever(L, EI, 0.6, 0.5)
    cl9, _ = loaded_shape(model, EX1_E, EX1_I, L, b9.force)
    s9 = np.linspace(0.0, L, 401)
    _, x9, y9 = InterpolatedCantilever((0.1, 1.0), (0.0, 1.0)).shape(0.6, 0.5, s9, L)
    fig9 = shape_error(cl9, x9, y9, s9, L)
    nums = dict(tip=tip.tolist(), tip_angle=th, tip_difference=d_tip, c3=c3, c2=c2, cubic_offset=offset,
                cubic_shape_error=cubic_err, fig9_error=fig9)
    cells = [f"world tip {_mm(tip)}; \\|Δ\\| {d_tip * 1e6:.2f} um",
             f"world θ_L {th:.6f} rad under our P (Δ {(th - EX1_THETA) * 1e3:+.3f} mrad)",
             f"from the world's tip pose: c3 {c3:.4f}, c2 {c2:.4f}",
             f"end point {_mm([x[-1], y[-1]])}, {100 * offset:.2f} % of L from the world's tip",
             f"{100 * cubic_err:.2f} % of L", f"{100 * fig9:.2f} % of L"]
    return cells, nums


def row_example1(models) -> tuple:
    """Row 1 (seed 000 Example 1, Figs. 7 and 9): (lines, summary)."""
    o = example1_ours()
    worlds = {m: example1_world(m, o) for m in models}
    w = lambda k: {m: worlds[m][0][k] for m in models}  # noqa: E731
    lines = [
        _line("1 Example 1: tip (a, b), eq. A2", "(73.8, 61.0) mm", _mm(o["tip"]), w(0)),
        _line("1 Example 1: load P, eq. A9", "17.4 N", f"{o['P']:.3f} N", w(1)),
        _line("1 Example 1: cubic c3, c2 (eq. 4, normalised by L)", "-0.1759, 1.2495",
              f"{o['c3']:.4f}, {o['c2']:.4f}", w(2)),
        _line("1 Example 1: cubic's end point by eqs. 5-7 (the seed's point is not on its cubic)",
              "(74.3, 61.1) mm, 0.5 % of L",
              f"{_mm(o['cubic_tip'])}, {100 * o['cubic_offset']:.2f} % of L", w(3)),
        _line("1 Fig. 7: cubic vs elastica, largest point error / L", "< 1 %",
              f"{100 * o['cubic_shape_error']:.2f} %", w(4)),
        _line("1 Fig. 9: interpolated beam (θ_L 0.6 rad, n_F 0.5), largest error / L", "< 1.2 %",
              f"{100 * o['fig9_error']:.2f} %", w(5)),
    ]
    return lines, dict(ours=o, worlds={m: worlds[m][1] for m in models})


# ---------------------------------------------------------------------------------------------------------------
# Row 2: Table 1, timings (seed 000 Sec. 3.4; bench/bench_beam.py, bench/bench_force.py)
# ---------------------------------------------------------------------------------------------------------------
def table1_timings(quick: bool) -> dict:
    """Wall-time medians [s] of bench_beam's and bench_force's figures, measured now: the exact tip solve and the
    fresh exact 1000-point shape of the Table 1 grid (5 mm guide wire, theta_L 10-50 deg, n_F 0-1) against eq. A5 by
    quadrature (+ the elastica IVP for the shape), the seed's interpolation of the same shape, and estimate_force on
    a 200-point centreline (cold) against seed_scan_estimate (101 n_F on the interpolation) at example 2's load."""
    cases = bb.CASES[::4] if quick else bb.CASES
    reps = 3 if quick else 7
    s = np.linspace(0.0, bb.L, 1000)
    interp = InterpolatedCantilever((math.radians(10), math.radians(50)), (0.0, 1.0), n_samples=1000)
    med = lambda fns, r=reps: float(np.median([bb.median_time(f, repeats=r) for f in fns]))  # noqa: E731
    t = dict(tip=med([lambda f=bb.fresh(th), n=n: solve_cantilever(bb.L, bb.EI, f(), n) for th, n in cases]),
             shape=med([lambda f=bb.fresh(th), n=n: solve_cantilever(bb.L, bb.EI, f(), n).shape(s)
                        for th, n in cases]),
             interp=med([lambda f=bb.fresh(th), n=n: interp.shape(f(), n, s, bb.L) for th, n in cases]))

    def quad_tip(th, n):
        lam = math.sin(th) - n * math.cos(th)
        return quad(lambda u: 1.0 / math.sqrt(lam - math.sin(u) + n * math.cos(u)), 0.0, th)

    t["quad_tip"] = med([lambda th=th, n=n: quad_tip(th, n) for th, n in bb.CASES[::4]])
    t["quad_shape"] = med([lambda th=th, n=n: bb.quadrature_shape(th, n) for th, n in bb.CASES[::4]], 3)
    rng = np.random.default_rng(2012)
    truth = solve_cantilever(bf.LENGTH, bf.EI, EX2_THETA, EX2_N)
    theta, pts, tip = bf._frames(1, rng, truth)[0]
    t["fit"] = bf._median_time(lambda: estimate_force(bf.LENGTH, bf.EI, theta, centerline=pts,
                                                      noise_std=bf.NOISE), 20 if quick else 200)
    model = InterpolatedCantilever((0.0, math.radians(32)), bf.N_RANGE)
    t["scan"] = bf._median_time(lambda: seed_scan_estimate(bf.LENGTH, bf.EI, theta, tip, bf.N_RANGE, model=model),
                                3 if quick else 9)
    return t


def table1_world(model: str, quick: bool) -> tuple:
    """Table 1's shapes against a world: for each load of the Table 1 grid (the P, n_F of solve_cantilever at each
    (theta_L, n_F)), the world's loaded shape, the largest tip and point errors / L of our exact shape and of the
    seed's interpolation, and the world's own time per loaded shape [s] (median).  (cells, numbers)."""
    cases = bb.CASES[::4] if quick else bb.CASES
    interp = InterpolatedCantilever((math.radians(10), math.radians(50)), (0.0, 1.0), n_samples=1000)
    s = np.linspace(0.0, bb.L, 1000)
    e_tip, e_shape, e_interp, dt = [], [], [], []
    for th, n in cases:
        beam = solve_cantilever(bb.L, bb.EI, th, n)
        t0 = time.perf_counter()
        cl, _ = loaded_shape(model, EX2_E, EX2_I, bb.L, beam.force)
        dt.append(time.perf_counter() - t0)
        e_tip.append(float(np.hypot(*(cl[-1] - beam.tip))) / bb.L)
        _, x, y = beam.shape(s)
        e_shape.append(shape_error(cl, x, y, s, bb.L))
        _, xi, yi = interp.shape(th, n, s, bb.L)
        e_interp.append(shape_error(cl, xi, yi, s, bb.L))
    nums = dict(tip_error=max(e_tip), shape_error=max(e_shape), interp_error=max(e_interp),
                world_seconds=float(np.median(dt)), cases=len(cases))
    cells = [f"tip vs world: largest {100 * nums['tip_error']:.2g} % of L ({len(cases)} loads)",
             f"shape vs world: largest {100 * nums['shape_error']:.2g} % of L; the world's own loaded shape: "
             f"{nums['world_seconds'] * 1e3:.3f} ms",
             f"interpolation vs world: largest {100 * nums['interp_error']:.2f} % of L", "accuracy: rows 3 and 4"]
    return cells, nums


def row_table1(models, quick: bool) -> tuple:
    """Row 2 (seed 000 Table 1 and the 17 ms of Sec. 5): (lines, summary)."""
    t = table1_timings(quick)
    worlds = {m: table1_world(m, quick) for m in models}
    w = lambda k: {m: worlds[m][0][k] for m in models}  # noqa: E731
    us = lambda v: f"{v * 1e6:.1f} us"  # noqa: E731
    vs = lambda a, b: f"ours {us(t[a])}; seed's method (bench stand-in, same run) {us(t[b])}, " \
                      f"{t[b] / t[a]:.0f}x"  # noqa: E731
    lines = [
        _line("2 Table 1: exact tip solve (eqs. A2-A9)", "- (MATLAB, Pentium 4: context only)",
              vs("tip", "quad_tip") + " (eq. A5 by quadrature)", w(0)),
        _line("2 Table 1: exact 1000-point shape", "elliptic method 1.14-1.27 s (MATLAB: context only)",
              vs("shape", "quad_shape") + " (A5 by quadrature + the elastica IVP)", w(1)),
        _line("2 Table 1: seed's interpolation, 1000-point shape (Sec. 3.3)", "0.168-0.212 ms (MATLAB: context only)",
              f"{us(t['interp'])} (our exact shape is {t['interp'] / t['shape']:.1f}x faster)", w(2)),
        _line("2 Sec. 5: force sensing, one estimate", "17 ms (MATLAB: context only)",
              f"our fit, 200-point centreline {us(t['fit'])}; seed's scan (101 n_F) {us(t['scan'])}", w(3)),
    ]
    return lines, dict(ours=t, worlds={m: worlds[m][1] for m in models})


# ---------------------------------------------------------------------------------------------------------------
# Row 3: Table 2 (seed 000 Sec. 5, example 2)
# ---------------------------------------------------------------------------------------------------------------
def _est_numbers(est, truth_force) -> dict:
    """n_F, direction atan(n_F) [deg], |F| [N] of an estimate; its direction error [deg] (the angle from the true
    force vector to the estimated one) and magnitude error [1] against truth_force (Fx, Fy) [N]."""
    f = np.asarray(est.force, dtype=float)
    tf = np.asarray(truth_force, dtype=float)
    ang = math.degrees(math.atan2(tf[0] * f[1] - tf[1] * f[0], float(tf @ f)))
    return dict(n=float(est.n), deg=math.degrees(math.atan(est.n)), magnitude=float(est.magnitude),
                direction_error=ang, magnitude_error=float(est.magnitude / np.hypot(*tf) - 1.0),
                valid=bool(est.valid))


def _est_cell(d: dict) -> str:
    flag = "" if d["valid"] else " (flagged invalid)"
    return (f"n_F {d['n']:.3f} ({d['deg']:.1f}°), {d['magnitude'] * 1e3:.3f} mN; vs the load: "
            f"{d['direction_error']:+.2f}°, {100 * d['magnitude_error']:+.2f} %{flag}")


def table2_estimates(theta, tip, centerline, theta_printed, tip_printed, truth_force) -> list:
    """The five Table 2 estimates of one observation (clamp frame; theta [rad], tip [m], centerline (N, 2) [m] from
    the clamp, without the tip) and of its printed rounding: the seed's scan (Fig. 11, n_F over [tan 30, tan 60
    deg], interpolation over [0, 30 deg], P by eq. A9) on the printed and the exact tip; our fit (estimate_force,
    weights: the printed tip's rounding, 10 um / sqrt(12)) on the tip pose, printed and exact; our fit on the whole
    centreline.  Returns their _est_numbers against truth_force [N]."""
    model = InterpolatedCantilever(EX2_THETA_RANGE, EX2_N_RANGE)
    scan = lambda th, t: seed_scan_estimate(EX2_L, EX2_E * EX2_I, th, t, EX2_N_RANGE, model=model)  # noqa: E731
    noise = NoiseStd(centerline=1e-6, tip_angle=math.radians(0.01), tip=10e-6 / math.sqrt(12.0))
    fit = lambda th, **kw: estimate_force(EX2_L, EX2_E * EX2_I, th, noise_std=noise, chi_tol=1e-12, **kw)  # noqa
    ests = [scan(theta_printed, tip_printed), scan(theta, tip), fit(theta_printed, tip=tip_printed),
            fit(theta, tip=tip), fit(theta, tip=tip, centerline=centerline)]
    return [_est_numbers(e, truth_force) for e in ests]


def table2_world(model: str, theory) -> tuple:
    """Table 2 against a world: the world's loaded shape under the theory's load (theta_L 20 deg, n_F 1.5 by eq. A9),
    its tip against the theory's, and the five estimates of table2_estimates on the world's observation (printed:
    the tip rounded to 0.01 mm and the angle to 1 deg, as the seed prints them; 200 centreline points)."""
    cl, th = loaded_shape(model, EX2_E, EX2_I, EX2_L, theory.force)
    tip = cl[-1].copy()
    d_tip = float(np.hypot(*(tip - theory.tip)))
    pts = cl[1:-1][:: max(1, (len(cl) - 2) // 200)]
    est = table2_estimates(th, tip, pts, math.radians(round(math.degrees(th))), np.round(tip, 5), theory.force)
    cells = [f"world tip {_mm(tip)} under the theory's load: \\|Δ\\| {d_tip * 1e6:.3f} um, "
             f"Δθ_L {math.degrees(th - EX2_THETA) * 1e3:+.2f} mdeg"] + [_est_cell(d) for d in est]
    return cells, dict(tip=tip.tolist(), tip_angle=th, tip_difference=d_tip, estimates=est)


def row_table2(models) -> tuple:
    """Row 3 (seed 000 Table 2): (lines, summary)."""
    theory = solve_cantilever(EX2_L, EX2_E * EX2_I, EX2_THETA, EX2_N)
    s = np.linspace(0.0, EX2_L, 202)[1:-1]
    _, x, y = theory.shape(s)
    est = table2_estimates(EX2_THETA, theory.tip, np.column_stack([x, y]), EX2_THETA, EX2_TIP_PRINTED,
                           theory.force)
    worlds = {m: table2_world(m, theory) for m in models}
    w = lambda k: {m: worlds[m][0][k] for m in models}  # noqa: E731
    label = "3 Table 2: "
    lines = [
        _line(label + "theory (eqs. A2-A9) at θ_L 20°, n_F 1.5", "n_F 1.50 (56.3°), 2.49 mN",
              f"n_F {EX2_N:.2f} ({math.degrees(math.atan(EX2_N)):.1f}°), \\|F\\| {theory.magnitude * 1e3:.3f} mN "
              f"(P {theory.P * 1e3:.3f} mN), tip {_mm(theory.tip)}", w(0)),
        _line(label + "seed's scan (Fig. 11), printed tip (4.84, 1.14) mm", "n_F 1.43 (55.1°), 2.44 mN",
              _est_cell(est[0]), w(1)),
        _line(label + "seed's scan, exact tip", "- (not in seed)", _est_cell(est[1]), w(2)),
        _line(label + "our fit, tip + tip angle, printed tip", "- (not in seed)", _est_cell(est[2]), w(3)),
        _line(label + "our fit, tip + tip angle, exact tip", "- (not in seed)", _est_cell(est[3]), w(4)),
        _line(label + "our fit, whole centreline (200 points) + tip pose", "- (not in seed)", _est_cell(est[4]), w(5)),
    ]
    summary = dict(theory=dict(n=EX2_N, P=float(theory.P), magnitude=float(theory.magnitude),
                               tip=theory.tip.tolist()), estimates=est, worlds={m: worlds[m][1] for m in models})
    return lines, summary


# ---------------------------------------------------------------------------------------------------------------
# Row 4: Table 3 (seed 000 Sec. 6.3): force sensing on a 100 mm NiTi tube
# ---------------------------------------------------------------------------------------------------------------
def seed_table3_stats() -> dict:
    """Max and RMS of seed Table 3's own errors: magnitude [%] against the nominal 118 mN, direction [deg] sensed
    minus actual."""
    mag = 100.0 * (SEED_T3[:, 2] / 118.0 - 1.0)
    ang = SEED_T3[:, 0] - SEED_T3[:, 1]
    rms = lambda v: float(np.sqrt(np.mean(v * v)))  # noqa: E731
    return dict(mag_max=float(np.max(np.abs(mag))), mag_rms=rms(mag), dir_max=float(np.max(np.abs(ang))),
                dir_rms=rms(ang))


def tube_load(direction_deg: float) -> np.ndarray:
    """Seed Table 3's load [N] on the tube's tip in the clamp frame: 118 mN at direction_deg from +y towards -x
    (F = |F| (-sin phi, cos phi), i.e. n_F = tan phi, Howell's sign)."""
    phi = math.radians(direction_deg)
    return TUBE_LOAD * np.array([-math.sin(phi), math.cos(phi)])


def _observe(cl: np.ndarray, theta: float, noise, rng) -> tuple:
    """A tracker's view of a loaded shape: (tip angle [rad], tip [m], T3_POINTS centreline points [m] spread along
    the wire, clamp and tip excluded), each with independent Gaussian noise of NoiseStd ``noise`` (None: exact)."""
    idx = np.linspace(0, len(cl) - 1, T3_POINTS + 2).round().astype(int)[1:-1]
    tip, pts = cl[-1].copy(), cl[idx].copy()
    if noise is not None:
        theta = theta + rng.normal(0.0, noise.tip_angle)
        tip += rng.normal(0.0, noise.tip, 2)
        pts += rng.normal(0.0, noise.centerline, pts.shape)
    return theta, tip, pts


def _stats(rows: list) -> dict:
    """Max and RMS of |magnitude error| [%] and |direction error| [deg] over _est_numbers dicts, and how many were
    flagged invalid by their estimator."""
    mag = np.array([100.0 * r["magnitude_error"] for r in rows])
    ang = np.array([r["direction_error"] for r in rows])
    return dict(mag_max=float(np.max(np.abs(mag))), mag_rms=float(np.sqrt(np.mean(mag * mag))),
                dir_max=float(np.max(np.abs(ang))), dir_rms=float(np.sqrt(np.mean(ang * ang))),
                count=len(rows), flagged=int(sum(not r["valid"] for r in rows)))


T3_CONDITIONS = (("clean", None), ("noisy", TRACKER_NOISE), ("fine", FINE_NOISE))


def table3_world(model: str, quick: bool) -> tuple:
    """Table 3 in a world: the tube's loaded shape for each of seed Table 3's actual load directions (every third in
    quick mode), then per observation (noise-free once; with TRACKER_NOISE and with FINE_NOISE, 3 seeded draws per
    direction in quick mode, 20 otherwise) the seed's scan on the tip pose (interpolation over the shapes' tip angles
    +- 0.1 rad x n_F in [tan -5, tan 55 deg]), our fit on the tip pose, our fit on the whole centreline and the tip
    pose (weighted by the condition's noise, TRACKER_NOISE when noise-free).  (cells of the nine sub-rows: three
    methods x T3_CONDITIONS; numbers)."""
    EI = TUBE_E * TUBE_I
    dirs = SEED_T3[::3, 1] if quick else SEED_T3[:, 1]
    shapes = [loaded_shape(model, TUBE_E, TUBE_I, TUBE_L, tube_load(d)) for d in dirs]
    ths = [th for _, th in shapes]
    interp = InterpolatedCantilever((min(ths) - 0.1, max(ths) + 0.1),
                                    (math.tan(math.radians(-5.0)), math.tan(math.radians(55.0))))
    rng = np.random.default_rng(2012)
    out = {}
    for label, noise in T3_CONDITIONS:
        res = {"scan": [], "tip": [], "centreline": []}
        kw = dict(noise_std=noise or TRACKER_NOISE, chi_tol=1e-4 if noise else 1e-12)
        for d, (cl, th) in zip(dirs, shapes):
            for _ in range(1 if noise is None else 3 if quick else 20):
                th_o, tip, pts = _observe(cl, th, noise, rng)
                ests = (seed_scan_estimate(TUBE_L, EI, th_o, tip, interp.n_range, model=interp),
                        estimate_force(TUBE_L, EI, th_o, tip=tip, **kw),
                        estimate_force(TUBE_L, EI, th_o, tip=tip, centerline=pts, **kw))
                for key, e in zip(res, ests):
                    res[key].append(_est_numbers(e, tube_load(d)))
        out[label] = {k: _stats(v) for k, v in res.items()}
    nums = dict(directions_deg=dirs.tolist(), tip_angles=ths, tips=[cl[-1].tolist() for cl, _ in shapes], **out)
    cells = [_stats_cell(out[lab][k]) for k in ("scan", "tip", "centreline") for lab, _ in T3_CONDITIONS]
    return cells, nums


def _stats_cell(st: dict) -> str:
    flag = f"; {st['flagged']} of {st['count']} flagged invalid" if st["flagged"] else ""
    return (f"\\|F\\| max {st['mag_max']:.2f} % RMS {st['mag_rms']:.2f} %; direction max {st['dir_max']:.2f}° "
            f"RMS {st['dir_rms']:.2f}° ({st['count']} estimates{flag})")


def row_table3(models, quick: bool) -> tuple:
    """Row 4 (seed 000 Table 3): (lines, summary)."""
    seed = seed_table3_stats()
    worlds = {m: table3_world(m, quick) for m in models}
    w = lambda k: {m: worlds[m][0][k] for m in models}  # noqa: E731
    seed_cell = (f"\\|F\\| max {seed['mag_max']:.1f} % RMS {seed['mag_rms']:.1f} %; direction max "
                 f"{seed['dir_max']:.1f}° RMS {seed['dir_rms']:.1f}° (15 trials, optical tracker)")
    noisy = lambda nz: (f"tracker noise {nz.tip * 1e3:.2f} mm per axis, {math.degrees(nz.tip_angle):.2f}°, "  # noqa
                        f"centreline {nz.centerline * 1e3:.2f} mm")
    conds = ["noise-free"] + [noisy(nz) for _, nz in T3_CONDITIONS[1:]]
    methods = [("seed's scan (Fig. 11), tip pose", "scan over n_F on the interpolation, P by eq. A9", seed_cell),
               ("our fit, tip pose alone", "estimate_force(tip, tip angle)", "- (not in seed)"),
               (f"our fit, whole centreline ({T3_POINTS} points) + tip pose", "estimate_force(centerline, tip, "
                "tip angle)", "- (not in seed)")]
    lines = []
    for i, (what, how, seed_c) in enumerate(methods):
        for j, cond in enumerate(conds):
            lines.append(_line(f"4 Table 3: {what}, {cond}", seed_c if j else "-",
                               f"{how}; loaded shapes from the world (columns right)", w(len(conds) * i + j)))
    return lines, dict(seed=seed, worlds={m: worlds[m][1] for m in models})


# ---------------------------------------------------------------------------------------------------------------
# Row 5: Fig. 17 (seed 000 Sec. 6.1): mode I tip error in the closed-loop harness
# ---------------------------------------------------------------------------------------------------------------
FIG17_VARIANTS = (("no compensation, vision correction off", dict(correction=False), "close to 1.5 mm"),
                  ("eq. 28 diag(0.75, 1, 1), vision correction off", dict(correction=False, compensation="seed_eq28"),
                   "within 0.5 mm"),
                  ("vision correction on, no compensation", dict(), "- (future work in the seed)"))
ORIENT_ON, ORIENT_OFF = 0.5, 6.0   # [s] the wire-angle joystick full on (0.1 rad/s): the angle tube 0 -> 30 deg


def orient_joystick(t: float) -> tuple:
    """Joystick (sensor_msgs/Joy axes, buttons) at t [s]: enable held, ORIENT requested at 0.3 s, the wire-angle
    axis full on from ORIENT_ON to ORIENT_OFF (tests/test_closed_loop.py's mode I manoeuvre)."""
    axes, buttons = [0.0] * 6, [1, 0, 0, 0, 0]
    if 0.3 <= t < 0.4:
        buttons[2] = 1
    if ORIENT_ON <= t < ORIENT_OFF:
        axes[3] = 1.0
    return axes, buttons


def harness_scene(model: str, folder: str) -> str:
    """A scene YAML in folder over the model's shipped scene (its ``base``: scene.yaml for "elastica",
    scene_rod.yaml for "rod") with the tissue 6 mm below the wire (free-space mode I, seed Fig. 17); its path."""
    import yaml

    from ctr_common.config import config_file

    base = config_file("ctr_sim", "scene_rod.yaml" if model == "rod" else "scene.yaml")
    doc = dict(base=str(Path(base).resolve()), surface=dict(point=[0.0, -6e-3, 0.0]),
               vessel=dict(entry=[0.0, -6e-3, 0.0]))
    path = Path(folder) / f"scene_paper_{model}.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return str(path)


def fig17_world(model: str, quick: bool) -> tuple:
    """Fig. 17 in the harness on a world: the angle tube turned from 0 to its 30 deg limit (5 mm of extension, the
    seed's 10 x 0.5 mm) in ORIENT with the tip held, the largest distance [m] of the true tip from the controller's
    tip reference (ClosedLoopLog.orient_drift) per FIG17_VARIANTS."""
    if quick:
        return ["skipped (--quick)"] * len(FIG17_VARIANTS), None
    from ctr_sim.closed_loop import ClosedLoop, ClosedLoopParams

    nums = {}
    with tempfile.TemporaryDirectory() as folder:
        path = harness_scene(model, folder)
        for name, kw, _ in FIG17_VARIANTS:
            cl = ClosedLoop(scene=path, params=ClosedLoopParams(camera_origin_px=(330.0, 200.0), **kw))
            if cl.scene.model != model:
                raise RuntimeError(f"scene model {model!r} requested, the harness built {cl.scene.model!r}")
            log = cl.run(orient_joystick, ORIENT_OFF + 0.3)
            nums[name] = dict(drift=log.orient_drift(), fault=log.fault,
                              tube_angle=float(log.true_joints[-1, 3] / cl.robot.angle_tube_radius),
                              tip_angle=float(log.tip_angle[-1]))
            progress(f"Fig. 17, {model} world, {name}: {nums[name]['drift'] * 1e3:.3f} mm")
    cells = [f"{v['drift'] * 1e3:.3f} mm" + (f" (fault: {v['fault']})" if v["fault"] else "") for v in nums.values()]
    return cells, nums


def row_fig17(models, quick: bool) -> tuple:
    """Row 5 (seed 000 Fig. 17, eq. 28): (lines, summary)."""
    worlds = {m: fig17_world(m, quick) for m in models}
    how = ("harness: rendered images + segmentation, 30 ms latency, 0.2 mm backlash, bore deficit; largest true tip "
           "drift over the 30° turn")
    lines = [_line(f"5 Fig. 17: mode I tip error, {name}", seed, how, {m: worlds[m][0][k] for m in models})
             for k, (name, _, seed) in enumerate(FIG17_VARIANTS)]
    return lines, dict(worlds={m: worlds[m][1] for m in models})


# ---------------------------------------------------------------------------------------------------------------
# Row 6: Fig. 19 a-l (seed 000 Sec. 6.2): the whole stent delivery in the closed-loop harness
# ---------------------------------------------------------------------------------------------------------------
# (panels, what the seed shows, what differs in ours and why)
FIG19_PANELS = (
    ("a", "initial setup: tubes home, 5 mm of guide wire out, 1 mm channel in agar",
     "differs: the wire starts retracted to 1.5 mm: 5 mm of our 70 um wire buckles at 6.7 mN, below the "
     "phantom's 10 mN puncture (scene.yaml); it is fed to length in mode II"),
    ("b-c", "poke through the channel's top surface by XYZ stage velocity control",
     "as the seed; the operator pokes until the tip is through (the wire_in_vessel condition); puncture threshold "
     "assumed 10 mN (agar; the seed gives 20 mN for a retinal vessel, Sec. 5)"),
    ("d-f", "mode I: the angle tube extends, the wire turns parallel to the vessel, the tip held",
     "differs: auto-orient to the operator's x_T line (seed: joystick); in contact the stage also relieves the load"),
    ("g-h", "mode II: the wire and the stent pusher advance along the vessel",
     "differs: the vessel guides the wire (the stage holds, relieving the load); the seed ran eq. 27"),
    ("i", "the stent at the target site", "as the seed; the operator stops at the scene's target depth"),
    ("j", "the stent pusher retracts", "differs: wire and pusher retract together until the tip is out of the hole"),
    ("k", "the angle tube retracts",
     "differs: after a 1 mm lift-off, so that the wire swinging back clears the surface"),
    ("l", "the robot rises; the stent stays in the vessel", "as the seed"),
)


def fig19_figures(cl, log) -> dict:
    """The figures of one harness run of the scripted delivery (demo_joystick.yaml) per FIG19_PANELS, SI units,
    frame W: the wire's free length and the tip's clearance above the surface at the start; the puncture's time
    and the largest true load before it; mode I's turn of the wire at the exit A (theta_L1: the elastica world
    keeps the inserted wire along x_T, so its tip angle does not turn), the tip angle's final error to x_T, the tip's
    largest drift (ClosedLoopLog.orient_tip_drift) and the largest true load; mode II's wire feed, the tip's
    largest distance from the x_T line over the first advance (ClosedLoopLog.advance_lateral_error) and the
    stage's travel; the stent's depth and target; the pusher's and wire's retraction; the angle tube's extension
    before and after (k); the stage's rise (l); delivered and fault."""
    from ctr_control.modes import Mode

    sc, tj, t = cl.scene, log.true_joints, log.t
    u = np.asarray(sc.vessel_direction, float)[:2]
    n = np.asarray(sc.surface_normal, float)[:2]
    clearance0 = float((log.tip_world[0] - np.asarray(sc.surface_point, float)[:2]) @ n)
    punct = np.flatnonzero(log.punctured)
    k_p = int(punct[0]) if punct.size else len(t)
    load = np.hypot(*log.force_true.T)
    orient = np.flatnonzero(log.mode_mask(Mode.ORIENT))
    advance = np.flatnonzero(log.mode_mask(Mode.ADVANCE))
    out = dict(wire_free_length=float(tj[0, 5]), tip_clearance=clearance0,
               puncture_t=float(t[k_p]) if punct.size else math.nan,
               puncture_load=float(load[:k_p].max()) if k_p else math.nan,
               delivered=bool(cl.world.stent_delivered), fault=log.fault,
               stent_depth=float(cl.world.stent_depth), stent_target=float(sc.stent_target_depth))
    if orient.size:
        a, b = int(orient[0]), int(orient[-1])
        err = (log.tip_angle[b] - math.atan2(u[1], u[0]) + math.pi) % (2 * math.pi) - math.pi
        out.update(orient_turn=float(log.exit_angle[b] - log.exit_angle[a]), orient_final_error=float(err),
                   orient_drift=float(log.orient_tip_drift()), orient_load_max=float(load[orient].max()),
                   angle_tube_max=float(tj[:, 3].max()))
    if advance.size:
        stretch = log.first_advance_stretch(np.array([u[0], u[1], 0.0]))
        a = int(advance[0])
        out.update(feed=float(tj[advance, 5].max() - tj[a, 5]),
                   advance_lateral=float(log.advance_lateral_error(np.array([u[0], u[1], 0.0]), mask=stretch)),
                   advance_stage_travel=float(np.max(np.hypot(*(tj[advance, :2] - tj[a, :2]).T))),
                   pusher_max=float(tj[:, 4].max()), pusher_end=float(tj[-1, 4]), wire_end=float(tj[-1, 5]))
    out.update(angle_tube_end=float(tj[-1, 3]), stage_rise=float(tj[-1, 1] - tj[:, 1].min()),
               load_after_release=float(load[int(advance[-1]) + 1:].max()) if advance.size else math.nan)
    return out


def _fig19_cells(f: dict) -> list:
    """One world's cells, in FIG19_PANELS order, from fig19_figures."""
    mm, deg = 1e3, 180.0 / math.pi
    get = lambda k: f.get(k, math.nan)  # noqa: E731
    return [f"wire {get('wire_free_length') * mm:.2f} mm out, tip {get('tip_clearance') * mm:.3f} mm above the "
            "surface",
            f"punctured at {get('puncture_t'):.2f} s, largest load before {get('puncture_load') * 1e3:.1f} mN",
            f"wire turned {get('orient_turn') * deg:.1f}° at the exit (tube out {get('angle_tube_max') * mm:.2f} mm), "
            f"tip {get('orient_final_error') * deg:+.2f}° off x_T; tip drift {get('orient_drift') * 1e6:.0f} um; "
            f"load ≤ {get('orient_load_max') * 1e3:.1f} mN",
            f"wire fed {get('feed') * mm:.2f} mm; tip ≤ {get('advance_lateral') * 1e6:.0f} um off the x_T line, "
            f"stage moved {get('advance_stage_travel') * 1e6:.0f} um",
            f"stent at {get('stent_depth') * mm:.3f} mm (target {get('stent_target') * mm:.2f} mm)",
            f"pusher {get('pusher_max') * mm:.2f} -> {get('pusher_end') * mm:.2f} mm, wire -> "
            f"{get('wire_end') * mm:.2f} mm",
            f"angle tube {get('angle_tube_max') * mm:.2f} -> {get('angle_tube_end') * mm:.2f} mm, load after "
            f"the release ≤ {get('load_after_release') * 1e3:.2f} mN",
            f"stage up {get('stage_rise') * mm:.2f} mm; " + ("delivered" if f.get("delivered") else
                                                            f"NOT delivered {f.get('fault', '')}")]


def fig19_world(model: str, quick: bool) -> tuple:
    """Fig. 19 on a world: the shipped delivery script (demo_joystick.yaml) with the demo's operator in the harness
    (ctr_sim.closed_loop.run_procedure: rendered images, the shipped vision, force and controller pipelines) on the
    model's shipped scene; (cells, figures)."""
    if quick:
        return ["skipped (--quick)"] * len(FIG19_PANELS), None
    from ctr_common.config import config_file
    from ctr_sim.closed_loop import run_procedure

    cl, log = run_procedure(scene_yaml=config_file("ctr_sim", "scene_rod.yaml" if model == "rod" else "scene.yaml"))
    if cl.scene.model != model:
        raise RuntimeError(f"scene model {model!r} requested, the harness built {cl.scene.model!r}")
    f = fig19_figures(cl, log)
    progress(f"Fig. 19, {model} world: {'delivered' if f['delivered'] else 'NOT delivered'}, "
             f"drift {f.get('orient_drift', math.nan) * 1e6:.0f} um")
    return _fig19_cells(f), f


def row_fig19(models, quick: bool) -> tuple:
    """Row 6 (seed 000 Fig. 19 a-l): (lines, summary)."""
    worlds = {m: fig19_world(m, quick) for m in models}
    lines = [_line(f"6 Fig. 19 ({panel})", what, differs,
                   {m: worlds[m][0][k] for m in models})
             for k, (panel, what, differs) in enumerate(FIG19_PANELS)]
    return lines, dict(worlds={m: worlds[m][1] for m in models})


# ---------------------------------------------------------------------------------------------------------------
# The document
# ---------------------------------------------------------------------------------------------------------------
HEADER = ("row", "seed 000", "ours", "ours vs elastica world", "ours vs independent world")


def markdown(lines: list, quick: bool, seconds: float) -> str:
    """docs/paper.md: the table of every line and the notes on its parameters and gaps."""
    out = ["# Seed 000 reproduced (`make paper`)", "",
           f"Generated by `python bench/paper.py{' --quick' if quick else ''}` in {seconds:.0f} s "
           f"({'quick: fewer loads, draws and repeats, no harness' if quick else 'full run'}). Seed 000 is Wei & "
           "Simaan 2012 (docs/seeds.md, with its errata); its numbers are as printed. \"ours\" is our model alone; "
           "\"ours vs elastica world\" runs the same method on the shapes of today's simulator world "
           "(ctr_sim.world.World, scene `model: elastica`: the exact cantilever of ctr_kinematics.beam, i.e. the "
           "model our estimators fit, so that column checks consistency, not physics); \"ours vs independent "
           "world\" on those of the discretised rod world (scene `model: rod`).", "",
           "| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for ln in lines:
        cells = [ln["label"], ln["seed"], ln["ours"], ln["worlds"]["elastica"], ln["worlds"]["rod"]]
        out.append("| " + " | ".join(c.replace("\n", " ") for c in cells) + " |")
    out += ["", "## Notes", "",
            "- Conventions: clamp frame (x along the clamp tangent, y to the bending side), tip load F = P (-n_F, 1) "
            "(Howell's sign), \\|F\\| = \\|P\\| sqrt(1 + n_F^2) (Table 2's \"force magnitude\", docs/seeds.md); a "
            "direction in degrees is atan(n_F); direction errors are the angle between estimated and true force "
            "vectors, magnitude errors relative to the true \\|F\\|.",
            "- Row 2: wall-time medians (time.perf_counter) on this machine, shared, under `nice`; the seed's method "
            "is bench/bench_beam.py's and bench/bench_force.py's stand-in measured in the same run. The seed's "
            "MATLAB times (Pentium 4, 3 GHz) are context only.",
            "- Row 3: our fit weights the printed tip by its rounding (10 um / sqrt(12) per axis) and the tip angle "
            "by 0.01°; the seed's scan uses its own interval n_F in [tan 30°, tan 60°] and the interpolation over "
            "θ_L in [0, 30°]. A world's \"printed\" observation is its tip rounded to 0.01 mm and its angle to 1°.",
            f"- Row 4: the tube's I = π (OD^4 - ID^4) / 64 = {TUBE_I:.4g} m^4, E = {TUBE_E / 1e9:.2f} GPa "
            f"(EI = {TUBE_E * TUBE_I:.4g} N m^2); loads 118 mN in seed Table 3's 15 actual directions (15.0-48.0°; "
            "every third in quick mode). The seed states no tracker accuracy; ours is assumed: "
            f"{TRACKER_NOISE.tip * 1e3:.1f} mm per axis on the tip, {math.degrees(TRACKER_NOISE.tip_angle):.2f}° "
            f"on its angle, {TRACKER_NOISE.centerline * 1e3:.1f} mm on each of {T3_POINTS} centreline points, and "
            "a 5x better one; 20 seeded draws per direction (3 in quick mode); the fits weight by the same noise "
            "(by the first when noise-free). The seed's scan runs on the interpolation over the loaded tip angles "
            "+- 0.1 rad x n_F in [tan -5°, tan 55°]; \"flagged\" counts estimates their method marked invalid "
            "(included in the statistics).",
            "- Row 5: tests/test_closed_loop.py's mode I manoeuvre (tissue 6 mm below the wire) on scene.yaml "
            "(elastica) and scene_rod.yaml (the independent world with its effects). The seed's 1.5 mm "
            "and 0.5 mm were measured on its bench, whose exit-angle deficit eq. 28 was tuned to; our world's bore "
            "deficit is a model of that effect, not the seed's bench, so eq. 28 is not expected to help here.",
            "- Row 6: the seed shows Fig. 19 as photographs and gives no numbers; ours are the harness's ground "
            "truth of one run of the demo's script per world (scene.yaml, scene_rod.yaml). Mode I's tip drift is "
            "the true tip's largest displacement from where ORIENT began; with the tip through the hole it is "
            "mostly the inserted length turning with the wire about the hole."]
    return "\n".join(out) + "\n"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(_ROOT / "docs" / "paper.md"), help="Markdown file to write")
    ap.add_argument("--quick", action="store_true", help="smoke test: fewer loads, draws, repeats; no harness")
    args = ap.parse_args(argv)
    lines, summary = [], dict(quick=bool(args.quick), out=str(args.out))
    for key, fn, extra in (("example1", row_example1, ()), ("table1", row_table1, (args.quick,)),
                           ("table2", row_table2, ()), ("table3", row_table3, (args.quick,)),
                           ("fig17", row_fig17, (args.quick,)), ("fig19", row_fig19, (args.quick,))):
        progress(f"{key} ...")
        rows, summary[key] = fn(MODELS, *extra)
        lines += rows
    summary["seconds"] = time.monotonic() - T0
    Path(args.out).write_text(markdown(lines, args.quick, summary["seconds"]), encoding="utf-8")
    progress(f"wrote {args.out}")
    print(json.dumps(summary, default=float))
    return summary


if __name__ == "__main__":
    main()
