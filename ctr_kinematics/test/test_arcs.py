"""Tests of ctr_kinematics.arcs (seed 002) against independent references: ODE integration of the backbone,
central finite differences, orthonormality, and the seed's example 1 traced on a sphere."""


import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm, logm

from ctr_kinematics import arcs
from ctr_kinematics.arcs import (
    Example1Needle, InputCurveNeedle, arc_jacobian, arc_transform, needle_jacobian, printed_eq5_transform,
    screw_twist, solve_ik, sphere_path, tip_frame)


def _ode_arc(kx, ky, s):
    """Backbone ODE R' = R [u], p' = R e_z integrated numerically (independent of the closed form)."""
    u = np.array([kx, ky, 0.0])

    def f(t, y):
        R = y[:9].reshape(3, 3)
        return np.concatenate([(R @ arcs.hat(u)).ravel(), R[:, 2]])

    y = solve_ivp(f, (0, s), np.concatenate([np.eye(3).ravel(), np.zeros(3)]), rtol=1e-12, atol=1e-14).y[:, -1]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = y[:9].reshape(3, 3), y[9:]
    return T


@pytest.mark.parametrize("kx,ky,s", [(0.0, 20.0, 0.05), (30.0, 0.0, 0.04), (-12.0, 25.0, 0.1), (3.0, -4.0, 0.5)])
def test_arc_transform_matches_ode(kx, ky, s):
    T = arc_transform(kx, ky, s)
    np.testing.assert_allclose(T, _ode_arc(kx, ky, s), atol=1e-10)
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


def test_arc_transform_known_geometry():
    # quarter circle of radius 0.05 m with curvature along +y: bends to +x, tip at (r, 0, r), tangent +x
    r = 0.05
    T = arc_transform(0.0, 1 / r, np.pi / 2 * r)
    np.testing.assert_allclose(T[:3, 3], [r, 0, r], atol=1e-15)
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-15)
    # curvature along +x bends to -y
    T = arc_transform(1 / r, 0.0, np.pi / 2 * r)
    np.testing.assert_allclose(T[:3, 3], [0, -r, r], atol=1e-15)


def test_straight_limit_smooth():
    s = 0.03
    T0 = arc_transform(0.0, 0.0, s)
    np.testing.assert_array_equal(T0[:3, :3], np.eye(3))
    np.testing.assert_allclose(T0[:3, 3], [0, 0, s])
    for k in (1e-9, 1e-6, 1e-3):
        T = arc_transform(k, -k, s)
        # first-order expansion: p = (ky s^2/2, -kx s^2/2, s)
        np.testing.assert_allclose(T[:3, 3], [-k * s * s / 2, -k * s * s / 2, s], rtol=1e-5, atol=1e-15)
        assert np.all(np.isfinite(arc_jacobian(k, -k, s)))
    J0 = arc_jacobian(0.0, 0.0, s)
    assert np.all(np.isfinite(J0))


def test_printed_eq5_is_not_orthogonal():
    P = printed_eq5_transform(10.0, 20.0, 0.05)[:3, :3]
    assert np.linalg.norm(P @ P.T - np.eye(3)) > 0.1
    C = arc_transform(10.0, 20.0, 0.05)
    # the corrected matrix differs only in the signs of (2,3), (2,4) (1-based)
    D = np.abs(C - printed_eq5_transform(10.0, 20.0, 0.05)) > 1e-12
    assert set(zip(*np.nonzero(D))) == {(1, 2), (1, 3)}


def _vee(M):
    return np.array([M[0, 3], M[1, 3], M[2, 3], M[2, 1], M[0, 2], M[1, 0]])


def _fd_spatial(fun, q, eps):
    q = np.asarray(q, float)
    T = fun(q)
    Ti = np.linalg.inv(T)
    cols = []
    for j in range(q.size):
        e = np.zeros_like(q)
        e[j] = eps[j] if np.ndim(eps) else eps
        dT = (fun(q + e) - fun(q - e)) / (2 * e[j])
        cols.append(_vee(dT @ Ti))
    return np.array(cols).T


