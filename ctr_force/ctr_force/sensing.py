"""Tip-force sensing from the guide wire's observed deflection, with its uncertainty.

Seed 000 (Wei & Simaan 2012) Sec. 5 / Fig. 11 senses the force direction n_F by scanning n over
[n_min, n_max] on the interpolated shape model until the integrated tip meets the observed tip, then
takes P from eq. A9.  That inverse is badly conditioned (docs/seeds.md: 4 um of tip error moves
the sensed n from 1.43 to about 1.0).  Here we fit the EXACT elastica (Howell's closed form, seed
000 Appendix eqs. A2-A9) to everything that was observed -- the tip angle, the tip, and the whole
centreline (points at unknown arc lengths) -- by weighted least squares, and report the
Gauss-Newton covariance.  The load component along the wire is nearly unobservable from the shape
(the covariance says so); |F| is therefore also reported under an explicit prior on the direction.

Conventions (docs/architecture.md "Robot model"): the clamp frame sits at A with x along the clamp tangent,
y towards the bending side; the tip load is F = P (-n, 1) (Howell's sign: n > 0 points back towards
the clamp), |F| = |P| sqrt(1 + n^2); theta_L is the tip tangent angle relative to the clamp tangent.
SI units: m, rad, N.  A wire bent towards -y (theta_L < 0) is handled by mirroring y -> -y (then
P < 0 and n -> -n, so that F = P (-n, 1) still holds; as ctr_kinematics.beam).

The fitted model is ctr_kinematics.elastica, Howell's closed form with analytic derivatives of every
shape point with respect to (theta_L, n) (ctr_kinematics.beam's cantilever written as functions of a
curve parameter; its domain is 0 < theta_L < atan2(1, -n), no inflection).

This module is pure numpy/scipy (no rclpy).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar
from scipy.special import chdtrc, ndtr

from ctr_kinematics.elastica import KAPPA_COL, Elastica, elastica

__all__ = [
    "NoiseStd",
    "ForceEstimate",
    "PriorMagnitude",
    "estimate_force",
    "estimate_force_free_clamp",
    "FreeClampResult",
    "estimate_force_through_hole",
    "HoleResult",
    "seed_scan_estimate",
    "observation_to_clamp_frame",
]

_HALF_PI = 0.5 * math.pi


def _positive(value, name: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value


# ----------------------------------------------------------------------------------------------
# Public data types
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NoiseStd:
    """Observation noise (one standard deviation) used to weight the fit.

    centerline [m]: isotropic std of each centreline point (only its component normal to the wire
        matters: the point's position along the wire is a nuisance).  Default 5 um = 1/4 pixel of a
        20 um/px microscope with sub-pixel segmentation.
    tip_angle [rad]: std of the observed tip angle.  Default 0.5 deg (a tangent from ~10 px of wire).
    tip [m]: isotropic std of the observed tip point.  Default 10 um = 1/2 pixel (the end of a
        segmented wire is less sharp than its sides).
    """

    centerline: float = 5e-6
    tip_angle: float = math.radians(0.5)
    tip: float = 10e-6

    def __post_init__(self):
        for name in ("centerline", "tip_angle", "tip"):
            _positive(getattr(self, name), f"noise_std.{name}")

    @staticmethod
    def coerce(value) -> "NoiseStd":
        if value is None:
            return _DEFAULT_NOISE
        if isinstance(value, NoiseStd):
            return value              # validated when it was made
        if isinstance(value, dict):
            unknown = set(value) - {"centerline", "tip_angle", "tip"}
            if unknown:
                raise ValueError(f"noise_std: unknown field(s) {sorted(unknown)}; "
                                 "expected centerline, tip_angle, tip")
            return NoiseStd(**value)
        raise ValueError(f"noise_std must be None, a dict or a NoiseStd, got {type(value).__name__}")


_DEFAULT_NOISE = NoiseStd()


@dataclass(frozen=True)
class PriorMagnitude:
    """|F| and F_normal [N] under a stated prior on the load direction (estimate_force, option prior).

    mean, std, median [N] of |F|; interval95 = its (2.5 %, 97.5 %) posterior quantiles [N];
    normal_mean, normal_std [N], normal_interval95: the same for the component normal to the wire at
    its tip; n_mean, n_std: the posterior of n; description: the prior in words.
    """

    mean: float
    std: float
    median: float
    interval95: tuple
    normal_mean: float
    normal_std: float
    normal_interval95: tuple
    n_mean: float
    n_std: float
    description: str


@dataclass
class ForceEstimate:
    """Tip force sensed from the wire's shape (clamp frame at A, docs/architecture.md; SI units).

    n: direction ratio, F = P (-n, 1) (Howell's sign); P [N]: component of seed eq. A9;
    magnitude [N] = |P| sqrt(1 + n^2); force [N]: array [Fx, Fy];
    covariance [N^2]: 2x2 of (Fx, Fy), Gauss-Newton (J^T W J)^-1 propagated linearly -- huge along
    the wire, whose axial load the shape barely shows;
    residual [m]: RMS positional misfit (centreline normal distances and tip components);
    valid / reason: False with a reason when the estimate is unreliable;
    tip_angle [rad]: fitted theta_L; normal_force [N]: F . (-sin theta_L, cos theta_L), the component
    normal to the wire at its tip (well observed), with normal_force_std [N];
    parameter_covariance: 2x2 of (theta_L [rad], n); n_std; chi2 and dof of the fit; iterations;
    prior_magnitude: PriorMagnitude or None; at_bound / no_contact / residual_too_large: which of the
    reasons hold; free: the shape says "no contact" and explains itself (a known zero force).
    """

    n: float
    P: float
    magnitude: float
    force: np.ndarray
    covariance: np.ndarray
    residual: float
    valid: bool
    reason: str = ""
    tip_angle: float = math.nan
    normal_force: float = math.nan
    normal_force_std: float = math.nan
    n_std: float = math.nan
    parameter_covariance: np.ndarray = field(default_factory=lambda: np.full((2, 2), np.nan))
    chi2: float = math.nan
    dof: int = 0
    iterations: int = 0
    # which of the reasons hold (the reason text says the same, for people): the fit stopped at the model's bound
    # on n; no contact (|F_normal| below contact_sigma std); the residual too large for the stated noise
    at_bound: bool = False
    no_contact: bool = False
    residual_too_large: bool = False
    prior_magnitude: Optional[PriorMagnitude] = None

    @property
    def free(self) -> bool:
        """No contact, with a shape the model explains: the force is known to be zero."""
        return self.no_contact and not self.residual_too_large

    @staticmethod
    def invalid(reason: str) -> "ForceEstimate":
        nan2 = np.full(2, np.nan)
        return ForceEstimate(n=math.nan, P=math.nan, magnitude=math.nan, force=nan2,
                             covariance=np.full((2, 2), np.nan), residual=math.nan, valid=False,
                             reason=reason)


# ----------------------------------------------------------------------------------------------
# The fit
# ----------------------------------------------------------------------------------------------
@dataclass
class _Observations:
    """Observations normalised by the wire length (positions / L), with their weights (1 / std)."""

    theta: float
    w_theta: float
    tip: Optional[np.ndarray]
    w_tip: float
    points: Optional[np.ndarray]   # (N, 2)
    w_points: float

    def __post_init__(self):
        if self.points is not None:   # the points as x + i y, for the residuals
            self.points = np.ascontiguousarray(self.points, dtype=float)
            self.pc = self.points.view(np.complex128)[:, 0]

    @property
    def count(self) -> int:
        return 1 + (0 if self.tip is None else 2) + (0 if self.points is None else len(self.points))


@dataclass
class _Fit:
    q: np.ndarray            # (theta_L, n)
    hessian: np.ndarray      # J^T W J at q (2x2, in chi^2 units)
    v: Optional[np.ndarray]  # curve parameters of the projected centreline points
    p: float                 # P L^2 / EI at q
    dp: np.ndarray           # its derivatives with respect to (theta_L, n)
    chi2: float
    rms: float               # RMS positional misfit / L
    iterations: int
    converged: bool
    at_bound: bool


def _n_lower_bound(theta_l: float, margin: float = 1e-6) -> float:
    """Smallest n with theta_L < atan2(1, -n) - margin (ctr_kinematics.elastica.elastica_domain_error)."""
    phi = min(theta_l + margin, math.pi - 1e-9)
    return -math.cos(phi) / math.sin(phi)


@dataclass
class _Terms:
    """The normal equations of one model evaluation (chi^2 units) and what the next one needs."""

    cost: float                      # chi^2 = e . e
    h: np.ndarray                    # J^T J (2x2)
    g: np.ndarray                    # J^T e (2,)
    v_new: Optional[np.ndarray]      # re-projected arc lengths of the centreline points
    shift: Optional[np.ndarray]      # d v / d q (N, 2) that keeps each projection in place
    sse: float                       # sum of the squared positional misfits (/ L^2)
    count: int                       # how many positional misfits


def _residuals(obs: _Observations, q: np.ndarray, el: Elastica, v: Optional[np.ndarray]) -> _Terms:
    """chi^2, J^T J and J^T e of the weighted residuals, the re-projected v and the positional misfits.

    Residuals: (theta_L - tip_angle) w_theta, the tip (B_model - tip) w_tip, and for centreline
    point i its distance along the model normal nu_i at its current projection (variable
    projection: the arc length of each point is a nuisance parameter; at the projection,
    d(distance)/dq = -nu_i . dr_i/dq by the envelope theorem, so J is the Schur complement that
    eliminates the arc lengths; nu . dr/dq is the same at fixed u or fixed arc length).  One Newton
    step of the projection, ds = tau.d / (1 - kappa nu.d), plus the first-order shift
    dv/dq = -tau.(dr/dq)|_v = dv/dq|_u - tau.(dr/dq)|_u that follows the parameter step, update
    v (= s/L) for the next evaluation; the distance is corrected to second order in the tangential
    offset, nu.d - kappa (tau.d)^2 / 2, and J is taken at the Newton-projected point (first order,
    see the comments), with the curve continued straight beyond its ends.  The misfits are turned
    into the tangent/normal frame as complex numbers, (p - r) exp(-i theta) = tau.d + i nu.d.  J is
    never formed: only its 2x2 and 2-vector products (q: (theta_L, n); normalised lengths).
    """
    r_t = (q[0] - obs.theta) * obs.w_theta
    cost = r_t * r_t
    h = np.zeros((2, 2))
    h[0, 0] = obs.w_theta * obs.w_theta
    g = np.array([obs.w_theta * r_t, 0.0])
    sse, count = 0.0, 0
    v_new = shift = None
    if obs.points is not None:
        rows, v_new, shift = _point_rows(obs.pc, el, v)
        gram = rows @ rows.T
        w2 = obs.w_points * obs.w_points
        sse = float(gram[0, 0])
        count = rows.shape[1]
        cost += sse * w2
        h += gram[1:, 1:] * w2
        g -= gram[0, 1:] * w2
    if obs.tip is not None:
        d_tip = el.tip - obs.tip
        wt2 = obs.w_tip * obs.w_tip
        cost += float(d_tip @ d_tip) * wt2
        h += (el.dtip.T @ el.dtip) * wt2
        g += (d_tip @ el.dtip) * wt2
        sse += float(d_tip @ d_tip)
        count += 2
    return _Terms(cost=float(cost), h=h, g=g, v_new=v_new, shift=shift, sse=sse, count=count)


def _point_rows(pc: np.ndarray, el: Elastica, v: np.ndarray) -> tuple:
    """The centreline rows of _residuals (see there), for points pc (x + i y, / L) at curve parameters v.

    Returns (rows, v_new, shift): rows (3, N) holds each point's distance along the model normal at its
    (Newton-projected) position, to second order in the tangential offset, then nu . dr/dq|_s for q =
    (theta_L, n) at that position (the Jacobian of the distance is minus these); v_new the projected v (= s/L)
    and shift (N, 2) the d v / d q that keeps each projection in place.  Also used by ctr_force.hole_fit.
    """
    lin = el.lin
    lc = lin.view(np.complex128)             # (N, 7), see Elastica
    rot = lc[:, 3]                           # exp(-i theta)
    w = pc - lc[:, 0]
    w *= rot                                 # (p - r) exp(-i theta) = tau.d + i nu.d
    dt, dn = w.real, w.imag
    kappa = lin[:, KAPPA_COL]
    ds = kappa * dn
    np.subtract(1.0, ds, out=ds)
    np.maximum(ds, 0.5, out=ds)
    np.divide(dt, ds, out=ds)                # Newton step of the projection
    v_new = v + ds                           # v is the arc length: ds/dv = 1
    np.maximum(v_new, 0.0, out=v_new)
    np.minimum(v_new, 1.0, out=v_new)
    moved = v_new - v
    # rows: the distance at the projection, to second order in the tangential offset (so that
    # chi^2 is consistent between iterations while the projections are still settling), and
    # nu . dr/dq|_s (= -J / w) at the projection; one product gives sum d^2, J^T d and J^T J.
    # Beyond the ends the curve continues straight along its end tangents (a point projecting
    # past the tip is at the tip, plus noise): with the offset o travelled on the curve (moved),
    # the distance is dn - kappa o (dt - o / 2), continuous in q and v (dn - kappa dt^2 / 2
    # inside).  Past the tip the tangent line turns with theta_L: d(distance)/d theta_L gains
    # -(ds - o) (without it the fit's gradient missed dt dn w^2, e.g. 1.76 in chi^2 / 2 for a
    # last point 10 um past the tip; at the clamp the tangent is fixed).
    rows = np.empty((3, len(dn)))
    r0 = rows[0]
    np.multiply(moved, -0.5, out=r0)
    r0 += dt
    r0 *= moved
    r0 *= kappa
    np.subtract(dn, r0, out=r0)
    # nu . dr/dq|_s moved from v to the projection v_new to first order: the normal turns by
    # kappa o (exp(-i theta) times 1 - i kappa o) and dr/dq|_s changes by theta_q|_s nu o, so
    # nu . dr/dq|_s gains o (theta_q|_u - kappa tau . dr/dq|_u) (the dv/dq|_u terms cancel).
    # The first step is then not spoilt by the initial guess of the projections (a few um off:
    # 7e-3 std of n otherwise).
    turn = np.empty(len(dn), np.complex128)
    turn.real = 1.0
    np.multiply(moved, kappa, out=turn.imag)
    np.negative(turn.imag, out=turn.imag)
    turn *= rot
    jac = lc[:, 1:3] * turn[:, None]         # (dr/dq|_u) exp(-i theta_new): tau. + i nu.
    dvq = lc[:, 4:6]                         # dv/dq|_u + i theta_q|_u
    shift = (dvq - jac).real                 # dv/dq that keeps each projection in place
    jac += dvq * moved[:, None]
    rows[1:] = jac.imag.T
    past_tip = ds - moved
    np.maximum(past_tip, 0.0, out=past_tip)
    rows[1] += past_tip
    return rows, v_new, shift


def _initial_v(obs: _Observations, q=None) -> Optional[np.ndarray]:
    """First guess of the curve parameters v (= s/L) of the observed points' projections onto the curve.

    The points come ordered from A towards B (listed from B towards A is tolerated).  The chord
    length through the noisy points themselves overestimates the arc length badly when neighbours
    are closer than a few noise std (200 points at random arc lengths on 5 mm with 5 um noise: by
    30-240 um, which cost the first Gauss-Newton step most of its accuracy).  Instead the points are
    averaged in consecutive groups of g = max(1, N // 25) (noise / sqrt(g), chords of about L/25, so
    that the noise lengthens each chord by < 0.1 um and the chord falls short of the arc by
    kappa^2 l^3 / 24, < 0.01 um here); the arc length along the polyline clamp -> group means
    (extended straight beyond the last mean) is interpolated at each point's coordinate along the
    direction d from the clamp to the last mean.  Error: the group mean's noise (2 um here) plus a
    point's offset from the curve times the tangent of the angle between the curve and d (< 2 um
    here), instead of 100 um.  q is not used (the guess is model-free).
    """
    if obs.points is None:
        return None
    pts = obs.points
    count = len(pts)
    (x0, y0), (x1, y1) = pts[0].tolist(), pts[-1].tolist()
    backwards = x0 * x0 + y0 * y0 > x1 * x1 + y1 * y1   # tolerate points listed from B towards A
    if backwards:
        pts = pts[::-1]
    size = max(1, count // 25)
    groups = -(-count // size)
    nodes = np.empty((groups + 2, 2))
    nodes[0] = 0.0                                      # the clamp, s = 0
    means = nodes[1:-1]
    np.add.reduceat(pts, np.arange(0, count, size), axis=0, out=means)
    if count % size:
        counts = np.full((groups, 1), float(size))
        counts[-1] = count - (groups - 1) * size
        means /= counts
    else:
        means *= 1.0 / size
    (xa, ya), (xb, yb) = nodes[-3:-1].tolist()
    seg = math.hypot(xb - xa, yb - ya)
    if seg > 0.0:                                       # one wire length further along the last chord
        nodes[-1] = (xb + (xb - xa) / seg, yb + (yb - ya) / seg)
    else:
        nodes[-1] = (xb + 1.0, yb)
    chord = nodes[1:] - nodes[:-1]
    chord *= chord
    s_nodes = np.zeros(groups + 2)
    np.cumsum(np.sqrt(chord.sum(axis=1)), out=s_nodes[1:])
    end = math.hypot(xb, yb)
    d = np.array([xb / end, yb / end]) if end > 0.0 else np.array([1.0, 0.0])
    u_nodes = nodes @ d
    np.maximum.accumulate(u_nodes, out=u_nodes)        # np.interp wants them increasing
    v = np.interp(pts @ d, u_nodes, s_nodes)
    np.maximum(v, 0.0, out=v)
    np.minimum(v, 1.0, out=v)
    return v[::-1].copy() if backwards else v


def _clamp_q(theta: float, n: float, n_max: float, theta_max: float) -> tuple:
    """(theta, n) moved into the model's domain (theta in [1e-7, theta_max], n in [n_lo(theta), n_max]).

    Returns (theta, n, at_bound); n_lo is the smallest n with theta_L < atan2(1, -n) - 1e-6.
    """
    theta = min(max(theta, 1e-7), theta_max)
    n_lo = _n_lower_bound(theta)
    n = min(max(n, n_lo), n_max)
    return theta, n, (n == n_lo or n == n_max)


def _axial_step(p: float, dp: np.ndarray, n: float, d_theta: float, d_n: float) -> float:
    """The n-component of a Gauss-Newton step (d_theta, d_n) taken in (theta_L, F_x) instead of (theta_L, n).

    F_x = -n p is the load component along the clamp tangent (normalised, p = P L^2 / EI).  The shape
    is nearly linear in (theta_L, F_x) but not in (theta_L, n): at a fixed tip angle p falls with n
    (the axial load adds to the bending), and 1/p is close to linear in n (beam-column behaviour;
    5-30 deg, n in [-0.5, 3]: within a few %).  So the target F_x* = F_x + dF_x/dq . dq is met with
    1/p(theta + d_theta, n') = 1/p + d(1/p)/dtheta d_theta + d(1/p)/dn (n' - n), which gives n' in
    closed form, n' = -F_x* (c0 - c_n n) / (1 + F_x* c_n), c0 = 1/p - p_theta d_theta / p^2,
    c_n = -p_n / p^2.  No extra model evaluation; on 30 noisy cases started at n = 1 the error left
    after one step fell from 2.4e-2 (median; 8 at worst) to 1.3e-3 (0.07 at worst) in chi^2 units.
    Falls back to the plain step d_n when the map is singular or moves n by more than twice d_n.
    """
    p_t, p_n = float(dp[0]), float(dp[1])
    fx = -n * p - (p + n * p_n) * d_n - n * p_t * d_theta
    inv_p2 = 1.0 / (p * p)
    c_n = -p_n * inv_p2
    den = 1.0 + fx * c_n
    if not den > 0.1:
        return d_n
    n_new = -fx * (1.0 / p - p_t * d_theta * inv_p2 - c_n * n) / den
    dn_new = n_new - n
    if not abs(dn_new - d_n) <= abs(d_n):
        return d_n
    return dn_new


def _damped_step(h: np.ndarray, g: np.ndarray, mu: float) -> tuple:
    """The Levenberg-damped Gauss-Newton step (d theta_L, d n) = -(H + mu diag H)^-1 g on (theta_L, n): the 2x2
    solved in closed form, by least squares when it is near singular."""
    h00, h11, h01 = float(h[0, 0]), float(h[1, 1]), float(h[0, 1])
    a00, a11 = h00 * (1.0 + mu), h11 * (1.0 + mu)
    det = a00 * a11 - h01 * h01
    g0, g1 = float(g[0]), float(g[1])
    if det > 1e-14 * a00 * a11:
        return -(a11 * g0 - h01 * g1) / det, -(a00 * g1 - h01 * g0) / det
    d_th, d_n = -np.linalg.lstsq(h + mu * np.diag(np.diag(h)), g, rcond=None)[0]
    return d_th, d_n


def _gauss_newton(obs: _Observations, q0, v0, max_iter: int, xtol: float, chi_tol: float,
                  n_max: float) -> _Fit:
    """Levenberg-damped Gauss-Newton on (theta_L, n) with the centreline projections updated on the way.

    Each step is solved in (theta_L, n) and applied in (theta_L, F_x) (_axial_step), where the model
    is nearly linear.  Stopping rule: the step's chi^2 change dq^T H dq is below chi_tol, or -- once
    two undamped steps have been taken -- the chi^2 change of the step expected next under the
    observed linear contraction, c_k = dq_k^T H dq_k times max(c_k / c_{k-1}, 1e-3), is below
    chi_tol (the remaining error after taking dq_k).  The floor 1e-3 on the contraction: after a
    large first step the ratio c_2 / c_1 says nothing about the projections' own convergence (one
    case: c = 1194, 2.2e-3, then 8.6e-8, i.e. 4e-5 where the ratio promised 2e-6).  The last step
    is taken in either case; with centreline points the load at the returned q is then P from 1/P
    linear in the step (the same model as _axial_step; the error is second order in a step of
    < 10 % of a std), not a new evaluation.
    """
    theta_max = math.pi - 1e-6
    with_tip = obs.tip is not None
    th, n, at_bound = _clamp_q(float(q0[0]), float(q0[1]), n_max, theta_max)
    v = v0
    mu = 0.0
    best = None  # (cost, th, n, v, el, terms)
    converged = False
    it = 0
    prev_chi = math.inf
    d_th = d_n = 0.0
    th_new, n_new = th, n
    for it in range(1, max_iter + 1):  # noqa: B007 - the count of iterations done is returned after the loop
        el = elastica(th, n, v, with_tip)
        terms = _residuals(obs, (th, n), el, v)
        cost = terms.cost
        if best is not None and cost > best[0] * (1.0 + 1e-9) + 1e-20:
            # the step made things worse (beyond the round-off of chi^2): go back and damp harder
            mu = max(10.0 * mu, 1e-3)
            cost, th, n, v, el, terms = best
            prev_chi = math.inf
        else:
            best = (cost, th, n, v, el, terms)
            mu = 0.0 if mu < 1e-8 else 0.1 * mu
        h00, h11, h01 = float(terms.h[0, 0]), float(terms.h[1, 1]), float(terms.h[0, 1])
        d_th, d_n = _damped_step(terms.h, terms.g, mu)
        d_n = _axial_step(el.p, el.dp, n, d_th, d_n)
        th_new, n_new, at_bound = _clamp_q(th + d_th, n + d_n, n_max, theta_max)
        d_th, d_n = th_new - th, n_new - n
        chi_step = h00 * d_th * d_th + 2.0 * h01 * d_th * d_n + h11 * d_n * d_n
        small_chi = chi_step <= chi_tol or (mu == 0.0 and prev_chi < math.inf
                                            and chi_step * max(chi_step / prev_chi, _MIN_RATIO) <= chi_tol)
        small_x = abs(d_th) <= xtol * (1.0 + abs(th)) and abs(d_n) <= xtol * (1.0 + abs(n))
        if small_chi or small_x:
            converged = True
            break
        if mu > 1e12:
            break
        prev_chi = chi_step if mu == 0.0 else math.inf
        th, n = th_new, n_new
        if terms.v_new is not None:
            v = terms.v_new + terms.shift @ np.array([d_th, d_n])
            np.maximum(v, 0.0, out=v)
            np.minimum(v, 1.0, out=v)
    cost, th, n, v, el, terms = best
    p, dp = el.p, el.dp
    if converged and mu == 0.0 and (d_th != 0.0 or d_n != 0.0):
        # take the last (small) Gauss-Newton step too
        if obs.points is None:   # cheap without points: chi^2, misfit, H and the load at the returned q
            th, n = th_new, n_new
            el = elastica(th, n)
            terms = _residuals(obs, (th, n), el, None)
            cost, p, dp = terms.cost, el.p, el.dp
        else:                    # 1/p linear in the step (as _axial_step)
            inv_p = 1.0 / p - (float(dp[0]) * d_th + float(dp[1]) * d_n) / (p * p)
            if inv_p > 0.0:
                th, n = th_new, n_new
                dp = dp * (1.0 / (inv_p * p)) ** 2
                p = 1.0 / inv_p
    rms = math.sqrt(terms.sse / terms.count) if terms.count else 0.0
    return _Fit(q=np.array([th, n]), hessian=terms.h, v=v, p=p, dp=dp, chi2=cost, rms=rms, iterations=it,
                converged=converged, at_bound=bool(at_bound))


# ----------------------------------------------------------------------------------------------
# Force, its covariance and the direction priors
# ----------------------------------------------------------------------------------------------
def _force_and_gradients(q: np.ndarray, p: float, dp: np.ndarray, scale: float):
    """F = P(-n, 1), |F|, F_normal at the tip, with gradients with respect to (theta_L, n).

    scale = EI / L^2 turns the normalised load p into P [N].
    """
    theta, n = float(q[0]), float(q[1])
    big_p, p_t, p_n = p * scale, float(dp[0]) * scale, float(dp[1]) * scale
    force = np.array([-n * big_p, big_p])
    g_force = np.array([[-n * p_t, -n * p_n - big_p], [p_t, p_n]])
    eta = math.hypot(1.0, n)
    mag = big_p * eta
    g_mag = np.array([p_t * eta, p_n * eta + big_p * n / eta])
    sn, cs = math.sin(theta), math.cos(theta)
    k = n * sn + cs
    normal = big_p * k                                 # F . (-sin, cos)
    g_normal = np.array([p_t * k + big_p * (n * cs - sn), p_n * k + big_p * sn])
    return force, g_force, mag, g_mag, normal, g_normal


def _parse_prior(prior, mirrored: bool):
    """(phi_lo, phi_hi, density(phi), description) of a direction prior, or None for no prior.

    phi = atan2(1, -n) in (0, pi) is the angle of F = P(-n, 1) from the clamp tangent (P > 0); the
    density is with respect to phi.
    """
    interval = _prior_interval(prior, mirrored)
    if interval is None:
        return None
    lo_phi, hi_phi = interval
    if prior[0] == "n_interval":
        # uniform in n, n = -cot(phi): density dn/dphi = 1 / sin^2(phi)
        return (lo_phi, hi_phi, (lambda phi: 1.0 / np.sin(phi) ** 2),
                f"n uniform on [{float(prior[1]):g}, {float(prior[2]):g}]")
    return (lo_phi, hi_phi, (lambda phi: np.ones_like(phi)),
            f"load direction uniform within the friction cone (mu = {float(prior[2]):g}) about "
            f"{prior[1]!r}")


def _prior_interval(prior, mirrored: bool, empty_ok: bool = False):
    """(phi_lo, phi_hi) of a direction prior (_parse_prior's, validated the same way), or None for no prior.

    Without the density and the description (whose repr of the normal costs 70 us): ctr_force.hole_fit asks
    for it at every model evaluation.  empty_ok: None instead of the ValueError for a friction cone that holds
    no load bending the wire towards the observed side (a malformed prior still raises).
    """
    if prior is None:
        return None
    if not isinstance(prior, (tuple, list)) or not prior:
        raise ValueError("prior must be None, ('n_interval', n_min, n_max) or "
                         "('contact', surface_normal, friction_coefficient)")
    kind = prior[0]
    if kind == "n_interval":
        if len(prior) != 3:
            raise ValueError("prior ('n_interval', n_min, n_max) needs two bounds")
        lo, hi = float(prior[1]), float(prior[2])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"prior n_interval: need finite n_min < n_max, got {lo!r}, {hi!r}")
        if mirrored:  # the fit runs on the mirrored wire, where n' = -n
            lo, hi = -hi, -lo
        return math.atan2(1.0, -lo), math.atan2(1.0, -hi)
    if kind == "contact":
        if len(prior) != 3:
            raise ValueError("prior ('contact', surface_normal, friction_coefficient) needs both")
        normal = np.asarray(prior[1], float)
        mu = float(prior[2])
        if normal.shape != (2,) or not np.all(np.isfinite(normal)) or not np.any(normal):
            raise ValueError("prior contact: surface_normal must be a finite non-zero 2-vector "
                             "(clamp frame)")
        if not (math.isfinite(mu) and mu >= 0.0):
            raise ValueError(f"prior contact: friction_coefficient must be >= 0, got {mu!r}")
        nx, ny = float(normal[0]), float(normal[1])
        if mirrored:
            ny = -ny
        phi_s = math.atan2(ny, nx)
        half = math.atan(mu)
        lo_phi, hi_phi = max(phi_s - half, 1e-6), min(phi_s + half, math.pi - 1e-6)
        if lo_phi >= hi_phi:
            if empty_ok:
                return None
            raise ValueError("prior contact: the friction cone contains no load that bends the wire "
                             "towards the observed side (F_y would be <= 0)")
        return lo_phi, hi_phi
    raise ValueError(f"prior kind {kind!r} unknown; use 'n_interval' or 'contact'")


def _prior_magnitude(obs: _Observations, fit: _Fit, cov_q: np.ndarray, prior_spec, scale: float,
                     nodes: int) -> PriorMagnitude:
    """Posterior of |F| and F_normal under a prior on n (Laplace in theta_L, exact profile in n).

    p(theta_L, n | data) ~ exp(-chi^2/2) prior(n).  For each node n_j of the prior's support the
    profile over theta_L is taken from one Newton step in theta_L from the linear prediction
    theta_L(n_j) = theta^ + C_tn / C_nn (n_j - n^) (theta_L is well determined given n, so the
    profile is quadratic in it); the posterior given n_j is Gaussian in theta_L with variance
    1 / H_tt, mapped to |F| (and F_normal) linearly.  The posterior is the resulting Gaussian mixture,
    weighted by exp(-chi^2_j/2) prior(phi_j) sqrt(1/H_tt) dphi (nodes uniform in the load angle
    phi = atan2(1, -n); the node values are refined by cubic splines onto an 8x finer grid, then
    the trapezoid rule).
    """
    phi_lo, phi_hi, density, text = prior_spec
    theta_hat, n_hat = fit.q
    phi_lo = max(phi_lo, theta_hat + 1e-3)
    if phi_lo >= phi_hi:
        raise ValueError("prior: its load directions lie outside the model's domain for the "
                         f"fitted tip angle {theta_hat!r} rad (need atan2(1, -n) > theta_L)")
    phis = np.linspace(phi_lo, phi_hi, nodes)
    ns = -1.0 / np.tan(phis)
    slope = cov_q[0, 1] / cov_q[1, 1] if cov_q[1, 1] > 0 else 0.0
    chi2 = np.empty(nodes)
    mean_f, std_f = np.empty(nodes), np.empty(nodes)
    mean_fn, std_fn = np.empty(nodes), np.empty(nodes)
    var_t = np.empty(nodes)
    v = fit.v
    for j, n in enumerate(ns):
        theta = theta_hat + slope * (n - n_hat)
        theta = min(max(theta, 1e-7), math.atan2(1.0, -n) - 1e-6)
        q = np.array([theta, n])
        el = elastica(theta, n, v, obs.tip is not None)
        terms = _residuals(obs, q, el, v)
        htt = float(terms.h[0, 0])
        dtheta = -float(terms.g[0]) / htt
        chi2[j] = terms.cost + dtheta * float(terms.g[0])
        _, _, mag, g_mag, normal, g_normal = _force_and_gradients(q, el.p, el.dp, scale)
        var_t[j] = 1.0 / htt
        mean_f[j] = abs(mag + g_mag[0] * dtheta)
        std_f[j] = abs(g_mag[0]) * math.sqrt(var_t[j])
        mean_fn[j] = normal + g_normal[0] * dtheta
        std_fn[j] = abs(g_normal[0]) * math.sqrt(var_t[j])
    # The node values are smooth in phi: refine them by cubic splines onto a fine grid so that the
    # mixture is not a staircase of a few narrow Gaussians.
    fine = np.linspace(phi_lo, phi_hi, 8 * (nodes - 1) + 1)
    chi2, mean_f, std_f, mean_fn, std_fn, var_t = CubicSpline(
        phis, np.column_stack([chi2, mean_f, std_f, mean_fn, std_fn, var_t]))(fine).T
    phis = fine
    ns = -1.0 / np.tan(phis)
    log_w = -0.5 * (chi2 - chi2.min()) + np.log(density(phis)) + 0.5 * np.log(np.maximum(var_t, 1e-300))
    w = np.exp(log_w - log_w.max())
    w[0] *= 0.5
    w[-1] *= 0.5
    w /= w.sum()
    std_f, std_fn = np.abs(std_f), np.abs(std_fn)
    mag = _mixture_summary(w, mean_f, std_f)
    nrm = _mixture_summary(w, mean_fn, std_fn)
    n_mean = float(w @ ns)
    n_std = float(math.sqrt(w @ (ns - n_mean) ** 2))
    return PriorMagnitude(mean=mag[0], std=mag[1], median=mag[2], interval95=mag[3],
                          normal_mean=nrm[0], normal_std=nrm[1], normal_interval95=nrm[3],
                          n_mean=n_mean, n_std=n_std, description=text)


def _mixture_summary(w: np.ndarray, mu: np.ndarray, sd: np.ndarray) -> tuple:
    """Mean, std, median and (2.5 %, 97.5 %) quantiles of the Gaussian mixture sum_j w_j N(mu_j, sd_j^2).

    The quantiles solve CDF(x) = p by safeguarded Newton iteration (the mixture density is the
    derivative; a bisection step whenever Newton leaves the bracket), to |CDF - p| < 1e-10.
    """
    mean = float(w @ mu)
    std = float(math.sqrt(w @ (sd ** 2 + (mu - mean) ** 2)))
    sd = np.maximum(sd, 1e-12 * max(abs(mean), 1e-300))
    probs = np.array([0.025, 0.5, 0.975])
    lo = np.full(3, float(np.min(mu - 9 * sd)))
    hi = np.full(3, float(np.max(mu + 9 * sd)))
    x = np.clip(mean + std * np.array([-1.959963984540054, 0.0, 1.959963984540054]), lo, hi)
    inv_sd = 1.0 / sd
    wn = w * inv_sd * (1.0 / math.sqrt(2.0 * math.pi))
    for _ in range(100):
        z = (x[:, None] - mu[None, :]) * inv_sd[None, :]
        f = ndtr(z) @ w - probs
        if np.all(np.abs(f) < 1e-10):
            break
        dens = np.exp(-0.5 * z * z) @ wn
        below = f < 0.0
        lo = np.where(below, x, lo)
        hi = np.where(below, hi, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_new = x - f / dens
        bad = ~((x_new > lo) & (x_new < hi))
        x = np.where(bad, 0.5 * (lo + hi), x_new)
    return mean, std, float(x[1]), (float(x[0]), float(x[2]))


# ----------------------------------------------------------------------------------------------
# Public entry points
# ----------------------------------------------------------------------------------------------
_OPTIONS = {"prior", "initial", "n0", "max_iter", "xtol", "chi_tol", "n_max", "contact_sigma",
            "residual_p", "prior_nodes"}
_PRIOR_NODES = 17
_MAX_ITER = 40    # Gauss-Newton steps at most (option max_iter)
_CHI_TOL = 1e-4   # stop when the Gauss-Newton step changes chi^2 by less: < 1 % of a standard deviation
_MIN_RATIO = 1e-3  # the smallest contraction per step the stopping rule assumes (_gauss_newton)


def estimate_force(length, EI, tip_angle, tip=None, centerline=None, noise_std=None,
                   **options) -> ForceEstimate:
    """Tip force of the guide wire from its observed shape, by fitting the exact elastica.

    Inputs (clamp frame at A: x along the clamp tangent, y towards the bending side; SI units):
      length [m], EI [N m^2]: free wire length and bending stiffness (ValueError unless > 0).
      tip_angle [rad]: observed tip tangent angle theta_L relative to the clamp tangent.
      tip: observed tip B [m], shape (2,), or None.
      centerline: observed points [m], shape (N, 2), N >= 2, from A towards B, at UNKNOWN arc
        lengths (each point's arc length is a nuisance parameter, eliminated by projecting it onto
        the model curve), or None.
      noise_std: NoiseStd, dict with fields centerline / tip_angle / tip, or None (defaults).
    Options:
      prior = None | ("n_interval", n_min, n_max) | ("contact", surface_normal, friction_coefficient)
        -> .prior_magnitude: |F| under that prior on the load direction (seed 000 Sec. 5 assumes
        the interval; the contact prior is the friction cone about the surface normal, a unit
        2-vector in the clamp frame pointing from the surface towards the wire, uniform in angle).
      initial = a previous ForceEstimate or (theta_L, n) to warm-start; n0 = 1.0: cold-start n.
      max_iter = 40, xtol = 1e-12, chi_tol = 1e-4 (stop when the Gauss-Newton step changes chi^2 by
      less, i.e. moves the estimate by < 1 % of its standard deviation; noise-free checks want less),
      n_max = 100 (model bound on n), contact_sigma = 3 (no contact when |F_normal| < 3 std),
      residual_p = 1e-3 (residual too large when the chi^2 tail probability is below it),
      prior_nodes = 17 (profile evaluations for the prior; each costs one model evaluation).

    Method (differs from seed 000 Sec. 5, which scans n on the interpolated model and matches the
    tip alone): weighted least squares for (theta_L, n) of the exact elastica (Howell's closed form,
    seed 000 A2-A9, ctr_kinematics.elastica) over the residuals
      (theta_L - tip_angle) / std_angle,  (B_model - tip) / std_tip,  nu_i . (p_i - r(s_i)) / std_c
    (normal distance of each centreline point from the model curve at its projection s_i), solved by
    Levenberg-damped Gauss-Newton with analytic (forward-mode, exact-model) Jacobians, each step
    applied in (theta_L, F_x) where the model is nearly linear (_axial_step), the projections
    started from a noise-averaged polyline (_initial_v): two model evaluations in most cases.  This
    estimate is efficient: on the seed's range its errors in F_normal match the Cramer-Rao bound of
    the stated noise (test_sensing_noise.py), and its stated std is that bound.  P from eq.
    A9, F = P (-n, 1), |F| = |P| sqrt(1 + n^2).  Covariance of (theta_L, n) = (J^T W J)^-1 at the
    solution (the stated noise, not rescaled by the residual), propagated linearly to (Fx, Fy),
    |F| and F_normal = F . (-sin theta_L, cos theta_L).  The load component along the wire is
    nearly unobservable from the shape: its variance is correspondingly huge, and |F| is only
    meaningful under a prior on the direction (option prior).

    A wire bent towards -y (tip_angle < 0) is mirrored (y -> -y), fitted, and mirrored back: then
    P < 0, n changes sign with the mirror, and F = P (-n, 1) still holds.  Returns a ForceEstimate;
    .valid is False (with .reason) for non-finite observations, no contact (|F_normal| below
    contact_sigma standard deviations, e.g. a straight wire), a fit outside the model's domain or
    not converged, or a residual too large for the stated noise.  Wrong shapes or unknown options raise ValueError.
    """
    inp = _checked_inputs(length, EI, tip_angle, tip, centerline, noise_std, options)
    bad = _non_finite_reason(inp)
    if bad:
        return ForceEstimate.invalid(bad)
    obs, mirrored = _model_observations(inp)
    prior_spec = _parse_prior(options.get("prior"), mirrored)
    q0 = _start_q(obs, options, mirrored)
    fit = _gauss_newton(obs, q0, _initial_v(obs), inp.max_iter, float(options.get("xtol", 1e-12)),
                        float(options.get("chi_tol", _CHI_TOL)), float(options.get("n_max", 100.0)))
    est, cov_q = _estimate_from_fit(fit, obs.count - 2, inp.length, inp.EI, mirrored)
    _flag_unreliable(est, fit, options)
    if prior_spec is not None:
        est.prior_magnitude = _mirrored_prior(
            _prior_magnitude(obs, fit, cov_q, prior_spec, inp.EI / inp.length ** 2,
                             int(options.get("prior_nodes", _PRIOR_NODES))), mirrored)
    return est


@dataclass
class _Inputs:
    """estimate_force's inputs, checked: length [m], EI [N m^2] > 0, the observed tip angle theta_obs [rad], tip
    [m] (2,) or None, centerline [m] (N, 2) or None (clamp frame at A), the noise, the Gauss-Newton step cap."""

    length: float
    EI: float
    noise: NoiseStd
    theta_obs: float
    tip: Optional[np.ndarray]
    centerline: Optional[np.ndarray]
    max_iter: int


def _checked_inputs(length, EI, tip_angle, tip, centerline, noise_std, options) -> _Inputs:
    """estimate_force's inputs as arrays and floats, their shapes and the options checked: ValueError for a
    non-positive length or EI, an unknown option, a tip angle that is not a number, a wrong shape, neither tip
    nor centerline (the tip angle alone does not determine the load), max_iter < 1."""
    length = _positive(length, "length")
    EI = _positive(EI, "EI")
    unknown = set(options) - _OPTIONS
    if unknown:
        raise ValueError(f"estimate_force: unknown option(s) {sorted(unknown)}")
    noise = NoiseStd.coerce(noise_std)
    try:
        theta_obs = float(tip_angle)
    except (TypeError, ValueError):
        raise ValueError(f"tip_angle must be a real number [rad], got {tip_angle!r}") from None
    if tip is not None:
        tip = np.asarray(tip, dtype=float)
        if tip.shape != (2,):
            raise ValueError(f"tip must have shape (2,) [m], got {tip.shape}")
    if centerline is not None:
        centerline = np.asarray(centerline, dtype=float)
        if centerline.ndim != 2 or centerline.shape[1] != 2 or centerline.shape[0] < 2:
            raise ValueError(f"centerline must have shape (N, 2) with N >= 2 [m], got {centerline.shape}")
    if tip is None and centerline is None:
        raise ValueError("estimate_force needs the tip and/or the centerline (the tip angle alone "
                         "does not determine the load)")
    max_iter = int(options.get("max_iter", _MAX_ITER))
    if max_iter < 1:
        raise ValueError("max_iter must be >= 1")
    return _Inputs(length, EI, noise, theta_obs, tip, centerline, max_iter)


def _non_finite_reason(inp: _Inputs) -> Optional[str]:
    """Why the observations cannot be fitted (a non-finite value, |theta_L| >= pi outside the model's domain), or
    None."""
    theta_obs, tip, centerline = inp.theta_obs, inp.tip, inp.centerline
    if not math.isfinite(theta_obs):
        return "tip_angle is not finite"
    if abs(theta_obs) >= math.pi:
        return f"tip_angle {theta_obs!r} rad outside the model's domain (|theta_L| < pi)"
    # (a finite sum is the cheap test; only a non-finite one, which may also be an overflow, is looked into)
    if tip is not None and not math.isfinite(tip[0] + tip[1]) and not np.all(np.isfinite(tip)):
        return "tip is not finite"
    if (centerline is not None and not math.isfinite(float(centerline.sum()))
            and not np.all(np.isfinite(centerline))):
        return "centerline is not finite"
    return None


def _model_observations(inp: _Inputs) -> tuple:
    """(_Observations, mirrored): the observations in the fit's frame -- positions / L, a wire bent towards -y
    mirrored (y -> -y; decided from the tip angle, or the observed deflection when it is 0) -- with their
    weights 1 / std."""
    side = inp.theta_obs
    if side == 0.0:
        side = float(inp.tip[1]) if inp.tip is not None else float(np.mean(inp.centerline[:, 1]))
    mirrored = side < 0.0
    flip = np.array([1.0, -1.0]) if mirrored else np.ones(2)
    to_model = flip * (1.0 / inp.length)
    obs = _Observations(
        theta=abs(inp.theta_obs) if mirrored else inp.theta_obs,
        w_theta=1.0 / inp.noise.tip_angle,
        tip=None if inp.tip is None else inp.tip * to_model,
        w_tip=inp.length / inp.noise.tip,
        points=None if inp.centerline is None else inp.centerline * to_model,
        w_points=inp.length / inp.noise.centerline,
    )
    return obs, mirrored


def _start_q(obs: _Observations, options: dict, mirrored: bool) -> tuple:
    """The Gauss-Newton start (theta_L, n) in the fit's frame: option initial (a previous ForceEstimate, mirrored
    like this one, or (theta_L, n)), else (the observed angle, option n0 = 1); theta_L at least 1e-4 rad."""
    initial = options.get("initial")
    if isinstance(initial, ForceEstimate):
        q0 = (abs(initial.tip_angle), -initial.n if mirrored else initial.n)
    elif initial is not None:
        q0 = tuple(float(x) for x in initial)
        if len(q0) != 2:
            raise ValueError("initial must be a ForceEstimate or (theta_L, n)")
    else:
        q0 = (obs.theta, float(options.get("n0", 1.0)))
    if not all(math.isfinite(x) for x in q0):
        q0 = (obs.theta, float(options.get("n0", 1.0)))
    return (max(q0[0], 1e-4), q0[1])


def _estimate_from_fit(fit: _Fit, dof: int, length: float, EI: float, mirrored: bool) -> tuple:
    """(ForceEstimate, cov_q): the load and its covariance from the fit.  P from eq. A9 (p EI / L^2), F = P (-n, 1);
    cov_q = H^-1 of (theta_L, n) (the stated noise, not rescaled by the residual), propagated linearly to (Fx,
    Fy) and F_normal.  A mirrored fit is mirrored back: y -> -y maps F = P(-n, 1) to P'(-n', 1) with P' = -P,
    n' = -n (theta_L' = -theta_L); the covariance of (theta_L, n) is unchanged (both flip sign)."""
    scale = EI / length ** 2
    h = fit.hessian
    det = float(h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0])
    if det > 0.0 and math.isfinite(det):
        cov_q = np.array([[h[1, 1], -h[0, 1]], [-h[1, 0], h[0, 0]]]) * (1.0 / det)
    else:
        cov_q = np.linalg.pinv(h)
    force, g_force, mag, g_mag, normal, g_normal = _force_and_gradients(fit.q, fit.p, fit.dp, scale)
    cov_f = g_force @ cov_q @ g_force.T
    normal_std = float(math.sqrt(max(float(g_normal @ cov_q @ g_normal), 0.0)))
    big_p = fit.p * scale
    n_out = float(fit.q[1])
    theta_out = float(fit.q[0])
    if mirrored:
        flip = np.array([1.0, -1.0])
        force = force * flip
        cov_f = cov_f * np.outer(flip, flip)
        big_p, normal, n_out, theta_out = -big_p, -normal, -n_out, -theta_out
    est = ForceEstimate(
        n=n_out, P=float(big_p), magnitude=float(mag), force=force, covariance=cov_f,
        residual=fit.rms * length, valid=True, reason="",
        tip_angle=theta_out, normal_force=float(normal),
        normal_force_std=normal_std, n_std=float(math.sqrt(max(cov_q[1, 1], 0.0))),
        parameter_covariance=cov_q, chi2=fit.chi2, dof=dof, iterations=fit.iterations)
    return est, cov_q


def _flag_unreliable(est: ForceEstimate, fit: _Fit, options: dict) -> None:
    """Set est's at_bound / no_contact / residual_too_large and, when any reason holds (or the fit did not
    converge), valid = False with the reasons: no contact when |F_normal| < contact_sigma std, the residual too
    large when the chi^2 tail probability is below residual_p."""
    reasons = []
    normal, normal_std, dof = est.normal_force, est.normal_force_std, est.dof
    if not fit.converged:
        reasons.append(f"fit did not converge in {fit.iterations} iterations")
    est.at_bound = bool(fit.at_bound)
    if fit.at_bound:
        reasons.append(f"n = {fit.q[1]:.4g} at the bound of the model's domain")
    est.no_contact = abs(normal) < float(options.get("contact_sigma", 3.0)) * normal_std
    if est.no_contact:
        reasons.append(f"no contact: normal force {normal:.3g} N is within "
                       f"{options.get('contact_sigma', 3.0)} std ({normal_std:.3g} N) of zero")
    if dof > 0:
        p_value = float(chdtrc(dof, fit.chi2))   # chi^2 tail probability
        est.residual_too_large = p_value < float(options.get("residual_p", 1e-3))
        if est.residual_too_large:
            reasons.append(f"residual too large: chi^2 = {fit.chi2:.4g} for {dof} dof "
                           f"(RMS {est.residual:.3g} m)")
    if reasons:
        est.valid = False
        est.reason = "; ".join(reasons)


def _mirrored_prior(pm: PriorMagnitude, mirrored: bool) -> PriorMagnitude:
    """The prior's magnitude of a mirrored fit, mirrored back (n and F_normal change sign)."""
    if not mirrored:
        return pm
    lo, hi = pm.normal_interval95
    return dataclasses.replace(pm, n_mean=-pm.n_mean, normal_mean=-pm.normal_mean, normal_interval95=(-hi, -lo))

