"""The command-line tools a ROS user reaches for (issue 21, acceptance 5), run as their own processes the way a
user runs them, against a simulated driver node running as its own process: `topic list` shows measured_js,
`topic pub --once estop` true stops the driver, `param get` reads the parameter the driver was started with,
`service call` reaches a real service, and SIGINT / SIGTERM end echo, hz and pub without a traceback.

Every process here gets the session's ROS_DOMAIN_ID and LOCALHOST discovery (ctr_common.launch.ros_environment).
"""
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")

from sensor_msgs.msg import JointState

from ctr_common.launch import find_executable, ros_environment
from ctr_common.node_util import SERVO_QOS
from ctr_common.testing import NodeProcesses

TIMEOUT_S = 0.08        # the driver's servo_jv timeout as started here (its default is 0.05 s)
CTR_RUN = Path(sys.executable).parent / "ctr-run"


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    procs = NodeProcesses(tmp_path_factory.mktemp("cli_tools"))
    # normal scheduling: this test needs no real-time loop, and other sessions on the machine measure timing
    p = procs.start("ctr_sim", "driver_node", parameters={"timeout_s": TIMEOUT_S, "realtime_priority": 0})
    _wait_for(lambda: "up and spinning" in p.log() or not p.alive(), 60.0, "the driver to start")
    assert p.alive(), p.log()
    yield p
    procs.stop_all()


def tool(*args, timeout=30.0) -> subprocess.CompletedProcess:
    """`ctr-run ctr_common <args...>` as a user types it; stdout, stderr and the exit code."""
    return subprocess.run([str(CTR_RUN), "ctr_common", *args], env=ros_environment(), capture_output=True,
                          text=True, timeout=timeout)


def assert_clean(r, code=0):
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)


@pytest.mark.parametrize("args, message", [
    (("topic", "pub", "-1", "estop", "std_msgs/msg/Bool", "{data: 1}"), "field 'data' is a boolean"),
    (("topic", "pub", "-1", "estop", "std_msgs/msg/Bool", "{data: true"), "not valid YAML"),
    (("topic", "pub", "-1", "estop", "std_msgs/msg/Nope"), "unknown msg type 'std_msgs/msg/Nope'"),
    (("topic", "pub", "-1", "bad name", "std_msgs/msg/Bool"), "Invalid topic name"),
    (("service", "call", "x", "ctr_msgs/srv/SetMode", "{mode: 256}"), r"'mode' (uint8) must be in [0, 255]"),
    (("param", "set", "driver", "x", "[1, a]"), "a parameter array holds one type"),
    (("topic", "echo", "x", "--ros-args", "-r"), "failed to initialize rcl"),
], ids=["wrong-type", "bad-yaml", "unknown-type", "bad-name", "out-of-range", "mixed-array", "bad-ros-args"])
def test_a_user_error_is_one_line_and_exit_code_1(args, message):
    r = tool(*args)
    assert_clean(r, 1)
    assert message in r.stderr and r.stderr.strip().splitlines()[-1].startswith(f"{args[0]}: error: "), r.stderr


def test_topic_list_waits_for_discovery(driver):
    """A fresh process (no daemon): the driver's topics are there on the first try."""
    r = tool("topic", "list")
    assert_clean(r)
    assert "/measured_js" in r.stdout.split(), r.stdout
    r = tool("topic", "list", "-t")
    assert_clean(r)
    assert "/measured_js [sensor_msgs/msg/JointState]" in r.stdout.splitlines(), r.stdout


def test_param_get_reads_a_parameter(driver):
    r = tool("param", "get", "driver", "timeout_s")
    assert_clean(r)
    assert r.stdout.strip() == f"Double value is: {TIMEOUT_S}"
    r = tool("param", "get", "driver", "no_such_parameter")
    assert_clean(r, 1)
    assert "has no parameter 'no_such_parameter'" in r.stderr


def test_param_list_and_set(driver):
    r = tool("param", "list", "/driver")
    assert_clean(r)
    assert "  timeout_s" in r.stdout.splitlines() and "  realtime_priority" in r.stdout.splitlines()
    r = tool("param", "set", "driver", "diagnostics_period_s", "2")       # an integer for a double parameter
    assert_clean(r)
    assert tool("param", "get", "driver", "diagnostics_period_s").stdout.strip() == "Double value is: 2.0"
    r = tool("param", "set", "driver", "diagnostics_period_s", "fast")    # a string: the node refuses it
    assert_clean(r, 1)
    assert "setting parameter 'diagnostics_period_s' failed" in r.stderr


