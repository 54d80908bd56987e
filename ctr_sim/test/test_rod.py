"""ctr_sim.rod (the discretised Kirchhoff rod, compiled in ctr_sim._rod) against closed forms, an independent ODE
boundary-value solve, finite differences of its own energy and the clamp's moment balance."""

import math

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid, solve_bvp

from ctr_sim.rod import RodLoads, RodSpec, rod_energy, solve_rod, static_cantilever

EI, L = 6.8e-8, 5e-3  # the guide wire: 70 um NiTi [N m^2], its free length [m]


def _loaded(n, force, node=None):
    loads = RodLoads(n)
    loads.add_force(n if node is None else node, force)
    return loads


def test_small_tip_load_is_the_linear_cantilever():
    F = 1e-5  # [N] across the rod: tip deflection 6 um, well inside the linear range
    x, th = static_cantilever(L, EI, [0.0, F], segments=40)
    assert x[-1, 1] == pytest.approx(F * L**3 / (3 * EI), rel=2e-3)
    assert th == pytest.approx(F * L**2 / (2 * EI), rel=2e-3)
    assert x[-1, 0] == pytest.approx(L, abs=1e-8)   # inextensible


def _elastica_bvp(force, angle=0.0):
    """The large-deflection cantilever as a BVP: EI theta'' = F_x sin(theta) - F_y cos(theta), theta(0) = angle,
    theta'(L) = 0 (no tip moment); returns the tip (2,) and tip angle."""
    fx, fy = np.asarray(force) * L**2 / EI   # in u = s / L

    def f(u, y):
        return np.vstack([y[1], fx * np.sin(y[0]) - fy * np.cos(y[0])])

    def bc(ya, yb):
        return np.array([ya[0] - angle, yb[1]])

    u = np.linspace(0.0, 1.0, 200)
    sol = solve_bvp(f, bc, u, np.vstack([np.full_like(u, angle), np.zeros_like(u)]), tol=1e-10, max_nodes=100000)
    assert sol.success
    u = np.linspace(0.0, 1.0, 20001)
    th = sol.sol(u)[0]
    return L * np.array([cumulative_trapezoid(np.cos(th), u)[-1], cumulative_trapezoid(np.sin(th), u)[-1]]), th[-1]


@pytest.mark.parametrize("force", [(-1e-3, 2e-3), (0.0, 4e-3), (5e-4, -3e-3)])
def test_large_deflection_converges_to_the_elastica_at_second_order(force):
    tip, th = _elastica_bvp(force)
    errors = []
    for n in (20, 40, 80):
        x, t = static_cantilever(L, EI, force, segments=n)
        errors.append(float(np.hypot(*(x[-1] - tip))))
        assert t == pytest.approx(th, abs=2e-3 * 20 / n)
    assert errors[-1] < 2e-7                        # 0.01 px of the 20 um/px microscope at 80 segments
    assert 3.0 < errors[0] / errors[1] < 5.0 and 3.0 < errors[1] / errors[2] < 5.0   # O(h^2)


def test_own_weight_is_the_uniformly_loaded_cantilever():
    spec = RodSpec.uniform(L, EI, 60)
    q = 1e-3  # [N/m]: tip deflection q L^4 / (8 EI) = 1.1 um (linear)
    loads = RodLoads(spec.n)
    loads.add_weight(spec, q, [0.0, -1.0])
    sol = solve_rod([0.0, 0.0], 0.0, spec, loads)
    assert sol.tip[1] == pytest.approx(-q * L**4 / (8 * EI), rel=2e-3)
    assert sol.tip_angle == pytest.approx(-q * L**3 / (6 * EI), rel=2e-3)


def test_precurved_rod_free_lies_on_a_circle():
    kappa = 200.0  # [1/m]: 57 deg over 5 mm
    spec = RodSpec.uniform(L, EI, 30, kappa)
    sol = solve_rod([0.0, 0.0], 0.3, spec)
    h = L / 30
    assert sol.phi[-1] - sol.phi[0] == pytest.approx(kappa * (L - h), abs=1e-9)
    # the chords of a circle of radius h / (2 sin(kappa h / 2)) about the centre on the clamp's normal
    rho = h / (2 * math.sin(kappa * h / 2))
    first = np.array([math.cos(sol.phi[0]), math.sin(sol.phi[0])])   # the first chord, from the clamp
    mid = 0.5 * h * first
    centre = mid + math.sqrt(rho**2 - (h / 2) ** 2) * np.array([-first[1], first[0]])
    assert np.allclose(np.hypot(*(sol.nodes - centre).T), rho, atol=1e-12)


