"""GuideWireSegmenter.segment(axial_load=False) on wires loaded through a hole, rendered with ctr_sim.render.

The truth is built here, independently of the segmenter: between the exit A and the hole H the exact cantilever
of ctr_kinematics.beam with its load transverse to the wire at H (Howell's n = tan of the relative end angle:
F = P (-n, 1) is then normal to the end tangent), beyond H a straight piece of l_in along a direction kinked off
the end tangent (the channel turns it, ctr_sim.world "Inside the vessel"), a stent on the wire near A, the agar
and the channel behind.  Exit angles are read against the cantilever's clamp tangent."""
import math
import sys

import numpy as np
import pytest

for _name in ("ctr_sim", "ctr_vision"):  # pytest importlib-mode placeholders shadow the real packages
    if getattr(sys.modules.get(_name), "__file__", None) is None:
        sys.modules.pop(_name, None)

from ctr_vision.evaluate import load_robot, rotate_wire, wire_EI  # noqa: E402
from ctr_vision.segment import Calibration, GuideWireSegmenter  # noqa: E402


def through_hole_frame(rng, robot, EI, inserted=(0.04e-3, 0.12e-3)):
    from ctr_kinematics.beam import solve_cantilever
    from ctr_sim.render import MicroscopeRenderer, Scene, Stent, Tissue, Vessel

    r_i = robot["angle_tube_radius"]
    th1 = math.radians(rng.uniform(2.0, 26.0))
    a = r_i * np.array([math.sin(th1), 1.0 - math.cos(th1)])
    exit_angle = th1 - math.radians(rng.uniform(0.0, 3.0))             # bore deficit
    s_h = rng.uniform(1.3e-3, 1.7e-3)
    rel = math.radians(rng.uniform(2.0, 9.0)) * rng.choice([-1.0, 1.0])
    theta, x, y = solve_cantilever(s_h, EI, rel, math.tan(rel)).shape(np.linspace(0.0, s_h, 120))
    pts, theta_o = rotate_wire(theta, x, y, a, exit_angle)
    l_in = rng.uniform(*inserted)
    u = theta_o[-1] + math.radians(rng.uniform(1.0, 6.0))              # the channel's direction, turned from it
    inner = pts[-1] + np.outer(np.linspace(0.0, l_in, 6)[1:], [math.cos(u), math.sin(u)])
    wire = np.vstack([pts, inner])
    sigma = rng.uniform(0.45e-3, 0.65e-3)
    nrm = np.array([-math.sin(u), math.cos(u)])   # the agar surface runs along the channel; A is on this side
    scene = Scene(angle_tube_angle=th1, angle_tube_radius=r_i, angle_tube_diameter=robot["angle_tube_outer_diameter"],
                  support_tube_diameter=robot["support_tube_outer_diameter"], wire_diameter=robot["wire_diameter"],
                  wire_centerline=wire,
                  stent=Stent(sigma, min(sigma + robot["stent_length"], s_h + l_in * 0.999),
                              robot["stent_pusher_outer_diameter"]),
                  tissue=Tissue(tuple(pts[-1]), (-math.cos(u), -math.sin(u))),     # as ctr_sim.microscope_node
                  vessel=Vessel(tuple(pts[-1] - 0.5e-3 * nrm), (math.cos(u), math.sin(u)), 1e-3))
    cal = Calibration(20e-6, (200.0 + rng.uniform(-20, 20), 300.0 + rng.uniform(-20, 20)), 0.0)
    img = MicroscopeRenderer(cal, 640, 480, seed=int(rng.integers(0, 2**31 - 1))).render(scene, frame=0)
    return img, cal, exit_angle, u


def test_no_axial_load_reads_the_exit_angle_of_a_wire_loaded_through_a_hole():
    robot = load_robot()
    EI = wire_EI(robot)
    rng = np.random.default_rng(11)
    err = {True: [], False: []}
    for _ in range(16):
        img, cal, exit_angle, _ = through_hole_frame(rng, robot, EI)
        for axial in (True, False):
            res = GuideWireSegmenter(cal).segment(img, axial_load=axial)
            assert res.valid, res.reason
            err[axial].append(math.degrees(res.exit_angle - exit_angle))
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}
    print(f"\nexit angle error RMS: full model {rms[True]:.2f} deg, no axial load {rms[False]:.2f} deg; "
          f"max |.| {np.max(np.abs(err[True])):.2f} / {np.max(np.abs(err[False])):.2f} deg")
    # measured over 3 x 24 such frames: 0.46-0.54 deg RMS, max 1.4 deg without the axial load; 1.6-1.8 deg RMS,
    # max 3.6-5.8 deg with it (issue 5's bound for random free and contact frames is 0.5 deg RMS)
    assert rms[False] <= 0.6 and np.max(np.abs(err[False])) <= 1.5
    assert rms[False] < 0.5 * rms[True]


def test_a_wire_fed_on_through_the_hole_is_fitted_as_a_cantilever_and_a_line():
    """With 0.8-2.5 mm fed on into the channel (mode II) one elastica cannot follow the wire (its moment vanishes
    at H, not at the tip): without the axial load the segmenter fits the cantilever to H and a line beyond it, so
    the exit angle is the cantilever's and the tip angle the channel's."""
    robot = load_robot()
    EI = wire_EI(robot)
    rng = np.random.default_rng(5)
    err_exit, err_tip, err_tip_full = [], [], []
    for _ in range(12):
        img, cal, exit_angle, u = through_hole_frame(rng, robot, EI, inserted=(0.8e-3, 2.5e-3))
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
