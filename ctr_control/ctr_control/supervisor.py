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
  (either: the larger of  the image-based estimate's bound and the
  the two bounds)         guide wire's axial load's (FeedForceModel)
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
is for poking, not for a wire in the vessel: were the hold released, raising the stage in IDLE after a hold in
mode II would pull the wire still in the vessel past the puncture force (docs/safety.md, item 9).

Force sensing lost.  The force limits can act only on an estimate.  force/estimate is valid = false both for
"no contact" (a free wire) and for a failed estimate (a fit outside the model, a residual too large, vision
lost), so it cannot tell a free wire from a blind sensor; measured_cf can (docs/architecture.md: force -> control): the
force node publishes it with each valid estimate and as zero for "no contact", and not at all when the estimate
failed.  Its stamp is therefore the time of the newest KNOWN force.  Once one was seen, force unknown for
``force_sensing_timeout`` (default 0.75 s: 10 Hz vision with a dropped frame or two and the estimate's latency,
whose gaps between known forces stay well below it in ORIENT) holds every motion, in every mode.  Without this
rule a stage raised in IDLE with the wire still in the vessel and no valid estimate pulls the wire far past the
puncture force with no hold.  IDLE is not exempt even when the last known force was "free": that "free" can be
many seconds old, and an IDLE raise then pulls a wire trapped since then to several times the ADVANCE limit
(ctr_control/test/test_supervisor.py holds in every mode, free or in contact).  The hold ends as soon as a
force is known again; it is not latched.  Not armed before the first measured_cf, so a controller run without a
force node (bench rigs) is not held.  The price: blind, nothing moves until vision and the force node see the wire again
(or an estop and a manual retreat); a slow acknowledged retreat would need a decision on which motions are known to
unload the wire.