@pytest.mark.parametrize("q", [(12.0, -7.0, 0.06), (0.0, 25.0, 0.03), (40.0, 10.0, 0.1), (1e-4, 2e-4, 0.05)])
def test_arc_jacobian_finite_differences(q):
    J = arc_jacobian(*q)
    Jfd = _fd_spatial(lambda x: arc_transform(*x), q, [1e-4, 1e-4, 1e-7])
    scale = np.abs(J).max(axis=0)
    assert np.all(np.abs(J - Jfd).max(axis=0) <= 1e-6 * scale)


def test_needle_jacobian_finite_differences():
    a = np.array([[5.0, 10.0, 0.02], [-20.0, 3.0, 0.03], [0.0, 60.0, 0.015]])
    J = needle_jacobian(a)
    Jfd = _fd_spatial(lambda x: tip_frame(x.reshape(3, 3)), a.ravel(), np.tile([1e-4, 1e-4, 1e-7], 3))
    scale = np.abs(J).max(axis=0)
    assert np.all(np.abs(J - Jfd).max(axis=0) <= 1e-6 * scale)


def test_example1_j2_finite_differences():
    ex = Example1Needle(l21=0.02, stiffness_ratio=4.0)
    q = np.array([10.0, 5.0, 0.04, -20.0, 30.0, 0.05])
    J2 = ex.jacobian(q)
    Jfd = np.array([(ex.arcs(q + e).ravel() - ex.arcs(q - e).ravel()) / (2 * h)
                    for h, e in ((1e-6, 1e-6 * np.eye(6)[j]) for j in range(6))]).T
    np.testing.assert_allclose(J2, Jfd, atol=1e-8)


def test_screw_twist_reaches_goal():
    Ta = tip_frame([[10, 5, 0.03]])
    Tb = tip_frame([[-30, 40, 0.05], [5, 0, 0.02]])
    V, t = screw_twist(Ta, Tb)
    np.testing.assert_allclose(expm(t * np.block([[arcs.hat(V[3:]), V[:3, None]], [np.zeros((1, 4))]])) @ Ta, Tb,
                               atol=1e-12)
    # the screw angle equals the rotation angle from the matrix logarithm
    Lg = logm(Tb[:3, :3] @ Ta[:3, :3].T).real
    assert t == pytest.approx(np.linalg.norm([Lg[2, 1], Lg[0, 2], Lg[1, 0]]), rel=1e-9)
    # pure translation: eq. 29
    Tc = Ta.copy()
    Tc[:3, 3] += [1e-3, -2e-3, 3e-3]
    V, t = screw_twist(Ta, Tc)
    np.testing.assert_allclose(V, [1e-3, -2e-3, 3e-3, 0, 0, 0], atol=1e-15)
    assert t == 1.0


def test_ik_example1_traces_sphere():
    ex = Example1Needle(l21=0.02, stiffness_ratio=4.0)
    k1_des, k2_act = 12.0, 40.0
    q = np.array([0.0, k1_des, 0.04, 0.0, k2_act, 0.05])
    p0 = ex.tip(q)[:3, 3]
    path = sphere_path(p0 + np.array([0, 0, 0.01]), 0.01, n=12, polar=(0.05, 0.5), azimuth=(0.0, 1.2))
    scales = np.array([20.0, 20.0, 0.05, 20.0, 20.0, 0.05])
    # eq. 33 weighted so that each term's Hessian in the scaled variables is about 1/2
    w = np.array([1 / (16 * k1_des**2 * 400)] * 3 + [1 / (16 * k2_act**2 * 400)] * 3)
    grad = lambda x: ex.constraint_gradient(x, k1_des, k2_act) * w
    for target in path:
        res = solve_ik(ex.arcs, ex.jacobian, q, target, constraint_gradient=grad, scales=scales,
                       constraint_tol=1e-4)
        assert res.converged, res
        # independent check: forward map of the returned variables
        assert np.linalg.norm(tip_frame(ex.arcs(res.q))[:3, 3] - target) < 1e-6
        # the inner tube's real curvature held to the paper's criterion, 0.005 1/cm
        assert abs(np.hypot(res.q[3], res.q[4]) - k2_act) < 0.5
        q = res.q