@dataclass
class FreeClampResult:
    """estimate_force_free_clamp's answer: the estimate in the CORRECTED clamp frame (x along the fitted clamp
    tangent, which is the nominal one turned by delta), delta [rad] (positive: the true clamp tangent is
    counter-clockwise of the observed exit angle), its posterior std delta_std [rad], and normal_force_var_delta
    [N^2], the variance the uncertain delta adds to the normal force (delta method)."""

    estimate: ForceEstimate
    delta: float
    delta_std: float
    normal_force_var_delta: float


def _grid_then_brent(objective, lo: float, hi: float, n_grid: int, xatol: float) -> float:
    """The minimiser of a 1-D objective on [lo, hi] that may have several minima: the best of n_grid evenly spaced
    points, then scipy's bounded Brent inside the two cells about it (to xatol); the grid point if Brent does not
    do better.  The searches of estimate_force_free_clamp and estimate_force_through_hole."""
    grid = np.linspace(lo, hi, n_grid)
    k = int(np.argmin([objective(float(g)) for g in grid]))
    a, b = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, len(grid) - 1)])
    found = minimize_scalar(objective, bounds=(a, b), method="bounded", options={"xatol": xatol})
    return float(found.x) if objective(float(found.x)) <= objective(float(grid[k])) else float(grid[k])


