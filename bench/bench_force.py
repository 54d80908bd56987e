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
Run: python bench/bench_force.py   (PYTHONPATH with ctr_kinematics and ctr_force, or the project venv)
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("ctr_kinematics", "ctr_force"):
    if str(_ROOT / _pkg) not in sys.path:
        sys.path.insert(0, str(_ROOT / _pkg))

from ctr_force import sensing  # noqa: E402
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


if __name__ == "__main__":
    main()
