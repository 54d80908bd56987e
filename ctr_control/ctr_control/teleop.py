"""Joystick mapping (sensor_msgs/Joy-like -> ctr_msgs/OperatorCommand-like), pure Python, no rclpy.

Seed 000 Sec. 6.1: the surgeon used a 3-DoF analogue joystick in velocity control.  The map is a parameter, in
the schema of ROS's teleop_twist_joy / joy_teleop (per-device files: config/teleop_*.yaml):

    axes:    command -> Joy.axes index (-1 = unused), for stage_x / stage_y / stage_z (stage jog, frame W [m/s]),
             angle (wire angle rate [rad/s]), feed (guide-wire feed [m/s]), stent (stent pusher [m/s])
    scales:  command -> its value at full deflection, SIGNED (a negative scale inverts the axis)
    trigger_axes: the axes that are triggers: they rest at +1 (released) and read -1 fully pressed (ROS joy's
             sign), and count as (1 - v) / 2, from 0 released to 1 pressed (so a released trigger never moves
             anything)
    enable_button, require_enable_button: the deadman (held = enabled); without require_enable_button motion is
             always enabled
    buttons: idle / orient / advance (mode requests), auto_orient (toggle), estop (publishes estop true), each an
             index or -1; edge-triggered (on the press, not while held)

The controller applies every command in IDLE and the mode's own in ORIENT / ADVANCE, so a map gives each command
an axis of its own.  Each axis has a deadzone d (fraction of full scale): out = sign(x) (|x| - d) / (1 - d) for
|x| > d, else 0, then times its scale.  The fewest axes and buttons a message must carry follow from the map;
axes outside [-1, 1] or non-finite, or too few axes / buttons, raise ValueError and leave the state unchanged.
``command(t)`` is zero (enabled False) once the joystick has been silent for ``timeout`` [s] or more.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from .modes import Mode

COMMANDS = ("stage_x", "stage_y", "stage_z", "angle", "feed", "stent")
COMMAND_UNITS = {"stage_x": "m/s", "stage_y": "m/s", "stage_z": "m/s", "angle": "rad/s", "feed": "m/s",
                 "stent": "m/s"}
ACTIONS = ("idle", "orient", "advance", "auto_orient", "estop")
_MODE_ACTIONS = (("idle", Mode.IDLE), ("orient", Mode.ORIENT), ("advance", Mode.ADVANCE))


@dataclass
class OperatorCommand:
    """ctr_msgs/OperatorCommand: enabled, angle_rate [rad/s], feed_rate [m/s], stent_rate [m/s],
    stage_velocity (3,) [m/s] frame W, stamp [s]."""

    enabled: bool = False
    angle_rate: float = 0.0
    feed_rate: float = 0.0
    stent_rate: float = 0.0
    stage_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stamp: float = -math.inf


def _default_axes():
    return {c: i for i, c in enumerate(COMMANDS)}


def _default_scales():
    return {"stage_x": 0.5e-3, "stage_y": 0.5e-3, "stage_z": 0.5e-3, "angle": 0.1, "feed": 0.5e-3, "stent": 0.5e-3}


def _default_buttons():
    return {"idle": 1, "orient": 2, "advance": 3, "auto_orient": 4, "estop": -1}


@dataclass
class TeleopParams:
    """The map (module docstring): axes / scales (command -> index, signed value at full deflection [m/s or
    rad/s]), buttons (action -> index), trigger_axes, enable_button, require_enable_button, deadzone [-] in [0, 1),
    timeout [s] > 0.  The defaults are the 6-axis, 5-button map of config/teleop.yaml.  ValueError names a bad
    entry."""

    axes: dict = field(default_factory=_default_axes)
    scales: dict = field(default_factory=_default_scales)
    buttons: dict = field(default_factory=_default_buttons)
    trigger_axes: tuple = ()
    enable_button: int = 0
    require_enable_button: bool = True
    deadzone: float = 0.05
    timeout: float = 0.1

    def __post_init__(self):
        self.axes = {**{c: -1 for c in COMMANDS}, **dict(self.axes)}
        self.scales = {**_default_scales(), **dict(self.scales)}
        self.buttons = {**{a: -1 for a in ACTIONS}, **dict(self.buttons)}
        for what, table, names in (("axes", self.axes, COMMANDS), ("scales", self.scales, COMMANDS),
                                   ("buttons", self.buttons, ACTIONS)):
            extra = set(table) - set(names)
            if extra:
                raise ValueError(f"teleop {what}: unknown name(s) {sorted(extra)} (known: {list(names)})")
        for name, idx in (*self.axes.items(), *self.buttons.items(), ("enable_button", self.enable_button),
                          *((f"trigger_axes[{k}]", i) for k, i in enumerate(self.trigger_axes))):
            if int(idx) != idx or idx < -1:
                raise ValueError(f"teleop {name}: an index >= 0 or -1 (unused), got {idx!r}")
        self.axes = {c: int(i) for c, i in self.axes.items()}
        self.buttons = {a: int(i) for a, i in self.buttons.items()}
        self.trigger_axes = tuple(int(i) for i in self.trigger_axes if int(i) >= 0)
        self.enable_button = int(self.enable_button)
        if self.require_enable_button and self.enable_button < 0:
            raise ValueError("teleop: require_enable_button needs an enable_button index")
        for c, v in self.scales.items():
            if not (math.isfinite(v) and v != 0.0):
                raise ValueError(f"teleop scales.{c}: finite and non-zero [{COMMAND_UNITS[c]}], got {v!r}")
        used = [i for i in self.axes.values() if i >= 0]
        if len(used) != len(set(used)):
            raise ValueError(f"teleop axes: each command needs an axis of its own (the controller applies them all "
                             f"in IDLE), got {self.axes}")
        pressed = [i for i in (*self.buttons.values(), self.enable_button) if i >= 0]
        if len(pressed) != len(set(pressed)):
            raise ValueError(f"teleop: a button index is used twice: buttons {self.buttons}, enable_button "
                             f"{self.enable_button}")
        if not (0.0 <= self.deadzone < 1.0):
            raise ValueError(f"teleop deadzone must be in [0, 1), got {self.deadzone!r}")
        if not (math.isfinite(self.timeout) and self.timeout > 0):
            raise ValueError(f"teleop timeout must be finite and > 0 [s], got {self.timeout!r}")

    @property
    def n_axes(self) -> int:
        """The fewest axes a Joy message must carry for this map."""
        return max([i for i in self.axes.values() if i >= 0] + list(self.trigger_axes), default=-1) + 1

    @property
    def n_buttons(self) -> int:
        """The fewest buttons a Joy message must carry for this map."""
        return max([i for i in self.buttons.values() if i >= 0] + [self.enable_button], default=-1) + 1

    @classmethod
    def from_dict(cls, d: dict, source: str = "teleop") -> "TeleopParams":
        """From a mapping of this class's fields (a teleop YAML's ``teleop`` section); unknown keys raise."""
        extra = set(d) - set(cls.__dataclass_fields__)
        if extra:
            raise ValueError(f"{source}: unknown keys {sorted(extra)}")
        kw = dict(d)
        if "trigger_axes" in kw:
            kw["trigger_axes"] = tuple(kw["trigger_axes"] or ())
        for k in ("deadzone", "timeout"):
            if k in kw:
                kw[k] = float(kw[k])
        if "scales" in kw:
            kw["scales"] = {c: float(v) for c, v in kw["scales"].items()}
        return cls(**kw)

    @classmethod
    def from_yaml(cls, path) -> "TeleopParams":
        """From a teleop YAML (keys under ``teleop``: config/teleop.yaml and the per-device teleop_*.yaml)."""
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        return cls.from_dict(data.get("teleop", data), source=str(path))


def deadzone(x, d):
    """Deadzone with rescale: 0 for |x| <= d, else sign(x) (|x| - d) / (1 - d)."""
    ax = abs(x)
    return 0.0 if ax <= d else math.copysign((ax - d) / (1.0 - d), x)


@dataclass
class TeleopOutput:
    """command: OperatorCommand; mode_request: Mode or None (pressed this message); auto_orient_toggle; estop:
    the e-stop button was pressed (publish estop true)."""

    command: OperatorCommand
    mode_request: Mode | None = None
    auto_orient_toggle: bool = False
    estop: bool = False


class TeleopMapper:
    """Stateful map: remembers the previous buttons (edges) and the latest message time."""

    def __init__(self, params: TeleopParams | None = None):
        self.params = params or TeleopParams()
        self._buttons = [0] * self.params.n_buttons
        self._last = OperatorCommand()

    def _axis(self, ax, command: str) -> float:
        p = self.params
        i = p.axes[command]
        if i < 0:
            return 0.0
        v = ax[i]
        if i in p.trigger_axes:
            v = 0.5 * (1.0 - v)          # released +1 -> 0, pressed -1 -> 1
        return p.scales[command] * deadzone(v, p.deadzone)

    def update(self, t, axes, buttons):
        """One Joy message at time t [s] -> TeleopOutput.  ValueError on bad axes/buttons."""
        p = self.params
        if not math.isfinite(t):
            raise ValueError("teleop: non-finite time")
        if len(axes) < p.n_axes:
            raise ValueError(f"teleop: need at least {p.n_axes} axes for this map, got {len(axes)}")
        if len(buttons) < p.n_buttons:
            raise ValueError(f"teleop: need at least {p.n_buttons} buttons for this map, got {len(buttons)}")
        ax = [float(a) for a in axes[:p.n_axes]]
        for i, a in enumerate(ax):
            if not math.isfinite(a) or a < -1.0 or a > 1.0:
                raise ValueError(f"teleop: axes[{i}] = {a!r} outside [-1, 1] or non-finite")
        b = [1 if int(x) else 0 for x in buttons[:p.n_buttons]]
        enabled = bool(b[p.enable_button]) if p.require_enable_button else True
        k = 1.0 if enabled else 0.0
        cmd = OperatorCommand(
            enabled=enabled,
            angle_rate=k * self._axis(ax, "angle"),
            feed_rate=k * self._axis(ax, "feed"),
            stent_rate=k * self._axis(ax, "stent"),
            stage_velocity=k * np.array([self._axis(ax, c) for c in ("stage_x", "stage_y", "stage_z")]),
            stamp=float(t),
        )

        def pressed(action):
            i = p.buttons[action]
            return i >= 0 and b[i] and not self._buttons[i]

        request = None
        for action, mode in _MODE_ACTIONS:
            if pressed(action):
                request = mode          # a later button in the list wins if several are pressed at once
        out = TeleopOutput(cmd, request, bool(pressed("auto_orient")), bool(pressed("estop")))
        self._buttons = b
        self._last = cmd
        return out

    def command(self, t):
        """The command to publish at time t [s]: the latest one, or zero motion if silent >= timeout."""
        last = self._last
        if t - last.stamp >= self.params.timeout:
            return OperatorCommand(stamp=float(t))
        return last
