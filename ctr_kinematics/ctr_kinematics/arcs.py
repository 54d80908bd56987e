"""Constant-curvature arc kinematics and inverse kinematics of concentric tube needles (seed 002).

Sears & Dupont, "Inverse Kinematics of Concentric Tube Steerable Needles", ICRA 2007 (seed 002).

Conventions (SI units: metres, radians, 1/m):

* An arc starts at its base frame; its tangent is the base frame's +z axis.  (kx, ky) [1/m] is the
  curvature vector of the arc expressed in that base frame (the body angular rate per unit arc length is
  u = (kx, ky, 0)).  A curvature vector along +y bends the arc towards +x; along +x it bends towards -y.
  The arc's frame is carried without twist about its tangent (it is the exponential exp(s [xi]) of the body
  twist xi = (v, w) = ((0, 0, 1), (kx, ky, 0))).
* Transforms are 4x4 homogeneous matrices mapping tip coordinates into base coordinates.
* Twists are 6-vectors ordered (v, w) as in seed 002: linear part first, angular part last.  A *spatial*
  twist V^s satisfies [V^s] = dT/dt T^-1 (seed eq. 12); the velocity of the tip point p is
  v^s + w^s x p.

Errata handled (docs/seeds.md): eq. 5 entries (2,3) and (2,4) need a minus sign; eq. 14 lacks a 1/|k|^3
prefactor; eq. 7's atan2 arguments are garbled (the inverse of eq. 3 is theta = atan2(-k_x, k_y)).  Also
found here: the third rows of eqs. 36 and 38 read (a1, a3, a3) where all three curves overlap, i.e.
(a1, a2, a3); eq. 26's screw-axis point assumes the start frame at the origin (screw_twist generalises it).  All
closed forms below are written with the smooth functions sin(x)/x, (1 - cos x)/x^2 and (x - sin x)/x^3 so
that the straight limit |k| -> 0 needs no special case and never divides by zero.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
import math
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "arc_transform",
    "tip_frame",
    "arc_jacobian",
    "needle_jacobian",
    "adjoint",
    "hat",
    "se3_exp",
    "screw_twist",
    "printed_eq5_transform",
    "Example1Needle",
    "InputCurveNeedle",
    "IKResult",
    "solve_ik",
    "sphere_path",
]


# --------------------------------------------------------------------------------------------- helpers
def _finite(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {value!r}") from exc
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


def _f1(x):
    """sin(x)/x, smooth at 0 (scalars or arrays)."""
    return np.sinc(np.asarray(x, float) / np.pi)


def _f2(x):
    """(1 - cos x)/x^2 = 0.5 (sin(x/2)/(x/2))^2, smooth at 0."""
    return 0.5 * np.sinc(np.asarray(x, float) / (2.0 * np.pi)) ** 2


def _f3(x):
    """(x - sin x)/x^3, smooth at 0 (series below |x| = 0.1, truncation error < 1e-17)."""
    x = np.asarray(x, float)
    x2 = x * x
    series = 1.0 / 6.0 - x2 / 120.0 + x2 * x2 / 5040.0 - x2 ** 3 / 362880.0
    safe = np.where(np.abs(x) < 0.1, 1.0, x)
    return np.where(np.abs(x) < 0.1, series, (safe - np.sin(safe)) / safe ** 3)


def se3_exp(V) -> np.ndarray:
    """exp([V]) for twists V = (v, w) of shape (6,) or (N, 6); returns (4, 4) or (N, 4, 4).

    R = I + f1 [w] + f2 [w]^2, p = (I + f2 [w] + f3 [w]^2) v with theta = |w| and f1 = sin/theta,
    f2 = (1 - cos)/theta^2, f3 = (theta - sin)/theta^3 (smooth at theta = 0).
    """
    V = np.asarray(V, float)
    if V.ndim == 1:
        return _se3_exp_one(V)
    v, w = V[:, :3], V[:, 3:]
    th = np.linalg.norm(w, axis=1)
    W = np.zeros((len(V), 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    W2 = W @ W
    a, b, c = _f1(th)[:, None, None], _f2(th)[:, None, None], _f3(th)[:, None, None]
    T = np.zeros((len(V), 4, 4))
    T[:, :3, :3] = np.eye(3) + a * W + b * W2
    T[:, :3, 3] = np.einsum("nij,nj->ni", np.eye(3) + b * W + c * W2, v)
    T[:, 3, 3] = 1.0
    return T


def _se3_exp_one(V: np.ndarray) -> np.ndarray:
    """se3_exp for one twist, with scalar math (the same formulas; ~10x faster than the batched path)."""
    th = math.sqrt(V[3] * V[3] + V[4] * V[4] + V[5] * V[5])
    if th < 0.1:
        t2 = th * th
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0 - t2 ** 3 / 5040.0 + t2 ** 4 / 362880.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0 - t2 ** 3 / 40320.0 + t2 ** 4 / 3628800.0
        c = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 - t2 ** 3 / 362880.0
    else:
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / (th * th)
        c = (th - math.sin(th)) / th ** 3
    W = hat(V[3:])
    W2 = W @ W
    T = np.eye(4)
    T[:3, :3] += a * W + b * W2
    T[:3, 3] = V[:3] + (b * W + c * W2) @ V[:3]
    return T


def hat(w) -> np.ndarray:
    """3x3 skew-symmetric matrix [w] with [w] a = w x a."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def adjoint(T: np.ndarray) -> np.ndarray:
    """6x6 adjoint of a 4x4 transform for twists ordered (v, w): [[R, [p] R], [0, R]] (seed eq. 16)."""
    T = np.asarray(T, dtype=float)
    R, p = T[:3, :3], T[:3, 3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[:3, 3:] = hat(p) @ R
    Ad[3:, 3:] = R
    return Ad


# --------------------------------------------------------------------------------------------- forward
def arc_transform(kx: float, ky: float, s: float) -> np.ndarray:
    """4x4 transform from an arc's base frame to its tip frame (seed 002 eq. 5, corrected).

    kx, ky [1/m]: curvature vector in the base frame; s [m]: arc length (s >= 0).
    Returns T = [[R, p], [0, 1]] with R = exp(s [(kx, ky, 0)]) and p = integral_0^s R(t) e_z dt:
    p = ((1 - cos s|k|) ky / |k|^2, -(1 - cos s|k|) kx / |k|^2, sin(s|k|) / |k|).
    Differs from the printed eq. 5: entries (2,3) and (2,4) carry a minus sign (as printed the rotation
    part is not orthogonal; see printed_eq5_transform).  |k| -> 0 gives the straight segment p = (0, 0, s)
    smoothly (no division by |k|).
    """
    kx, ky, s = _finite("kx", kx), _finite("ky", ky), _finite("s", s)
    if s < 0.0:
        raise ValueError(f"arc length s must be >= 0 [m], got {s}")
    return se3_exp(np.array([0.0, 0.0, s, kx * s, ky * s, 0.0]))


def printed_eq5_transform(kx: float, ky: float, s: float) -> np.ndarray:
    """Seed 002 eq. 5 exactly as printed (wrong signs at (2,3), (2,4)); kept only to document the erratum."""
    k = np.hypot(kx, ky)
    c, sn = np.cos(s * k), np.sin(s * k)
    return np.array([
        [(kx**2 + ky**2 * c) / k**2, kx * ky * (1 - c) / k**2, sn * ky / k, ky * (1 - c) / k**2],
        [kx * ky * (1 - c) / k**2, (ky**2 + kx**2 * c) / k**2, sn * kx / k, kx * (1 - c) / k**2],
        [-sn * ky / k, sn * kx / k, c, sn / k],
        [0.0, 0.0, 0.0, 1.0],
    ])


def _check_arcs(arcs) -> np.ndarray:
    a = np.asarray(arcs, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"arcs must be a sequence of (kx [1/m], ky [1/m], s [m]) triples, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("arcs contain NaN or infinite values")
    if np.any(a[:, 2] < 0):
        raise ValueError("arc lengths s must be >= 0 [m]")
    return a


def tip_frame(arcs: Sequence[Sequence[float]]) -> np.ndarray:
    """Tip frame of a needle made of constant-curvature arcs, T_1 T_2 ... T_n (seed 002 eq. 6).

    arcs: sequence of (kx [1/m], ky [1/m], s [m]); each arc's curvature is expressed in its own base frame,
    which is the previous arc's tip frame.  Returns the 4x4 tip transform in the needle base frame.
    """
    T = np.eye(4)
    for kx, ky, s in _check_arcs(arcs):
        T = T @ arc_transform(kx, ky, s)
    return T


# --------------------------------------------------------------------------------------------- Jacobians
def arc_jacobian(kx: float, ky: float, s: float) -> np.ndarray:
    """6x3 spatial Jacobian of one arc w.r.t. (kx, ky, s) (seed 002 eqs. 12-14, corrected).

    Column j is ((dT/dq_j) T^-1)^vee with the twist ordered (v, w), in the arc's base frame.  Units: the kx,
    ky columns are [m^2] (v rows) and [m] (w rows); the s column is [1] (v) and [1/m] (w).
    Differs from the printed eq. 14 by the missing 1/|k|^3 prefactor; written here with
    f2 = (1 - cos x)/x^2 and f3 = (x - sin x)/x^3, x = s|k|, so that it is smooth at |k| = 0:
        v_kx = (0, s^2 f2, kx s^3 f3),   w_kx = (s - ky^2 s^3 f3, kx ky s^3 f3, -ky s^2 f2)
        v_ky = (-s^2 f2, 0, ky s^3 f3),  w_ky = (kx ky s^3 f3, s - kx^2 s^3 f3, kx s^2 f2)
        v_s  = (0, 0, 1),                w_s  = (kx, ky, 0)
    """
    kx, ky, s = _finite("kx", kx), _finite("ky", ky), _finite("s", s)
    if s < 0.0:
        raise ValueError(f"arc length s must be >= 0 [m], got {s}")
    x = s * np.hypot(kx, ky)
    g2 = s * s * _f2(x)
    g3 = s ** 3 * _f3(x)
    return np.array([
        [0.0, -g2, 0.0],
        [g2, 0.0, 0.0],
        [kx * g3, ky * g3, 1.0],
        [s - ky * ky * g3, kx * ky * g3, kx],
        [kx * ky * g3, s - kx * kx * g3, ky],
        [-ky * g2, kx * g2, 0.0],
    ])


def needle_jacobian(arcs: Sequence[Sequence[float]]) -> np.ndarray:
    """6 x 3n spatial Jacobian of the tip frame w.r.t. all arc parameters (seed 002 eqs. 15-16).

    J3 = [J_a1, Ad_(T1) J_a2, ..., Ad_(T1...Tn-1) J_an], columns ordered (kx_1, ky_1, s_1, kx_2, ...);
    twists in the needle base frame, ordered (v, w).
    """
    a = _check_arcs(arcs)
    cols = []
    T = np.eye(4)
    for kx, ky, s in a:
        cols.append(adjoint(T) @ arc_jacobian(kx, ky, s))
        T = T @ arc_transform(kx, ky, s)
    return np.hstack(cols) if cols else np.zeros((6, 0))


# --------------------------------------------------------------------------------------------- screw motion
def screw_twist(Ta: np.ndarray, Tb: np.ndarray) -> tuple[np.ndarray, float]:
    """Constant spatial twist carrying frame Ta to frame Tb, and its duration (seed 002 eqs. 20-29).

    Returns (V, t_end): V = (v, w) [m/s-like, rad/s-like per unit parameter] such that exp(t_end [V]) Ta = Tb.
    For a rotation, w is a unit vector and t_end = theta_ab [rad] (eqs. 22-23, 28); for a pure translation
    V = (d, 0) and t_end = 1 (eq. 29).  Eq. 20's Cayley form [b] = (R_ab - I)(R_ab + I)^-1 is singular at
    theta_ab = pi; there the rotation axis is taken from R_ab + I instead (same screw, no division by zero).
    The point q* of eq. 26 is the screw axis point nearest the origin of the translation plane; with it the
    linear part is v = -w x q* + h w (eq. 28), exactly as printed.
    """
    Ta, Tb = np.asarray(Ta, float), np.asarray(Tb, float)
    if Ta.shape != (4, 4) or Tb.shape != (4, 4):
        raise ValueError("screw_twist needs two 4x4 transforms")
    Rab = Tb[:3, :3] @ Ta[:3, :3].T                           # eq. 21
    d = Tb[:3, 3] - Ta[:3, 3]                                  # eq. 24 (but see below: spatial twist acts on pa)
    cos_t = np.clip((np.trace(Rab) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arccos(cos_t))
    if theta < 1e-12:
        return np.concatenate([d, np.zeros(3)]), 1.0          # eq. 29
    if np.pi - theta > 1e-6:
        B = (Rab - np.eye(3)) @ np.linalg.inv(Rab + np.eye(3))  # eq. 20
        b = np.array([B[2, 1], B[0, 2], B[1, 0]])
        w = b / np.linalg.norm(b)                              # eq. 22
        theta = 2.0 * np.arctan(np.linalg.norm(b))             # eq. 23
    else:
        M = Rab + np.eye(3)                                    # = 2 w w^T at theta = pi
        j = int(np.argmax(np.diag(M)))
        w = M[:, j] / np.linalg.norm(M[:, j])
        skew = np.array([Rab[2, 1] - Rab[1, 2], Rab[0, 2] - Rab[2, 0], Rab[1, 0] - Rab[0, 1]])
        if skew @ w < 0:
            w = -w
    # The screw maps a point x to Rab (x - q) + q + h theta w.  With x = pa it must give pb:
    # pb - pa = (Rab - I)(pa - q) + h theta w.  Solving for q in the plane normal to w (eqs. 25-27 generalised
    # from pa = 0 to any pa):
    d_par = (d @ w) * w
    d_perp = d - d_par                                          # eq. 25
    h = float(d @ w) / theta                                    # eq. 27 (signed pitch)
    # (Rab - I) restricted to the plane normal to w is invertible for 0 < theta < 2 pi.
    A = (Rab - np.eye(3)) + np.outer(w, w)
    r = np.linalg.solve(A, d_perp)                             # r = pa - q, component normal to w
    q = Ta[:3, 3] - r
    v = -np.cross(w, q) + h * w                                 # eq. 28
    return np.concatenate([v, w]), theta


# --------------------------------------------------------------------------------------------- example 1
@dataclass(frozen=True)
class Example1Needle:
    """Seed 002 example 1: a balanced-stiffness pair (input curve 1) and a dominated inner tube (curve 2).

    Input-curve variables q = (khat_x1, khat_y1, l1, khat_x2, khat_y2, l2) [1/m, 1/m, m, 1/m, 1/m, m]:
    curve 1 is the pair's composite curvature (eq. 4) over its extension l1; curve 2 is the inner tube,
    straight over its proximal part and of curvature khat_2 over its distal length l21, extended to l2.
    stiffness_ratio = K1hat / K2hat (composite pair stiffness over inner tube stiffness).
    Arcs (eqs. 30-31): s1 = max(0, l2 - l21), s2 = l1 - s1, s3 = l2 - l1, with
    kappa_1 = c1 khat_1, kappa_2 = c1 khat_1 + c2 khat_2, kappa_3 = khat_2, c_i = K_i/(K1 + K2).
    The map is valid only while s2 >= 0 and s3 >= 0 (inner curve starts inside the pair and the inner tube
    extends beyond it); outside that, ValueError.
    """

    l21: float = 0.02
    stiffness_ratio: float = 10.0

    @property
    def c1(self) -> float:
        return self.stiffness_ratio / (1.0 + self.stiffness_ratio)

    @property
    def c2(self) -> float:
        return 1.0 / (1.0 + self.stiffness_ratio)

    def arcs(self, q) -> np.ndarray:
        """The three needle arcs (kx, ky, s) of eqs. 30-31 for input-curve variables q (see class doc)."""
        q = np.asarray(q, float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError("q must be 6 finite numbers (khat_x1, khat_y1, l1, khat_x2, khat_y2, l2)")
        k1, l1, k2, l2 = q[0:2], q[2], q[3:5], q[5]
        s1 = max(0.0, l2 - self.l21)
        s2 = l1 - s1
        s3 = l2 - l1
        if s2 < 0 or s3 < 0:
            raise ValueError(f"example-1 arc map needs 0 <= l2 - l21 <= l1 <= l2 [m]; got l1={l1}, l2={l2}")
        ka = self.c1 * k1
        kb = self.c1 * k1 + self.c2 * k2
        return np.array([[ka[0], ka[1], s1], [kb[0], kb[1], s2], [k2[0], k2[1], s3]])

    def jacobian(self, q) -> np.ndarray:
        """9x6 Jacobian J2 = d(arcs)/dq of eq. 31/32 (U the unit step of l2 - l21)."""
        q = np.asarray(q, float)
        U = 1.0 if q[5] - self.l21 > 0 else 0.0
        J = np.zeros((9, 6))
        J[0, 0] = J[1, 1] = self.c1
        J[2, 5] = U
        J[3, 0] = J[4, 1] = self.c1
        J[3, 3] = J[4, 4] = self.c2
        J[5, 2], J[5, 5] = 1.0, -U
        J[6, 3] = J[7, 4] = 1.0
        J[8, 2], J[8, 5] = -1.0, 1.0
        return J

    def tip(self, q) -> np.ndarray:
        return tip_frame(self.arcs(q))

    def constraint_gradient(self, q, k1_des: float, k2_act: float) -> np.ndarray:
        """Gradient of eq. 33, h = (|khat_1|^2 - k1_des^2)^2 + (|khat_2|^2 - k2_act^2)^2 (k in [1/m])."""
        return InputCurveNeedle.constraint_gradient(q, (k1_des, k2_act))


@dataclass(frozen=True)
class InputCurveNeedle:
    """General mapping #2 of seed 002 (Sec. II-B): m input curves -> needle arcs, for any extensions.

    Curve i (outermost first) has composite stiffness stiffness[i] (K-hat_i [N m^2], a balanced pair's
    K1 + K2 or a single tube's EI), is straight over its proximal part and has the input curvature
    (khat_x, khat_y)_i [1/m] over its distal curved_length[i] [m] (None or inf: curved along its whole
    length).  Variables q = (khat_x1, khat_y1, l1, ..., khat_xm, khat_ym, lm), l_i the extension [m].
    The needle is cut at the 2m points {max(0, l_i - curved_length_i), l_i} sorted along s; on every interval
    the curvature is eq. 1 over the curves present, kappa = sum_(curved) K_i khat_i / sum_(present) K_i.
    This reproduces eqs. 30-31 (example 1) and eqs. 34-39 (example 2, all three configurations) with
    zero-length arcs where points coincide; always 2m arcs, so J2 has a fixed shape.  (Printed eqs. 36 and
    38 show the third row as (a1, a3, a3); over that arc all three curves are curved, so it is (a1, a2, a3).)
    """

    stiffness: tuple
    curved_length: tuple

    def _points(self, q):
        q = np.asarray(q, float)
        m = len(self.stiffness)
        if q.shape != (3 * m,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be {3 * m} finite numbers (khat_x, khat_y, l per curve)")
        ls = q[2::3]
        if np.any(ls < 0):
            raise ValueError("extensions l_i must be >= 0 [m]")
        cl = np.array([np.inf if c is None else c for c in self.curved_length], float)
        starts = np.maximum(0.0, ls - cl)
        pts = np.concatenate([starts, ls])
        # d(point)/d(l_i): 1 for the ends, U(l_i - curved_length_i) for the starts of the curved parts
        dpts = np.concatenate([(ls - cl > 0).astype(float), np.ones(m)])
        owner = np.concatenate([np.arange(m), np.arange(m)])
        order = np.argsort(pts, kind="stable")
        return q, ls, starts, pts[order], dpts[order], owner[order]

    def _coefficients(self, q):
        q, ls, starts, pts, dpts, owner = self._points(q)
        K = np.asarray(self.stiffness, float)
        lo = np.concatenate([[0.0], pts[:-1]])
        C = np.zeros((len(pts), len(K)))                 # kappa_k = sum_i C[k, i] khat_i
        for k in range(len(pts)):
            mid_lo, mid_hi = lo[k], pts[k]
            present = ls >= mid_hi
            if mid_hi <= mid_lo:                          # zero-length arc: use the next interval's curves
                present = ls > mid_lo
            if not np.any(present):
                continue
            curved = present & (starts <= mid_lo)
            C[k, curved] = K[curved] / K[present].sum()
        return q, C, pts, lo, dpts, owner

    def arcs(self, q) -> np.ndarray:
        """The 2m needle arcs (kx, ky, s) for the variables q."""
        q, C, pts, lo, _, _ = self._coefficients(q)
        kx, ky = C @ q[0::3], C @ q[1::3]
        return np.stack([kx, ky, pts - lo], axis=1)

    def jacobian(self, q) -> np.ndarray:
        """J2 = d(arcs.ravel())/dq (6m x 3m), eq. 11 (piecewise constant; one-sided where points tie)."""
        q, C, pts, lo, dpts, owner = self._coefficients(q)
        n, m = len(pts), len(self.stiffness)
        J = np.zeros((3 * n, 3 * m))
        for k in range(n):
            J[3 * k, 0::3] = C[k]
            J[3 * k + 1, 1::3] = C[k]
            J[3 * k + 2, 3 * owner[k] + 2] += dpts[k]
            if k > 0:
                J[3 * k + 2, 3 * owner[k - 1] + 2] -= dpts[k - 1]
        return J

    def tip(self, q) -> np.ndarray:
        return tip_frame(self.arcs(q))

    @staticmethod
    def constraint_gradient(q, k_des, gaps=None, lambdas=None) -> np.ndarray:
        """Gradient of eq. 40: sum_i (|khat_i|^2 - k_des_i^2)^2 + sum_j (l_(j+1) - l_j - lambda_j)^2.

        k_des: desired/actual curvature magnitude per curve [1/m]; lambdas [m]: the telescoping gaps (eq. 40's
        lambda_1, lambda_2), or None to leave the extensions free (eq. 33 is the case m = 2 without gaps).
        """
        q = np.asarray(q, float)
        g = np.zeros_like(q)
        for i, kd in enumerate(k_des):
            e = q[3 * i] ** 2 + q[3 * i + 1] ** 2 - kd ** 2
            g[3 * i] += 4 * e * q[3 * i]
            g[3 * i + 1] += 4 * e * q[3 * i + 1]
        if lambdas is not None:
            for j, lam in enumerate(lambdas):
                e = q[3 * (j + 1) + 2] - q[3 * j + 2] - lam
                g[3 * (j + 1) + 2] += 2 * e
                g[3 * j + 2] -= 2 * e
        return g


# --------------------------------------------------------------------------------------------- IK
@dataclass
class IKResult:
    """Result of solve_ik: q (final variables), tip (4x4), position_error [m], converged, iterations."""

    q: np.ndarray
    tip: np.ndarray
    position_error: float
    converged: bool
    iterations: int


def solve_ik(
    forward: Callable[[np.ndarray], np.ndarray],
    arcs_jacobian: Callable[[np.ndarray], np.ndarray],
    q0,
    target: np.ndarray,
    *,
    task: str = "position",
    constraint_gradient: Callable[[np.ndarray], np.ndarray] | None = None,
    gain: float = 1.0,
    null_gain: float = 1.0,
    scales=None,
    tol: float = 1e-9,
    constraint_tol: float | None = None,
    max_iterations: int = 200,
) -> IKResult:
    """Pseudo-inverse inverse kinematics with null-space constraint gradients (seed 002 eqs. 17-19).

    forward(q) -> arcs (n x 3 array of (kx, ky, s)); arcs_jacobian(q) -> J2 = d(arcs.ravel())/dq (3n x m).
    target: a 3-vector tip position [m] (task="position") or a 4x4 tip frame (task="pose"), in the needle
    base frame.  Each update is dq = J^+ V + (J^+ J - I) grad h (eq. 18) with J^+ = J^T (J J^T)^-1 (a
    damped least-squares fallback near singularities), grad h from constraint_gradient (eq. 19; it is
    scaled by null_gain, and (J^+ J - I) grad h is a descent direction of h in the self-motion manifold).
    For "pose", V is the constant spatial screw twist from the current to the target frame (eqs. 20-29),
    times its duration, re-evaluated from the current frame at every step (closed loop); for "position",
    V is the tip-point velocity (rows [I, -[p]] of the spatial twist).  The paper integrates eq. 18 open loop
    and then keeps going with V = 0 until the constraints converge; re-evaluating V from the current frame
    removes the integration drift so that the goal is met to `tol` [m] (and [rad] for "pose").
    scales: optional per-variable scale D (e.g. 1/L for curvatures [1/m], L for lengths [m]); the
    pseudo-inverse is then taken of J D and dq = D (J D)^+ V (a weighted minimum norm, which keeps mixed
    units from favouring one kind of variable; None is the seed's plain pseudo-inverse).
    With constraint_tol, as in the paper (Sec. IV-A), iterations continue after the goal is reached until the
    self-motion step (scaled, max norm) is below constraint_tol, i.e. the constraints have converged as far
    as the self-motion manifold allows (None: stop as soon as the goal is met).  The gradient's scale sets
    the self-motion rate: a Hessian of h of about 1/2 in the scaled variables contracts by half per step.
    Returns IKResult; converged is False if a criterion is not met within max_iterations.
    """
    if task not in ("position", "pose"):
        raise ValueError(f"task must be 'position' or 'pose', got {task!r}")
    q = np.array(q0, dtype=float)
    target = np.asarray(target, dtype=float)
    if task == "position" and target.shape != (3,):
        raise ValueError("position target must be a 3-vector [m]")
    if task == "pose" and target.shape != (4, 4):
        raise ValueError("pose target must be a 4x4 transform")
    if not np.all(np.isfinite(target)) or not np.all(np.isfinite(q)):
        raise ValueError("q0 and target must be finite")

    err = functools.partial(_tip_error, target, task)
    it = 0
    T = tip_frame(forward(q))
    pe, e = err(T)
    D = np.ones(q.size) if scales is None else np.asarray(scales, float)
    ctol = np.inf if constraint_tol is None else float(constraint_tol)
    null_norm = np.inf if (constraint_gradient is not None and constraint_tol is not None) else 0.0
    while (e > tol or null_norm > ctol) and it < max_iterations:
        it += 1
        J, V = _task_jacobian_and_velocity(forward, arcs_jacobian, q, T, target, task, gain)
        dq, dq_null, norm = _ik_step(J, V, D, q, constraint_gradient, null_gain)
        if norm is not None:
            null_norm = norm
        q, T, pe, e = _line_search(forward, err, q, dq, dq_null, e, tol)
    return IKResult(q=q, tip=T, position_error=float(pe), converged=bool(e <= tol and null_norm <= ctol),
                    iterations=it)


def _tip_error(target: np.ndarray, task: str, T: np.ndarray) -> tuple:
    """(position error [m], the error solve_ik stops on: the position's, or for "pose" the larger of it and the
    rotation angle [rad] from the tip frame T to the target)."""
    p = T[:3, 3]
    pe = np.linalg.norm((target if task == "position" else target[:3, 3]) - p)
    if task == "pose":
        Rerr = target[:3, :3] @ T[:3, :3].T
        ang = np.arccos(np.clip((np.trace(Rerr) - 1) / 2, -1, 1))
        return pe, max(pe, ang)
    return pe, pe


def _task_jacobian_and_velocity(forward, arcs_jacobian, q, T, target, task: str, gain: float) -> tuple:
    """(J, V) of one solve_ik step at q (tip frame T, needle base frame): J32 = J3 J2 (eq. 17), for "position"
    its tip-point rows [I, -[p]] and V = gain (target - p) [m]; for "pose" V = gain times the constant spatial
    screw twist from T to the target (eqs. 20-29) times its duration."""
    arcs = forward(q)
    J = needle_jacobian(arcs) @ arcs_jacobian(q)           # J32 = J3 J2 (eq. 17)
    if task == "position":
        J = np.hstack([np.eye(3), -hat(T[:3, 3])]) @ J
        V = gain * (target - T[:3, 3])
    else:
        Vs, t_end = screw_twist(T, target)
        V = gain * Vs * t_end
    return J, V


def _ik_step(J, V, D, q, constraint_gradient, null_gain: float) -> tuple:
    """(dq, dq_null, the scaled self-motion step's max norm or None without constraints) of eq. 18:
    dq = D (J D)^+ V with (J D)^+ = (J D)^T ((J D)(J D)^T + lam I)^-1 (lam 1e-12 of the trace: damped least
    squares near singularities), dq_null = D null_gain ((J D)^+ (J D) - I) D grad h (eq. 19)."""
    Js = J * D
    JJt = Js @ Js.T
    lam = 1e-12 * np.trace(JJt)
    Jp = Js.T @ np.linalg.inv(JJt + lam * np.eye(JJt.shape[0]))
    dq = D * (Jp @ V)
    if constraint_gradient is None:
        return dq, np.zeros(q.size), None
    dn = null_gain * ((Jp @ Js - np.eye(q.size)) @ (D * constraint_gradient(q)))
    return dq, D * dn, float(np.max(np.abs(dn)))             # scaled self-motion step


def _line_search(forward, err, q, dq, dq_null, e: float, tol: float) -> tuple:
    """(q, T, position error, error) after the step: the task step halved until the forward map is valid and the
    error decreases or stays within tol; the self-motion step is taken whole (first order it does not move the
    tip; its second-order effect is corrected by the next task step).  ValueError when no step is valid."""
    alpha = 1.0
    while True:
        try:
            qn = q + alpha * dq + dq_null
            Tn = tip_frame(forward(qn))
            pen, en = err(Tn)
            if en <= max(e, tol) or alpha < 1e-3:
                break
        except ValueError:
            pass
        alpha *= 0.5
        if alpha < 1e-6:
            raise ValueError("solve_ik: step left the forward map's domain; target unreachable from q0")
    return qn, Tn, pen, en


def sphere_path(center, radius: float, n: int = 20, polar=(0.2, 0.6), azimuth=(0.0, 1.5)) -> np.ndarray:
    """n points [m] on a sphere (centre [m], radius [m]) along a polar/azimuth sweep [rad], for example 1."""
    center = np.asarray(center, float)
    if center.shape != (3,) or radius <= 0 or n < 1:
        raise ValueError("sphere_path needs a 3-vector centre, radius > 0 [m] and n >= 1")
    t = np.linspace(0.0, 1.0, n)
    th = polar[0] + (polar[1] - polar[0]) * t
    ph = azimuth[0] + (azimuth[1] - azimuth[0]) * t
    return center + radius * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)], axis=1)
