"""The supervisor's "force sensing lost" hold across real processes (ctr_control.supervisor, docs/safety.md).

A suite of its own (driver, microscope, vision, force, controller as processes; the fault suite of
tests/test_faults.py runs without a force node, and this hold, once armed, would stay armed there).  The force
node publishes measured_cf with each observation (its estimate, or 0 for "no contact"): the controller knows the
force.  The test jogs the stage in IDLE, kills the force node (SIGKILL) and measures when the jog stops and
controller/state says why; a restarted force node lets the jog go on.  Latencies from the kill (ROS time just
before the signal) to the header stamp of the first servo_jv / controller/state showing the reaction.
"""
from __future__ import annotations

import math

import pytest
from ctr_msgs.msg import ControllerState, SimGroundTruth
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import WrenchStamped

import fuzz_messages as fm
import operator_tools
from operator_tools import Operator
from ctr_control.core import CoreParams
from ctr_common.launch import clean_shared_memory
from ctr_common.config import config_file
from ctr_common.node_util import DEFAULT_QOS
from ctr_common.testing import NodeProcesses, RosTestContext
from ctr_common.validate import stamp_seconds

pytestmark = pytest.mark.system

SUITE = [("ctr_driver", "ctr_sim", "driver_node"), ("ctr_microscope", "ctr_sim", "microscope_node"),
         ("ctr_vision", "ctr_vision", "vision_node"), ("ctr_force", "ctr_force", "force_node"),
         ("ctr_controller", "ctr_control", "controller_node")]
JOG = 0.1e-3           # [m/s] stage jog in IDLE
# [s] the installed controller.yaml's supervisor.force_sensing_timeout (what the controller node runs with)
TIMEOUT = CoreParams.from_yaml(config_file("ctr_control", "controller.yaml")).supervisor.force_sensing_timeout
# the controller's measured_js watchdog is relaxed: the 20 ms rule FAULTs spontaneously on a loaded 2-core
# machine, and the graph change of the kill itself stalled measured_js for 336 ms once (the participant stalls of
# README "Known gaps"), FAULTing a 200 ms watchdog: a FAULT's reason would hide the hold this test is about.
# test_faults.py covers the watchdog.
PARAMETERS = {"ctr_controller": {"joint_state_timeout_s": 1.0}}


