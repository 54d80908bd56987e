"""Exact large-deflection cantilever with a tip force (seed 000 Appendix, eqs. A1-A9, after Howell).

Conventions (the contract of docs/architecture.md "Library entry points")
---------------------------------------------------------------
* Clamp frame: the beam is clamped at the origin with its tangent along +x; y is the bending
  direction; angles are counter-clockwise from +x [rad]; lengths [m]; forces [N]; EI [N m^2].
* Tip force (Howell's sign): ``F = P * (-n, 1)`` in the clamp frame.  ``P`` is the vertical
  component of eq. A9, ``n`` the direction ratio; ``n > 0`` points back towards the clamp.
  ``|F| = |P| * sqrt(1 + n^2)`` (what seed 000 Table 2 calls the force magnitude).
* ``tip_angle`` ``theta_L`` is the tangent angle at the free end, ``tip = (a, b)`` its position.

The mechanics (derived here, then checked against the printed equations)
-----------------------------------------------------------------------
The bending moment at arc length s is ``M(s) = (r_tip - r(s)) x F = P[(a - x) + n (b - y)]``
and ``EI theta' = M`` (eq. A1).  Differentiating, ``EI theta'' = -P (cos theta + n sin theta)``;
one integration with ``theta'(L) = 0`` (no tip moment) gives
``theta'^2 = (2P/EI) (lambda - sin theta + n cos theta)`` with ``lambda`` of eq. A4, hence
eq. A5 (``alpha = sqrt(P L^2 / EI)``) and eq. A9.  With ``phi = atan n``, ``eta = sqrt(1+n^2)``
(eq. A3), ``psi = theta - phi`` and the substitution ``1 + sin psi = 2 m sin^2 beta``
(``m = t^2 = (eta + lambda) / (2 eta)``, eq. A7, the PARAMETER scipy wants), eq. A5 becomes
``alpha = (K(m) - F(gamma|m)) / sqrt(eta)`` with ``gamma`` of eq. A6, and arc length maps to the
Jacobi argument ``u = F(gamma|m) + alpha sqrt(eta) s / L``.  The shape follows in closed form:
``sin psi = 2 m sn^2(u) - 1``, ``cos psi = 2 sqrt(m) sn(u) dn(u)``, and integrating ``cos``/``sin``
(``d cn = -sn dn du``, ``int dn^2 du = E(am u|m)``) gives x(s), y(s).  At ``s = L`` these are exactly
the printed eq. A2 (verified numerically in test_beam.py against solve_bvp), so A2-A9 are right
in Howell's sign convention; the seed never states the sign (docs/seeds.md erratum).

Numerically better form used here (not in the seed).  ``K - F(gamma)`` cancels badly for small
tip angles, so the addition theorem ``F(gamma) + F(chi) = K`` when ``tan gamma tan chi = 1/sqrt(1-m)``
is used: ``alpha sqrt(eta) = D = F(chi|m)`` with
``sin^2 chi = (lambda + n)(eta - n) / m`` (``lambda + n = sin theta_L + 2 n sin^2(theta_L/2)``,
``eta - n = 1/(eta + n)``), and ``E(m) - E(gamma|m) = E(chi|m) - (eta - n) w`` with
``w = sqrt(m) cos gamma = sqrt((lambda + n) / (2 eta))``.  The tip is then

    Ic = 2 L w / D,   Is = L (1 - 2 (E(chi|m) - (eta - n) w) / D)     (psi-frame components)
    a = (Ic - n Is) / eta,   b = (n Ic + Is) / eta,   P = EI D^2 / (eta L^2)

which is eq. A2/A9 rewritten (two scipy.special calls: ellipkinc, ellipeinc).  The shape is
referenced to the tip, ``v = K - u = D (1 - s/L)``, so that small deflections do not cancel.

Domain (ValueError outside, naming the bound)
---------------------------------------------
``length > 0``, ``EI > 0``, all finite, ``|theta_L| < pi/2`` (the polynomial/x-graph model of the
seed and Assumption 3; the closed form itself would reach further), and no inflection point:
the integrand of A5 must stay real on ``[0, theta_L)``, i.e. ``lambda - sin theta + n cos theta > 0``
there, which for ``theta_L > 0`` is ``theta_L < pi/2 + atan(n)`` (equivalently ``m < 1``).  It
only bites for ``n < 0`` (a pulling force): e.g. ``n = -0.6`` allows ``theta_L < 59.04 deg``.
Negative tip angles use the mirror symmetry y -> -y: ``solve_cantilever(L, EI, -th, -n)`` is the
mirror of ``solve_cantilever(L, EI, th, n)`` with ``P`` negated.  ``theta_L = 0`` is the straight,
unloaded wire (``P = 0``) for any ``n``.
"""

