"""Stage backlash compensation: a play-operator model of each carriage and a take-up planner.

Seed 000 Sec. 6.1: the XYZ stage (Velmex slides) has "backlash of up to 0.2 mm"; the seed compensates the
resulting mode-I drift by hand-tuning the stage gain (eq. 28).  Not in the seed: we model it.

Model (per stage axis, widths in metres).  measured_js reports the ENCODER (motor) position m; the carriage
position c that carries the robot lags m by the dead band of total width h after every reversal.  The play
(backlash) operator is

    c <- min(max(c, m - h/2), m + h/2)

evaluated on every encoder sample (exact for a motor that moves monotonically between samples, which is what
a 1 kHz encoder stream of a stage with a 20 mm/s^2 acceleration limit is).  gap = m - c lies in [-h/2, h/2];
the axis is *engaged* in direction d (= +1 / -1) when d * gap >= h/2 - tolerance, i.e. a motor motion in d
moves the carriage at once.  h = 0 disables the model for the axis (c = m, always engaged).

Initial state: the carriage is taken to be centred (c = m) until the first motion engages it, the worst case
of an unknown history (both directions need h/2 of take-up).  ``reset(motor, engaged=...)`` sets it from a
calibration instead.

Take-up planner (``plan``).  Given the law's stage velocity v (3 floats) and the current model, per axis:
* v in the engaged direction (or h = 0): pass;
* v opposite / not engaged and |v| >= reverse_speed: the axis must cross the dead band first.  The planner
  then returns a take-up command: that axis's motor runs towards engagement with a trapezoidal profile
  (speed <= takeup_speed, acceleration <= takeup_acceleration, decelerating to zero at engagement so the law
  resumes from rest) and every other joint is held (zero), so the tip does not move while the carriage is
  still (the caller zeros the tube joints too);
* |v| < reverse_speed and not engaged: that axis is commanded zero (a tiny reversal demand, e.g. vision
  correction noise, does not start a 0.1 s take-up; the carriage then stays where it is and the kinematic
  prediction, which uses c, knows it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from . import _core


@dataclass
class BacklashParams:
    """widths: total dead band per stage axis [m] (>= 0; 0 disables the axis); takeup_speed [m/s] > 0;
    takeup_acceleration [m/s^2] > 0; reverse_speed [m/s] >= 0 (smallest reversal demand that starts a
    take-up); tolerance [m] >= 0 (engagement tolerance)."""

    widths: tuple = (0.2e-3, 0.2e-3, 0.2e-3)
    takeup_speed: float = 1.0e-3
    takeup_acceleration: float = 10.0e-3
    reverse_speed: float = 20.0e-6
    tolerance: float = 0.2e-6

    def __post_init__(self):
        w = [float(x) for x in self.widths]
        if len(w) != 3 or not all(math.isfinite(x) and x >= 0 for x in w):
            raise ValueError(f"backlash widths: need 3 finite values >= 0 [m], got {self.widths!r}")
        self.widths = tuple(w)
        for name in ("takeup_speed", "takeup_acceleration"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"backlash {name} must be finite and > 0, got {v!r}")
        for name in ("reverse_speed", "tolerance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"backlash {name} must be finite and >= 0, got {v!r}")

    def compiled(self):
        """These parameters for the compiled tick (``_core.BacklashParams``)."""
        return _core.BacklashParams(self.widths, self.takeup_speed, self.takeup_acceleration, self.reverse_speed,
                                    self.tolerance)


class BacklashModel(_core.BacklashModel):
    """Play-operator carriage model for the 3 stage axes plus the take-up planner (module docstring; compiled,
    the controller's tick runs the same code).

    ``update(motor)``: advance the play operator with an encoder sample (3 floats [m]); returns the carriage.
    ``reset(motor, engaged=(0, 0, 0))``: set the model at encoder positions ``motor``; engaged[i] = +1 / -1 puts
    the carriage at the end of the dead band that a motion in that direction needs (c = m - d h/2), 0 centres it.
    ``remaining(i, direction)``: motor travel [m] left before the carriage of axis i moves in ``direction``.
    ``plan(v, dt)``: (stage motor velocities (3 floats [m/s]), takeup) for the law's stage velocity v; when
    takeup is True the caller must hold every other joint; dt [s] the tick period (the last take-up step lands
    exactly on engagement).  ``carriage`` / ``motor`` (None before the first sample), ``active`` (take-up
    direction per axis), ``half`` (half widths [m]), ``enabled``."""

    def __init__(self, params: BacklashParams | None = None):
        self.p = params or BacklashParams()
        super().__init__(self.p.compiled())