The guide wire's axial load (FeedForceModel; not in the seeds).  A load along the wire, a blocked channel pushing
back on the tip, is part of the tip force but does not show in the image: between the tube and the hole the wire
is straight, and 20 mN along it change its shape by far less than a pixel (docs/limitations.md).  The guide wire's
actuator feels it: with ``feed_force`` set, the controller estimates it from measured_js (the guide wire's
velocity and drive force, each sample; FeedForceModel's observer) and the tip-force hold takes the larger of the
two upper bounds, the image-based estimate's and the axial load's |f| + z std.  The reason names the source.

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


@dataclass
class FeedForceModel:
    """The guide wire actuator's calibrated dynamics, from which the controller infers the wire's axial load
    (controller.yaml ``feed_force``; None/null: off).  Not in the seeds.

    The actuator (motor, screw, carriage) is one mass with viscous friction driven by the drive force u that
    measured_js reports as the guide wire's ``effort``: m dv/dt = u + f - b v, f the wire's axial load [N] along
    the feed (negative resists it).  With u held between two samples h apart (the driver's zero-order hold),
    v1 = v_inf + (v0 - v_inf) exp(-b h / m), v_inf = (u + f) / b, so each sample gives
    f = b (v1 - v0 exp(-b h / m)) / (1 - exp(-b h / m)) - u  (b = 0: f = m (v1 - v0) / h - u):
    exact for that plant (compiled, ``_core.FeedForceObserver``).  A pair of samples further than ``max_gap`` apart
    (a lost sample, a late driver tick: u was not one value between them) gives none.

    The feed cannot stop at once: after the hold the axis still decelerates (at most max_acceleration a_max,
    robot.yaml) and the sensing is ``latency`` [s] late, so the load grows by about r (latency + |v| / (2 a_max))
    more, r the rate of |f| [N/s] over the last ``rate_window`` [s] and v the wire's speed (a stiffness r / v over
    the stopping distance v^2 / (2 a_max)).  The hold's bound is |f| + z std + that margin, so that the load
    where the wire comes to rest, not where the hold began, stays below the limit.  A hold by this bound alone
    (the image-based one below the release level) lets the wire be pulled back (against f: that motion unloads
    it) and holds every other motion.

    mass [kg] > 0 and damping [N s/m] >= 0: the actuator's (identified on the robot; the simulated driver's
    guide_wire axis in simulation, ctr_sim/config/driver.yaml); std [N] >= 0: the estimate's standard deviation
    (effort and velocity noise, model error), z std of it is added to |f| for the force hold's bound; max_gap [s] >
    0; latency [s] >= 0: how late the drive force shows a load (the load's path to the actuator and the effort's
    filtering; in simulation the world's 100 Hz update and its delivery); rate_window [s] > 0.  The observer
    gets every measured_js sample: the controller's taker keeps the newest ones for the tick, so a tick that
    comes late loses none of them."""

    mass: float = 0.1
    damping: float = 5.0
    std: float = 0.5e-3
    max_gap: float = 1.5e-3
    latency: float = 0.03
    rate_window: float = 0.02

    def __post_init__(self):
        for name, low_ok in (("mass", False), ("damping", True), ("std", True), ("max_gap", False),
                             ("latency", True), ("rate_window", False)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and (v >= 0 if low_ok else v > 0)):
                raise ValueError(f"controller.feed_force.{name} must be finite and {'>=' if low_ok else '>'} 0, "
                                 f"got {v!r}")

    def compiled(self):
        """For the compiled tick (``_core.FeedForceParams``)."""
        return _core.FeedForceParams(float(self.mass), float(self.damping), float(self.std), float(self.max_gap),
                                     float(self.latency), float(self.rate_window))

    def observer(self):
        """A compiled observer (``_core.FeedForceObserver``: ``update(stamp [s], velocity [m/s], effort [N])`` ->
        True when it made an estimate; ``load`` [N], ``stamp`` [s], ``valid``), the one the tick runs."""
        return _core.FeedForceObserver(self.compiled())


class Supervisor(_core.Supervisor):
    """Applies the rules of the module docstring (compiled); keeps the previous command (``prev``, a writable
    view) and the force latch (``force_latched``, ``last_force_bound`` [N]).

    ``check(t, qdot, q, js_stamp, cmd_stamp, mode, dt, obs_stamp=None, force=None, force_cov=None,
    force_stamp=None, force_valid=False, J=None, tip=None, conditioning=None, ramp=True, known_force_stamp=None,
    known_force_contact=False, feed_load=None, feed_std=0.0, feed_margin=0.0, force_zero_band=False)`` filters one
    command: t, *_stamp [s]
    (None: never received); qdot, q (6,); dt [s]
    tick period (> 0); J 3x6 (frame O) and tip (3,) [m, frame W0] for the workspace rule; conditioning:
    (sigma_min, cond) of the law's matrix; ramp=False skips the acceleration limit (the backlash take-up, which
    stops the tubes at once and profiles its own stage motion); known_force_stamp: stamp of the newest
    measured_cf (None: the sensing rule is not armed), known_force_contact: that one was a non-zero force;
    feed_load [N]: the guide wire's current axial load (FeedForceModel; None: none), feed_std [N] its std and
    feed_margin [N] the load the feed still adds while it stops (the bound is |feed_load| + z feed_std +
    feed_margin); force_zero_band: the latest estimate (force_valid False) is a "no contact" verdict whose
    force_cov is the band of the known zero force: while a hold is latched, its bound z sqrt(largest eigenvalue)
    replaces the last valid estimate's where it is lower, so it can release the hold (which an older, wide
    estimate would otherwise keep forever while the verdicts say no contact), and never makes one (a known
    zero's band can be wide: it then says nothing new).
    Returns a result with qdot (6,) [m/s], fault ('' if none), stopped, reasons (every rule that acted),
    force_bound and feed_bound [N] (0 without an estimate)."""

    def __init__(self, limits: JointLimits, params: SupervisorParams | None = None):
        self.limits = limits
        self.params = params or SupervisorParams()
        super().__init__(limits.compiled(), self.params.compiled())

    conditioning = staticmethod(conditioning)