def _all_loads(spec):
    """Every load kind at once, each active at phi = the clamp's angle + a bend: walls violated, friction both in
    its stick and its slide range, viscous, the pin."""
    n = spec.n
    loads = RodLoads(n)
    loads.add_force(n, [-2e-4, 1e-3])
    loads.add_weight(spec, 2e-3, [0.0, -1.0])
    loads.add_box("wall", np.arange(n - 4, n + 1), [0.0, 0.4e-3], [0.0, -1.0], 0.0, None, 2e4)
    loads.add_box("slab", np.arange(3, 8), [1e-3, 0.0], [1.0, 0.0], -0.3e-3, 0.5e-3, 1e4)
    loads.add_annulus("bore", np.arange(1, 4), [0.0, 9.5e-3], 9.5e-3, 5e-6, 1e5)
    loads.add_friction("friction", [n - 1, n], [[4.0e-3, 0.5e-3], [4.9e-3, 0.6e-3]], [1.0, 0.0], [1e-4, 1e-3], 2e4)
    loads.add_viscous("viscous", np.arange(n - 6, n - 2), np.full((4, 2), 3e-3), [0.8, 0.6], 50.0)
    loads.set_pin("hole", n - 8, 0.3, [3.0e-3, 0.2e-3], 2e4)
    return loads


def test_gradient_and_hessian_are_the_energy_s_derivatives():
    spec = RodSpec(np.full(20, L / 20), np.linspace(EI, 2 * EI, 20), np.full(20, 30.0))
    loads = _all_loads(spec)
    phi = 0.1 + 0.25 * np.sin(np.linspace(0.0, 2.0, 20))
    base = np.array([1e-4, -2e-4])
    e, g, h = rod_energy(base, 0.1, spec, loads, phi)
    step = 1e-7
    for k in range(20):
        d = np.zeros(20)
        d[k] = step
        ep, gp, _ = rod_energy(base, 0.1, spec, loads, phi + d)
        em, gm, _ = rod_energy(base, 0.1, spec, loads, phi - d)
        assert g[k] == pytest.approx((ep - em) / (2 * step), rel=1e-5, abs=1e-9 * np.max(np.abs(g)))
        assert np.allclose(h[:, k], (gp - gm) / (2 * step), rtol=1e-4, atol=1e-6 * np.max(np.abs(h)))
    assert np.allclose(h, h.T)


def test_equilibrium_balances_the_clamp_moment():
    """At equilibrium the clamp's spring carries the moment of every load about the clamp: EI_0 (phi_0 -
    angle) / (h_0 / 2) = sum_k (x_k - x_0) x F_k (F_k every nodal load, walls, friction and pin included)."""
    spec = RodSpec(np.full(20, L / 20), np.full(20, EI), np.zeros(20))
    loads = _all_loads(spec)
    sol = solve_rod([0.0, 0.0], 0.1, spec, loads, tol=1e-13)
    total = loads.force.copy()
    for f in sol.loads.values():
        total += f
    r = sol.nodes - sol.nodes[0]
    moment = float(np.sum(r[:, 0] * total[:, 1] - r[:, 1] * total[:, 0]))
    spring = EI * (sol.phi[0] - 0.1) / (0.5 * spec.h[0])
    assert spring == pytest.approx(moment, rel=1e-6)
    assert any(np.any(f != 0.0) for k, f in sol.loads.items() if k in ("wall", "hole", "friction"))


def test_bad_arguments_and_no_convergence_are_errors():
    spec = RodSpec.uniform(L, EI, 10)
    with pytest.raises(ValueError):
        solve_rod([0.0, np.nan], 0.0, spec)
    with pytest.raises(ValueError):
        solve_rod([0.0, 0.0], 0.0, spec, phi0=np.zeros(9))
    with pytest.raises(ValueError):
        solve_rod([0.0, 0.0], 0.0, spec, RodLoads(11))
    bad = RodLoads(10)
    bad.add_box("wall", [11], [0.0, 0.0], [0.0, 1.0], 0.0)
    with pytest.raises(ValueError, match="out of range"):
        solve_rod([0.0, 0.0], 0.0, spec, bad)
    with pytest.raises(RuntimeError, match="no equilibrium"):
        solve_rod([0.0, 0.0], 0.0, spec, _loaded(10, [0.0, 5e-2]), max_iter=1)
    with pytest.raises(ValueError):
        RodSpec(np.array([1e-3, -1e-3]), np.array([EI, EI]), np.zeros(2))
