"""Teleop node (issue 7): sensor_msgs/Joy on `joy` -> ctr_msgs/OperatorCommand on `operator/command`.

A thin adapter around ctr_control.teleop.TeleopMapper (axis map, signed scales, trigger axes, deadzones, deadman,
edge-triggered buttons: see that module).

Subscribes  joy (sensor_msgs/Joy, DEFAULT_QOS).  A malformed message (NaN, an axis outside [-1, 1], too few
            axes or buttons for the map) is dropped and counted on diagnostics under its cause; the previous good state
            stays (and goes silent after timeout_s).
Publishes   operator/command (ctr_msgs/OperatorCommand, DEFAULT_QOS) at rate_hz (header stamp = node clock
            now): the latest mapped command, or zero motion (enabled false) once the joystick has been silent
            for timeout_s [s] (silence measured on the node clock at arrival, so a joystick driver's clock does
            not matter); diagnostics (1 Hz).
            estop (std_msgs/Bool, LATCHED_QOS): true when the map's e-stop button is pressed (never false:
            releasing an e-stop is a deliberate act elsewhere, `ctr-run ctr_common topic pub` or the console).
Parameters  the map in teleop_twist_joy's schema (ctr_control.teleop): axis_<command> and scale_<command> for
            stage_x, stage_y, stage_z, angle, feed, stent; enable_button, require_enable_button; button_<action> for
            idle, orient, advance, auto_orient, estop; trigger_axes; deadzone, timeout_s; or teleop_config, a
            device's YAML (share/ctr_control/config/teleop_xbox.yaml, teleop_playstation.yaml, teleop_3axis.yaml).
Calls       controller/set_mode (ctr_msgs/srv/SetMode) on a mode-button press (IDLE / ORIENT / ADVANCE, with the
            vessel_direction parameter as x_T; zero keeps the controller's) and controller/auto_orient
            (std_srvs/Trigger, a toggle) on the auto-orient button; asynchronously, the answer is logged.
"""
from __future__ import annotations

from ctr_msgs.msg import OperatorCommand as OperatorCommandMsg
from ctr_msgs.srv import SetMode
from rclpy.node import Node
from sensor_msgs.msg import Joy
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from ctr_common.node_util import DEFAULT_QOS, LATCHED_QOS, Diagnostics, declare, now_seconds, run
from ctr_control.teleop import ACTIONS, COMMAND_UNITS, COMMANDS, TeleopMapper, TeleopParams


def _cause(err: ValueError) -> str:
    """Diagnostics cause of a TeleopMapper.update refusal."""
    text = str(err)
    if "need at least" in text:
        return "too_few"
    if any(f"= {v} " in text for v in ("nan", "inf", "-inf")) or "non-finite time" in text:
        return "non_finite"
    if "outside" in text:
        return "out_of_range"
    return "malformed"


