"""Benchmark of the simulator's worlds: one update of the independent rod world (ctr_sim.rod_world.RodWorld) beside
the elastica World (ctr_sim.world.World), on the same joint trajectory, measured in the same run.

The trajectory is the scripted procedure (demo_joystick.yaml) played in the harness on the rod world (the demo's
default): its TRUE joints sampled at the microscope node's 100 Hz world rate, then replayed through a fresh world of
each kind, each update timed (time.perf_counter), per world mode (free, contact, punctured): median, p95 and max
[ms], and the share of one core the 100 Hz world takes (mean update time x 100 Hz).  Goal: the rod world within a
few times the elastica's and well below a tenth of a core, so that the microscope node keeps its 100 Hz and its
10 Hz camera on the suite's budget.  The seed has no simulator; the elastica World is the reference.

Run: `python bench/bench_world.py` in the project's environment (. .venv/bin/activate).
"""
from __future__ import annotations

import time
from collections import defaultdict

import numpy as np

from ctr_common.config import config_file
from ctr_common.contract import JOINT_NAMES
from ctr_kinematics.stent_robot import StentRobot
from ctr_sim.closed_loop import run_procedure
from ctr_sim.world import default_world_scene_path, make_world

WORLD_RATE_HZ = 100.0


def trajectory():
    """(t [s], true joints (n, 6) [m]) of the scripted procedure at WORLD_RATE_HZ."""
    cl, log = run_procedure(fast_vision=True, seed=0)
    every = int(round(1.0 / WORLD_RATE_HZ / (log.t[1] - log.t[0])))
    return log.t[::every], log.true_joints[::every]


def time_world(scene: str, t, q) -> dict:
    """mode -> update times [s] of a fresh world of ``scene`` along the trajectory."""
    world = make_world(StentRobot.from_yaml(config_file("ctr_kinematics", "robot.yaml")), scene)
    out = defaultdict(list)
    for tk, qk in zip(t, q):
        joints = dict(zip(JOINT_NAMES, qk.tolist()))
        t0 = time.perf_counter()
        st = world.update(joints, float(tk))
        out[st.mode].append(time.perf_counter() - t0)
    return out


def main() -> None:
    print("world update, the scripted procedure's joints at 100 Hz (harness on the rod world) ...", flush=True)
    t, q = trajectory()
    print(f"  {len(t)} updates over {t[-1]:.1f} s of procedure")
    print(f"  {'world':10s} {'mode':10s} {'n':>6s} {'median ms':>10s} {'p95 ms':>8s} {'max ms':>8s}")
    for name, scene in (("elastica", config_file("ctr_sim", "scene_elastica.yaml")),
                        ("rod", default_world_scene_path())):
        times = time_world(scene, t, q)
        for mode, v in sorted(times.items()):
            v = np.asarray(v) * 1e3
            print(f"  {name:10s} {mode:10s} {v.size:6d} {np.median(v):10.3f} {np.percentile(v, 95):8.3f} "
                  f"{v.max():8.3f}")
        allv = np.concatenate([np.asarray(v) for v in times.values()])
        print(f"  {name:10s} {'all':10s} {allv.size:6d}  share of a core at {WORLD_RATE_HZ:.0f} Hz: "
              f"{allv.mean() * WORLD_RATE_HZ:.3f}")


if __name__ == "__main__":
    main()
