"""GuideWireSegmenter.segment(axial_load=False) on wires loaded through a hole, rendered with ctr_sim.render
(ctr_sim.vision_eval.draw_through_hole_frame builds the truth independently of the segmenter: the exact
cantilever loaded across the wire at the hole H, a straight piece beyond H along the channel, ctr_sim.world
"Inside the vessel").  Exit angles are read against the cantilever's clamp tangent."""
import math
import sys

import numpy as np
import pytest

for _name in ("ctr_sim", "ctr_vision"):  # pytest importlib-mode placeholders shadow the real packages
    if getattr(sys.modules.get(_name), "__file__", None) is None:
        sys.modules.pop(_name, None)

from ctr_sim.vision_eval import draw_through_hole_frame, load_robot, wire_EI  # noqa: E402
from ctr_vision.segment import GuideWireSegmenter  # noqa: E402


def test_no_axial_load_reads_the_exit_angle_of_a_wire_loaded_through_a_hole():
    robot = load_robot()
    EI = wire_EI(robot)
    rng = np.random.default_rng(11)
    err = {True: [], False: []}
    for _ in range(16):
        img, cal, exit_angle, _ = draw_through_hole_frame(rng, robot, EI)
        for axial in (True, False):
            res = GuideWireSegmenter(cal).segment(img, axial_load=axial)
            assert res.valid, res.reason
            err[axial].append(math.degrees(res.exit_angle - exit_angle))
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}
    print(f"\nexit angle error RMS: full model {rms[True]:.2f} deg, no axial load {rms[False]:.2f} deg; "
          f"max |.| {np.max(np.abs(err[True])):.2f} / {np.max(np.abs(err[False])):.2f} deg")
    # measured over 4 x 24 such frames (rng seeds 11-14): 0.45-0.57 deg RMS, max 1.0-1.2 deg without the axial
    # load; 1.1-1.3 deg RMS, max 2.0-3.3 deg with it (before the centreline took the wire's own edges, which
    # the agar surface along the channel no longer biases: 0.46-0.52 against 1.6-1.8 deg RMS; issue 5's bound
    # for random free and contact frames is 0.5 deg RMS)
    assert rms[False] <= 0.65 and np.max(np.abs(err[False])) <= 1.5
    assert rms[False] < 0.6 * rms[True]


def test_a_wire_fed_on_through_the_hole_is_fitted_as_a_cantilever_and_a_line():
    """With 0.8-2.5 mm fed on into the channel (mode II) one elastica cannot follow the wire (its moment vanishes
    at H, not at the tip): without the axial load the segmenter fits the cantilever to H and a line beyond it, so
    the exit angle is the cantilever's and the tip angle the channel's."""
    robot = load_robot()
    EI = wire_EI(robot)
    rng = np.random.default_rng(5)
    err_exit, err_tip, err_tip_full = [], [], []
    for _ in range(12):
        img, cal, exit_angle, u = draw_through_hole_frame(rng, robot, EI, inserted=(0.8e-3, 2.5e-3))
        res = GuideWireSegmenter(cal).segment(img, axial_load=False)
        full = GuideWireSegmenter(cal).segment(img)
        assert res.valid and full.valid, (res.reason, full.reason)
        err_exit.append(math.degrees(res.exit_angle - exit_angle))
        err_tip.append(math.degrees(res.tip_angle - u))
        err_tip_full.append(math.degrees(full.tip_angle - u))
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    print(f"\nfed on: exit angle RMS {rms(err_exit):.2f} deg, tip angle RMS {rms(err_tip):.2f} deg "
          f"(one elastica with any load: tip {rms(err_tip_full):.2f} deg)")
    assert rms(err_exit) <= 0.6 and rms(err_tip) <= 0.3


def test_the_kinked_fit_finds_the_hole_and_a_hint_changes_nothing_but_the_search():
    """The hole H and the inserted length l_in the kinked fit reports, against the rendered truth
    (draw_through_hole_frame, built with ctr_kinematics.beam).  Across the wire H is exact to 5 um; along it the
    kink (a turn of 1-6 deg) is found to within 70 um (3.5 px), l_in likewise, both 40 um RMS.  A hint at the
    found H (the previous frame's, as the vision node passes it) or 40 px off the wire (so that the whole search
    runs) gives the kink of no hint to within 3 observed points (60 um: the objective is flat along the wire)
    and the same tip angle to 0.3 deg."""
    robot = load_robot()
    EI = wire_EI(robot)
    rng = np.random.default_rng(11)
    along, lin = [], []
    for _ in range(12):
        img, cal, _, u, hole, l_in = draw_through_hole_frame(rng, robot, EI, inserted=(0.8e-3, 2.5e-3),
                                                             with_hole=True)
        seg = GuideWireSegmenter(cal)
        res = seg.segment(img, axial_load=False)
        assert res.valid, res.reason
        if res.hole is None:
            continue
        t = np.array([math.cos(u), math.sin(u)])
        normal = np.array([-t[1], t[0]])
        assert abs((res.hole - hole) @ normal) <= 5e-6, (res.hole, hole)
        along.append(float((res.hole - hole) @ t))
        lin.append(res.inserted_length - l_in)
        for hint in (res.hole, hole + 40 * cal.pixel_size * normal):
            again = seg.segment(img, axial_load=False, hole_hint=hint)
            assert again.hole is not None and np.hypot(*(again.hole - res.hole)) <= 3.1 * cal.pixel_size
            assert abs(again.tip_angle - res.tip_angle) <= math.radians(0.3)
    assert len(along) >= 9, f"the kink was fitted on {len(along)} of 12 fed-on frames"
    assert max(map(abs, along)) <= 70e-6 and max(map(abs, lin)) <= 70e-6, (along, lin)
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    assert rms(along) <= 40e-6 and rms(lin) <= 40e-6
    with pytest.raises(ValueError):
        seg.segment(img, axial_load=False, hole_hint=[math.nan, 0.0])