def test_service_call(driver):
    r = tool("service", "call", "driver/get_parameters", "rcl_interfaces/srv/GetParameters", "{names: [timeout_s]}")
    assert_clean(r)
    response = yaml.safe_load(r.stdout.split("response:\n", 1)[1])
    assert response["values"][0]["double_value"] == TIMEOUT_S
    r = tool("service", "call", "driver/get_parameters", "rcl_interfaces/srv/GetParameters", "{nams: [x]}")
    assert_clean(r, 1)
    assert "has no field 'nams'" in r.stderr and len(r.stderr.splitlines()) == 1
    r = tool("service", "call", "driver/get_parameters", "rcl_interfaces/srv/ListParameters")
    assert_clean(r, 1)
    assert "has type rcl_interfaces/srv/GetParameters, not rcl_interfaces/srv/ListParameters" in r.stderr


def _lines_of(popen) -> list[str]:
    """The (growing) list of a process's stdout lines, read by a thread of its own."""
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(popen.stdout.readline, "")), daemon=True).start()
    return lines


def _wait_for(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def _start_tool(*args):
    p = subprocess.Popen([str(find_executable("ctr_common", args[0])), *args[1:]], env=ros_environment(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p, _lines_of(p)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("args, running", [
    (("topic", "echo", "measured_js/throttled"), "---"),
    (("topic", "hz", "measured_js", "--window", "0.5"), "rate "),
    (("topic", "pub", "-r", "20", "chatter", "std_msgs/msg/String", "{data: hi}"), "publishing #2"),
], ids=["echo", "hz", "pub"])
def test_a_signal_ends_a_running_verb_cleanly(driver, args, running, sig):
    p, lines = _start_tool(*args)
    try:
        _wait_for(lambda: any(running in x for x in lines), 15.0, f"'{running}' from {' '.join(args)}")
        p.send_signal(sig)
        _, err = p.communicate(timeout=10)
    finally:
        p.kill()
    assert "Traceback" not in err, err
    assert p.returncode == 0, (p.returncode, err)


def test_hz_measures_the_rate_pub_publishes_at(driver):
    """`topic pub -r 20` against `topic hz`: the rate hz reports is the one pub was asked for."""
    pub, _ = _start_tool("topic", "pub", "-r", "20", "cli_rate", "std_msgs/msg/String", "{data: tick}")
    hz, lines = _start_tool("topic", "hz", "cli_rate", "--window", "1")
    try:
        _wait_for(lambda: sum(x.startswith("rate ") and "(n=" in x for x in lines) >= 3, 20.0, "three hz reports")
    finally:
        for p in (hz, pub):
            p.send_signal(signal.SIGINT)
            p.communicate(timeout=10)
    rate = float([x for x in lines if x.startswith("rate ")][-1].split()[1])   # a full window's
    assert 18.0 < rate < 22.0, lines


def test_a_signal_before_the_job_is_done_exits_128_plus_signal(driver):
    """echo --once of a topic nobody publishes (estop: the driver only subscribes) waits; SIGTERM ends it with
    143, the shell's code for 'stopped by SIGTERM', so a script can tell that it got no message."""
    p, lines = _start_tool("topic", "echo", "--once", "estop")
    time.sleep(2.0)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=10)
    assert "Traceback" not in err, err
    assert p.returncode == 128 + signal.SIGTERM and not lines


def test_topic_pub_estop_stops_the_driver(driver, ros):
    """The stage moves under a steady servo_jv; `topic pub --once estop std_msgs/msg/Bool '{data: true}'` stops
    it while the commands keep coming (the driver decelerates, holds and ignores them)."""
    servo = ros.publisher(JointState, "servo_jv", SERVO_QOS)
    got = ros.collect(JointState, "measured_js/throttled", SERVO_QOS)
    ros.wait_for_subscribers(servo, timeout=10.0)

    def command():
        m = JointState(name=["stage_x"], velocity=[1.0e-3])      # 1 mm/s, half of stage_x's max_velocity
        m.header.stamp = ros.node.get_clock().now().to_msg()
        servo.publish(m)

    def stage_x_velocity() -> float:
        m = got[-1]
        return m.velocity[list(m.name).index("stage_x")]

    deadline = time.monotonic() + 10.0
    while not (got and stage_x_velocity() > 0.9e-3):
        assert time.monotonic() < deadline, "the stage never moved under servo_jv"
        command()
        time.sleep(0.01)
    pub = subprocess.Popen([str(CTR_RUN), "ctr_common", "topic", "pub", "--once", "estop", "std_msgs/msg/Bool",
                            "{data: true}"], env=ros_environment(), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    while pub.poll() is None:                       # the commands keep coming meanwhile
        assert time.monotonic() < deadline + 20.0, "topic pub --once did not end"
        command()
        time.sleep(0.01)
    assert pub.returncode == 0 and "Traceback" not in pub.stderr.read()
    t_end = time.monotonic() + 1.0                  # decelerating from 1 mm/s at 20 mm/s^2 takes 50 ms
    while time.monotonic() < t_end:
        command()
        time.sleep(0.01)
    assert abs(stage_x_velocity()) < 1e-9, got[-1]
    x = [m.position[list(m.name).index("stage_x")] for m in got[-20:]]
    assert max(x) - min(x) < 1e-9, x                # held still for the last 0.2 s (100 Hz samples)