def _shape_search_options(options: dict) -> dict:
    """estimate_force options for the fits inside a search: no prior, not warm-started from the caller's
    estimate, and at most 10 Gauss-Newton steps (a straight wire's fit walks n to its bound for all 40 of the
    default: 125 ms a search instead of 30)."""
    shape = {k: v for k, v in options.items() if k not in ("prior", "prior_nodes", "initial")}
    shape["max_iter"] = min(int(options.get("max_iter", _MAX_ITER)), 10)
    return shape


class _SearchFits:
    """The shape fits of a 1-D search (estimate_force_free_clamp's clamp turn, estimate_force_through_hole's
    inserted length), one per parameter value, kept; each is warm-started from the fit of the nearest value done
    so far (a few Gauss-Newton steps instead of a cold start), with _shape_search_options.
    ``get(x, fit)``: fit(options) -> ForceEstimate, or None where there is nothing to fit."""

    def __init__(self, options: dict):
        self.options = _shape_search_options(options)
        self.done: dict = {}

    def get(self, x: float, fit):
        if x not in self.done:
            near = min(self.done, key=lambda e: abs(e - x)) if self.done else None
            warm = self.done[near] if near is not None else None
            use = warm is not None and math.isfinite(warm.n)
            self.done[x] = fit({**self.options, "initial": warm} if use else self.options)
        return self.done[x]