def test_ik_pose_six_tube_redundant():
    # a redundant arc chain (9 variables: three arcs, each kx, ky, s) reaching a full 6-D pose
    forward = lambda q: q.reshape(3, 3)
    jac = lambda q: np.eye(9)
    q0 = np.array([5.0, 10.0, 0.02, -10.0, 3.0, 0.03, 0.0, 20.0, 0.015])
    goal = tip_frame(np.array([[8.0, 12.0, 0.022], [-12.0, 5.0, 0.028], [3.0, 18.0, 0.02]]))
    res = solve_ik(forward, jac, q0, goal, task="pose")
    assert res.converged
    np.testing.assert_allclose(tip_frame(forward(res.q)), goal, atol=1e-8)


def test_bad_input():
    with pytest.raises(ValueError, match="arc length"):
        arc_transform(1.0, 2.0, -0.1)
    with pytest.raises(ValueError, match="finite"):
        arc_transform(np.nan, 2.0, 0.1)
    with pytest.raises(ValueError, match="triples"):
        tip_frame([[1.0, 2.0]])
    with pytest.raises(ValueError, match="task"):
        solve_ik(lambda q: q, lambda q: q, np.zeros(3), np.zeros(3), task="orient")


def _nonzero(a):
    a = np.asarray(a)
    return a[a[:, 2] > 0]


def test_general_map_reproduces_example1_eqs_30_31():
    ex = Example1Needle(l21=0.02, stiffness_ratio=4.0)
    gen = InputCurveNeedle(stiffness=(4.0, 1.0), curved_length=(None, 0.02))
    for q in ([10.0, 5.0, 0.04, -20.0, 30.0, 0.05], [0.0, 12.0, 0.03, 40.0, 0.0, 0.045]):
        np.testing.assert_allclose(_nonzero(gen.arcs(q)), _nonzero(ex.arcs(q)), atol=1e-15)
        np.testing.assert_allclose(gen.tip(q), ex.tip(q), atol=1e-15)


K2 = (3.0, 2.0, 1.0)
L21, L31 = 0.02, 0.03


def _example2_printed(q):
    """Seed 002 eqs. 34-39 written out per configuration (third rows of eqs. 36/38 as (a1, a2, a3))."""
    k = [np.array(q[0:2]), np.array(q[3:5]), np.array(q[6:8])]
    l1, l2, l3 = q[2], q[5], q[8]
    K = np.array(K2)
    a = K / K.sum()
    b = K / K[1:].sum()
    if l3 - L31 > l1:                                              # (a), eq. 35
        s = [max(0, l2 - L21), l1 - max(0, l2 - L21), max(0, l3 - L31 - l1),
             l2 - l1 - max(0, l3 - L31 - l1), l3 - l2]
        kap = [a[0] * k[0], a[0] * k[0] + a[1] * k[1], b[1] * k[1], b[1] * k[1] + b[2] * k[2], k[2]]
    elif l3 - L31 > l2 - L21:                                      # (b), eqs. 36-37
        m2 = max(0, l2 - L21)
        s = [m2, max(0, l3 - L31 - m2), l1 - max(0, l3 - L31 - m2) - m2, l2 - l1, l3 - l2]
        kap = [a[0] * k[0], a[0] * k[0] + a[1] * k[1], a[0] * k[0] + a[1] * k[1] + a[2] * k[2],
               b[1] * k[1] + b[2] * k[2], k[2]]
    else:                                                          # (c), eqs. 38-39
        s = [max(0, l3 - L31), max(0, l2 - L21) - max(0, l3 - L31), l1 - max(0, l2 - L21), l2 - l1, l3 - l2]
        kap = [a[0] * k[0], a[0] * k[0] + a[2] * k[2], a[0] * k[0] + a[1] * k[1] + a[2] * k[2],
               b[1] * k[1] + b[2] * k[2], k[2]]
    return np.array([[kk[0], kk[1], ss] for kk, ss in zip(kap, s)])


