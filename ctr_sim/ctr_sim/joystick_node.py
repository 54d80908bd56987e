"""Scripted joystick node: plays a ctr_sim.joystick_script.JoystickScript YAML as sensor_msgs/Joy on ``joy``.

Script time t [s] = node clock (ROS time) - ``script_origin_s``, where script_origin_s = the node clock when the
node was created + ``start_delay_s``; with ``wait_for_start`` true, the node clock when the service
``joystick/start`` (std_srvs/Trigger) is called + ``start_delay_s`` (so that a demo can start every process
first and the script only when all are up: a process that joins the graph while the robot moves can stall other
processes' DDS threads and the simulated driver's 1 kHz loop for hundreds of milliseconds, docs/timing.md).
Every 1 / ``rate_hz`` s the node publishes one Joy with header.stamp = now and axes, buttons =
JoystickScript.sample(t) (the published stamp is the time the sample belongs to).  Nothing is published before
the start (t < 0).  When t reaches the script's duration the node publishes ONE all-released Joy (axes 0,
buttons 0: deadman off, which is what sample() gives from the end on) and then stops publishing;
with ``loop`` true it starts again instead (t modulo the duration).  With ``exit_when_done`` true the process then
exits with code 0 (through the standard clean shutdown of ctr_common.node_util.run).

With ``watch_controller`` true the script's time is kept by ctr_sim.joystick_script.WatchfulPlayer from
controller/state (ctr_msgs/ControllerState, LATCHED_QOS; a state older than 0.5 s counts as none): the clock
stops while the controller holds for one of ``hold_reasons``, and with ``recover_from_fault`` a FAULT is reset
and the script's mode entered again, as an operator watching the screen would; with ``confirm_modes`` the
script waits after each mode press until the controller shows that mode (a refused request is pressed again);
a segment with ``until: stent_at_target`` runs until sim/stent_depth (std_msgs/Float64, the microscope node's)
reaches ``scene_yaml``'s stent.target_depth, as an operator watching the stent would, and one with
``until: wire_out_of_vessel`` until sim/wire_depth (the same node's) shows the wire's tip out of the hole by the
world's margin, as an operator watching the wire would (ctr_sim.world.Scene.operator_conditions; a depth older than
0.5 s counts as none, and a segment waiting for it plays as written);
``max_pause_s`` bounds the stops: when it is spent and the operator would stop again, with ``give_up`` (default)
it releases everything and ends the script (logged as an error; diagnostics ERROR "gave up: <why>"), as a
surgeon who cannot go on would.  Diagnostics report the script time, the time paused, the recoveries and any
give-up.

The operator's own inputs (a segment's ``operator``, ctr_sim.joystick_script.OperatorInputs): a
``vessel_line_px`` line drawn along the vessel on the microscope view becomes x_T in frame O through the camera
calibration (``pixel_size_m``, ``origin_u_px`` / ``origin_v_px`` = the pixel of W's origin, ``rotation_rad``: the
microscope's, ctr_vision.segment.Calibration.direction_of_line) and is sent on controller/set_mode
(ctr_msgs/srv/SetMode) with the controller's current mode (IDLE when no state is known), as the console sends a
dragged line.  While the controller is in FAULT, or until a call is answered with accepted, it is sent again every
second (a line never resets a FAULT); diagnostics report ``vessel_direction`` and ``operator_inputs``.
"""
from __future__ import annotations

import math
import os
import signal
import threading
from collections.abc import Callable

from ctr_msgs.msg import ControllerState
from ctr_msgs.srv import SetMode
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import Joy
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from ctr_common.config import config_file
from ctr_common.contract import Mode
from ctr_common.node_util import DEFAULT_QOS, LATCHED_QOS, Diagnostics, declare, now_seconds, run
from ctr_sim.joystick_script import JoystickScript, WatchfulPlayer
from ctr_sim.world import Scene, default_world_scene_path
from ctr_vision.segment import Calibration

