"""Benchmark of ctr_control: the 1 kHz tick and the controller node's loop.

1. ControllerCore.step per tick [us] (median, p99 over repeats) in IDLE, ORIENT and ADVANCE, with the model of
   ctr_kinematics.stent_robot.StentRobot handed over as a JacobianInput (as controller_node does), next to the
   seed's way measured in the same run: the robot model (forward kinematics + Jacobians) and the eq. 24 / 27
   solve (laws.mode_orient / mode_advance, numpy) evaluated on every tick.  Goal: well under 200 us.
2. controller_node's loop rate [Hz] and period p99 [ms] over 20 s, as reported on controller/state, with
   ctr_sim's driver_node feeding measured_js at 1 kHz; both started as processes (ctr_common.launch) in a
   ROS_DOMAIN_ID of their own (ctr_common.testing.domain_id_for_session).  Goal: 1000 Hz, p99 <= 1.15 ms
   (the compiled loop on 2 cores).  Next to it, over the same seconds, the machine's floor: bench/reference_loop.py,
   the same compiled loop with an empty tick in a process of its own at the controller's SCHED_FIFO priority, and
   the loop criterion (ctr_common.rt.loop_criterion) of the controller's and the driver's loops against it.

Run: python bench/bench_control.py  [--seconds 60]  (in the project's environment: . .venv/bin/activate)
"""
import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from ctr_common.contract import JOINT_NAMES

ROOT = Path(__file__).resolve().parent.parent
for pkg in ("ctr_common", "ctr_kinematics", "ctr_control", "ctr_sim"):
    sys.path.insert(0, str(ROOT / pkg))

from ctr_control import laws  # noqa: E402
from ctr_control.core import (ControllerCore, ControllerInputs, CoreParams, JacobianInput,  # noqa: E402
                              ObservationInput)
from ctr_control.modes import Mode  # noqa: E402
from ctr_control.supervisor import JointLimits  # noqa: E402
from ctr_control.teleop import OperatorCommand  # noqa: E402
from ctr_kinematics.stent_robot import StentRobot  # noqa: E402

sys.path.insert(0, str(ROOT / "bench"))
import reference_loop  # noqa: E402

ROBOT_YAML = ROOT / "ctr_kinematics" / "config" / "robot.yaml"
CONTROLLER_YAML = ROOT / "ctr_control" / "config" / "controller.yaml"
RT_CPU = 1  # the CPU of the two 1 kHz processes' compiled and DDS threads (suite.yaml's realtime_cpu)
DT = 1e-3
Q0 = np.array([0.0, 0.0, 0.0, 1.0e-3, 0.0, 5.0e-3])


