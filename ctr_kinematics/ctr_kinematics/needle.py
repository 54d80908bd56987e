"""Static deflection of a bevel-tipped needle (or wire) partly embedded in tissue: seed 004 (Asadian, Kermani &
Patel, IROS 2011), eqs. 1-8 and Table I, in their quasi-static limit.  Pure numpy/scipy.

Model (seed 004 Sec. III; small deflection Euler-Bernoulli beam, planar):
    x [m] axial distance from the clamp (needle holder), 0 <= x <= L; w(x) [m] transverse deflection;
    free span        0 <= x < l1:   EI w'''' = 0                              (eq. 7, static)
    embedded span   l1 <  x <= L:   EI w'''' + k_f w = q w',  q = v_f v       (eq. 8, static; eq. 5 with sin t ~ t)
    clamp            w(0) = w'(0) = 0                                           (eq. 2)
    entry point      w, w', w'', w''' continuous at x = l1                      (eqs. 2-3)
    bevel tip        w''(L) = 0,  EI w'''(L) = F_c cos(alpha) - F_c sin(alpha) w'(L)      (eq. 6)
with EI [N m^2], the foundation modulus k_f [N/m^2] (load per unit length per unit deflection), the viscous
friction coefficient v_f [N s/m^2] times the insertion speed v [m/s] (q = v_f v [N/m], the friction force per unit
length), the cutting force F_c [N] on the bevel face and the bevel angle alpha [rad].  Sign convention (the
seed's): with F_c > 0 the tip is pushed towards -w (the bevel side), so the deflection is negative.

Solution: the exact solution of this linear, piecewise constant-coefficient boundary value problem by transfer
matrices (the Hetenyi beam-on-elastic-foundation solution written as a matrix exponential): the state
y = (w, w', w'', w''') satisfies y' = A y in each span, y(x) = expm(A (x - x0)) y(x0); the two unknowns
w''(0), w'''(0) follow from the two tip conditions (a 2x2 linear solve).  expm handles k_f -> 0 (the seed's
Table I cantilever) and the coalescing roots of EI s^4 - q s + k_f = 0 without special cases.

Errata and differences from the seed:
- Table I is the exact static solution of eq. 6 WITHOUT the foundation (k_f = 0, q = 0); its denominator
  6 EI - 3 L^2 F_c sin(alpha) vanishes at F_c = 2 EI / (L^2 sin alpha) (0.27 N for the paper's needle, inside the
  measured insertion forces of Sec. IV): the follower part -F_c sin(alpha) w'(L) of the bevel force buckles the
  bare cantilever there.  The foundation raises that load (``critical_cutting_force``), and the deflections of the
  paper's needle at its measured forces are then at the millimetre level.  The seed never evaluates this static
  problem with k_f; it adds a Green's-function dynamic part (eqs. 9-15), not reproduced here (quasi-static only:
  the rho A d^2/dt^2 terms are dropped, valid for insertion much slower than the beam's bending waves).
- The seed's small-angle model is only claimed for slopes up to 25 deg; larger computed slopes raise ValueError.
- The axial force at the needle base is the friction q l2 plus the axial part F_c sin(alpha) of the bevel force
  (``axial_insertion_force``); the seed relates F_c to "the measured force in the axial direction" this way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

# The paper's 22-gauge needle and phantoms (seed 004 Sec. IV.A-B): SI units.
SEED_NEEDLE = {"length": 0.203, "EI": 200e9 * 1.162e-14, "bevel_angle": math.radians(24.8)}
SEED_TISSUE = {"A": {"k_f": 3.87e3, "v_f": 123.9}, "B": {"k_f": 7.65e3, "v_f": 166.7}}
MAX_SLOPE = math.radians(25.0)  # [rad] the seed's small-angle bound (Sec. III after eq. 5)
MAX_BETA_L = 20.0  # bound on beta l2 = (k_f / 4 EI)^(1/4) l2 for a well-conditioned transfer matrix


@dataclass(frozen=True)
class NeedleDeflection:
    """Solution of the quasi-static problem. x [m] sample positions; w [m], slope [rad] (= w'), moment [N m]
    (= EI w''), shear [N] (= EI w''') at x; the critical cutting force [N] of this configuration."""

    x: np.ndarray
    w: np.ndarray
    slope: np.ndarray
    moment: np.ndarray
    shear: np.ndarray
    tip_deflection: float
    tip_slope: float
    critical_force: float


def _check(name: str, value: float, low: float = 0.0, strict: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value) or value < low or (strict and value == low):
        raise ValueError(f"{name} must be finite and {'>' if strict else '>='} {low}, got {value!r}")
    return value


def _system(EI: float, k_f: float, q: float) -> np.ndarray:
    a = np.zeros((4, 4))
    a[0, 1] = a[1, 2] = a[2, 3] = 1.0
    a[3, 0] = -k_f / EI
    a[3, 1] = q / EI
    return a


class _Problem:
    def __init__(self, length, EI, embedded_length, bevel_angle, k_f, friction_load):
        self.L = _check("length", length, strict=True)
        self.EI = _check("EI", EI, strict=True)
        self.l2 = _check("embedded_length", embedded_length)
        if self.l2 > self.L:
            raise ValueError(f"embedded_length {self.l2} must not exceed length {self.L}")
        self.l1 = self.L - self.l2
        self.alpha = _check("bevel_angle", bevel_angle)
        if self.alpha >= math.pi / 2:
            raise ValueError(f"bevel_angle must be < pi/2 rad, got {self.alpha}")
        self.k = _check("k_f", k_f)
        self.q = _check("friction_load", friction_load, low=-math.inf)
        beta_l = (self.k / (4.0 * self.EI)) ** 0.25 * self.l2
        if beta_l > MAX_BETA_L:
            raise ValueError(f"(k_f / 4 EI)^(1/4) * embedded_length = {beta_l:.3g} exceeds {MAX_BETA_L}: "
                             f"the embedded tail is effectively semi-infinite, outside this solver's domain")
        self.a0 = _system(self.EI, 0.0, 0.0)
        self.a2 = _system(self.EI, self.k, self.q)
        self.t1 = expm(self.a0 * self.l1)
        self.t = expm(self.a2 * self.l2) @ self.t1  # y(L) = T y(0)

    def transfer(self, x: float) -> np.ndarray:
        if x <= self.l1:
            return expm(self.a0 * x)
        return expm(self.a2 * (x - self.l1)) @ self.t1

    def tip_matrix(self, force: float) -> np.ndarray:
        t, s = self.t, math.sin(self.alpha)
        return np.array([[t[2, 2], t[2, 3]],
                         [self.EI * t[3, 2] + force * s * t[1, 2], self.EI * t[3, 3] + force * s * t[1, 3]]])

    def critical_force(self) -> float:
        d0 = np.linalg.det(self.tip_matrix(0.0))
        d1 = np.linalg.det(self.tip_matrix(1.0)) - d0  # the determinant is affine in F_c
        if d1 == 0.0 or -d0 / d1 <= 0.0:
            return math.inf
        return -d0 / d1


def critical_cutting_force(length: float, EI: float, embedded_length: float, bevel_angle: float,
                           k_f: float = 0.0, friction_load: float = 0.0) -> float:
    """Smallest positive cutting force F_c [N] at which the quasi-static problem of eqs. 6-8 becomes singular
    (the follower bevel force buckles the needle); inf if none.  With k_f = q = 0 it is 2 EI / (L^2 sin alpha),
    where the denominator of the seed's Table I vanishes.  Units and arguments as ``needle_deflection``."""
    return _Problem(length, EI, embedded_length, bevel_angle, k_f, friction_load).critical_force()


def needle_deflection(length: float, EI: float, embedded_length: float, cutting_force: float,
                      bevel_angle: float, k_f: float = 0.0, friction_load: float = 0.0,
                      x: np.ndarray | None = None, max_slope: float = MAX_SLOPE) -> NeedleDeflection:
    """Quasi-static deflection of seed 004 eqs. 6-8 (module docstring): clamp at x = 0, tissue from
    x = length - embedded_length to the tip.

    length L [m] > 0, EI [N m^2] > 0, embedded_length l2 [m] in [0, L], cutting_force F_c [N] >= 0 (must stay
    below ``critical_cutting_force``), bevel_angle alpha [rad] in [0, pi/2), k_f [N/m^2] >= 0, friction_load
    q = v_f v [N/m] (the seed's eq. 8 friction term), x [m] sample positions in [0, L] (default 101 points).
    ValueError outside these bounds, at or above the critical force, or if the slope exceeds max_slope [rad].
    """
    prob = _Problem(length, EI, embedded_length, bevel_angle, k_f, friction_load)
    force = _check("cutting_force", cutting_force)
    f_crit = prob.critical_force()
    if force >= f_crit:
        raise ValueError(f"cutting_force {force} N reaches the critical force {f_crit:.6g} N of eq. 6 "
                         f"(the quasi-static needle buckles; seed 004 Table I is singular at 2 EI/(L^2 sin alpha))")
    rhs = np.array([0.0, force * math.cos(prob.alpha)])
    ab = np.linalg.solve(prob.tip_matrix(force), rhs)
    y0 = np.array([0.0, 0.0, ab[0], ab[1]])
    xs = np.linspace(0.0, prob.L, 101) if x is None else np.asarray(x, dtype=float)
    if xs.ndim != 1 or not np.all(np.isfinite(xs)) or np.any(xs < 0.0) or np.any(xs > prob.L * (1 + 1e-12)):
        raise ValueError(f"x must be a 1-D array of finite positions in [0, length={prob.L}]")
    ys = np.array([prob.transfer(xi) @ y0 for xi in xs]).reshape(len(xs), 4)
    y_tip = prob.t @ y0
    slope_max = float(np.max(np.abs(ys[:, 1]))) if len(xs) else 0.0
    slope_max = max(slope_max, abs(float(y_tip[1])))
    if slope_max > max_slope:
        raise ValueError(f"slope {slope_max:.3g} rad exceeds max_slope {max_slope:.3g} rad: outside the seed's "
                         f"small-angle model (seed 004 Sec. III)")
    return NeedleDeflection(x=xs, w=ys[:, 0], slope=ys[:, 1], moment=EI * ys[:, 2], shear=EI * ys[:, 3],
                            tip_deflection=float(y_tip[0]), tip_slope=float(y_tip[1]), critical_force=f_crit)


def table1_coefficients(length: float, EI: float, cutting_force: float, bevel_angle: float) -> tuple:
    """Seed 004 Table I: (c3, c2, c1, c0) of phi(x) = (c3 x^3 + c2 x^2 + c1 x + c0) F_c, the exact static
    solution of eq. 6 without foundation: c3 = cos a / (6 EI - 3 L^2 F_c sin a), c2 = -3 L c3, c1 = c0 = 0
    (units: 1/(N m^2), 1/(N m), 1/N, m/N).  ValueError at or beyond the singular load 2 EI / (L^2 sin a)."""
    L = _check("length", length, strict=True)
    EI = _check("EI", EI, strict=True)
    force = _check("cutting_force", cutting_force)
    alpha = _check("bevel_angle", bevel_angle)
    denominator = 6.0 * EI - 3.0 * L * L * force * math.sin(alpha)
    if denominator <= 0.0:
        raise ValueError(f"cutting_force {force} N at or beyond 2 EI/(L^2 sin alpha) = "
                         f"{2 * EI / (L * L * math.sin(alpha)):.6g} N, where Table I's denominator vanishes")
    c3 = math.cos(alpha) / denominator
    return c3, -3.0 * L * c3, 0.0, 0.0


def axial_insertion_force(embedded_length: float, friction_coefficient: float, velocity: float,
                          cutting_force: float, bevel_angle: float) -> float:
    """Axial force [N] the tissue exerts against the insertion (positive = resisting): the viscous friction
    v_f |v| l2 distributed along the embedded length (seed 004 eqs. 5 and 8, F_f = v_f v) plus the axial part
    F_c sin(alpha) of the cutting force on the bevel face (whose transverse part F_c cos(alpha) is eq. 6's).
    embedded_length [m] >= 0, friction_coefficient v_f [N s/m^2] >= 0, velocity v [m/s] (its sign gives the
    friction's direction: the returned force is signed along -v for the friction part; cutting acts only while
    advancing, v > 0), cutting_force [N] >= 0, bevel_angle [rad]."""
    l2 = _check("embedded_length", embedded_length)
    vf = _check("friction_coefficient", friction_coefficient)
    v = _check("velocity", velocity, low=-math.inf)
    force = _check("cutting_force", cutting_force)
    alpha = _check("bevel_angle", bevel_angle)
    cutting = force * math.sin(alpha) if v > 0.0 else 0.0
    return vf * v * l2 + cutting
