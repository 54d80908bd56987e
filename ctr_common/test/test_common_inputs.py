"""ctr_common's input validation: every rule fires at its bound and not below; interpolation is exact for
linear motion; messages are checked field by field (duck-typed stand-ins, no ROS needed)."""
from types import SimpleNamespace as NS

import numpy as np
import pytest

from ctr_common.inputs import FRAME_O, JointHistory, parse_observation
from ctr_common.validate import DropCounter, InputError, check_stamp, joint_map, require_finite


def cause(fn, *a, **k):
    with pytest.raises(InputError) as e:
        fn(*a, **k)
    return e.value.cause


def test_check_stamp_bounds():
    check_stamp(10.0 - 0.1 + 1e-9, 10.0, 0.1)                 # just inside the age limit
    assert cause(check_stamp, 10.0 - 0.1 - 1e-6, 10.0, 0.1) == "stale"
    check_stamp(10.0 + 0.05 - 1e-9, 10.0, 0.1, max_future_s=0.05)
    assert cause(check_stamp, 10.0 + 0.05 + 1e-6, 10.0, 0.1, max_future_s=0.05) == "future"
    assert cause(check_stamp, 0.0, 10.0, 0.1) == "no_stamp"
    assert cause(check_stamp, float("nan"), 10.0, 0.1) == "no_stamp"


def test_joint_map_rules():
    assert joint_map(["a", "b", "x"], [1.0, 2.0, 3.0], ["b", "a"]) == {"b": 2.0, "a": 1.0}
    assert cause(joint_map, ["a", "a"], [1.0, 2.0], ["a"]) == "bad_names"
    assert cause(joint_map, ["a", "b"], [1.0], ["a"]) == "bad_size"
    assert cause(joint_map, ["a"], [1.0], ["a", "b"]) == "missing_joint"
    assert cause(joint_map, ["a"], [float("inf")], ["a"]) == "non_finite"
    assert cause(require_finite, "x", [1.0, np.nan]) == "non_finite"


def test_drop_counter_throttles_per_cause():
    now = [0.0]
    c = DropCounter(log_period_s=5.0, clock=lambda: now[0])
    assert c.drop("nan") is True           # first of a cause: log
    assert c.drop("nan") is False          # within the period: count only
    assert c.drop("stale") is True         # another cause logs on its own
    now[0] = 5.0
    assert c.drop("nan") is True           # period elapsed
    assert c.counts == {"nan": 3, "stale": 1} and c.dropped == 4
    assert c.as_dict()["dropped_nan"] == "3"


def test_joint_history_interpolates_linear_motion_exactly():
    h = JointHistory(["x", "y"])
    for k in range(20):
        t = 1.0 + 1e-3 * k
        h.add(t, {"x": 2.0 * t, "y": -t + 0.5})
    for t in (1.0, 1.0034567, 1.019):
        q = h.at(t, max_gap_s=0.01)
        assert q["x"] == pytest.approx(2.0 * t, abs=1e-12) and q["y"] == pytest.approx(-t + 0.5, abs=1e-12)
    assert h.at(1.019 + 0.005, 0.01)["x"] == pytest.approx(2.0 * 1.019)      # held at the newest, within the gap
    assert cause(h.at, 1.019 + 0.02, 0.01) == "joints_stale"
    assert cause(h.at, 1.0 - 0.02, 0.01) == "joints_too_old"
    assert cause(h.add, 0.5, {"x": 0.0, "y": 0.0}) == "out_of_order"
    g = JointHistory(["x"])
    g.add(1.0, {"x": 0.0})
    g.add(1.5, {"x": 1.0})
    assert cause(g.at, 1.2, 0.1) == "joints_gap"
    assert cause(JointHistory(["x"]).at, 1.0, 0.1) == "no_joints"


def _obs(**over):
    m = NS(header=NS(stamp=NS(sec=10, nanosec=0), frame_id=FRAME_O), valid=True, confidence=0.9,
           exit_angle=0.1, tip_angle=0.3, exit=NS(x=1e-3, y=2e-4, z=0.0), tip=NS(x=5e-3, y=1e-3, z=0.0),
           centerline_x=[1e-3, 3e-3, 5e-3], centerline_y=[2e-4, 5e-4, 1e-3], hole_valid=False,
           hole=NS(x=float("nan"), y=float("nan"), z=0.0), inserted_length=float("nan"))
    for k, v in over.items():
        setattr(m, k, v)
    return m


def test_parse_observation_rules():
    o = parse_observation(_obs(), 10.01, 0.5)
    assert o.valid and o.centerline.shape == (3, 2) and o.tip[0] == 5e-3
    assert parse_observation(_obs(valid=False, tip_angle=float("nan")), 10.01, 0.5).valid is False
    assert cause(parse_observation, _obs(centerline_y=[0.0]), 10.01, 0.5) == "bad_size"
    assert cause(parse_observation, _obs(tip_angle=float("nan")), 10.01, 0.5) == "non_finite"
    assert cause(parse_observation, _obs(confidence=1.5), 10.01, 0.5) == "bad_confidence"
    assert cause(parse_observation, _obs(header=NS(stamp=NS(sec=10, nanosec=0), frame_id="map")),
                 10.01, 0.5) == "bad_frame"
    assert cause(parse_observation, _obs(), 11.0, 0.5) == "stale"
    # the hole: ignored without hole_valid (NaN there), checked with it
    assert o.hole is None and o.inserted_length is None
    h = parse_observation(_obs(hole_valid=True, hole=NS(x=4e-3, y=8e-4, z=0.0), inserted_length=1e-3), 10.01, 0.5)
    assert np.array_equal(h.hole, [4e-3, 8e-4]) and h.inserted_length == 1e-3
    for bad in (dict(hole=NS(x=float("nan"), y=0.0, z=0.0), inserted_length=1e-3),
                dict(hole=NS(x=4e-3, y=8e-4, z=0.0), inserted_length=-1e-4),
                dict(hole=NS(x=4e-3, y=8e-4, z=0.0), inserted_length=float("inf"))):
        assert cause(parse_observation, _obs(hole_valid=True, **bad), 10.01, 0.5) == "bad_hole"


def test_require_covariance():
    from ctr_common.validate import require_covariance

    assert require_covariance("c", [1e-10, 2e-11, 2e-11, 1e-10]).shape == (2, 2)
    assert require_covariance("c", [0.0, 0.0, 0.0, 0.0]).sum() == 0.0          # zero (certain) is allowed
    assert cause(require_covariance, "c", [-1e-6, 0.0, 0.0, 1e-6]) == "non_psd"   # negative variance
    assert cause(require_covariance, "c", [1e-10, 1e-6, 1e-6, 1e-10]) == "non_psd"  # indefinite
    assert cause(require_covariance, "c", [1e-10, 1e-12, -1e-12, 1e-10]) == "non_psd"  # asymmetric
    assert cause(require_covariance, "c", [1.0, 0.0, 0.0]) == "bad_size"
    assert cause(require_covariance, "c", [np.nan, 0.0, 0.0, 1.0]) == "non_finite"
