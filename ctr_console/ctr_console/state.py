"""What the console shows, aggregated from the suite's topics (no rclpy: the node hands plain values in).

``ConsoleState`` keeps the newest of each input with its arrival time (monotonic seconds of the console's own
clock, so that a stale input is judged the same way whatever the publishers' clocks say) and turns them into one
JSON-able ``snapshot(now)``: mode, the controller's fault / hold / refusal text, the event log (every change of that
text, with its kind and time), the force gauge, the tip path, the stent depth, the loop's health and the stale
inputs.  SI units: m, s, N, rad; the tip reference and estimate and the tip path in W0 (ControllerState), the wire
in frame O.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ctr_common.contract import Mode, mode_name
from ctr_control.supervisor import force_upper_bound

# input -> largest age [s] before the console calls it stale.  The camera runs at 10 Hz, controller/state at
# 50 Hz, the joints at 50-100 Hz (measured_js/throttled); vision and force publish per frame.
STALE_AFTER = {"image": 0.5, "observation": 0.5, "force": 0.5, "controller": 0.25, "joints": 0.25}
Z_BAND = 1.96            # two-sided 95 % band of |F|
Z_LIMIT = 1.645          # the supervisor's one-sided 95 % bound (ctr_control.supervisor.force_upper_bound)
TIP_PATH_POINTS = 150    # tip estimates kept for the path (W0)
TIP_PATH_SPACING = 10e-6  # [m] a new path point only after the tip moved this far
EVENTS_KEPT = 50


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def event_kind(mode: int, text: str) -> str:
    """'fault' in FAULT, 'refusal' for a refused request, else 'hold' (a rule of the supervisor that acted)."""
    if mode == Mode.FAULT:
        return "fault"
    if text.startswith("refused"):
        return "refusal"
    return "hold"


def force_gauge(valid: bool, force_xy, covariance, reason: str, limit: float) -> dict:
    """The gauge's numbers [N]: estimate |F|, its two-sided 95 % band (lo, hi), the supervisor's one-sided 95 %
    bound (what it compares with the limit), the active limit; valid false (reason shown) when the estimate
    is invalid or not finite."""
    f = np.asarray(force_xy, float)[:2]
    c = np.asarray(covariance, float).ravel()
    if not valid or f.shape != (2,) or c.shape != (4,) or not (np.all(np.isfinite(f)) and np.all(np.isfinite(c))):
        return {"valid": False, "reason": reason or "invalid", "limit": limit}
    mag = float(np.hypot(*f))
    hi, bound = float(force_upper_bound(f, c, Z_BAND)), float(force_upper_bound(f, c, Z_LIMIT))
    if not (math.isfinite(hi) and math.isfinite(bound)):
        return {"valid": False, "reason": "covariance not positive semi-definite", "limit": limit}
    return {"valid": True, "reason": reason, "magnitude": mag, "band": [max(0.0, 2 * mag - hi), hi],
            "bound": bound, "limit": limit}


@dataclass
class ConsoleState:
    """The aggregate (module docstring).  force_limit, idle_force_limit [N]: the controller's limits in
    ORIENT / ADVANCE and in IDLE (ctr_control controller_node force_limit_n, idle_force_limit_n)."""

    force_limit: float = 0.015
    idle_force_limit: float = 0.05
    stale_after: dict = field(default_factory=lambda: dict(STALE_AFTER))
    arrival: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    observation: dict = field(default_factory=dict)
    force: dict = field(default_factory=dict)
    joints: dict = field(default_factory=dict)
    events: deque = field(default_factory=lambda: deque(maxlen=EVENTS_KEPT))
    tip_path: deque = field(default_factory=lambda: deque(maxlen=TIP_PATH_POINTS))
    vessel_direction: list | None = None     # x_T the operator set, frame O (None until set)
    dropped: dict = field(default_factory=dict)   # cause -> count of inputs the console dropped
    _last_text: tuple = (None, "")

    def drop(self, cause: str) -> None:
        """Count one dropped input (a non-finite message, a malformed websocket message, ...)."""
        self.dropped[cause] = self.dropped.get(cause, 0) + 1

    def note(self, now: float, kind: str, text: str) -> None:
        """An event of the console's own (an answer to a request, an e-stop), for the event log."""
        self.events.append({"t": now, "kind": kind, "text": text})

    def on_image(self, now: float) -> None:
        self.arrival["image"] = now

    def on_controller(self, now: float, mode: int, fault: str, tip_reference, tip_estimate, loop_rate: float,
                      loop_period_p99: float) -> None:
        """controller/state: mode, fault text, tip reference / estimate (3,) [m] W0, loop rate [Hz], p99 [s]."""
        self.arrival["controller"] = now
        self.controller = {"mode": int(mode), "mode_name": mode_name(mode),
                           "fault": fault, "tip_reference": [float(v) for v in tip_reference],
                           "tip_estimate": [float(v) for v in tip_estimate], "loop_rate": float(loop_rate),
                           "loop_period_p99": float(loop_period_p99)}
        key = (int(mode), fault)
        if key != self._last_text:
            self._last_text = key
            if fault:
                self.events.append({"t": now, "kind": event_kind(int(mode), fault), "text": fault})
        tip = np.asarray(tip_estimate, float)[:3]
        if np.all(np.isfinite(tip)):
            last = self.tip_path[-1] if self.tip_path else None
            if last is None or math.dist(last, tip.tolist()) >= TIP_PATH_SPACING:
                self.tip_path.append([float(v) for v in tip])

    def on_observation(self, now: float, valid: bool, exit_xy, tip_xy, centerline_xy, tip_angle: float,
                       hole_valid: bool, inserted_length: float) -> None:
        """guidewire/observation (frame O [m], rad); a valid one with non-finite numbers is dropped."""
        cl = np.asarray(centerline_xy, float).reshape(-1, 2)
        if valid and not (np.all(np.isfinite(cl)) and _finite(*exit_xy, *tip_xy, tip_angle)):
            self.drop("observation_non_finite")
            return
        self.arrival["observation"] = now
        self.observation = {"valid": bool(valid), "exit": list(map(float, exit_xy)), "tip": list(map(float, tip_xy)),
                            "centerline": cl, "tip_angle": float(tip_angle),
                            "inserted_length": float(inserted_length) if hole_valid and _finite(inserted_length)
                            else None}

    def on_force(self, now: float, valid: bool, force_xy, covariance, reason: str) -> None:
        """force/estimate: force (x, y) [N] frame O, covariance 2x2 row-major [N^2], reason; a valid one with
        non-finite numbers is dropped."""
        if valid and not _finite(*force_xy[:2], *covariance):
            self.drop("force_non_finite")
            return
        self.arrival["force"] = now
        self.force = {"valid": bool(valid), "force": list(map(float, force_xy[:2])),
                      "covariance": list(map(float, covariance)), "reason": reason}

    def on_joints(self, now: float, positions: dict) -> None:
        """measured_js: joint name -> ENCODER position [m]; non-finite values are dropped."""
        good = {k: float(v) for k, v in positions.items() if _finite(v)}
        if len(good) < len(positions):
            self.drop("joints_non_finite")
        if good:
            self.arrival["joints"] = now
            self.joints.update(good)

    def stage_xy(self):
        """The stage encoders (x, y) [m], frame W, or None before the first measured_js."""
        if "stage_x" in self.joints and "stage_y" in self.joints:
            return (self.joints["stage_x"], self.joints["stage_y"])
        return None

    def stale(self, now: float) -> list[str]:
        """The inputs older than their limit (or never received), as readable texts."""
        out = []
        for name, limit in self.stale_after.items():
            t = self.arrival.get(name)
            if t is None:
                out.append(f"{name}: nothing received")
            elif now - t > limit:
                out.append(f"{name}: {now - t:.1f} s old (limit {limit:.2f} s)")
        return out

    def active_limit(self) -> float:
        return self.idle_force_limit if self.controller.get("mode", Mode.IDLE) == Mode.IDLE else self.force_limit

    def snapshot(self, now: float) -> dict:
        """Everything the page shows, JSON-able (module docstring)."""
        f = self.force
        gauge = (force_gauge(f["valid"], f["force"], f["covariance"], f["reason"], self.active_limit()) if f
                 else {"valid": False, "reason": "no estimate received", "limit": self.active_limit()})
        obs = self.observation
        return {
            "t": now,
            "controller": self.controller,
            "events": list(self.events)[-20:],
            "force": gauge,
            "tip_path": [[round(v, 7) for v in p[:2]] for p in self.tip_path],   # 0.1 um
            "stent_pusher": self.joints.get("stent_pusher"),
            "inserted_length": obs.get("inserted_length") if obs else None,
            "observation_valid": bool(obs.get("valid")) if obs else False,
            "joints": dict(self.joints),
            "stale": self.stale(now),
            "vessel_direction": self.vessel_direction,
            "dropped": dict(self.dropped),
        }
