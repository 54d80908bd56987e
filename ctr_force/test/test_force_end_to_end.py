"""Acceptance 3 of ctr_force (issue 6): rendered, segmented loaded wires -> estimate_force, against the truth.

The truth is ctr_kinematics.beam's exact shape for a known load (independent of ctr_force.sensing's own
elastica), rendered by ctr_sim.render and segmented by ctr_vision.segment; see ctr_force.evaluate.
CI-sized sample; the full run is `python -m ctr_force.evaluate --frames 200 --seed 1`.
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


def test_end_to_end_rendered_segmented_loaded_wires():
    pytest.importorskip("ctr_sim.render")
    pytest.importorskip("ctr_vision.evaluate")
    from ctr_force import evaluate

    st = evaluate.run_evaluation(frames=30, seed=7, calibration_frames=14)
    print(f"\nend to end: noise {st['noise_std']}; valid {st['valid']}/{st['estimates']}; normal p95 "
          f"{100 * st['normal_rel_p95']:.2f} % (prior {100 * st['normal_prior_rel_p95']:.2f} %); |F| p95 "
          f"n_interval {100 * st['n_interval_magnitude_rel_p95']:.1f} % contact "
          f"{100 * st['contact_magnitude_rel_p95']:.1f} %; coverage {st['n_interval_coverage95']:.2f} / "
          f"{st['contact_coverage95']:.2f}")
    assert st["estimates"] >= 27 and st["valid"] >= 0.85 * st["estimates"]
    # the goal of issue 6: the normal component within 10 % (p95) for |F_n| > 0.5 mN (measured ~3 %)
    assert st["scored"] >= 20
    assert st["normal_rel_p95"] < 0.10
    assert st["normal_prior_rel_p95"] < 0.10
    # |F| under the direction prior (measured p95 8-15 %).  Its 95 % interval covers the truth in only
    # 0.67-1.0 of the frames (GAP, reported): the segmenter's error is dominated by the exit-angle error, a
    # rotation of the whole observed wire about A, which a per-point std does not describe; the measured
    # std then depends on how many large exit errors the calibration sample holds.
    assert st["contact_magnitude_rel_p95"] < 0.25
    assert st["n_interval_magnitude_rel_p95"] < 0.30
    assert st["contact_coverage95"] >= 0.5 and st["n_interval_coverage95"] >= 0.5
