"""Scripted joystick: a YAML program of sensor_msgs/Joy axes and buttons over time, and a pure player.

Pure module (no rclpy, no clock): a node calls ``sample(t)`` with its own elapsed time [s] and publishes the result
as sensor_msgs/Joy; or it lets a ``WatchfulPlayer`` keep the script's time, which waits while the controller
holds and recovers from a FAULT as an operator would.  Not from the seeds; it replays the operator's part of seed 000
Fig. 5 / Sec. 6.2.

YAML format::

    axes_count: 6            # optional, default 6 (len(AXIS_NAMES))
    buttons_count: 5         # optional, default 5 (len(BUTTON_NAMES))
    segments:
      - name: approach       # optional label
        duration: 2.0        # [s], > 0
        axes: {stage_z: -0.5}          # mapping name-or-index -> value in [-1, 1], or a full list; missing = 0
        axes_end: {stage_z: 0.0}       # optional: linear ramp from `axes` (at the start) to `axes_end` (at the end)
        buttons: [deadman]             # buttons HELD during the segment (names or indices); others released
        until: stent_at_target         # optional, for a WatchfulPlayer that is told the condition (CONDITIONS):
                                       # the segment ends when it holds, and is held at its last sample until then
        operator:                      # optional: the operator's own input, given once as the segment begins
          vessel_line_px: [[u0, v0], [u1, v1]]   # a line drawn along the vessel on the microscope view [px],
                                                 # from where the wire enters towards where it is to advance

Segment k covers the half-open interval [t_k, t_k + duration_k): at a boundary the next segment's values apply.
Before t = 0 is an error; from ``duration`` on, everything is released (axes 0, buttons 0: deadman off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ctr_common.contract import Mode
from ctr_common.validate import load_yaml

# What a watching operator can judge from the microscope image (WatchfulPlayer's ``conditions``):
#   stent_at_target: the stent's proximal end has reached the scene's target depth in the vessel
#   wire_out_of_vessel: the guide wire's tip is back out of the hole the poke punctured, by a visible margin
#   wire_in_vessel: the poke has punctured the wall and the tip is through the hole
# (ctr_sim.world.Scene.operator_conditions judges them on the world's truth, as the operator on the image)
CONDITIONS = ("stent_at_target", "wire_out_of_vessel", "wire_in_vessel")

# What the operator gives besides the joystick (a segment's ``operator``), as on the console:
#   vessel_line_px: a line drawn along the vessel on the microscope view, two (u, v) points [px]; the joystick node
#   (and the harness) turn it into x_T in frame O through the camera calibration
#   (ctr_vision.segment.Calibration.direction_of_line) and send it with SetMode's vessel_direction
OPERATOR_INPUTS = ("vessel_line_px",)

# The teleop button/axis map (docs/architecture.md OperatorCommand; the teleop node implements it).
AXIS_NAMES = ("stage_x", "stage_y", "stage_z", "wire_angle", "wire_feed", "stent_pusher")
BUTTON_NAMES = ("deadman", "mode_idle", "mode_orient", "mode_advance", "auto_orient")


@dataclass(frozen=True)
class Segment:
    name: str
    duration: float  # [s]
    axes_start: tuple[float, ...]
    axes_end: tuple[float, ...]
    buttons: tuple[int, ...]  # 0/1 per button
    until: str | None = None  # a name of CONDITIONS (WatchfulPlayer) or None
    vessel_line_px: tuple | None = None  # ((u0, v0), (u1, v1)) [px]: the operator's line along the vessel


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


def _operator(value: Any, where: str) -> tuple | None:
    """A segment's ``operator`` mapping -> its vessel line ((u0, v0), (u1, v1)) [px], or None without one."""
    if value is None:
        return None
    if not isinstance(value, dict) or set(value) - set(OPERATOR_INPUTS) or not value:
        raise ValueError(f"{where}: expected a mapping of {list(OPERATOR_INPUTS)}, got {value!r}")
    line = value["vessel_line_px"]
    try:
        pts = np.asarray(line, dtype=float)
    except (TypeError, ValueError):
        pts = None
    if pts is None or pts.shape != (2, 2) or not np.all(np.isfinite(pts)):
        raise ValueError(f"{where}.vessel_line_px: expected two finite pixel points [[u0, v0], [u1, v1]], got {line!r}")
    return tuple(tuple(float(x) for x in p) for p in pts)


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
            unknown = set(seg) - {"name", "duration", "axes", "axes_end", "buttons", "until", "operator"}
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
            until = seg.get("until")
            if until is not None and until not in CONDITIONS:
                raise ValueError(f"{where}.until: unknown condition {until!r} (known: {list(CONDITIONS)})")
            line = _operator(seg.get("operator"), f"{where}.operator")
            segments.append(Segment(name, float(duration), start, end, tuple(buttons), until, line))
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

    def operator_inputs(self) -> "OperatorInputs":
        """A fresh tracker of this script's operator inputs (OperatorInputs)."""
        return OperatorInputs(self)

    def segment_end(self, k: int) -> float:
        """End time [s] of segment k (its half-open interval's upper bound)."""
        return float(self._starts[k + 1])

    def sample(self, t: float) -> tuple[list[float], list[int]]:
        """Joy axes (floats in [-1, 1]) and buttons (0/1) at time t [s] since the start of the program."""
        k = self.segment_at(t)
        if k is None:
            return [0.0] * self.axes_count, [0] * self.buttons_count
        seg = self.segments[k]
        frac = (t - self._starts[k]) / seg.duration
        axes = [a + (b - a) * frac for a, b in zip(seg.axes_start, seg.axes_end)]
        return axes, list(seg.buttons)


