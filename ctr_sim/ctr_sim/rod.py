"""A discretised planar Kirchhoff rod: the simulator's mechanics that the estimators do not share.

Pure module (numpy/scipy, no rclpy).  Vision and force sensing fit the closed-form elastica of seed 000 Appendix
(ctr_kinematics.beam): a uniform, straight, weightless cantilever clamped at the angle tube's tip and loaded only at
its free end.  This module models a rod as a chain of N rigid segments of lengths h_k joined by rotational springs,
and finds its static equilibrium by minimising the total potential energy over the segments' absolute angles:

    E(phi) = sum_k  EI_k / (2 l_k) (phi_k - phi_{k-1} - kappa0_k l_k)^2  +  sum_j V_j(x(phi))

* phi_k [rad], counter-clockwise from +x of the frame the caller works in, is the angle of segment k; phi_{-1} is
  the clamp's angle; nodes x_0 (the clamp, fixed), x_{k+1} = x_k + h_k (cos phi_k, sin phi_k).  Inextensibility is
  built in; the unknowns are the N angles.
* The turning angle at node k carries the stiffness EI_k [N m^2] over its Voronoi length l_k (h_0 / 2 at the clamp,
  (h_{k-1} + h_k) / 2 inside): the discrete Kirchhoff rod (Bergou et al. 2008, planar case), second-order in h.
  kappa0_k [1/m] is the rod's stress-free curvature there (a precurved wire).
* V_j are the loads as potentials of the node positions: a tip force (-F . x_N), gravity (q h_k y-midpoints),
  penalty contacts, viscous and regularised Coulomb friction written as incremental potentials (their gradient is
  the friction force of the step from the previous configuration).  Each returns its energy, nodal gradient and a
  dense Hessian in the node coordinates; E is minimised by Newton's method on phi with a backtracking line search
  (Levenberg damping where the Hessian is indefinite: a rod near buckling).

Nothing here is the elastica's closed form: the tests check this model against it, against the linear cantilever
and the uniformly loaded cantilever in closed form, and against finite differences of its own energy.
SI units throughout: m, rad, N, N m^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve

__all__ = ["RodSpec", "RodSolution", "NodalTerm", "solve_rod", "static_cantilever", "tip_force_term",
           "gravity_term", "half_plane_term"]


@dataclass(frozen=True)
class RodSpec:
    """A rod of N segments from a clamp: ``h`` (N,) segment lengths [m] > 0, ``EI`` (N,) bending stiffness [N m^2]
    > 0 at node k (the joint before segment k; node 0 is the clamp), ``kappa0`` (N,) stress-free curvature [1/m]
    at node k (positive: counter-clockwise)."""

    h: np.ndarray
    EI: np.ndarray
    kappa0: np.ndarray

    def __post_init__(self):
        for name in ("h", "EI", "kappa0"):
            arr = np.asarray(getattr(self, name), dtype=float)
            object.__setattr__(self, name, arr)
            if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
                raise ValueError(f"RodSpec.{name} must be a non-empty finite 1-D array")
        if not (self.h.shape == self.EI.shape == self.kappa0.shape):
            raise ValueError("RodSpec.h, EI and kappa0 must have the same length")
        if np.any(self.h <= 0.0) or np.any(self.EI <= 0.0):
            raise ValueError("RodSpec.h and EI must be > 0")

    @classmethod
    def uniform(cls, length: float, EI: float, segments: int, kappa0: float = 0.0) -> "RodSpec":
        """``segments`` equal segments over ``length`` [m], uniform EI [N m^2] and stress-free curvature [1/m]."""
        if not (math.isfinite(length) and length > 0.0) or int(segments) < 1:
            raise ValueError(f"rod length must be > 0 and segments >= 1, got {length!r}, {segments!r}")
        n = int(segments)
        return cls(np.full(n, length / n), np.full(n, float(EI)), np.full(n, float(kappa0)))

    @property
    def voronoi(self) -> np.ndarray:
        """l_k [m]: h_0 / 2 at the clamp, (h_{k-1} + h_k) / 2 at the inner nodes."""
        out = np.empty_like(self.h)
        out[0] = 0.5 * self.h[0]
        out[1:] = 0.5 * (self.h[:-1] + self.h[1:])
        return out

    @property
    def arc(self) -> np.ndarray:
        """(N+1,) arc length [m] of each node from the clamp."""
        return np.concatenate([[0.0], np.cumsum(self.h)])


@dataclass(frozen=True)
class NodalTerm:
    """One load as a potential of the node positions X (N+1, 2) [m]: ``fn(X) -> (V [J], G (N+1, 2) [N],
    H (2N+2, 2N+2) [N/m] or None)`` with G = dV/dX (the load on node k is -G[k]) and H its Hessian (None: zero).
    ``name`` labels the load in RodSolution.loads; ``tissue`` marks a load the environment exerts (summed in
    RodSolution.tissue_force)."""

    name: str
    fn: Callable
    tissue: bool = False


@dataclass
class RodSolution:
    """Equilibrium of solve_rod: ``phi`` (N,) segment angles [rad], ``nodes`` (N+1, 2) [m], ``loads`` name -> (N+1, 2)
    nodal forces ON the rod [N] of each NodalTerm, ``energy`` [J], ``iterations``, ``gradient`` the final max
    |dE/dphi| [N m]."""

    phi: np.ndarray
    nodes: np.ndarray
    loads: dict
    energy: float
    iterations: int
    gradient: float
    tissue_names: tuple = ()

    @property
    def tip(self) -> np.ndarray:
        return self.nodes[-1]

    @property
    def tip_angle(self) -> float:
        """The last segment's angle [rad] (the tangent at the free end)."""
        return float(self.phi[-1])

    @property
    def tissue_force(self) -> np.ndarray:
        """The resultant [N] of the loads marked ``tissue``."""
        out = np.zeros(2)
        for name in self.tissue_names:
            out += self.loads[name].sum(axis=0)
        return out


