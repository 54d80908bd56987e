"""Tests of ctr_kinematics.torsion (seed 001) against independent references: solve_ivp integration of the
twist ODE (eq. 56) and of the backbone, the printed eq. 63 (unsigned dn form), independent shooting of the
n-tube equations, physical identities (zero net torsion, straight limits, single tube = one arc) and seed
000's quoted stiffness ratios."""


import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import ellipj

from ctr_kinematics.torsion import (
    TABLE1_BASE_ANGLES, Tube, check_pair, rigid_tip, seed000_stiffness_ratio, snap_through_possible, solve_tubes,
    table1_tubes, two_tube_tip_twists)


def _alpha0_by_ode(alpha_L, u):
    """Integrate alpha'' = sin(alpha) (c = 1, L = u) from s = L with alpha'(L) = 0 back to s = 0."""
    sol = solve_ivp(lambda s, y: [y[1], np.sin(y[0])], (u, 0.0), [alpha_L, 0.0], rtol=1e-13, atol=1e-14,
                    method="DOP853")
    return sol.y[0, -1]


@pytest.mark.parametrize("u", [0.5, 1.2, 2.0, 3.0, 4.5])
@pytest.mark.parametrize("alpha0", [0.3, 2.0, np.pi, 3.9, 6.0, -2.5, 8.0])
def test_tip_twists_satisfy_eq63_and_ode(alpha0, u):
    roots = two_tube_tip_twists(alpha0, u)
    assert roots.size in (1, 3, 5)
    assert np.all(np.diff(roots) > 0)
    for aL in roots:
        # the twist ODE (eq. 56) integrated numerically reproduces the base twist
        assert _alpha0_by_ode(aL, u) == pytest.approx(alpha0, abs=1e-9)
        # printed eq. 63 (unsigned): sin(a0/2) = sin(aL/2)/dn(u | cos^2(aL/2))
        _, _, dn, _ = ellipj(u, np.cos(aL / 2) ** 2)
        assert abs(np.sin(alpha0 / 2)) == pytest.approx(abs(np.sin(aL / 2) / dn), abs=1e-12)
        # same 2 pi branch as alpha0
        assert np.floor(aL / (2 * np.pi)) == np.floor(alpha0 / (2 * np.pi))