def estimate_force_free_clamp(length, EI, tip_angle, tip=None, centerline=None, noise_std=None,
                              exit_angle_std: float = math.radians(1.0),
                              max_clamp_error: float = math.radians(3.0), **options) -> FreeClampResult:
    """estimate_force with the clamp tangent itself uncertain (not in seed 000, which takes the tube's
    tangent as exact).

    The clamp frame comes from vision's exit angle theta_L1, which is an observation with its own error (up to
    about 2 deg against the simulator's truth, largest when the wire is nearly straight; docs/limitations.md);
    estimate_force takes it as exact, so a wire that leaves A at another angle than the one reported
    looks kinked at A and its shape has no tip-load explanation ("residual too large").  Here the clamp is
    turned by delta [rad]: in the turned frame the inputs are theta_L - delta, R(-delta) tip, R(-delta)
    centerline (all as estimate_force's, clamp frame at A, SI units), and delta minimises
    chi^2_shape(delta) + (delta / exit_angle_std)^2 over |delta| <= max_clamp_error [rad] (a 1 deg grid, then
    scipy's bounded Brent in its best cell to 0.01 deg; chi^2_shape of the shape-only fit, no prior, warm-started,
    at most 10 Gauss-Newton steps: about 15 fits, a few tens of ms a frame).
    The final estimate is estimate_force at that delta with every option (the prior too; a "contact" prior's
    normal, given in the nominal frame, is turned with the frame; a callable prior(delta) gives the prior for
    the turned frame, e.g. one that depends on the relative tip angle), so its force, covariance and prior magnitude
    are in the turned clamp frame and CONDITIONAL on delta.  delta's own uncertainty is returned apart: its
    posterior std from the objective's curvature, and the variance it adds to the normal force,
    (d F_normal / d delta)^2 var(delta), from two more shape fits (the caller adds it to the published
    uncertainty).  ctr_force/test/test_free_clamp.py checks the std on noisy synthetic wires with a 1.5 deg clamp
    error: the truth lies within 3 of them in at least 80 % of the runs (the linearisation understates the spread
    a little).
    """
    sigma = _positive(exit_angle_std, "exit_angle_std")
    bound = _positive(max_clamp_error, "max_clamp_error")
    theta = float(tip_angle)
    tip = None if tip is None else np.asarray(tip, dtype=float)
    centerline = None if centerline is None else np.asarray(centerline, dtype=float)

    def back(d):
        """R(-d): a vector of the nominal clamp frame in the frame turned by d."""
        c, s = math.cos(d), math.sin(d)
        return np.array([[c, s], [-s, c]])

    def turned(d):
        r = back(d)
        return theta - d, None if tip is None else r @ tip, None if centerline is None else centerline @ r.T

    fits = _SearchFits(options)

    def shape_fit(d):
        th, tp, cl = turned(d)
        return fits.get(d, lambda opts: estimate_force(length, EI, th, tip=tp, centerline=cl, noise_std=noise_std,
                                                       **opts))

    def objective(d):
        chi2 = shape_fit(d).chi2
        return (chi2 if math.isfinite(chi2) else 1e12) + (d / sigma) ** 2

    # chi^2_shape(delta) can have more than one minimum (a wrong clamp is partly absorbed by another load): a
    # grid of 1 deg steps first, then Brent inside the best cell (to 0.01 deg)
    d = _grid_then_brent(objective, -bound, bound, 2 * max(int(math.ceil(bound / math.radians(1.0))), 1) + 1,
                         math.radians(0.01))
    th, tp, cl = turned(d)
    final = dict(options)
    prior = options.get("prior")
    if callable(prior):                      # the caller's prior for the turned clamp frame
        final["prior"] = prior(d)
    elif isinstance(prior, (tuple, list)) and prior and prior[0] == "contact" and len(prior) == 3:
        # the cone's normal, given in the nominal frame, into the turned one
        final["prior"] = ("contact", back(d) @ np.asarray(prior[1], dtype=float), prior[2])
    est = estimate_force(length, EI, th, tip=tp, centerline=cl, noise_std=noise_std, **final)
    h = min(0.1 * sigma, 0.5 * bound)
    f0, fp, fm = objective(d), objective(d + h), objective(d - h)
    curvature = (fp - 2.0 * f0 + fm) / h ** 2       # d^2 (chi^2) / d delta^2 = 2 / var(delta)
    var_d = 2.0 / curvature if curvature > 0 and math.isfinite(curvature) else sigma ** 2
    slope = (shape_fit(d + h).normal_force - shape_fit(d - h).normal_force) / (2.0 * h)
    extra = var_d * slope ** 2 if math.isfinite(slope) else math.inf
    return FreeClampResult(estimate=est, delta=d, delta_std=math.sqrt(var_d), normal_force_var_delta=extra)


