"""Benchmark: ctr_sim.render time per 640 x 480 frame (goal <= 20 ms), default defects, against the full-frame
image formation of the module docstring (coverage, composite, blur, gain, noise and rounding over every pixel)
timed in the same run on the same scenes.

The seed (000, Sec. 6.1) used a real microscope; there is no seed renderer to compare with, so the figure
is printed against the 100 ms frame period of the seed's 10 Hz pipeline and the 20 ms goal.  Scenes: a bent
5 mm wire with tubes, stent, tissue and vessel; and the world of the demo after the puncture (ctr_sim.world on
scene.yaml, the demo's camera origin), as the microscope node draws it."""

import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "ctr_sim" / "test"))
from test_render import full_frame_reference  # noqa: E402  (the tests' full-frame formula)


def time_calls(fn, args_list, repeats=1):
    """Run fn(*args) for each args in args_list, ``repeats`` times; returns (median, p95) in ms."""
    times = []
    for _ in range(repeats):
        for args in args_list:
            t0 = time.perf_counter()
            fn(*args)
            times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), 1e3 * float(np.percentile(times, 95))


def demo_scene():
    """The demo's world after the puncture, wire fed 0.4 mm into the vessel: (calibration, render.Scene)."""
    from ctr_kinematics.stent_robot import StentRobot
    from ctr_sim.closed_loop import procedure_settings
    from ctr_sim.render import world_scene
    from ctr_sim.vision_eval import load_robot
    from ctr_sim.world import World, default_scene_path
    from ctr_common.config import config_file
    from ctr_vision.segment import Calibration

    world = World(StentRobot.from_yaml(config_file("ctr_kinematics", "robot.yaml")), default_scene_path())
    q = dict(procedure_settings()["initial_joints"])
    t, state = 0.0, None
    while state is None or not state.punctured:   # poke: the stage down at 0.15 mm/s, 100 Hz samples
        q["stage_y"] -= 1.5e-6
        t += 0.01
        state = world.update(q, t=t)
    for _ in range(100):                            # feed the wire 0.4 mm into the vessel
        q["guide_wire"] += 4e-6
        t += 0.01
        state = world.update(q, t=t)
    cal = Calibration(20e-6, tuple(procedure_settings()["camera_origin_px"]))
    return cal, world_scene(state, world.scene, load_robot())


def main():
    from ctr_sim.render import MicroscopeRenderer, Scene, Stent, Tissue, Vessel, arc_centerline
    from ctr_sim.vision_eval import load_robot, rotate_wire, wire_shape
    from ctr_vision.segment import Calibration

    cv2.setNumThreads(1)   # as the microscope node runs it (opencv_threads: 1)
    robot = load_robot()
    EI = robot["wire_youngs_modulus"] * np.pi * robot["wire_diameter"] ** 4 / 64.0
    th1 = 0.4
    a = arc_centerline(robot["angle_tube_radius"], th1)[-1]
    theta, x, y = wire_shape(5e-3, EI, 0.3, 0.5)
    pts, _ = rotate_wire(theta, x, y, a, th1 - 0.02)
    scenes = [("bent wire, tubes, stent, tissue, vessel", Calibration(20e-6, (80.0, 380.0)),
               Scene(wire_centerline=pts, angle_tube_angle=th1, stent=Stent(1e-3, 2e-3),
                     tissue=Tissue((0.0, 6.5e-3), (1.0, 0.1)), vessel=Vessel((0.0, 7.5e-3), (1.0, 0.05))))]
    scenes.append(("demo world after the puncture", *demo_scene()))
    for name, cal, scene in scenes:
        ren = MicroscopeRenderer(cal, seed=1)
        for k in range(3):
            ren.render(scene, frame=k)
            full_frame_reference(ren, scene, ren._noise_for(k))
        same = all(np.array_equal(ren.render(scene, frame=k), full_frame_reference(ren, scene, ren._noise_for(k)))
                   for k in range(3))
        print(f"{name} (640x480, default defects; images identical to the full-frame formula: {same}):")
        # interleaved, so that all see the same machine load; the noise is drawn ahead for all, as the camera
        # does.  The full-frame formula rasterises every shape anew, as render did before it kept the coverage of
        # the shapes that did not move; render is timed with every shape moved (the stage moving), with only the
        # wire and stent moved (the wire fed: the wire shifted by 0.1 um a frame) and with nothing moved.
        times = {"full-frame formula (render before)": [], "render, every shape moved": [],
                 "render, the wire moved": [], "render, nothing moved": []}
        for k in range(60):
            noise = ren._noise_for(k)
            fed = replace(scene, wire_centerline=np.asarray(scene.wire_centerline) + [1e-7 * k, 0.0])
            ren._shape_cache.clear()
            t0 = time.perf_counter()
            ref = full_frame_reference(ren, scene, noise)
            t = [time.perf_counter() - t0]
            for sc, clear in ((scene, True), (fed, False), (fed, False)):
                if clear:
                    ren._shape_cache.clear()
                ren.prepare_noise(k)   # as the camera does after publishing, for the next frame
                t0 = time.perf_counter()
                img = ren.render(sc, frame=k)
                t.append(time.perf_counter() - t0)
                if sc is scene:
                    assert np.array_equal(img, ref)
            for ts, dt in zip(times.values(), t):
                ts.append(dt)
        for label, ts in times.items():
            ms = 1e3 * np.asarray(ts)
            print(f"  {label}: median {np.median(ms):.2f} ms, p95 {np.percentile(ms, 95):.2f} ms")
        t_ahead = times["render, the wire moved"]
        med = 1e3 * float(np.median(t_ahead))
        print(f"  goal <= 20 ms: {'met' if med <= 20 else 'NOT met'}; seed pipeline frame period 100 ms "
              f"(10 Hz): ratio {100.0 / med:.1f}x")


if __name__ == "__main__":
    main()