class TeleopNode(Node):
    """teleop: joystick -> operator command, mode buttons -> controller services (module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("teleop", **kwargs)
        d = TeleopParams()
        rate = declare(self, "rate_hz", 50.0, "operator/command publishing rate [Hz]")
        config = declare(self, "teleop_config", "", "a teleop YAML (share/ctr_control/config/teleop_*.yaml: a "
                         "device's map) used instead of the map parameters below; '' = the parameters [path]")
        # the map in teleop_twist_joy's parameter schema (ctr_control.teleop): axis_<command> / scale_<command>,
        # enable_button, require_enable_button, button_<action>, and the trigger axes
        axes = {c: declare(self, f"axis_{c}", d.axes[c], f"Joy.axes index of {c} (-1 = unused) [-]")
                for c in COMMANDS}
        scales = {c: declare(self, f"scale_{c}", d.scales[c], f"{c} at full deflection, signed [{COMMAND_UNITS[c]}]")
                  for c in COMMANDS}
        buttons = {a: declare(self, f"button_{a}", d.buttons[a], f"Joy.buttons index of {a} (-1 = unused) [-]")
                   for a in ACTIONS}
        triggers = declare(self, "trigger_axes", [-1], "axes that rest at +1 released and read -1 pressed, counted "
                           "from 0 to 1 (-1 entries ignored) [-]")
        enable = declare(self, "enable_button", d.enable_button, "deadman button index [-]")
        require = declare(self, "require_enable_button", d.require_enable_button,
                          "motion only while the enable button is held [bool]")
        dz = declare(self, "deadzone", d.deadzone, "axis deadzone, fraction of full deflection [-]")
        timeout = declare(self, "timeout_s", d.timeout, "joystick silent this long -> zero command [s]")
        if config:
            params = TeleopParams.from_yaml(config)
        else:
            params = TeleopParams(axes=axes, scales=scales, buttons=buttons, trigger_axes=tuple(triggers),
                                  enable_button=enable, require_enable_button=require, deadzone=dz, timeout=timeout)
        self.get_logger().info(f"map{' ' + config if config else ''}: axes {params.axes}, scales {params.scales}, "
                               f"triggers {list(params.trigger_axes)}, enable button {params.enable_button}, "
                               f"buttons {params.buttons}; needs >= {params.n_axes} axes, {params.n_buttons} buttons")
        self._direction = [float(x) for x in declare(self, "vessel_direction", [0.0, 0.0, 0.0],
                                                     "x_T sent with mode requests, frame O [-] (0 keeps)")]
        if len(self._direction) != 3:
            raise ValueError("vessel_direction: need 3 numbers")
        if not rate > 0:
            raise ValueError("rate_hz must be > 0")
        self.mapper = TeleopMapper(params)
        self.diag = Diagnostics(self)
        self._pub = self.create_publisher(OperatorCommandMsg, "operator/command", DEFAULT_QOS)
        self._pub_estop = self.create_publisher(Bool, "estop", LATCHED_QOS)
        self.create_subscription(Joy, "joy", self._on_joy, DEFAULT_QOS)
        self._set_mode = self.create_client(SetMode, "controller/set_mode")
        self._auto = self.create_client(Trigger, "controller/auto_orient")
        self.create_timer(1.0 / rate, self._publish)
        self.requests = []        # (what, accepted, message) answers received, for logs and tests

    def close(self):
        """Nothing to stop (no thread of its own)."""

    def _on_joy(self, msg):
        try:
            out = self.mapper.update(now_seconds(self), list(msg.axes), list(msg.buttons))
        except ValueError as err:
            self.diag.drop("joy", _cause(err), str(err))
            return
        self.diag.counter("joy").ok()
        if out.estop:
            self._pub_estop.publish(Bool(data=True))
            self.get_logger().error("E-STOP button pressed: estop true published (the controller stops until "
                                    "estop is released and it is reset to IDLE)")
        if out.mode_request is not None:
            req = SetMode.Request(mode=int(out.mode_request))
            req.vessel_direction.x, req.vessel_direction.y, req.vessel_direction.z = self._direction
            self._call(self._set_mode, req, f"set_mode {out.mode_request.name}",
                       lambda r: (r.accepted, r.message))
        if out.auto_orient_toggle:
            self._call(self._auto, Trigger.Request(), "auto_orient toggle", lambda r: (r.success, r.message))

    def _call(self, client, request, what, unpack):
        if not client.service_is_ready():
            self.get_logger().warning(f"{what}: service '{client.srv_name}' not available")
            self.requests.append((what, False, "service not available"))
            return
        future = client.call_async(request)

        def done(f):
            try:
                ok, text = unpack(f.result())
            except Exception as exc:  # noqa: BLE001 - a failed call is logged, never raised into the executor
                ok, text = False, f"call failed: {exc!r}"
            self.requests.append((what, ok, text))
            if ok:       # (rclpy: one severity per logging call site)
                self.get_logger().info(f"{what}: accepted: {text}")
            else:
                self.get_logger().warning(f"{what}: refused: {text}")

        future.add_done_callback(done)

    def _publish(self):
        now = self.get_clock().now()
        cmd = self.mapper.command(now.nanoseconds * 1e-9)
        msg = OperatorCommandMsg()
        msg.header.stamp = now.to_msg()
        msg.enabled = bool(cmd.enabled)
        msg.angle_rate = float(cmd.angle_rate)
        msg.feed_rate = float(cmd.feed_rate)
        msg.stent_rate = float(cmd.stent_rate)
        msg.stage_velocity = [float(v) for v in cmd.stage_velocity]
        self._pub.publish(msg)


def main(args=None):
    return run(TeleopNode, args=args)


if __name__ == "__main__":
    main()
