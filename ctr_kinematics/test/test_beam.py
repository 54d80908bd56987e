"""Tests of ctr_kinematics.beam against independent references.

References used (none of them is the code under test):
* the seed's worked examples (docs/seeds.md, seed 000 Sec. 3.1 and Sec. 5);
* scipy.integrate.solve_bvp on the elastica written from the moment balance (below);
* the printed eqs. A2-A7 implemented literally (with K - F(gamma), E - E(gamma)) and A5 by scipy.integrate.quad;
* scipy.special.ellipj / ellipeinc for the vectorised Jacobi series;
* central finite differences for the derivatives; physical identities (straight wire at zero load,
  arc length preserved, mirror symmetry).
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_bvp
from scipy.special import ellipe, ellipeinc, ellipj, ellipk, ellipkinc

from ctr_kinematics.beam import Cantilever, cantilever_from_load, jacobi_sn_cn_dn_eps, solve_cantilever

EI_EX1 = 71.7e9 * 7.85e-13  # seed 000 Sec. 3.1 / Howell's example
EI_EX2 = 57.85e9 * 1.18e-18  # seed 000 Sec. 5 (the printed I; pi d^4/64 with d = 70 um is 1.1786e-18)


# ------------------------------------------------------------------------------------------------
# Independent elastica: EI theta' = M, M' = -(t x F)_z = -P (cos theta + n sin theta) for F = P(-n, 1)
# (moment of the tip force about the current point: M = (r_tip - r) x F).  Unknown parameter
# pbar = P L^2 / EI; boundary conditions theta(0) = x(0) = y(0) = 0, M(L) = 0, theta(L) = theta_L.
# ------------------------------------------------------------------------------------------------


def bvp_elastica(theta_l, n, tol=1e-10):
    def f(s, z, p):
        th, x, y, mm = z
        return np.vstack([mm, np.cos(th), np.sin(th), -p[0] * (np.cos(th) + n * np.sin(th))])

    def bc(z0, z1, p):
        return np.array([z0[0], z0[1], z0[2], z1[3], z1[0] - theta_l])

    s = np.linspace(0.0, 1.0, 41)
    guess = np.vstack(
        [theta_l * (2 * s - s**2), s, theta_l * (s**2 - s**3 / 3.0), 2 * theta_l * (1 - s)]
    )
    sol = solve_bvp(f, bc, s, guess, p=[2.0 * theta_l], tol=tol, bc_tol=1e-12, max_nodes=200000)
    assert sol.success, sol.message
    return sol


# 30 combinations over lengths 1-300 mm, tip angles 1-60 deg and n from -0.6 to 3.
# (60 deg, n = -0.6) is excluded: the no-inflection bound is pi/2 + atan(-0.6) = 59.04 deg.
ANGLES_DEG = [1.0, 10.0, 25.0, 45.0, 60.0]
NS = [-0.6, -0.2, 0.0, 0.5, 1.5, 3.0]
LENGTHS = [1e-3, 5e-3, 20e-3, 100e-3, 300e-3]
EIS = [1e-7, 6.8e-8, 5e-3, 56.3, 2.0]
CASES = []
for i, deg in enumerate(ANGLES_DEG):
    for j, n in enumerate(NS):
        if deg == 60.0 and n == -0.6:
            continue
        k = (i + 2 * j) % len(LENGTHS)
        CASES.append((LENGTHS[k], EIS[k], math.radians(deg), n))


def test_example_1_howell():
    c = solve_cantilever(0.1, EI_EX1, 1.0, 0.0)
    assert c.P == pytest.approx(17.375, rel=1e-4)
    assert c.tip[0] == pytest.approx(73.836e-3, rel=1e-4)
    assert c.tip[1] == pytest.approx(61.037e-3, rel=1e-4)
    assert c.magnitude == pytest.approx(c.P)
    np.testing.assert_allclose(c.force, [0.0, c.P])


def test_example_2_seed_section_5():
    # printed to 4 significant figures: check to that precision (half a unit in the last digit)
    # and to 1e-4 relative where the printed digits allow it.
    c = solve_cantilever(5e-3, EI_EX2, math.radians(20.0), 1.5)
    assert c.magnitude == pytest.approx(2.485e-3, rel=1e-4)
    assert c.tip[0] == pytest.approx(4.841e-3, rel=1e-4)
    assert abs(c.P - 1.379e-3) <= 0.5e-6
    assert abs(c.tip[1] - 1.136e-3) <= 0.5e-6
    assert c.magnitude == pytest.approx(abs(c.P) * math.sqrt(1 + 1.5**2), rel=1e-15)
    # pi d^4 / 64 with d = 70 um does NOT reproduce the printed P to 4 figures (it gives 1.377 mN)
    c2 = solve_cantilever(5e-3, 57.85e9 * math.pi * 70e-6**4 / 64, math.radians(20.0), 1.5)
    assert abs(c2.P - 1.379e-3) > 1e-6


@pytest.mark.parametrize("L,EI,th,n", CASES)
def test_against_solve_bvp(L, EI, th, n):
    c = solve_cantilever(L, EI, th, n)
    sol = bvp_elastica(th, n)
    P_ref = sol.p[0] * EI / L**2
    tip_ref = L * sol.sol(1.0)[1:3]
    assert c.P == pytest.approx(P_ref, rel=1e-6)
    np.testing.assert_allclose(c.tip, tip_ref, rtol=1e-6, atol=1e-6 * L)
    # shape over the whole length
    s = np.linspace(0.0, L, 157)
    theta, x, y = c.shape(s)
    ref = sol.sol(s / L)
    np.testing.assert_allclose(theta, ref[0], atol=1e-7 * max(th, 1e-3))
    np.testing.assert_allclose(x, L * ref[1], atol=1e-7 * L)
    np.testing.assert_allclose(y, L * ref[2], atol=1e-7 * L)
    assert theta[-1] == pytest.approx(th, rel=1e-12)
    np.testing.assert_allclose([x[-1], y[-1]], c.tip, rtol=0, atol=1e-13 * L)
    # load -> angle inverts angle -> load
    back = cantilever_from_load(L, EI, c.P, n)
    assert back.tip_angle == pytest.approx(th, rel=1e-11, abs=1e-14)
    np.testing.assert_allclose(back.tip, c.tip, rtol=1e-11, atol=1e-14 * L)


def printed_a2_a9(L, EI, th, n):
    """Seed 000 eqs. A2-A9 exactly as printed (gamma of A6, t of A7 as the modulus, alpha of A5 by quad)."""
    eta = math.sqrt(1 + n * n)
    lam = math.sin(th) - n * math.cos(th)
    # A5 with theta = theta_L - u^2 (removes the endpoint singularity 1/sqrt(theta_L - theta))
    def integrand(u):
        t = th - u * u
        if u > 0:
            return 2.0 * u / math.sqrt(lam - math.sin(t) + n * math.cos(t))
        return 2.0 / math.sqrt(math.cos(th) + n * math.sin(th))

    alpha = quad(integrand, 0.0, math.sqrt(th), epsabs=0, epsrel=1e-11, limit=200)[0] / math.sqrt(2.0)
    gam = math.asin(math.sqrt((eta - n) / (eta + lam)))
    t = math.sqrt((eta + lam) / (2 * eta))
    m = t * t  # scipy takes the parameter m = t^2
    br = ellipk(m) - ellipkinc(gam, m) + 2 * (ellipeinc(gam, m) - ellipe(m))
    root = math.sqrt(2 * eta * (eta + lam)) * math.cos(gam)
    b = L / (alpha * eta**2.5) * (eta * br + n * root)
    a = L / (alpha * eta**2.5) * (-n * eta * br + root)
    return alpha**2 * EI / L**2, a, b


@pytest.mark.parametrize("L,EI,th,n", CASES[::3])
def test_printed_appendix_equations_agree(L, EI, th, n):
    """The printed A2-A9 (Howell's sign) equal the cancellation-free form; A5 by quadrature."""
    P, a, b = printed_a2_a9(L, EI, th, n)
    c = solve_cantilever(L, EI, th, n)
    assert c.P == pytest.approx(P, rel=1e-9)
    np.testing.assert_allclose(c.tip, [a, b], rtol=1e-9, atol=1e-12 * L)


def test_printed_a2_needs_howells_sign():
    """With the force taken as P(+n, 1) the printed A2 no longer solves the elastica."""
    th, n = 0.5, 1.0
    sol = bvp_elastica(th, -n)  # a force P(+n, 1) is Howell's P(-(-n), 1)
    P, a, b = printed_a2_a9(1.0, 1.0, th, n)
    assert abs(a - sol.sol(1.0)[1]) > 1e-3


def test_mirror_symmetry_and_negative_angles():
    L, EI = 5e-3, EI_EX2
    for th, n in [(0.3, 1.5), (0.8, -0.4), (1.2, 0.0)]:
        p = solve_cantilever(L, EI, th, n)
        q = solve_cantilever(L, EI, -th, -n)
        assert q.tip_angle == -th and q.n == -n
        assert q.P == pytest.approx(-p.P, rel=1e-15)
        assert q.magnitude == pytest.approx(p.magnitude, rel=1e-15)
        np.testing.assert_allclose(q.tip, p.tip * [1, -1], rtol=1e-15)
        # mirrored force is F' = (Fx, -Fy)
        np.testing.assert_allclose(q.force, p.force * [1, -1], rtol=1e-15)
        s = np.linspace(0, L, 11)
        tp, xp, yp = p.shape(s)
        tq, xq, yq = q.shape(s)
        np.testing.assert_allclose(tq, -tp, atol=1e-15)
        np.testing.assert_allclose(yq, -yp, atol=1e-18)
        # and against the BVP with the mirrored load directly
        sol = bvp_elastica(-th, -n)
        assert q.P == pytest.approx(sol.p[0] * EI / L**2, rel=1e-6)
        neg = cantilever_from_load(L, EI, q.P, q.n)
        assert neg.tip_angle == pytest.approx(-th, rel=1e-11)


def test_zero_load_is_straight():
    for n in [-0.6, 0.0, 2.0]:
        for c in (solve_cantilever(0.01, 1e-4, 0.0, n), cantilever_from_load(0.01, 1e-4, 0.0, n)):
            assert c.P == 0.0 and c.magnitude == 0.0 and c.tip_angle == 0.0
            np.testing.assert_array_equal(c.tip, [0.01, 0.0])
            th, x, y = c.shape([0.0, 0.004, 0.01])
            np.testing.assert_array_equal(th, 0.0)
            np.testing.assert_array_equal(y, 0.0)
            np.testing.assert_allclose(x, [0.0, 0.004, 0.01])


def test_small_loads_match_linear_beam_theory():
    L, EI = 0.02, 3e-4
    P = 1e-7
    c = cantilever_from_load(L, EI, P, 0.7)
    assert c.tip_angle == pytest.approx(P * L**2 / (2 * EI), rel=1e-6)
    assert c.tip[1] == pytest.approx(P * L**3 / (3 * EI), rel=1e-6)


def test_arc_length_preserved():
    c = solve_cantilever(0.1, EI_EX1, 1.2, 0.4)
    errs = []
    for N in (11, 101, 1001, 10001):
        _, x, y = c.shape(np.linspace(0.0, 0.1, N))
        errs.append(0.1 - np.hypot(np.diff(x), np.diff(y)).sum())
    assert all(e >= -1e-15 for e in errs)  # a chord is never longer than its arc
    assert errs[-1] < 1e-9 * 0.1
    for e0, e1 in zip(errs, errs[1:]):
        assert e1 < e0 / 50  # second-order convergence (factor ~100 per decade)


def test_shape_accepts_shapes_and_scalars():
    c = solve_cantilever(1.0, 1.0, 0.5, 0.5)
    th, x, y = c.shape(0.5)
    assert np.shape(th) == ()
    th, x, y = c.shape(np.linspace(0, 1, 12).reshape(3, 4))
    assert th.shape == (3, 4)
    th, x, y = c.shape([])
    assert th.size == 0


@pytest.mark.parametrize("deg,n", [(59.0, -0.6), (58.9, -0.6), (89.9, 0.0), (89.99, 0.3)])
def test_shape_near_the_domain_bounds_against_solve_bvp(deg, n):
    """m within 2e-6 of 1 (the first three: scipy.special fallback of the shape) and close to pi/2."""
    th = math.radians(deg)
    c = solve_cantilever(1.0, 1.0, th, n)
    sol = bvp_elastica(th, n)
    assert c.P == pytest.approx(sol.p[0], rel=1e-6)
    s = np.linspace(0.0, 1.0, 157)
    theta, x, y = c.shape(s)
    ref = sol.sol(s)
    np.testing.assert_allclose(theta, ref[0], atol=1e-7 * th)
    np.testing.assert_allclose(x, ref[1], atol=1e-7)
    np.testing.assert_allclose(y, ref[2], atol=1e-7)
    assert theta[-1] == pytest.approx(th, rel=1e-12)
    assert abs(theta[0]) < 1e-12


def test_jacobi_series_matches_scipy():
    for m in [1e-9, 1e-6, 1e-3, 0.03, 0.3, 0.5, 0.8, 0.93, 0.99, 0.999, 0.99999, 1 - 1e-8]:
        K = ellipk(m)
        v = np.linspace(0.0, 0.999 * K, 400)
        r1, r2, g = jacobi_sn_cn_dn_eps(v, m)
        sn, cn, dn, ph = ellipj(v, m)
        scale = 1.0 / math.sqrt(1.0 - m)  # sn/dn reaches 1/k'
        np.testing.assert_allclose(r1, sn / dn, rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(r2, cn / dn, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(g, ellipeinc(ph, m) - m * sn * cn / dn, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="m must"):
        jacobi_sn_cn_dn_eps([0.1], 1.0)


def _close(J, fd, rtol=1e-6, atol_rel=1e-7):
    """Entrywise |J - fd| <= rtol |fd| + atol_rel * (largest |fd| of the row)."""
    scale = np.abs(fd).max(axis=1, keepdims=True)
    bad = np.abs(J - fd) > rtol * np.abs(fd) + atol_rel * scale
    assert not bad.any(), f"analytic\n{J}\nfinite differences\n{fd}"


def _fd(fun, x0, h):
    return (np.asarray(fun(x0 + h)) - np.asarray(fun(x0 - h))) / (2 * h)


@pytest.mark.parametrize(
    "L,EI,th,n",
    [(5e-3, EI_EX2, math.radians(20), 1.5), (0.1, EI_EX1, 1.0, 0.0), (0.02, 0.5, 0.05, -0.5),
     (1e-3, 1e-6, 1.3, 2.5), (0.3, 7.0, -0.7, 0.3), (5e-3, EI_EX2, -0.2, -1.0)],
)
def test_derivatives_vs_central_differences(L, EI, th, n):
    c = solve_cantilever(L, EI, th, n)

    def out_angle(t, nn, ll):
        k = solve_cantilever(ll, EI, t, nn)
        return np.array([k.P, *k.tip])

    Ja = c.jacobian_angle()
    fd = np.column_stack([
        _fd(lambda t: out_angle(t, n, L), th, 1e-5),
        _fd(lambda nn: out_angle(th, nn, L), n, 1e-5),
        _fd(lambda ll: out_angle(th, n, ll), L, 1e-5 * L),
    ])
    _close(Ja, fd)

    def out_load(P, nn, ll):
        k = cantilever_from_load(ll, EI, P, nn)
        return np.array([k.tip_angle, *k.tip])

    Jl = c.jacobian_load()
    P = c.P
    fd = np.column_stack([
        _fd(lambda p: out_load(p, n, L), P, 1e-5 * abs(P)),
        _fd(lambda nn: out_load(P, nn, L), n, 1e-5),
        _fd(lambda ll: out_load(P, n, ll), L, 1e-5 * L),
    ])
    _close(Jl, fd)


def test_derivatives_at_zero_load():
    L, EI = 0.01, 2e-4
    c = solve_cantilever(L, EI, 0.0, 0.8)
    Ja = c.jacobian_angle()
    fd_th = np.array([[solve_cantilever(L, EI, h, 0.8).P, *solve_cantilever(L, EI, h, 0.8).tip] for h in (1e-6, -1e-6)])
    np.testing.assert_allclose(Ja[:, 0], (fd_th[0] - fd_th[1]) / 2e-6, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(Ja[:, 1], 0.0)
    Jl = c.jacobian_load()
    assert Jl[0, 0] == pytest.approx(L**2 / (2 * EI))
    assert Jl[2, 0] == pytest.approx(L**3 / (3 * EI))


@pytest.mark.parametrize(
    "args,match",
    [
        ((0.1, 1.0, math.pi / 2, 0.0), "pi/2"),
        ((0.1, 1.0, -1.6, 0.0), "pi/2"),
        ((0.1, 1.0, math.radians(60), -0.6), "no-inflection"),
        ((0.1, 1.0, -math.radians(60), 0.6), "no-inflection"),
        ((0.1, 1.0, float("nan"), 0.0), "tip_angle"),
        ((0.1, 1.0, 0.3, float("inf")), "n must"),
        ((0.0, 1.0, 0.3, 0.0), "length"),
        ((-1.0, 1.0, 0.3, 0.0), "length"),
        ((0.1, 0.0, 0.3, 0.0), "EI"),
        ((0.1, float("nan"), 0.3, 0.0), "EI"),
        ((0.1, 1.0, "x", 0.0), "tip_angle"),
    ],
)
def test_domain_errors(args, match):
    with pytest.raises(ValueError, match=match):
        solve_cantilever(*args)


def test_load_domain_errors():
    # n >= 0: a finite load bends the wire to pi/2; beyond it, refuse
    c = solve_cantilever(0.1, 1.0, 1.5, 1.0)
    with pytest.raises(ValueError, match="pi/2"):
        cantilever_from_load(0.1, 1.0, 10 * c.P, 1.0)
    with pytest.raises(ValueError, match="P must"):
        cantilever_from_load(0.1, 1.0, float("nan"), 1.0)
    with pytest.raises(ValueError, match="length"):
        cantilever_from_load(-0.1, 1.0, 1.0, 1.0)
    # n < 0: every load is reachable below the no-inflection bound
    k = cantilever_from_load(0.1, 1.0, 1e4, -0.6)
    assert k.tip_angle < math.pi / 2 + math.atan(-0.6)
    sh = solve_cantilever(0.1, 1.0, 0.5, 0.0)
    for bad in ([-0.01], [0.2], [float("nan")]):
        with pytest.raises(ValueError, match="s must"):
            sh.shape(bad)


def test_read_only():
    c = solve_cantilever(0.1, 1.0, 0.5, 0.0)
    with pytest.raises(AttributeError):
        c.P = 3.0
    assert isinstance(c, Cantilever)
    t = c.tip
    t[0] = 99.0
    assert c.tip[0] != 99.0


def test_large_negative_n_is_cancellation_free():
    """n -> -inf: a small transverse load P on a wire under a large axial pull T = P|n| (eta + n cancels).
    Independent reference: the linear beam-column in tension, theta_L = (P/T)(1 - sech(kL)), k = sqrt(T/EI),
    exact to O(theta^2) at these tiny angles; the solver must neither divide by zero nor lose digits."""
    L, EI, P = 5e-3, 57.85e9 * 1.18e-18, 1e-6
    for n in (-50.0, -1e4, -1e6):
        T = P * abs(n)
        kL = math.sqrt(T / EI) * L
        expected = P / T * (1.0 - 1.0 / math.cosh(kL))
        c = cantilever_from_load(L, EI, P, n)
        assert c.tip_angle == pytest.approx(expected, rel=1e-6)
    c = cantilever_from_load(L, EI, P, -1e8)                 # 100 N of pull: still finite, no ZeroDivisionError
    assert c.tip_angle == pytest.approx(P / (P * 1e8), rel=1e-3)
