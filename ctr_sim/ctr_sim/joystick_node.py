"""Scripted joystick node: plays a ctr_sim.joystick_script.JoystickScript YAML as sensor_msgs/Joy on ``joy``.

Script time t [s] = node clock (ROS time) - ``script_origin_s``, where script_origin_s = the node clock when the
node was created + ``start_delay_s``; with ``wait_for_start`` true, the node clock when the service
``joystick/start`` (std_srvs/Trigger) is called + ``start_delay_s`` (so that a demo can start every process
first and the script only when all are up: a process that joins the graph while the robot moves stalled the
simulated driver's 1 kHz loop for ~335 ms, README "Timing").  Every 1 / ``rate_hz`` s the node publishes one
Joy with header.stamp = now and axes, buttons = JoystickScript.sample(t) (the published stamp is the time the
sample belongs to).  Nothing is published before the start (t < 0).  When t reaches the script's duration the
node publishes ONE all-released Joy (axes 0, buttons 0: deadman off, which is what sample() gives from the end
on) and then stops publishing;
with ``loop`` true it starts again instead (t modulo the duration).  With ``exit_when_done`` true the process then
exits with code 0 (through the standard clean shutdown of ctr_common.node_util.run).
"""
from __future__ import annotations

import math
import os
import signal
import threading
from collections.abc import Callable

from rclpy.node import Node
from sensor_msgs.msg import Joy
from std_srvs.srv import Trigger

from ctr_common.node_util import DEFAULT_QOS, Diagnostics, now_seconds, run
from ctr_common.node_util import declare, share_file
from ctr_sim.joystick_script import JoystickScript


class JoystickNode(Node):
    """Publishes the scripted Joy (module docstring).  ``on_done``: called once when the script has ended and
    ``exit_when_done`` is true (main() passes a clean self-termination; in-process users may pass their own)."""

    def __init__(self, on_done: Callable[[], None] | None = None, **kwargs):
        super().__init__("joystick", **kwargs)
        script = declare(self, "script", "", "JoystickScript YAML path; '' = share/ctr_sim/config/demo_joystick.yaml")
        rate_hz = declare(self, "rate_hz", 50.0, "Joy publication rate [Hz]")
        delay = declare(self, "start_delay_s", 0.0, "wait before the script starts [s]")
        self.loop = bool(declare(self, "loop", False, "restart the script at its end (bool)"))
        self.exit_when_done = bool(declare(self, "exit_when_done", False,
                                           "exit the process with code 0 at the end of the script (bool)"))
        wait = bool(declare(self, "wait_for_start", False, "start the script on a call of joystick/start "
                            "(std_srvs/Trigger), not at creation (bool)"))
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 1000.0):
            raise ValueError(f"parameter rate_hz must be in (0, 1000] Hz, got {rate_hz!r}")
        if not (math.isfinite(delay) and delay >= 0.0):
            raise ValueError(f"parameter start_delay_s must be finite and >= 0 s, got {delay!r}")
        self.script_path = script or share_file("ctr_sim", "config", "demo_joystick.yaml")
        self.script = JoystickScript.from_yaml(self.script_path)
        self._delay = float(delay)
        self.script_origin_s = math.inf if wait else now_seconds(self) + self._delay
        self.done = threading.Event()
        self._on_done = on_done
        self._pub = self.create_publisher(Joy, "joy", DEFAULT_QOS)
        self.diag = Diagnostics(self, status_fn=self._status)
        self._published = 0
        self._timer = self.create_timer(1.0 / rate_hz, self._tick)
        if wait:
            self.create_service(Trigger, "joystick/start", self._srv_start)
        self.get_logger().info(f"playing {self.script_path} ({self.script.duration:.2f} s, "
                               f"{len(self.script.segments)} segments) at {rate_hz:g} Hz")

    def _srv_start(self, request, response):
        if math.isfinite(self.script_origin_s):
            response.success, response.message = False, "the script has started already"
        else:
            self.script_origin_s = now_seconds(self) + self._delay
            response.success, response.message = True, f"script starts in {self._delay:g} s"
        self.get_logger().info(f"joystick/start: {response.message}")
        return response

    def _tick(self) -> None:
        if self.done.is_set():
            return
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9 - self.script_origin_s
        if t < 0.0:
            return
        ended = t >= self.script.duration
        if ended and self.loop:
            t = math.fmod(t, self.script.duration)
            ended = False
        axes, buttons = self.script.sample(t)  # released (zeros) once t >= duration
        msg = Joy(axes=[float(a) for a in axes], buttons=[int(b) for b in buttons])
        msg.header.stamp = now.to_msg()
        self._pub.publish(msg)
        self._published += 1
        if ended:
            self.done.set()
            self._timer.cancel()
            self.get_logger().info(f"script finished after {self._published} Joy messages")
            if self.exit_when_done and self._on_done is not None:
                self._on_done()

    def _status(self):
        t = now_seconds(self) - self.script_origin_s
        if self.done.is_set():
            name = "finished"
        elif t < 0.0:
            name = "waiting to start"
        else:
            k = self.script.segment_at(math.fmod(t, self.script.duration) if self.loop else t)
            name = self.script.segments[k].name if k is not None else "finished"
        return 0, "ok", {"segment": name, "published": self._published, "script": self.script_path}


def _terminate_self() -> None:
    """Ask ctr_common.node_util.run for its clean shutdown (its SIGTERM handler), so main() returns 0."""
    os.kill(os.getpid(), signal.SIGTERM)


def main(args=None):
    return run(lambda: JoystickNode(on_done=_terminate_self), args=args)


if __name__ == "__main__":
    main()
