"""Scripted joystick: a YAML program of sensor_msgs/Joy axes and buttons over time, and a pure player.

Pure module (no rclpy, no clock): a node calls ``sample(t)`` with its own elapsed time [s] and publishes the result
as sensor_msgs/Joy.  Not from the seeds; it replays the operator's part of seed 000 Fig. 5 / Sec. 6.2.

YAML format::

    axes_count: 6            # optional, default 6 (len(AXIS_NAMES))
    buttons_count: 5         # optional, default 5 (len(BUTTON_NAMES))
    segments:
      - name: approach       # optional label
        duration: 2.0        # [s], > 0
        axes: {stage_z: -0.5}          # mapping name-or-index -> value in [-1, 1], or a full list; missing = 0
        axes_end: {stage_z: 0.0}       # optional: linear ramp from `axes` (at the start) to `axes_end` (at the end)
        buttons: [deadman]             # buttons HELD during the segment (names or indices); others released

Segment k covers the half-open interval [t_k, t_k + duration_k): at a boundary the next segment's values apply.
Before t = 0 is an error; from ``duration`` on, everything is released (axes 0, buttons 0: deadman off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ctr_common.validate import load_yaml

# The teleop button/axis map (DESIGN.md OperatorCommand; the teleop node implements it).
AXIS_NAMES = ("stage_x", "stage_y", "stage_z", "wire_angle", "wire_feed", "stent_pusher")
BUTTON_NAMES = ("deadman", "mode_idle", "mode_orient", "mode_advance", "auto_orient")


@dataclass(frozen=True)
class Segment:
    name: str
    duration: float  # [s]
    axes_start: tuple[float, ...]
    axes_end: tuple[float, ...]
    buttons: tuple[int, ...]  # 0/1 per button


def _index(key: Any, names: Sequence[str], count: int, where: str) -> int:
    if isinstance(key, str) and key in names:
        idx = names.index(key)
    elif isinstance(key, int) and not isinstance(key, bool):
        idx = key
    else:
        raise ValueError(f"{where}: unknown name {key!r} (known: {list(names)} or an index)")
    if not 0 <= idx < count:
        raise ValueError(f"{where}: index {idx} outside [0, {count - 1}]")
    return idx


def _axes(value: Any, count: int, where: str) -> tuple[float, ...]:
    out = [0.0] * count
    if value is None:
        return tuple(out)
    if isinstance(value, dict):
        items = [(_index(k, AXIS_NAMES, count, where), v) for k, v in value.items()]
    elif isinstance(value, list):
        if len(value) != count:
            raise ValueError(f"{where}: a list needs {count} values, got {len(value)}")
        items = list(enumerate(value))
    else:
        raise ValueError(f"{where}: expected a mapping or a list, got {type(value).__name__}")
    for i, v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"{where}[{i}]: axis value must be a finite number, got {v!r}")
        if not -1.0 <= v <= 1.0:
            raise ValueError(f"{where}[{i}]: axis value {v} outside [-1, 1]")
        out[i] = float(v)
    return tuple(out)


class JoystickScript:
    """A validated program of segments; ``sample(t)`` -> (axes list[float], buttons list[int]); ``duration`` [s]."""

    def __init__(self, segments: Sequence[Segment], axes_count: int = len(AXIS_NAMES),
                 buttons_count: int = len(BUTTON_NAMES)) -> None:
        if not segments:
            raise ValueError("segments: at least one segment is required")
        self.segments = list(segments)
        self.axes_count = axes_count
        self.buttons_count = buttons_count
        self._starts = np.concatenate([[0.0], np.cumsum([s.duration for s in self.segments])])
        self.duration = float(self._starts[-1])

    @classmethod
    def from_dict(cls, doc: Any, source: str = "script") -> "JoystickScript":
        if not isinstance(doc, dict):
            raise ValueError(f"{source}: top level must be a mapping with 'segments'")
        unknown = set(doc) - {"axes_count", "buttons_count", "segments"}
        if unknown:
            raise ValueError(f"{source}: unknown keys {sorted(unknown)}")
        counts = []
        for key, default in (("axes_count", len(AXIS_NAMES)), ("buttons_count", len(BUTTON_NAMES))):
            n = doc.get(key, default)
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ValueError(f"{source}: {key} must be a positive integer, got {n!r}")
            counts.append(n)
        n_axes, n_buttons = counts
        raw = doc.get("segments")
        if not isinstance(raw, list) or not raw:
            raise ValueError(f"{source}: 'segments' must be a non-empty list")
        segments = []
        for k, seg in enumerate(raw):
            where = f"{source}: segments[{k}]"
            if not isinstance(seg, dict):
                raise ValueError(f"{where}: must be a mapping")
            unknown = set(seg) - {"name", "duration", "axes", "axes_end", "buttons"}
            if unknown:
                raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
            name = str(seg.get("name", f"segment_{k}"))
            where = f"{source}: segments[{k}] ({name})"
            duration = seg.get("duration")
            if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration):
                raise ValueError(f"{where}: duration must be a finite number of seconds, got {duration!r}")
            if duration <= 0.0:
                raise ValueError(f"{where}: duration must be > 0 s, got {duration}")
            start = _axes(seg.get("axes"), n_axes, f"{where}.axes")
            end = _axes(seg["axes_end"], n_axes, f"{where}.axes_end") if "axes_end" in seg else start
            held = seg.get("buttons", []) or []
            if not isinstance(held, list):
                raise ValueError(f"{where}.buttons: expected a list of held buttons, got {held!r}")
            buttons = [0] * n_buttons
            for b in held:
                buttons[_index(b, BUTTON_NAMES, n_buttons, f"{where}.buttons")] = 1
            segments.append(Segment(name, float(duration), start, end, tuple(buttons)))
        return cls(segments, n_axes, n_buttons)

    @classmethod
    def from_yaml(cls, path: str) -> "JoystickScript":
        """Load and validate a YAML program; ValueError (naming file, segment and field) on any defect."""
        return cls.from_dict(load_yaml(path), source=str(path))

    def segment_at(self, t: float) -> int | None:
        """Index of the segment active at time t [s] (None from ``duration`` on)."""
        if not isinstance(t, (int, float)) or not math.isfinite(t):
            raise ValueError(f"t must be a finite time in seconds, got {t!r}")
        if t < 0.0:
            raise ValueError(f"t must be >= 0 s, got {t}")
        if t >= self.duration:
            return None
        return int(np.searchsorted(self._starts, t, side="right") - 1)

    def sample(self, t: float) -> tuple[list[float], list[int]]:
        """Joy axes (floats in [-1, 1]) and buttons (0/1) at time t [s] since the start of the program."""
        k = self.segment_at(t)
        if k is None:
            return [0.0] * self.axes_count, [0] * self.buttons_count
        seg = self.segments[k]
        frac = (t - self._starts[k]) / seg.duration
        axes = [a + (b - a) * frac for a, b in zip(seg.axes_start, seg.axes_end)]
        return axes, list(seg.buttons)
