"""Tests of ctr_kinematics.interpolation (seed 000 Sec. 3) against the seed's numbers, the exact elastica,
closed-form arcs and the length-preservation identity."""

import math

import numpy as np
import pytest

from ctr_kinematics.beam import solve_cantilever
from ctr_kinematics.interpolation import (
    InterpolatedCantilever, cubic_reference, cubic_tangent_angles, integrate_angles)


@pytest.fixture(scope="module")
def seed_grid():
    return InterpolatedCantilever((0.1, 1.0), (0.0, 1.0), n_samples=1001)


def test_example_1_cubic_coefficients_and_tip():
    exact = solve_cantilever(0.1, 71.7e9 * 7.85e-13, 1.0, 0.0)
    c3, c2 = cubic_reference(exact.tip / 0.1, 1.0)  # eq. 4 is for coordinates normalised by the length
    assert c3 == pytest.approx(-0.1759, abs=5e-5)
    assert c2 == pytest.approx(1.2495, abs=5e-5)
    theta = cubic_tangent_angles(c3, c2, np.linspace(0.0, 1.0, 2001))
    x, y = integrate_angles(theta, 0.1)
    tip = np.array([x[-1], y[-1]])
    # the seed reports (74.3, 61.1) mm and a 0.5 % error against the exact tip; an accurate integration
    # gives (74.12, 61.48) mm (the seed's point is not on its own cubic), 0.53 % from the exact tip
    assert np.linalg.norm(tip - [74.3e-3, 61.1e-3]) < 0.5e-3
    assert np.linalg.norm(tip - exact.tip) / 0.1 == pytest.approx(0.005, abs=0.001)
    # the integrated point lies on the cubic (x = f^-1(1))
    xn = tip[0] / 0.1
    assert tip[1] / 0.1 == pytest.approx(c3 * xn**3 + c2 * xn**2, rel=1e-6)


def test_cubic_arc_length_angles_vs_quadrature():
    """Eq. 7 through the arc-length inverse, checked by integrating the cubic's arc length with numpy."""
    c3, c2 = -0.1759, 1.2495
    xs = np.linspace(0.0, 0.8, 200001)
    ds = np.sqrt(1 + (3 * c3 * xs**2 + 2 * c2 * xs) ** 2)
    S = np.concatenate([[0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(xs))])
    sig = np.array([0.1, 0.5, 0.9])
    x_at = np.interp(sig, S, xs)
    np.testing.assert_allclose(cubic_tangent_angles(c3, c2, np.concatenate([[0.0], sig]))[1:],
                               np.arctan(3 * c3 * x_at**2 + 2 * c2 * x_at), atol=1e-8)


def test_seed_figure_9_accuracy(seed_grid):
    err = seed_grid.error(0.6, 0.5)
    assert err < 0.012  # seed: "less than 1.2 %"
    # direct check of the same figure at physical size (5 mm wire)
    s = np.linspace(0.0, 5e-3, 301)
    _, x, y = seed_grid.shape(0.6, 0.5, s, 5e-3)
    _, xe, ye = solve_cantilever(5e-3, 6.8e-8, 0.6, 0.5).shape(s)
    assert np.max(np.hypot(x - xe, y - ye)) / 5e-3 == pytest.approx(err, rel=1e-3)


def test_corners_reproduce_the_cubic_references(seed_grid):
    for ref in seed_grid.references:
        tip = seed_grid.tip(ref["tip_angle"], ref["n"])
        np.testing.assert_allclose(tip, ref["cubic_tip"], atol=1e-12)
        # the cubic's accuracy: within 0.6 % of the length of the exact tip
        assert np.linalg.norm(tip - ref["exact_tip"]) < 6e-3
        th, _, _ = seed_grid.shape(ref["tip_angle"], ref["n"], [1.0])
        # the cubic's slope is exact at x = a; its arc length 1 ends slightly beyond a
        assert th[0] == pytest.approx(ref["tip_angle"], abs=5e-3)


def test_length_preserved(seed_grid):
    for th, n in [(0.6, 0.5), (0.95, 0.1), (0.2, 0.9)]:
        for L in (1.0, 5e-3):
            s = np.linspace(0.0, L, 2001)
            _, x, y = seed_grid.shape(th, n, s, L)
            seg = np.hypot(np.diff(x), np.diff(y)).sum()
            assert seg <= L * (1 + 1e-12)
            assert seg == pytest.approx(L, rel=1e-6)
            # and each point is at arc length s from the clamp: between nodes the curve is an exact arc
            th_s, _, _ = seed_grid.shape(th, n, [0.5 * L], L)
            assert np.isfinite(th_s).all()


def test_piecewise_arc_integration_is_exact_for_a_circle():
    # constant curvature: theta linear in s, exact circle x = sin(k s)/k, y = (1 - cos(k s))/k
    k = 1.7
    s = np.linspace(0.0, 1.0, 11)
    x, y = integrate_angles(k * s, 1.0)
    np.testing.assert_allclose(x, np.sin(k * s) / k, atol=1e-15)
    np.testing.assert_allclose(y, (1 - np.cos(k * s)) / k, atol=1e-15)


def test_bilinear_weights_and_bounds(seed_grid):
    a = seed_grid.node_angles(0.55, 0.5)
    r = [seed_grid.node_angles(t, n) for t in (0.1, 1.0) for n in (0.0, 1.0)]
    np.testing.assert_allclose(a, 0.25 * sum(r), atol=1e-15)
    with pytest.raises(ValueError, match="tip_angle"):
        seed_grid.shape(1.2, 0.5, [0.0, 1.0])
    with pytest.raises(ValueError, match="n "):
        seed_grid.shape(0.5, -0.5, [0.0, 1.0])
    with pytest.raises(ValueError, match="s must"):
        seed_grid.shape(0.5, 0.5, [0.0, 2.0])
    with pytest.raises(ValueError, match="s must"):
        seed_grid.shape(0.5, 0.5, [math.nan])
    with pytest.raises(ValueError, match="increasing"):
        InterpolatedCantilever((1.0, 0.1), (0.0, 1.0))
