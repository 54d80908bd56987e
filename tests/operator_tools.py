"""The test as the operator of a running suite: operator/command at 50 Hz from a thread, and controller/set_mode.

Used by the fault tests (tests/test_faults.py, tests/test_force_sensing_lost.py) and by the fixture recorder
(tests/tools/record_fixtures.py).
"""
from __future__ import annotations

import threading
import time
import weakref

from ctr_msgs.msg import OperatorCommand
from ctr_msgs.srv import SetMode

import fuzz_messages as fm
from ctr_common.node_util import DEFAULT_QOS


class Operator:
    """Publishes operator/command at 50 Hz from a thread (the current `cmd` dict; None = silent).

    cmd keys: enabled (deadman), angle_rate [rad/s], feed_rate, stent_rate [m/s], stage_velocity (3,) [m/s]."""

    PERIOD_S = 0.02

    def __init__(self, ros):
        self.ros = ros
        self.pub = ros.publisher(OperatorCommand, "operator/command", DEFAULT_QOS)
        self.cmd = dict(enabled=True)
        self.last_sent = 0.0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            cmd = self.cmd
            if cmd is not None:
                t = self.ros.node.get_clock().now().nanoseconds * 1e-9
                self.pub.publish(fm.good_command(t, **cmd))
                self.last_sent = t
            time.sleep(self.PERIOD_S)

    def close(self):
        self._stop.set()
        self._t.join(2.0)


_SET_MODE_CLIENTS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # test context -> its client


def set_mode(ros, mode: int, direction=(0.0, 0.0, 0.0), timeout: float = 5.0):
    """Call controller/set_mode (mode 0-3; vessel direction x_T in frame O, zeros = keep); the response.

    One client per test context, kept: a client made per call is a new endpoint each time, and a request sent
    just after wait_for_service can be lost while the server's reply path is still matching (a test then times
    out on its first call).  An unanswered request is sent once more (the same mode again is
    harmless: the state machine re-enters or refuses it with a reason)."""
    cli = _SET_MODE_CLIENTS.get(ros)
    if cli is None:
        cli = _SET_MODE_CLIENTS[ros] = ros.node.create_client(SetMode, "controller/set_mode")
    if not cli.wait_for_service(timeout_sec=10.0):
        raise AssertionError("controller/set_mode not available within 10 s")
    req = SetMode.Request(mode=int(mode))
    req.vessel_direction.x, req.vessel_direction.y, req.vessel_direction.z = (float(v) for v in direction)
    for attempt in (1, 2):
        fut = cli.call_async(req)
        try:
            ros.wait_until(fut.done, timeout / 2 if attempt == 1 else timeout, f"set_mode {mode}")
            return fut.result()
        except AssertionError:
            cli.remove_pending_request(fut)
            if attempt == 2:
                raise


def first_after(ros, samples, t0: float, stamp, pred, timeout: float, what: str, window: int = 5000):
    """The first of the newest ``window`` entries of the growing list ``samples`` stamped after t0 [s]
    (``stamp(sample)`` [s]) that satisfies ``pred``; waits up to ``timeout`` [s] (WaitTimeout naming ``what``)."""
    box = []

    def found():
        for s in samples[-window:]:
            if stamp(s) > t0 and pred(s):
                box.append(s)
                return True
        return False

    ros.wait_until(found, timeout, what)
    return box[0]