def _stats_us(samples):
    a = np.asarray(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_core(n=3000):
    robot = StentRobot.from_yaml(ROBOT_YAML, centerline_points=2)
    params = CoreParams.from_yaml(CONTROLLER_YAML)
    limits = JointLimits.from_yaml(ROBOT_YAML)
    pose = robot.forward(dict(zip(JOINT_NAMES, Q0)))
    J, a = robot.jacobian(pose), robot.angle_jacobian(pose)
    x_T = np.array([math.cos(pose.tip_angle), math.sin(pose.tip_angle), 0.0])
    results = {}
    for mode in (Mode.IDLE, Mode.ORIENT, Mode.ADVANCE):
        core = ControllerCore(None, params, limits)
        q = Q0.copy()
        t = 0.0
        times = []
        k_model = 0
        for k in range(200 + n):
            t += DT
            if k % 100 == 0:          # 10 Hz observations and models, as in the node
                k_model += 1
                obs = ObservationInput(tip=pose.tip, tip_angle=pose.tip_angle, stamp=t)
                jac = JacobianInput(J=J, a=a, tip=pose.tip, tip_angle=pose.tip_angle, q=q, stamp=k_model)
            cmd = OperatorCommand(enabled=True, angle_rate=0.02, feed_rate=2e-4, stamp=t,
                                  stage_velocity=(1e-5, 0.0, 0.0))
            inp = ControllerInputs(joints=q, joints_stamp=t, observation=obs, command=cmd, jacobian=jac)
            t0 = time.perf_counter()
            core.step(t, inp)
            dt = time.perf_counter() - t0
            if k == 199 and mode != Mode.IDLE:
                ok, msg = core.set_mode(mode, x_T)
                assert ok, msg
            if k >= 200:
                times.append(dt)
        results[mode.name] = _stats_us(times)
    # the seed's way: model and eq. 24 / 27 solve on every tick (numpy), no vision blend, no supervisor
    seed = {}
    for name in ("ORIENT", "ADVANCE"):
        times = []
        for _ in range(max(200, n // 10)):
            t0 = time.perf_counter()
            p = robot.forward(dict(zip(JOINT_NAMES, Q0)))
            Jk, ak = robot.jacobian(p), robot.angle_jacobian(p)
            if name == "ORIENT":
                laws.mode_orient(Jk, ak, 0.02)
            else:
                laws.mode_advance(Jk, x_T, 2e-4)
            times.append(time.perf_counter() - t0)
        seed[name] = _stats_us(times)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        laws.mode_orient(J, a, 0.02)
        times.append(time.perf_counter() - t0)
    law_only = _stats_us(times)
    return results, seed, law_only


def bench_node(seconds):
    from ctr_common.testing import isolate_session

    isolate_session()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ctr_common.launch import ExecutableNotFound, start_node
    from ctr_common.node_util import LATCHED_QOS, init_rclpy
    from ctr_msgs.msg import ControllerState

    log_dir = ROOT / "build" / "bench_control_logs"
    procs = []
    try:
        try:
            # both 1 kHz processes on one CPU, as suite.yaml runs them (realtime_cpu)
            procs.append(start_node("ctr_sim", "driver_node", parameters={"realtime_cpu": RT_CPU}, log_dir=log_dir))
        except ExecutableNotFound as exc:
            print(f"  (ctr_sim driver_node not found: {exc}; no driver)")
            return None
        procs.append(start_node("ctr_control", "controller_node", parameters={"realtime_cpu": RT_CPU},
                                log_dir=log_dir))
        ctx = rclpy.Context()
        init_rclpy(context=ctx)
        node = rclpy.create_node("bench_control", context=ctx)
        states = []
        node.create_subscription(ControllerState, "controller/state",
                                 lambda m: states.append((time.monotonic(), m.loop_rate, m.loop_period_p99, m.mode)),
                                 LATCHED_QOS)
        from diagnostic_msgs.msg import DiagnosticArray

        diag, diag_start = {}, None
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.update(
            {st.name: {kv.key: kv.value for kv in st.values} for st in m.status}), 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        t_start = time.monotonic()
        while time.monotonic() - t_start < 30 and not any(s[1] > 900 for s in states):
            ex.spin_once(timeout_sec=0.05)
        t_run = time.monotonic()
        # the machine's floor over the same seconds: an empty 1 kHz loop of the same kind, priority and CPU
        # (bench/reference_loop.py)
        ref = reference_loop.Reference(seconds, 20, log_dir, cpu=RT_CPU)   # on the loops' CPU, as they run
        diag.clear()
        while time.monotonic() - t_run < seconds + 1.5:     # the nodes' diagnostics after the reference's end
            ex.spin_once(timeout_sec=0.05)
            if diag_start is None and all("loop_run.rate_hz" in diag.get(n, {}) for n in ("/controller", "/driver")):
                diag_start = {n: dict(diag[n]) for n in ("/controller", "/driver")}  # as the reference starts
        window = [s for s in states if s[0] >= t_run + 1.0]      # each sample covers the previous second
        ref_run, ref_lines = ref.result(timeout=30.0)
        ref_lines += "\n" + criterion_lines(diag, ref_run, diag_start)
        node.destroy_node()
        ex.shutdown()
        rclpy.shutdown(context=ctx)
        if not window:
            print("  no controller/state received; logs in", log_dir)
            return None
        rates = [s[1] for s in window]
        p99s = [s[2] for s in window]
        modes = sorted({int(s[3]) for s in window})
        return (statistics.median(rates), min(rates), statistics.median(p99s), max(p99s), modes, len(window),
                reference_loop.within_share(rates), ref_lines)
    finally:
        for p in reversed(procs):
            p.stop()


def criterion_lines(diag: dict, ref_run, diag_start=None) -> str:
    """The loop criterion of the controller's and the driver's loops (their diagnostics between the reference's
    start and its end) against the reference loop's whole run (ctr_common.rt.loop_criterion)."""
    from ctr_common.rt import between, loop_criterion, whole_run_from_values

    if ref_run is None:
        return "  loop criterion: no reference result"
    lines = []
    for name in ("/controller", "/driver"):
        v = diag.get(name, {})
        if "loop_run.rate_hz" not in v:
            lines.append(f"  {name}: no whole-run loop figures")
            continue
        run = whole_run_from_values(v)
        if diag_start and name in diag_start:
            run = between(whole_run_from_values(diag_start[name]), run)
        lines.append("  " + reference_loop.run_text(f"{name} loop", run))
        for point, (holds, text) in loop_criterion(run, ref_run).items():
            lines.append(f"    {'ok ' if holds else 'NO '} {point:5s} {text}")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="node loop measurement time [s] (a minute, as the soak: over 20 s the reference counts 5-7 "
                         "late ticks and the limit 1.5 x ref + 10 sits at the loop's own count)")
    ap.add_argument("--no-node", action="store_true", help="only the core benchmark")
    args = ap.parse_args()
    core, seed, law_only = bench_core()
    print("ControllerCore.step per tick [us] (median / p99), goal: well under 200 us")
    for mode, (med, p99) in core.items():
        ref = seed.get(mode)
        ratio = f"  seed's per-tick model + eq. solve {ref[0]:8.1f} / {ref[1]:8.1f}  -> {ref[0] / med:5.1f}x" \
            if ref else ""
        print(f"  {mode:8s} {med:8.1f} / {p99:8.1f}{ratio}")
    print(f"  (the bare eq. 24 numpy solve alone, laws.mode_orient: {law_only[0]:.1f} / {law_only[1]:.1f} us)")
    if args.no_node:
        return
    print(f"controller_node loop with ctr_sim driver_node, {args.seconds:.0f} s "
          "(goal: the loop criterion against the reference loop of the same run, docs/timing.md)")
    res = bench_node(args.seconds)
    if res is None:
        return
    med, low, p99_med, p99_max, modes, n, within, ref_lines = res
    print(f"  loop rate  median {med:8.2f} Hz, lowest {low:8.2f} Hz   ({n} controller/state samples; within 0.1 % "
          f"of 1 kHz in {within:.2f} % of them)")
    print(f"  period p99 median {p99_med * 1e3:8.3f} ms, worst  {p99_max * 1e3:8.3f} ms   (modes seen {modes})")
    print(f"  {ref_lines}")


if __name__ == "__main__":
    main()
