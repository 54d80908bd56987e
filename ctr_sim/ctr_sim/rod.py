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
* V_j are the loads as potentials of the node positions (RodLoads): constant nodal forces (a tip force -F . x_N,
  the weight), penalty walls along an axis (a half-plane, a channel's walls), an annulus (a curved bore), a pin
  holding a point of the rod, and friction written as incremental potentials: viscous (c/2 of the squared step
  from the previous configuration, so that its gradient is the friction force of the step) and elastic-plastic
  Coulomb (a stick spring up to mu N about an anchor, then the constant mu N).  E is minimised by Newton's method
  on phi with a backtracking line search (Levenberg damping where the Hessian is indefinite: a rod near
  buckling), in the compiled ctr_sim._rod (src/rod.cpp), the only implementation.

Nothing here is the elastica's closed form: the tests check this model against it, against the linear cantilever
and the uniformly loaded cantilever in closed form, and against finite differences of its own energy.
SI units throughout: m, rad, N, N m^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ctr_sim import _rod

__all__ = ["RodSpec", "RodLoads", "RodSolution", "solve_rod", "rod_energy", "static_cantilever"]

_NAN = float("nan")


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
            arr = np.ascontiguousarray(getattr(self, name), dtype=float)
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
    def n(self) -> int:
        return len(self.h)

    @property
    def arc(self) -> np.ndarray:
        """(N+1,) arc length [m] of each node from the clamp."""
        return np.concatenate([[0.0], np.cumsum(self.h)])


_COLUMNS = {"box": 7, "annulus": 5, "friction": 6, "viscous": 5}


@dataclass
class RodLoads:
    """The loads on a rod of ``n`` segments (nodes 0..n; node 0 is the clamp, so rows name nodes 1..n), each with a
    ``label`` under which RodSolution.loads reports its nodal forces.  Every row-adding method takes one node or an
    array of nodes and per-node or shared values.  Frame: the caller's (the clamp's base and angle are in it too);
    SI units."""

    n: int
    force: np.ndarray = None
    _blocks: dict = field(default_factory=lambda: {k: [] for k in _COLUMNS})
    pin: tuple | None = None  # (segment j, weight w, hole (2,), stiffness, label)

    def __post_init__(self):
        self.force = np.zeros((self.n + 1, 2))

    def _add(self, kind: str, label: str, nodes, *columns) -> None:
        nodes = np.atleast_1d(np.asarray(nodes, dtype=np.int64))
        if nodes.size == 0:
            return
        data = np.column_stack([np.broadcast_to(np.asarray(c, dtype=float), nodes.shape) for c in columns])
        self._blocks[kind].append((label, nodes, data))

    def add_force(self, node: int, force) -> None:
        """A constant force (2,) [N] on ``node``."""
        self.force[node] += np.asarray(force, dtype=float)

    def add_weight(self, spec: RodSpec, weight_per_length: float, direction, first_segment: int = 0) -> None:
        """The weight q [N/m] (rho A g) along the unit ``direction`` of segments first_segment.., each q h_k at its
        midpoint, i.e. half on each of its two nodes (the clamp's share does not load the rod)."""
        d = np.asarray(direction, dtype=float)
        w = 0.5 * weight_per_length * spec.h[first_segment:]
        self.force[first_segment:-1] += w[:, None] * d
        self.force[first_segment + 1:] += w[:, None] * d

    def add_box(self, label: str, nodes, origin, axis, lower=None, upper=None, stiffness: float = 1e4) -> None:
        """Penalty walls keeping each of ``nodes`` within lower <= (x - origin) . axis <= upper [m] (None: no wall
        there), ``axis`` unit, ``stiffness`` k [N/m]: V = k/2 violation^2 (the node sits violation = load / k
        inside the wall)."""
        o, a = np.asarray(origin, dtype=float), np.asarray(axis, dtype=float)
        lo, hi = _NAN if lower is None else float(lower), _NAN if upper is None else float(upper)
        self._add("box", label, nodes, o[0], o[1], a[0], a[1], lo, hi, float(stiffness))

    def add_annulus(self, label: str, nodes, centre, radius: float, half_width: float, stiffness: float) -> None:
        """Penalty walls keeping each of ``nodes`` within radius +- half_width [m] of ``centre`` (a curved bore)."""
        c = np.asarray(centre, dtype=float)
        self._add("annulus", label, nodes, c[0], c[1], float(radius), float(half_width), float(stiffness))

    def add_friction(self, label: str, nodes, anchors, tangent, limits, stiffness: float) -> None:
        """Elastic-plastic Coulomb friction of ``nodes`` along the unit ``tangent``: a spring of ``stiffness``
        [N/m] to each ``anchors`` row (2,) [m] up to ``limits`` = mu N [N], then the constant limit (it slides)."""
        a, t = np.atleast_2d(np.asarray(anchors, dtype=float)), np.asarray(tangent, dtype=float)
        self._add("friction", label, nodes, a[:, 0], a[:, 1], t[0], t[1], limits, float(stiffness))

    def add_viscous(self, label: str, nodes, previous, axis, coefficients) -> None:
        """Viscous friction of ``nodes`` along the unit ``axis`` as an incremental potential c/2 ((x - previous) .
        axis)^2, ``coefficients`` c = (friction per speed) / dt [N/m]: its force is that of the step's speed."""
        p, a = np.atleast_2d(np.asarray(previous, dtype=float)), np.asarray(axis, dtype=float)
        self._add("viscous", label, nodes, p[:, 0], p[:, 1], a[0], a[1], coefficients)

    def set_pin(self, label: str, segment: int, weight: float, hole, stiffness: float) -> None:
        """Hold the point (1 - w) x_j + w x_{j+1} of segment j at ``hole`` (2,) [m] (penalty k/2 |p - H|^2)."""
        self.pin = (int(segment), float(weight), np.asarray(hole, dtype=float), float(stiffness), label)

    def arrays(self) -> tuple:
        """The compiled solver's arguments after phi0: force, then (nodes, data) of each row kind, then the pin."""
        out = [np.ascontiguousarray(self.force)]
        for kind, cols in _COLUMNS.items():
            blocks = self._blocks[kind]
            out.append(np.concatenate([b[1] for b in blocks]) if blocks else np.zeros(0, dtype=np.int64))
            out.append(np.concatenate([b[2] for b in blocks]) if blocks else np.zeros((0, cols)))
        out += [-1, 0.0, np.zeros(2), 0.0] if self.pin is None else list(self.pin[:4])
        return tuple(out)

    def labelled(self, forces: dict, pin_force: np.ndarray) -> dict:
        """label -> (N+1, 2) nodal forces ON the rod [N] from the solver's per-row forces (kind -> (M, 2))."""
        out = {}
        for kind, blocks in self._blocks.items():
            start = 0
            for label, nodes, _ in blocks:
                arr = out.setdefault(label, np.zeros((self.n + 1, 2)))
                np.add.at(arr, nodes, forces[kind][start:start + nodes.size])
                start += nodes.size
        if self.pin is not None:
            j, w, _, _, label = self.pin
            arr = out.setdefault(label, np.zeros((self.n + 1, 2)))
            arr[j] += (1.0 - w) * pin_force
            arr[j + 1] += w * pin_force
        return out


@dataclass
class RodSolution:
    """Equilibrium of solve_rod: ``phi`` (N,) segment angles [rad], ``nodes`` (N+1, 2) [m], ``loads`` label ->
    (N+1, 2) nodal forces ON the rod [N], ``energy`` [J], ``iterations`` (Newton steps), ``gradient`` the final max
    |dE/dphi| [N m]."""

    phi: np.ndarray
    nodes: np.ndarray
    loads: dict
    energy: float
    iterations: int
    gradient: float

    @property
    def tip(self) -> np.ndarray:
        return self.nodes[-1]

    @property
    def tip_angle(self) -> float:
        """The last segment's angle [rad] (the tangent at the free end)."""
        return float(self.phi[-1])

    def resultant(self, labels) -> np.ndarray:
        """The resultant [N] of the loads under ``labels`` (absent labels: no load)."""
        out = np.zeros(2)
        for name in labels:
            if name in self.loads:
                out += self.loads[name].sum(axis=0)
        return out


def _check(base, spec: RodSpec, loads: RodLoads, phi):
    base = np.ascontiguousarray(base, dtype=float)
    if base.shape != (2,) or not np.all(np.isfinite(base)) or loads.n != spec.n:
        raise ValueError(f"solve_rod: base must be a finite (2,) and loads for {spec.n} segments")
    phi = np.ascontiguousarray(phi, dtype=float)
    if phi.shape != (spec.n,) or not np.all(np.isfinite(phi)):
        raise ValueError(f"solve_rod: phi must be a finite ({spec.n},) array [rad]")
    return base, phi


def solve_rod(base, base_angle: float, spec: RodSpec, loads: RodLoads | None = None, phi0=None,
              tol: float = 1e-10, max_iter: int = 100) -> RodSolution:
    """The rod's static equilibrium: minimise E(phi) (module docstring) from ``phi0`` (N,) [rad] (None: straight
    along the clamp).  ``base`` (2,) [m] and ``base_angle`` [rad] are the clamp, ``loads`` a RodLoads (None: none).
    Converged when the Newton step is below ``tol`` [rad] on every angle; RuntimeError when max_iter steps do not
    get there (never a silently wrong shape), ValueError for bad arguments."""
    loads = RodLoads(spec.n) if loads is None else loads
    base, phi = _check(base, spec, loads, np.full(spec.n, float(base_angle)) if phi0 is None else phi0)
    out = _rod.solve(base, float(base_angle), spec.h, spec.EI, spec.kappa0, phi, *loads.arrays(), float(tol),
                     int(max_iter))
    phi, nodes, box, ann, fr, vis, pin, energy, iterations, gradient = out
    forces = dict(box=box, annulus=ann, friction=fr, viscous=vis)
    return RodSolution(phi=phi, nodes=nodes, loads=loads.labelled(forces, pin[0]), energy=float(energy),
                       iterations=int(iterations), gradient=float(gradient))


def rod_energy(base, base_angle: float, spec: RodSpec, loads: RodLoads, phi) -> tuple:
    """(E [J], dE/dphi (N,) [N m], d2E/dphi2 (N, N) [N m]) of the problem solve_rod minimises, at ``phi``: what
    Newton's method uses, exposed so that tests can hold it to finite differences of E."""
    base, phi = _check(base, spec, loads, phi)
    e, g, h = _rod.energy(base, float(base_angle), spec.h, spec.EI, spec.kappa0, phi, *loads.arrays())
    return float(e), np.asarray(g), np.asarray(h)


def static_cantilever(length: float, EI: float, force, segments: int = 100, angle: float = 0.0,
                      kappa0: float = 0.0):
    """A straight (or precurved, ``kappa0`` [1/m]) cantilever of ``length`` [m] and ``EI`` [N m^2] clamped at the
    origin with its tangent at ``angle`` [rad], a constant tip force ``force`` (2,) [N] (same frame): (centerline
    (segments+1, 2) [m], tip angle [rad]).  The load is stepped up in increments of about 0.5 EI / L^2 so that a
    large load does not start Newton far from its equilibrium."""
    spec = RodSpec.uniform(length, EI, segments, kappa0)
    f = np.asarray(force, dtype=float)
    phi = None
    steps = max(1, int(math.ceil(float(np.hypot(*f)) * length**2 / EI / 0.5)))
    for k in range(1, steps + 1):
        loads = RodLoads(spec.n)
        loads.add_force(spec.n, f * k / steps)
        sol = solve_rod(np.zeros(2), angle, spec, loads, phi0=phi)
        phi = sol.phi
    return sol.nodes, sol.tip_angle
