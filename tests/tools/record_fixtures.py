"""Record the replay-test fixtures (tests/fixtures/<session>/ bags + <session>.json) from the simulated suite.

    . .venv/bin/activate && python tests/tools/record_fixtures.py [--out tests/fixtures] [--only mode1_orient]

Each session runs the suite of ctr_sim.bringup (driver, microscope, vision, jacobian, force, controller;
the parameters of share/ctr_sim/config/suite.yaml) as processes; this script is the operator (operator/command at
50 Hz and controller/set_mode, the teleop node's part) and records the topics the replay tests need into an MCAP
bag: the nodes' inputs (images, joint states, operator commands) with the simulator's ground truth, and the nodes'
outputs (observations, force estimates, Jacobians, servo_jv, controller/state) as the golden outputs.

Sessions (SI units; frame O = frame W axes):
    mode1_orient   free space, wire 1.5 mm: IDLE, then mode I (ORIENT) turning the wire at +0.05 rad/s for 2.5 s
    mode2_contact  the stage starts 50 um above tip contact with the agar; IDLE jog down 0.1 mm/s for 1.4 s (the tip
                   presses on the surface), then mode II (ADVANCE along the tip's own direction) feeding 0.2 mm/s
                   for 1.6 s: the tip presses into the agar, punctures it and enters the channel
The .json beside each bag holds the script (when each set_mode was called, with which x_T), the parameters that
differ from suite.yaml and the commit recorded from; the replay tests read it.  Re-record after a change that
alters a node's output on purpose, and say so in the commit.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # tests/: operator_tools, fuzz_messages

TOPICS = ["/microscope/image_raw", "/sim/ground_truth", "/measured_js", "/measured_js/throttled",
          "/guidewire/observation", "/force/estimate", "/kinematics/jacobian", "/servo_jv", "/controller/state",
          "/operator/command"]
NODES = ["ctr_driver", "ctr_microscope", "ctr_vision", "ctr_kinematics", "ctr_force", "ctr_controller"]
IMAGE_KEEP_EVERY = 2      # the bag keeps every 2nd microscope frame (5 of the camera's 10 Hz): a noisy 640x480
                          # frame is ~190 kB in the zstd bag and a fixture must stay under 5 MB. The nodes ran on
                          # all frames; every observation, estimate and command is kept.
JS_TIMEOUT_S = 0.5        # controller joint_state_timeout_s in the sessions: KNOWN GAP (README): the Python driver's
                          # 1 kHz loop stalls 20-46 ms now and then with the whole suite on 2 cores (measured with
                          # a probe: consecutive measured_js stamps 46 ms apart; 100 ms once with this recorder
                          # running), which latches the 50 ms watchdog
CONTACT_GAP_M = 50e-6     # mode2_contact: tip-to-surface distance along the normal at the start [m]


def contact_start_stage_y(gap: float = CONTACT_GAP_M) -> float:
    """Stage y [m] at which the unloaded wire tip (initial joints of suite.yaml) lies `gap` above the agar surface
    (scene.yaml), measured along the surface normal; frame O axes = frame W axes, O = W + stage."""
    from ctr_common.validate import load_yaml
    from ctr_kinematics.stent_robot import StentRobot, default_robot_yaml
    from ctr_sim.world import Scene, default_scene_path

    robot = StentRobot.from_yaml(str(default_robot_yaml()))
    scene = Scene.from_yaml(default_scene_path())
    from ctr_sim.bringup import default_params_file

    suite = load_yaml(default_params_file())
    wire = float(suite["ctr_driver"]["ros__parameters"]["initial_guide_wire_m"])
    q = {"stage_x": 0.0, "stage_y": 0.0, "stage_z": 0.0, "angle_tube": 0.0, "guide_wire": wire, "stent_pusher": 0.0}
    tip = robot.forward(q).tip
    d = float((tip - scene.surface_point) @ scene.surface_normal)   # > 0: above the surface
    ny = float(scene.surface_normal[1])
    return (gap - d) / ny


def _session_steps(name: str):
    """(t [s] after recording starts, action) of a session; action = ('cmd', dict) or ('mode', mode, x_T or
    'tip' = along the latest observed tip direction)."""
    if name == "mode1_orient":
        from ctr_sim.world import Scene, default_scene_path

        d = Scene.from_yaml(default_scene_path()).vessel_direction      # planar scene: (x, y) in frame W
        x_t = [float(d[0]), float(d[1]), 0.0]
        return [(0.0, ("mode", 0, None)), (0.2, ("cmd", dict(enabled=True))),
                (0.6, ("mode", 1, x_t)), (0.8, ("cmd", dict(enabled=True, angle_rate=0.05))),
                (3.3, ("cmd", dict(enabled=True))), (3.6, ("end",))]
    if name == "mode2_contact":
        return [(0.0, ("mode", 0, None)), (0.2, ("cmd", dict(enabled=True, stage_velocity=(0.0, -0.1e-3, 0.0)))),
                (1.6, ("cmd", dict(enabled=True))), (1.8, ("mode", 2, "tip")),
                (2.0, ("cmd", dict(enabled=True, feed_rate=0.2e-3))), (3.6, ("cmd", dict(enabled=True))),
                (3.8, ("end",))]
    raise ValueError(f"unknown session {name!r}; known: mode1_orient, mode2_contact")


SESSIONS = ("mode1_orient", "mode2_contact")


def _trim(src: Path, dst: Path, first_ns: int) -> None:
    """Copy bag src to a new bag dst, keeping the messages logged at or after first_ns [ns] (and of the images,
    every IMAGE_KEEP_EVERY-th)."""
    from ctr_common.bag import BagWriter, info, read_messages

    w = BagWriter(dst)
    try:
        for topic, (typ, _n) in info(src).topics.items():
            w.add_topic(topic, typ)
        k = 0
        for topic, _typ, t_ns, raw in read_messages(src):
            if t_ns < first_ns:
                continue
            if topic == "/microscope/image_raw":
                k += 1
                if (k - 1) % IMAGE_KEEP_EVERY:
                    continue
            w.write(topic, t_ns, raw)
    finally:
        w.close()


def record(name: str, out: Path) -> Path:
    """Run one session and write the bag folder out/<name>/ (rosbag2, MCAP, zstd) and out/<name>.json."""
    from ctr_msgs.msg import GuideWireObservation

    from ctr_common.bag import Recorder, info
    from ctr_common.node_util import DEFAULT_QOS
    from ctr_common.testing import RosTestContext
    from ctr_sim.bringup import CONFIGS, Suite, default_params_file, wait_connected
    from operator_tools import Operator, set_mode

    extra = {"ctr_controller": {"joint_state_timeout_s": JS_TIMEOUT_S}}
    if name == "mode1_orient":
        # the base gains: the replay is open loop (the recorded encoders do not answer the replayed commands), so a
        # backlash take-up the replayed law starts where the recorded one did not never ends; with the stiff
        # free-orient correction that held 125 of ~150 replayed states (measured), leaving too little to compare
        extra["ctr_controller"]["free_orient_gains"] = False
    if name == "mode2_contact":
        extra["ctr_driver"] = {"initial_stage_y_m": contact_start_stage_y()}
    nodes = [n for n in CONFIGS["sim"] if n.name in NODES]
    work = Path(tempfile.mkdtemp(prefix=f"fixture_{name}_"))
    suite = Suite(nodes, default_params_file(), work / "logs", extra_parameters=extra)
    ros = RosTestContext(executor="events")
    obs: list = []
    ros.node.create_subscription(GuideWireObservation, "guidewire/observation", obs.append, DEFAULT_QOS)
    steps, log = _session_steps(name), []
    op = None
    try:
        suite.start()
        print(f"[{name}] starting {len(nodes)} nodes", flush=True)
        wait_connected(nodes, suite, 60.0, topics=[t for t in ("/measured_js", "/servo_jv", "/guidewire/observation",
                                                                  "/force/estimate", "/kinematics/jacobian")])
        ros.wait_until(lambda: any(o.valid for o in obs[-3:]), 30.0, "a valid observation")
        op = Operator(ros)
        op.cmd = dict(enabled=False)
        time.sleep(1.0)                                  # first estimates, Jacobians; the controller settles
        rec = Recorder(ros.node, work / "bag", topics=TOPICS)
        time.sleep(2.0)                                  # every recorded topic subscribed and matched
        t0 = time.monotonic()
        for t_step, action in steps:
            while time.monotonic() - t0 < t_step:
                time.sleep(0.002)
            t_ros = ros.node.get_clock().now().nanoseconds * 1e-9
            if action[0] == "cmd":
                op.cmd = action[1]
                log.append({"t": t_ros, "cmd": {k: list(v) if isinstance(v, tuple) else v
                                                for k, v in action[1].items()}})
            elif action[0] == "mode":
                x_t = action[2]
                if action[1] != 0:  # ORIENT/ADVANCE need an observation younger than 0.3 s: ask just after one
                    n_obs = len(obs)
                    ros.wait_until(lambda: len(obs) > n_obs, 2.0, "a fresh observation")
                if x_t == "tip":
                    a = next(o.tip_angle for o in reversed(obs) if o.valid)
                    x_t = [math.cos(a), math.sin(a), 0.0]
                r = set_mode(ros, action[1], x_t or (0.0, 0.0, 0.0))
                print(f"[{name}] t={time.monotonic() - t0:.2f} s set_mode {action[1]}: "
                      f"{'accepted' if r.accepted else 'REFUSED'} {r.message}", flush=True)
                if not r.accepted and action[1] != 0:
                    raise RuntimeError(f"set_mode {action[1]} refused: {r.message}")
                log.append({"t": t_ros, "mode": action[1], "vessel_direction": x_t})
        t_first = log[0]["t"] - 0.3          # the bag keeps the session (and 0.3 s before it), not the settling
        rec.close()
    finally:
        if op is not None:
            op.close()
        ros.shutdown()
        codes = suite.stop()
    out.mkdir(parents=True, exist_ok=True)
    dst = out / name
    if dst.exists():
        shutil.rmtree(dst)
    _trim(work / "bag", dst, int(t_first * 1e9))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=HERE).stdout.strip()
    meta = {"session": name, "steps": log, "parameters": extra, "image_keep_every": IMAGE_KEEP_EVERY,
            "recorded_from_commit": commit, "node_exit_codes": codes, "recorded_by": "tests/tools/record_fixtures.py"}
    (out / f"{name}.json").write_text(json.dumps(meta, indent=2) + "\n")
    size = sum(f.stat().st_size for f in dst.iterdir())
    print(f"[{name}] {size / 1e6:.2f} MB\n{info(dst).text()}", flush=True)
    return dst


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=HERE.parent / "fixtures", help="folder of the fixtures")
    p.add_argument("--only", choices=SESSIONS, action="append", help="record only this session (repeatable)")
    a = p.parse_args(argv)
    from ctr_common.testing import isolate_session

    isolate_session()                          # every session's processes: LOCALHOST, a domain of their own
    for name in a.only or SESSIONS:
        record(name, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
