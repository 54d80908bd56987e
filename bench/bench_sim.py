"""Benchmark of the ctr_sim nodes: the microscope's time per 640 x 480 frame and the driver loop's timing.

1. Frame time.  The renderer alone is bench/bench_render.py's figure (run here, not duplicated).  This script adds
   the microscope node's whole per-frame path: World.update (wire in contact with the tissue) + the frame-W scene
   + MicroscopeRenderer.render, median over repeats (time.perf_counter).  Goal: well inside the 100 ms period of
   the seed's 10 Hz microscope (seed 000 Sec. 6.1), and inside 33 ms for the node's 30 Hz maximum.
2. Driver loop.  driver_node and microscope_node are started as their own processes (ctr_common.launch.start_node)
   in a ROS_DOMAIN_ID reserved for this run; the achieved loop rate and period p99 over the last second are read
   from the driver's diagnostics, (a) with the driver alone and (b) while the microscope node renders at 10 Hz and
   30 Hz.  Goal: 1000 Hz, p99 <= 1.15 ms (docs/environment.md, 2 cores).  Baseline measured in the same run:
   the seed-style fixed-rate loop as a ROS user would first write it, a 1 kHz rclpy timer on a
   SingleThreadedExecutor doing the same model step (the seed gives no software; its loop is "1 kHz").

Run: `python bench/bench_sim.py` in the project's environment (. .venv/bin/activate).
"""
from __future__ import annotations

import importlib.util
import os
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
GOAL_RATE_HZ = 1000.0
GOAL_P99_S = 1.15e-3


