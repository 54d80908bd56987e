"""The console's jog input and the Joy message it becomes (no rclpy).

The console drives the robot only through the teleop path (docs/architecture.md): it publishes sensor_msgs/Joy on
``joy`` laid out for the teleop node's map (ctr_control.teleop.TeleopParams, the same YAML), so the teleop node's
deadman, deadzone and timeout and the controller's supervisor act on it exactly as on a joystick.

The page sends, while the deadman (keyboard Space, a gamepad shoulder button) is held, 40 times a second:
``{"type": "jog", "deadman": true, "axes": {"stage_x": -1..1, ...}}`` (a deflection per teleop command, signed as
the command: +1 is the command's scale in its own positive direction), and once ``deadman: false`` on release.
``JogState`` keeps the newest; it counts as released when the page has been silent for ``timeout`` [s].
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

from ctr_control.teleop import COMMANDS, TeleopParams

MAX_MESSAGE_BYTES = 4096


def parse_message(text) -> dict:
    """One websocket / POST message from the page -> dict with a "type".  ValueError (a clear reason) for
    anything else: not JSON, not an object, too long, no type."""
    if isinstance(text, (bytes, bytearray)):
        text = bytes(text).decode("utf-8", errors="replace")
    if not isinstance(text, str) or len(text) > MAX_MESSAGE_BYTES:
        raise ValueError(f"message must be JSON text of at most {MAX_MESSAGE_BYTES} bytes")
    try:
        msg = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"malformed JSON: {exc.msg} at {exc.pos}") from None
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        raise ValueError("message must be a JSON object with a string 'type'")
    return msg


def parse_jog(msg: dict) -> tuple[bool, dict]:
    """(deadman, {command: deflection}) of a jog message; ValueError for an unknown command, a non-finite value or
    one outside [-1, 1] (the whole message is refused, nothing of it applied)."""
    deadman = msg.get("deadman")
    if not isinstance(deadman, bool):
        raise ValueError("jog: 'deadman' must be true or false")
    axes = msg.get("axes", {})
    if not isinstance(axes, dict):
        raise ValueError("jog: 'axes' must be an object {command: deflection}")
    out = {}
    for name, value in axes.items():
        if name not in COMMANDS:
            raise ValueError(f"jog: unknown command {name!r} (expected one of {', '.join(COMMANDS)})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"jog: {name} must be a finite number, got {value!r}")
        if abs(value) > 1.0:
            raise ValueError(f"jog: {name} = {value} outside [-1, 1]")
        out[name] = float(value)
    return deadman, out


def joy_layout(params: TeleopParams, deadman: bool, deflection: dict) -> tuple[list[float], list[int]]:
    """(axes, buttons) of a Joy message that the teleop map ``params`` turns into ``deflection`` (command ->
    [-1, 1]) with the deadman as given.  A command whose axis is -1 in the map cannot be sent and stays zero; a
    trigger axis (rest +1, pressed -1) carries only the positive part of its command's deflection."""
    axes = [0.0] * params.n_axes
    for i in params.trigger_axes:
        if 0 <= i < len(axes):
            axes[i] = 1.0
    buttons = [0] * params.n_buttons
    if deadman and params.enable_button >= 0:
        buttons[params.enable_button] = 1
    for name, value in deflection.items():
        idx = params.axes.get(name, -1)
        if idx < 0 or not deadman:
            continue
        scale = params.scales.get(name, 0.0)
        v = value if scale >= 0 else -value          # the axis value whose mapped command has value's sign
        if idx in params.trigger_axes:
            axes[idx] = 1.0 - 2.0 * max(0.0, v)
        else:
            axes[idx] = max(-1.0, min(1.0, v))
    return axes, buttons


@dataclass
class JogState:
    """The newest jog message and when it came (monotonic [s]); timeout [s]: the page silent this long counts as
    the deadman released (a closed tab, a lost connection)."""

    timeout: float = 0.25
    deadman: bool = False
    deflection: dict = field(default_factory=dict)
    received: float = -math.inf

    def update(self, now: float, msg: dict) -> None:
        """Apply one jog message (ValueError from parse_jog leaves the state as it was)."""
        self.deadman, self.deflection = parse_jog(msg)
        self.received = now

    def release(self) -> None:
        self.deadman, self.deflection = False, {}

    def active(self, now: float) -> bool:
        """Deadman held and the page heard from within the timeout."""
        return self.deadman and now - self.received <= self.timeout
