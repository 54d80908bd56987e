"""Benchmark: torsionally compliant 3-tube solve of seed 001's Table 1 robot.

Measured in the same run (median of repeats, time.perf_counter):
  * ctr_kinematics.torsion.solve_tubes warm-started from the previous solution while tube 2's base angle
    steps by 0.5 deg (the control-loop case; goal <= 10 ms),
  * solve_tubes cold (untwisted initial guess),
  * the seed's own method (Sec. III-E): iterate on the tip rotation angles theta_i(L_i) until integrating
    eq. 52 from tip to base reproduces the base angles (scipy.optimize.root + solve_ivp), then integrate the
    curvature numerically from base to tip (solve_ivp) -- cold and warm (previous tip angles as the guess),
  * the torsionally rigid model (rigid_tip, eq. 7 with exact arcs).
Also prints how far the methods' tip positions are apart.  Run: python bench/bench_torsion.py
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "ctr_kinematics"))
from ctr_kinematics.torsion import TABLE1_BASE_ANGLES, rigid_tip, solve_tubes, table1_tubes  # noqa: E402

GOAL_WARM_S = 10e-3


def _rhs_factory(tubes, nu, with_backbone=False):
    n = len(tubes)
    K = np.array([t.stiffness for t in tubes])
    kap = np.array([t.curvature for t in tubes])
    Ls = np.array([t.length for t in tubes])

    def rhs(s, y, on):
        th, uz = y[:n], y[n:2 * n]
        w = np.where(on, K * kap, 0.0) / K[on].sum()
        ux, uy = -(w @ np.sin(th)), w @ np.cos(th)
        du = np.where(on, (1 + nu) * kap * (np.cos(th) * ux + np.sin(th) * uy), 0.0)
        out = [np.where(on, uz, 0.0), du]
        if with_backbone:
            R = y[2 * n:2 * n + 9].reshape(3, 3)
            U = np.array([[0, 0, uy], [0, 0, -ux], [-uy, ux, 0]])
            out += [(R @ U).ravel(), R[:, 2]]
        return np.concatenate(out)

    return rhs, Ls


def seed_method(tubes, base_angles, nu=0.3, guess=None):
    """Seed 001 Sec. III-E: shoot on the tip angles, then integrate the backbone base to tip."""
    rhs, Ls = _rhs_factory(tubes, nu)
    ends = np.unique(Ls)[::-1]
    n = len(tubes)

    def backward(tip_angles):
        y = np.zeros(2 * n)
        s_hi = ends[0]
        for k, s_end in enumerate(ends):
            for i in np.nonzero(Ls == s_end)[0]:
                y[i], y[n + i] = tip_angles[i], 0.0          # tube i appears at its end with u_iz(L_i) = 0
            s_lo = ends[k + 1] if k + 1 < len(ends) else 0.0
            on = Ls >= s_end
            y = solve_ivp(rhs, (s_hi, s_lo), y, args=(on,), rtol=1e-10, atol=1e-12).y[:, -1]
            s_hi = s_lo
        return y

    g = np.array(base_angles, float) if guess is None else guess
    sol = root(lambda t: backward(t)[:n] - base_angles, g, method="hybr", options={"xtol": 1e-10})
    y0 = backward(sol.x)
    rhs_b, _ = _rhs_factory(tubes, nu, with_backbone=True)
    y = np.concatenate([y0, np.eye(3).ravel(), np.zeros(3)])
    starts = np.concatenate([[0.0], np.unique(Ls)])
    for k in range(len(starts) - 1):
        on = Ls >= starts[k + 1]
        y = solve_ivp(rhs_b, (starts[k], starts[k + 1]), y, args=(on,), rtol=1e-10, atol=1e-12).y[:, -1]
    return y[2 * n + 9:], sol.x


def _median_time(fn, repeats):
    ts = []
    out = None
    for i in range(repeats):
        t0 = time.perf_counter()
        out = fn(i)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), out


def main():
    tubes = table1_tubes()
    psi = TABLE1_BASE_ANGLES
    # reach the Table 1 configuration by turning tube 2 gradually (the lowest-energy equilibrium, README)
    sol = None
    for a in np.linspace(0.0, psi[1], 16):
        sol = solve_tubes(tubes, [0.0, a, 0.0], initial=sol)
    step = np.array([0.0, np.deg2rad(0.5), 0.0])
    state = {"sol": sol, "tips": sol.tip_twists.copy()}

    def warm(i):
        state["sol"] = solve_tubes(tubes, psi + step * (i % 2), initial=state["sol"])
        return state["sol"]

    def cold(i):
        return solve_tubes(tubes, psi + step * (i % 2))

    def seed_cold(i):
        return seed_method(tubes, psi + step * (i % 2))

    def seed_warm(i):
        p, tips = seed_method(tubes, psi + step * (i % 2), guess=state["tips"])
        state["tips"] = tips
        return p, tips

    def rigid(i):
        return rigid_tip(tubes, psi + step * (i % 2))

    t_warm, s_warm = _median_time(warm, 41)
    t_cold, s_cold = _median_time(cold, 11)
    t_seed_w, (p_seed_w, _) = _median_time(seed_warm, 7)
    t_seed_c, (p_seed_c, _) = _median_time(seed_cold, 5)
    t_rigid, (p_rigid, _) = _median_time(rigid, 201)

    # agreement at the Table 1 angles (same equilibrium branch: the seed method warm-started from it)
    ref = solve_tubes(tubes, psi, initial=s_warm, tol=1e-9)
    p_seed, _ = seed_method(tubes, psi, guess=ref.tip_twists)
    print("Table 1 robot (seed 001), 3 tubes, tube 2 at -150 deg, +-0.5 deg steps")
    print(f"{'method':58s} {'median':>10s}   goal")
    print(f"{'solve_tubes warm start (solve_bvp, previous solution)':58s} {t_warm * 1e3:8.2f} ms   <= "
          f"{GOAL_WARM_S * 1e3:.0f} ms  {'OK' if t_warm <= GOAL_WARM_S else 'MISSED'}")
    print(f"{'solve_tubes cold start':58s} {t_cold * 1e3:8.2f} ms")
    print(f"{'seed method warm (shoot tip angles, previous guess)':58s} {t_seed_w * 1e3:8.2f} ms")
    print(f"{'seed method cold (shoot tip angles from base angles)':58s} {t_seed_c * 1e3:8.2f} ms")
    print(f"{'rigid model (eq. 7, exact arcs)':58s} {t_rigid * 1e3:8.3f} ms")
    print(f"ratio seed-warm / solve_tubes-warm: {t_seed_w / t_warm:.1f}x;  cold: {t_seed_c / t_cold:.1f}x")
    print(f"tip |solve_tubes - seed method| at -150 deg: {np.linalg.norm(ref.tip_position - p_seed) * 1e9:.2f} nm")
    gap = np.linalg.norm(ref.tip_position - rigid_tip(tubes, psi)[0])
    print(f"tip |compliant - rigid| at -150 deg: {gap * 1e3:.2f} mm")
    same = np.allclose(s_cold.tip_position, s_warm.tip_position, atol=1e-6)
    print(f"cold start landed on {'the same' if same else 'another'}"
          f" equilibrium as the continuation (several exist, docs/seeds.md)")
    del p_seed_w, p_seed_c, p_rigid


if __name__ == "__main__":
    main()