from __future__ import annotations

import math
from operator import attrgetter

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial import chebyshev as _cheb
from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipj, ellipkinc, ellipkm1

__all__ = ["Cantilever", "solve_cantilever", "cantilever_from_load", "jacobi_sn_cn_dn_eps"]

_HALF_PI = 0.5 * math.pi
_ONE, _TWO, _MTWO = np.array(1.0), np.array(2.0), np.array(-2.0)  # 0-d: faster than Python floats in ufuncs

# ---------------------------------------------------------------------------------------------
# Input validation
# ---------------------------------------------------------------------------------------------


def _finite(name, value):
    """Return ``value`` as a float; ValueError naming ``name`` if it is not a finite real scalar."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite real number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return x


def _check_beam(length, EI):
    L = _finite("length", length)
    ei = _finite("EI", EI)
    if L <= 0.0:
        raise ValueError(f"length must be > 0 m, got {L!r}")
    if ei <= 0.0:
        raise ValueError(f"EI must be > 0 N m^2, got {ei!r}")
    return L, ei


def _check_domain(th, n):
    """Check ``0 <= th < pi/2`` (already mirrored) and the no-inflection bound ``th < pi/2 + atan n``."""
    if th >= _HALF_PI:
        raise ValueError(f"|tip_angle| must be < pi/2 rad (got {th!r}); Assumption 3 / x-graph domain")
    bound = _HALF_PI + math.atan(n)
    if th >= bound:
        raise ValueError(
            f"tip_angle {th!r} rad is outside the no-inflection domain |tip_angle| < pi/2 + atan(n*sign) "
            f"= {bound!r} rad for n*sign = {n!r}: the integrand of eq. A5 turns imaginary (inflection point)"
        )


# ---------------------------------------------------------------------------------------------
# Jacobi elliptic functions by nome (theta-function) series, vectorised.
#
# scipy.special.ellipj + ellipeinc take ~0.5 ms for 1000 points; the shape needs only ratios of
# theta functions at a common parameter m, which the q-series give to rounding error with a few
# polynomial terms.  With x = pi v / (2K), t = sin^2 x and nome q = exp(-pi K'/K):
#   theta1 = 2 sum (-1)^j q^{(j+1/2)^2} sin((2j+1)x) = sin x * C(t)
#   theta2 = 2 sum q^{(j+1/2)^2} cos((2j+1)x)        = cos x * Dc(t)
#   theta3 = 1 + 2 sum_{j>=1} q^{j^2} cos(2jx)        = A(t)
#   theta4 = 1 + 2 sum_{j>=1} (-1)^j q^{j^2} cos(2jx) = A4(t)
#   theta3' = -4 sum j q^{j^2} sin(2jx)               = sin x cos x * B(t)
# sn/dn = theta3(0)^2/(theta2(0) theta4(0)) * theta1/theta3, cn/dn = theta3(0)/theta2(0) * theta2/theta3,
# cn = theta4(0)/theta2(0) * theta2/theta4, and
# E(am v) - m sn cn/dn = Z(v + K) + (E/K) v = (E/K) v + pi/(2K) theta3'/theta3 (DLMF 22.2, 22.16).
# The five polynomials A, B, C, Dc, A4 come from ONE matrix product with the powers of t.
# ---------------------------------------------------------------------------------------------

_JMAX = 8  # series terms kept; q^(JMAX^2) < 1e-17 needs q < 0.54, i.e. m < 1 - 2e-6


def _t_basis():
    """Monomial coefficients in t = sin^2 x of the four trigonometric bases above (rows j)."""
    sub = Polynomial([1.0, -2.0])  # y = cos 2x = 1 - 2t

    def cheb_in_t(cheb_coef):
        p = Polynomial(_cheb.cheb2poly(cheb_coef))
        out = p(sub).coef
        res = np.zeros(_JMAX)
        res[: out.size] = out
        return res

    T = np.zeros((_JMAX, _JMAX))
    U = np.zeros((_JMAX, _JMAX))
    S = np.zeros((_JMAX, _JMAX))
    C = np.zeros((_JMAX, _JMAX))
    for j in range(_JMAX):
        e = np.zeros(j + 1)
        e[j] = 1.0
        T[j] = cheb_in_t(e)  # cos(2jx) = T_j(y)
        if j >= 1:  # sin(2jx) = 2 sin x cos x U_{j-1}(y); U_{j-1} = 2 sum_{i} T_{j-1-2i} (T_0 halved)
            u = np.zeros(j)
            for i in range(j - 1, -1, -2):
                u[i] = 2.0
            if (j - 1) % 2 == 0:
                u[0] = 1.0
            U[j] = 2.0 * cheb_in_t(u)
        d = np.ones(j + 1) * 2.0
        d[0] = 1.0
        S[j] = cheb_in_t(d)  # sin((2j+1)x)/sin x = 1 + 2 sum_{i=1..j} T_i(y)
        sgn = np.array([(-1.0) ** (j - i) for i in range(j + 1)])
        C[j] = cheb_in_t(d * sgn)  # cos((2j+1)x)/cos x = sum (-1)^(j-i) (2 - delta_i0) T_i(y)
    return T, U, S, C


def _q_maps():
    """Per J: the (5, J, 2J) array taking the nome powers (q^{j^2}, q^{(j+1/2)^2})_j to the coefficients of
    C, B, Dc, A, A4 (rows, J columns each, DESCENDING powers of t, as the evaluator stacks them)."""
    T, U, S, C = _t_basis()
    out = {}
    for J in range(2, _JMAX + 1):
        j = np.arange(J)
        sg = (-1.0) ** j
        e2 = np.where(j == 0, 1.0, 2.0)
        # (basis, weight, column block of the q-vector) of rows C, B, Dc, A, A4
        rows = [(S, 2.0 * sg, 1), (U, -4.0 * j, 0), (C, 2.0 * np.ones(J), 1), (T, e2, 0), (T, e2 * sg, 0)]
        Q = np.zeros((5, J, 2 * J))
        for r, (basis, w, blk) in enumerate(rows):
            Q[r, :, blk * J:(blk + 1) * J] = (w[:, None] * basis[:J, :J]).T[::-1]
        out[J] = Q
    return out


_QMAP = _q_maps()


class _JacobiSeries:
    """Nome-series evaluator at one parameter m (0 < m < 1); ``ok`` is False when m is too close to 1.

    ``rows(s, a1, a0)`` is the hot path of :meth:`Cantilever.shape`; ``eval(v)`` serves
    :func:`jacobi_sn_cn_dn_eps`.  Scalars: k1 (sn/dn = k1 sin x C/A), ak = pi/(2K), eok = E/K, r3 = sqrt(m/m1).
    The odd nome powers q^{(j+1/2)^2} (rows C and Dc) are stored times k3 = (m/m1)^(1/4), so that
    cos x Dc/A4 = sqrt(m/m1) cn directly (theta4(0)/theta2(0) = (m1/m)^(1/4), DLMF 20.9.2) and
    k1 = theta3(0)^2/(theta2(0) theta4(0)) / k3 = (m m1)^(-1/4) / k3.
    """

    __slots__ = ("ok", "J", "coef", "k1", "ak", "eok", "m", "r3")

    def __init__(self, m, m1):
        # K(m) = ellipkm1(1 - m): with m and m1 = 1 - m both given to full relative accuracy, q keeps it too
        # (ellipk(m1) would lose the digits of a small m, and q with them; k1, k3 below are closed forms in m, m1)
        K = float(ellipkm1(m1))
        q = math.exp(-math.pi * float(ellipkm1(m)) / K)
        J = 2
        while J <= _JMAX and q ** (J * J) > 1e-18:
            J += 1
        self.ok = J <= _JMAX
        if not self.ok:
            return
        k3 = math.sqrt(math.sqrt(m / m1))
        q4 = k3 * q ** 0.25
        self.coef = _QMAP[J].dot([q ** (j * j) for j in range(J)] + [q4 * q ** (j * j + j) for j in range(J)])
        self.J = J
        self.m = m
        self.r3 = k3 * k3
        self.k1 = 1.0 / (k3 * math.sqrt(math.sqrt(m * m1)))
        self.ak = _HALF_PI / K
        self.eok = float(ellipe(m)) / K

    def rows(self, s, a1, a0):
        """Evaluate at ``x = a1 * s + a0`` (1-D s, 0 <= x < pi/2).

        Returns ``(z, S)``: z = sqrt(m/m1) cn(v) (a fresh array) and the 4 x N array
        S = [1, x, sin x C/A, sin x cos x B/A] (with v = x/ak: sn/dn = k1 S[2], E(am v) - m sn cn/dn = eok v + ak S[3]).
        One buffer, rows [t^(J-1) .. t, 1, x, C, B, Dc, A, A4, sin x/A, sin x cos x/A, cos x]: the powers of t,
        S and the factors are views of it, the matrix product writes the five polynomials straight into
        their rows and (C, B, Dc) are scaled by the three factors in one call (at 1000 points the fixed cost
        of a numpy call, ~1 us, is about half of the time; broadcasting one row over two costs more).
        """
        J = self.J
        buf = np.empty((J + 9, s.size))
        x = np.multiply(s, a1, buf[J])
        x += a0
        w = buf[J + 6:]  # the factors (sin x / A, sin x cos x / A, cos x) of (C, B, Dc)
        sh = np.sin(x, w[0])
        t = np.multiply(sh, sh, buf[J - 2])
        ch = np.subtract(_ONE, t, w[2])
        np.sqrt(ch, ch)
        for i in range(J - 3, -1, -1):
            np.multiply(buf[i + 1], t, buf[i])
        buf[J - 1].fill(1.0)
        np.dot(self.coef, buf[:J], buf[J + 1:J + 6])
        np.divide(sh, buf[J + 4], sh)
        np.multiply(sh, ch, w[1])
        buf[J + 1:J + 4] *= w
        return np.divide(buf[J + 3], buf[J + 5]), buf[J - 1:J + 3]

    def eval(self, v):
        """Return (sn/dn, cn/dn, E(am v|m) - m sn cn/dn) at the real arguments v (1-D array, 0 <= v < K)."""
        z, S = self.rows(v, self.ak, 0.0)
        r = S[2] * self.k1
        # cn/dn = cn sqrt(1 + m (sn/dn)^2) (from dn^2 + m sn^2 = 1), cn = z / sqrt(m/m1)
        cd = np.sqrt(1.0 + self.m * r * r)
        cd *= z
        cd /= self.r3
        return r, cd, self.eok * v + self.ak * S[3]


class _ScipyJacobi:
    """Fallback with the same interface as _JacobiSeries (scipy.special.ellipj / ellipeinc), for m near 1.

    Its ``rows`` take x = v itself (ak = 1) and return sn/dn and G = E(am v) - m sn cn/dn unscaled (k1 = 1, eok = 0).
    """

    __slots__ = ("m", "r3", "k1", "ak", "eok")

    def __init__(self, m, m1):
        self.m = m
        self.r3 = math.sqrt(m / m1)
        self.k1 = self.ak = 1.0
        self.eok = 0.0

    def rows(self, s, a1, a0):
        S = np.empty((4, s.size))
        S[0] = 1.0
        v = np.multiply(s, a1, out=S[1])
        v += a0
        sn, cn, dn, ph = ellipj(v, self.m)
        r1 = np.divide(sn, dn, out=S[2])
        S[3] = ellipeinc(ph, self.m) - self.m * r1 * cn
        cn *= self.r3
        return cn, S

    eval = _JacobiSeries.eval


def _jacobi(m, m1):
    s = _JacobiSeries(m, m1)
    return s if s.ok else _ScipyJacobi(m, m1)


def jacobi_sn_cn_dn_eps(v, m):
    """Ratios ``sn/dn``, ``cn/dn`` and ``G = E(am v|m) - m sn cn/dn`` of Jacobi elliptic functions.

    ``v`` real array (0 <= v < K(m)), ``m`` the PARAMETER (k^2, scipy convention), 0 < m < 1.
    Fast vectorised nome series (module comment); falls back to scipy.special.ellipj and ellipeinc
    when m is within ~2e-6 of 1 (the series would need too many terms).  Public so that the tests can
    check it against scipy.special directly (ctr_force.sensing uses it too).
    """
    v = np.asarray(v, dtype=float).ravel()
    m = float(m)
    if not (0.0 < m < 1.0):
        raise ValueError(f"m must satisfy 0 < m < 1, got {m!r}")
    return _jacobi(m, 1.0 - m).eval(v)


# ---------------------------------------------------------------------------------------------
# The cantilever
# ---------------------------------------------------------------------------------------------

_S_ROW = np.array([-1.0, 1.0, -1.0])[:, None]  # mirror signs: (P or theta_L, a, b)
_S_COL = np.array([-1.0, -1.0, 1.0])[None, :]  # mirror signs: (theta_L or P, n, length)


class Cantilever:
    """Solved cantilever (read-only).  Build it with :func:`solve_cantilever` or :func:`cantilever_from_load`.

    Attributes (SI, clamp frame, Howell's sign F = P(-n, 1)):
      length [m], EI [N m^2], tip_angle theta_L [rad], n [-], P [N] (vertical component, eq. A9;
      negative for negative tip angles), magnitude |F| = |P| sqrt(1 + n^2) [N], force (array [Fx, Fy] [N]),
      tip (array [a, b] [m], eq. A2).
    """

    # _k: the positive-branch core (sg, bth, bn, eta, m, m1, D, chi, Ek, w, qn) in one tuple (fewer slot writes)
    __slots__ = ("_L", "_EI", "_th", "_n", "_P", "_a", "_b", "_k", "_series", "_jac")

    def __setattr__(self, name, value):  # read-only after construction (slots set via object.__setattr__)
        raise AttributeError("Cantilever is read-only")

    # -- public read-only attributes ----------------------------------------------------------
    length = property(attrgetter("_L"), doc="beam length L [m]")
    EI = property(attrgetter("_EI"), doc="bending stiffness [N m^2]")
    tip_angle = property(attrgetter("_th"), doc="tip tangent angle theta_L [rad], clamp frame")
    n = property(attrgetter("_n"), doc="load direction ratio n of F = P(-n, 1) (Howell's sign)")
    P = property(attrgetter("_P"), doc="vertical load component P of eq. A9 [N] (negative when mirrored)")

    @property
    def magnitude(self):
        return abs(self._P) * math.sqrt(1.0 + self._n * self._n)

    @property
    def force(self):
        return np.array([-self._n * self._P, self._P])

    @property
    def tip(self):
        return np.array([self._a, self._b])

    def __repr__(self):
        return (
            f"Cantilever(length={self._L!r}, EI={self._EI!r}, tip_angle={self._th!r}, n={self._n!r}, "
            f"P={self._P!r}, tip=({self._a!r}, {self._b!r}))"
        )

    # -- shape ---------------------------------------------------------------------------------
    def shape(self, s):
        """Closed-form shape ``(theta, x, y)`` at arc lengths ``s`` [m] (array-like, 0 <= s <= length).

        Clamp frame, theta [rad] the tangent angle, x/y [m].  Jacobi elliptic functions of
        ``v = D (1 - s/L)`` (module docstring), referenced to the tip so that nothing cancels:
        the half angle ``beta = (psi + pi/2)/2`` of the substitution behind eqs. A6-A7
        (``sin beta = sqrt(m) sn(u) = sqrt(m) cd(v)``) has ``tan beta = sqrt(m/(1-m)) cn(v)``, so
        ``theta = atan n - pi/2 + 2 atan(sqrt(m/(1-m)) cn(v))`` (one arctan, well conditioned for every m);
        ``Ic = 2 sqrt(m(1-m)) (L/D) (sn(D)/dn(D) - sn(v)/dn(v))``,
        ``Is = s - 2 (L/D) (G(D) - G(v))`` with ``G = E(am v) - m sn cn/dn``, then
        ``x = (Ic - n Is)/eta``, ``y = (n Ic + Is)/eta`` (turned by atan n).  These integrate eqs. 5-6 of the
        seed exactly along the elastica (the seed itself only evaluates the tip, eq. A2, and
        interpolates the shape).  x, y are one 2 x 4 matrix product with [1, pi v/(2K), sn/dn, G - (E/K) v].
        Returns arrays shaped like s.
        """
        sa = np.asarray(s, dtype=float)
        flat = sa if sa.ndim == 1 else sa.ravel()
        L = self._L
        if not flat.size:
            return flat.reshape(sa.shape), flat.reshape(sa.shape), flat.reshape(sa.shape)
        lo, hi = flat[flat.argmin()], flat[flat.argmax()]  # (argmin: less fixed cost than a ufunc reduce)
        if not (lo >= -1e-12 * L and hi <= L * (1.0 + 1e-12)):  # also catches NaN (argmin/argmax return it)
            raise ValueError(f"s must be finite and lie in [0, length={L!r}] m")
        if lo < 0.0 or hi > L:
            flat = np.clip(flat, 0.0, L)
        if self._k[6] == 0.0:  # straight, unloaded (D = 0)
            theta = np.zeros_like(flat)
            x = flat.copy()
            y = np.zeros_like(flat)
        else:
            jac, a1, a0, M, t2, t0 = self._series if self._series is not None else self._shape_plan()
            z, S = jac.rows(flat, a1, a0)
            xy = M.dot(S)
            x, y = xy[0], xy[1]
            theta = np.arctan(z, z)
            theta *= t2
            theta += t0
        if sa.ndim == 1:
            return theta, x, y
        return theta.reshape(sa.shape), x.reshape(sa.shape), y.reshape(sa.shape)

    def _shape_plan(self):
        """Per-beam constants of the shape (computed on the first shape() call, then cached).

        Mirroring (negative tip angles) is folded into the theta and y coefficients.
        """
        L = self._L
        sg, _, n, eta, m, m1, D, chi, Ek = self._k[:9]
        jac = _jacobi(m, m1)
        # at the clamp v = D = F(chi|m), so am(D) = chi: sn/dn = sin chi / Delta, G = E(chi|m) - m sin cos / Delta
        sc, cc = math.sin(chi), math.cos(chi)
        delta = math.sqrt(1.0 - m * sc * sc)
        kc = 2.0 * math.sqrt(m * m1) * L / D
        a0 = jac.ak * D  # argument x = a0 (1 - s/L), i.e. s = L - (L/a0) x
        # Ic = ic + iR * S[2];  Is = jc + jx * S[1] + jH * S[3]
        ic, iR = kc * sc / delta, -kc * jac.k1
        js = 1.0 - 2.0 * jac.eok
        jc = L - 2.0 * (L / D) * (Ek - m * sc * cc / delta)
        jx = -js * L / a0
        jH = 2.0 * (L / D) * jac.ak
        e = 1.0 / eta
        ys = sg * e
        M = np.array([
            [(ic - n * jc) * e, -n * jx * e, iR * e, -n * jH * e],
            [(n * ic + jc) * ys, jx * ys, n * iR * ys, jH * ys],
        ])
        # 0-d arrays: numpy broadcasts them faster than Python floats
        t0 = np.array(sg * (math.atan(n) - _HALF_PI))
        plan = (jac, np.array(-a0 / L), np.array(a0), M, _TWO if sg > 0.0 else _MTWO, t0)
        object.__setattr__(self, "_series", plan)
        return plan

    # -- derivatives ---------------------------------------------------------------------------
    def jacobian_angle(self):
        """Analytic 3x3 derivative ``d(P, a, b) / d(tip_angle, n, length)`` (EI fixed).

        Rows: P [N], tip a [m], tip b [m]; columns: theta_L [rad], n [-], length [m] (theta_L and n
        held where not differentiated).  Chain rule through the closed form (module docstring) with
        ``dF/dphi = 1/sqrt(1-m sin^2)``, ``dE/dphi = sqrt(1-m sin^2)``,
        ``dF/dm = (E - (1-m)F)/(2m(1-m)) - sin cos/(2(1-m) sqrt(1-m sin^2))``, ``dE/dm = (E-F)/(2m)``
        (DLMF 19.4); length column by scaling: ``dP/dL = -2P/L``, ``d tip/dL = tip/L``.  At
        theta_L = 0 the linear-beam limits (dP/dtheta = 2EI/L^2, db/dtheta = 2L/3, rest 0).
        Relative accuracy degrades like eps/|theta_L| for tiny nonzero tip angles.
        """
        if self._jac is None:
            object.__setattr__(self, "_jac", self._jacobian_angle())
        return self._jac.copy()

    def _jacobian_angle(self):
        L, EI = self._L, self._EI
        sg, th, n, eta, m, m1, D, chi, Ek, w, qn = self._k
        if D == 0.0:
            return np.array([[2.0 * EI / (L * L), 0.0, 0.0], [0.0, 0.0, 1.0], [2.0 * L / 3.0, 0.0, 0.0]])
        c, s = math.cos(th), math.sin(th)
        lam = s - n * c
        p = s + 2.0 * n * math.sin(0.5 * th) ** 2
        # gradients as (d/dtheta, d/dn)
        deta = (0.0, n / eta)
        dlam = (c + n * s, -c)
        dp = (c + n * s, 1.0 - c)
        dq = (0.0, -qn / eta)
        dm = tuple((dlam[i] * eta - lam * deta[i]) / (2.0 * eta * eta) for i in range(2))
        dw = tuple(0.5 * w * (dp[i] / p - deta[i] / eta) for i in range(2))
        sc = math.sin(chi) * math.cos(chi)
        dchi = tuple(0.5 * sc * (dp[i] / p - dq[i] / qn + dm[i] / m1) for i in range(2))
        delta = math.sqrt(1.0 - m * math.sin(chi) ** 2)
        F_m = (Ek - m1 * D) / (2.0 * m * m1) - sc / (2.0 * m1 * delta)
        E_m = (Ek - D) / (2.0 * m)
        dD = tuple(dchi[i] / delta + F_m * dm[i] for i in range(2))
        dEk = tuple(delta * dchi[i] + E_m * dm[i] for i in range(2))
        Q = qn * w
        dQ = tuple(dq[i] * w + qn * dw[i] for i in range(2))
        dE = Ek - Q
        ddE = tuple(dEk[i] - dQ[i] for i in range(2))
        Is = L * (1.0 - 2.0 * dE / D)
        Ic = 2.0 * L * w / D
        dIs = tuple(-2.0 * L * (ddE[i] * D - dE * dD[i]) / (D * D) for i in range(2))
        dIc = tuple(2.0 * L * (dw[i] * D - w * dD[i]) / (D * D) for i in range(2))
        a = (Ic - n * Is) / eta
        b = (n * Ic + Is) / eta
        P = EI * D * D / (eta * L * L)
        dn_ = (0.0, 1.0)
        da = [(dIc[i] - n * dIs[i] - dn_[i] * Is) / eta - a * deta[i] / eta for i in range(2)]
        db = [(n * dIc[i] + dn_[i] * Ic + dIs[i]) / eta - b * deta[i] / eta for i in range(2)]
        dP = [P * (2.0 * dD[i] / D - deta[i] / eta) for i in range(2)]
        J = np.array([dP + [-2.0 * P / L], da + [a / L], db + [b / L]])
        if sg < 0.0:
            J = J * _S_ROW * _S_COL
        return J

    def jacobian_load(self):
        """3x3 derivative ``d(tip_angle, a, b) / d(P, n, length)`` at a fixed load (implicit-function theorem).

        Rows: theta_L [rad], a [m], b [m]; columns: P [N], n [-], length [m] (EI fixed).  From
        :meth:`jacobian_angle`: ``dtheta/dP = 1/P_theta``, ``dtheta/dn = -P_n/P_theta``,
        ``dtheta/dL = -P_L/P_theta``, ``d tip/dx = tip_x + tip_theta * dtheta/dx``.
        This is what force sensing and the "constant_force" robot Jacobian need.
        """
        Ja = self.jacobian_angle()
        dth = np.array([1.0, -Ja[0, 1], -Ja[0, 2]]) / Ja[0, 0]
        out = np.empty((3, 3))
        out[0] = dth
        out[1:, 0] = Ja[1:, 0] * dth[0]
        out[1:, 1:] = Ja[1:, 1:] + np.outer(Ja[1:, 0], dth[1:])
        return out


def _m_m1(th, n):
    """m = (eta + lambda)/(2 eta) = (1 + sin psi)/2 and 1 - m, psi = th - atan n, without cancellation."""
    h = 0.25 * math.pi - 0.5 * (th - math.atan(n))
    return math.cos(h) ** 2, math.sin(h) ** 2


def _eta_minus_n(eta, n):
    """eta - n = 1/(eta + n) with eta = sqrt(1 + n^2), without cancellation for either sign of n."""
    return eta - n if n < 0.0 else 1.0 / (eta + n)


def _chi(th, n):
    """(eta, lambda + n, eta - n, m, 1 - m, chi) of the module docstring, th > 0, all without cancellation."""
    eta = math.sqrt(1.0 + n * n)
    p = math.sin(th) + 2.0 * n * math.sin(0.5 * th) ** 2  # lambda + n
    qn = _eta_minus_n(eta, n)
    m, m1 = _m_m1(th, n)
    return eta, p, qn, m, m1, math.atan2(math.sqrt(p), math.sqrt(qn * m1))


def _branch(L, EI, th, n):
    """Solve the positive branch th >= 0 (domain already checked); returns the core values."""
    if th == 0.0:
        return 0.0, L, 0.0, None
    eta, p, qn, m, m1, chi = _chi(th, n)
    D = float(ellipkinc(chi, m))
    Ek = float(ellipeinc(chi, m))
    w = math.sqrt(0.5 * p / eta)
    Ic = 2.0 * L * w / D
    Is = L * (1.0 - 2.0 * (Ek - qn * w) / D)
    a = (Ic - n * Is) / eta
    b = (n * Ic + Is) / eta
    P = EI * D * D / (eta * L * L)
    return P, a, b, (eta, m, m1, D, chi, Ek, w, qn)


def _make(L, EI, th, n, sg, bth, bn, P, a, b, core):
    c = object.__new__(Cantilever)
    st = object.__setattr__
    st(c, "_L", L)
    st(c, "_EI", EI)
    st(c, "_th", th)
    st(c, "_n", n)
    st(c, "_P", sg * P)
    st(c, "_a", a)
    st(c, "_b", sg * b)
    if core is None:
        core = (math.sqrt(1.0 + bn * bn), 0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0 / (math.sqrt(1.0 + bn * bn) + bn))
    st(c, "_k", (sg, bth, bn) + core)
    st(c, "_series", None)
    st(c, "_jac", None)
    return c


def solve_cantilever(length, EI, tip_angle, n):
    """Exact cantilever for a given tip angle and load direction (seed 000 eqs. A2-A9, closed form).

    Inputs: length L [m] > 0, EI [N m^2] > 0, tip_angle theta_L [rad] (|theta_L| < pi/2 and inside the
    no-inflection domain, module docstring), n [-] the direction ratio of F = P(-n, 1) (Howell's sign).
    Returns a :class:`Cantilever` with P of eq. A9 (``P = alpha^2 EI / L^2``, alpha of eq. A5 in closed
    form ``alpha = F(chi|m)/sqrt(eta)``, no quadrature) and the tip (a, b) of eq. A2 (clamp frame).
    Differs from the seed only in form: the addition theorem replaces ``K - F(gamma)`` and
    ``E - E(gamma)`` (cancellation-free for small angles), and the sign convention is stated.
    Negative tip angles by mirror symmetry (P < 0).  ValueError names any violated bound.
    """
    L, ei = _check_beam(length, EI)
    th = _finite("tip_angle", tip_angle)
    nn = _finite("n", n)
    sg = -1.0 if th < 0.0 else 1.0
    bth, bn = sg * th, sg * nn
    _check_domain(bth, bn)
    P, a, b, core = _branch(L, ei, bth, bn)
    return _make(L, ei, th, nn, sg, bth, bn, P, a, b, core)


def _D_of(th, n):
    """D = alpha*sqrt(eta) = sqrt(P eta L^2/EI) on the positive branch (monotone increasing in th)."""
    if th <= 0.0:
        return 0.0
    _, _, _, m, _, chi = _chi(th, n)
    return float(ellipkinc(chi, m))


def cantilever_from_load(length, EI, P, n):
    """Cantilever for a given tip load F = P(-n, 1) [N] (clamp frame, Howell's sign): finds theta_L.

    ``P(theta_L)`` is monotone on the non-inflected branch, so theta_L is the root of
    ``D(theta_L) = sqrt(|P| eta L^2 / EI)`` (D as in :func:`solve_cantilever`, linear-ish in theta_L),
    bracketed in ``[0, min(pi/2, pi/2 + atan n))`` and found by scipy.optimize.brentq to ~1e-15 rad.
    P = 0 gives the straight wire; P < 0 by mirror symmetry.  ValueError if the load would bend the
    wire to |theta_L| >= pi/2 or beyond the no-inflection domain (module docstring).
    """
    L, ei = _check_beam(length, EI)
    Pv = _finite("P", P)
    nn = _finite("n", n)
    if Pv == 0.0:
        return _make(L, ei, 0.0, nn, 1.0, 0.0, nn, 0.0, L, 0.0, None)
    sg = -1.0 if Pv < 0.0 else 1.0
    bn = sg * nn
    eta = math.sqrt(1.0 + bn * bn)
    target = L * math.sqrt(abs(Pv) * eta / ei)
    hi = min(_HALF_PI, _HALF_PI + math.atan(bn))
    hi_eval = hi * (1.0 - 1e-13)
    if _D_of(hi_eval, bn) <= target:
        raise ValueError(
            f"load P={Pv!r} N, n={nn!r} is too large for the model: the tip angle would reach "
            f"{'pi/2' if hi == _HALF_PI else 'the no-inflection bound pi/2 + atan(n*sign)'} ({hi!r} rad)"
        )
    bth = brentq(lambda t: _D_of(t, bn) - target, 0.0, hi_eval, xtol=1e-16, rtol=1e-15, maxiter=200)
    Pb, a, b, core = _branch(L, ei, bth, bn)
    # report the requested load exactly; the root's residual is at rounding level
    c = _make(L, ei, sg * bth, nn, sg, bth, bn, Pb, a, b, core)
    return c