def _nodes(base: np.ndarray, spec: RodSpec, phi: np.ndarray):
    t = np.column_stack([np.cos(phi), np.sin(phi)])
    x = np.vstack([base, base + np.cumsum(spec.h[:, None] * t, axis=0)])
    return x, t


def _bending(spec: RodSpec, base_angle: float, phi: np.ndarray):
    """(energy [J], gradient (N,) [N m], the tridiagonal Hessian as a dense (N, N) [N m]) of the springs."""
    k = spec.EI / spec.voronoi
    d = np.diff(np.concatenate([[base_angle], phi])) - spec.kappa0 * spec.voronoi
    energy = 0.5 * float(np.sum(k * d * d))
    m = k * d
    grad = m.copy()
    grad[:-1] -= m[1:]
    hess = np.diag(k + np.concatenate([k[1:], [0.0]]))
    off = -k[1:]
    hess[np.arange(1, len(k)), np.arange(len(k) - 1)] = off
    hess[np.arange(len(k) - 1), np.arange(1, len(k))] = off
    return energy, grad, hess


def _evaluate(base, base_angle, spec, terms, phi, want_hessian=True):
    """Energy, dE/dphi, d2E/dphi2 (or None) and the terms' (V, G) at phi."""
    x, t = _nodes(base, spec, phi)
    energy, grad, hess = _bending(spec, base_angle, phi)
    n_nodes = x.shape[0]
    g_total = np.zeros((n_nodes, 2))
    h_total = np.zeros((2 * n_nodes, 2 * n_nodes)) if want_hessian else None
    parts = {}
    for term in terms:
        v, g, h = term.fn(x)
        parts[term.name] = g
        energy += v
        g_total += g
        if want_hessian and h is not None:
            h_total += h
    nrm = spec.h[:, None] * np.column_stack([-t[:, 1], t[:, 0]])  # dx_{k}/dphi_j = h_j n_j for k > j
    tail = np.cumsum(g_total[::-1], axis=0)[::-1][1:]  # sum over nodes k >= j+1 of G_k, (N, 2)
    grad = grad + np.einsum("ij,ij->i", nrm, tail)
    if want_hessian:
        n = len(phi)
        J = np.zeros((2 * n_nodes, n))
        lower = np.tril(np.ones((n, n)))  # node k+1 depends on segments 0..k
        J[2::2, :] = lower * nrm[:, 0][None, :]
        J[3::2, :] = lower * nrm[:, 1][None, :]
        hess = hess + J.T @ h_total @ J
        hess[np.diag_indices(n)] -= np.einsum("ij,ij->i", spec.h[:, None] * t, tail)
    return energy, grad, hess, parts, x


def solve_rod(base, base_angle: float, spec: RodSpec, terms: Sequence[NodalTerm] = (), phi0=None,
              tol: float = 1e-10, max_iter: int = 100) -> RodSolution:
    """The rod's static equilibrium: minimise E(phi) (module docstring) from ``phi0`` (N,) [rad] (None: straight
    along the clamp).  ``base`` (2,) [m] and ``base_angle`` [rad] are the clamp; ``terms`` the loads.  Converged
    when the Newton step is below ``tol`` [rad] on every angle; RuntimeError when max_iter Newton steps do not get
    there (never a silently wrong shape)."""
    base = np.asarray(base, dtype=float)
    n = len(spec.h)
    phi = np.full(n, float(base_angle)) if phi0 is None else np.array(phi0, dtype=float)
    if phi.shape != (n,) or not np.all(np.isfinite(phi)) or base.shape != (2,) or not np.all(np.isfinite(base)):
        raise ValueError(f"solve_rod: phi0 must be ({n},) and base (2,), finite")
    scale = float(np.max(spec.EI / spec.voronoi))
    for it in range(1, max_iter + 1):
        energy, grad, hess, parts, x = _evaluate(base, base_angle, spec, terms, phi)
        step = _newton_step(hess, grad, scale)
        alpha, e_new = 1.0, math.inf
        while alpha > 1e-8:
            e_new = _evaluate(base, base_angle, spec, terms, phi - alpha * step, want_hessian=False)[0]
            if e_new <= energy - 1e-4 * alpha * float(grad @ step) or e_new <= energy:
                break
            alpha *= 0.5
        if not math.isfinite(e_new):
            raise RuntimeError("solve_rod: the energy is not finite along the Newton step")
        phi = phi - alpha * step
        if alpha * float(np.max(np.abs(step))) < tol:
            energy, grad, _, parts, x = _evaluate(base, base_angle, spec, terms, phi, want_hessian=False)
            loads = {name: -g for name, g in parts.items()}
            return RodSolution(phi=phi, nodes=x, loads=loads, energy=energy, iterations=it,
                               gradient=float(np.max(np.abs(grad))),
                               tissue_names=tuple(t.name for t in terms if t.tissue))
    raise RuntimeError(f"solve_rod: no equilibrium within {max_iter} Newton steps (last step "
                       f"{float(np.max(np.abs(step))):.3g} rad)")


