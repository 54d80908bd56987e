"""The seed's fast beam model (seed 000 Sec. 3): cubic reference shapes and length-preserving interpolation.

Conventions: clamp frame of ctr_kinematics.beam (clamp at the origin along +x, F = P(-n, 1), Howell's
sign), angles [rad].  Internally everything is normalised by the beam length (sigma = s / L in [0, 1]);
the public methods take physical arc lengths s [m] and a length [m] (default 1, i.e. normalised).

Steps (seed numbering):
* eqs. 1-4: the cubic ``y = c3 x^3 + c2 x^2`` through the exact tip (a, b) with the exact tip slope
  ``tan theta_L``: ``c2 = (3b - a tan theta_L) / a^2``, ``c3 = (a tan theta_L - 2b) / a^3``.
  ERRATUM: eq. 4's coefficients (c3 = -0.1759, c2 = 1.2495 for example 1) are for coordinates
  normalised by the beam length, although eq. 2 is written in metres.
* eq. 7: the tangent angle ``theta(sigma) = atan(y'(x))`` at the point x = f^-1(sigma) whose arc length
  along the cubic is sigma (integrated here as the ODE dx/dsigma = 1/sqrt(1 + y'(x)^2), solve_ivp,
  rtol 1e-12).  The cubic's arc length to x = a is not exactly 1, so the cubic reference ends near,
  not at, the exact tip (example 1: (74.3, 61.1) mm against the exact (73.84, 61.04) mm).
* eqs. 9-11: bilinear interpolation of theta(sigma) between the four corner references of
  ``tip_angle_range x n_range``.
* eqs. 5-6: x, y by integrating (cos theta, sin theta).  Here theta is piecewise linear between the
  sample nodes and each piece is integrated exactly (a circular arc), so the curve has exactly the
  requested length (the seed's property, "length preserving by construction") and any s can be
  evaluated, not only the nodes.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from .beam import _finite, solve_cantilever

__all__ = ["InterpolatedCantilever", "cubic_reference", "cubic_tangent_angles", "integrate_angles"]


def cubic_reference(tip, tip_angle):
    """Coefficients (c3, c2) of eqs. 1-4 for a normalised tip (a, b) and tip angle [rad] (c1 = c0 = 0)."""
    a, b = (float(v) for v in tip)
    if not (a > 0.0 and math.isfinite(b)):
        raise ValueError(f"tip must have a > 0 and finite b, got {tip!r}")
    t = math.tan(_finite("tip_angle", tip_angle))
    return (a * t - 2.0 * b) / a**3, (3.0 * b - a * t) / a**2


def cubic_tangent_angles(c3, c2, sigma):
    """Eq. 7: tangent angles theta [rad] of y = c3 x^3 + c2 x^2 at arc lengths sigma (sorted, from 0).

    x(sigma) solves dx/dsigma = 1 / sqrt(1 + y'(x)^2), x(0) = 0 (solve_ivp, DOP853, rtol 1e-12).
    """
    sigma = np.asarray(sigma, dtype=float)

    def slope(x):
        return 3.0 * c3 * x * x + 2.0 * c2 * x

    sol = solve_ivp(
        lambda s, x: 1.0 / np.sqrt(1.0 + slope(x) ** 2), (0.0, float(sigma[-1])), [0.0],
        method="DOP853", t_eval=sigma, rtol=1e-12, atol=1e-14,
    )
    return np.arctan(slope(sol.y[0]))


def _segments(theta, h):
    """Exact integrals of (cos, sin) over each piece of a piecewise-linear theta on a uniform grid h."""
    mid = 0.5 * (theta[1:] + theta[:-1])
    half = 0.5 * (theta[1:] - theta[:-1])
    sinc = np.ones_like(half)
    nz = half != 0.0
    sinc[nz] = np.sin(half[nz]) / half[nz]
    return h * np.cos(mid) * sinc, h * np.sin(mid) * sinc


def integrate_angles(theta, length=1.0):
    """Eqs. 5-6 on uniform nodes: (x, y) [length units] at the nodes of theta sampled on [0, length].

    theta is taken piecewise linear between the nodes and each piece integrated exactly, so the
    polyline of arcs has exactly the given length.
    """
    theta = np.asarray(theta, dtype=float)
    h = float(length) / (theta.size - 1)
    dx, dy = _segments(theta, h)
    x = np.zeros(theta.size)
    y = np.zeros(theta.size)
    np.cumsum(dx, out=x[1:])
    np.cumsum(dy, out=y[1:])
    return x, y


class InterpolatedCantilever:
    """Seed 000 Sec. 3.3 interpolated beam over ``tip_angle_range x n_range`` (default: the seed's grid).

    tip_angle_range [rad] = (theta_min, theta_max), n_range = (n_min, n_max): the four corner references
    are exact cantilevers (beam.solve_cantilever) approximated by cubics (eqs. 1-4) and sampled on
    ``n_samples`` uniform normalised arc lengths (eq. 7).  Queries outside the ranges raise ValueError.
    Attributes: ``references`` - list of dicts (tip_angle, n, c3, c2, exact_tip, cubic_tip), normalised.
    """

    def __init__(self, tip_angle_range=(0.1, 1.0), n_range=(0.0, 1.0), n_samples=1001):
        t0, t1 = (_finite("tip_angle_range", v) for v in tip_angle_range)
        n0, n1 = (_finite("n_range", v) for v in n_range)
        if not t1 > t0 or not n1 > n0:
            raise ValueError("tip_angle_range and n_range must be increasing pairs (min, max)")
        self.n_samples = int(n_samples)
        if self.n_samples < 3:
            raise ValueError("n_samples must be >= 3")
        self.tip_angle_range = (t0, t1)
        self.n_range = (n0, n1)
        self._sigma = np.linspace(0.0, 1.0, self.n_samples)
        self.references = []
        thetas = []
        for th in (t0, t1):
            for n in (n0, n1):
                exact = solve_cantilever(1.0, 1.0, th, n)  # normalised: L = 1 (EI drops out of the shape)
                c3, c2 = cubic_reference(exact.tip, th)
                theta = cubic_tangent_angles(c3, c2, self._sigma)
                x, y = integrate_angles(theta)
                thetas.append(theta)
                self.references.append(
                    dict(tip_angle=th, n=n, c3=c3, c2=c2, exact_tip=exact.tip, cubic_tip=np.array([x[-1], y[-1]]))
                )
        # order: (theta_min, n_min), (theta_min, n_max), (theta_max, n_min), (theta_max, n_max)
        self._ref = np.vstack(thetas)

    # --------------------------------------------------------------------------------------------
    def _weights(self, tip_angle, n):
        th = _finite("tip_angle", tip_angle)
        nn = _finite("n", n)
        (t0, t1), (n0, n1) = self.tip_angle_range, self.n_range
        tl = (th - t0) / (t1 - t0)  # eq. 9
        tf = (nn - n0) / (n1 - n0)  # eq. 10
        eps = 1e-12
        if not (-eps <= tl <= 1 + eps):
            raise ValueError(f"tip_angle {th!r} rad outside tip_angle_range [{t0!r}, {t1!r}]")
        if not (-eps <= tf <= 1 + eps):
            raise ValueError(f"n {nn!r} outside n_range [{n0!r}, {n1!r}]")
        return np.array([(1 - tl) * (1 - tf), (1 - tl) * tf, tl * (1 - tf), tl * tf])

    def node_angles(self, tip_angle, n):
        """Eq. 11: interpolated tangent angles [rad] at the n_samples uniform normalised arc lengths."""
        return self._weights(tip_angle, n) @ self._ref

    def shape(self, tip_angle, n, s, length=1.0):
        """(theta, x, y) of the interpolated beam at arc lengths s [m] (0 <= s <= length) of a beam of
        the given length [m] (default 1: normalised).  Clamp frame; x, y in the units of length."""
        L = _finite("length", length)
        if L <= 0.0:
            raise ValueError(f"length must be > 0, got {L!r}")
        sa = np.asarray(s, dtype=float)
        sig = sa.ravel() / L
        if sig.size and not (sig.min() >= -1e-12 and sig.max() <= 1 + 1e-12):
            raise ValueError(f"s must be finite and lie in [0, length={L!r}]")
        theta_n = self.node_angles(tip_angle, n)
        h = 1.0 / (self.n_samples - 1)
        dx, dy = _segments(theta_n, h)
        X = np.concatenate([[0.0], np.cumsum(dx)])
        Y = np.concatenate([[0.0], np.cumsum(dy)])
        j = np.clip((sig / h).astype(np.intp), 0, self.n_samples - 2)
        tau = np.clip(sig, 0.0, 1.0) - j * h
        kap = (theta_n[j + 1] - theta_n[j]) / h
        half = 0.5 * kap * tau
        sinc = np.ones_like(half)
        nz = half != 0.0
        sinc[nz] = np.sin(half[nz]) / half[nz]
        theta = theta_n[j] + kap * tau
        mid = theta_n[j] + half
        x = L * (X[j] + tau * np.cos(mid) * sinc)
        y = L * (Y[j] + tau * np.sin(mid) * sinc)
        return theta.reshape(sa.shape), x.reshape(sa.shape), y.reshape(sa.shape)

    def tip(self, tip_angle, n, length=1.0):
        """Tip (x, y) [units of length] of the interpolated beam (eqs. 12-13)."""
        _, x, y = self.shape(tip_angle, n, [float(length)], length)
        return np.array([x[0], y[0]])

    def error(self, tip_angle, n, n_points=401):
        """Largest position error along the beam against the exact elastica, divided by the length (seed Fig. 9)."""
        s = np.linspace(0.0, 1.0, int(n_points))
        _, x, y = self.shape(tip_angle, n, s)
        _, xe, ye = solve_cantilever(1.0, 1.0, tip_angle, n).shape(s)
        return float(np.max(np.hypot(x - xe, y - ye)))