STATE_MAX_AGE_S = 0.5  # an older controller/state is treated as none (the controller publishes at 50 Hz)
RESEND_S = 1.0         # an operator line not yet accepted is sent again this often [s]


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
        watch = bool(declare(self, "watch_controller", False, "keep the script's time from controller/state: stop "
                             "it while the controller holds, recover from a FAULT (WatchfulPlayer) (bool)"))
        hold_reasons = declare(self, "hold_reasons", ["force sensing lost", "observation stale"],
                               "controller/state fault-text prefixes that stop the script's clock (string list)")
        recover = bool(declare(self, "recover_from_fault", False, "reset a FAULT and enter the script's mode "
                               "again (bool)"))
        confirm = bool(declare(self, "confirm_modes", False, "with watch_controller: after a mode press, wait "
                               "until controller/state shows that mode, pressing again every second (bool)"))
        max_pause = declare(self, "max_pause_s", 60.0, "the longest the script's clock stops in all [s]")
        give_up = bool(declare(self, "give_up", True, "when max_pause_s is spent and the operator would stop again: "
                               "release everything and end the script (with loop: start it again); false: play "
                               "on as written (bool)"))
        scene_yaml = declare(self, "scene_yaml", "", "tissue scene YAML for the script's `until` conditions "
                             "(ctr_sim.world.Scene.operator_conditions); '' = share/ctr_sim/config/scene_rod.yaml")
        self.calibration = Calibration(
            declare(self, "pixel_size_m", 20e-6, "the microscope's object-plane pixel size [m/px]"),
            (declare(self, "origin_u_px", 80.0, "image column u of the world origin W [px]"),
             declare(self, "origin_v_px", 380.0, "image row v of the world origin W [px]")),
            declare(self, "rotation_rad", 0.0, "angle of x_W in the picture, counter-clockwise as seen [rad]"))
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 1000.0):
            raise ValueError(f"parameter rate_hz must be in (0, 1000] Hz, got {rate_hz!r}")
        if not (math.isfinite(delay) and delay >= 0.0):
            raise ValueError(f"parameter start_delay_s must be finite and >= 0 s, got {delay!r}")
        self.script_path = script or config_file("ctr_sim", "demo_joystick.yaml")
        self.script = JoystickScript.from_yaml(self.script_path)
        self.player = WatchfulPlayer.from_settings(self.script, watch, hold_reasons, recover, confirm, max_pause,
                                                   loop=self.loop, give_up=give_up)
        self.operator = self.script.operator_inputs()
        self._line = None           # (segment name, x_T (3,), node clock [s] of the last send) not yet accepted
        self._x_t = None            # the x_T the controller accepted last
        self._operator_sent = 0
        self._set_mode = self.create_client(SetMode, "controller/set_mode")
        self._give_ups = 0          # the player's give-ups already logged
        self._state = None          # (mode, fault text, node clock [s] when received)
        self._last_tick = None      # node clock [s] of the previous tick
        self._delay = float(delay)
        self.script_origin_s = math.inf if wait else now_seconds(self) + self._delay
        self.done = threading.Event()
        self._on_done = on_done
        self._pub = self.create_publisher(Joy, "joy", DEFAULT_QOS)
        self.diag = Diagnostics(self, status_fn=self._status)
        self._published = 0
        self._timer = self.create_timer(1.0 / rate_hz, self._tick)
        self._depth = None          # (stent depth [m], node clock [s] when received)
        self._wire_depth = None     # (wire depth [m], node clock [s] when received)
        if watch:
            self.create_subscription(ControllerState, "controller/state", self._on_state, LATCHED_QOS)
        if watch and any(seg.until for seg in self.script.segments):
            self.scene = Scene.from_yaml(scene_yaml or default_world_scene_path())
            self.create_subscription(Float64, "sim/stent_depth", self._on_depth, DEFAULT_QOS)
            self.create_subscription(Float64, "sim/wire_depth", self._on_wire_depth, DEFAULT_QOS)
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

    def _on_state(self, msg: ControllerState):
        self._state = (int(msg.mode), str(msg.fault), now_seconds(self))

    def _on_depth(self, msg: Float64):
        self._depth = (float(msg.data), now_seconds(self))

    def _on_wire_depth(self, msg: Float64):
        self._wire_depth = (float(msg.data), now_seconds(self))

    def _conditions(self, now_s: float):
        """The script's `until` conditions from the newest sim/stent_depth and sim/wire_depth (None: neither
        known; a depth missing or older than STATE_MAX_AGE_S leaves its condition out, and a segment waiting for
        it plays as written)."""
        stent, wire = ((d[0] if d is not None and now_s - d[1] <= STATE_MAX_AGE_S else None)
                       for d in (self._depth, self._wire_depth))
        if stent is None and wire is None:
            return None
        return self.scene.operator_conditions(stent, wire)

    def _tick(self) -> None:
        if self.done.is_set():
            return
        now = self.get_clock().now()
        now_s = now.nanoseconds * 1e-9
        if now_s < self.script_origin_s:
            return
        dt = now_s - (self._last_tick if self._last_tick is not None else self.script_origin_s)
        self._last_tick = now_s
        st = self._state
        mode, fault = (st[0], st[1]) if st is not None and now_s - st[2] <= STATE_MAX_AGE_S else (None, "")
        axes, buttons, t = self.player.step(max(dt, 0.0), mode, fault,  # released (zeros) once t >= duration
                                            self._conditions(now_s))
        ended = t >= self.script.duration   # never with loop (the player wraps its time)
        for name, line in self.operator.due(t):
            self._line = (name, self.calibration.direction_of_line(*line), -math.inf)
            self.get_logger().info(f"operator ({name}): line {line[0]} -> {line[1]} px along the vessel: x_T = "
                                   f"({self._line[1][0]:.4f}, {self._line[1][1]:.4f}, 0) in frame O")
        self._send_line(now_s, mode)
        if self.player.give_ups != self._give_ups:
            self._give_ups = self.player.give_ups
            self.get_logger().error(f"operator gave up: {self.player.gave_up}; everything released"
                                    + ("; the script starts again" if self.loop else ""))
        msg = Joy(axes=[float(a) for a in axes], buttons=[int(b) for b in buttons])
        msg.header.stamp = now.to_msg()
        self._pub.publish(msg)
        self._published += 1
        if ended:
            self.done.set()
            self._timer.cancel()
            # the final state (finished or given up, and why) now: the 1 Hz status may not come again before exit
            self.diag.publish()
            self.get_logger().info(f"script {'given up' if self.player.gave_up else 'finished'} after "
                                   f"{self._published} Joy messages")
            if self.exit_when_done and self._on_done is not None:
                self._on_done()

    def _send_line(self, now_s: float, mode) -> None:
        """The pending operator line on controller/set_mode with the controller's mode (module docstring)."""
        if self._line is None or mode == Mode.FAULT or now_s - self._line[2] < RESEND_S:
            return
        name, x_t, _ = self._line
        self._line = (name, x_t, now_s)
        if not self._set_mode.service_is_ready():
            self.get_logger().warning(f"operator ({name}): controller/set_mode not available; trying again")
            return
        req = SetMode.Request(mode=int(mode) if mode in (Mode.IDLE, Mode.ORIENT, Mode.ADVANCE) else int(Mode.IDLE))
        req.vessel_direction.x, req.vessel_direction.y, req.vessel_direction.z = (float(v) for v in x_t)
        self._operator_sent += 1

        def done(future):
            try:
                res = future.result()
                ok, text = bool(res.accepted), str(res.message)
            except Exception as exc:  # noqa: BLE001 - a failed call is logged and sent again, never raised
                ok, text = False, f"call failed: {exc!r}"
            if ok and self._line is not None and self._line[1] is x_t:
                self._line, self._x_t = None, x_t
                self.get_logger().info(f"operator ({name}): x_T accepted by the controller: {text}")
            elif not ok:
                self.get_logger().warning(f"operator ({name}): x_T refused ({text}); sending it again")

        self._set_mode.call_async(req).add_done_callback(done)

    def _status(self):
        t = self.player.t if now_seconds(self) >= self.script_origin_s else -1.0
        if self.done.is_set():
            name = "finished"
        elif t < 0.0:
            name = "waiting to start"
        else:
            k = self.script.segment_at(t)
            name = self.script.segments[k].name if k is not None else "finished"
        level, text = ((DiagnosticStatus.ERROR, f"gave up: {self.player.gave_up}") if self.player.gave_up
                       else (DiagnosticStatus.OK, "ok"))
        return level, text, {"segment": name, "published": self._published, "script": self.script_path,
                             "script_time_s": f"{max(t, 0.0):.3f}", "paused_s": f"{self.player.paused_s:.3f}",
                             "fault_recoveries": self.player.recoveries, "gave_up": self.player.gave_up,
                             "give_ups": self.player.give_ups, "operator_inputs": self._operator_sent,
                             "vessel_direction": "unset" if self._x_t is None else
                             f"({self._x_t[0]:.4f}, {self._x_t[1]:.4f}, 0)"}


def _terminate_self() -> None:
    """Ask ctr_common.node_util.run for its clean shutdown (its SIGTERM handler), so main() returns 0."""
    os.kill(os.getpid(), signal.SIGTERM)


def main(args=None):
    return run(lambda: JoystickNode(on_done=_terminate_self), args=args)


if __name__ == "__main__":
    main()
