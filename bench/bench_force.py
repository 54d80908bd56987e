"""Benchmark of ctr_force.sensing against the seed's force-sensing scan (seed 000 Sec. 5, Fig. 11).

Prints, for the default guide wire (5 mm of 70 um NiTi, E = 57.85 GPa) at seed example 2's load
(theta_L = 20 deg, n = 1.5) observed with 5 um / 0.2 deg noise, the median wall time over repeats
(time.perf_counter; the fastest, and the median CPU time of the thread, time.thread_time, beside
it: on a shared machine the wall time also counts the time other processes hold the core) of
  - estimate_force with a 200-point centreline (cold start on one frame and over 20 frames, and
    warm-started from the previous frame's estimate, as the 10 Hz force node would run it), goal
    <= 1 ms;
  - estimate_force from the tip and tip angle only;
  - estimate_force with the n-interval prior (|F| posterior);
  - seed_scan_estimate (101 n samples on the interpolation model; the seed reports 17 ms in MATLAB),
    with and without building the interpolation model;
and the errors of the normal force component and of |F| against the truth over a few frames.

In the vessel (section in_vessel, also alone with --in-vessel): 24 frames of a wire fed on through a hole H
(a sequence, ctr_sim.world's "Inside the vessel" model: the exact cantilever A..H of beam.solve_cantilever, 3.4 mm,
loaded at H within the hole's friction cone about its normal, then 0.3-1.6 mm fed straight on, kinked 5 deg at H,
then again kinked 1 deg; 5 um / 0.5 deg / 10 um noise, a point every 20 um), per frame the median wall and thread
CPU time of
  - ctr_force.hole_fit.estimate_force_in_vessel, cold and warm-started (the previous frame's result and its
    inserted length plus the feed, as the force node tracks it), goal <= 3 ms median;
  - ctr_force.sensing.estimate_force_through_hole (the search over fits), cold and with inserted_hint;
  - estimate_force on the whole wire (the tip-loaded model) with the hole prior about its tip's normal;
and each one's |F| error against the truth (median / p95; |F| under the hole prior, the force node's reading).
Run: python bench/bench_force.py [--in-vessel]   (PYTHONPATH with ctr_kinematics and ctr_force, or the project venv)
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("ctr_kinematics", "ctr_force"):
    if str(_ROOT / _pkg) not in sys.path:
        sys.path.insert(0, str(_ROOT / _pkg))

from ctr_force import hole_fit, sensing  # noqa: E402
from ctr_kinematics import beam  # noqa: E402
from ctr_kinematics.interpolation import InterpolatedCantilever  # noqa: E402

LENGTH = 5e-3
EI = 57.85e9 * math.pi * (0.07e-3) ** 4 / 64
N_RANGE = (math.tan(math.pi / 6), math.tan(math.pi / 3))
NOISE = {"centerline": 5e-6, "tip_angle": math.radians(0.2), "tip": 5e-6}


def _median_time(fn, repeats):
    """Median wall time [s] over repeats (time.perf_counter); the fastest wall time and the median
    thread CPU time (time.thread_time) [s] are kept in _FASTEST and _CPU."""
    times, cpu = [], []
    for _ in range(repeats):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    _FASTEST.append(float(np.min(times)))
    _CPU.append(float(np.median(cpu)))
    return float(np.median(times))


_FASTEST, _CPU = [], []


def _frames(count, rng, truth, n_points=200):
    out = []
    for _ in range(count):
        s = np.sort(rng.uniform(0.0, LENGTH, n_points))
        s[-1] = LENGTH
        _, x, y = truth.shape(s)
        pts = np.column_stack([x, y]) + rng.normal(0.0, NOISE["centerline"], (n_points, 2))
        out.append((truth.tip_angle + rng.normal(0.0, NOISE["tip_angle"]), pts, pts[-1].copy()))
    return out


def main():
    rng = np.random.default_rng(2012)
    truth = beam.solve_cantilever(LENGTH, EI, math.radians(20), 1.5)
    frames = _frames(20, rng, truth)
    theta, pts, tip = frames[0]
    repeats = 200

    cold = _median_time(lambda: sensing.estimate_force(LENGTH, EI, theta, centerline=pts, noise_std=NOISE),
                        repeats)
    cycle = iter(range(10 ** 9))

    def next_frame():
        th, p, _ = frames[next(cycle) % len(frames)]
        return sensing.estimate_force(LENGTH, EI, th, centerline=p, noise_std=NOISE)

    cold_all = _median_time(next_frame, repeats)
    previous = sensing.estimate_force(LENGTH, EI, frames[1][0], centerline=frames[1][1], noise_std=NOISE)
    warm = _median_time(lambda: sensing.estimate_force(LENGTH, EI, theta, centerline=pts, noise_std=NOISE,
                                                       initial=previous), repeats)
    tip_only = _median_time(lambda: sensing.estimate_force(LENGTH, EI, theta, tip=tip, noise_std=NOISE), 50)
    prior = _median_time(lambda: sensing.estimate_force(LENGTH, EI, theta, centerline=pts, noise_std=NOISE,
                                                        prior=("n_interval",) + N_RANGE), 5)
    model = InterpolatedCantilever((0.0, math.radians(32)), N_RANGE)
    seed = _median_time(lambda: sensing.seed_scan_estimate(LENGTH, EI, theta, tip, N_RANGE, model=model), 9)
    seed_build = _median_time(lambda: sensing.seed_scan_estimate(LENGTH, EI, theta, tip, N_RANGE,
                                                                 tip_angle_range=(0.0, math.radians(32))), 3)

    fn_true = float(truth.force @ np.array([-math.sin(truth.tip_angle), math.cos(truth.tip_angle)]))
    err = {"ours": [], "ours_prior": [], "seed": [], "mag_prior": [], "mag_seed": []}
    for th, p, t in frames:
        est = sensing.estimate_force(LENGTH, EI, th, centerline=p, noise_std=NOISE, prior=("n_interval",) + N_RANGE)
        scan = sensing.seed_scan_estimate(LENGTH, EI, th, t, N_RANGE, model=model)
        err["ours"].append(abs(est.normal_force / fn_true - 1))
        err["ours_prior"].append(abs(est.prior_magnitude.normal_mean / fn_true - 1))
        err["seed"].append(abs(scan.normal_force / fn_true - 1))
        err["mag_prior"].append(abs(est.prior_magnitude.median / truth.magnitude - 1))
        err["mag_seed"].append(abs(scan.magnitude / truth.magnitude - 1))

    def extra(k):
        return f"fastest {_FASTEST[k] * 1e3:.3f} ms, CPU {_CPU[k] * 1e3:.3f} ms"

    print("ctr_force.sensing benchmark (theta_L 20 deg, n 1.5, 5 um / 0.2 deg noise; medians)")
    print(f"  estimate_force, 200-point centreline, cold start : {cold * 1e3:8.3f} ms   (goal <= 1 ms: "
          f"{'met' if cold <= 1e-3 else 'NOT met'}; {extra(0)})")
    print(f"  estimate_force, the same over 20 frames          : {cold_all * 1e3:8.3f} ms   ({extra(1)})")
    print(f"  estimate_force, 200-point centreline, warm start : {warm * 1e3:8.3f} ms   (goal <= 1 ms: "
          f"{'met' if warm <= 1e-3 else 'NOT met'}; {extra(2)})")
    print(f"  estimate_force, tip + tip angle only             : {tip_only * 1e3:8.3f} ms")
    print(f"  estimate_force, centreline + n-interval prior    : {prior * 1e3:8.3f} ms")
    print(f"  seed_scan_estimate (seed Fig. 11), 101 n samples : {seed * 1e3:8.3f} ms   "
          f"(seed: 17 ms in MATLAB; {extra(5)}); ours cold / seed = {cold / seed:.3f}")
    print(f"  seed_scan_estimate incl. building the model      : {seed_build * 1e3:8.3f} ms")
    print(f"  normal force error over {len(frames)} frames (median / max): ours "
          f"{100 * np.median(err['ours']):.2f} / {100 * np.max(err['ours']):.2f} %, ours with prior "
          f"{100 * np.median(err['ours_prior']):.2f} / {100 * np.max(err['ours_prior']):.2f} %, seed scan "
          f"{100 * np.median(err['seed']):.2f} / {100 * np.max(err['seed']):.2f} %   (goal 3 % p95)")
    print(f"  |F| error (median / max): ours (prior median) {100 * np.median(err['mag_prior']):.2f} / "
          f"{100 * np.max(err['mag_prior']):.2f} %, seed scan {100 * np.median(err['mag_seed']):.2f} / "
          f"{100 * np.max(err['mag_seed']):.2f} %   (seed: 2 % in simulation, noise-free)")



# --- in the vessel ----------------------------------------------------------------------------------------------
HOLE_NOISE = {"centerline": 5e-6, "tip_angle": math.radians(0.5), "tip": 10e-6}
HOLE_MU = 0.1                                   # the hole prior's friction coefficient (force_node hole_friction)


def _hole_prior(th):
    """The force node's hole prior for a relative angle th [rad] at H: the friction cone about the wire's normal
    on the side it is bent to (force_node._prior, prior_in_vessel = hole)."""
    side = math.copysign(1.0, th)
    return ("contact", side * np.array([-math.sin(th), math.cos(th)]), HOLE_MU)


def _vessel_frames(count, rng, s_h=3.4e-3, kink=math.radians(-5.0), spacing=20e-6):
    """A wire fed on through a hole: (length, tip_angle, tip, centerline, l_in, truth Cantilever) per frame.

    The cantilever A..H (s_h [m]) is beam.solve_cantilever at a relative end angle drifting from 0.22 to 0.26 rad,
    its load at H turned from the normal at H towards the wire's inward tangent by friction (a random fraction of
    the cone's half angle atan(HOLE_MU)); beyond H, l_in from 0.3 to 1.6 mm straight along the end tangent turned
    by kink [rad]; noise HOLE_NOISE on every point and the tip angle (the end B is the last noisy point)."""
    out = []
    for k, l_in in enumerate(np.linspace(0.3e-3, 1.6e-3, count)):
        th = 0.22 + 0.04 * k / max(count - 1, 1)
        phi = th + 0.5 * math.pi + rng.uniform(0.0, 0.8) * math.atan(HOLE_MU)   # the load's angle
        truth = beam.solve_cantilever(s_h, EI, th, -1.0 / math.tan(phi))
        _, x, y = truth.shape(np.append(np.arange(spacing, s_h, spacing), s_h))
        body = np.column_stack([x, y])
        d = th + kink
        tail = body[-1] + np.outer(np.arange(spacing, l_in + 1e-12, spacing), [math.cos(d), math.sin(d)])
        pts = np.vstack([body, tail]) + rng.normal(0.0, HOLE_NOISE["centerline"], (len(body) + len(tail), 2))
        theta = d + rng.normal(0.0, HOLE_NOISE["tip_angle"])
        out.append((s_h + l_in, theta, pts[-1].copy(), pts[:-1], l_in, truth))
    return out


def _per_frame(run, frames, passes):
    """Median wall and thread CPU time [s] of run(k) over the frames, each timed passes times, and the results of
    the first pass."""
    wall, cpu, results = [], [], []
    for p in range(passes):
        for k in range(len(frames)):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            r = run(k)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
            if p == 0:
                results.append(r)
    return float(np.median(wall)), float(np.median(cpu)), results


def in_vessel(count=24, passes=5, kink_deg=-5.0):
    frames = _vessel_frames(count, np.random.default_rng(4), kink=math.radians(kink_deg))

    def new_cold(k):
        length, th, tip, cl, _, _ = frames[k]
        return hole_fit.estimate_force_in_vessel(length, EI, th, tip, cl, noise_std=HOLE_NOISE, prior=_hole_prior)

    # warm: the previous frame's result (its own, from a first cold frame), l_in hinted as the last one + the feed
    def tracked(estimate, with_initial):
        previous = {}

        def run(k):
            length, th, tip, cl, _, _ = frames[k]
            prev = previous.get(k - 1)
            hint = None if prev is None else prev.inserted_length + (length - frames[k - 1][0])
            extra = dict(initial=prev) if with_initial else {}
            previous[k] = estimate(length, EI, th, tip, cl, noise_std=HOLE_NOISE, prior=_hole_prior,
                                   inserted_hint=hint, **extra)
            return previous[k]
        return run

    new_warm = tracked(hole_fit.estimate_force_in_vessel, True)

    def old_cold(k):
        length, th, tip, cl, _, _ = frames[k]
        return sensing.estimate_force_through_hole(length, EI, th, tip, cl, noise_std=HOLE_NOISE, prior=_hole_prior)

    old_warm = tracked(sensing.estimate_force_through_hole, False)

    def whole(k):
        length, th, tip, cl, _, _ = frames[k]
        return sensing.estimate_force(length, EI, th, tip=tip, centerline=cl, noise_std=HOLE_NOISE,
                                      prior=_hole_prior(th))

    rows = [("estimate_force_in_vessel, cold", new_cold, passes, True),
            ("estimate_force_in_vessel, warm (previous frame)", new_warm, passes, True),
            ("estimate_force_through_hole (search), cold", old_cold, 1, False),
            ("estimate_force_through_hole, inserted_hint", old_warm, 1, False),
            ("estimate_force, whole wire, hole prior", whole, passes, False)]
    print(f"in the vessel: {count} frames, cantilever 3.4 mm + 0.3-1.6 mm fed through the hole ({kink_deg:g} deg "
          "kink), 5 um / 0.5 deg / 10 um noise, hole prior mu 0.1; per frame (medians), |F| error vs the truth")
    goal = {}
    for name, run, n_pass, is_new in rows:
        wall, cpu, res = _per_frame(run, frames, n_pass)
        mags, l_err, valid = [], [], 0
        for r, (_, _, _, _, l_in, truth) in zip(res, frames):
            est = r if isinstance(r, sensing.ForceEstimate) else r.estimate
            pm = est.prior_magnitude
            mag = pm.mean if pm is not None else est.magnitude
            mags.append(abs(mag / truth.magnitude - 1.0))
            valid += bool(est.valid)
            if not isinstance(r, sensing.ForceEstimate):
                l_err.append(abs(r.inserted_length - l_in))
        l_txt = (f", |l_in error| median {np.median(l_err) * 1e6:.0f} / max {np.max(l_err) * 1e6:.0f} um"
                 if l_err else "")
        iters = (f", {np.median([r.iterations for r in res]):.0f} model evaluations (median)" if is_new else "")
        print(f"  {name:48s}: wall {wall * 1e3:7.3f} ms, CPU {cpu * 1e3:7.3f} ms; |F| error median "
              f"{100 * np.median(mags):5.2f} % / p95 {100 * np.percentile(mags, 95):5.2f} %; valid {valid}/{count}"
              f"{l_txt}{iters}")
        if is_new:
            goal[name] = wall
    for name, wall in goal.items():
        print(f"  goal <= 3 ms median, {name}: {'met' if wall <= 3e-3 else 'NOT met'} ({wall * 1e3:.3f} ms)")


def _main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--in-vessel", action="store_true", help="only the in-vessel section")
    args = ap.parse_args()
    if not args.in_vessel:
        main()
    in_vessel(kink_deg=-5.0)
    in_vessel(kink_deg=-1.0)     # mode II: barely kinked, H is found by the hole prior's direction


if __name__ == "__main__":
    _main()
