"""Validated inputs shared by the nodes (pure: no rclpy): joint-state history and guide-wire observations.

JointHistory keeps measured_js positions keyed by their stamps and interpolates them at an image's or an
observation's stamp (the vision node places frame O with it; the Jacobian and force nodes pair observations with
joints). parse_observation validates a ctr_msgs/GuideWireObservation into an Observation (frame O, SI units).
Both raise ctr_common.validate.InputError with a stable cause for diagnostics.
"""
from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass

import math

import numpy as np

from ctr_common.contract import Mode
from ctr_common.validate import (InputError, check_stamp, joint_map, require_finite, require_frame, require_in_order,
                                 stamp_seconds)

FRAME_O = "ctr_O"          # frame O: the support-tube tip (docs/architecture.md "Robot model")
FRAME_WORLD = "ctr_world"  # frame W: the world = stage frame

# controller/state's modes (ctr_msgs/ControllerState.mode, ctr_control.modes.Mode) in which the procedure has the
# wire's tip through the hole it punctured: seed 000 Sec. 6.2's modes I and II follow the puncture (the seed's
# procedure, not a measurement).  The vision node's and the force node's fits depend on it (ControllerModeWatch),
# and the closed-loop harness plays the vision node's part.
MODE_ORIENT, MODE_ADVANCE = Mode.ORIENT, Mode.ADVANCE


def wire_through_hole(mode) -> bool:
    """True for ORIENT and ADVANCE (int or ctr_control.modes.Mode); False for IDLE, FAULT and None (no state)."""
    return mode in (MODE_ORIENT, MODE_ADVANCE)


class JointHistory:
    """A short, thread-safe history of joint positions [m] keyed by their stamps [s] (ROS time).

    ``add`` appends one sample (stamps must not go backwards: an older sample raises InputError('out_of_order'));
    samples older than ``horizon_s`` before the newest are forgotten.  ``at(t, max_gap_s)`` interpolates linearly
    between the two samples that bracket t; outside the history it holds the nearest end sample if it is within
    ``max_gap_s`` of t, else raises InputError('no_joints' / 'joints_stale' / 'joints_too_old').  A bracket wider
    than ``max_gap_s`` (a dropout) also raises InputError('joints_gap').  ``latest()`` -> (stamp, dict) or None.
    """

    def __init__(self, names, horizon_s: float = 2.0):
        self.names = tuple(names)
        self.horizon_s = float(horizon_s)
        self._t: list[float] = []
        self._q: list[np.ndarray] = []
        self._lock = threading.Lock()

    def add(self, t: float, values: dict) -> None:
        q = np.array([float(values[n]) for n in self.names])
        with self._lock:
            require_in_order(t, self._t[-1] if self._t else None)
            self._t.append(float(t))
            self._q.append(q)
            if len(self._t) > 64 and self._t[0] < t - 2.0 * self.horizon_s:
                k = bisect.bisect_left(self._t, t - self.horizon_s)
                del self._t[:k]
                del self._q[:k]

    def latest(self):
        with self._lock:
            if not self._t:
                return None
            return self._t[-1], dict(zip(self.names, self._q[-1].tolist()))

    def at(self, t: float, max_gap_s: float) -> dict:
        with self._lock:
            if not self._t:
                raise InputError("no_joints", "no measured_js received yet")
            if t >= self._t[-1]:
                if t - self._t[-1] > max_gap_s:
                    raise InputError("joints_stale", f"newest measured_js is {1e3 * (t - self._t[-1]):.1f} ms "
                                     f"older than the stamp (limit {1e3 * max_gap_s:.1f} ms)")
                q = self._q[-1]
            elif t <= self._t[0]:
                if self._t[0] - t > max_gap_s:
                    raise InputError("joints_too_old", f"measured_js history starts "
                                     f"{1e3 * (self._t[0] - t):.1f} ms after the stamp "
                                     f"(limit {1e3 * max_gap_s:.1f} ms)")
                q = self._q[0]
            else:
                k = bisect.bisect_right(self._t, t)
                t0, t1 = self._t[k - 1], self._t[k]
                if t1 - t0 > max_gap_s:
                    raise InputError("joints_gap", f"measured_js has a {1e3 * (t1 - t0):.1f} ms gap at the stamp "
                                     f"(limit {1e3 * max_gap_s:.1f} ms)")
                w = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
                q = (1.0 - w) * self._q[k - 1] + w * self._q[k]
        return dict(zip(self.names, q.tolist()))


def parse_joint_state(msg, names, now_s: float, max_age_s: float) -> tuple[float, dict]:
    """(stamp [s], {joint: position [m]}) of a measured_js message, or InputError (stamp, names, NaN, sizes)."""
    stamp = stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)
    check_stamp(stamp, now_s, max_age_s)
    return stamp, joint_map(msg.name, msg.position, names)


@dataclass(frozen=True)
class Observation:
    """A validated ctr_msgs/GuideWireObservation (frame O, SI).  Geometry fields are None when not valid."""

    stamp: float                 # [s]
    valid: bool
    confidence: float = 0.0
    exit: np.ndarray | None = None       # A [m], (2,)
    tip: np.ndarray | None = None        # B [m], (2,)
    exit_angle: float | None = None      # theta_L1 [rad]
    tip_angle: float | None = None       # theta_L2 [rad], absolute in frame O
    centerline: np.ndarray | None = None  # (N, 2) [m], A..B (N may be 0)
    hole: np.ndarray | None = None       # the hole H [m], (2,), when vision found it (hole_valid), else None
    inserted_length: float | None = None  # [m] H..B, with hole


def parse_observation(msg, now_s: float, max_age_s: float, max_future_s: float = 0.05) -> Observation:
    """Validate a GuideWireObservation; InputError('no_stamp'/'stale'/'future'/'bad_frame'/'non_finite'/'bad_size'
    /'bad_confidence'/'bad_hole') for a malformed one.  An observation with valid = false only needs a good stamp
    and frame; the hole fields only count with hole_valid (then H finite and 0 <= inserted length < 1 m)."""
    stamp = stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)
    check_stamp(stamp, now_s, max_age_s, max_future_s)
    require_frame(msg.header, FRAME_O)
    if not msg.valid:
        return Observation(stamp=stamp, valid=False)
    cx = np.asarray(msg.centerline_x, dtype=float)
    cy = np.asarray(msg.centerline_y, dtype=float)
    if cx.shape != cy.shape:
        raise InputError("bad_size", f"centerline_x has {cx.size} values but centerline_y {cy.size}")
    exit_pt = np.array([msg.exit.x, msg.exit.y])
    tip = np.array([msg.tip.x, msg.tip.y])
    require_finite("observation", msg.exit_angle, msg.tip_angle, exit_pt, tip, cx, cy, msg.confidence)
    if not 0.0 <= msg.confidence <= 1.0:
        raise InputError("bad_confidence", f"confidence {msg.confidence!r} outside [0, 1]")
    hole = inserted = None
    if msg.hole_valid:
        hole, inserted = np.array([msg.hole.x, msg.hole.y]), float(msg.inserted_length)
        if not (np.all(np.isfinite(hole)) and math.isfinite(inserted) and 0.0 <= inserted < 1.0):
            raise InputError("bad_hole", f"hole_valid with hole {hole.tolist()} [m], inserted length {inserted!r} m")
    return Observation(stamp=stamp, valid=True, confidence=float(msg.confidence), exit=exit_pt, tip=tip,
                       exit_angle=float(msg.exit_angle), tip_angle=float(msg.tip_angle),
                       centerline=np.column_stack([cx, cy]), hole=hole, inserted_length=inserted)