def test_jog_holds_when_the_force_node_dies_and_resumes_after_restart(tmp_path):
    ros = RosTestContext(executor="events")
    procs = NodeProcesses(tmp_path / "logs")
    by_name = {name: procs.start(pkg, exe, node_name=name, parameters=PARAMETERS.get(name))
               for name, pkg, exe in SUITE}
    node = ros.node
    servo = fm.ServoMonitor(node, "servo_jv", fm.velocity_limits(), keep=True)
    states: list = []
    # a deep reader history: this process shares the graph change of the kill, and a keep-last-1 reader whose
    # executor caught up late kept only the newest state (measured: no state for 1.1 s after the hold, while the
    # controller had published them at 50 Hz on time)
    node.create_subscription(ControllerState, "controller/state", states.append,
                             QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    diag = fm.DiagnosticsMonitor(node)
    known: list = []
    truth: list = []
    node.create_subscription(SimGroundTruth, "sim/ground_truth", truth.append, DEFAULT_QOS)
    node.create_subscription(WrenchStamped, "measured_cf", known.append, DEFAULT_QOS)
    op = Operator(ros)

    def now():
        return node.get_clock().now().nanoseconds * 1e-9

    def known_forces():
        return int(float(diag.latest.get("/ctr_controller", {}).get("measured_cf.accepted", 0)))

    def servo_stamp(sample):     # fuzz_messages.ServoMonitor sample: (received, header stamp [s], velocities)
        return sample[1]

    def msg_stamp(msg):
        return stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)

    def jog_running(t0, timeout):
        """Reset to IDLE (a spontaneous FAULT may have latched) and wait for the jog at half its speed."""
        op.cmd = dict(enabled=True, stage_velocity=(JOG, 0.0, 0.0))
        deadline = now() + timeout
        while now() < deadline:
            operator_tools.set_mode(ros, ControllerState.MODE_IDLE)
            try:
                return operator_tools.first_after(ros, servo.samples, t0, servo_stamp,
                                                  lambda s: s[2][0] > 0.5 * JOG, 1.0, "servo_jv jogging stage_x")
            except AssertionError:
                continue
        raise AssertionError(f"no jog within {timeout} s; states: {[s.fault for s in states[-3:]]}")

    try:
        # armed: the controller has accepted measured_cf (the free wire's zeros)
        ros.wait_until(lambda: known_forces() >= 3, 60.0, "measured_cf accepted by the controller")
        # and by this process's own readers, which date the rule below (in a full make test run they once had
        # received nothing by the kill)
        ros.wait_until(lambda: len(known) >= 3 and len(truth) >= 3, 30.0, "measured_cf and ground truth here")
        jog_running(now(), 20.0)
        force = by_name["ctr_force"]
        t_kill = now()
        force.popen.kill()                       # SIGKILL: no goodbye
        force.popen.wait(5.0)
        try:
            st = operator_tools.first_after(ros, states, t_kill, msg_stamp, lambda s: "force sensing lost" in s.fault,
                                            3.0, "controller/state: force sensing lost")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; the last states: {[(s.mode, s.fault) for s in states[-3:]]}") from None
        t_state = msg_stamp(st)
        t_hold = servo_stamp(operator_tools.first_after(ros, servo.samples, t_kill, servo_stamp,
                                                        lambda s: not any(s[2]), 3.0, "the jog stopped"))
        print(f"\nforce node killed during an IDLE jog: zero command after {(t_hold - t_kill) * 1e3:.1f} ms, "
              f"controller/state '{st.fault}' after {(t_state - t_kill) * 1e3:.1f} ms (rule: {TIMEOUT} s from "
              f"the newest known force, an observation stamp from before the kill)")
        f_last = [math.hypot(w.wrench.force.x, w.wrench.force.y) * 1e3 for w in known[-10:]]
        g = truth[-1] if truth else None     # for the record only (this process's reader may lag the kill)
        print(f"the last known forces before the kill [mN]: {[round(f, 3) for f in f_last]}; ground truth: "
              + (f"in contact {g.in_contact}, {math.hypot(g.tip_force.x, g.tip_force.y) * 1e3:.3f} mN"
                 if g is not None else "none received"))
        assert st.mode == ControllerState.MODE_IDLE                           # a hold, not a fault
        # the newest known force was stamped before the kill: the hold comes at most TIMEOUT after it
        assert t_hold - t_kill <= TIMEOUT + 0.01
        assert t_state - t_kill <= TIMEOUT + 0.03                              # state published at 50 Hz
        # and not before the newest known force was TIMEOUT old (its stamp is the frame's: 10 Hz frames plus the
        # vision and force latency before the kill, 0.1-0.7 s on these 2 cores; a fixed 0.5 s failed once)
        t_known = max(msg_stamp(w) for w in known if msg_stamp(w) <= t_kill)
        print(f"newest known force stamped {(t_kill - t_known) * 1e3:.0f} ms before the kill; hold "
              f"{(t_hold - t_known) * 1e3:.1f} ms after it")
        assert t_hold - t_known >= TIMEOUT - 0.01
        ros.wait_until(lambda: now() > t_hold + 0.5, 2.0, "0.5 s of hold")
        moved = [(s[1], s[2][0]) for s in servo.samples[-3000:] if s[1] >= t_hold and any(s[2])]
        assert not moved, f"motion while the force is unknown: {moved[:5]}"
        # restart the force node: the jog goes on (the dead process's shared-memory segments first)
        procs.procs.remove(force)                # its exit code is the kill's
        clean_shared_memory()
        t_restart = now()
        by_name["ctr_force"] = procs.start("ctr_force", "force_node", node_name="ctr_force")
        resumed = jog_running(t_restart, 40.0)
        print(f"force node restarted: the jog resumed {resumed[1] - t_restart:.1f} s after the restart")
    finally:
        op.close()
        codes = procs.stop_all()
        ros.shutdown()
    assert all(c == 0 for c in codes.values()), codes
