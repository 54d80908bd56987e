"""Joystick mapping (sensor_msgs/Joy-like -> ctr_msgs/OperatorCommand-like), pure Python, no rclpy.

Seed 000 Sec. 6.1: the surgeon used a 3-DoF analogue joystick in velocity control.  Our map:

    axes[0..2]  stage x / y / z jog  [-1, 1] -> stage_velocity [m/s] (frame W; used in IDLE only)
    axes[3]     wire angle rate      -> angle_rate [rad/s] (mode I)
    axes[4]     wire feed            -> feed_rate [m/s]    (mode II)
    axes[5]     stent pusher         -> stent_rate [m/s]
    buttons[0]  deadman (held = enabled; index ``deadman_button``); buttons[1] IDLE, [2] ORIENT, [3] ADVANCE,
                [4] auto-orient toggle, edge-triggered (a request on the press, not while held).

Each axis has a deadzone d (fraction of full scale): out = sign(x) (|x| - d) / (1 - d) for |x| > d, else 0,
then times its scale.  Axes outside [-1, 1] or non-finite, or too few axes / buttons, raise ValueError and
leave the state unchanged.  ``command(t)`` is zero (enabled False) once the joystick has been silent for
``timeout`` [s] or more.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from .modes import Mode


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


@dataclass
class TeleopParams:
    """Scales (value at full deflection) and deadzones (fraction of full deflection, in [0, 1))."""

    stage_scale: float = 0.5e-3        # [m/s]
    angle_scale: float = 0.1           # [rad/s]
    feed_scale: float = 0.5e-3         # [m/s]
    stent_scale: float = 0.5e-3        # [m/s]
    deadzone: float = 0.05             # [-]
    timeout: float = 0.1               # [s]
    deadman_button: int = 0            # index of the deadman button in Joy.buttons

    def __post_init__(self):
        for name in ("stage_scale", "angle_scale", "feed_scale", "stent_scale", "timeout"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"TeleopParams.{name} must be finite and > 0, got {v!r}")
        if not (0.0 <= self.deadzone < 1.0):
            raise ValueError(f"TeleopParams.deadzone must be in [0, 1), got {self.deadzone!r}")
        if int(self.deadman_button) != self.deadman_button or not 0 <= self.deadman_button < N_BUTTONS:
            raise ValueError(f"TeleopParams.deadman_button must be an index in [0, {N_BUTTONS}), "
                             f"got {self.deadman_button!r}")
        self.deadman_button = int(self.deadman_button)

    @classmethod
    def from_yaml(cls, path):
        """From teleop.yaml (keys under ``teleop``); unknown keys raise ValueError."""
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        d = data.get("teleop", data)
        known = set(cls.__dataclass_fields__)
        extra = set(d) - known
        if extra:
            raise ValueError(f"teleop.yaml: unknown keys {sorted(extra)}")
        return cls(**{k: (int(v) if k == "deadman_button" else float(v)) for k, v in d.items()})


N_AXES = 6
N_BUTTONS = 5
_MODE_BUTTONS = ((1, Mode.IDLE), (2, Mode.ORIENT), (3, Mode.ADVANCE))


def deadzone(x, d):
    """Deadzone with rescale: 0 for |x| <= d, else sign(x) (|x| - d) / (1 - d)."""
    ax = abs(x)
    return 0.0 if ax <= d else math.copysign((ax - d) / (1.0 - d), x)


@dataclass
class TeleopOutput:
    """command: OperatorCommand; mode_request: Mode or None (pressed this message); auto_orient_toggle."""

    command: OperatorCommand
    mode_request: Mode | None = None
    auto_orient_toggle: bool = False


class TeleopMapper:
    """Stateful map: remembers the previous buttons (edges) and the latest message time."""

    def __init__(self, params: TeleopParams | None = None):
        self.params = params or TeleopParams()
        self._buttons = [0] * N_BUTTONS
        self._last = OperatorCommand()

    def update(self, t, axes, buttons):
        """One Joy message at time t [s] -> TeleopOutput.  ValueError on bad axes/buttons."""
        if not math.isfinite(t):
            raise ValueError("teleop: non-finite time")
        if len(axes) < N_AXES:
            raise ValueError(f"teleop: need at least {N_AXES} axes, got {len(axes)}")
        if len(buttons) < N_BUTTONS:
            raise ValueError(f"teleop: need at least {N_BUTTONS} buttons, got {len(buttons)}")
        ax = [float(a) for a in axes[:N_AXES]]
        for i, a in enumerate(ax):
            if not math.isfinite(a) or a < -1.0 or a > 1.0:
                raise ValueError(f"teleop: axes[{i}] = {a!r} outside [-1, 1] or non-finite")
        b = [1 if int(x) else 0 for x in buttons[:N_BUTTONS]]
        p = self.params
        d = [deadzone(a, p.deadzone) for a in ax]
        enabled = bool(b[p.deadman_button])
        k = 1.0 if enabled else 0.0
        cmd = OperatorCommand(
            enabled=enabled,
            angle_rate=k * p.angle_scale * d[3],
            feed_rate=k * p.feed_scale * d[4],
            stent_rate=k * p.stent_scale * d[5],
            stage_velocity=k * p.stage_scale * np.array(d[:3]),
            stamp=float(t),
        )
        request = None
        for i, mode in _MODE_BUTTONS:
            if b[i] and not self._buttons[i]:
                request = mode          # a later button in the list wins if several are pressed at once
        toggle = bool(b[4] and not self._buttons[4])
        self._buttons = b
        self._last = cmd
        return TeleopOutput(cmd, request, toggle)

    def command(self, t):
        """The command to publish at time t [s]: the latest one, or zero motion if silent >= timeout."""
        last = self._last
        if t - last.stamp >= self.params.timeout:
            return OperatorCommand(stamp=float(t))
        return last