@dataclass
class HoleResult:
    """estimate_force_through_hole's answer: the estimate of the load at the hole H for the cantilever A..H (clamp
    frame at A, as estimate_force's), the loaded length s_H [m], the inserted length l_in = length - s_H [m] beyond
    H, and chi2 [-], the objective at the solution (the cantilever's shape chi^2 plus the straight part's);
    inserted_length_std [m], l_in's posterior std from the objective's curvature, and normal_force_var_length
    [N^2], the variance its uncertainty adds to the normal force (delta method, as estimate_force_free_clamp's)."""

    estimate: ForceEstimate
    loaded_length: float
    inserted_length: float
    chi2: float
    inserted_length_std: float
    normal_force_var_length: float


def estimate_force_through_hole(length, EI, tip_angle, tip, centerline, noise_std=None,
                                min_loaded_fraction: float = 0.3, inserted_hint: float | None = None,
                                hint_halfwidth: float = 0.15e-3, **options) -> HoleResult:
    """The load of a wire whose tip has gone through a hole H in the tissue (not in seed 000, whose force sensing
    is for a wire loaded at its tip): between the clamp A and H the exact tip-loaded cantilever of length s_H, its
    load F applied at H; beyond H the inserted part, straight along the vessel, of length l_in = length - s_H; the
    wire may kink at H (the channel turns it; ctr_sim.world, "Inside the vessel", is that model).

    Inputs as estimate_force's (clamp frame at A, SI units), except: tip_angle [rad] is the observed tangent at the
    wire's end B, i.e. the straight part's direction u; tip B [m] and centerline (N, 2) from A towards B [m] are
    required.  For a trial l_in, H = B - l_in u; the centreline points before H (along u) are the cantilever's,
    those beyond it lie on the line through B along u.  The objective is the cantilever fit's chi^2 (estimate_force
    for length - l_in with tip H and no information on the angle at H, whose std is set to 1 rad: the kink leaves
    it unobserved) plus the straight part's, the sum of (normal distance from the line / centreline std)^2, plus,
    with a callable contact ``prior``, the load direction's distance from the cone's axis (direction_chi2 in the
    code: the hole's load lies in its friction cone about the wire's normal at H).  Without that term the shape alone
    leaves H free to slide along the straight part: a cantilever ending beyond H, loaded along the straight part's line
    (which gives that part no moment), explains the same points, and the search then finds l_in too short and |F| too
    small; with the term l_in comes close to the truth and |F| is no longer biased low (bench/bench_force_rendered.py's
    "search" row).  l_in in [0, (1 - min_loaded_fraction) length] minimises it (a grid of 12, then bounded Brent to 1
    um, on warm-started fits of at most 10 Gauss-Newton steps).  The final estimate is estimate_force at that l_in with
    every option; a callable ``prior(theta_h)`` is given the relative angle of the cantilever's end (read from the last
    centreline chord before H: the hole's load is about the wire's own normal there).  Its covariance is conditional on
    l_in; l_in's own uncertainty is returned apart (its std from the objective's curvature, the variance it adds to the
    normal force from four more shape fits), for the caller to add.  On noisy synthetic wires
    (ctr_force/test/test_through_hole.py: 0.3-0.8 mm inserted, 8 deg kink) l_in comes within tens of um, at a few tens
    of ms a search.  ``inserted_hint`` [m] (a wire tracked from frame to frame: the last l_in plus the feed since)
    narrows the search to +-``hint_halfwidth`` [m] about it, falling back to the whole range when the minimum lands on
    the window's edge (about half the fits).
    """
    length = _positive(length, "length")
    _positive(EI, "EI")
    frac = float(min_loaded_fraction)
    if not 0.0 < frac <= 1.0:
        raise ValueError(f"min_loaded_fraction must be in (0, 1], got {min_loaded_fraction!r}")
    if tip is None or centerline is None:
        raise ValueError("estimate_force_through_hole needs the tip and the centerline")
    tip = np.asarray(tip, dtype=float)
    cl = np.asarray(centerline, dtype=float)
    if tip.shape != (2,) or cl.ndim != 2 or cl.shape[1] != 2 or cl.shape[0] < 4:
        raise ValueError(f"tip must have shape (2,) and centerline (N >= 4, 2) [m], got {tip.shape}, {cl.shape}")
    theta = float(tip_angle)
    if not (math.isfinite(theta) and np.all(np.isfinite(tip)) and np.all(np.isfinite(cl))):
        raise ValueError("estimate_force_through_hole: non-finite observation")
    search = _HoleSearch(length, EI, theta, tip, cl, NoiseStd.coerce(noise_std), options)
    l_max = (1.0 - frac) * length
    l_best = _search_inserted(search.objective, l_max, inserted_hint, hint_halfwidth)
    h, body, th_h, chi2_tail = search.split(l_best)
    final = dict(options)
    if callable(options.get("prior")):
        final["prior"] = options["prior"](th_h)
    est = estimate_force(length - l_best, EI, th_h, tip=h, centerline=body, noise_std=search.hole_noise, **final)
    var_l, extra = _inserted_uncertainty(search, l_best, (1.0 - frac) * length)
    return HoleResult(estimate=est, loaded_length=length - l_best, inserted_length=l_best,
                      chi2=float(est.chi2 + chi2_tail), inserted_length_std=math.sqrt(var_l),
                      normal_force_var_length=extra)


