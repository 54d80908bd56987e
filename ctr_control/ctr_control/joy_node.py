"""Joystick node: a real joystick or gamepad -> sensor_msgs/Joy on `joy` (what ROS's joy package's joy_node does).

A thin adapter around ctr_control.joy_device (device choice, deadzone, signs, coalescing and autorepeat: see
there), with the joy package's parameter names: ``device_id``, ``device_name``, ``deadzone``,
``autorepeat_rate`` [Hz], ``coalesce_interval_ms`` [ms]; ``poll_rate_hz`` [Hz] is how often the device's events
are read.

Publishes   joy (sensor_msgs/Joy, DEFAULT_QOS; header frame_id "joy", stamp = node clock when sent): axes in
            [-1, 1] (+1 up / left; triggers +1 released), buttons 0/1; diagnostics (1 Hz: device, messages sent).

With no matching device it says so on stderr (the devices it sees, and how to choose one) and exits with code 1;
a device unplugged while it runs ends it with code 2 after a last all-zero message,
so that nothing downstream keeps a stale deflection (teleop then times out to zero motion anyway).

Safety interlock: a device with an axis that rests away from 0 at start (beyond OFFSET_AXIS; an Xbox-style pad's
triggers rest at +1 in Joy's sign) is refused with exit code 3 unless ``allow_offset_axes`` is true.  A teleop map
that does not declare such an axis among its trigger_axes (the default 6-axis map) reads it as full deflection, and
with the deadman held drives its joint at full speed with no stick touched.
"""
from __future__ import annotations

import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import Joy

from ctr_common.node_util import DEFAULT_QOS, Diagnostics, declare, run
from ctr_control.joy_device import DeviceLost, JoyParams, JoyState, NoDevice, PygameJoystick

FRAME_JOY = "joy"
EXIT_NO_DEVICE = 1
EXIT_DEVICE_LOST = 2


OFFSET_AXIS = 0.5    # [-] an axis whose value at start is beyond this is not at rest at 0
EXIT_OFFSET_AXES = 3


class OffsetAxes(RuntimeError):
    """An axis rests away from 0 at start (JoyNode's safety interlock)."""


def offset_axes(axes) -> list[int]:
    """The indices of the axes (Joy values) that are beyond OFFSET_AXIS, i.e. not at rest at 0."""
    return [i for i, v in enumerate(axes) if abs(v) > OFFSET_AXIS]


class JoyNode(Node):
    """joy: a joystick's state on `joy` (module docstring).  ``device`` is an opened device (PygameJoystick or an
    object with its interface), so that tests can give a stand-in."""

    def __init__(self, device=None, **kwargs):
        super().__init__("joy", **kwargs)
        d = JoyParams()
        self.params = JoyParams(
            device_id=declare(self, "device_id", d.device_id, "SDL joystick index to open [-]"),
            device_name=declare(self, "device_name", d.device_name,
                                "open the first joystick whose name contains this ('' = by device_id) [-]"),
            deadzone=declare(self, "deadzone", d.deadzone, "axis dead band, fraction of full deflection [-]"),
            autorepeat_rate=declare(self, "autorepeat_rate", d.autorepeat_rate,
                                    "republish the unchanged state at this rate (0 = only on change) [Hz]"),
            coalesce_interval_ms=declare(self, "coalesce_interval_ms", d.coalesce_interval_ms,
                                         "changes within this interval go out as one message [ms]"))
        poll = declare(self, "poll_rate_hz", 500.0, "device event polling rate [Hz]")
        allow = declare(self, "allow_offset_axes", False, "start although an axis rests away from 0, e.g. a "
                        "pad's triggers at +1: set it when teleop's map declares them (trigger_axes, as "
                        "teleop_xbox.yaml does) [bool]")
        if not poll > 0:
            raise ValueError(f"poll_rate_hz must be > 0 [Hz], got {poll!r}")
        self.device = device if device is not None else PygameJoystick(self.params)
        self.state = JoyState(self.params, self.device.n_axes, self.device.n_buttons)
        self.device.initial(self.state, time.monotonic())
        offset = offset_axes(self.state.axes)
        if offset and not allow:
            raise OffsetAxes(f"axes {offset} of {self.device.name!r} rest at "
                             f"{[round(self.state.axes[i], 2) for i in offset]}, not 0 (a gamepad's triggers rest "
                             "at +1): a teleop map that does not declare them as trigger_axes reads them as full "
                             "deflection and, with the deadman held, drives their joints at full speed. Use a map "
                             "that declares them (share/ctr_control/config/teleop_xbox.yaml, "
                             "teleop_playstation.yaml), then start with -p allow_offset_axes:=true")
        self.sent = 0
        self.lost = ""
        self.pub = self.create_publisher(Joy, "joy", DEFAULT_QOS)
        self.diag = Diagnostics(self, status_fn=lambda: (0, f"{self.device.name}", {
            "device": self.device.name, "axes": self.device.n_axes, "buttons": self.device.n_buttons,
            "messages_sent": self.sent}))
        self.create_timer(1.0 / poll, self._poll)
        self.get_logger().info(f"joystick {self.device.name!r}: {self.device.n_axes} axes, "
                               f"{self.device.n_buttons} buttons; publishing joy")

    def _poll(self) -> None:
        if self.lost:
            return
        now = time.monotonic()
        try:
            self.device.poll(self.state, now)
        except DeviceLost as err:
            self.lost = str(err)
            self.state.axes = [0.0] * len(self.state.axes)
            self.state.buttons = [0] * len(self.state.buttons)
            self._publish(now)
            self.get_logger().error(f"{err}; stopping (exit code {EXIT_DEVICE_LOST})")
            raise SystemExit(EXIT_DEVICE_LOST) from None
        if self.state.due(now):
            self._publish(now)

    def _publish(self, now: float) -> None:
        msg = Joy()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = FRAME_JOY
        msg.axes = [float(v) for v in self.state.axes]
        msg.buttons = [int(b) for b in self.state.buttons]
        self.pub.publish(msg)
        self.state.sent(now)
        self.sent += 1


def main(args=None):
    try:
        return run(JoyNode, args=args)
    except NoDevice as err:   # raised while the node opens its device (its parameters read as any node's)
        print(f"joy_node: {err}. Connect a joystick or gamepad, or choose one with -p device_id:=N or "
              f"-p device_name:=NAME (ros-args). Exiting.", file=sys.stderr, flush=True)
        return EXIT_NO_DEVICE
    except OffsetAxes as err:
        print(f"joy_node: {err}. Exiting.", file=sys.stderr, flush=True)
        return EXIT_OFFSET_AXES
    except SystemExit as exc:   # the device was unplugged (JoyNode._poll)
        return int(exc.code or 0)


if __name__ == "__main__":
    sys.exit(main())