def test_large_parameter_roots_satisfy_eq63():
    for u in (6.0, 7.5, 9.0):
        roots = two_tube_tip_twists(np.pi, u)
        assert roots.size == 2 * int((u / (np.pi / 2) + 1) // 2) + 1
        for aL in roots:
            _, _, dn, _ = ellipj(u, np.cos(aL / 2) ** 2)
            assert abs(np.sin(aL / 2) / dn - 1.0) < 1e-9


def test_solution_count_jumps_at_snap_through():
    h = np.pi / 2
    assert two_tube_tip_twists(np.pi, h - 1e-6).size == 1
    assert two_tube_tip_twists(np.pi, h + 1e-4).size == 3
    assert two_tube_tip_twists(np.pi, 3 * h - 1e-3).size == 3
    assert two_tube_tip_twists(np.pi, 3 * h + 1e-3).size == 5
    assert two_tube_tip_twists(np.pi, 5 * h - 1e-3).size == 5
    assert two_tube_tip_twists(np.pi, 5 * h + 1e-3).size == 7
    # below the limit every base twist has exactly one tip twist
    for a0 in np.linspace(-np.pi, 3 * np.pi, 41):
        assert two_tube_tip_twists(a0, h - 1e-3).size == 1
    assert snap_through_possible(h + 1e-12) and not snap_through_possible(h)
    # alpha0 = 0: the untwisted state only; L sqrt(c) = 0: no coupling
    np.testing.assert_array_equal(two_tube_tip_twists(0.0, 5.0), [0.0])
    np.testing.assert_array_equal(two_tube_tip_twists(1.0, 0.0), [1.0])


def test_snap_through_multiplicity_agrees_with_shooting():
    """Count solutions independently: alpha0(alpha_L) by ODE shooting on a grid, count level crossings."""
    u, a0 = 3.0, 2.6
    grid = np.linspace(1e-3, 2 * np.pi - 1e-3, 160)
    f = np.array([_alpha0_by_ode(a, u) for a in grid]) - a0
    crossings = np.sum(np.sign(f[1:]) != np.sign(f[:-1]))
    assert two_tube_tip_twists(a0, u).size == crossings


def _two_tubes(L, k1, k2, EI1=2.0, EI2=1.0):
    return [Tube(EI1, k1, L), Tube(EI2, k2, L)]


@pytest.mark.parametrize("alpha0", [0.7, 2.5, np.pi - 0.3, 4.0, -1.0])
def test_n_tube_solver_matches_analytic_two_tube(alpha0):
    L, k1, k2, nu = 0.05, 20.0, 15.0, 0.3
    u = L * np.sqrt((1 + nu) * k1 * k2)
    assert u < np.pi / 2
    sol = solve_tubes(_two_tubes(L, k1, k2), [0.4, 0.4 + alpha0], nu, tol=1e-8)
    assert sol.converged
    alpha_L = sol.tip_twists[1] - sol.tip_twists[0]
    assert alpha_L == pytest.approx(two_tube_tip_twists(alpha0, u)[0], abs=1e-9)


def test_n_tube_solver_finds_an_analytic_branch_above_snap_through():
    L, k1, k2, nu = 0.1, 25.0, 25.0, 0.3
    u = L * np.sqrt((1 + nu) * k1 * k2)                    # 2.85 > pi/2
    prev = None
    alphas = np.linspace(0.0, 2.8, 15)                    # continuation from the untwisted state
    for a0 in alphas:
        prev = solve_tubes(_two_tubes(L, k1, k2), [0.0, a0], nu, initial=prev, tol=1e-8)
        assert prev.converged
    aL = prev.tip_twists[1] - prev.tip_twists[0]
    roots = two_tube_tip_twists(alphas[-1], u)
    assert roots.size == 3
    assert np.min(np.abs(roots - aL)) < 1e-9
    assert abs(aL - roots[0]) < 1e-9                      # stays on the branch it started on


def _shoot(tubes, theta0, uz0, nu):
    """Independent IVP of eq. 52 in tube 1's frame form: returns u_iz(L_i) for every tube."""
    n = len(tubes)
    K = np.array([t.stiffness for t in tubes])
    kap = np.array([t.curvature for t in tubes])
    Ls = np.array([t.length for t in tubes])

    def rhs(s, y):
        th, uz = y[:n], y[n:]
        on = Ls > s
        # u in tube-1-relative form: sum_j R(th_j - th_1) K_j uhat_j / sum K
        d = th - th[0]
        vx = np.sum((K * kap * -np.sin(d))[on]) / np.sum(K[on])
        vy = np.sum((K * kap * np.cos(d))[on]) / np.sum(K[on])
        dudz = np.zeros(n)
        for i in range(n):
            if on[i]:
                ux_i = np.cos(d[i]) * vx + np.sin(d[i]) * vy        # R^T(th_i - th_1) v, x component
                dudz[i] = (1 + nu) * ux_i * kap[i]
        return np.concatenate([np.where(on, uz, 0.0), dudz])

    out = np.zeros(n)
    y = np.concatenate([theta0, uz0])
    s0 = 0.0
    for Lend in np.unique(Ls):
        y = solve_ivp(rhs, (s0, Lend - 1e-15), y, rtol=1e-12, atol=1e-13, method="DOP853").y[:, -1]
        for i in np.nonzero(Ls == Lend)[0]:
            out[i] = y[n + i]
        s0 = Lend
    return out


def test_table1_solution_satisfies_equations_by_independent_shooting():
    tubes = table1_tubes()
    sol = solve_tubes(tubes, TABLE1_BASE_ANGLES, tol=1e-9)
    assert sol.converged
    th0, uz0 = sol.twist(0.0)
    np.testing.assert_allclose(th0[:, 0], TABLE1_BASE_ANGLES, atol=1e-12)
    end_twist_rates = _shoot(tubes, th0[:, 0], uz0[:, 0], 0.3)
    # u_iz(L_i) = 0 (eq. 55) recovered by an independent integration across the tube ends
    assert np.max(np.abs(end_twist_rates)) < 1e-5 * np.max(np.abs(uz0))
    # zero net torsion (eq. 51), an identity the solver does not impose: sum GJ_i u_iz = 0 along s
    s = np.linspace(0, 0.1, 101)
    _, uz = sol.twist(s)
    GJ = np.array([t.stiffness for t in tubes]) / 1.3
    net = np.nansum(GJ[:, None] * uz, axis=0)
    assert np.max(np.abs(net)) < 1e-6 * np.nanmax(np.abs(GJ[:, None] * uz))


def test_backbone_matches_ode_integration():
    tubes = table1_tubes()
    sol = solve_tubes(tubes, TABLE1_BASE_ANGLES, tol=1e-9)
    K = np.array([t.stiffness for t in tubes])
    kap = np.array([t.curvature for t in tubes])

    def f(s, y):
        th, _ = sol.twist(min(s, 0.1))
        on = ~np.isnan(th[:, 0])
        t = th[on, 0]
        w = K[on] * kap[on] / K[on].sum()
        u = np.array([-(w * np.sin(t)).sum(), (w * np.cos(t)).sum(), 0.0])
        R = y[:9].reshape(3, 3)
        U = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        return np.concatenate([(R @ U).ravel(), R[:, 2]])

    y = np.concatenate([np.eye(3).ravel(), np.zeros(3)])
    for a, b in ((0, 0.04), (0.04, 0.08), (0.08, 0.1)):
        y = solve_ivp(f, (a + 1e-13, b - 1e-13), y, rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]
    np.testing.assert_allclose(sol.tip_position, y[9:], atol=1e-8)
    np.testing.assert_allclose(sol.tip_rotation, y[:9].reshape(3, 3), atol=1e-7)
    R = sol.tip_rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_rigid_model_is_the_infinite_torsional_stiffness_limit():
    tubes = table1_tubes()
    for psi in (TABLE1_BASE_ANGLES, np.array([0.3, 1.0, -2.0])):
        p_r, R_r = rigid_tip(tubes, psi)
        sol = solve_tubes(tubes, psi, nu=-1 + 1e-9, tol=1e-9)   # GJ = EI/(1 + nu) -> 1e9 EI
        np.testing.assert_allclose(sol.tip_position, p_r, atol=1e-9)
        np.testing.assert_allclose(sol.tip_rotation, R_r, atol=1e-8)
        np.testing.assert_allclose(sol.tip_twists, psi, atol=1e-7)
    # and with ordinary nu the compliant model really differs (Table 1 twists substantially, Fig. 4)
    p_c = solve_tubes(tubes, TABLE1_BASE_ANGLES).tip_position
    assert np.linalg.norm(p_c - rigid_tip(tubes, TABLE1_BASE_ANGLES)[0]) > 1e-3


@pytest.mark.parametrize("psi", [0.0, 0.8, -2.4])
def test_single_tube_is_one_circular_arc(psi):
    r, L = 0.05, 0.06
    tube = Tube(1.0, 1 / r, L)
    phi = L / r
    expected = np.array([r * (1 - np.cos(phi)) * np.cos(psi), r * (1 - np.cos(phi)) * np.sin(psi), r * np.sin(phi)])
    p, R = rigid_tip([tube], [psi])
    np.testing.assert_allclose(p, expected, atol=1e-15)
    sol = solve_tubes([tube], [psi])
    np.testing.assert_allclose(sol.tip_position, expected, atol=1e-14)
    assert sol.tip_twists[0] == pytest.approx(psi, abs=1e-14)
    # tangent at the tip
    np.testing.assert_allclose(R[:, 2], [np.sin(phi) * np.cos(psi), np.sin(phi) * np.sin(psi), np.cos(phi)],
                               atol=1e-15)


def test_straight_tubes_give_straight_robot():
    tubes = [Tube(3.0, 0.0, 0.02), Tube(1.0, 0.0, 0.05)]
    p, R = rigid_tip(tubes, [0.5, -1.0])
    np.testing.assert_allclose(p, [0, 0, 0.05], atol=1e-16)
    sol = solve_tubes(tubes, [0.5, -1.0])
    np.testing.assert_allclose(sol.tip_position, [0, 0, 0.05], atol=1e-16)
    np.testing.assert_allclose(sol.tip_twists, [0.5, -1.0], atol=1e-14)


def test_rigid_piecewise_arcs_match_ode():
    tubes = [Tube(4.0, 20.0, 0.03), Tube(1.0, 50.0, 0.07)]
    psi = np.array([0.2, 2.0])
    u1 = (4.0 * 20.0 * np.array([-np.sin(0.2), np.cos(0.2)]) + 50.0 * np.array([-np.sin(2.0), np.cos(2.0)])) / 5.0
    u2 = 50.0 * np.array([-np.sin(2.0), np.cos(2.0)])

    def f(s, y, u):
        R = y[:9].reshape(3, 3)
        U = np.array([[0, 0, u[1]], [0, 0, -u[0]], [-u[1], u[0], 0]])
        return np.concatenate([(R @ U).ravel(), R[:, 2]])

    y = np.concatenate([np.eye(3).ravel(), np.zeros(3)])
    y = solve_ivp(f, (0, 0.03), y, args=(u1,), rtol=1e-12, atol=1e-14).y[:, -1]
    y = solve_ivp(f, (0.03, 0.07), y, args=(u2,), rtol=1e-12, atol=1e-14).y[:, -1]
    p, R = rigid_tip(tubes, psi)
    np.testing.assert_allclose(p, y[9:], atol=1e-11)
    np.testing.assert_allclose(R, y[:9].reshape(3, 3), atol=1e-8)


def _energy(sol, nu=0.3, n=4001):
    """Strain energy (eq. 26) of a solution, by the trapezoid rule on the twist profile."""
    tubes = sol.tubes
    K = np.array([t.stiffness for t in tubes])
    kap = np.array([t.curvature for t in tubes])
    s = np.linspace(0, max(t.length for t in tubes), n)
    th, uz = sol.twist(s)
    on = ~np.isnan(th)
    t0 = np.where(on, th, 0.0)
    w = np.where(on, K[:, None] * kap[:, None], 0.0) / np.sum(np.where(on, K[:, None], 0.0), axis=0)
    ux, uy = -(w * np.sin(t0)).sum(0), (w * np.cos(t0)).sum(0)
    # each tube's bending strain in F0: u - R(theta_i) uhat_i
    e2 = (ux - (-kap[:, None] * np.sin(t0))) ** 2 + (uy - kap[:, None] * np.cos(t0)) ** 2
    dens = np.where(on, K[:, None] * e2 + K[:, None] / (1 + nu) * np.where(on, uz, 0) ** 2, 0.0)
    return 0.5 * np.trapezoid(dens.sum(0), s)


def test_table1_continuation_reaches_lowest_energy_equilibrium():
    tubes = table1_tubes()
    cold = solve_tubes(tubes, TABLE1_BASE_ANGLES, tol=1e-8)
    sol = None
    for a in np.linspace(0.0, TABLE1_BASE_ANGLES[1], 16):
        sol = solve_tubes(tubes, [0.0, a, 0.0], initial=sol, tol=1e-8)
        assert sol.converged
    assert _energy(sol) <= _energy(cold) + 1e-12
    # warm start from the converged solution reproduces it
    again = solve_tubes(tubes, TABLE1_BASE_ANGLES, initial=sol, tol=1e-8)
    np.testing.assert_allclose(again.tip_position, sol.tip_position, atol=1e-9)


def test_pair_design_and_seed000_ratios():
    # seed 000 Sec. 2.2: "stiffness ratios ... 58 and 62"
    r1 = seed000_stiffness_ratio(0.55e-3, 0.25e-3, 0.2e-3, 0.1e-3)
    r2 = seed000_stiffness_ratio(0.2e-3, 0.1e-3, 0.07e-3)
    assert r1 == pytest.approx((0.55**4 - 0.25**4) / (0.2**4 - 0.1**4), rel=1e-12)
    assert int(r1) == 58 and int(r2) == 62
    E = 57.85e9
    outer = Tube.from_geometry(E, 0.55e-3, 0.25e-3, 1 / 9.5493e-3, 5e-3)
    inner = Tube.from_geometry(E, 0.2e-3, 0.1e-3, 0.0, 10e-3)
    d = check_pair(outer, inner)
    assert d.stiffness_ratio == pytest.approx(r1, rel=1e-12)
    assert d.dominating and d.c == 0.0 and not d.snap_through
    assert d.dominance_threshold == pytest.approx(19.0)
    # two equal curved tubes: balanced, c = (1 + nu) k^2, L sqrt(c)
    a, b = Tube(1.0, 20.0, 0.1), Tube(1.0, 20.0, 0.1)
    d = check_pair(a, b, nu=0.3)
    assert d.c == pytest.approx(1.3 * 400.0)
    assert d.L_sqrt_c == pytest.approx(0.1 * np.sqrt(520.0))
    assert d.snap_through and not d.dominating


def test_bad_input():
    with pytest.raises(ValueError, match="stiffness"):
        Tube(-1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="length"):
        Tube(1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="curvature"):
        Tube(1.0, np.nan, 1.0)
    with pytest.raises(ValueError, match="base_angles"):
        solve_tubes(table1_tubes(), [0.0, 1.0])
    with pytest.raises(ValueError, match="nu"):
        solve_tubes(table1_tubes(), TABLE1_BASE_ANGLES, nu=0.7)
    with pytest.raises(ValueError, match="L_sqrt_c"):
        two_tube_tip_twists(1.0, -0.1)
    with pytest.raises(ValueError, match="L_sqrt_c"):
        two_tube_tip_twists(1.0, 11.0)
    with pytest.raises(ValueError, match="alpha0"):
        two_tube_tip_twists(np.inf, 1.0)
    with pytest.raises(ValueError, match="inner diameter"):
        Tube.from_geometry(50e9, 0.2e-3, 0.3e-3, 0.0, 0.01)
