"""The compiled 1 kHz loops never wait on the middleware: a participant killed with SIGKILL beside them (a tool
reading both 1 kHz streams) does not stall the controller's and the driver's loops, and the streams go on.  Judged
on the loops' own whole-run figures (their diagnostics, ctr_common.rt) against an empty reference loop of the same
kind (the same compiled loop, same priority, in this process).

A loop that waited on DDS I/O stalled for 0.3-2.0 s when a participant left; the test fails on any gap over
STALL_S (50 ms) that the reference does not show.  The 5 ms criterion itself (no gap over 5 ms that the reference
does not show within 5 ms) is a figure of this VM's scheduling, so it is measured where timing belongs, by
``bench/soak.py --kill``; this test prints it."""
import json
import time

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from ctr_common.node_util import SERVO_QOS  # noqa: E402
from ctr_common.rt import loop_criterion, whole_run, whole_run_from_values  # noqa: E402
from ctr_common.testing import NodeProcesses, RosTestContext  # noqa: E402
from ctr_control._core import ReferenceLoop  # noqa: E402

pytestmark = pytest.mark.system
GAP_S = 0.005    # the criterion's gap and matching window [s] (printed)
STALL_S = 0.05   # a gap this long without the reference's is a stall [s] (asserted)


def test_a_killed_reader_of_the_1khz_streams_does_not_stall_the_loops(tmp_path):
    ros = RosTestContext(executor="events")
    procs = NodeProcesses(tmp_path / "logs")
    ref = ReferenceLoop()
    try:
        procs.start("ctr_sim", "driver_node", node_name="ctr_driver")
        procs.start("ctr_control", "controller_node", node_name="ctr_controller")
        diag = {}
        ros.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.update(
            {st.name: {kv.key: kv.value for kv in st.values} for st in m.status}), 10)
        js = []
        ros.node.create_subscription(JointState, "measured_js", lambda m: js.append(time.monotonic()), SERVO_QOS)
        ros.wait_until(lambda: len(js) > 500 and all(
            "loop_run.rate_hz" in diag.get(n, {}) for n in ("/ctr_driver", "/ctr_controller")), 60.0,
            "both loops running and reporting")
        ref.start(0.001, 20)
        reader = procs.start("ctr_common", "bag", extra_args=["record", "-o", str(tmp_path / "reader_bag"),
                                                              "/measured_js", "/servo_jv"])
        ros.wait_until(lambda: len(ros.node.get_subscriptions_info_by_topic("/servo_jv")) >= 2, 30.0,
                       "the reader on servo_jv")
        time.sleep(1.5)
        t_kill = time.monotonic()
        reader.popen.kill()                     # SIGKILL: it leaves the graph without a goodbye
        reader.popen.wait(10)
        n_before = len(js)
        time.sleep(3.5)                         # the graph notices (lease expiry) within this
        ros.wait_until(lambda: all(float(diag[n]["loop_run.last"]) > t_kill + 3.0
                                   for n in ("/ctr_driver", "/ctr_controller")), 10.0, "diagnostics after the kill")
        ref_run = whole_run(ref.loop_stats(1.0))
    finally:
        ref.stop()
        procs.stop_all()
        ros.shutdown()
    assert len(js) > n_before + 1000            # measured_js went on (~1 kHz) after the kill
    for name in ("/ctr_driver", "/ctr_controller"):
        run = whole_run_from_values(diag[name])
        near = [(t, g) for t, g in run["gaps"] if t_kill - 0.5 <= t <= t_kill + 3.5]
        ref_times = [t for t, _ in ref_run["gaps"]]
        unexplained = [(t - t_kill, g) for t, g in near if not any(abs(t - r) <= GAP_S for r in ref_times)]
        crit = loop_criterion(run, ref_run)
        print(f"{name}: gaps > 5 ms around the kill {[(round(t - t_kill, 3), round(g * 1e3, 2)) for t, g in near]}, "
              f"reference gaps {json.dumps([round(g * 1e3, 2) for _, g in ref_run['gaps']])}; {crit['gaps'][1]}")
        stalls = [(t, g) for t, g in unexplained if g > STALL_S]
        assert not stalls, (name, stalls)
