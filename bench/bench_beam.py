"""Benchmark of ctr_kinematics.beam against the seed's methods (seed 000 Sec. 3.4, Table 1).

Prints, for each figure, the median over repeats (time.perf_counter) next to the seed-method stand-in
measured in the same run and the goal.  "Fresh" figures use a new load case on every call (the tip
angle of the Table 1 case, or the load, nudged by a relative 1e-9 per call, see fresh()), so no cache can hit:
* exact tip solve (solve_cantilever)                        goal <= 20 us
* exact 1000-point shape (solve_cantilever + .shape)        goal <= 0.2 ms
* the seed's interpolation (Sec. 3.3) for the same 1000-point shape
* "the seed's elliptic method" stand-in (1.1 s in MATLAB): eq. A5 by scipy.integrate.quad for P, then
  the shape by integrating the elastica ODE (solve_ivp, rtol 1e-10) with 1000 output points.
Run: python bench/bench_beam.py
"""

import itertools
import math
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "ctr_kinematics"))

from ctr_kinematics.beam import cantilever_from_load, solve_cantilever  # noqa: E402
from ctr_kinematics.interpolation import InterpolatedCantilever  # noqa: E402
from scipy.integrate import quad, solve_ivp  # noqa: E402

L, EI = 5e-3, 57.85e9 * 1.18e-18  # seed Sec. 5 guide wire
CASES = [(math.radians(d), n) for d in (10, 20, 30, 40, 50) for n in (0.0, 0.268, 0.577, 1.0)]  # Table 1 grid


def median_time(fn, repeats=7, number=None):
    """Median seconds per call of fn() over `repeats` batches of `number` calls."""
    if number is None:
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        number = max(1, int(0.02 / max(dt, 1e-9)))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter() - t0) / number)
    return statistics.median(runs)


def fresh(th, centre=math.radians(30)):
    """A new value on every call: th * (1 +- k 1e-9), k = 0, 1, 2, ..., moving towards `centre` (so the
    Table 1 edge cases stay inside the interpolation's range): a new load case each time."""
    k = itertools.count()
    step = 1e-9 if th <= centre else -1e-9
    return lambda: th * (1.0 + step * next(k))


def quadrature_shape(th, n, npts=1000):
    """Seed-method stand-in: alpha of A5 by quad (P of A9), then the elastica IVP from the clamp."""
    lam = math.sin(th) - n * math.cos(th)
    alpha = quad(lambda t: 1.0 / math.sqrt(lam - math.sin(t) + n * math.cos(t)), 0.0, th, limit=200)[0] / math.sqrt(2)
    P = alpha**2 * EI / L**2
    k0 = math.sqrt(2 * P / EI * (lam + n))  # theta'(0) from the first integral

    def f(s, z):
        return [z[1], -P / EI * (math.cos(z[0]) + n * math.sin(z[0])), math.cos(z[0]), math.sin(z[0])]

    s = np.linspace(0.0, L, npts)
    sol = solve_ivp(f, (0.0, L), [0.0, k0, 0.0, 0.0], t_eval=s, rtol=1e-10, atol=1e-14)
    return P, sol.y[0], sol.y[2], sol.y[3]


def main():
    s = np.linspace(0.0, L, 1000)
    interp = InterpolatedCantilever((math.radians(10), math.radians(50)), (0.0, 1.0), n_samples=1000)
    rows = []
    t_tip = statistics.median(median_time(lambda f=fresh(th): solve_cantilever(L, EI, f(), n)) for th, n in CASES)
    t_load = statistics.median(
        median_time(lambda f=fresh(1e-3, 1.0): cantilever_from_load(L, EI, f(), n)) for _, n in CASES[:4]
    )
    t_shape = statistics.median(
        median_time(lambda f=fresh(th): solve_cantilever(L, EI, f(), n).shape(s)) for th, n in CASES
    )
    c = solve_cantilever(L, EI, *CASES[6])
    c.shape(s)
    t_shape_cached = median_time(lambda: c.shape(s))
    t_interp = statistics.median(median_time(lambda f=fresh(th): interp.shape(f(), n, s, L)) for th, n in CASES)
    t_quad = statistics.median(median_time(lambda: quadrature_shape(th, n), repeats=3) for th, n in CASES[::4])
    t_quad_tip = statistics.median(
        median_time(lambda: quad(lambda t: 1 / math.sqrt(math.sin(th) - n * math.cos(th) - math.sin(t)
                                 + n * math.cos(t)), 0, th)) for th, n in CASES[::4]
    )
    # accuracy of the measured methods against the closed form (max position error / length)
    errs_q, errs_i = [], []
    for th, n in CASES[::4]:
        ex = solve_cantilever(L, EI, th, n)
        _, xe, ye = ex.shape(s)
        P, _, xq, yq = quadrature_shape(th, n)
        errs_q.append(np.max(np.hypot(xq - xe, yq - ye)) / L)
        _, xi, yi = interp.shape(th, n, s, L)
        errs_i.append(np.max(np.hypot(xi - xe, yi - ye)) / L)
    rows = [
        ("exact tip solve (solve_cantilever)", t_tip, "A5 by quad (P only)", t_quad_tip, "<= 20 us"),
        ("tip from load (cantilever_from_load)", t_load, "A5 by quad (P only)", t_quad_tip, "-"),
        ("exact 1000-pt shape (fresh beam)", t_shape, "quad A5 + solve_ivp shape", t_quad, "<= 0.2 ms"),
        ("exact 1000-pt shape (cached beam)", t_shape_cached, "quad A5 + solve_ivp shape", t_quad, "<= 0.2 ms"),
        ("seed interpolation 1000-pt shape", t_interp, "quad A5 + solve_ivp shape", t_quad,
         "seed: 0.17-0.21 ms (MATLAB)"),
    ]
    print(f"{'figure':40s} {'ours [us]':>12s} {'seed-method stand-in':28s} {'[us]':>12s} {'ratio':>8s}  goal")
    for name, ours, ref_name, ref, goal in rows:
        print(f"{name:40s} {ours * 1e6:12.2f} {ref_name:28s} {ref * 1e6:12.1f} {ref / ours:8.1f}x  {goal}")
    print(f"exact shape vs seed interpolation: {t_interp / t_shape:.2f}x (interpolation time / exact time)")
    print(f"max position error / length: quadrature stand-in {max(errs_q):.1e}, seed interpolation {max(errs_i):.2%}"
          f" (seed: < 1.2 %); seed's MATLAB elliptic method: 1.1-1.27 s per shape")


if __name__ == "__main__":
    main()
