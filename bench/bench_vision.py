"""Benchmark: ctr_vision.segment time per 640 x 480 frame (median and p95; goal median <= 5 ms), printed
against the 100 ms budget of the seed's 10 Hz MATLAB pipeline (seed 000 Sec. 6.1: acquisition, segmentation,
angle computation and UDP at 10 Hz).  The MATLAB code itself is not available, so its budget is the reference."""

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_render import time_calls  # noqa: E402


def main():
    from ctr_sim.render import MicroscopeRenderer
    from ctr_sim.vision_eval import draw_frame, load_robot
    from ctr_vision.segment import GuideWireSegmenter

    robot = load_robot()
    EI = robot["wire_youngs_modulus"] * np.pi * robot["wire_diameter"] ** 4 / 64.0
    rng = np.random.default_rng(7)
    frames = []
    while len(frames) < 30:
        scene, cal, truth, rseed = draw_frame(rng, robot, EI)
        if truth.get("visible"):
            frames.append((cal, MicroscopeRenderer(cal, seed=rseed).render(scene)))
    calls = [(GuideWireSegmenter(cal), img) for cal, img in frames]
    med, p95 = time_calls(lambda seg, img: seg.segment(img), calls, repeats=3)
    # CPU time of the same calls: on a shared machine the wall-clock figure includes waiting for a core
    cpu = []
    for _ in range(3):
        for seg, img in calls:
            t0 = time.process_time()
            seg.segment(img)
            cpu.append(time.process_time() - t0)
    print(f"segment 640x480 (30 random frames x 3): median {med:.2f} ms, p95 {p95:.2f} ms wall; "
          f"median {1e3 * float(np.median(cpu)):.2f} ms CPU")
    print(f"  goal median <= 5 ms: {'met' if med <= 5 else 'NOT met'}; seed 10 Hz MATLAB budget 100 ms: "
          f"{100.0 / med:.1f}x faster than the budget")
    # the fit of a wire through the hole (modes I and II, the vision node's load_in_vessel "transverse"): no axial
    # load, and the search for the hole along a wire fed on into the channel
    # (ctr_sim.vision_eval.draw_through_hole_frame)
    from ctr_sim.vision_eval import draw_through_hole_frame

    rng = np.random.default_rng(3)
    for name, inserted in (("just through the hole", (0.04e-3, 0.12e-3)), ("fed on 0.8-2.5 mm", (0.8e-3, 2.5e-3))):
        hole = []
        for _ in range(10):
            img, cal, _, _ = draw_through_hole_frame(rng, robot, EI, inserted=inserted)
            hole.append((GuideWireSegmenter(cal), img))
        med_h, p95_h = time_calls(lambda seg, img: seg.segment(img, axial_load=False), hole, repeats=3)
        print(f"segment in the vessel, {name} (10 frames x 3, axial_load=False): median {med_h:.2f} ms, "
              f"p95 {p95_h:.2f} ms wall; seed budget 100 ms: {100.0 / med_h:.1f}x faster")


if __name__ == "__main__":
    main()
