"""Safety supervisor: the last word on every joint-velocity command (not in seed 000; our rules).

Pure numpy, no rclpy.  SI units.  Joint order as ``ctr_common.contract.JOINT_NAMES``.  Every rule triggers AT its
threshold (comparison ``>=``) and not below:

========================  ===========================================  =========================
rule                      condition                                    effect
========================  ===========================================  =========================
non-finite input          any NaN/inf in q, qdot, J, force, stamps     zero motion + reason
measured_js stale         t - js_stamp >= js_timeout (20 ms)           FAULT
operator command stale    t - cmd_stamp >= command_timeout (100 ms)    zero motion
observation stale         ADVANCE and t - obs_stamp >= 300 ms          hold (zero motion)
tip force (ORIENT,        upper bound >= force_limit (15 mN)           hold (zero motion), latched
  ADVANCE)                                                             until bound < release * limit
tip force (IDLE)          upper bound >= idle_force_limit (50 mN)      hold (zero motion), latched
force sensing lost        a measured_cf was seen and t - its stamp     hold (zero motion) until
                          >= force_sensing_timeout (0.75 s)            force is known again
ill-conditioned           sigma_min(M) <= min_singular_value or        zero motion
                          cond(M) >= max_condition
joint limit               q_i >= max_i moving up / q_i <= min_i down   zero motion
                          (else scaled so q + qdot dt stays inside)
workspace                 tip outside box and J qdot pointing out      zero motion
velocity                  |qdot_i| > max_velocity_i                    whole vector scaled
acceleration              |qdot_i - prev_i| > max_acceleration_i dt    whole change scaled
========================  ===========================================  =========================

The force rule is mode-aware.  In ADVANCE (the feed) and ORIENT the limit (default 15 mN) sits below the
vessel-puncture force (about 20 mN, seed 000 Sec. 5), so the wire never pushes through a wall by itself.  In
IDLE the surgeon jogs the stage to poke the vessel deliberately until it punctures (seed 000 Sec. 6.2, the
demo's "poke"), so the IDLE limit (``idle_force_limit``, default 50 mN = 2.5 times the puncture force) only
catches a poke that goes on far beyond puncture; the force bound is still reported in every mode.  A hold keeps
the limit it latched at: one latched in ORIENT or ADVANCE is not released by a change to IDLE, whose higher limit
is for poking, not for a wire in the vessel (measured before: a demo run held mode II at 15-17 mN, the script
went to IDLE and raised the stage with the wire in the vessel, 23.7 mN true).

Force sensing lost.  The force limits can act only on an estimate.  force/estimate is valid = false both for
"no contact" (a free wire) and for a failed estimate (a fit outside the model, a residual too large, vision
lost), so it cannot tell a free wire from a blind sensor; measured_cf can (docs/architecture.md: force -> control): the
force node publishes it with each valid estimate and as zero for "no contact", and not at all when the estimate
failed.  Its stamp is therefore the time of the newest KNOWN force.  Once one was seen, force unknown for
``force_sensing_timeout`` (default 0.75 s: 10 Hz vision with a dropped frame or two and the estimate's latency,
measured in the demo: gaps between known forces up to 0.4 s in ORIENT) holds every motion, in every mode.
Measured before this rule: the stage raised in IDLE with the wire still in the vessel and no valid estimate
reached 56.6 mN of true force with no hold.  IDLE is not exempt even when the last known force was "free": in
a demo run with an exemption of that kind the last known force was a 25 s old "free" and the IDLE raise pulled
the trapped wire to 47.9 mN.  The hold ends as soon as a force is known again; it is not latched.  Not armed
before the first measured_cf, so a controller run without a force node (bench rigs) is not held.  The price:
blind, nothing moves until vision and the force node see the wire again (or an estop and a manual retreat);
a slow acknowledged retreat would need a decision on which motions are known to unload the wire.

Saturations scale the whole vector (never clip joints one by one): a uniform scale keeps the vector in the
null space of the tip Jacobian in mode I and on x_T in mode II.  Stops (zero motion / hold) bypass the
acceleration limit on purpose: the feed must stop at once (the stage driver's own ramp then applies).

The rules are compiled (src/core.cpp, ``ctr_control._core.Supervisor``): the controller's 1 kHz tick, the
closed-loop harness and these tests run the same code; this module holds the parameters and their checks.

Tip-force bound (which one): F is the estimate (force.x, force.y) in frame O with 2x2 covariance S; with
u = F / |F| the bound is |F| + z * sqrt(u^T S u), z = 1.645 (one-sided 95 %, to first order the upper 95 %
bound of the magnitude).  At |F| = 0 the direction is undefined and the largest eigenvalue of S is used.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from . import _core
from ctr_common.contract import JOINT_NAMES

from .laws import conditioning


@dataclass
class JointLimits:
    """Per-joint limits, arrays in ``JOINT_NAMES`` order: q_min, q_max [m], v_max [m/s], a_max [m/s^2]."""

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray

    @classmethod
    def from_dict(cls, joints):
        """From the ``joints`` mapping of ctr_kinematics/config/robot.yaml; ValueError on a missing field."""
        rows = []
        missing = [name for name in JOINT_NAMES if name not in joints]
        if missing:
            raise ValueError(f"joints: missing joint(s) {', '.join(missing)}")
        for name in JOINT_NAMES:
            j = joints[name]
            try:
                rows.append([float(j[k]) for k in ("min", "max", "max_velocity", "max_acceleration")])
            except KeyError as exc:
                raise ValueError(f"joints.{name}: missing field {exc.args[0]!r}") from exc
        arr = np.array(rows)
        if not np.all(np.isfinite(arr)) or np.any(arr[:, 0] >= arr[:, 1]) or np.any(arr[:, 2:] <= 0):
            raise ValueError("joints: need finite values, min < max, max_velocity > 0, max_acceleration > 0")
        return cls(arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy(), arr[:, 3].copy())

    @classmethod
    def from_yaml(cls, path):
        """From robot.yaml (its ``joints`` key)."""
        with open(path) as f:
            data = yaml.safe_load(f)
        if "joints" not in data:
            raise ValueError(f"{path}: no 'joints' key")
        return cls.from_dict(data["joints"])

    def compiled(self):
        """These limits for the compiled tick (``_core.JointLimits``)."""
        return _core.JointLimits(self.q_min, self.q_max, self.v_max, self.a_max)


@dataclass
class SupervisorParams:
    """Thresholds.  Times [s], force [N], singular values dimensionless (see ``Supervisor.conditioning``)."""

    command_timeout: float = 0.100
    observation_timeout_advance: float = 0.300
    joint_state_timeout: float = 0.020
    force_limit: float = 0.015
    idle_force_limit: float = 0.050
    force_z: float = 1.645
    force_release: float = 0.8
    force_sensing_timeout: float = 0.75
    min_singular_value: float = 1e-3
    max_condition: float = 1e4
    workspace_min: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    workspace_max: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))

    def __post_init__(self):
        self.workspace_min = np.asarray(self.workspace_min, dtype=float)
        self.workspace_max = np.asarray(self.workspace_max, dtype=float)
        for name in ("command_timeout", "observation_timeout_advance", "joint_state_timeout", "force_limit",
                     "idle_force_limit", "force_z", "force_sensing_timeout", "min_singular_value",
                     "max_condition"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SupervisorParams.{name} must be finite and > 0, got {v!r}")
        if not (0 < self.force_release <= 1):
            raise ValueError("SupervisorParams.force_release must be in (0, 1]")
        if self.workspace_min.shape != (3,) or self.workspace_max.shape != (3,) or \
                np.any(self.workspace_min >= self.workspace_max):
            raise ValueError("SupervisorParams.workspace_min/max: need 3-vectors with min < max [m]")

    def compiled(self):
        """These thresholds for the compiled tick (``_core.SupervisorParams``)."""
        return _core.SupervisorParams(**{k: getattr(self, k) for k in self.__dataclass_fields__})


def force_upper_bound(force, covariance, z=1.645):
    """Upper one-sided bound of |F| [N]: |F| + z sqrt(u^T S u), u = F/|F| (module docstring; compiled).

    force: (2,) or (3,) [N] (x, y used); covariance: 2x2 [N^2] of (x, y) (or 4 numbers row-major).
    """
    return _core.force_upper_bound(np.asarray(force, dtype=float)[:2], np.asarray(covariance, dtype=float).ravel(),
                                   float(z))


class Supervisor(_core.Supervisor):
    """Applies the rules of the module docstring (compiled); keeps the previous command (``prev``, a writable
    view) and the force latch (``force_latched``, ``last_force_bound`` [N]).

    ``check(t, qdot, q, js_stamp, cmd_stamp, mode, dt, obs_stamp=None, force=None, force_cov=None,
    force_stamp=None, force_valid=False, J=None, tip=None, conditioning=None, ramp=True, known_force_stamp=None,
    known_force_contact=False)`` filters one command: t, *_stamp [s] (None: never received); qdot, q (6,); dt [s]
    tick period (> 0); J 3x6 (frame O) and tip (3,) [m, frame W0] for the workspace rule; conditioning:
    (sigma_min, cond) of the law's matrix; ramp=False skips the acceleration limit (the backlash take-up, which
    stops the tubes at once and profiles its own stage motion); known_force_stamp: stamp of the newest
    measured_cf (None: the sensing rule is not armed), known_force_contact: that one was a non-zero force.
    Returns a result with qdot (6,) [m/s], fault ('' if none), stopped, reasons (every rule that acted) and
    force_bound [N]."""

    def __init__(self, limits: JointLimits, params: SupervisorParams | None = None):
        self.limits = limits
        self.params = params or SupervisorParams()
        super().__init__(limits.compiled(), self.params.compiled())

    conditioning = staticmethod(conditioning)
