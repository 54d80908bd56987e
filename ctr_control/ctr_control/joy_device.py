"""A real joystick or gamepad as sensor_msgs/Joy content (pure: no rclpy; the node is ctr_control.joy_node).

The device side of the surgeon's teleoperation (seed 000 Sec. 6: joysticks beside the microscope).  What ROS's
``joy`` package does, with its parameter names, so that a launch file or a habit made for it works here:

* ``device_id`` [index] opens the SDL joystick of that index; ``device_name`` (when not empty) the first one whose
  name contains it, case-insensitively, whatever its index;
* ``deadzone`` [0, 1): |value| below it reads 0, above it the rest is rescaled to reach +-1 at full deflection;
* ``autorepeat_rate`` [Hz]: the latest state is published again at this rate while nothing changes (0: only on
  change), so that a consumer's staleness watchdog (teleop's command timeout) sees a live device;
* ``coalesce_interval_ms`` [ms]: changes within this interval go out as one message.

Sign convention (the joy package's, REP 103 for a stick held in front of you): an axis reads +1 pushed up or to
the left, i.e. the negative of SDL's value; a trigger (an SDL axis that rests at -1) therefore reads +1 released
and -1 fully pressed.  A hat (D-pad) gives two more axes after the sticks', x then y, +1 left / up.  Buttons are
0 or 1.  Values are floats in [-1, 1].

The device access is pygame (SDL2, bundled in its wheel), imported only when a device is opened, with the dummy
video driver: no display is needed.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field


class NoDevice(RuntimeError):
    """No joystick matches the parameters (the message lists what is there)."""


class DeviceLost(RuntimeError):
    """The open joystick was unplugged."""


@dataclass
class JoyParams:
    """The joy package's parameters (module docstring): device_id [index], device_name [substring, '' = by id],
    deadzone [-], autorepeat_rate [Hz], coalesce_interval_ms [ms].  ValueError names a bad one."""

    device_id: int = 0
    device_name: str = ""
    deadzone: float = 0.05
    autorepeat_rate: float = 20.0
    coalesce_interval_ms: int = 1

    def __post_init__(self):
        if int(self.device_id) != self.device_id or self.device_id < 0:
            raise ValueError(f"device_id must be an index >= 0, got {self.device_id!r}")
        if not (math.isfinite(self.deadzone) and 0.0 <= self.deadzone < 1.0):
            raise ValueError(f"deadzone must be in [0, 1), got {self.deadzone!r}")
        if not (math.isfinite(self.autorepeat_rate) and self.autorepeat_rate >= 0.0):
            raise ValueError(f"autorepeat_rate must be >= 0 Hz, got {self.autorepeat_rate!r}")
        if int(self.coalesce_interval_ms) != self.coalesce_interval_ms or self.coalesce_interval_ms < 0:
            raise ValueError(f"coalesce_interval_ms must be an integer >= 0 ms, got {self.coalesce_interval_ms!r}")


def joy_axis(sdl_value: float, deadzone: float) -> float:
    """One axis as Joy reports it: ``sdl_value`` in [-1, 1] (SDL's sign: +1 down / right; a trigger rests at -1),
    its dead band removed and the rest rescaled to +-1 (|v| < deadzone -> 0, else sign(v) (|v| - dz) / (1 - dz)),
    then negated (the joy package's sign, module docstring)."""
    v = float(sdl_value)
    if not math.isfinite(v):
        return 0.0
    v = max(-1.0, min(1.0, v))
    if abs(v) < deadzone:
        return 0.0
    return -math.copysign((abs(v) - deadzone) / (1.0 - deadzone), v)


@dataclass
class JoyState:
    """The device's state as Joy content and when to publish it (module docstring: coalescing, autorepeat).

    ``axis(i, sdl_value)`` and ``button(i, pressed)`` apply one event; ``due(now)`` [s, any monotonic clock] says
    whether a message should go out now, and ``sent(now)`` records that it did."""

    params: JoyParams
    n_axes: int
    n_buttons: int
    axes: list = field(init=False)
    buttons: list = field(init=False)

    def __post_init__(self):
        self.axes = [0.0] * int(self.n_axes)
        self.buttons = [0] * int(self.n_buttons)
        self._changed_at = None   # time of the first change not yet published (None: nothing new)
        self._last_sent = None

    def axis(self, i: int, sdl_value: float, now: float) -> None:
        v = joy_axis(sdl_value, self.params.deadzone)
        if 0 <= i < len(self.axes) and v != self.axes[i]:
            self.axes[i] = v
            self._mark(now)

    def button(self, i: int, pressed: bool, now: float) -> None:
        b = 1 if pressed else 0
        if 0 <= i < len(self.buttons) and b != self.buttons[i]:
            self.buttons[i] = b
            self._mark(now)

    def _mark(self, now: float) -> None:
        if self._changed_at is None:
            self._changed_at = now

    def due(self, now: float) -> bool:
        """True when a change is older than the coalescing interval (or there is no interval), or, with nothing
        new, when the last message is older than the autorepeat period; the first call always is."""
        if self._last_sent is None:
            return True
        if self._changed_at is not None:
            return now - self._changed_at >= self.params.coalesce_interval_ms * 1e-3
        rate = self.params.autorepeat_rate
        return rate > 0.0 and now - self._last_sent >= 1.0 / rate

    def sent(self, now: float) -> None:
        self._last_sent = now
        self._changed_at = None


def _pygame():
    """pygame with SDL's dummy video driver (events without a display) and its greeting off."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    pygame.display.init()
    pygame.joystick.init()
    return pygame


def connected_devices(pg=None) -> list[str]:
    """The names of the joysticks and gamepads SDL sees now, by index (``pg``: an initialised pygame, else one)."""
    pg = pg or _pygame()
    return [pg.joystick.Joystick(i).get_name() for i in range(pg.joystick.get_count())]


class PygameJoystick:
    """The device through pygame: ``PygameJoystick(params)`` opens it (NoDevice when none matches), ``name``,
    ``n_axes``, ``n_buttons``, ``poll(state, now)`` applies every pending event to a JoyState (DeviceLost when it
    was unplugged), ``close()``."""

    def __init__(self, params: JoyParams):
        pygame = self._pg = _pygame()
        index = select_device(connected_devices(pygame), params)
        self._js = pygame.joystick.Joystick(index)
        self._js.init()
        self.name = self._js.get_name()
        self.index = index
        self._instance = self._js.get_instance_id()
        self._n_sticks, self._n_hats = self._js.get_numaxes(), self._js.get_numhats()
        self.n_axes, self.n_buttons = self._n_sticks + 2 * self._n_hats, self._js.get_numbuttons()
        # the state before the first event: what the device reports now
        self._initial = ([self._js.get_axis(i) for i in range(self._n_sticks)],
                         [bool(self._js.get_button(i)) for i in range(self.n_buttons)],
                         [self._js.get_hat(h) for h in range(self._n_hats)])

    def initial(self, state: JoyState, now: float) -> None:
        """Load the device's current axes and buttons into ``state``."""
        for i, v in enumerate(self._initial[0]):
            state.axis(i, v, now)
        for i, b in enumerate(self._initial[1]):
            state.button(i, b, now)
        for h, value in enumerate(self._initial[2]):
            self._hat(state, h, value, now)

    def _hat(self, state: JoyState, hat: int, value, now: float) -> None:
        """A hat (D-pad) as two axes after the sticks', x then y, as ROS joy reports them: +1 left / up."""
        x, y = value                       # pygame: x -1 left / +1 right, y +1 up / -1 down
        state.axis(self._n_sticks + 2 * hat, float(x), now)        # joy_axis negates: left -> +1
        state.axis(self._n_sticks + 2 * hat + 1, float(-y), now)   # up -> +1

    def poll(self, state: JoyState, now: float) -> None:
        pg = self._pg
        for ev in pg.event.get():
            if getattr(ev, "instance_id", self._instance) != self._instance:
                continue
            if ev.type == pg.JOYAXISMOTION:
                state.axis(ev.axis, ev.value, now)
            elif ev.type in (pg.JOYBUTTONDOWN, pg.JOYBUTTONUP):
                state.button(ev.button, ev.type == pg.JOYBUTTONDOWN, now)
            elif ev.type == pg.JOYHATMOTION:
                self._hat(state, ev.hat, ev.value, now)
            elif ev.type == pg.JOYDEVICEREMOVED:
                raise DeviceLost(f"joystick {self.name!r} (index {self.index}) was unplugged")

    def close(self) -> None:
        self._pg.joystick.quit()
        self._pg.display.quit()


def select_device(names: list[str], params: JoyParams) -> int:
    """The index among the connected devices' ``names`` that ``params`` choose (module docstring); NoDevice with
    the list of what is connected otherwise."""
    have = ", ".join(f"{i}: {n!r}" for i, n in enumerate(names)) or "none"
    if params.device_name:
        for i, n in enumerate(names):
            if params.device_name.lower() in n.lower():
                return i
        raise NoDevice(f"no joystick named like {params.device_name!r} is connected (connected: {have})")
    if params.device_id < len(names):
        return int(params.device_id)
    raise NoDevice(f"no joystick with device_id {params.device_id} is connected (connected: {have})")