class _HoleSearch:
    """estimate_force_through_hole's objective over the inserted length l_in [m]: the wire (clamp frame at A, SI
    units) split at H = B - l_in u into the cantilever A..H and the straight part beyond H along u (the observed
    tangent at B), the cantilever's warm-started shape fits kept (_SearchFits)."""

    def __init__(self, length: float, EI: float, theta: float, tip: np.ndarray, cl: np.ndarray, noise: NoiseStd,
                 options: dict):
        self.length, self.EI, self.tip, self.cl = length, EI, tip, cl
        # the angle at H is unobserved (the kink leaves it free): its std 1 rad
        self.hole_noise = NoiseStd(centerline=noise.centerline, tip_angle=1.0, tip=noise.tip)
        self.u = np.array([math.cos(theta), math.sin(theta)])
        nrm = np.array([-self.u[1], self.u[0]])
        self.tail_d = (cl - tip) @ nrm / noise.centerline   # each point's normal distance from the straight line
        self.fits = _SearchFits(options)
        self.prior = options.get("prior")

    def split(self, l_in):
        """(H, the centreline points before H, the relative angle of the cantilever's end from the last chord
        before H, the straight part's chi^2)."""
        tip, cl, u = self.tip, self.cl, self.u
        h = tip - l_in * u
        before = (cl - h) @ u < 0.0
        body = cl[before]
        k = max(len(body) - 4, 0)
        chord = body[-1] - body[k] if len(body) >= 2 else u
        return h, body, math.atan2(chord[1], chord[0]), float(np.sum(self.tail_d[~before] ** 2))

    def fit(self, l_in):
        """(the cantilever's shape fit for l_in, or None with fewer than 2 points before H; the straight part's
        chi^2)"""
        h, body, th_h, chi2_tail = self.split(l_in)
        est = self.fits.get(l_in, lambda opts: None if len(body) < 2 else estimate_force(
            self.length - l_in, self.EI, th_h, tip=h, centerline=body, noise_std=self.hole_noise, **opts))
        return est, chi2_tail

    def direction_chi2(self, est) -> float:
        """The prior's load direction as one more term of the search (0 without a callable prior, or where it
        holds no load for this fit): (n - n_c)^2 / (n_std^2 + s^2) in the frame _parse_prior reads it in (mirrored
        for a wire bent towards -y, P < 0, where n changes sign), n_c the middle of its direction interval
        [phi_lo, phi_hi] as Howell's n (phi = atan2(1, -n): n_c = -cot phi_c; the friction cone's axis), s its
        spread taken as uniform in angle, (phi_hi - phi_lo) / sqrt(12) rad times dn/dphi = 1 + n_c^2, and n_std
        the fit's own: the chi^2 the fit with its load held in the prior would add, to first order."""
        prior = self.prior
        if not callable(prior) or not (math.isfinite(est.n) and math.isfinite(est.P) and math.isfinite(est.tip_angle)):
            return 0.0
        mirrored = est.P < 0.0
        try:
            spec = _parse_prior(prior(est.tip_angle), mirrored)
        except ValueError:
            return 0.0
        if spec is None:
            return 0.0
        phi_lo, phi_hi = spec[0], spec[1]
        n_c = -1.0 / math.tan(0.5 * (phi_lo + phi_hi))
        spread = (phi_hi - phi_lo) / math.sqrt(12.0) * (1.0 + n_c * n_c)
        n_std = est.n_std if math.isfinite(est.n_std) else 0.0
        n = -est.n if mirrored else est.n
        return (n - n_c) ** 2 / max(n_std * n_std + spread * spread, 1e-12)

    def objective(self, l_in):
        """The cantilever's shape chi^2 + the straight part's + direction_chi2 (1e12 where there is no fit)."""
        est, chi2_tail = self.fit(l_in)
        if est is None or not math.isfinite(est.chi2):
            return 1e12
        return est.chi2 + chi2_tail + self.direction_chi2(est)


