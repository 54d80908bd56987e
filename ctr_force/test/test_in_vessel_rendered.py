"""The in-vessel force estimate on RENDERED through-hole frames against the world's truth (issue 19; the bench is
bench/bench_force_rendered.py).

Six frames (ctr_sim.hole_frames: the harness's world punctured by a stage poke, two sequences of three poses with
the wire 0.5-3 mm through the hole and the true load at H between about -7 and +7 mN), rendered by the microscope's
renderer with its noise, segmented by vision's pipeline as in ORIENT / ADVANCE, estimated by the force node's
pipeline (force_node.yaml under suite.yaml) with the exit angle's share of the covariance at the node's default
(vessel_exit_angle_std_rad, as the suite ships it; pinned here).  The truth is the world's: its load's component
along (-sin theta, cos theta), theta the true tip angle (ctr_sim.report's convention).

The bound: |error| <= 3 sigma + FLOOR, sigma the published covariance along that normal.  FLOOR = 0.2 mN is the
model error the covariance does not carry: with vision's exit angle replaced by the truth (its share then zero), the
error beyond 3 sigma of the fit's own covariance was at most 0.19 mN over 135 rendered frames with vision's hole
(poses of seeds 10-12, not these).  Every frame here is of the regime the band is for (vision handed over its hole:
its exit angle is then 0.2-0.3 deg off, RMS); without the exit angle's term these frames miss the bound by up to
1.65 times it (the band without it, too narrow).  No timing is asserted.
"""

import math

import numpy as np
import pytest

from ctr_force.pipeline import PARAMETERS, ForceConfig, ForcePipeline
from ctr_sim.closed_loop import ClosedLoop, force_parameters
from ctr_sim.hole_frames import run_estimates, through_hole_frames

FLOOR = 0.2e-3           # [N] the model-error floor (module docstring)
CLAMP_STD = PARAMETERS["vessel_exit_angle_std_rad"][0]


@pytest.fixture(scope="module")
def frames():
    return list(through_hole_frames(sequences=2, per_sequence=3, seed=2))


@pytest.fixture(scope="module")
def estimates(frames):
    EI = ClosedLoop().robot.wire_EI
    params = force_parameters(overrides={"vessel_exit_angle_std_rad": CLAMP_STD})
    return [out for out, _ in run_estimates(frames, lambda: ForcePipeline(ForceConfig.from_parameters(params, EI)))]


def test_the_frames_are_through_the_hole_with_loads_of_both_signs(frames):
    assert len(frames) == 6
    assert all(f.inserted_length > 0.2e-3 for f in frames)
    normals = np.array([f.normal for f in frames])
    assert normals.max() > 3e-3 and normals.min() < -3e-3
    assert all(f.vision["valid"] and f.vision["hole"] is not None for f in frames)


def test_the_normal_load_lies_within_the_published_band(frames, estimates):
    for f, out in zip(frames, estimates):
        assert out is not None and out.valid, out
        assert out.reason == "through hole"
        nrm = np.array([-math.sin(f.tip_angle), math.cos(f.tip_angle)])
        err = float(out.force @ nrm) - f.normal
        sigma = math.sqrt(float(nrm @ out.covariance @ nrm))
        assert abs(err) <= 3.0 * sigma + FLOOR, (f.sequence, f.index, err, sigma)


def test_the_band_is_not_wider_than_the_exit_angle_explains(frames, estimates):
    """The band must stay informative: sigma along the normal at most 1 mN here (a 0.3 deg clamp std times about
    2 mN per degree, plus the shape's own share), so that the test above cannot pass on an inflated covariance."""
    for f, out in zip(frames, estimates):
        nrm = np.array([-math.sin(f.tip_angle), math.cos(f.tip_angle)])
        assert math.sqrt(float(nrm @ out.covariance @ nrm)) <= 1e-3
