"""Acceptance 3 of ctr_force (issue 6): rendered, segmented loaded wires -> estimate_force, against the truth.

The truth is ctr_kinematics.beam's exact shape for a known load (independent of ctr_force.sensing's own
elastica), rendered by ctr_sim.render and segmented by ctr_vision.segment; see ctr_sim.force_eval.
CI-sized sample; the full run is `python -m ctr_sim.force_eval --frames 200 --seed 1`.
"""

from __future__ import annotations

import sys

for _name in ("ctr_sim", "ctr_force"):  # pytest importlib-mode placeholders shadow the real packages
    if getattr(sys.modules.get(_name), "__file__", None) is None:
        sys.modules.pop(_name, None)

from ctr_sim import force_eval  # noqa: E402


def test_end_to_end_rendered_segmented_loaded_wires():
    st = force_eval.run_evaluation(frames=30, seed=7, calibration_frames=14)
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
