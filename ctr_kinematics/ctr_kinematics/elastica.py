"""Howell's exact elastica (seed 000 Appendix, eqs. A2-A9) with its derivatives, vectorised over points: the model
that ctr_force's fits (ctr_force.sensing, ctr_force.hole_fit) adjust to what vision saw.

ctr_kinematics.beam solves the cantilever (a tip angle or a load -> the load, the tip, their Jacobians, the shape)
in the numerically best form for evaluation; this module writes the same closed form as functions of a curve
parameter so that every shape point comes with its derivatives in (theta_L, n), which a Gauss-Newton fit needs
(elastica, Elastica).  Both share beam's nome series of the Jacobi functions (jacobi_sn_cn_dn_eps), and the tests
check the two against each other and against an independent ODE solve (ctr_force/test/test_sensing.py, "The model
the fits adjust").

Conventions (ctr_kinematics.beam): the clamp frame at A with x along the clamp tangent, y towards the bending side;
the tip load F = P (-n, 1) (Howell's sign: n > 0 points back towards the clamp); theta_L the tip tangent angle.
Lengths normalised by L (v = s/L), P L^2 / EI dimensionless; elastica_points returns SI units (m, rad, N).  The
domain is 0 < theta_L < atan2(1, -n) (no inflection), wider than beam's |theta_L| < pi/2.
Pure numpy/scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

from ctr_kinematics.beam import _check_beam, jacobi_sn_cn_dn_eps

__all__ = ["Elastica", "elastica", "elastica_domain_error", "elastica_points", "X_COLS", "Y_COLS", "COS_COL",
           "MSIN_COL", "DV_COLS", "THQ_COLS", "KAPPA_COL", "WIDTH"]


# ----------------------------------------------------------------------------------------------
# Exact elastica with derivatives, vectorised over points (the model of the fit)
# ----------------------------------------------------------------------------------------------
@dataclass
class Elastica:
    """Normalised (L = 1) exact elastica at parameters q = (theta_L, n), sampled at arc lengths v = s/L.

    Every d* field holds derivatives with respect to (theta_L, n) in its last axis.  The per-point
    values live in one (N, 14) matrix ``lin`` (columns X_COLS ... KAPPA_COL below); the
    properties give them by name and are None when no points were asked for.  Its columns come in
    pairs, so that ``lin.view(complex)`` is (N, 7): r, dr/dtheta_L|_u, dr/dn|_u as x + i y, then
    exp(-i theta) (what _residuals turns the misfits into the tangent/normal frame with), then
    dv/dq|_u + i theta_q|_u for q = theta_L, n.
    """

    p: float                      # P L^2 / EI  (seed eq. A9: alpha^2)
    dp: np.ndarray                # (2,)
    tip: np.ndarray               # (2,) tip / L (eq. A2)
    dtip: np.ndarray              # (2, 2) d tip / d q
    lin: Optional[np.ndarray] = None   # (N, 14) per-point values, see X_COLS ... WIDTH
    s: Optional[np.ndarray] = None     # (N,) arc length / L (the curve parameter v itself)

    @property
    def r(self):          # (N, 2) points / L
        return None if self.lin is None else self.lin[:, (X_COLS[0], Y_COLS[0])]

    @property
    def cos(self):        # (N,) cos of the tangent angle theta
        return None if self.lin is None else self.lin[:, COS_COL]

    @property
    def sin(self):        # (N,) sin of the tangent angle theta
        return None if self.lin is None else -self.lin[:, MSIN_COL]

    @property
    def kappa(self):      # (N,) curvature d theta / d (s/L)
        return None if self.lin is None else self.lin[:, KAPPA_COL]

    @property
    def dr(self):         # (N, 2, 2) d r / d q at fixed arc length: [point, (x, y), (theta_L, n)]
        if self.lin is None:
            return None
        lin = self.lin
        out = np.empty((len(lin), 2, 2))
        for j in range(2):
            out[:, 0, j] = lin[:, X_COLS[1 + j]] - lin[:, COS_COL] * lin[:, DV_COLS[j]]
            out[:, 1, j] = lin[:, Y_COLS[1 + j]] + lin[:, MSIN_COL] * lin[:, DV_COLS[j]]
        return out


# columns of Elastica.lin, in complex pairs: x and y interleaved with their derivatives in
# (theta_L, n) at fixed elliptic amplitude u (x, y, x_theta, y_theta, x_n, y_n), cos and MINUS sin
# of the tangent angle, the change of arc length at fixed u (dv/dq|_u) interleaved with the tangent
# angle's derivatives at fixed u (dv/dtheta_L, theta_theta_L, dv/dn, theta_n), the curvature, a zero.
X_COLS, Y_COLS, COS_COL, MSIN_COL = (0, 2, 4), (1, 3, 5), 6, 7
DV_COLS, THQ_COLS, KAPPA_COL, WIDTH = (8, 10), (9, 11), 12, 14


def elastica_domain_error(tip_angle: float, n: float) -> Optional[str]:
    """Why (tip_angle [rad], n) is outside the closed-form model, or None when it is inside.

    The shape without inflection (Howell's case, seed 000 eqs. A2-A7) needs 0 < theta_L and
    theta_L < phi_F = atan2(1, -n), the direction angle of F = P(-n, 1): the tip tangent has not
    turned past the load.  (theta_L = 0 is the unloaded straight wire, where n is undefined.)
    """
    if not (math.isfinite(tip_angle) and math.isfinite(n)):
        return "tip_angle and n must be finite"
    if tip_angle <= 0.0:
        return f"tip_angle {tip_angle!r} rad must be > 0 (mirror a wire bent towards -y)"
    phi_f = math.atan2(1.0, -n)
    if tip_angle >= phi_f:
        return (f"tip_angle {tip_angle!r} rad must be below the load direction "
                f"atan2(1, -n) = {phi_f!r} rad (n = {n!r})")
    return None


def elastica(theta_l: float, n: float, v: Optional[np.ndarray] = None, with_tip: bool = True) -> Elastica:
    """Howell's closed form (seed 000 A2-A9), written as functions of a curve parameter.

    With eta = sqrt(1+n^2) (A3), lambda = sin theta_L - n cos theta_L (A4), psi = atan2(1, n),
    m = t^2 = (eta+lambda)/(2 eta) = sin^2((theta_L+psi)/2) (A7; scipy's PARAMETER m = k^2),
    gamma = asin(sin(psi/2)/t) (A6), the elliptic amplitude u runs from gamma (clamp) to pi/2 (tip);
    the curve parameter v in [0, 1] is the normalised arc length s/L.  With F(u|m), E(u|m) the incomplete
    integrals and kb = K(m) - F(gamma|m) (so alpha = kb / sqrt(eta), A5, and P L^2/EI = kb^2/eta, A9):
        s/L       = (F(u) - F(gamma)) / kb
        theta     = 2 asin(t sin u) - psi
        x + n y   = 2 eta t (cos gamma - cos u) / kb        (moment balance, EI theta' = P(a-x + n(b-y)))
        n x - y   = eta (2 (E(u) - E(gamma)) - (F(u) - F(gamma))) / kb
    At u = pi/2 these are eqs. A2 (checked against them and against an independent ODE solver in
    the tests).  Derivatives with respect to (theta_L, n) are propagated in forward mode using
    dF/du = 1/Delta, dE/du = Delta, dE/dm = (E - F)/(2m),
    dF/dm = E/(2m(1-m)) - F/(2m) - sin u cos u / (2 (1-m) Delta), Delta = sqrt(1 - m sin^2 u).
    """
    # Scalars and their derivatives, as (d/dtheta_L, d/dn) pairs of floats (suffixes _t, _n).
    eta = math.hypot(1.0, n)
    eta_n = n / eta
    psi = math.atan2(1.0, n)
    psi_n = -1.0 / (eta * eta)
    half = 0.5 * (theta_l + psi)
    ch = math.cos(half)
    t = math.sin(half)
    t_t, t_n = 0.5 * ch, 0.5 * ch * psi_n
    m = t * t
    m_t, m_n = 2.0 * t * t_t, 2.0 * t * t_n
    one_m = ch * ch                         # 1 - m without cancellation
    sh = math.sin(0.5 * psi)
    sh_n = 0.5 * math.cos(0.5 * psi) * psi_n
    g = min(sh / t, 1.0)                    # sin(gamma), eq. A6
    g_t = -sh * t_t / (t * t)
    g_n = (sh_n * t - sh * t_n) / (t * t)
    gam = math.asin(g)
    cg = math.sqrt(max(1.0 - g * g, 0.0))   # cos(gamma)
    gam_t, gam_n = g_t / cg, g_n / cg

    # elliptic integrals at gamma and complete (the tip, u = pi/2), with their derivatives
    f_g = float(ellipkinc(gam, m))
    e_g = float(ellipeinc(gam, m))
    k_c = float(ellipk(m))
    e_c = float(ellipe(m))
    delta_g = math.sqrt(1.0 - m * g * g)
    fg_m = e_g / (2 * m * one_m) - f_g / (2 * m) - g * cg / (2 * one_m * delta_g)
    eg_m = (e_g - f_g) / (2 * m)
    kc_m = e_c / (2 * m * one_m) - k_c / (2 * m)
    ec_m = (e_c - k_c) / (2 * m)
    kb = k_c - f_g
    inv_kb = 1.0 / kb
    kb_t = kc_m * m_t - (gam_t / delta_g + fg_m * m_t)
    kb_n = kc_m * m_n - (gam_n / delta_g + fg_m * m_n)
    p = kb * kb / eta
    dp = np.array([2.0 * kb * kb_t / eta, 2.0 * kb * kb_n / eta - p * eta_n / eta])
    inv_e2 = 1.0 / (eta * eta)
    e2_n = 2.0 * n * inv_e2                  # d log(eta^2) / dn

    # the tip (u = pi/2, v = 1): x + n y = 2 eta t cos(gamma) / kb, n x - y = eta (2 (E - E_g) - kb) / kb
    tip = dtip = None
    if with_tip:   # (a fit without a tip observation needs neither the tip nor its derivatives)
        a_tip = 2.0 * eta * t * cg * inv_kb
        wq_tip = 2.0 * (e_c - e_g) - kb
        b_tip = eta * wq_tip * inv_kb
        tip = np.array([(a_tip + n * b_tip) * inv_e2, (n * a_tip - b_tip) * inv_e2])
        dtip = np.empty((2, 2))
        for j, (gam_d, m_d, eta_d, t_d, kb_d, n_d) in enumerate(((gam_t, m_t, 0.0, t_t, kb_t, 0.0),
                                                                (gam_n, m_n, eta_n, t_n, kb_n, 1.0))):
            dlog_kb = kb_d * inv_kb
            da = 2.0 * (eta_d * t + eta * t_d) * inv_kb * cg - 2.0 * eta * t * inv_kb * g * gam_d - dlog_kb * a_tip
            dwq = 2.0 * (ec_m * m_d - delta_g * gam_d - eg_m * m_d) - kb_d
            db = eta_d * inv_kb * wq_tip + eta * inv_kb * dwq - dlog_kb * b_tip
            dtip[0, j] = (da + n * db + n_d * b_tip) * inv_e2 - (e2_n if j else 0.0) * tip[0]
            dtip[1, j] = (n * da + n_d * a_tip - db) * inv_e2 - (e2_n if j else 0.0) * tip[1]
    out = Elastica(p=p, dp=dp, tip=tip, dtip=dtip)
    if v is None:
        return out

    # Along the curve the parameter v is the normalised arc length s/L itself: the Jacobi argument
    # F(u|m) = F(gamma|m) + v kb.  The Jacobi functions come from ctr_kinematics.beam's vectorised
    # nome series (jacobi_sn_cn_dn_eps, one implementation for both packages), referenced to the tip,
    # w = K - F(u) = kb (1 - v): with R = sn(w)/dn(w), C = cn(w)/dn(w), G = E(am w) - m sn cn/dn (w),
    # the quarter-period shift gives sin u = C, cos u = sqrt(1-m) R, Delta(u) = sqrt(1-m) sqrt(1 + m R^2),
    # F(u) = K - w and E(u) = E(m) - G, so no incomplete elliptic integral is evaluated per point.
    # Everything per point is then LINEAR in the eight functions
    #     phi = (cos u, G, v, sin u cos u / Delta, 1, sin^2 u, sin u Delta, sin u / Delta):
    # c_rel = cos gamma - cos u and wq = 2 (E(u) - E(gamma)) - (F(u) - F(gamma)) (x + n y = Ka c_rel,
    # n x - y = Kb wq), their partials in gamma and m at fixed u (DLMF 19.4), the change of arc length
    # at fixed u, dv/dq|_u = (F_m(u) m_q - F(gamma)_q - v kb_q) / kb, the tangent
    # (cos/sin of 2 asin(t sin u) = 1 - 2 m sin^2 u, 2 t sin u Delta, then turned by -psi) and the
    # curvature 2 kb t cos u, and the tangent angle's derivatives at fixed u,
    # theta_q|_u = 2 t_q sin u / Delta - psi_q.  So one (N, 8) x (8, 14) matrix product gives them
    # all.  The derivative at fixed arc length is dr/dq|_v = dr/dq|_u - tau dv/dq|_u (property
    # Elastica.dr).
    v = np.asarray(v, float)
    rr, su, gg = jacobi_sn_cn_dn_eps(kb * (1.0 - v), m)
    phi = np.empty((len(v), 8))
    cu = np.multiply(rr, ch, out=phi[:, 0])                       # cos u (ch = sqrt(1 - m))
    phi[:, 1] = gg
    phi[:, 2] = v
    delta = ch * np.sqrt(1.0 + m * rr * rr)
    np.divide(su * cu, delta, out=phi[:, 3])
    phi[:, 4] = 1.0
    np.multiply(su, su, out=phi[:, 5])
    np.multiply(su, delta, out=phi[:, 6])
    np.divide(su, delta, out=phi[:, 7])
    # the five basis functions of the position derivatives at fixed u as combinations of phi
    tb = np.zeros((8, 5))
    tb[0, 0], tb[4, 0] = -1.0, cg                                     # c_rel
    tb[4, 1] = -g                                                     # d c_rel / d gamma
    tb[1, 2], tb[2, 2], tb[4, 2] = -2.0, -kb, 2.0 * (e_c - e_g)       # wq
    tb[4, 3] = 1.0 / delta_g - 2.0 * delta_g                          # d wq / d gamma
    a_e = 1.0 / m - 1.0 / (2 * m * one_m)                             # d wq / d m (E(u) = E - G)
    tb[1, 4], tb[2, 4], tb[3, 4] = -a_e, -0.5 * kb / m, 0.5 / one_m
    tb[4, 4] = a_e * e_c - (0.5 / m) * f_g + (fg_m - 2.0 * eg_m)
    ka = 2.0 * eta * t * inv_kb
    kb_ = eta * inv_kb
    coef = np.zeros((5, 6))                   # columns X_COLS and Y_COLS: x, y and their derivatives
    coef[0, X_COLS[0]], coef[2, X_COLS[0]] = ka * inv_e2, n * kb_ * inv_e2
    coef[0, Y_COLS[0]], coef[2, Y_COLS[0]] = n * ka * inv_e2, -kb_ * inv_e2
    total = np.zeros((8, WIDTH))
    for j, (gam_d, m_d, eta_d, t_d, kb_d, n_d, e2n) in enumerate(
            ((gam_t, m_t, 0.0, t_t, kb_t, 0.0, 0.0), (gam_n, m_n, eta_n, t_n, kb_n, 1.0, e2_n))):
        dlog_kb = kb_d * inv_kb
        alpha = 2.0 * (eta_d * t + eta * t_d) * inv_kb - dlog_kb * ka     # d(x + n y) = alpha c_rel + beta c_gam
        beta = ka * gam_d
        gamma_ = eta_d * inv_kb - kb_ * dlog_kb                           # d(n x - y) = gamma wq + kb_ (...)
        cx, cy = X_COLS[1 + j], Y_COLS[1 + j]
        coef[0, cx] = (alpha - e2n * ka) * inv_e2
        coef[1, cx] = beta * inv_e2
        coef[2, cx] = (n * gamma_ + n_d * kb_ - e2n * n * kb_) * inv_e2
        coef[3, cx] = n * kb_ * gam_d * inv_e2
        coef[4, cx] = n * kb_ * m_d * inv_e2
        coef[0, cy] = (n * alpha + n_d * ka - e2n * n * ka) * inv_e2
        coef[1, cy] = n * beta * inv_e2
        coef[2, cy] = (-gamma_ + e2n * kb_) * inv_e2
        coef[3, cy] = -kb_ * gam_d * inv_e2
        coef[4, cy] = -kb_ * m_d * inv_e2
        # dv/dq_j at fixed u, with F_m(u) = E(u)/(2m(1-m)) - F(u)/(2m) - sin u cos u / (2 (1-m) Delta)
        c = DV_COLS[j]
        fm = m_d * inv_kb
        total[1, c] = -fm / (2 * m * one_m)
        total[2, c] = -fm * kb / (2 * m) - kb_d * inv_kb
        total[3, c] = -fm / (2 * one_m)
        total[4, c] = (fm * (e_c / (2 * m * one_m) - f_g / (2 * m))
                       - (gam_d / delta_g + fg_m * m_d) * inv_kb)
    total[:, :6] = tb @ coef
    cpsi, spsi = n / eta, 1.0 / eta
    total[4, COS_COL], total[5, COS_COL], total[6, COS_COL] = cpsi, -2.0 * m * cpsi, 2.0 * t * spsi
    total[4, MSIN_COL], total[5, MSIN_COL], total[6, MSIN_COL] = spsi, -2.0 * m * spsi, -2.0 * t * cpsi
    total[0, KAPPA_COL] = 2.0 * kb * t
    total[7, THQ_COLS[0]], total[7, THQ_COLS[1]], total[4, THQ_COLS[1]] = 2.0 * t_t, 2.0 * t_n, -psi_n
    out.lin = phi @ total
    out.s = v
    return out


def elastica_points(length: float, EI: float, tip_angle: float, n: float, s) -> tuple:
    """Exact elastica (seed 000 A2-A9) at arc lengths s [m]: returns (P [N], theta [rad], x [m], y [m]).

    Clamp at the origin along +x, tip load F = P (-n, 1) (Howell's sign), 0 < tip_angle < atan2(1,-n).
    This is the model that estimate_force fits; it is exposed so that it can be checked independently.
    """
    length, EI = _check_beam(length, EI)
    why = elastica_domain_error(float(tip_angle), float(n))
    if why:
        raise ValueError(why)
    s = np.asarray(s, float)
    if s.ndim != 1 or not np.all(np.isfinite(s)) or np.any(s < 0) or np.any(s > length):
        raise ValueError("s must be a 1-D array of arc lengths in [0, length]")
    el = elastica(float(tip_angle), float(n), np.clip(s / length, 0.0, 1.0))   # v = s/L
    return el.p * EI / length ** 2, np.arctan2(el.sin, el.cos), el.r[:, 0] * length, el.r[:, 1] * length
