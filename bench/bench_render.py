"""Benchmark: ctr_sim.render time per 640 x 480 frame (goal <= 20 ms), default defects, full scene.

The seed (000, Sec. 6.1) used a real microscope; there is no seed renderer to compare with, so the figure
is printed against the 100 ms frame period of the seed's 10 Hz pipeline and the 20 ms goal."""

import time

import numpy as np


def time_calls(fn, args_list, repeats=1):
    """Run fn(*args) for each args in args_list, ``repeats`` times; returns (median, p95) in ms."""
    times = []
    for _ in range(repeats):
        for args in args_list:
            t0 = time.perf_counter()
            fn(*args)
            times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), 1e3 * float(np.percentile(times, 95))


def main():
    from ctr_sim.render import MicroscopeRenderer, Scene, Stent, Tissue, Vessel, arc_centerline
    from ctr_sim.vision_eval import load_robot, rotate_wire, wire_shape
    from ctr_vision.segment import Calibration

    robot = load_robot()
    EI = robot["wire_youngs_modulus"] * np.pi * robot["wire_diameter"] ** 4 / 64.0
    cal = Calibration(20e-6, (80.0, 380.0))
    ren = MicroscopeRenderer(cal, seed=1)
    th1 = 0.4
    a = arc_centerline(robot["angle_tube_radius"], th1)[-1]
    theta, x, y = wire_shape(5e-3, EI, 0.3, 0.5)
    pts, _ = rotate_wire(theta, x, y, a, th1 - 0.02)
    scene = Scene(wire_centerline=pts, angle_tube_angle=th1, stent=Stent(1e-3, 2e-3),
                  tissue=Tissue((0.0, 6.5e-3), (1.0, 0.1)), vessel=Vessel((0.0, 7.5e-3), (1.0, 0.05)))
    for _ in range(3):
        ren.render(scene)
    med, p95 = time_calls(ren.render, [(scene,)] * 40)
    print(f"render 640x480 (default defects, tubes+wire+stent+tissue+vessel): median {med:.2f} ms, p95 {p95:.2f} ms")
    print(f"  goal <= 20 ms: {'met' if med <= 20 else 'NOT met'}; seed pipeline frame period 100 ms "
          f"(10 Hz): ratio {100.0 / med:.1f}x")
    # as the microscope node runs it: the next frame's noise drawn after publishing (prepare_noise), off the path
    # from exposure to image
    times = []
    for k in range(40):
        ren.prepare_noise(k)
        t0 = time.perf_counter()
        ren.render(scene, frame=k)
        times.append(time.perf_counter() - t0)
    print(f"render with the noise drawn ahead (the camera's path from exposure to image): median "
          f"{1e3 * float(np.median(times)):.2f} ms, p95 {1e3 * float(np.percentile(times, 95)):.2f} ms")


if __name__ == "__main__":
    main()
