"""The load at the hole of a wire through the tissue, as ONE Gauss-Newton fit with the hole's position a parameter.

Not in seed 000: its Sec. 5 senses the force of a wire loaded at its tip (the elastica of its Appendix, eqs.
A2-A9, cited as in ctr_force.sensing).  Here the wire's tip has gone through a hole H in the tissue (ctr_sim.world,
"Inside the vessel"): between the clamp A and H the exact tip-loaded cantilever of length s_H (Howell's closed
form, seed 000 eqs. A2-A9, ctr_kinematics.elastica: parameters theta_h, the relative angle of its end, and n),
its load applied at H; beyond H the inserted part, straight, of length l_in = length - s_H, from H to the wire's
end B; the wire may kink at H (the channel turns it).  ctr_force.sensing.estimate_force_through_hole finds l_in by
a 1-D search over cantilever fits (a grid of 12, then Brent; 9-13 ms a frame in bench/bench_force.py, 18-35 ms in
the demo); estimate_force_in_vessel fits (theta_h, n, l_in, beta), beta the straight part's direction, at once:
3-4 model evaluations (0.6-0.7 ms) warm-started from the previous frame, about 10 (1.8 ms) cold.  The fit reuses
ctr_kinematics' elastica, ctr_force.sensing's projection of the centreline points (_point_rows) and its priors.

This module is pure numpy/scipy (no rclpy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.special import chdtrc

from ctr_kinematics.elastica import KAPPA_COL, Elastica, elastica
from ctr_force.sensing import (
    ForceEstimate,
    HoleResult,
    NoiseStd,
    PriorMagnitude,
    _axial_step,
    _clamp_q,
    _initial_v,
    _Observations,
    _prior_interval,
    _point_rows,
    _positive,
)

__all__ = ["HoleFit", "estimate_force_in_vessel"]

_OPTIONS = {"n0", "max_iter", "chi_tol", "n_max", "contact_sigma", "residual_p", "inserted_prior"}
_MAX_ITER = 30
_CHI_TOL = 1e-4          # stop when the step changes chi^2 by less (< 1 % of a standard deviation)
_SQRT12 = math.sqrt(12.0)
_Z95 = 1.959963984540054


@dataclass
class HoleFit(HoleResult):
    """estimate_force_in_vessel's answer: a HoleResult (estimate, loaded_length [m], inserted_length [m], chi2,
    inserted_length_std [m], normal_force_var_length [N^2], with HoleResult's meaning: the estimate and its
    covariance CONDITIONAL on l_in, l_in's own share of the normal force's variance apart) and

    straight_angle [rad], straight_angle_std [rad]: the fitted direction beta of the inserted part (clamp frame);
    parameter_covariance: 4x4 of (theta_h [rad], n, l_in [m], beta [rad]), the inverse Gauss-Newton normal
      matrix at the solution (the marginal one: every parameter's uncertainty included);
    force_covariance [N^2]: 2x2 of (Fx, Fy) from it (the marginal one, l_in's uncertainty included);
    normal_force_std_total [N]: the normal force's std with l_in's uncertainty (sqrt(std^2 + var_length));
    prior_chi2: the direction prior's term at the solution (0 without one; not in chi2);
    prior_active: whether the direction term was in the final fit (a prior that holds no load for it drops out);
    points_inserted: how many centreline points the fit assigned to the straight part;
    inserted_at_bound: l_in ended on a bound of [0, (1 - min_loaded_fraction) length];
    iterations: model evaluations; converged: the stopping rule held (else the estimate is invalid).
    """

    straight_angle: float = math.nan
    straight_angle_std: float = math.nan
    parameter_covariance: np.ndarray = field(default_factory=lambda: np.full((4, 4), np.nan))
    force_covariance: np.ndarray = field(default_factory=lambda: np.full((2, 2), np.nan))
    normal_force_std_total: float = math.nan
    prior_chi2: float = 0.0
    prior_active: bool = False
    points_inserted: int = 0
    inserted_at_bound: bool = False
    iterations: int = 0
    converged: bool = False


@dataclass
class _Eval:
    """One evaluation of the model at x = (theta_h, n, lambda = l_in / length, beta): chi^2 (data and prior),
    the normal equations, and what the next step needs."""

    x: np.ndarray
    cost: float              # chi^2 incl. the prior's term
    prior_cost: float
    h: np.ndarray            # J^T J (4x4)
    g: np.ndarray            # J^T e (4,)
    v: np.ndarray            # the curve parameters each point was evaluated at
    v_next: np.ndarray       # the points' projections (Newton-updated), to which shift @ dx is added for the next
    shift: np.ndarray        # (N, 4) d v / d x that keeps the projections in place (rows of straight points 0)
    cant: np.ndarray         # (N,) bool: the point is on the cantilever
    el: Elastica
    sse: float               # sum of the squared positional misfits (/ length^2)
    count: int               # how many positional misfits (the points' and the tip's two)
    prior_on: bool
    n_data: int              # how many data residuals (the positional misfits and the tip angle)


class _Problem:
    """The observations in the (mirrored if need be) clamp frame, normalised by the wire's length, their weights,
    and the direction prior as a function of theta_h.  evaluate(x, v) -> _Eval."""

    def __init__(self, pts, tip, theta_obs, noise: NoiseStd, length, prior, mirrored, n_max, lam_max):
        self.pts = pts                                  # (N, 2) / length
        self.pz = np.ascontiguousarray(pts).view(np.complex128)[:, 0]
        self.tip = tip
        self.theta_obs = theta_obs
        self.w_c = length / noise.centerline
        self.w_t = length / noise.tip
        self.w_a = 1.0 / noise.tip_angle
        self.prior = prior
        self.mirrored = mirrored
        self.n_max = n_max
        self.lam_max = lam_max
        self.theta_max = min(math.pi - 1e-6, math.atan2(1.0, -n_max) - 2e-6)
        self.rows = np.empty((5, len(pts) + 5))
        self.lam_prior = None                           # (mean, std) of l_in / length: inserted_prior
        self._slope = None                              # (theta, d n_c / d theta, d s / d theta) of prior_at
        self._static = None
        if prior is not None and not callable(prior):   # a fixed prior: its centre once (raises if malformed)
            centre = self._centre(prior)
            self._static = None if centre is None else centre + (0.0, 0.0)

    def _centre(self, spec):
        """(n_c, s) of a prior spec: the middle of its direction interval as Howell's n (n_c = -cot phi_c) and its
        spread, uniform in angle, (phi_hi - phi_lo) / sqrt(12) times dn/dphi = 1 + n_c^2 (as the search's
        direction_chi2 in ctr_force.sensing.estimate_force_through_hole); None when it holds no load."""
        parsed = _prior_interval(spec, self.mirrored, empty_ok=True)
        if parsed is None:
            return None
        lo, hi = parsed
        n_c = -1.0 / math.tan(0.5 * (lo + hi))
        return n_c, (hi - lo) / _SQRT12 * (1.0 + n_c * n_c)

    def prior_at(self, theta):
        """(n_c, s, d n_c / d theta, d s / d theta) of the prior for the cantilever's end angle theta (this frame),
        or None (no prior, or a friction cone that holds no load bending the wire this way: the term drops out).
        A callable prior gets the unmirrored angle; its derivative by a forward difference.  A malformed prior
        raises ValueError (sensing._prior_interval's)."""
        if self.prior is None or not callable(self.prior):
            return self._static
        sign = -1.0 if self.mirrored else 1.0
        eps = 1e-6
        a = self._centre(self.prior(sign * theta))
        if a is None:
            return None
        if self._slope is None or abs(theta - self._slope[0]) > 1e-4:
            # (the derivative only enters the Jacobian: kept while theta moves by < 1e-4 rad)
            b = self._centre(self.prior(sign * (theta + eps)))
            if b is None:
                return None
            self._slope = (theta, (b[0] - a[0]) / eps, (b[1] - a[1]) / eps)
        return a[0], a[1], self._slope[1], self._slope[2]

    def evaluate(self, x, v, cant=None) -> _Eval:
        """chi^2 and its normal equations at x, the centreline points' curve parameters v (= s / s_H) given.

        Residuals (weights = 1 / std; lengths / length, lambda = l_in / length, c = 1 - lambda = s_H / length;
        H = c T(theta_h, n), T the elastica's normalised tip, eq. A2; u = (cos beta, sin beta), nu its normal):
          cantilever point i: c times its normal distance from the normalised elastica (ctr_force.sensing
            ._point_rows: projected, the arc length a nuisance); d/d lambda = nu_i . r_i (the curve scales by c);
          straight point j: nu . (p_j - H); d/d beta = -u . (p_j - H);
          the tip: H + lambda u - B (2);  the tip angle: beta - tip_angle;
          the direction prior: (n - n_c(theta_h)) / s(theta_h) (prior_at).
        A point is the cantilever's when it lies before H along the bisector of the cantilever's end tangent
        and u, else the straight part's (re-assigned at every evaluation unless ``cant`` (N,) bool is given).
        """
        th, n, lam, beta = (float(e) for e in x)
        c = 1.0 - lam
        el = elastica(th, n, v, True)
        tip, dtip = el.tip, el.dtip
        hx, hy = c * float(tip[0]), c * float(tip[1])
        cb, sb = math.cos(beta), math.sin(beta)
        pts = self.pts
        if cant is None:
            cant = (pts[:, 0] - hx) * (math.cos(th) + cb) + (pts[:, 1] - hy) * (math.sin(th) + sb) < 0.0
        k = int(np.count_nonzero(cant))
        ns = len(pts) - k
        if cant[:k].all():                              # the usual case: the first k points (views, no copies)
            ic, is_ = slice(0, k), slice(k, None)
        else:
            ic, is_ = np.flatnonzero(cant), np.flatnonzero(~cant)
        rows = self.rows
        rows[:, :] = 0.0
        shift = np.zeros((len(pts), 4))
        v_next = np.empty(len(pts))
        sse = 0.0
        if k:
            sse += self._cantilever_rows(el, c, ic, k, v, v_next, shift)
        if ns:
            sse += self._straight_rows(el, th, c, beta, is_, k, ns, v_next)
        j = k + ns
        wt = self.w_t
        ex, ey = hx + lam * cb - self.tip[0], hy + lam * sb - self.tip[1]
        sse += ex * ex + ey * ey
        rows[:, j] = (ex * wt, wt * c * dtip[0, 0], wt * c * dtip[0, 1], wt * (cb - tip[0]), -wt * lam * sb)
        rows[:, j + 1] = (ey * wt, wt * c * dtip[1, 0], wt * c * dtip[1, 1], wt * (sb - tip[1]), wt * lam * cb)
        rows[0, j + 2] = (beta - self.theta_obs) * self.w_a
        rows[4, j + 2] = self.w_a
        pri = self.prior_at(th)
        prior_cost = 0.0
        if pri is not None:
            n_c, s, dn_c, ds = pri
            e = (n - n_c) / s
            rows[0, j + 3] = e
            rows[1, j + 3] = -(dn_c + e * ds) / s
            rows[2, j + 3] = 1.0 / s
            prior_cost = e * e
        if self.lam_prior is not None:                  # the inserted length as vision saw it (inserted_prior)
            lam0, s_lam = self.lam_prior
            e = (lam - lam0) / s_lam
            rows[0, j + 4] = e
            rows[3, j + 4] = 1.0 / s_lam
            prior_cost += e * e
        gram = rows @ rows.T
        return _Eval(x=np.array([th, n, lam, beta]), cost=float(gram[0, 0]), prior_cost=prior_cost,
                     h=gram[1:, 1:], g=gram[0, 1:], v=v, v_next=v_next, shift=shift, cant=cant, el=el,
                     sse=sse, count=j + 2, prior_on=pri is not None, n_data=j + 3)

    def _cantilever_rows(self, el: Elastica, c: float, ic, k: int, v, v_next, shift) -> float:
        """Rows 0..k-1 of the residual matrix, the k cantilever points ``ic``: c times each one's normal distance
        from the normalised elastica (sensing._point_rows: projected, the arc length a nuisance) and its
        derivatives, d/d lambda = nu_i . r_i (the curve scales by c).  Fills v_next and shift for those points
        (the arc length stays as s_H changes); returns their sum of squared misfits (/ length^2)."""
        rows, wc = self.rows, self.w_c
        lin = el.lin[ic]
        sub = Elastica(p=el.p, dp=el.dp, tip=el.tip, dtip=el.dtip, lin=lin)
        pc = self.pz[ic] * (1.0 / c)
        vc = v[ic]
        pr, v_new, sh = _point_rows(pc, sub, vc)
        lc = lin.view(np.complex128)
        rot = lc[:, 3]
        r_rot = lc[:, 0] * rot                      # r exp(-i theta) = tau.r + i nu.r
        moved = v_new - vc
        nu_r = r_rot.imag - lin[:, KAPPA_COL] * moved * r_rot.real   # at the Newton-projected point
        rows[0, :k] = pr[0] * (wc * c)
        rows[1, :k] = pr[1] * (-wc * c)
        rows[2, :k] = pr[2] * (-wc * c)
        rows[3, :k] = nu_r * wc
        v_next[ic] = v_new
        shift[ic, :2] = sh
        shift[ic, 2] = (pc * rot).real * (1.0 / c)  # the arc length stays as s_H changes
        return c * c * float(pr[0] @ pr[0])

    def _straight_rows(self, el: Elastica, th: float, c: float, beta: float, is_, k: int, ns: int,
                       v_next) -> float:
        """Rows k..k+ns-1, the ns straight points ``is_``: nu . (p_j - H), H = c T(theta_h, n), and its
        derivatives (d/d beta = -u . (p_j - H)).  Fills v_next for those points (a straight point's curve
        parameter for when it returns to the cantilever: along the end tangent); returns their sum of squared
        misfits (/ length^2)."""
        rows, wc, pts = self.rows, self.w_c, self.pts
        tip, dtip = el.tip, el.dtip
        hx, hy = c * float(tip[0]), c * float(tip[1])
        cb, sb = math.cos(beta), math.sin(beta)
        qx, qy = pts[is_, 0] - hx, pts[is_, 1] - hy
        d = cb * qy - sb * qx                       # nu . (p - H)
        rows[0, k:k + ns] = d * wc
        rows[1, k:k + ns] = -wc * c * (cb * dtip[1, 0] - sb * dtip[0, 0])
        rows[2, k:k + ns] = -wc * c * (cb * dtip[1, 1] - sb * dtip[0, 1])
        rows[3, k:k + ns] = wc * (cb * tip[1] - sb * tip[0])
        rows[4, k:k + ns] = -wc * (cb * qx + sb * qy)
        along = qx * (math.cos(th) / c)
        along += qy * (math.sin(th) / c)
        along += 1.0
        np.maximum(along, 0.0, out=along)
        v_next[is_] = np.minimum(along, 1.0, out=along)
        return float(d @ d)


def _clamp_x(prob: _Problem, x) -> tuple:
    """x moved into the model's domain (theta_h, n as sensing._clamp_q, theta_h also below the largest angle that
    n_max allows; lambda in [0, lam_max]); (x, n at bound)."""
    th, n, at_bound = _clamp_q(float(x[0]), float(x[1]), prob.n_max, prob.theta_max)
    lam = min(max(float(x[2]), 0.0), prob.lam_max)
    return np.array([th, n, lam, float(x[3])]), at_bound


def _step(prob: _Problem, ev: _Eval, mu: float) -> tuple:
    """The (Levenberg-damped) Gauss-Newton step from ev, its n-component taken in (theta_h, F_x)
    (sensing._axial_step), clamped to the domain; where the clamp holds n or lambda on a bound, the step of the
    others is solved again with it held there (an active set).  Returns (dx, x_new, n at bound, dx^T H dx)."""
    h, g = ev.h, ev.g
    a = h + mu * np.diag(np.diag(h)) if mu > 0.0 else h
    x_old = ev.x
    held = np.zeros(4, bool)
    dx = np.zeros(4)
    for _ in range(2):
        free = ~held
        if held.any():
            rhs = -(g[free] + a[np.ix_(free, held)] @ dx[held])
            sub = a[np.ix_(free, free)]
        else:
            rhs, sub = -g, a
        try:
            step = np.linalg.solve(sub, rhs)
        except np.linalg.LinAlgError:
            step = np.linalg.lstsq(sub, rhs, rcond=None)[0]
        if not np.all(np.isfinite(step)):
            step = np.linalg.lstsq(sub, rhs, rcond=None)[0]
        dx[free] = step
        if free[1]:
            dx[1] = _axial_step(ev.el.p, ev.el.dp, float(x_old[1]), float(dx[0]), float(dx[1]))
        want = x_old + dx
        x_new, at_bound = _clamp_x(prob, want)
        hit = (x_new != want) & np.array([False, True, True, False]) & ~held
        if not hit.any():
            break
        held |= hit
        dx = x_new - x_old
    dx = x_new - x_old
    return dx, x_new, at_bound, float(dx @ h @ dx)


class _GaussNewton:
    """Levenberg-damped Gauss-Newton on x = (theta_h, n, lambda, beta), the projections and the assignment of
    points updated at every evaluation (_step); run(k) takes up to k more evaluations (so that the cold start's
    trials go on where they stopped).  Stops when the undamped step changes chi^2 by less than chi_tol
    (dx^T H dx) with the assignment of points the same as at the accepted evaluation before.  A point on the
    boundary can change sides back and forth (chi^2 steps by a noise-sized amount as it does, and with a small
    kink each side's optimum puts it on the other; or the optimum is on the boundary): when an assignment comes
    back, or a step that changed it is rejected, the best's assignment is frozen and the fit finishes on that
    (smooth) problem.  best: the best _Eval; evaluations; converged; at_bound (n on its bound)."""

    def __init__(self, prob: _Problem, x0, v0, chi_tol: float):
        self.prob, self.chi_tol = prob, chi_tol
        self.x, self.at_bound = _clamp_x(prob, x0)
        self.v = np.clip(v0, 0.0, 1.0)
        self.mu = 0.0
        self.best = None
        self.converged = self.stopped = False
        self.evaluations = 0
        self.seen = set()
        self.frozen = None
        self.same = False
        self.polished = False

    def run(self, max_evaluations: int) -> "_GaussNewton":
        prob = self.prob
        for _ in range(max_evaluations):
            if self.converged or self.stopped:
                break
            ev = prob.evaluate(self.x, self.v, self.frozen)
            self.evaluations += 1
            best = self.best
            finite = math.isfinite(ev.cost) and bool(np.all(np.isfinite(ev.h)))
            if not finite and best is None:
                self.best, self.stopped = ev, True     # nothing to go back to (a degenerate observation)
                break
            if not finite or (best is not None and ev.cost > best.cost * (1.0 + 1e-9) + 1e-20):
                self.mu = max(10.0 * self.mu, 1e-3)       # worse: back to the best, damp harder
                if self.frozen is None and not np.array_equal(ev.cant, best.cant):
                    self.frozen = best.cant   # worse on the other side of the boundary: keep the best's side
                ev = best
            else:
                key = ev.cant.tobytes()
                changed = best is not None and key != best.cant.tobytes()
                if self.frozen is None and changed and key in self.seen:
                    self.frozen = ev.cant     # an assignment came back: keep it
                self.same = self.frozen is not None or (best is not None and not changed)
                self.seen.add(key)
                self.best = ev
                self.mu = 0.0 if self.mu < 1e-8 else 0.1 * self.mu
            dx, x_new, self.at_bound, chi_step = _step(prob, ev, 0.0)
            if chi_step <= self.chi_tol and self.same:
                if self.frozen is not None and not self.polished:
                    # converged with a frozen assignment: once, the points re-assigned at the solution; if that
                    # lowers chi^2, go on from there
                    self.polished = True
                    self.evaluations += 1
                    fresh = prob.evaluate(ev.x, ev.v)
                    if fresh.cost < ev.cost - 1e-9:
                        self.frozen, self.best, self.same, self.mu = None, fresh, False, 0.0
                        self.seen = {fresh.cant.tobytes()}
                        dx, x_new, self.at_bound, _ = _step(prob, fresh, 0.0)
                        v = fresh.v_next + fresh.shift @ dx
                        np.clip(v, 0.0, 1.0, out=v)
                        self.x, self.v = x_new, v
                        continue
                self.converged = True
                break
            if self.mu > 0.0:
                if self.mu > 1e12:
                    self.stopped = True
                    break
                dx, x_new, self.at_bound, _ = _step(prob, ev, self.mu)
            v = ev.v_next + ev.shift @ dx
            np.clip(v, 0.0, 1.0, out=v)
            self.x, self.v = x_new, v
        return self


def _cold_start(prob: _Problem, lam: float, n0: Optional[float]) -> np.ndarray:
    """(theta_h, n, lambda, beta) to start from for a trial lambda: beta the observed tip angle, H = B - lambda u;
    theta_h = 1.5 times the chord angle A..H (a transversely loaded cantilever's end angle, small deflection);
    n the prior's centre there, else n0 (1 by default, as estimate_force's)."""
    beta = prob.theta_obs
    hx, hy = prob.tip[0] - lam * math.cos(beta), prob.tip[1] - lam * math.sin(beta)
    th = min(max(1.5 * math.atan2(hy, hx), 1e-3), 1.4)
    n = n0
    if n is None:
        pri = prob.prior_at(th)
        n = pri[0] if pri is not None else 1.0
    return np.array([th, n, lam, beta])


def _start_v(prob: _Problem, x) -> np.ndarray:
    """The points' first curve parameters: sensing._initial_v (a noise-averaged polyline from the clamp) on the
    points before H, scaled to the cantilever's length; 1 beyond."""
    th, _, lam, beta = x
    c = 1.0 - lam
    el = elastica(float(th), float(x[1]))
    hx, hy = c * el.tip[0], c * el.tip[1]
    pts = prob.pts
    before = (pts[:, 0] - hx) * (math.cos(th) + math.cos(beta)) + (pts[:, 1] - hy) * (math.sin(th) + math.sin(beta)) < 0
    v = np.ones(len(pts))
    if np.count_nonzero(before) >= 2:
        sub = _Observations(theta=0.0, w_theta=0.0, tip=None, w_tip=0.0, points=pts[before] / c, w_points=1.0)
        v[before] = _initial_v(sub)
    return v


_COLD_STARTS = (0.05, 0.25, 0.45, 0.65)   # trial lambda / lam_max of a cold start
_COLD_PROBE = 2                     # evaluations of each trial before the best goes on
_COLD_KEEP = 1                      # trials that go on to convergence


def _unexplained(ev: _Eval, residual_p: float) -> bool:
    """The data chi^2 at ev is too large for its degrees of freedom (tail probability below residual_p)."""
    dof = ev.n_data - 4
    return dof > 0 and float(chdtrc(dof, ev.cost - ev.prior_cost)) < residual_p


def _rank(fit: "_GaussNewton") -> float:
    """A fit's chi^2 for comparing starts (inf when not finite)."""
    cost = fit.best.cost
    return cost if math.isfinite(cost) else math.inf


def _cold_fit(prob: _Problem, n0, chi_tol: float, max_iter: int) -> tuple:
    """Without a start: trials at _COLD_STARTS, _COLD_PROBE evaluations each, the _COLD_KEEP best run on to
    convergence, the lowest chi^2 kept.  Returns (the fit, the evaluations of all the trials)."""
    trials = [_GaussNewton(prob, xs, _start_v(prob, xs), chi_tol).run(_COLD_PROBE)
              for xs in (_cold_start(prob, f * prob.lam_max, n0) for f in _COLD_STARTS)]
    trials.sort(key=_rank)
    for t in trials[:_COLD_KEEP]:
        t.run(max(max_iter - t.evaluations, 1))
    fit = min(trials[:_COLD_KEEP], key=lambda t: (not t.converged, _rank(t)))
    return fit, sum(t.evaluations for t in trials)


def estimate_force_in_vessel(length, EI, tip_angle, tip, centerline, noise_std=None, prior=None, initial=None,
                             inserted_hint: Optional[float] = None, min_loaded_fraction: float = 0.3,
                             **options) -> HoleFit:
    """The load at the hole H of a wire whose tip has gone through the tissue, by one Gauss-Newton fit.

    Not in seed 000 (its Sec. 5 senses the force of a wire loaded at its tip); the replacement of
    ctr_force.sensing.estimate_force_through_hole's search over fits, with the same model and answer type.

    Inputs (clamp frame at A: x along the clamp tangent, y towards the side the wire bends to; SI units: m, rad,
    N; as ctr_force.sensing.estimate_force's):
      length [m], EI [N m^2]: the wire's free length A..B and bending stiffness (> 0).
      tip_angle [rad]: the observed tangent angle at the wire's end B (the straight inserted part's direction),
        relative to the clamp tangent.
      tip: the observed end B [m], shape (2,); centerline: observed points [m], shape (N >= 4, 2), from A towards
        B, at unknown arc lengths (leave B itself out, or it counts twice).
      noise_std: NoiseStd, a dict of its fields, or None (its defaults).
      prior: None; a direction prior of estimate_force's kinds (("n_interval", n_min, n_max) or ("contact",
        surface_normal, friction_coefficient), clamp frame); or a callable prior(theta_h) returning one (or None)
        for the cantilever's relative end angle theta_h [rad], unmirrored (force_node's "hole" prior: the friction
        cone about the wire's own normal at H).  Without one the shape leaves H free to slide along the straight
        part (a cantilever ending beyond H and loaded along the straight line explains the same points): in the
        vessel the prior is part of the fit, as a residual.  A cone that holds no load bending the wire towards
        its observed side drops out (prior_active False); a malformed prior raises ValueError.
      initial: the previous frame's HoleFit (or a HoleResult: its theta_h, n and l_in; beta then from tip_angle)
        to start from; inserted_hint [m]: a guess of l_in (the last one plus the feed since), over initial's.
      min_loaded_fraction: l_in is kept in [0, (1 - min_loaded_fraction) length].
    Options: n0 (cold-start n; default the prior's centre, else 1); max_iter = 30 (model evaluations per
      Gauss-Newton run); chi_tol = 1e-4 (stop when the step changes chi^2 by less: < 1 % of a std; the
      noise-free checks use 1e-14); n_max = 100; contact_sigma = 3; residual_p = 1e-3 (as estimate_force's);
      inserted_prior = (mean, std) [m]: l_in as another measurement saw it (vision's kinked fit finds the hole to
      ~30 um; a wire whose straight part vision could not see is shorter than its threshold), one more residual
      (l_in - mean) / std, kept out of chi2 as the direction prior's term is.

    Model and method: _fit_in_vessel (the cantilever A..H and the straight part beyond, one weighted
    least-squares fit over x = (theta_h, n, l_in / length, beta), its start and its cost).

    Returns a HoleFit (a HoleResult): estimate, a ForceEstimate in the clamp frame at A of the load at H
    (tip_angle = theta_h, normal_force = F . (-sin theta_h, cos theta_h), the component normal to the cantilever
    at H); its covariance (Fx, Fy), parameter_covariance (theta_h, n), normal_force_std and prior_magnitude
    CONDITIONAL on l_in (from the inverse of the normal matrix without l_in's row and column), l_in's own share of
    the normal force's variance in normal_force_var_length (marginal minus conditional: their sum is
    normal_force_std_total^2), the marginal 4x4 covariance in parameter_covariance and force_covariance; with a
    prior, prior_magnitude is that Gaussian (Laplace) posterior's (mean = median = the fit's |F|; not
    estimate_force's profile over the prior's support).  chi2 and estimate.chi2: the data's chi^2 (without the
    prior's term, prior_chi2), estimate.dof = data residuals - 4.  A wire bent towards -y is mirrored (as
    estimate_force): P < 0, and n, theta_h, beta change sign.  .estimate.valid is False (with a reason) when the
    fit did not converge, n is at its bound, there is no contact (|F_normal| < contact_sigma std, conditional
    on l_in) or the residual is too large for the stated noise.  ValueError for wrong shapes, non-finite inputs,
    fewer than 4 points, bad options.
    """
    inp = _checked_vessel_inputs(length, EI, tip_angle, tip, centerline, noise_std, prior, initial, inserted_hint,
                                 min_loaded_fraction, options)
    prob = _vessel_problem(inp, prior)
    fit, iterations = _fit_in_vessel(prob, inp, initial)
    return _result(prob, fit.best, iterations, fit.converged, bool(fit.at_bound), inp.length, inp.EI, options)


@dataclass
class _VesselInputs:
    """estimate_force_in_vessel's inputs, checked (clamp frame at A, SI units): length [m], EI [N m^2], frac (the
    smallest loaded fraction of the length), theta [rad] (the observed tangent at B), tip B [m] (2,), cl [m]
    (N >= 4, 2), noise, inserted_hint [m] or None, and the options as numbers (lam_prior: inserted_prior as
    (mean, std) / length, or None)."""

    length: float
    EI: float
    frac: float
    theta: float
    tip: np.ndarray
    cl: np.ndarray
    noise: NoiseStd
    inserted_hint: Optional[float]
    max_iter: int
    chi_tol: float
    n_max: float
    n0: Optional[float]
    residual_p: float
    lam_prior: Optional[tuple]


def _checked_vessel_inputs(length, EI, tip_angle, tip, centerline, noise_std, prior, initial, inserted_hint,
                           min_loaded_fraction, options) -> _VesselInputs:
    """estimate_force_in_vessel's arguments as numbers and arrays, checked: ValueError for wrong shapes,
    non-finite inputs, fewer than 4 points, |tip_angle| >= pi, bad options."""
    length = _positive(length, "length")
    EI = _positive(EI, "EI")
    unknown = set(options) - _OPTIONS
    if unknown:
        raise ValueError(f"estimate_force_in_vessel: unknown option(s) {sorted(unknown)}")
    try:
        frac = float(min_loaded_fraction)
    except (TypeError, ValueError):
        raise ValueError(f"min_loaded_fraction must be a number in (0, 1], got {min_loaded_fraction!r}") from None
    if not 0.0 < frac <= 1.0:
        raise ValueError(f"min_loaded_fraction must be in (0, 1], got {min_loaded_fraction!r}")
    if tip is None or centerline is None:
        raise ValueError("estimate_force_in_vessel needs the tip and the centerline")
    try:
        tip = np.asarray(tip, dtype=float)
        cl = np.asarray(centerline, dtype=float)
        theta = float(tip_angle)
    except (TypeError, ValueError):
        raise ValueError("tip_angle, tip and centerline must be numbers [rad, m]") from None
    if tip.shape != (2,) or cl.ndim != 2 or cl.shape[1] != 2 or cl.shape[0] < 4:
        raise ValueError(f"tip must have shape (2,) and centerline (N >= 4, 2) [m], got {tip.shape}, {cl.shape}")
    if not (math.isfinite(theta) and np.all(np.isfinite(tip)) and np.all(np.isfinite(cl))):
        raise ValueError("estimate_force_in_vessel: non-finite observation (tip_angle, tip or centerline)")
    if abs(theta) >= math.pi:
        raise ValueError(f"tip_angle {theta!r} rad outside (-pi, pi)")
    noise = NoiseStd.coerce(noise_std)
    if prior is not None and not callable(prior) and not isinstance(prior, (tuple, list)):
        raise ValueError("prior must be None, a prior tuple (estimate_force's) or a callable prior(theta_h)")
    inserted_hint = _checked_hint(inserted_hint)
    if initial is not None and not isinstance(initial, HoleResult):
        raise ValueError("initial must be None or a previous HoleFit / HoleResult")
    max_iter = int(options.get("max_iter", _MAX_ITER))
    if max_iter < 1:
        raise ValueError("max_iter must be >= 1")
    chi_tol = float(options.get("chi_tol", _CHI_TOL))
    n_max = float(options.get("n_max", 100.0))
    if not (math.isfinite(chi_tol) and chi_tol > 0.0 and math.isfinite(n_max)):
        raise ValueError("chi_tol must be > 0 and n_max finite")
    n0 = options.get("n0")
    n0 = None if n0 is None else float(n0)
    residual_p = float(options.get("residual_p", 1e-3))
    lam_prior = _checked_inserted_prior(options.get("inserted_prior"), length)
    return _VesselInputs(length, EI, frac, theta, tip, cl, noise, inserted_hint, max_iter, chi_tol, n_max, n0,
                         residual_p, lam_prior)


def _checked_hint(inserted_hint) -> Optional[float]:
    """inserted_hint as a finite length >= 0 [m], or None (ValueError otherwise)."""
    if inserted_hint is None:
        return None
    try:
        inserted_hint = float(inserted_hint)
    except (TypeError, ValueError):
        raise ValueError(f"inserted_hint must be a length [m], got {inserted_hint!r}") from None
    if not (math.isfinite(inserted_hint) and inserted_hint >= 0.0):
        raise ValueError(f"inserted_hint must be a finite length >= 0 [m], got {inserted_hint!r}")
    return inserted_hint


def _checked_inserted_prior(lam_prior, length: float) -> Optional[tuple]:
    """Option inserted_prior = (mean, std) [m] as (mean, std) / length, or None (ValueError when malformed)."""
    if lam_prior is None:
        return None
    try:
        l0, s0 = (float(v) for v in lam_prior)
    except (TypeError, ValueError):
        raise ValueError(f"inserted_prior must be (mean, std) [m], got {lam_prior!r}") from None
    if not (math.isfinite(l0) and math.isfinite(s0) and s0 > 0.0):
        raise ValueError(f"inserted_prior must be a finite mean and a std > 0 [m], got {lam_prior!r}")
    return (l0 / length, s0 / length)


def _vessel_problem(inp: _VesselInputs, prior) -> _Problem:
    """The _Problem in the fit's frame: mirrored (y -> -y) when the cantilever bends towards -y, judged from the
    points near the clamp (inside the shortest cantilever allowed), else the tip angle, else the tip."""
    cl, tip, theta, length, frac = inp.cl, inp.tip, inp.theta, inp.length, inp.frac
    near = np.hypot(cl[:, 0], cl[:, 1]) <= frac * length
    side = float(np.sum(cl[near, 1])) if np.any(near) else 0.0
    if side == 0.0:
        side = theta if theta != 0.0 else float(tip[1])
    mirrored = side < 0.0
    flip = np.array([1.0, -1.0]) if mirrored else np.ones(2)
    prob = _Problem(cl * (flip / length), tip * (flip / length), -theta if mirrored else theta, inp.noise, length,
                    prior, mirrored, inp.n_max, 1.0 - frac)
    prob.lam_prior = inp.lam_prior
    return prob


def _warm_start(prob: _Problem, inp: _VesselInputs, initial) -> Optional[np.ndarray]:
    """x0 = (theta_h, n, lambda, beta) in the fit's frame from the previous frame's fit (its l_in replaced by
    inserted_hint when given), else a cold start at inserted_hint, else None (no start: the cold fit)."""
    sign = -1.0 if prob.mirrored else 1.0
    x0 = None
    if initial is not None:
        e = initial.estimate
        beta0 = getattr(initial, "straight_angle", math.nan)
        x0 = np.array([sign * e.tip_angle, sign * e.n, initial.inserted_length / inp.length,
                       sign * beta0 if math.isfinite(beta0) else prob.theta_obs])
        if not (np.all(np.isfinite(x0)) and x0[0] > 0.0):
            x0 = None
        elif inp.inserted_hint is not None:
            x0[2] = inp.inserted_hint / inp.length
    if x0 is None and inp.inserted_hint is not None:
        x0 = _cold_start(prob, min(inp.inserted_hint / inp.length, prob.lam_max), inp.n0)
    return x0


def _fit_in_vessel(prob: _Problem, inp: _VesselInputs, initial) -> tuple:
    """(the _GaussNewton fit, the model evaluations it took): warm-started (_warm_start) when it can be, falling
    back to the cold start's trials too, the better kept, when that fit does not converge or leaves chi^2 too
    large for the noise.

    Model (estimate_force_through_hole's; ctr_sim.world "Inside the vessel"): between A and H the exact
    tip-loaded cantilever (Howell's elastica, seed 000 eqs. A2-A9, ctr_kinematics.elastica) over s_H = length - l_in,
    relative end angle theta_h, load F = P (-n, 1) applied at H (Howell's sign: n > 0 points back towards the
    clamp; P from eq. A9 for s_H); beyond H the straight inserted part of length l_in along u = (cos beta,
    sin beta) to B = H + l_in u; the wire may kink at H (beta - theta_h is free).  beta is fitted too: its
    residual is the observed tip angle's and the straight part's points fix it (over a mm they do better than the
    tip angle's 0.5 deg, whose error would otherwise move H by l_in times it, unaccounted); the observed B is
    B_model's observation (std NoiseStd.tip), so the cantilever's end H = B_model - l_in u is tied to B - l_in u
    within that std.  Weighted least squares over x = (theta_h, n, l_in / length, beta) of (_Problem.evaluate):
    each cantilever point's normal distance from the model curve (projected: its arc length a nuisance,
    sensing._point_rows), each straight point's distance from the line through H along u, the tip (2), the tip
    angle, and the direction prior as the residual (n - n_c(theta_h)) / s(theta_h), n_c the middle of the prior's
    direction interval and s its spread (uniform in angle: width / sqrt(12), times dn/dphi), the Gaussian that
    the search's direction_chi2 stands for.  Levenberg-damped Gauss-Newton with analytic Jacobians (the
    elastica's forward-mode derivatives; d/d l_in of a cantilever point is nu . r: the curve scales with s_H;
    the prior's d/d theta_h by a forward difference of the callable; n's step taken in (theta_h, F_x),
    sensing._axial_step; an active set where n or l_in meets its bound).  Each point is the cantilever's or the
    straight part's by its side of the bisector of the two tangents at H, re-assigned at every evaluation (a hard
    assignment: chi^2 steps by a noise-sized amount when a point changes sides); when a point keeps changing sides
    (or a step that moved one is rejected) the assignment is frozen and the fit finishes on that smooth problem,
    then checks once that re-assigning at the solution does not lower chi^2 (_GaussNewton).
    Start: initial and/or inserted_hint (falling back to a cold start too, the better kept, when that fit does
    not converge or leaves chi^2 too large for the noise); cold, four trial l_in at 0.05, 0.25, 0.45 and 0.65 of
    the range, two evaluations each, the best run on.  bench/bench_force.py (24 frames of a 3.4 mm
    cantilever with 0.3-1.6 mm fed on, kinked 5 deg) gives: 10 evaluations, 1.8 ms cold; 3, 0.6 ms warm-started from
    the previous frame; |F| under the hole prior 0.5 % (median) / 1.2 % (p95) off, l_in 12 / 41 um (the search:
    12 ms, 2.3 / 6.4 %, 56 / 165 um).  Without a prior the cold start can end in another minimum of the
    degenerate valley (2 of 150 random wires, test-style); with a prior none did.
    """
    chi_tol, max_iter, n0 = inp.chi_tol, inp.max_iter, inp.n0
    x0 = _warm_start(prob, inp, initial)
    if x0 is None:
        return _cold_fit(prob, n0, chi_tol, max_iter)
    x0, _ = _clamp_x(prob, x0)
    fit = _GaussNewton(prob, x0, _start_v(prob, x0), chi_tol).run(max_iter)
    iterations = fit.evaluations
    if not fit.converged or _unexplained(fit.best, inp.residual_p):
        # the start led astray (or the frame is bad): the cold start's trials too, the better one kept
        cold, spent = _cold_fit(prob, n0, chi_tol, max_iter)
        iterations += spent
        if (not cold.converged, _rank(cold)) < (not fit.converged, _rank(fit)):
            fit = cold
    return fit, iterations


def _result(prob: _Problem, ev: _Eval, iterations: int, converged: bool, at_bound: bool, length: float,
            EI: float, options: dict) -> HoleFit:
    """The HoleFit of the fit's solution: force, covariances (marginal and conditional on l_in), validity."""
    th, n, lam, beta = (float(e) for e in ev.x)
    c = 1.0 - lam
    s_h = c * length
    scale = EI / (s_h * s_h)
    big_p, g_force, mag, g_mag, normal, g_normal = _load_and_gradients(ev, c, scale)

    h = ev.h
    cov = _inverse(h)                                   # marginal, x = (theta_h, n, lambda, beta)
    keep = [0, 1, 3]
    cov_c = np.zeros((4, 4))
    cov_c[np.ix_(keep, keep)] = _inverse(h[np.ix_(keep, keep)])   # conditional on lambda
    var = lambda gr, cv: max(float(gr @ cv @ gr), 0.0)  # noqa: E731
    cov_f = g_force @ cov_c @ g_force.T
    cov_f_all = g_force @ cov @ g_force.T
    var_fn_c, var_fn = var(g_normal, cov_c), var(g_normal, cov)
    normal_std = math.sqrt(var_fn_c)
    cov_q = cov_c[:2, :2].copy()
    n_std = math.sqrt(max(cov_q[1, 1], 0.0))
    data_chi2 = ev.cost - ev.prior_cost
    dof = ev.n_data - 4
    rms = math.sqrt(ev.sse / ev.count) * length if ev.count else 0.0

    theta_out, n_out, beta_out = th, n, beta
    force = big_p * np.array([-n, 1.0])
    d = np.array([1.0, 1.0, length, 1.0])               # (theta_h, n, lambda, beta) -> (.., l_in [m], ..)
    if prob.mirrored:
        flip = np.array([1.0, -1.0])
        force = force * flip
        cov_f = cov_f * np.outer(flip, flip)
        cov_f_all = cov_f_all * np.outer(flip, flip)
        big_p, normal, n_out, theta_out, beta_out = -big_p, -normal, -n, -th, -beta
        d = d * np.array([-1.0, -1.0, 1.0, -1.0])
    cov_out = cov * np.outer(d, d)
    est = ForceEstimate(
        n=n_out, P=float(big_p), magnitude=float(mag), force=force, covariance=cov_f, residual=rms,
        valid=True, reason="", tip_angle=theta_out, normal_force=float(normal), normal_force_std=normal_std,
        n_std=n_std, parameter_covariance=cov_q, chi2=float(data_chi2), dof=dof, iterations=iterations)
    _flag_unreliable(est, converged, at_bound, n, data_chi2, options)
    if ev.prior_on:
        est.prior_magnitude = _laplace_prior_magnitude(est, float(mag), math.sqrt(var(g_mag, cov_c)))
    lam_var = max(float(cov[2, 2]), 0.0)
    return HoleFit(
        estimate=est, loaded_length=s_h, inserted_length=lam * length, chi2=float(data_chi2),
        inserted_length_std=math.sqrt(lam_var) * length, normal_force_var_length=max(var_fn - var_fn_c, 0.0),
        straight_angle=beta_out, straight_angle_std=math.sqrt(max(float(cov[3, 3]), 0.0)),
        parameter_covariance=cov_out, force_covariance=cov_f_all,
        normal_force_std_total=math.sqrt(var_fn), prior_chi2=float(ev.prior_cost), prior_active=ev.prior_on,
        points_inserted=int(np.count_nonzero(~ev.cant)),
        inserted_at_bound=bool(lam <= 0.0 or lam >= prob.lam_max), iterations=iterations, converged=converged)


def _load_and_gradients(ev: _Eval, c: float, scale: float) -> tuple:
    """(P [N], dF/dx (2x4), |F|, d|F|/dx, F_normal, dF_normal/dx) at the solution ev (the fit's frame), x =
    (theta_h, n, lambda, beta): F = P (-n, 1), P = p EI / (c length)^2 (seed eq. A9 for s_H = c length; scale =
    EI / s_H^2), dP/dlambda = 2 P / c; F_normal = F . (-sin theta_h, cos theta_h)."""
    th, n = float(ev.x[0]), float(ev.x[1])
    big_p = ev.el.p * scale
    dp = ev.el.dp * scale
    g_p = np.array([dp[0], dp[1], 2.0 * big_p / c, 0.0])
    g_force = np.vstack([-n * g_p - np.array([0.0, big_p, 0.0, 0.0]), g_p])
    eta = math.hypot(1.0, n)
    mag = abs(big_p) * eta
    g_mag = g_p * eta + np.array([0.0, big_p * n / eta, 0.0, 0.0])
    sn, cs = math.sin(th), math.cos(th)
    kk = n * sn + cs
    normal = big_p * kk
    g_normal = g_p * kk + np.array([big_p * (n * cs - sn), big_p * sn, 0.0, 0.0])
    return big_p, g_force, mag, g_mag, normal, g_normal


def _flag_unreliable(est: ForceEstimate, converged: bool, at_bound: bool, n_fit: float, data_chi2: float,
                     options: dict) -> None:
    """est's at_bound / no_contact / residual_too_large and, when a reason holds (or the fit did not converge),
    valid = False with the reasons: no contact when |F_normal| < contact_sigma std (conditional on l_in), the
    residual too large when the data chi^2's tail probability is below residual_p.  n_fit: n in the fit's
    frame."""
    normal, normal_std, dof, rms = est.normal_force, est.normal_force_std, est.dof, est.residual
    reasons = []
    if not converged:
        reasons.append(f"fit did not converge in {est.iterations} iterations")
    est.at_bound = at_bound
    if at_bound:
        reasons.append(f"n = {n_fit:.4g} at the bound of the model's domain")
    sigma = float(options.get("contact_sigma", 3.0))
    est.no_contact = abs(normal) < sigma * normal_std
    if est.no_contact:
        reasons.append(f"no contact: normal force {normal:.3g} N is within {sigma} std ({normal_std:.3g} N) of zero")
    if dof > 0:
        p_value = float(chdtrc(dof, data_chi2))
        est.residual_too_large = p_value < float(options.get("residual_p", 1e-3))
        if est.residual_too_large:
            reasons.append(f"residual too large: chi^2 = {data_chi2:.4g} for {dof} dof (RMS {rms:.3g} m)")
    if reasons:
        est.valid = False
        est.reason = "; ".join(reasons)


def _laplace_prior_magnitude(est: ForceEstimate, mag: float, std: float) -> PriorMagnitude:
    """The prior's magnitude as the joint fit's Gaussian (Laplace) posterior given l_in: mean = median = |F| [N]
    with its std, F_normal and n with theirs (est's, unmirrored), 95 % intervals +-1.96 std."""
    fn, nstd = est.normal_force, est.normal_force_std
    return PriorMagnitude(
        mean=mag, std=std, median=mag, interval95=(mag - _Z95 * std, mag + _Z95 * std),
        normal_mean=fn, normal_std=nstd, normal_interval95=(fn - _Z95 * nstd, fn + _Z95 * nstd),
        n_mean=est.n, n_std=est.n_std,
        description="joint fit with the hole's direction prior as a Gaussian in n (Laplace), given l_in")


def _inverse(h: np.ndarray) -> np.ndarray:
    """h^-1 of a symmetric positive semi-definite normal matrix (pseudo-inverse when singular; NaN if not finite)."""
    if not np.all(np.isfinite(h)):
        return np.full(h.shape, np.nan)
    try:
        out = np.linalg.inv(h)
        if np.all(np.isfinite(out)):
            return out
    except np.linalg.LinAlgError:
        pass
    return np.linalg.pinv(h)