def _search_inserted(objective, l_max: float, inserted_hint, hint_halfwidth: float) -> float:
    """The l_in [m] in [0, l_max] that minimises the objective: a grid of 12, then bounded Brent to 1 um.  A
    tracked wire (``inserted_hint``): +-hint_halfwidth about the hint (3 points, then Brent), the whole range only
    if the minimum lies on the window's edge (the hint was wrong)."""
    if inserted_hint is not None and math.isfinite(inserted_hint):
        lo, hi = max(0.0, inserted_hint - hint_halfwidth), min(l_max, inserted_hint + hint_halfwidth)
        if hi > lo:
            l_try = _grid_then_brent(objective, lo, hi, 3, 1e-6)
            edge = 0.1 * (hi - lo)
            if (l_try - lo > edge or lo == 0.0) and (hi - l_try > edge or hi == l_max):
                return l_try
    return _grid_then_brent(objective, 0.0, l_max, 12, 1e-6)


def _inserted_uncertainty(search: _HoleSearch, l_best: float, l_max: float) -> tuple:
    """(var_l [m^2], the variance [N^2] it adds to the normal force): l_in's uncertainty (delta method).  The
    objective steps as points pass from the cantilever to the straight part, so its curvature comes from a
    parabola through it at l_in +- 1.5 and 3 x the step (not from a 3-point difference), and the normal force's
    slope from a line through the same fits; at a bound of the search or a flat objective the step is the std."""
    step = min(20e-6, 0.05 * search.length)
    ls = np.clip(l_best + step * np.array([-3.0, -1.5, 0.0, 1.5, 3.0]), 0.0, l_max)
    ls = np.unique(ls)
    var_l, slope = step ** 2, math.nan
    if len(ls) >= 3:
        curvature = 2.0 * np.polyfit(ls - l_best, [search.objective(float(x)) for x in ls], 2)[0]
        if curvature > 0.0 and math.isfinite(curvature):
            var_l = max(2.0 / curvature, step ** 2)
        fn = [search.fit(float(x))[0] for x in ls]
        if all(e is not None and math.isfinite(e.normal_force) for e in fn):
            slope = float(np.polyfit(ls - l_best, [e.normal_force for e in fn], 1)[0])
    extra = var_l * slope ** 2 if math.isfinite(slope) else math.inf
    return var_l, extra