class OperatorInputs:
    """The operator inputs of a script (segments' ``operator``), each given once as the script's clock enters its
    segment: ``due(t)`` -> list of (segment name, vessel line ((u0, v0), (u1, v1)) [px]) of the segment active at
    script time t [s], when not given yet.  A clock that stops in the segment gives it once; one that goes back (a
    looping script) gives the inputs again; one that jumps past a segment (a give-up) never gives its input.  The
    joystick node and the harness (ctr_sim.closed_loop) both ask it with the script time their player keeps."""

    def __init__(self, script: JoystickScript):
        self.script = script
        self._given: set[int] = set()
        self._last_t = -math.inf

    def due(self, t: float) -> list[tuple[str, tuple]]:
        if t < self._last_t:
            self._given.clear()
        self._last_t = t
        k = self.script.segment_at(t) if 0.0 <= t < self.script.duration else None
        if k is None or k in self._given or self.script.segments[k].vessel_line_px is None:
            return []
        self._given.add(k)
        seg = self.script.segments[k]
        return [(seg.name, seg.vessel_line_px)]


# controller modes as ctr_msgs/ControllerState numbers them (this module does not import the messages)
_MODE_BUTTONS = {"mode_idle": Mode.IDLE, "mode_orient": Mode.ORIENT, "mode_advance": Mode.ADVANCE}


