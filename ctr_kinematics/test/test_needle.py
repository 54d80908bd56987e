"""Tests of ctr_kinematics.needle against an independent scipy.integrate.solve_bvp solution of the two-span
boundary value problem (seed 004 eqs. 2-8, static), the seed's Table I closed form (k_f = 0), the closed-form
critical load 2 EI / (L^2 sin alpha), and physical limits."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_bvp

from ctr_kinematics.needle import (SEED_NEEDLE, SEED_TISSUE, axial_insertion_force, critical_cutting_force,
                                   needle_deflection, table1_coefficients)

L, EI, ALPHA = SEED_NEEDLE["length"], SEED_NEEDLE["EI"], SEED_NEEDLE["bevel_angle"]


def bvp_reference(L, EI, l2, F, alpha, k_f, q):
    """Both spans mapped to tau in [0, 1]: states (w, w', w'', w''') of span 1 and span 2, 8 boundary conditions."""
    l1 = L - l2

    def rhs(tau, y):
        d1 = np.vstack([y[1], y[2], y[3], np.zeros_like(y[0])]) * l1
        d2 = np.vstack([y[5], y[6], y[7], (q * y[5] - k_f * y[4]) / EI]) * l2
        return np.vstack([d1, d2])

    def bc(ya, yb):
        return np.array([ya[0], ya[1], *(yb[0:4] - ya[4:8]), yb[6],
                         EI * yb[7] - F * math.cos(alpha) + F * math.sin(alpha) * yb[5]])

    tau = np.linspace(0.0, 1.0, 41)
    sol = solve_bvp(rhs, bc, tau, np.zeros((8, tau.size)), tol=1e-8, max_nodes=20000)
    assert sol.success, sol.message

    def w(x):
        x = np.asarray(x, dtype=float)
        out = np.where(x <= l1, sol.sol(np.clip(x / l1, 0, 1))[0] if l1 > 0 else 0.0,
                       sol.sol(np.clip((x - l1) / l2, 0, 1))[4])
        return out
    return w


@pytest.mark.parametrize("tissue, l2, F", [("A", 0.08, 0.232), ("B", 0.08, 0.276), ("A", 0.02, 0.1),
                                           ("B", 0.15, 0.2)])
def test_matches_independent_bvp(tissue, l2, F):
    k_f, q = SEED_TISSUE[tissue]["k_f"], SEED_TISSUE[tissue]["v_f"] * 0.015
    x = np.linspace(0.0, L, 57)
    d = needle_deflection(L, EI, l2, F, ALPHA, k_f, q, x=x)
    ref = bvp_reference(L, EI, l2, F, ALPHA, k_f, q)(x)
    scale = np.max(np.abs(ref))
    assert scale > 1e-4  # the paper's needle at its measured forces: millimetre-level deflection
    np.testing.assert_allclose(d.w, ref, atol=1e-7 * scale + 1e-12)
    assert d.tip_deflection == pytest.approx(ref[-1], rel=1e-6)


def test_seed_forces_are_beyond_the_bare_cantilever_but_fine_with_foundation():
    f_bare = critical_cutting_force(L, EI, 0.08, ALPHA)
    assert f_bare == pytest.approx(2 * EI / (L**2 * math.sin(ALPHA)), rel=1e-12)
    assert f_bare == pytest.approx(0.269, abs=1e-3)
    with pytest.raises(ValueError, match="critical force"):
        needle_deflection(L, EI, 0.08, 0.276, ALPHA)  # the tissue B force without foundation
    with pytest.raises(ValueError, match="denominator vanishes"):
        table1_coefficients(L, EI, 0.276, ALPHA)
    k_f = SEED_TISSUE["B"]["k_f"]
    assert critical_cutting_force(L, EI, 0.08, ALPHA, k_f) > 5 * 0.276
    tip = needle_deflection(L, EI, 0.08, 0.276, ALPHA, k_f).tip_deflection
    assert -1e-2 < tip < -1e-3  # mm level, towards the bevel (-w)


def test_no_foundation_is_table1():
    F = 0.01
    c3, c2, c1, c0 = table1_coefficients(L, EI, F, ALPHA)
    x = np.linspace(0.0, L, 31)
    for l2 in (0.0, 0.05, L):  # with k_f = q = 0 the entry point does not matter
        d = needle_deflection(L, EI, l2, F, ALPHA, x=x)
        np.testing.assert_allclose(d.w, (c3 * x**3 + c2 * x**2 + c1 * x + c0) * F, rtol=1e-9, atol=1e-15)


def test_small_loads_are_linear_and_k_f_to_zero_is_continuous():
    k_f = SEED_TISSUE["A"]["k_f"]
    w1 = needle_deflection(L, EI, 0.08, 1e-4, ALPHA, k_f).tip_deflection
    w2 = needle_deflection(L, EI, 0.08, 2e-4, ALPHA, k_f).tip_deflection
    f_crit = critical_cutting_force(L, EI, 0.08, ALPHA, k_f)
    assert w2 / w1 == pytest.approx(2.0, rel=3 * 2e-4 / f_crit)
    w0 = needle_deflection(L, EI, 0.08, 0.01, ALPHA).tip_deflection
    w_eps = needle_deflection(L, EI, 0.08, 0.01, ALPHA, 1e-6).tip_deflection
    assert w_eps == pytest.approx(w0, rel=1e-6)
    # a stiffer foundation deflects less
    assert abs(needle_deflection(L, EI, 0.08, 0.1, ALPHA, 2 * k_f).tip_deflection) < \
        abs(needle_deflection(L, EI, 0.08, 0.1, ALPHA, k_f).tip_deflection)


def test_zero_load_is_straight_and_moment_free_tip():
    d = needle_deflection(L, EI, 0.08, 0.0, ALPHA, 3870.0, 2.0)
    assert np.all(d.w == 0.0)
    d = needle_deflection(L, EI, 0.08, 0.2, ALPHA, 3870.0, 2.0)
    assert abs(d.moment[-1]) < 1e-12 * abs(d.moment[0])
    # shear balance at the tip: EI w''' = F cos a - F sin a w'
    assert d.shear[-1] == pytest.approx(0.2 * math.cos(ALPHA) - 0.2 * math.sin(ALPHA) * d.tip_slope, rel=1e-9)


def test_axial_force_and_errors():
    assert axial_insertion_force(0.08, 123.9, 0.015, 0.2, ALPHA) == pytest.approx(
        123.9 * 0.015 * 0.08 + 0.2 * math.sin(ALPHA))
    assert axial_insertion_force(0.08, 123.9, -0.015, 0.2, ALPHA) == pytest.approx(-123.9 * 0.015 * 0.08)
    for kwargs, match in [({"length": -1.0}, "length"), ({"embedded_length": 0.3}, "exceed"),
                          ({"k_f": float("nan")}, "k_f"), ({"cutting_force": -0.1}, "cutting_force"),
                          ({"bevel_angle": 2.0}, "bevel_angle"), ({"k_f": 1e12}, "semi-infinite")]:
        args = dict(length=L, EI=EI, embedded_length=0.08, cutting_force=0.1, bevel_angle=ALPHA, k_f=3870.0)
        args.update(kwargs)
        with pytest.raises(ValueError, match=match):
            needle_deflection(**args)
    with pytest.raises(ValueError, match="max_slope"):
        needle_deflection(L, EI, 0.0, 0.26, ALPHA)  # close to buckling: slope beyond the small-angle model
