"""Tests of ctr_force.sensing against an INDEPENDENT elastica solver (written here).

The reference solver integrates the planar Kirchhoff rod (Euler-Bernoulli elastica) with
scipy.integrate.solve_ivp (DOP853, tight tolerances) by shooting from the free tip back to the
clamp; it shares no code with ctr_kinematics.beam or ctr_force.sensing.

Mechanics (clamp at the origin along +x, tip load F = P (-n, 1), Howell's sign, docs/seeds.md):
    EI theta'(s) = M(s) = P [(a - x) + n (b - y)]      (moment of the tip load about the section)
    EI theta''   = -P (cos theta + n sin theta),  x' = cos theta,  y' = sin theta
with theta(0) = 0 (clamp) and theta'(L) = 0 (free tip, no tip moment).  In the non-dimensional
arc length sigma = s / L and load p = P L^2 / EI, we integrate BACKWARDS from the tip, where
theta(1) = theta_L and theta'(1) = 0 are both known, and find p by brentq such that theta(0) = 0.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ctr_force import sensing
from ctr_kinematics import elastica as model

# Default guide wire of seed 000 Sec. 5 (docs/architecture.md "Robot model"): 5 mm of 70 um NiTi.
WIRE_LENGTH = 5.0e-3                     # [m]
WIRE_E = 57.85e9                         # [Pa]
WIRE_I = math.pi * (0.07e-3) ** 4 / 64   # [m^4], 1.18e-18
WIRE_EI = WIRE_E * WIRE_I                # [N m^2]


# ----------------------------------------------------------------------------------------------
# Independent reference solver
# ----------------------------------------------------------------------------------------------
def _rhs(p, n):
    def f(_sigma, z):
        theta, dtheta, _x, _y = z
        return [dtheta, -p * (math.cos(theta) + n * math.sin(theta)), math.cos(theta), math.sin(theta)]
    return f


def _integrate_back(p, n, tip_angle, sigma_eval=None, rtol=1e-13):
    """Integrate from sigma = 1 (tip, position taken as 0) to sigma = 0."""
    return solve_ivp(_rhs(p, n), (1.0, 0.0), [tip_angle, 0.0, 0.0, 0.0], method="DOP853",
                     rtol=rtol, atol=rtol * 1e-2, t_eval=sigma_eval)


class Elastica:
    """Exact elastica for a given tip angle theta_L [rad] and direction n, by shooting.

    .p = P L^2 / EI, .P [N], .tip [m] (clamp frame), .shape(s) -> (theta, x, y) at arc lengths s [m].
    """

    def __init__(self, length, EI, tip_angle, n, rtol=1e-13):
        self.length, self.EI, self.tip_angle, self.n = float(length), float(EI), float(tip_angle), float(n)
        self.rtol = rtol

        def theta0(p):
            return _integrate_back(p, n, tip_angle, rtol=rtol).y[0, -1]

        hi = 0.5
        while theta0(hi) > 0.0:
            hi *= 2.0
            if hi > 1e3:
                raise RuntimeError("no bracket")
        self.p = brentq(theta0, 0.0, hi, xtol=1e-16, rtol=max(4 * np.finfo(float).eps, rtol * 1e-2),
                        maxiter=200)
        self.P = self.p * self.EI / self.length ** 2
        self.magnitude = self.P * math.hypot(1.0, self.n)
        self.force = self.P * np.array([-self.n, 1.0])
        _, x, y = self.shape(np.array([self.length]))
        self.tip = np.array([x[0], y[0]])

    def shape(self, s):
        s = np.atleast_1d(np.asarray(s, float))
        # solve_ivp wants t_eval strictly monotone along the integration (1 -> 0): unique, reversed
        sig, inverse = np.unique(np.concatenate([s / self.length, [0.0]]), return_inverse=True)
        sol = _integrate_back(self.p, self.n, self.tip_angle, sig[::-1], rtol=self.rtol)
        z = sol.y[:, ::-1]  # back to increasing sigma; z[:, 0] is the clamp
        idx = inverse[:-1]
        theta = z[0, idx]
        x = (z[2, idx] - z[2, 0]) * self.length
        y = (z[3, idx] - z[3, 0]) * self.length
        return theta, x, y


# ----------------------------------------------------------------------------------------------
# The reference solver itself, against closed forms and the seed's worked example
# ----------------------------------------------------------------------------------------------
def test_reference_solver_matches_seed_example_1():
    # docs/seeds.md: 100 mm, EI = 71.7 GPa * 7.85e-13 m^4, theta_L = 1 rad, n = 0
    # -> P = 17.375 N and tip (73.836, 61.037) mm (Howell's closed form).
    ref = Elastica(0.1, 71.7e9 * 7.85e-13, 1.0, 0.0)
    assert ref.P == pytest.approx(17.375, abs=5e-4)
    assert ref.tip * 1e3 == pytest.approx([73.836, 61.037], abs=5e-4)


def test_reference_solver_small_deflection_is_linear_beam():
    # Linear beam theory: theta_L = P L^2 / (2 EI), b = P L^3 / (3 EI); the axial part of the
    # load enters only at second order.
    theta_l = 1e-4
    ref = Elastica(WIRE_LENGTH, WIRE_EI, theta_l, 0.7)
    assert ref.P == pytest.approx(2 * WIRE_EI * theta_l / WIRE_LENGTH ** 2, rel=1e-4)
    assert ref.tip[1] == pytest.approx(ref.P * WIRE_LENGTH ** 3 / (3 * WIRE_EI), rel=1e-4)
    # arc length preserved: the points are at unit speed
    _, x, y = ref.shape(np.linspace(0, WIRE_LENGTH, 401))
    assert np.sum(np.hypot(np.diff(x), np.diff(y))) == pytest.approx(WIRE_LENGTH, rel=1e-7)


def make_observation(truth, rng, n_points=200, point_std=0.0, angle_std=0.0, return_s=False):
    """Centreline points at random (sorted, unknown to the estimator) arc lengths, with Gaussian noise.

    Returns (tip_angle [rad], centerline (N, 2) [m], tip [m]); the tip is the noisy last point.
    With return_s, the true arc lengths [m] of the points are appended (for information bounds).
    """
    s = np.sort(rng.uniform(0.0, truth.length, n_points))
    s[-1] = truth.length
    _, x, y = truth.shape(s)
    pts = np.column_stack([x, y]) + rng.normal(0.0, 1.0, (n_points, 2)) * point_std
    out = (truth.tip_angle + angle_std * rng.normal(), pts, pts[-1].copy())
    return out + (s,) if return_s else out


# ----------------------------------------------------------------------------------------------
# The model the fits adjust (ctr_kinematics.elastica: the exact elastica with analytic derivatives)
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("theta_deg, n", [(20, 1.5), (2, 3.0), (45, -0.5), (30, 0.577), (5, 1.7),
                                          (60, 2.0), (10, -2.0)])
def test_model_shape_matches_independent_solver(theta_deg, n):
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(theta_deg), n)
    s = np.linspace(0.0, WIRE_LENGTH, 13)
    P, theta, x, y = model.elastica_points(WIRE_LENGTH, WIRE_EI, math.radians(theta_deg), n, s)
    theta_r, x_r, y_r = ref.shape(s)
    assert P == pytest.approx(ref.P, rel=1e-11)
    assert np.max(np.abs(x - x_r)) < 1e-12 * WIRE_LENGTH
    assert np.max(np.abs(y - y_r)) < 1e-12 * WIRE_LENGTH
    assert np.max(np.abs(theta - theta_r)) < 1e-11
    assert theta[0] == pytest.approx(0.0, abs=1e-13) and theta[-1] == pytest.approx(math.radians(theta_deg))


@pytest.mark.parametrize("theta_deg, n", [(20, 1.5), (3, 3.0), (45, -0.5), (12, 0.0)])
def test_model_derivatives_match_central_differences(theta_deg, n):
    q = np.array([math.radians(theta_deg), n])
    v = np.linspace(0.0, 1.0, 9)
    el = model.elastica(q[0], q[1], v)
    for j in range(2):
        h = 1e-5 * max(1.0, abs(q[j]))
        qp, qm = q.copy(), q.copy()
        qp[j] += h
        qm[j] -= h
        ep, em = model.elastica(*qp, v), model.elastica(*qm, v)
        np.testing.assert_allclose(el.dr[:, :, j], (ep.r - em.r) / (2 * h), atol=1e-8)
        assert el.dp[j] == pytest.approx((ep.p - em.p) / (2 * h), rel=1e-7, abs=1e-9)


def test_model_agrees_with_ctr_kinematics_beam():
    beam = pytest.importorskip("ctr_kinematics.beam")
    for theta_deg, n in [(20, 1.5), (5, 0.6), (30, 1.7), (40, -0.4)]:
        th = math.radians(theta_deg)
        cant = beam.solve_cantilever(WIRE_LENGTH, WIRE_EI, th, n)
        el = model.elastica(th, n, np.ones(1))
        scale = WIRE_EI / WIRE_LENGTH ** 2
        assert el.p * scale == pytest.approx(cant.P, rel=1e-12)
        np.testing.assert_allclose(el.r[-1] * WIRE_LENGTH, cant.tip, rtol=0, atol=1e-15)
        jac = cant.jacobian_angle()  # d(P, a, b) / d(theta_L, n, length)
        np.testing.assert_allclose(el.dp * scale, jac[0, :2], rtol=1e-9)
        np.testing.assert_allclose(el.dr[-1] * WIRE_LENGTH, jac[1:, :2], rtol=1e-8, atol=1e-16)
        s = np.linspace(0, WIRE_LENGTH, 21)
        theta_b, x, y = cant.shape(s)
        _, theta_s, xs, ys = model.elastica_points(WIRE_LENGTH, WIRE_EI, th, n, s)
        assert np.max(np.hypot(x - xs, y - ys)) < 1e-14
        assert np.max(np.abs(theta_b - theta_s)) < 1e-11


def test_model_domain_is_stated():
    assert model.elastica_domain_error(0.3, 1.0) is None
    assert "must be > 0" in model.elastica_domain_error(0.0, 1.0)
    # n = -1: the load points along (1, 1), 45 deg: the tip may not turn past it
    assert "below the load direction" in model.elastica_domain_error(math.radians(46), -1.0)
    with pytest.raises(ValueError, match="below the load direction"):
        model.elastica_points(WIRE_LENGTH, WIRE_EI, math.radians(46), -1.0, [0.0])


# ----------------------------------------------------------------------------------------------
# Acceptance 1: noise-free exact shapes, from the tip and the tip angle alone
# ----------------------------------------------------------------------------------------------
_CASES = [(th, n) for th in (2, 5, 10, 20, 30, 45) for n in (-0.5, 0.0, 0.6, 1.5, 3.0)]
_EXACT_NOISE = {"centerline": 1e-9, "tip": 1e-9, "tip_angle": 1e-8}  # weights only
_EXACT = {"noise_std": _EXACT_NOISE, "chi_tol": 1e-12}                # noise-free: converge fully


@pytest.mark.parametrize("theta_deg, n", _CASES)
def test_noise_free_tip_recovers_n_and_P(theta_deg, n):
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(theta_deg), n)
    est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, ref.tip_angle, tip=ref.tip, **_EXACT)
    assert est.valid, est.reason
    assert est.n == pytest.approx(n, rel=1e-6, abs=1e-6)
    assert est.P == pytest.approx(ref.P, rel=1e-6)
    assert est.magnitude == pytest.approx(ref.magnitude, rel=1e-6)
    np.testing.assert_allclose(est.force, ref.force, rtol=1e-6, atol=1e-6 * ref.magnitude)
    assert est.residual < 1e-12


def test_noise_free_centreline_at_unknown_arc_lengths():
    rng = np.random.default_rng(7)
    for theta_deg, n in [(8, 0.8), (25, 1.3), (40, -0.3)]:
        ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(theta_deg), n)
        theta, pts, _ = make_observation(ref, rng, n_points=150)
        est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts, **_EXACT)
        assert est.valid, est.reason
        assert est.n == pytest.approx(n, rel=1e-6, abs=1e-6)
        assert est.P == pytest.approx(ref.P, rel=1e-6)
        assert est.residual < 1e-12


# ----------------------------------------------------------------------------------------------
# Acceptance 3: example 2 of seed 000 (theta_L 20 deg, n 1.5, tip (4.841, 1.136) mm)
# ----------------------------------------------------------------------------------------------
def test_example_2_exact_tip_recovers_n():
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(20), 1.5)
    # the seed's own numbers: tip (4.84, 1.14) mm, |F| = 2.49 mN (Table 2, the resultant)
    assert ref.tip * 1e3 == pytest.approx([4.841, 1.136], abs=1e-3)
    assert ref.magnitude * 1e3 == pytest.approx(2.49, abs=0.01)
    est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, math.radians(20), tip=ref.tip, **_EXACT)
    assert est.n == pytest.approx(1.5, rel=1e-6)
    assert est.magnitude == pytest.approx(ref.magnitude, rel=1e-6)


def test_example_2_tip_alone_is_badly_conditioned():
    # docs/seeds.md: 4 um of tip error moves the sensed n from about 1.5 to about 1.0.  Our fit of
    # the exact model from the tip alone shows the same, and its stated std of n (tip std 1 um)
    # accounts for it.
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(20), 1.5)
    noise = {"tip": 1e-6, "tip_angle": 1e-6}
    est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, math.radians(20), tip=ref.tip + [0.0, 4e-6],
                                 noise_std=noise)
    assert 0.9 < est.n < 1.1
    assert 0.05 < est.n_std < 0.2 and abs(est.n - 1.5) < 5 * est.n_std


def test_example_2_seed_scan_reproduces_the_paper():
    pytest.importorskip("ctr_kinematics.interpolation")
    est = sensing.seed_scan_estimate(WIRE_LENGTH, WIRE_EI, math.radians(20), np.array([4.841e-3, 1.136e-3]),
                                     (math.tan(math.pi / 6), math.tan(math.pi / 3)))
    print(f"seed scan, example 2: n = {est.n:.3f} (paper 1.43), |F| = {est.magnitude * 1e3:.3f} mN (paper 2.44)")
    assert est.n == pytest.approx(1.43, abs=0.1)
    assert est.magnitude * 1e3 == pytest.approx(2.44, abs=0.06)


# ----------------------------------------------------------------------------------------------
# Behaviour: mirror, validity, bad input, warm start
# ----------------------------------------------------------------------------------------------
def test_wire_bent_towards_minus_y_is_the_mirror_image():
    rng = np.random.default_rng(3)
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(15), 1.1)
    theta, pts, tip = make_observation(ref, rng, point_std=2e-6, angle_std=math.radians(0.1))
    up = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, tip=tip, centerline=pts)
    flip = np.array([1.0, -1.0])
    down = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, -theta, tip=tip * flip, centerline=pts * flip)
    assert down.valid and up.valid
    # y -> -y: F = (Fx, Fy) -> (Fx, -Fy), i.e. P -> -P and n -> -n in F = P(-n, 1)
    assert down.P == pytest.approx(-up.P, rel=1e-9)
    assert down.n == pytest.approx(-up.n, rel=1e-9)
    np.testing.assert_allclose(down.force, up.force * flip, rtol=1e-9)
    np.testing.assert_allclose(down.force, down.P * np.array([-down.n, 1.0]), rtol=1e-12)
    assert down.covariance[0, 1] == pytest.approx(-up.covariance[0, 1], rel=1e-6)
    assert down.normal_force == pytest.approx(-up.normal_force, rel=1e-9)


def test_straight_wire_is_no_contact():
    rng = np.random.default_rng(5)
    s = np.sort(rng.uniform(0, WIRE_LENGTH, 200))
    pts = np.column_stack([s, np.zeros_like(s)]) + rng.normal(0, 5e-6, (200, 2))
    est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, math.radians(0.1), centerline=pts)
    assert not est.valid and "no contact" in est.reason
    assert est.no_contact and not est.residual_too_large and est.free       # a known zero force


def test_shape_the_model_cannot_explain_is_flagged():
    rng = np.random.default_rng(6)
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(20), 1.0)
    theta, pts, _ = make_observation(ref, rng, point_std=5e-6)
    pts[:, 1] += 20e-6 * np.sin(2 * np.pi * pts[:, 0] / WIRE_LENGTH)  # an S no tip load makes
    est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts)
    assert not est.valid and "residual too large" in est.reason
    assert est.residual_too_large and not est.free
    theta, pts, _ = make_observation(ref, rng, point_std=5e-6)
    good = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts)
    assert good.valid, good.reason
    assert not (good.no_contact or good.residual_too_large or good.at_bound or good.free)


def test_non_finite_observations_are_invalid_not_garbage():
    pts = np.column_stack([np.linspace(0, 5e-3, 10), np.zeros(10)])
    bad = pts.copy()
    bad[3, 1] = np.nan
    for kwargs, field_name in [({"centerline": bad}, "centerline"), ({"tip": [np.nan, 0.0]}, "tip")]:
        est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, 0.2, **kwargs)
        assert not est.valid and field_name in est.reason and np.isnan(est.magnitude)
    est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, np.nan, centerline=pts)
    assert not est.valid and "tip_angle" in est.reason


@pytest.mark.parametrize("kwargs, match", [
    ({"length": 0.0}, "length"),
    ({"EI": np.nan}, "EI"),
    ({"tip": [1.0, 2.0, 3.0]}, "tip must have shape"),
    ({"centerline": np.zeros((5, 3))}, "centerline must have shape"),
    ({"centerline": np.zeros(4)}, "centerline must have shape"),
    ({"noise_std": {"centreline": 1e-6}}, "unknown field"),
    ({"noise_std": {"tip": -1.0}}, "noise_std.tip"),
    ({"bogus_option": 1}, "unknown option"),
    ({"tip": None}, "needs the tip and/or the centerline"),
    ({"prior": ("n_interval", 2.0, 1.0)}, "n_min < n_max"),
    ({"prior": ("contact", [0.0, -1.0], 0.1)}, "friction cone"),
    ({"prior": ("gaussian", 1.0)}, "unknown"),
])
def test_bad_input_raises_value_error_naming_the_field(kwargs, match):
    args = {"length": WIRE_LENGTH, "EI": WIRE_EI, "tip_angle": 0.3, "tip": [4.8e-3, 1.0e-3]}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        sensing.estimate_force(**args)


def _chi2_of_points(truth, pts, theta_obs, point_std, angle_std, grid=20001):
    """chi^2 of noisy centreline points and the tip angle against a reference shape, independently.

    Each point's squared distance to the reference curve (the shape of this module's solver on a
    fine polyline, continued straight back along the clamp tangent and on past the tip along the
    tip tangent, the curve estimate_force states it fits), by exact point-to-segment distances.
    """
    theta, x, y = truth.shape(np.linspace(0.0, truth.length, grid))
    tangent_tip = np.array([math.cos(theta[-1]), math.sin(theta[-1])])
    poly = np.vstack([[-truth.length, 0.0], np.column_stack([x, y]),
                      [x[-1], y[-1]] + truth.length * tangent_tip])
    start, seg = poly[:-1], np.diff(poly, axis=0)
    seg2 = np.einsum("ij,ij->i", seg, seg)
    best = np.full(len(pts), np.inf)
    for k in range(0, len(start), 4000):
        rel = pts[:, None, :] - start[None, k:k + 4000]
        t = np.clip(np.einsum("pkj,kj->pk", rel, seg[k:k + 4000]) / seg2[k:k + 4000], 0.0, 1.0)
        d = rel - t[..., None] * seg[None, k:k + 4000]
        best = np.minimum(best, np.einsum("pkj,pkj->pk", d, d).min(axis=1))
    return float(best.sum() / point_std ** 2 + ((truth.tip_angle - theta_obs) / angle_std) ** 2)


@pytest.mark.parametrize("seed, theta_deg, n", [(11, 18.0, 1.2), (3, 8.0, 0.7)])
def test_noisy_fit_is_the_minimum_of_the_independently_computed_chi2(seed, theta_deg, n):
    # chi^2 of the reference solver's shapes at the estimate +- 0.02 std along both axes of the
    # stated covariance: the estimate is its minimum to 1.5e-4 std (a gradient that missed the
    # turning tangent line past the tip put it 2e-4 to 1.4e-3 std off), and the stated covariance
    # is its curvature (chi^2 rises by 1 per std^2 along each axis)
    point_std, angle_std = 5e-6, math.radians(0.2)
    rng = np.random.default_rng(seed)
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(theta_deg), n, rtol=1e-10)
    theta, pts, _ = make_observation(ref, rng, point_std=point_std, angle_std=angle_std)
    est = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts, chi_tol=1e-12,
                                 noise_std={"centerline": point_std, "tip_angle": angle_std})

    def chi2(q):
        return _chi2_of_points(Elastica(WIRE_LENGTH, WIRE_EI, q[0], q[1], rtol=1e-11), pts, theta,
                               point_std, angle_std)

    q_hat = np.array([est.tip_angle, est.n])
    c0 = chi2(q_hat)
    assert c0 == pytest.approx(est.chi2, abs=1e-4)
    var, axes = np.linalg.eigh(est.parameter_covariance)
    step = 0.02
    for k in range(2):
        d = step * math.sqrt(var[k]) * axes[:, k]
        c_plus, c_minus = chi2(q_hat + d), chi2(q_hat - d)
        curvature = (c_plus + c_minus - 2.0 * c0) / step ** 2       # d^2 chi^2 / d(std)^2, 2 expected
        offset = -(c_plus - c_minus) / (2.0 * step * curvature)      # where the minimum is [std]
        assert curvature == pytest.approx(2.0, rel=0.01)
        assert abs(offset) < 1.5e-4


def test_warm_start_reaches_the_same_answer_faster():
    rng = np.random.default_rng(11)
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(18), 1.2)
    theta, pts, _ = make_observation(ref, rng, point_std=5e-6, angle_std=math.radians(0.2))
    # converged well below the default stopping rule (1 % of a std) so that the two agree to 1e-4 std
    cold = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts, n0=0.0, chi_tol=1e-8)
    warm = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts, initial=cold, chi_tol=1e-8)
    assert warm.n == pytest.approx(cold.n, abs=1e-4 * cold.n_std)
    assert warm.iterations < cold.iterations


def test_direction_priors_follow_the_mirror():
    # the n interval [a, b] of a wire bent towards +y is [-b, -a] for its mirror image; the friction
    # cone's surface normal mirrors with it
    rng = np.random.default_rng(4)
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(15), 1.1, rtol=1e-10)
    theta, pts, _ = make_observation(ref, rng, point_std=5e-6, angle_std=math.radians(0.2))
    flip = np.array([1.0, -1.0])
    normal = np.array([math.cos(math.radians(135)), math.sin(math.radians(135))])
    for up_prior, down_prior in [(("n_interval", 0.6, 1.7), ("n_interval", -1.7, -0.6)),
                                 (("contact", normal, 0.3), ("contact", normal * flip, 0.3))]:
        up = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts, prior=up_prior).prior_magnitude
        down = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, -theta, centerline=pts * flip,
                                      prior=down_prior).prior_magnitude
        assert down.mean == pytest.approx(up.mean, rel=1e-9)
        assert down.n_mean == pytest.approx(-up.n_mean, rel=1e-9)
        assert down.normal_mean == pytest.approx(-up.normal_mean, rel=1e-9)
        assert down.interval95 == pytest.approx(up.interval95, rel=1e-9)


def test_point_order_does_not_matter():
    rng = np.random.default_rng(12)
    ref = Elastica(WIRE_LENGTH, WIRE_EI, math.radians(22), 0.9, rtol=1e-10)
    theta, pts, _ = make_observation(ref, rng, point_std=5e-6, angle_std=math.radians(0.2))
    forward = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts, chi_tol=1e-12)
    backward = sensing.estimate_force(WIRE_LENGTH, WIRE_EI, theta, centerline=pts[::-1], chi_tol=1e-12)
    assert backward.valid and backward.n == pytest.approx(forward.n, abs=1e-6 * forward.n_std)
    assert backward.chi2 == pytest.approx(forward.chi2, rel=1e-9)