class WatchfulPlayer:
    """Plays a JoystickScript as an operator who watches the controller's state (not from the seeds).

    ``step(dt, mode, fault_text)`` -> (axes, buttons, script time [s]): dt [s] since the previous call; mode and
    fault_text the latest ctr_msgs/ControllerState's ``mode`` and ``fault`` (None: no state known).

    - While the controller holds the motion for a reason in ``hold_reasons`` (prefixes of the ``fault`` text's
      '; '-separated reasons, e.g. "force sensing lost"), the script's clock stops: the operator keeps the
      stick where it was and waits (the controller gives zero motion meanwhile); in a FAULT too.  A time-based
      script would run on, and a poke held for seconds would end before it punctured.
    - With ``recover`` true, after a FAULT it resets: deadman + mode_idle for ``press_s``, waits (deadman held)
      until the controller reports IDLE, then presses again the buttons the script had last used to set its
      mode (the last mode button before the current segment, and auto_orient when the script had pressed it
      in that mode, since leaving ORIENT clears it), each for ``press_s`` with a release in between, and plays
      on from where the script stood.  Without IDLE ``retry_s`` after a reset press, it presses it again.
      With ``confirm_modes`` too, the clock then stays stopped until the controller shows that mode again, and
      the re-entry presses are played again every ``retry_s`` (a re-entry refused, say for an observation made
      stale by the same stall that faulted the loop, would otherwise leave the rest of the segment - the turn
      in mode I - played in IDLE, where it moves nothing).
    - With ``confirm_modes`` true, at the end of a segment that pressed a mode button the clock stops until the
      controller reports that mode: a request it refused (ADVANCE before the wire is parallel to x_T, say) is
      pressed again every ``retry_s`` (a release, then the button, each for ``press_s``), as an operator who
      watches the mode display would; a time-based script would play the feed in the wrong mode.
    - A segment with ``until`` (a name of CONDITIONS) ends as soon as the caller reports that condition true,
      and the clock stops at its end until then (the stick held where the segment left it): "push the stent
      until it sits at its target", as an operator who watches it would.  Without a report (``conditions``
      None, or the name missing) the segment plays as written.
    - The clock never stops for more than ``max_pause_s`` in all.  When the budget is spent and the operator
      would stop again, with ``give_up`` (default) it gives up the procedure: the stick and every button, the
      deadman too, released from then on (the controller gives zero motion), the script's clock at its end, and
      ``gave_up`` says why ("max_pause_s spent: <the hold, FAULT, refused mode or unmet condition>").  A
      surgeon who cannot go on stops; playing the rest blind would raise the stage with the wire still in the
      vessel, loaded by its walls.  Without ``give_up`` the script then plays on as written.
    - With ``loop`` true the script starts again at its end (script time modulo its duration); otherwise the
      script time runs past the duration and the sample is all released.
    ``paused_s`` is the time it stopped so far; ``recoveries`` the FAULT resets done.  With ``loop`` a give-up ends
    the round: the script starts again from its beginning with the budget refilled (``give_ups`` counts them).
    """

    def __init__(self, script: JoystickScript, hold_reasons: Sequence[str] = (), recover: bool = False,
                 press_s: float = 0.2, max_pause_s: float = 60.0, retry_s: float = 1.0, loop: bool = False,
                 confirm_modes: bool = False, give_up: bool = True):
        if not (math.isfinite(press_s) and press_s > 0.0):
            raise ValueError(f"press_s must be finite and > 0 s, got {press_s!r}")
        if not (math.isfinite(retry_s) and retry_s > 0.0):
            raise ValueError(f"retry_s must be finite and > 0 s, got {retry_s!r}")
        if not (math.isfinite(max_pause_s) and max_pause_s >= 0.0):
            raise ValueError(f"max_pause_s must be finite and >= 0 s, got {max_pause_s!r}")
        self.script = script
        self.hold_reasons = tuple(str(r) for r in hold_reasons if str(r))
        self.recover = bool(recover)
        self.press_s = float(press_s)
        self.max_pause_s = float(max_pause_s)
        self.retry_s = float(retry_s)
        self.loop = bool(loop)
        self.confirm_modes = bool(confirm_modes)
        self.give_up = bool(give_up)
        self.t = 0.0
        self.paused_s = 0.0
        self.recoveries = 0
        self.gave_up = ""   # why the operator gave the procedure up (the latest time, with loop); "" = it did not
        self.give_ups = 0
        self._presses: list[tuple[tuple[int, ...], float]] = []  # (buttons, seconds left) to play before the script
        self._waiting_idle = False
        self._waited = 0.0          # [s] waited for IDLE since the last reset press
        self._confirm_wait = 0.0    # [s] waited for a requested mode since the last press
        self._reentry: tuple[int, list] | None = None   # (mode awaited, its presses) after a FAULT reset
        # per segment, the buttons it presses (the teleop acts on presses, not on buttons held across segments)
        # and the mode button among them (None: none; of two, the teleop obeys the later)
        self._edges: list[set[str]] = []
        before: set[str] = set()
        for seg in script.segments:
            on = {BUTTON_NAMES[i] for i, v in enumerate(seg.buttons) if v and i < len(BUTTON_NAMES)}
            self._edges.append(on - before)
            before = on
        self._requests = [max(e & set(_MODE_BUTTONS), key=_MODE_BUTTONS.get) if e & set(_MODE_BUTTONS) else None
                          for e in self._edges]

    @classmethod
    def from_settings(cls, script: JoystickScript, watch_controller: bool, hold_reasons: Sequence[str] = (),
                      recover_from_fault: bool = False, confirm_modes: bool = False, max_pause_s: float = 60.0,
                      loop: bool = False, give_up: bool = True) -> "WatchfulPlayer":
        """The player of the joystick node's parameters (joystick_node.yaml, suite.yaml ``ctr_joystick``): without
        ``watch_controller`` it sees no controller state, so it neither holds, recovers nor confirms."""
        watch = bool(watch_controller)
        return cls(script, hold_reasons if watch else (), recover=watch and bool(recover_from_fault),
                   max_pause_s=float(max_pause_s), loop=bool(loop), confirm_modes=watch and bool(confirm_modes),
                   give_up=bool(give_up))

    def held(self, mode, fault_text: str) -> bool:
        """Whether the controller holds: a FAULT (nothing moves; the clock waits for the reset), or a reason of
        ``hold_reasons`` in its fault text."""
        if mode is None:
            return False
        if mode == Mode.FAULT:
            return True
        reasons = [r.strip() for r in (fault_text or "").split(";")]
        return any(r.startswith(h) for r in reasons for h in self.hold_reasons)

    def _button_vector(self, *names) -> tuple[int, ...]:
        b = [0] * self.script.buttons_count
        for name in ("deadman", *names):
            b[BUTTON_NAMES.index(name)] = 1
        return tuple(b)

    def _reentry_presses(self) -> tuple[int | None, list[tuple[int, ...]]]:
        """The mode the script had set by time self.t (MODE_* value; None: none or IDLE) and the presses that put
        the controller back into it."""
        k = self.script.segment_at(min(self.t, self.script.duration - 1e-9))
        mode_press, auto = None, False
        for edges, request in zip(self._edges[:k + 1], self._requests[:k + 1]):
            if request is not None:
                mode_press, auto = request, False
            if "auto_orient" in edges and mode_press == "mode_orient":
                auto = not auto         # a toggle (ctr_control.teleop)
        presses = []
        if mode_press is not None and mode_press != "mode_idle":
            presses.append(self._button_vector(mode_press))
            if auto:
                presses.append(self._button_vector("auto_orient"))
            return _MODE_BUTTONS[mode_press], presses
        return None, presses

    def _unconfirmed(self, dt: float, mode) -> str | None:
        """With confirm_modes: the mode button whose request the controller has not yet confirmed when the clock
        would now leave the segment that pressed it (None: nothing to wait for, or no controller state known)."""
        if not self.confirm_modes or mode is None or not self.t < self.script.duration:
            return None
        k = self.script.segment_at(self.t)
        if self.t + dt < self.script.segment_end(k) or self._requests[k] is None:
            return None
        return self._requests[k] if mode != _MODE_BUTTONS[self._requests[k]] else None

    def step(self, dt: float, mode=None, fault_text: str = "",
             conditions: Mapping[str, bool] | None = None) -> tuple[list[float], list[int], float]:
        """One tick: (axes, buttons, script time [s]) after dt [s] (the class docstring): a FAULT reset or mode
        re-entry in progress first (_recovering), else the script played, held or paused (_play)."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"dt must be finite and >= 0 s, got {dt!r}")
        out = self._recovering(dt, mode)
        if out is not None:
            return out
        return self._play(dt, mode, fault_text, conditions)

    def _recovering(self, dt: float, mode) -> tuple[list[float], list[int], float] | None:
        """With ``recover``, the FAULT reset: its presses (then a release), the wait for IDLE (the reset pressed
        again every ``retry_s``), the re-entry presses and, with ``confirm_modes``, the wait for the controller to
        show the mode again (the clock stopped, the re-entry pressed again every ``retry_s``; past the budget,
        give up or play on).  None when none of it is in progress."""
        zeros = [0.0] * self.script.axes_count
        if self.recover and mode == Mode.FAULT and not self._presses and not self._waiting_idle \
                and self.t < self.script.duration:
            self.recoveries += 1
            self._presses = [(self._button_vector("mode_idle"), self.press_s)]
            self._waiting_idle, self._waited = True, 0.0
        if self._presses:                       # a reset or re-entry press in progress (then a release)
            buttons, left = self._presses[0]
            self._presses[0] = (buttons, left - dt)
            if self._presses[0][1] <= 0.0:
                self._presses.pop(0)
            return zeros, list(buttons), self.t
        if self._waiting_idle:
            if mode == Mode.IDLE:
                self._waiting_idle = False
                target, buttons = self._reentry_presses()
                presses = []
                for b in buttons:
                    presses += [(b, self.press_s), (self._button_vector(), self.press_s)]
                self._presses = list(presses)
                if self.confirm_modes and target is not None:
                    self._reentry, self._confirm_wait = (target, presses), 0.0
            else:
                self._waited += dt
                if self._waited >= self.retry_s:   # still no IDLE: the reset was refused or lost; press it again
                    self._waited = 0.0
                    self._presses = [(self._button_vector("mode_idle"), self.press_s)]
            return zeros, list(self._button_vector()), self.t
        if self._reentry is not None:
            target, presses = self._reentry
            if mode is None or mode == target or mode == Mode.FAULT:
                self._reentry = None      # back in the mode (a new FAULT: the next reset takes over)
            elif not self._budget_left():
                if self.give_up:
                    name = next((b for b, m in _MODE_BUTTONS.items() if m == target), str(target))
                    return self._stop_procedure(f"the controller did not re-enter {name} after a FAULT reset")
                self._reentry = None      # the budget is spent: play on as written
            else:                         # refused: wait with the clock stopped, press the re-entry again
                self.paused_s += dt
                self._confirm_wait += dt
                if self._confirm_wait >= self.retry_s:
                    self._confirm_wait = 0.0
                    self._presses = list(presses)
                return zeros, list(self._button_vector()), self.t
        return None

    def _play(self, dt: float, mode, fault_text: str,
              conditions: Mapping[str, bool] | None) -> tuple[list[float], list[int], float]:
        """The script's sample at its clock, advanced by dt unless the operator waits: held (a hold reason or a
        FAULT), a segment's ``until`` condition not yet met (the stick kept at the segment's end), a mode not
        yet confirmed (pressed again every ``retry_s``); past the ``max_pause_s`` budget, give up or play on."""
        unconfirmed = self._unconfirmed(dt, mode)
        k = self.script.segment_at(self.t) if self.t < self.script.duration else None
        until = self.script.segments[k].until if k is not None else None
        met = None if until is None or conditions is None or until not in conditions else bool(conditions[until])
        if met and unconfirmed is None:
            self.t = self.script.segment_end(k)    # done: on to the next segment
        held = self.held(mode, fault_text) and self.t < self.script.duration
        unmet = met is False and self.t + dt >= self.script.segment_end(k)
        if (held or unmet or unconfirmed is not None) and not self._budget_left():
            if self.give_up:
                if held:
                    why = f"held ({'FAULT: ' if mode == Mode.FAULT else ''}{fault_text or 'no reason given'})"
                elif unmet:
                    why = f"'{until}' not reached in segment '{self.script.segments[k].name}'"
                else:
                    why = f"{unconfirmed} not confirmed by the controller"
                return self._stop_procedure(why)
            held, unmet, unconfirmed = False, False, None   # the budget is spent: play on as written
        if held:
            self.paused_s += dt
        elif unmet:
            # not there yet: play to the segment's end, then keep the stick there with the clock stopped
            end = max(self.t, math.nextafter(self.script.segment_end(k), -math.inf))
            self.paused_s += dt - (end - self.t)
            self.t = end
        elif unconfirmed is not None:
            self.paused_s += dt
            self._confirm_wait += dt
            if self._confirm_wait >= self.retry_s:   # refused (or lost): release, then press the mode button again
                self._confirm_wait = 0.0
                self._presses = [(self._button_vector(), self.press_s),
                                 (self._button_vector(unconfirmed), self.press_s)]
        else:
            self._confirm_wait = 0.0
            self.t += dt
            if self.loop and self.t >= self.script.duration:
                self.t = math.fmod(self.t, self.script.duration)
        axes, buttons = self.script.sample(self.t)
        return axes, buttons, self.t

    def _budget_left(self) -> bool:
        return self.paused_s < self.max_pause_s

    def _stop_procedure(self, why: str) -> tuple[list[float], list[int], float]:
        """Give the procedure up (class doc, ``give_up``): everything released, the clock at the script's end (with
        loop: at its start, the budget refilled)."""
        self.gave_up = f"max_pause_s ({self.max_pause_s:g} s) spent: {why}"
        self.give_ups += 1
        self._presses, self._waiting_idle, self._reentry = [], False, None
        if self.loop:
            self.t, self.paused_s = 0.0, 0.0
        else:
            self.t = self.script.duration
        return [0.0] * self.script.axes_count, [0] * self.script.buttons_count, self.t
