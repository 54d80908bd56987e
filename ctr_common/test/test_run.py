"""ctr_common.node_util.run: a stop while the node is still being built is a clean exit, a real error is not."""
import subprocess
import sys

from ctr_common.launch import ros_environment

SCRIPT = """
import sys
import rclpy
from rclpy.node import Node
from std_msgs.msg import Bool
from ctr_common.node_util import run

def factory():
    node = Node("built_halfway")
    if sys.argv[1] == "stopped":
        rclpy.shutdown()                     # what rclpy's SIGINT handler does while the constructor runs
        node.create_publisher(Bool, "x", 1)  # raises: the context is invalid
    raise RuntimeError("constructor failed")

sys.exit(run(factory))
"""


def _run(case):
    return subprocess.run([sys.executable, "-c", SCRIPT, case], env=ros_environment(), capture_output=True,
                          text=True, timeout=60)


def test_stop_during_construction_exits_zero_without_a_traceback():
    r = _run("stopped")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr


def test_error_during_construction_still_fails_loudly():
    r = _run("error")
    assert r.returncode != 0
    assert "RuntimeError: constructor failed" in r.stderr
