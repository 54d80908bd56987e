"""ctr_common.node_util.run: a stop while the node is still being built lets the build finish and closes the node;
a second stop interrupts a build that hangs; a real error is not hidden."""
import signal
import subprocess
import sys

from ctr_common.launch import ros_environment

SCRIPT = """
import os, signal, sys, time
from rclpy.node import Node
from std_msgs.msg import Bool
from ctr_common.node_util import run

class Built(Node):
    def __init__(self):
        super().__init__("built_halfway")
        case = sys.argv[1]
        if case in ("stopped", "hangs"):
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C while the constructor runs
        if case == "hangs":
            os.kill(os.getpid(), signal.SIGINT)  # ... and again
            time.sleep(60)
        if case == "error":
            raise RuntimeError("constructor failed")
        self.pub = self.create_publisher(Bool, "x", 1)  # rcl still works: the context was not shut down
        print("built", flush=True)

    def close(self):
        print("closed", flush=True)

sys.exit(run(Built))
"""


def _run(case):
    return subprocess.run([sys.executable, "-c", SCRIPT, case], env=ros_environment(), capture_output=True,
                          text=True, timeout=50)


def test_stop_during_construction_finishes_the_node_and_closes_it():
    r = _run("stopped")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stdout.split() == ["built", "closed"], r.stdout


def test_a_second_stop_interrupts_a_hanging_constructor():
    r = _run("hangs")  # subprocess.run's timeout (50 s) is shorter than the hang (60 s)
    assert r.returncode in (0, -signal.SIGINT, 130), r.stderr
    assert "built" not in r.stdout


def test_error_during_construction_still_fails_loudly():
    r = _run("error")
    assert r.returncode != 0
    assert "RuntimeError: constructor failed" in r.stderr
