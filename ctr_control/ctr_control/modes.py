"""Mode state machine of the stenting controller (seed 000 Sec. 4.2 operation modes I and II).

Pure Python, no rclpy.  Mode values are those of ctr_msgs/ControllerState: IDLE 0, ORIENT 1 (seed mode I:
change the wire angle with the tip held), ADVANCE 2 (seed mode II: the tip moves along x_T only), FAULT 3.

Transitions (each refusal returns a reason; the seed states none of these, they are ours):

* from FAULT only an explicit request for IDLE is accepted, and only when ``context.inputs_healthy``;
* ORIENT needs a valid observation no older than ``observation_max_age`` [s];
* ADVANCE needs a vessel direction x_T (given now or kept from before; finite, in the x_O-y_O plane), a valid
  fresh observation, and the wire's tip angle theta_L2 within ``parallel_tolerance`` [rad] of
  target_angle(x_T) (seed eq. 25);
* IDLE is always accepted outside FAULT; FAULT may always be requested (with a reason).
A vessel direction of zero keeps the current one (ctr_msgs/srv/SetMode).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from .laws import target_angle, unit_direction, wrap_angle


class Mode(IntEnum):
    """ctr_msgs/ControllerState mode values."""

    IDLE = 0
    ORIENT = 1
    ADVANCE = 2
    FAULT = 3


@dataclass
class ModeContext:
    """What the machine needs to judge a request.

    observation_valid: the latest guide-wire observation is valid and finite; observation_age [s]: its age;
    tip_angle: the current estimate of theta_L2 [rad] (frame O), None when unknown; inputs_healthy: no stale or
    non-finite input, no estop (required to leave FAULT); problem: text describing what is unhealthy.
    """

    observation_valid: bool = False
    observation_age: float = math.inf
    tip_angle: float | None = None
    inputs_healthy: bool = True
    problem: str = ""


class ModeMachine:
    """IDLE / ORIENT / ADVANCE / FAULT with guarded transitions.

    parallel_tolerance [rad]: largest |theta_L2 - target| accepted for ADVANCE (default 2 deg);
    observation_max_age [s]: freshness needed for ORIENT / ADVANCE (default 0.3 s, as the supervisor's
    ADVANCE hold).  Attributes: mode, vessel_direction (unit (3,) array or None), fault_reason, message.
    """

    def __init__(self, parallel_tolerance=math.radians(2.0), observation_max_age=0.3):
        if not (math.isfinite(parallel_tolerance) and parallel_tolerance >= 0):
            raise ValueError("parallel_tolerance must be finite and >= 0 [rad]")
        if not (observation_max_age > 0):
            raise ValueError("observation_max_age must be > 0 [s]")
        self.parallel_tolerance = float(parallel_tolerance)
        self.observation_max_age = float(observation_max_age)
        self.mode = Mode.IDLE
        self.vessel_direction = None
        self.fault_reason = ""
        self.message = ""
        self.changed = False      # set on every accepted change of mode; the owner clears it

    def _set(self, mode, message):
        if mode != self.mode:
            self.changed = True
        self.mode = Mode(mode)
        self.message = message
        return True, message

    def _refuse(self, message):
        self.message = message
        return False, message

    def fault(self, reason):
        """Enter FAULT with ``reason`` (from any mode; a fault while in FAULT keeps the first reason)."""
        if self.mode != Mode.FAULT:
            self.fault_reason = reason
            self._set(Mode.FAULT, "FAULT: " + reason)

    def request(self, mode, vessel_direction=None, context=None):
        """Ask for ``mode`` (int or Mode); returns (accepted, message).

        vessel_direction: x_T in frame O, or None / zero vector to keep the current one.
        """
        ctx = context or ModeContext()
        try:
            mode = Mode(int(mode))
        except (ValueError, TypeError):
            return self._refuse(f"refused: unknown mode {mode!r} (expected 0..3)")
        new_dir = self.vessel_direction
        if vessel_direction is not None:
            v = np.asarray(vessel_direction, dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                return self._refuse("refused: vessel_direction must be a finite 3-vector")
            if np.any(v != 0.0):
                try:
                    new_dir = unit_direction(v, "vessel_direction")
                except ValueError as exc:
                    return self._refuse(f"refused: {exc}")
        if mode == Mode.FAULT:
            self.fault("requested by the operator")
            return True, self.message
        if self.mode == Mode.FAULT:
            if mode != Mode.IDLE:
                return self._refuse(f"refused: in FAULT ({self.fault_reason}); only a reset to IDLE is allowed")
            if not ctx.inputs_healthy:
                return self._refuse(f"refused: cannot reset FAULT while inputs are unhealthy: {ctx.problem}")
            self.fault_reason = ""
            self.vessel_direction = new_dir
            return self._set(Mode.IDLE, "FAULT reset to IDLE")
        if mode == Mode.IDLE:
            self.vessel_direction = new_dir
            return self._set(Mode.IDLE, "IDLE")
        fresh = ctx.observation_valid and ctx.observation_age <= self.observation_max_age
        if not fresh:
            return self._refuse(
                f"refused: {mode.name} needs a valid observation no older than {self.observation_max_age} s "
                f"(valid={ctx.observation_valid}, age={ctx.observation_age:.3f} s)")
        if mode == Mode.ORIENT:
            self.vessel_direction = new_dir
            return self._set(Mode.ORIENT, "ORIENT")
        # ADVANCE
        if new_dir is None:
            return self._refuse("refused: ADVANCE needs a vessel direction x_T")
        if ctx.tip_angle is None or not math.isfinite(ctx.tip_angle):
            return self._refuse("refused: ADVANCE needs a tip-angle estimate")
        err = wrap_angle(target_angle(new_dir) - ctx.tip_angle)
        if abs(err) > self.parallel_tolerance:
            return self._refuse(
                f"refused: wire not parallel to x_T: |theta_L2 - target| = {abs(err):.4f} rad > "
                f"parallel_tolerance {self.parallel_tolerance:.4f} rad")
        self.vessel_direction = new_dir
        return self._set(Mode.ADVANCE, "ADVANCE")