def observation_to_clamp_frame(exit, exit_angle, tip_angle, tip=None, centerline=None,
                               duplicate_tol: float = 1e-9) -> tuple:
    """Vision's observation (frame O, docs/architecture.md GuideWireObservation) -> estimate_force's inputs.

    exit A [m] (2,), exit_angle theta_L1 [rad] (the wire's tangent where it leaves the tube),
    tip_angle theta_L2 [rad] (absolute, frame O), tip B [m] (2,) or None, centerline [m] (N, 2) from
    A to B or None.  The clamp frame sits at A with x along the exit tangent: p_A = R(-theta_L1)
    (p_O - A); the relative tip angle is theta_L = theta_L2 - theta_L1 (wrapped to (-pi, pi]).
    When the centreline's last point is the tip itself (within duplicate_tol [m]) it is dropped from
    the centreline, so that the same observation is not counted twice (once with the tip's std, once
    with the centreline's).  Returns (theta_L [rad], tip_A (2,) or None, centerline_A (M, 2) or
    None; None when fewer than 2 points remain).  ValueError for wrong shapes or non-finite values.
    """
    exit = np.asarray(exit, float)
    if exit.shape != (2,) or not np.all(np.isfinite(exit)):
        raise ValueError(f"exit must be a finite (2,) point [m], got {exit!r}")
    th1, th2 = float(exit_angle), float(tip_angle)
    if not (math.isfinite(th1) and math.isfinite(th2)):
        raise ValueError("exit_angle and tip_angle must be finite [rad]")
    c, s = math.cos(th1), math.sin(th1)
    back = np.array([[c, s], [-s, c]])          # R(-theta_L1)
    tip_a = cl_a = None
    if tip is not None:
        tip = np.asarray(tip, float)
        if tip.shape != (2,) or not np.all(np.isfinite(tip)):
            raise ValueError(f"tip must be a finite (2,) point [m], got {tip!r}")
        tip_a = back @ (tip - exit)
    if centerline is not None:
        cl = np.asarray(centerline, float)
        if cl.ndim != 2 or cl.shape[1] != 2 or not np.all(np.isfinite(cl)):
            raise ValueError(f"centerline must be a finite (N, 2) array [m], got shape {cl.shape}")
        if tip is not None and len(cl) and np.hypot(*(cl[-1] - tip)) <= duplicate_tol:
            cl = cl[:-1]
        cl_a = (cl - exit) @ back.T if len(cl) >= 2 else None
    theta_l = math.remainder(th2 - th1, 2.0 * math.pi)
    return theta_l, tip_a, cl_a


def seed_scan_estimate(length, EI, tip_angle, tip, n_range, n_samples=101,
                       tip_angle_range=(0.0, math.pi / 6), model=None) -> ForceEstimate:
    """The force-sensing algorithm of seed 000 Sec. 5 / Fig. 11, faithfully, as the baseline.

    On the seed's interpolation model (ctr_kinematics.interpolation.InterpolatedCantilever over
    tip_angle_range [rad] x n_range, seed Sec. 3.3 eqs. 8-11; default [0, 30 deg] as in Sec. 5), scan
    n over n_samples equally spaced values of n_range = (n_min, n_max) at the observed tip_angle
    [rad], integrate each interpolated shape to its end point (eqs. 5-6), keep the n whose end point
    is nearest to the observed tip [m] (clamp frame, shape (2,)), and take P from the exact statics
    eq. A9 (ctr_kinematics.beam.solve_cantilever) at (tip_angle, n).  model: a prebuilt
    InterpolatedCantilever to reuse (it must cover the ranges).  A tip angle outside the model's
    tip_angle_range gives an invalid estimate (the seed's model does not extrapolate).

    Returns a ForceEstimate (covariance NaN: the seed states no uncertainty; residual = distance
    between the chosen model tip and the observed tip [m]; valid False with a reason when the best n
    lies on the edge of the scanned interval, i.e. the observation is not explained inside it).
    """
    from ctr_kinematics import beam
    from ctr_kinematics.interpolation import InterpolatedCantilever

    length = _positive(length, "length")
    EI = _positive(EI, "EI")
    tip = np.asarray(tip, dtype=float)
    if tip.shape != (2,):
        raise ValueError(f"tip must have shape (2,) [m], got {tip.shape}")
    lo, hi = (float(x) for x in n_range)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"n_range must be finite with n_min < n_max, got {n_range!r}")
    n_samples = int(n_samples)
    if n_samples < 2:
        raise ValueError("n_samples must be >= 2")
    theta = float(tip_angle)
    if not (math.isfinite(theta) and np.all(np.isfinite(tip))):
        return ForceEstimate.invalid("tip_angle or tip is not finite")
    if model is None:
        model = InterpolatedCantilever(tuple(tip_angle_range), (lo, hi))
    ns = np.linspace(lo, hi, n_samples)
    lo_t, hi_t = model.tip_angle_range
    if not (lo_t <= theta <= hi_t):
        return ForceEstimate.invalid(f"tip_angle {theta!r} rad outside the interpolation model's "
                                     f"tip_angle_range [{lo_t!r}, {hi_t!r}]")
    dist = np.array([np.hypot(*(np.asarray(model.tip(theta, n, length), float) - tip)) for n in ns])
    j = int(np.argmin(dist))
    n_best = float(ns[j])
    cant = beam.solve_cantilever(length, EI, theta, n_best)
    big_p = float(cant.P)
    normal = big_p * (n_best * math.sin(theta) + math.cos(theta))
    est = ForceEstimate(n=n_best, P=big_p, magnitude=float(cant.magnitude),
                        force=big_p * np.array([-n_best, 1.0]), covariance=np.full((2, 2), np.nan),
                        residual=float(dist[j]), valid=True, tip_angle=theta, normal_force=normal)
    if j in (0, n_samples - 1):
        est.valid = False
        est.reason = f"best n = {n_best:.4g} on the edge of the scanned interval [{lo:g}, {hi:g}]"
    return est
