"""Mode state machine of the stenting controller (seed 000 Sec. 4.2 operation modes I and II).

No rclpy.  The machine is compiled (src/core.cpp, ``ctr_control._core.ModeMachine``): the controller's tick
enters FAULT through it and answers the operator's requests with it.  Mode values are those of
ctr_msgs/ControllerState: IDLE 0, ORIENT 1 (seed mode I:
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
from ctr_common.contract import Mode

from . import _core

__all__ = ["Mode", "ModeContext", "ModeMachine"]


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


class ModeMachine(_core.ModeMachine):
    """IDLE / ORIENT / ADVANCE / FAULT with guarded transitions (module docstring; compiled).

    parallel_tolerance [rad]: largest |theta_L2 - target| accepted for ADVANCE (default 2 deg);
    observation_max_age [s]: freshness needed for ORIENT / ADVANCE (default 0.3 s, as the supervisor's
    ADVANCE hold).  Attributes: mode (Mode), vessel_direction (unit (3,) array or None), fault_reason, message,
    changed (set on every accepted change of mode; the owner clears it).  ``fault(reason)`` enters FAULT (a
    fault while in FAULT keeps the first reason); ``request(mode, vessel_direction=None, context=None)`` ->
    (accepted, message), vessel_direction x_T in frame O, None or zero keeps the current one."""

    def __init__(self, parallel_tolerance=math.radians(2.0), observation_max_age=0.3):
        super().__init__(float(parallel_tolerance), float(observation_max_age))

    @property
    def mode(self) -> Mode:
        return Mode(super().mode)

    def request(self, mode, vessel_direction=None, context=None):
        try:
            m = int(mode)
        except (ValueError, TypeError):
            self_msg = f"refused: unknown mode {mode!r} (expected 0..3)"
            return False, self_msg
        return super().request(m, vessel_direction, context)
