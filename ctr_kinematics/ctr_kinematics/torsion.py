"""Torsional kinematics of concentric tube robots (seed 001: Dupont, Lock & Butler, ICRA 2009).

Conventions (SI units: m, rad, N, N m^2):

* Tubes are numbered from the outermost (index 0 here, tube 1 in the paper) inwards.  Every tube starts at
  arc length s = 0 at the robot base and ends at s = tube.length.
* Base frame: z is the insertion direction (the common tangent at s = 0).  Along the backbone we use the
  twist-free reference frame F0(s) of seed eq. 4 (its body angular rate has no z component) which coincides
  with the base frame at s = 0.  theta_i(s) [rad] is the angle about the backbone tangent from F0(s) to tube
  i's material frame, positive counter-clockwise about +z; base_angles are theta_i(0).
* Each tube's precurvature is (0, kappa, 0) [1/m] in its own material frame (constant along the tube): with
  theta = 0 a lone tube bends towards +x of the base frame (arcs.arc_transform convention).
* Bending stiffness k_ix = k_iy = EI [N m^2] (Tube.stiffness); torsional stiffness GJ = EI / (1 + nu)
  (seed eq. 20 is printed inverted; the correct ratio for a tube is EI/GJ = 1 + nu, docs/seeds.md).
* Twist rates u_iz = d theta_i / ds [rad/m]; at each tube's distal end its torsional moment vanishes,
  u_iz(L_i) = 0 (eqs. 54-55, applied at each tube's own end).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.integrate import solve_bvp
from scipy.optimize import brentq
from scipy.special import ellipj

from .arcs import _finite as _real
from .arcs import se3_exp, tip_frame

__all__ = [
    "Tube",
    "TorsionSolution",
    "PairDesign",
    "two_tube_tip_twists",
    "two_tube_base_twist",
    "snap_through_possible",
    "check_pair",
    "seed000_stiffness_ratio",
    "solve_tubes",
    "rigid_tip",
    "table1_tubes",
    "TABLE1_BASE_ANGLES",
    "MAX_L_SQRT_C",
]

#: Largest L*sqrt(c) accepted by two_tube_tip_twists: beyond it the outermost solutions lie so close to
#: alpha(L) = 0 (mod 2 pi) that the elliptic parameter m = cos^2(alpha(L)/2) is within 1e-8 of 1 and double
#: precision can no longer resolve eq. 63 to 1e-9 rad.
MAX_L_SQRT_C = 10.0


def _check_nu(nu) -> float:
    nu = _real("nu (Poisson's ratio)", nu)
    if not -1.0 < nu <= 0.5:
        raise ValueError(f"nu (Poisson's ratio) must be in (-1, 0.5], got {nu}")
    return nu


# ------------------------------------------------------------------------------------------------- tubes
@dataclass(frozen=True)
class Tube:
    """One precurved tube.

    stiffness: bending stiffness E I [N m^2] (> 0); the torsional stiffness follows as G J = E I / (1 + nu)
    with the nu passed to the solver.  curvature: precurvature kappa [1/m] (the material-frame curvature
    vector is (0, kappa, 0), constant along the tube; kappa may be 0).  length: [m] (> 0), measured from the
    base s = 0.
    """

    stiffness: float
    curvature: float
    length: float

    def __post_init__(self):
        st = _real("stiffness (EI) [N m^2]", self.stiffness)
        cu = _real("curvature [1/m]", self.curvature)
        le = _real("length [m]", self.length)
        if st <= 0:
            raise ValueError(f"stiffness (EI) must be > 0 [N m^2], got {st}")
        if le <= 0:
            raise ValueError(f"length must be > 0 [m], got {le}")
        object.__setattr__(self, "stiffness", st)
        object.__setattr__(self, "curvature", cu)
        object.__setattr__(self, "length", le)

    @staticmethod
    def second_moment(outer_diameter: float, inner_diameter: float = 0.0) -> float:
        """Area moment of an annulus, I = pi (OD^4 - ID^4) / 64 [m^4]; ID = 0 for a solid wire."""
        od = _real("outer diameter [m]", outer_diameter)
        idi = _real("inner diameter [m]", inner_diameter)
        if od <= 0 or idi < 0 or idi >= od:
            raise ValueError(f"need outer diameter > inner diameter >= 0 [m], got OD={od}, ID={idi}")
        return np.pi * (od ** 4 - idi ** 4) / 64.0

    @classmethod
    def from_geometry(cls, youngs_modulus: float, outer_diameter: float, inner_diameter: float,
                      curvature: float, length: float) -> "Tube":
        """Tube with EI = E pi (OD^4 - ID^4)/64; E [Pa], diameters [m], curvature [1/m], length [m]."""
        E = _real("Young's modulus [Pa]", youngs_modulus)
        if E <= 0:
            raise ValueError(f"Young's modulus must be > 0 [Pa], got {E}")
        return cls(E * cls.second_moment(outer_diameter, inner_diameter), curvature, length)


def _check_tubes(tubes, base_angles):
    tubes = list(tubes)
    if not tubes or not all(isinstance(t, Tube) for t in tubes):
        raise ValueError("tubes must be a non-empty sequence of Tube")
    ang = np.asarray(base_angles, dtype=float)
    if ang.shape != (len(tubes),):
        raise ValueError(f"base_angles must have one angle [rad] per tube ({len(tubes)}), got shape {ang.shape}")
    if not np.all(np.isfinite(ang)):
        raise ValueError("base_angles must be finite [rad]")
    return tubes, ang


def _segments(tubes):
    """Breakpoints 0 = b0 < b1 < ... (the distinct tube ends) and the tube indices present in each."""
    ends = np.unique([t.length for t in tubes])
    b = np.concatenate([[0.0], ends])
    present = [[i for i, t in enumerate(tubes) if t.length >= b[k + 1]] for k in range(len(ends))]
    return b, present


# ------------------------------------------------------------------------------------------------- two tubes
def _cd(u: float, m):
    sn, cn, dn, _ = ellipj(u, m)
    return cn / dn


def two_tube_base_twist(alpha_L, L_sqrt_c: float):
    """alpha(0) [rad] that produces the tip twist alpha(L) [rad] for two tubes (seed 001 eq. 63, signed).

    alpha = theta_2 - theta_1 is the relative twist of the inner tube against the outer one; the twist obeys
    alpha'' = c sin(alpha) (eq. 56) with alpha'(L) = 0.  Writing beta = alpha - pi (a pendulum released from
    rest at beta(L)), the signed solution is
        cos(alpha(s)/2) = cos(alpha(L)/2) cd((L - s) sqrt(c) | cos^2(alpha(L)/2)),   cd = cn/dn,
    whose square is eq. 62 (dn identity 1 - m cd^2 = (1 - m)/dn^2); eq. 62/63 as printed fixes alpha(0) only
    up to alpha vs 2 pi - alpha.  alpha(s) stays in the same 2 pi branch (2 pi k, 2 pi (k + 1)) as alpha(L).
    Accepts arrays for alpha_L.
    """
    aL = np.asarray(alpha_L, dtype=float)
    u = _real("L_sqrt_c", L_sqrt_c)
    k = np.floor(aL / (2 * np.pi))
    x = aL - 2 * np.pi * k - np.pi                      # beta(L) in [-pi, pi)
    sb = np.sin(x / 2.0)
    s0 = sb * _cd(u, sb * sb)                            # sin(beta(0)/2)
    return 2.0 * np.arcsin(np.clip(s0, -1.0, 1.0)) + np.pi + 2 * np.pi * k


def two_tube_tip_twists(alpha0: float, L_sqrt_c: float) -> np.ndarray:
    """Every tip twist alpha(L) [rad] of two constant-curvature tubes for base twist alpha(0) [rad] (eq. 63).

    L_sqrt_c = L sqrt(c) [1], c = (1 + nu) kappa_1 kappa_2 [1/m^2] (eq. 56), 0 <= L_sqrt_c <= MAX_L_SQRT_C.
    Solves the signed form of eq. 63 (see two_tube_base_twist) with scipy.special.ellipj: in
    beta = alpha - pi, sin(beta(0)/2) = sin(beta(L)/2) cd(L sqrt(c) | sin^2(beta(L)/2)).  Roots are
    bracketed on a grid in the elliptic parameter m = cos^2(alpha(L)/2) (dense near m = 0 and m = 1) and
    refined with brentq to machine precision.  Returns the sorted array of all solutions in alpha(0)'s 2 pi
    branch: one for L sqrt(c) < pi/2, up to 3 for pi/2 < L sqrt(c) <= 3 pi/2, up to 5 for
    3 pi/2 < L sqrt(c) <= 5 pi/2 (the paper's "four solutions" there are four new ones, five in all).
    Solutions exactly at a fold (double roots at the critical alpha(0)) may be missed; they are measure zero.
    """
    a0 = _real("alpha0 [rad]", alpha0)
    u = _real("L_sqrt_c", L_sqrt_c)
    if not 0.0 <= u <= MAX_L_SQRT_C:
        raise ValueError(f"L_sqrt_c must be in [0, {MAX_L_SQRT_C}], got {u}")
    k = np.floor(a0 / (2 * np.pi))
    b0 = a0 - 2 * np.pi * k - np.pi                     # beta(0) in [-pi, pi)
    if u == 0.0 or b0 == -np.pi:
        return np.array([a0])                           # no coupling, or alpha(0) = 0 mod 2 pi: untwisted only
    target = np.sin(b0 / 2.0)

    def g(x):
        sb = np.sin(x / 2.0)
        return sb * _cd(u, sb * sb) - target

    m1 = np.logspace(-16, 0, 400)                       # 1 - m, dense towards m = 1
    m = np.unique(np.concatenate([np.logspace(-16, 0, 400), 1.0 - m1, np.linspace(0, 1, 1200)]))
    m = m[(m >= 0) & (m < 1)]
    half = 2.0 * np.arcsin(np.sqrt(m))
    xs = np.unique(np.concatenate([-half, half]))
    gs = g(xs)
    roots = []
    for i in range(len(xs)):
        if gs[i] == 0.0:
            roots.append(xs[i])
        elif i + 1 < len(xs) and gs[i] * gs[i + 1] < 0.0:
            roots.append(brentq(g, xs[i], xs[i + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps))
    return np.sort(np.asarray(roots) + np.pi + 2 * np.pi * k)


def snap_through_possible(L_sqrt_c: float) -> bool:
    """True if a two-tube pair can snap through: L sqrt(c) > pi/2 (seed 001 eq. 66 and Sec. IV).

    L_sqrt_c [1] >= 0.  At and below pi/2 eq. 63 has exactly one alpha(L) for every alpha(0).
    """
    u = _real("L_sqrt_c", L_sqrt_c)
    if u < 0:
        raise ValueError(f"L_sqrt_c must be >= 0, got {u}")
    return bool(u > np.pi / 2.0)


@dataclass(frozen=True)
class PairDesign:
    """Design figures of a tube pair (see check_pair)."""

    stiffness_ratio: float          # EI_outer / EI_inner [1]
    c: float                        # (1 + nu) |kappa_outer kappa_inner| [1/m^2], eq. 56
    L_sqrt_c: float                 # [1]
    snap_through: bool              # L sqrt(c) > pi/2 (eq. 66)
    curvature_deviation: float      # worst-case |u - u_outer_hat| / max(|kappa|) over relative rotation [1]
    dominance_tolerance: float      # the bound on curvature_deviation used [1]
    dominance_threshold: float      # the stiffness ratio at which curvature_deviation == tolerance [1]
    dominating: bool


def check_pair(outer: Tube, inner: Tube, length: float | None = None, nu: float = 0.3,
               dominance_tolerance: float = 0.05) -> PairDesign:
    """Check a tube pair for snap-through (seed 001) and for dominating stiffness (seed 000 Assumption 2).

    length [m]: overlap length L for eq. 66 (default: the shorter tube).  c = (1 + nu)|k1 k2| (eq. 56; a
    negative product is the same pair with one tube turned by pi).  Dominating stiffness (Sears & Dupont
    2006, seed 002 Sec. II: "bending stiffness ratio very large") is made quantitative here: by eq. 7 the
    combined curvature of the overlapping pair deviates from the outer tube's precurvature by
    K_in |R u_in_hat - u_out_hat| / (K_out + K_in), at worst (|k_out| + |k_in|) / (1 + ratio); the pair
    dominates if that worst case, relative to max(|k_out|, |k_in|), is <= dominance_tolerance (default 5 %).
    For a straight inner member this is ratio >= 1/tol - 1 = 19; seed 000's pairs (ratios 58, 62) pass.
    """
    if not isinstance(outer, Tube) or not isinstance(inner, Tube):
        raise ValueError("check_pair needs two Tube objects")
    nu = _check_nu(nu)
    L = min(outer.length, inner.length) if length is None else _real("length [m]", length)
    if L <= 0:
        raise ValueError(f"length must be > 0 [m], got {L}")
    tol = _real("dominance_tolerance", dominance_tolerance)
    if not 0 < tol < 1:
        raise ValueError(f"dominance_tolerance must be in (0, 1), got {tol}")
    ratio = outer.stiffness / inner.stiffness
    c = (1.0 + nu) * abs(outer.curvature * inner.curvature)
    lsc = L * np.sqrt(c)
    ka, kb = abs(outer.curvature), abs(inner.curvature)
    kmax = max(ka, kb)
    spread = (ka + kb) / kmax if kmax > 0 else 0.0     # worst |R u_in - u_out| / kmax
    deviation = spread / (1.0 + ratio)
    threshold = spread / tol - 1.0
    return PairDesign(float(ratio), float(c), float(lsc), snap_through_possible(lsc), float(deviation), tol,
                      float(threshold), bool(deviation <= tol))


def seed000_stiffness_ratio(outer_od: float, outer_id: float, inner_od: float, inner_id: float = 0.0) -> float:
    """Stiffness ratio as seed 000 Sec. 2.2 computes it: I_outer / I_inner (same material), I = pi (OD^4-ID^4)/64.

    With the seed's dimensions: angle tube 0.55/0.25 mm over the 0.2/0.1 mm inner tube gives 58.4 ("58");
    the 0.2/0.1 mm stent-pushing tube over the 0.07 mm guide wire gives 62.5 ("62").  (The angle tube over
    the bare wire would be 3648.)  Diameters [m].
    """
    return Tube.second_moment(outer_od, outer_id) / Tube.second_moment(inner_od, inner_id)


# ------------------------------------------------------------------------------------------------- n tubes
@dataclass
class TorsionSolution:
    """Solution of the torsionally compliant model (solve_tubes).

    tip_position [m] (base frame), tip_rotation (3x3, tip frame F0(L) in the base frame: z the tangent),
    tip_twists [rad]: theta_i(L_i), each tube's angle at its own distal end measured from F0 (tube order as
    given).  base_angles [rad], nu, tubes, breakpoints [m] (segment ends), converged, and the internal
    solve_bvp result (for warm starts and for twist()).
    """

    tip_position: np.ndarray
    tip_rotation: np.ndarray
    tip_twists: np.ndarray
    base_angles: np.ndarray
    nu: float
    tubes: tuple
    breakpoints: np.ndarray
    converged: bool
    _bvp: object = field(repr=False, default=None)
    _layout: tuple = field(repr=False, default=())

    def twist(self, s) -> tuple[np.ndarray, np.ndarray]:
        """(theta [rad], u_z [rad/m]) of every tube at arc lengths s [m] (shape (n, len(s))); NaN beyond a tube's
        end."""
        s = np.atleast_1d(np.asarray(s, float))
        b, present, offs, scale = self._layout
        n = len(self.tubes)
        th = np.full((n, s.size), np.nan)
        uz = np.full((n, s.size), np.nan)
        if np.any((s < 0) | (s > b[-1])):
            raise ValueError(f"s must lie in [0, {b[-1]}] m")
        seg = np.clip(np.searchsorted(b, s, side="right") - 1, 0, len(b) - 2)
        for k in range(len(b) - 1):
            sel = seg == k
            if not np.any(sel):
                continue
            Y = self._bvp.sol((s[sel] - b[k]) / (b[k + 1] - b[k]))
            for j, i in enumerate(present[k]):
                th[i, sel] = Y[offs[k] + 2 * j]
                uz[i, sel] = Y[offs[k] + 2 * j + 1] / scale
        return th, uz


def _bending(theta, K, kap):
    """Weights w_j = K_j kappa_j / sum K and F0 curvature (u_x, u_y) = sum w_j (-sin th_j, cos th_j) (eq. 52)."""
    w = K * kap / K.sum()
    ux = -(w[:, None] * np.sin(theta)).sum(axis=0)
    uy = (w[:, None] * np.cos(theta)).sum(axis=0)
    return w, ux, uy


class _System:
    """Multi-segment BVP: each segment between tube ends mapped to tau in [0, 1], all stacked in one state."""

    def __init__(self, tubes, base_angles, nu):
        self.tubes = tubes
        self.psi = base_angles
        self.g = 1.0 + nu                                  # EI/GJ (eq. 20 corrected)
        self.b, self.present = _segments(tubes)
        sizes = [2 * len(p) for p in self.present]
        self.offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.N = int(self.offs[-1])
        self.scale = float(self.b[-1])                     # second state is z = scale * u_z (dimensionless)
        self.K = np.array([t.stiffness for t in tubes])
        self.kap = np.array([t.curvature for t in tubes])
        self._bc_jac = self._make_bc_jac()

    def fun(self, tau, Y):
        out = np.empty_like(Y)
        for k, idx in enumerate(self.present):
            h = self.b[k + 1] - self.b[k]
            o = self.offs[k]
            n2 = 2 * len(idx)
            th = Y[o:o + n2:2]
            out[o:o + n2:2] = (h / self.scale) * Y[o + 1:o + n2:2]
            if len(idx) > 1:
                # du_iz/ds = (1 + nu) kappa_i u_ix, u_ix = cos(th_i) u_x + sin(th_i) u_y
                #          = sum_j w_j sin(theta_i - theta_j)  (eqs. 50, 52)
                c, sn = np.cos(th), np.sin(th)
                w = self.K[idx] * self.kap[idx] / self.K[idx].sum()
                ux, uy = -(w @ sn), w @ c
                du = (self.g * self.kap[idx])[:, None] * (c * ux + sn * uy)
                out[o + 1:o + n2:2] = (h * self.scale) * du
            else:
                out[o + 1:o + n2:2] = 0.0
        return out

    def fun_jac(self, tau, Y):
        J = np.zeros((self.N, self.N, Y.shape[1]))
        for k, idx in enumerate(self.present):
            h = self.b[k + 1] - self.b[k]
            o = self.offs[k]
            n = len(idx)
            for j in range(n):
                J[o + 2 * j, o + 2 * j + 1, :] = h / self.scale
            if n > 1:
                th = Y[o:o + 2 * n:2]
                w, _, _ = _bending(th, self.K[idx], self.kap[idx])
                C = np.cos(th[:, None, :] - th[None, :, :])  # (n, n, M)
                gk = self.g * self.kap[idx] * self.scale
                for i in range(n):
                    row = o + 2 * i + 1
                    for m in range(n):
                        J[row, o + 2 * m, :] = -h * gk[i] * w[m] * C[i, m]
                    J[row, o + 2 * i, :] += h * gk[i] * (w[:, None] * C[i]).sum(axis=0)
        return J

    def _make_bc_jac(self):
        rows_a, rows_b = [], []
        N = self.N
        # base angles: theta_i(0) of segment 0
        for j in range(len(self.present[0])):
            ra, rb = np.zeros(N), np.zeros(N)
            ra[2 * j] = 1.0
            rows_a.append(ra), rows_b.append(rb)
        for k in range(len(self.present)):
            idx = self.present[k]
            nxt = self.present[k + 1] if k + 1 < len(self.present) else []
            for j, i in enumerate(idx):
                if i in nxt:
                    jn = nxt.index(i)
                    for comp in (0, 1):                    # continuity of theta and u_z across the tube end
                        ra, rb = np.zeros(N), np.zeros(N)
                        rb[self.offs[k] + 2 * j + comp] = 1.0
                        ra[self.offs[k + 1] + 2 * jn + comp] = -1.0
                        rows_a.append(ra), rows_b.append(rb)
                else:                                      # tube i ends here: u_iz(L_i) = 0 (eq. 55)
                    ra, rb = np.zeros(N), np.zeros(N)
                    rb[self.offs[k] + 2 * j + 1] = 1.0
                    rows_a.append(ra), rows_b.append(rb)
        return np.array(rows_a), np.array(rows_b)

    def bc(self, ya, yb):
        Ja, Jb = self._bc_jac
        r = Ja @ ya + Jb @ yb
        r[:len(self.present[0])] -= self.psi[self.present[0]]
        return r

    def bc_jac(self, ya, yb):
        return self._bc_jac

    def cold_guess(self, nodes=9):
        tau = np.linspace(0.0, 1.0, nodes)
        Y = np.zeros((self.N, nodes))
        for k, idx in enumerate(self.present):
            for j, i in enumerate(idx):
                Y[self.offs[k] + 2 * j] = self.psi[i]
        return tau, Y


def _chain(Ts: np.ndarray) -> np.ndarray:
    """Ordered product Ts[0] @ Ts[1] @ ... of a stack of 4x4 matrices, by pairwise (tree) reduction."""
    while len(Ts) > 1:
        if len(Ts) % 2:
            Ts = np.concatenate([Ts, np.eye(4)[None]])
        Ts = Ts[0::2] @ Ts[1::2]
    return Ts[0]


def _backbone(system, sol, max_step_angle=0.05):
    """Integrate the backbone T' = T [xi], xi = ((0, 0, 1), (u_x, u_y, 0)), over every segment.

    Fourth-order Magnus steps on Gauss-Legendre points (u from the BVP's C1 interpolant), steps no longer than
    max_step_angle / max|u|; a segment with one tube has constant curvature and is one exact arc.
    """
    T = np.eye(4)
    gauss = np.array([0.5 - np.sqrt(3) / 6, 0.5 + np.sqrt(3) / 6])
    for k, idx in enumerate(system.present):
        h = system.b[k + 1] - system.b[k]
        o = system.offs[k]
        K, kap = system.K[idx], system.kap[idx]
        if len(idx) == 1:
            th = sol.sol(np.array([0.5]))[o]
            _, ux, uy = _bending(th[None, :], K, kap)
            T = T @ se3_exp(np.array([0.0, 0.0, h, ux[0] * h, uy[0] * h, 0.0]))
            continue
        umax = np.abs(K * kap).sum() / K.sum()
        nsteps = max(1, int(np.ceil(h * umax / max_step_angle)))
        edges = np.linspace(0.0, 1.0, nsteps + 1)
        dt = np.diff(edges)
        tq = (edges[:-1, None] + dt[:, None] * gauss[None, :]).ravel()
        Y = sol.sol(tq)
        th = Y[o:o + 2 * len(idx):2]
        _, ux, uy = _bending(th, K, kap)
        ux, uy = ux.reshape(nsteps, 2), uy.reshape(nsteps, 2)
        hs = dt * h
        w1 = np.stack([ux[:, 0], uy[:, 0], np.zeros(nsteps)], axis=1)
        w2 = np.stack([ux[:, 1], uy[:, 1], np.zeros(nsteps)], axis=1)
        ez = np.array([0.0, 0.0, 1.0])
        # Omega = h/2 (xi1 + xi2) + sqrt(3)/12 h^2 [xi1, xi2] (right-multiplied form T' = T xi),
        # se(3) bracket [(v1,w1),(v2,w2)] = (w1 x v2 - w2 x v1, w1 x w2) with v1 = v2 = e_z.
        c = np.sqrt(3) / 12 * hs[:, None] ** 2
        Om = np.zeros((nsteps, 6))
        Om[:, :3] = hs[:, None] * ez + c * np.cross(w1 - w2, ez)
        Om[:, 3:] = hs[:, None] / 2 * (w1 + w2) + c * np.cross(w1, w2)
        T = T @ _chain(se3_exp(Om))
    return T


def solve_tubes(tubes: Sequence[Tube], base_angles, nu: float = 0.3, *, initial: TorsionSolution | None = None,
                tol: float = 1e-6, max_nodes: int = 5000) -> TorsionSolution:
    """Torsionally compliant n-tube model (seed 001 eqs. 39-55, summary eq. 52) solved with solve_bvp.

    tubes: Tube sequence, outermost first (any lengths; all start at s = 0).  base_angles [rad]:
    theta_i(0), the kinematic inputs (eq. 53).  nu: Poisson's ratio in (-1, 0.5]; GJ = EI/(1 + nu).
    State per tube: theta_i and u_iz = theta_i' [rad/m]; with equal bending stiffness in x, y,
        du_iz/ds = (1 + nu) (u_ix uhat_iy - u_iy uhat_ix) = (1 + nu) kappa_i sum_j w_j sin(theta_i - theta_j),
        w_j = EI_j kappa_j / sum EI over the tubes present at s (eqs. 50, 52),
    which is eq. 52 written in F0 instead of tube 1's frame (only angle differences enter).  Differs from the
    printed eqs. 49-50: the first u-hat there is its arc-length derivative, zero for constant precurvature
    without material torsion.  Eq. 51 (sum k_iz u_iz = 0) is not imposed; it follows from the BCs.
    Boundary conditions: theta_i(0) = base_angles (eq. 53) and u_iz(L_i) = 0 at each tube's own end (eq. 55);
    where a tube ends the set of tubes (and the curvature) jumps but theta and u_z of the others are
    continuous.  The problem is split at the tube ends into segments, each mapped to [0, 1] and stacked, so
    the multipoint BVP becomes one two-point BVP for scipy.integrate.solve_bvp (analytic Jacobians).
    The backbone p' = R e_z, R' = R [u] with u = (u_x, u_y, 0) in F0 is then integrated base to tip
    (fourth-order Magnus steps; exact arcs where one tube is left).
    initial: a previous TorsionSolution of the same tubes (warm start; its twists are shifted by the change in
    base angles).  Above the snap-through limit several equilibria exist: the one returned is the one the
    start leads to (cold start: the untwisted state), so continuation via `initial` follows a branch.
    tol: solve_bvp's relative collocation tolerance.  Raises ValueError on bad input; converged=False if
    solve_bvp did not converge.
    """
    tubes, psi = _check_tubes(tubes, base_angles)
    nu = _check_nu(nu)
    system = _System(tubes, psi, nu)
    if initial is not None and initial.tubes == tuple(tubes) and initial._bvp is not None:
        tau = initial._bvp.x
        Y = initial._bvp.y.copy()
        shift = psi - initial.base_angles
        for k, idx in enumerate(system.present):
            for j, i in enumerate(idx):
                Y[system.offs[k] + 2 * j] += shift[i]
    else:
        tau, Y = system.cold_guess()
    sol = solve_bvp(system.fun, system.bc, tau, Y, fun_jac=system.fun_jac, bc_jac=system.bc_jac, tol=tol,
                    max_nodes=max_nodes)
    T = _backbone(system, sol)
    tip_twists = np.zeros(len(tubes))
    yb_all = sol.sol(1.0)
    for k, idx in enumerate(system.present):
        nxt = system.present[k + 1] if k + 1 < len(system.present) else []
        for j, i in enumerate(idx):
            if i not in nxt:
                tip_twists[i] = yb_all[system.offs[k] + 2 * j]
    return TorsionSolution(T[:3, 3].copy(), T[:3, :3].copy(), tip_twists, psi.copy(), nu, tuple(tubes),
                           system.b.copy(), bool(sol.success), sol,
                           (system.b, system.present, system.offs, system.scale))


def rigid_tip(tubes: Sequence[Tube], base_angles) -> tuple[np.ndarray, np.ndarray]:
    """Torsionally rigid model: tip position [m] and 3x3 rotation in the base frame (seed 001 eq. 7).

    In each segment between tube ends the curvature is constant, u = sum_j EI_j R_z(psi_j) (0, kappa_j) /
    sum_j EI_j = sum_j w_j (-sin psi_j, cos psi_j) over the tubes present (eq. 7; seed 002 eqs. 1, 3), and
    the segment is one exact constant-curvature arc (arcs.arc_transform, seed 002 eq. 5 corrected),
    multiplied base to tip (seed 002 eq. 6).  The twist-free frame F0 is carried across segments unchanged.
    """
    tubes, psi = _check_tubes(tubes, base_angles)
    b, present = _segments(tubes)
    K = np.array([t.stiffness for t in tubes])
    kap = np.array([t.curvature for t in tubes])
    arcs = []
    for k, idx in enumerate(present):
        _, ux, uy = _bending(psi[idx][:, None], K[idx], kap[idx])
        arcs.append((ux[0], uy[0], b[k + 1] - b[k]))
    T = tip_frame(arcs)
    return T[:3, 3].copy(), T[:3, :3].copy()


#: Seed 001 Table 1 base rotations [rad]: tube 2 turned by -150 deg.
TABLE1_BASE_ANGLES = np.deg2rad([0.0, -150.0, 0.0])


def table1_tubes(unit_stiffness: float = 1.0e-3) -> list[Tube]:
    """Seed 001 Table 1 three-tube robot (outermost first).

    Relative stiffness 5 : 3 : 1 (times unit_stiffness [N m^2]; only ratios matter for the shape), lengths
    4, 8, 10 cm.  Erratum: the "Initial Curvature (cm)" row 5, 9, 1 is read as radii of curvature in cm,
    i.e. curvatures 20, 11.11, 100 1/m (docs/seeds.md).  Use with TABLE1_BASE_ANGLES.
    """
    return [Tube(5 * unit_stiffness, 1 / 0.05, 0.04), Tube(3 * unit_stiffness, 1 / 0.09, 0.08),
            Tube(1 * unit_stiffness, 1 / 0.01, 0.10)]