def _newton_step(hess: np.ndarray, grad: np.ndarray, scale: float) -> np.ndarray:
    """H^-1 g, with H + mu I (mu growing from 1e-9 of the largest spring stiffness [N m]) where H is not positive
    definite, so the step always goes down the energy."""
    mu = 0.0
    while True:
        try:
            c = cho_factor(hess + mu * np.eye(len(grad)), check_finite=False)
            return cho_solve(c, grad, check_finite=False)
        except LinAlgError:
            mu = max(mu * 10.0, 1e-9 * scale)
            if mu > 1e6 * scale:
                raise RuntimeError("solve_rod: the Hessian cannot be made positive definite") from None


# ------------------------------------------------------------------ loads
def tip_force_term(force, name: str = "tip", tissue: bool = True) -> NodalTerm:
    """A constant force ``force`` (2,) [N] on the last node: V = -F . x_N."""
    f = np.asarray(force, dtype=float)

    def fn(x):
        g = np.zeros_like(x)
        g[-1] = -f
        return float(-f @ x[-1]), g, None
    return NodalTerm(name, fn, tissue)


def gravity_term(spec: RodSpec, weight_per_length: float, direction, name: str = "gravity") -> NodalTerm:
    """The rod's own weight, ``weight_per_length`` q [N/m] (rho A g) along the unit ``direction`` (2,): each
    segment's weight q h_k at its midpoint, i.e. half on each of its nodes; V = -sum q h_k d . (x_k + x_{k+1}) / 2.
    The clamp's node takes its share, which does not load the rod."""
    d = np.asarray(direction, dtype=float)
    w = np.zeros(len(spec.h) + 1)
    w[:-1] += 0.5 * weight_per_length * spec.h
    w[1:] += 0.5 * weight_per_length * spec.h
    g = -w[:, None] * d[None, :]

    def fn(x):
        return float(np.sum(g * x)), g, None
    return NodalTerm(name, fn, False)


def half_plane_term(point, normal, stiffness: float, nodes=None, name: str = "contact") -> NodalTerm:
    """Penalty contact with the half-plane (x - point) . normal < 0 (unit ``normal`` (2,) out of the solid):
    V = k/2 sum_k min(gap_k, 0)^2 over ``nodes`` (indices; None: all but the clamp), ``stiffness`` k [N/m]; the
    node's penetration is its normal load / k."""
    p, nrm = np.asarray(point, dtype=float), np.asarray(normal, dtype=float)
    outer = np.outer(nrm, nrm)

    def fn(x):
        idx = np.arange(1, x.shape[0]) if nodes is None else np.asarray(nodes, dtype=int)
        gap = (x[idx] - p) @ nrm
        pen = np.minimum(gap, 0.0)
        g = np.zeros_like(x)
        g[idx] = stiffness * pen[:, None] * nrm[None, :]
        h = np.zeros((2 * x.shape[0],) * 2)
        for k in idx[pen < 0.0]:
            h[2 * k:2 * k + 2, 2 * k:2 * k + 2] = stiffness * outer
        return 0.5 * stiffness * float(pen @ pen), g, h
    return NodalTerm(name, fn, True)


def static_cantilever(length: float, EI: float, force, segments: int = 100, angle: float = 0.0,
                      kappa0: float = 0.0):
    """A straight (or precurved, ``kappa0`` [1/m]) cantilever of ``length`` [m] and ``EI`` [N m^2] clamped at the
    origin with its tangent at ``angle`` [rad], a constant tip force ``force`` (2,) [N] (same frame): (centerline
    (segments+1, 2) [m], tip angle [rad]).  The load is stepped up in increments so that a large load does not
    start Newton far from its equilibrium."""
    spec = RodSpec.uniform(length, EI, segments, kappa0)
    f = np.asarray(force, dtype=float)
    phi = None
    steps = max(1, int(math.ceil(float(np.hypot(*f)) * length**2 / EI / 0.5)))
    for k in range(1, steps + 1):
        sol = solve_rod(np.zeros(2), angle, spec, [tip_force_term(f * k / steps)], phi0=phi)
        phi = sol.phi
    return sol.nodes, sol.tip_angle
