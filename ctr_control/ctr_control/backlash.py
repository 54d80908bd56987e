"""Stage backlash compensation: a play-operator model of each carriage and a take-up planner (pure Python).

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


class BacklashModel:
    """Play-operator carriage model for the 3 stage axes plus the take-up planner (module docstring)."""

    def __init__(self, params: BacklashParams | None = None):
        self.p = params or BacklashParams()
        self.half = [0.5 * w for w in self.p.widths]
        self.carriage = None             # 3 floats [m] once the first encoder sample arrived
        self.motor = None
        self._speed = [0.0, 0.0, 0.0]     # current take-up speed per axis [m/s] (>= 0)
        self.active = [0, 0, 0]           # take-up direction per axis (0: none)

    @property
    def enabled(self):
        return any(h > 0 for h in self.half)

    def reset(self, motor, engaged=(0, 0, 0)):
        """Set the model at encoder positions ``motor`` (3 floats [m]); engaged[i] = +1 / -1 puts the carriage
        at the end of the dead band that a motion in that direction needs (c = m - d h/2), 0 centres it."""
        self.motor = [float(x) for x in motor]
        self.carriage = [m - d * h for m, d, h in zip(self.motor, engaged, self.half)]
        self._speed = [0.0, 0.0, 0.0]
        self.active = [0, 0, 0]

    def update(self, motor):
        """Advance the play operator with a new encoder sample (3 floats [m]); returns the carriage (list)."""
        if self.carriage is None:
            self.reset(motor)
            return list(self.carriage)
        c = self.carriage
        for i in range(3):
            m = float(motor[i])
            h = self.half[i]
            if c[i] < m - h:
                c[i] = m - h
            elif c[i] > m + h:
                c[i] = m + h
        self.motor = [float(x) for x in motor]
        return list(c)

    def remaining(self, i, direction):
        """Motor travel [m] left before the carriage of axis i moves in ``direction`` (+1 / -1); 0 if engaged."""
        return max(0.0, self.half[i] - direction * (self.motor[i] - self.carriage[i]))

    def plan(self, v, dt):
        """Stage motor velocities (3 floats [m/s]) and a take-up flag for the law's stage velocity v.

        Returns (stage_velocity, takeup): when takeup is True the caller must hold every other joint (zero).
        dt [s]: the tick period (the last take-up step lands exactly on engagement).
        """
        p = self.p
        out = [float(v[0]), float(v[1]), float(v[2])]
        if self.carriage is None:
            return out, False
        want = [0, 0, 0]
        for i in range(3):
            vi = out[i]
            if self.half[i] <= 0.0 or vi == 0.0:
                continue
            d = 1 if vi > 0 else -1
            rem = self.remaining(i, d)
            if rem <= p.tolerance:
                continue                                   # engaged: the carriage follows the motor
            if abs(vi) >= p.reverse_speed or self.active[i] == d:
                want[i] = d                                # cross the dead band first
            else:
                out[i] = 0.0                               # tiny reversal demand: keep the carriage still
        if not any(want):
            self.active = [0, 0, 0]
            self._speed = [0.0, 0.0, 0.0]
            return out, False
        cmd = [0.0, 0.0, 0.0]
        for i in range(3):
            d = want[i]
            if d == 0:
                self._speed[i] = 0.0
                continue
            if self.active[i] != d:
                self._speed[i] = 0.0
            rem = max(self.remaining(i, d) - p.tolerance * 0.5, 0.0)
            acc = p.takeup_acceleration
            h = 0.5 * acc * dt
            # braking speed: from v, steps v, v - a dt, ... of dt each cover v^2 / (2 a) + v dt / 2 <= rem
            brake = -h + math.sqrt(h * h + 2.0 * acc * rem)
            s = min(self._speed[i] + acc * dt, p.takeup_speed, brake, rem / dt)
            self._speed[i] = s
            cmd[i] = d * s
        self.active = want
        return cmd, True
