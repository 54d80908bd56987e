"""Safety supervisor: the last word on every joint-velocity command (not in seed 000; our rules).

Pure numpy, no rclpy.  SI units.  Joint order as ``laws.JOINT_NAMES``.  Every rule triggers AT its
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
lost), so it cannot tell a free wire from a blind sensor; measured_cf can (DESIGN.md: force -> control): the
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

Tip-force bound (which one): F is the estimate (force.x, force.y) in frame O with 2x2 covariance S; with
u = F / |F| the bound is |F| + z * sqrt(u^T S u), z = 1.645 (one-sided 95 %, to first order the upper 95 %
bound of the magnitude).  At |F| = 0 the direction is undefined and the largest eigenvalue of S is used.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from .laws import JOINT_NAMES, N_JOINTS
from .modes import Mode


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


def force_upper_bound(force, covariance, z=1.645):
    """Upper one-sided bound of |F| [N]: |F| + z sqrt(u^T S u), u = F/|F| (module docstring).

    force: (2,) or (3,) [N] (x, y used); covariance: 2x2 [N^2] of (x, y) (or 4 numbers row-major).
    """
    f = np.asarray(force, dtype=float)[:2]
    S = np.asarray(covariance, dtype=float).reshape(2, 2)
    mag = math.hypot(f[0], f[1])
    if mag > 0:
        u = f / mag
        var = float(u @ S @ u)
    else:
        var = float(np.linalg.eigvalsh(0.5 * (S + S.T))[-1])
    return mag + z * math.sqrt(max(var, 0.0))


_ZEROS6 = np.zeros(N_JOINTS)


@dataclass
class SupervisorResult:
    """qdot: the command to send (6,) [m/s]; fault: reason to enter FAULT ('' if none); stopped: the command
    was replaced by zero; reasons: every rule that acted this tick; force_bound [N]."""

    qdot: np.ndarray
    fault: str = ""
    stopped: bool = False
    reasons: list = field(default_factory=list)
    force_bound: float = 0.0


class Supervisor:
    """Applies the rules of the module docstring; keeps the previous command and the force latch."""

    def __init__(self, limits: JointLimits, params: SupervisorParams | None = None):
        self.limits = limits
        self.params = params or SupervisorParams()
        self.prev = np.zeros(N_JOINTS)
        self.force_latched = False
        self._latched_limit = math.inf  # [N] the limit in force when the hold latched
        self.last_force_bound = 0.0  # [N] the bound of the latest valid estimate (what the hold message reports)
        self._lim = [limits.q_min.tolist(), limits.q_max.tolist(), limits.v_max.tolist(), limits.a_max.tolist()]
        self._wmin = self.params.workspace_min.tolist()
        self._wmax = self.params.workspace_max.tolist()

    def reset(self):
        """Forget the previous command (next command ramps from zero) and the force latch."""
        self.prev[:] = 0.0
        self.force_latched = False
        self.last_force_bound = 0.0

    @staticmethod
    def conditioning(M):
        """(sigma_min, condition number) of the law's square task matrix M (``laws.orient_matrix`` or the stage
        block); the angle row of the orient matrix should be pre-scaled by a length (the controller uses the
        wire free length) so that M is dimensionless."""
        s = np.linalg.svd(M, compute_uv=False)
        return float(s[-1]), (float(s[0] / s[-1]) if s[-1] > 0 else math.inf)

    def check(self, t, qdot, q, js_stamp, cmd_stamp, mode, dt, obs_stamp=None, force=None,
              force_cov=None, force_stamp=None, force_valid=False, J=None, tip=None, conditioning=None,
              ramp=True, known_force_stamp=None, known_force_contact=False):
        """Filter one command.  t, *_stamp [s]; qdot, q (6,) (arrays or sequences of floats); dt [s] tick
        period (> 0); J 3x6 (frame O, array or nested lists) and tip (3,) [m, frame W0] for the workspace
        rule; conditioning: (sigma_min, cond) of the law's matrix; ramp=False skips the acceleration limit
        (the backlash take-up, which stops the tubes at once and profiles its own stage motion);
        known_force_stamp [s]: stamp of the newest measured_cf (None: none yet, the sensing rule is not
        armed), known_force_contact: that one was a non-zero force (reported in the hold's reason; module
        docstring "Force sensing lost").
        Returns a SupervisorResult.  Plain Python floats inside (this runs at 1 kHz).
        """
        p = self.params
        res = SupervisorResult(qdot=_ZEROS6.copy())
        c = qdot.tolist() if isinstance(qdot, np.ndarray) else list(map(float, qdot))
        qq = q.tolist() if isinstance(q, np.ndarray) else list(map(float, q))
        Jl = J.tolist() if isinstance(J, np.ndarray) else J
        tipl = None if tip is None else (tip.tolist() if isinstance(tip, np.ndarray) else list(map(float, tip)))
        isf = math.isfinite
        # finiteness: a sum of floats is finite iff every term is (an overflow to inf is garbage too)
        bad = [n for n, v in (("qdot", c), ("q", qq), ("tip", tipl)) if v is not None and not isf(sum(v))]
        if Jl is not None and not isf(sum(map(sum, Jl))):
            bad.append("J")
        if not isf(t + js_stamp + dt + (0.0 if cmd_stamp is None else cmd_stamp)
                   + (0.0 if known_force_stamp is None else known_force_stamp)):
            bad.append("time/stamps")
        if force_valid and force is not None and not (np.isfinite(force).all() and np.isfinite(force_cov).all()):
            bad.append("force")
        if bad:
            res.reasons.append("non-finite input: " + ", ".join(bad))
            res.stopped = True
            self.prev[:] = 0.0
            return res
        zero = False
        if t - js_stamp >= p.joint_state_timeout:
            res.fault = f"measured_js stale: age {t - js_stamp:.4f} s >= {p.joint_state_timeout} s"
            res.reasons.append(res.fault)
            zero = True
        if cmd_stamp is None or t - cmd_stamp >= p.command_timeout:
            res.reasons.append("operator command stale or missing (>= %.3f s)" % p.command_timeout)
            zero = True
        if mode == Mode.ADVANCE and (obs_stamp is None or t - obs_stamp >= p.observation_timeout_advance):
            res.reasons.append("observation stale in ADVANCE (>= %.3f s): hold" % p.observation_timeout_advance)
            zero = True
        limit = p.idle_force_limit if mode == Mode.IDLE else p.force_limit
        if self.force_latched:
            limit = min(limit, self._latched_limit)   # a hold latched in ORIENT/ADVANCE survives a change to IDLE
        if force_valid and force is not None:
            res.force_bound = force_upper_bound(force, force_cov, p.force_z)
            self.last_force_bound = res.force_bound
            if res.force_bound >= limit:
                if not self.force_latched:
                    self._latched_limit = limit
                self.force_latched = True
            elif res.force_bound < p.force_release * limit:
                self.force_latched = False
        if self.force_latched:
            # the latest valid bound: an invalid estimate in between (bound 0 here) neither releases nor explains
            res.reasons.append(f"tip force hold: upper bound {self.last_force_bound:.4g} N (latest valid estimate), "
                               f"limit {limit} N in {Mode(mode).name}, latched until below "
                               f"{p.force_release * limit:.3g} N")
            zero = True
        if known_force_stamp is not None and t - known_force_stamp >= p.force_sensing_timeout:
            res.reasons.append(f"force sensing lost: no known tip force for {t - known_force_stamp:.3f} s "
                               f"(>= {p.force_sensing_timeout} s), the last one "
                               f"{'a contact' if known_force_contact else 'free'}: hold")
            zero = True
        if conditioning is not None:
            smin, cond = conditioning
            if smin <= p.min_singular_value or cond >= p.max_condition:
                res.reasons.append(f"ill-conditioned Jacobian: sigma_min {smin:.3g}, cond {cond:.3g}")
                zero = True
        if zero:
            res.stopped = True
            self.prev[:] = 0.0
            return res
        qmin, qmax, vmax, amax = self._lim
        into = [JOINT_NAMES[i] for i in range(N_JOINTS)
                if (c[i] > 0 and qq[i] >= qmax[i]) or (c[i] < 0 and qq[i] <= qmin[i])]
        if into:
            # joint limits: no motion further into a limit
            res.reasons.append("joint limit: " + ", ".join(into))
            res.stopped = True
            self.prev[:] = 0.0
            return res
        s = 1.0
        for i in range(N_JOINTS):       # scale so that q + qdot dt stays inside the limits
            ci = c[i]
            if ci > 0:
                if ci * dt > qmax[i] - qq[i]:
                    s = min(s, (qmax[i] - qq[i]) / (ci * dt))
            elif ci < 0:
                if -ci * dt > qq[i] - qmin[i]:
                    s = min(s, (qq[i] - qmin[i]) / (-ci * dt))
        if s < 1.0:
            res.reasons.append("joint limit ahead: scaled %.3g" % s)
            c = [x * s for x in c]
        # workspace: tip outside the box must not move further out
        if tipl is not None and Jl is not None:
            wmin, wmax = self._wmin, self._wmax
            out = []
            for k in range(3):
                r = Jl[k]
                v = r[0] * c[0] + r[1] * c[1] + r[2] * c[2] + r[3] * c[3] + r[4] * c[4] + r[5] * c[5]
                if (tipl[k] >= wmax[k] and v > 0) or (tipl[k] <= wmin[k] and v < 0):
                    out.append(k)
            if out:
                res.reasons.append("workspace: tip at/outside the box, moving out on axis " +
                                   ",".join("xyz"[k] for k in out))
                res.stopped = True
                self.prev[:] = 0.0
                return res
        # velocity: one scale for the whole vector
        s = 1.0
        for i in range(N_JOINTS):
            if abs(c[i]) > vmax[i]:
                s = min(s, vmax[i] / abs(c[i]))
        if s < 1.0:
            res.reasons.append("velocity saturation: scaled %.3g" % s)
            c = [x * s for x in c]
        # acceleration: one scale for the whole change
        if ramp:
            prev = self.prev.tolist()
            s = 1.0
            for i in range(N_JOINTS):
                d = abs(c[i] - prev[i])
                if d > amax[i] * dt:
                    s = min(s, amax[i] * dt / d)
            if s < 1.0:
                res.reasons.append("acceleration saturation: scaled %.3g" % s)
                c = [pv + s * (x - pv) for x, pv in zip(c, prev)]
        out = np.array(c)
        self.prev[:] = out
        res.qdot = out
        return res