def bench_render_alone() -> None:
    path = HERE / "bench_render.py"
    if not path.exists():
        print("render alone: bench/bench_render.py not found, skipped")
        return
    spec = importlib.util.spec_from_file_location("bench_render", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main()


def bench_frame_path(repeats: int = 25) -> None:
    """World.update + world_scene + render at 640 x 480 (default defects), wire pressed on the tissue."""
    import yaml

    from ctr_kinematics.stent_robot import StentRobot
    from ctr_sim.render import world_scene
    from ctr_sim.render import ImageDefects, MicroscopeRenderer
    from ctr_sim.world import World, default_scene_path
    from ctr_vision.segment import Calibration

    robot_yaml = ROOT / "ctr_kinematics" / "config" / "robot.yaml"
    desc = yaml.safe_load(robot_yaml.read_text())["robot"]
    micro = yaml.safe_load((ROOT / "ctr_sim" / "config" / "microscope.yaml").read_text())
    cam = micro["microscope"]
    world = World(StentRobot.from_yaml(str(robot_yaml)), default_scene_path())
    ren = MicroscopeRenderer(Calibration(cam["pixel_size"], tuple(cam["origin_px"]), cam["rotation"]),
                             cam["width"], cam["height"], defects=ImageDefects.from_dict(micro["defects"]), seed=0)
    q = dict(stage_x=0.0, stage_y=0.0, stage_z=0.0, angle_tube=1.0e-3, stent_pusher=0.0, guide_wire=2.0e-3)
    # lower the stage until the wire touches (bounded search: the scene file may change)
    state = world.update(q)
    for y in np.arange(0.0, -4e-3, -0.05e-3):
        q["stage_y"] = float(y)
        state = world.update(q)
        if state.in_contact:
            break
    q["stage_y"] -= 0.05e-3
    t_world, t_render = [], []
    for k in range(repeats):
        t0 = time.perf_counter()
        state = world.update(q)
        t1 = time.perf_counter()
        ren.render(world_scene(state, world.scene, desc), frame=k)
        t2 = time.perf_counter()
        t_world.append(t1 - t0)
        t_render.append(t2 - t1)
    tw, tr = 1e3 * np.median(t_world), 1e3 * np.median(t_render)
    print(f"microscope frame path 640x480 (wire {state.mode}): World.update median {tw:.2f} ms, "
          f"scene + render median {tr:.2f} ms, total {tw + tr:.2f} ms")
    print(f"  goal: < 100 ms (seed 10 Hz) {'met' if tw + tr < 100 else 'NOT met'}, "
          f"< 33 ms (node's 30 Hz maximum) {'met' if tw + tr < 33.3 else 'NOT met'}")


def driver_figures(ros, seconds: float, name: str = "driver") -> tuple[float, float]:
    """Median over the driver's diagnostics statuses received in `seconds` of (loop_rate_hz, loop_period_p99_s)."""
    from diagnostic_msgs.msg import DiagnosticArray

    got = ros.collect(DiagnosticArray, "diagnostics")
    time.sleep(seconds)
    rates, p99s = [], []
    for arr in list(got):
        for st in arr.status:
            if st.hardware_id == name:
                v = {kv.key: kv.value for kv in st.values}
                rates.append(float(v["loop_rate_hz"]))
                p99s.append(float(v["loop_period_p99_s"]))
    if not rates:
        raise RuntimeError("no diagnostics from the driver")
    return float(np.median(rates)), float(np.median(p99s))


def baseline_timer_loop(seconds: float = 3.0) -> tuple[float, float]:
    """The seed-style 1 kHz loop as an rclpy timer (SingleThreadedExecutor) stepping the same model."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ctr_common.node_util import init_rclpy
    from ctr_sim.axes import StageDriverModel

    model = StageDriverModel.from_yaml(str(ROOT / "ctr_kinematics" / "config" / "robot.yaml"),
                                       str(ROOT / "ctr_sim" / "config" / "driver.yaml"),
                                       initial_positions={"guide_wire": 5e-3})
    ctx = rclpy.Context()
    init_rclpy(context=ctx)
    node = rclpy.create_node("bench_timer_loop", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stamps = []

    def tick():
        stamps.append(time.perf_counter())
        model.step()
        model.measured()

    node.create_timer(1e-3, tick)
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        ex.spin_once(timeout_sec=0.01)
    node.destroy_node()
    ex.shutdown()
    rclpy.shutdown(context=ctx)
    t = np.asarray(stamps)
    t = t[t > t[-1] - 1.0]
    return float((len(t) - 1) / (t[-1] - t[0])), float(np.percentile(np.diff(t), 99))


def report(label: str, rate: float, p99: float) -> None:
    ok = rate >= 0.995 * GOAL_RATE_HZ and p99 <= GOAL_P99_S
    print(f"  {label:<44} rate {rate:7.1f} Hz  period p99 {p99 * 1e3:6.3f} ms   "
          f"(goal {GOAL_RATE_HZ:.0f} Hz, p99 <= {GOAL_P99_S * 1e3:.2f} ms: {'met' if ok else 'NOT met'})")


def main() -> None:
    bench_render_alone()
    bench_frame_path()

    from ctr_common.testing import RosTestContext, isolate_session

    isolate_session()
    from ctr_common.launch import clean_shared_memory, start_node

    load = os.getloadavg()[0]
    print(f"driver loop (processes, ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, LOCALHOST; {os.cpu_count()} cores, "
          f"1-min load average {load:.2f} before the run: above ~1 the figures measure the machine, not the loop):")
    rate, p99 = baseline_timer_loop()
    report("baseline: rclpy 1 kHz timer, same model step", rate, p99)
    procs = []
    ros = RosTestContext()
    logs = tempfile.mkdtemp(prefix="bench_sim_")
    try:
        procs.append(start_node("ctr_sim", "driver_node", log_dir=logs))
        time.sleep(2.5)  # start-up and the first full second of loop statistics
        report("driver_node alone (deadline thread)", *driver_figures(ros, 3.2))
        for fps in (10.0, 30.0):
            mic = start_node("ctr_sim", "microscope_node", node_name=f"microscope_{int(fps)}",
                             parameters={"frame_rate_hz": fps}, log_dir=logs)
            procs.append(mic)
            time.sleep(2.5)
            report(f"driver_node + microscope_node at {fps:.0f} Hz", *driver_figures(ros, 3.2))
            mic.stop()
            procs.remove(mic)
    finally:
        ros.shutdown()
        for p in reversed(procs):
            p.stop()
        clean_shared_memory()


if __name__ == "__main__":
    main()