Q2 = {
    "a": [8.0, 3.0, 0.02, -5.0, 15.0, 0.035, 20.0, 10.0, 0.06],
    "b": [8.0, 3.0, 0.03, -5.0, 15.0, 0.035, 20.0, 10.0, 0.05],
    "c": [8.0, 3.0, 0.03, -5.0, 15.0, 0.045, 20.0, 10.0, 0.05],
}


@pytest.mark.parametrize("config", ["a", "b", "c"])
def test_example2_configurations_match_eqs_35_39(config):
    gen = InputCurveNeedle(stiffness=K2, curved_length=(None, L21, L31))
    q = np.array(Q2[config])
    printed = _example2_printed(q)
    assert np.all(printed[:, 2] > 0)
    np.testing.assert_allclose(_nonzero(gen.arcs(q)), printed, atol=1e-15)
    # J2 by central differences
    J2 = gen.jacobian(q)
    h = np.where(np.arange(9) % 3 == 2, 1e-7, 1e-5)
    Jfd = np.array([(gen.arcs(q + h[j] * np.eye(9)[j]).ravel() - gen.arcs(q - h[j] * np.eye(9)[j]).ravel())
                    / (2 * h[j]) for j in range(9)]).T
    np.testing.assert_allclose(J2, Jfd, atol=1e-7)
    # the combined J32 = J3 J2 against differences of the tip frame
    J32 = needle_jacobian(gen.arcs(q)) @ J2
    Jfd32 = _fd_spatial(gen.tip, q, h)
    scale = np.abs(J32).max(axis=0)
    assert np.all(np.abs(J32 - Jfd32).max(axis=0) <= 1e-6 * scale)


def test_ik_example2_null_space_lowers_eq40():
    gen = InputCurveNeedle(stiffness=K2, curved_length=(None, L21, L31))
    k_des = (6.0, 15.0, 25.0)
    lambdas = (0.012, 0.015)
    q0 = np.array([0.0, 6.0, 0.025, 0.0, 15.0, 0.037, 0.0, 25.0, 0.052])
    p0 = gen.tip(q0)[:3, 3]
    path = sphere_path(p0 + np.array([0, 0, 0.01]), 0.01, n=6, polar=(0.05, 0.4), azimuth=(0.3, 1.0))
    scales = np.where(np.arange(9) % 3 == 2, 0.05, 20.0)
    w = np.repeat(1 / (16 * np.array(k_des) ** 2 * 400.0), 3)
    w[2::3] = 1 / (4 * 0.05 ** 2)
    grad = lambda x: InputCurveNeedle.constraint_gradient(x, k_des, lambdas=lambdas) * w

    def h(x):                                                       # eq. 40, written out
        return (sum((x[3 * i] ** 2 + x[3 * i + 1] ** 2 - k_des[i] ** 2) ** 2 for i in range(3))
                + (x[5] - x[2] - lambdas[0]) ** 2 + (x[8] - x[5] - lambdas[1]) ** 2)

    q_free, q_con = q0.copy(), q0.copy()
    for target in path:
        free = solve_ik(gen.arcs, gen.jacobian, q_free, target, scales=scales)
        con = solve_ik(gen.arcs, gen.jacobian, q_con, target, constraint_gradient=grad, scales=scales,
                       constraint_tol=1e-3)
        for res in (free, con):
            assert res.converged
            assert np.linalg.norm(gen.tip(res.q)[:3, 3] - target) < 1e-6
        q_free, q_con = free.q, con.q
    assert h(q_con) < 0.8 * h(q_free)          # (the constraints conflict with this path: h cannot reach 0)


def test_ik_example2_full_pose():
    gen = InputCurveNeedle(stiffness=K2, curved_length=(None, L21, L31))
    q0 = np.array(Q2["b"])
    goal = gen.tip(q0 + np.array([2.0, -1.0, 0.002, 1.0, 2.0, 0.001, -2.0, 1.5, 0.002]))
    res = solve_ik(gen.arcs, gen.jacobian, q0, goal, task="pose")
    assert res.converged
    np.testing.assert_allclose(gen.tip(res.q), goal, atol=1e-8)
