"""The observation's conversion to the clamp frame (ctr_force.sensing.observation_to_clamp_frame) against a known
placement.  Acceptance 3 of ctr_force (issue 6: rendered, segmented loaded wires -> estimate_force, against the
truth) renders with the simulator, so it lives above it: ctr_sim/test/test_force_eval.py (ctr_sim.force_eval).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ctr_force import sensing


def _rot(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def test_observation_to_clamp_frame_undoes_a_known_placement():
    beam = pytest.importorskip("ctr_kinematics.beam")
    cant = beam.solve_cantilever(5e-3, 57.85e9 * math.pi * (0.07e-3) ** 4 / 64, math.radians(20), 1.5)
    _, x, y = cant.shape(np.linspace(0, 5e-3, 50))
    a, th1 = np.array([1.2e-3, -0.4e-3]), math.radians(17)
    pts_o = a + np.column_stack([x, y]) @ _rot(th1).T
    theta_l, tip_a, cl_a = sensing.observation_to_clamp_frame(a, th1, th1 + math.radians(20), pts_o[-1], pts_o)
    assert theta_l == pytest.approx(math.radians(20), abs=1e-15)
    np.testing.assert_allclose(tip_a, cant.tip, atol=1e-15)
    # the tip is the centreline's last point: dropped from the centreline so it is not counted twice
    assert cl_a.shape == (49, 2)
    np.testing.assert_allclose(cl_a, np.column_stack([x, y])[:-1], atol=1e-15)
    # a tip that is not the last centreline point keeps every point
    _, _, cl_b = sensing.observation_to_clamp_frame(a, th1, th1, pts_o[-1] + 1e-6, pts_o)
    assert cl_b.shape == (50, 2)
    with pytest.raises(ValueError, match="exit"):
        sensing.observation_to_clamp_frame([np.nan, 0.0], 0.0, 0.1)
    with pytest.raises(ValueError, match="centerline"):
        sensing.observation_to_clamp_frame([0.0, 0.0], 0.0, 0.1, centerline=np.zeros((4, 3)))
