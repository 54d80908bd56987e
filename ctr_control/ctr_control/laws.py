"""Resolved-rate laws of seed 000 Sec. 4.2 (mode I orient, mode II advance) on plain matrices.

Pure numpy, no rclpy.  SI units: m, rad, s.  Joint order (docs/architecture.md "Robot model"):

    q = (stage_x, stage_y, stage_z, angle_tube, stent_pusher, guide_wire)   [m]

``J`` is the 3x6 tip Jacobian d B / d q with rows the tip velocity (v_x, v_y, v_z) in frame O (axes parallel
to the world/stage frame W, so the stage block J[:, :3] is the identity when J_R = I, seed eq. 23);
``a`` is the length-6 row d theta_L2 / d q of the wire's absolute tip angle theta_L2 [rad], measured from x_O
towards y_O (counter-clockwise about z_O).

The laws take J and a as arguments so that they are testable alone; in the controller they come from
``ctr_kinematics.stent_robot.StentRobot.jacobian`` / ``.angle_jacobian`` or from the kinematics/jacobian topic.

Every rule that runs per tick is compiled (src/core.cpp, ``ctr_control._core``): the laws on the law matrices that
``prepare_model`` inverts once per model (the slow side), the complementary filter, the vision correction, the
contact detector and auto-orient.  This module checks arguments, builds the law matrices and binds the compiled
classes, so the tests, the closed-loop harness and the controller node run one implementation.

Where the seed is wrong or silent, and what we do instead:

* Eq. 25 is printed for theta_L1 (the angle tube's exit tangent).  What has to be parallel to the vessel is
  the part of the wire that enters it, i.e. the wire's tip tangent theta_L2, so :func:`target_angle` is the
  target for theta_L2.  (With a straight, unloaded wire they are the same.)
* Eq. 24 alone (v_B = 0) has a 3-dimensional solution set for the 3 tube rates; the seed does not say which
  one is used.  We hold the guide wire and the stent pusher, drive the angle tube so that
  a . qdot = angle_rate, and let the stage cancel the tip velocity (the seed's experiment, Sec. 6.1, extends
  the angle tube).  The 4x4 system [J_s J_I; a_s a_I] [qdot_s; l_I dot] = [v_c; angle_rate] is solved
  exactly, so the predicted tip velocity J qdot equals the correction velocity v_c (zero without
  correction) to rounding.
* Eq. 27 leaves v_insertion open; we take v_insertion = the guide-wire feed rate (the tip advances along x_T
  as fast as the surgeon feeds the wire), overridable by ``insertion_speed``.
* Eq. 28 is printed as J'_i = diag(0.75, 1, 1) J_i; the text says it scales "the required motion from the
  XYZ stage along the x-axis".  With J_R = I that is the same as scaling the stage velocity command, which
  is what :func:`apply_compensation` does.  With a compensation other than the identity the *model* tip
  velocity is no longer zero in mode I, by design: the matrix corrects an error of the model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import _core

N_JOINTS = 6
STAGE = slice(0, 3)
ANGLE_TUBE = 3
STENT_PUSHER = 4
GUIDE_WIRE = 5

#: Seed 000 eq. 28: the hand-tuned compensation of the stage x motion (Sec. 6.1).
SEED_COMPENSATION = np.diag([0.75, 1.0, 1.0])
IDENTITY_COMPENSATION = np.eye(3)


def _finite_array(value, shape, name):
    """Return ``value`` as a float array of ``shape``; ValueError naming ``name`` on a wrong shape or NaN/inf."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: non-finite value")
    return arr


def _finite_scalar(value, name):
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name}: non-finite value {value!r}")
    return x


def unit_direction(x_T, name="x_T"):
    """Normalise a vessel direction x_T (frame O, any length > 1e-12) to a unit 3-vector.

    ValueError when it is not a finite 3-vector or has no component in the image plane (x_O, y_O): the
    planar robot (docs/architecture.md, seed 000 Assumption 5) can only move its tip in that plane.
    """
    x = _finite_array(x_T, (3,), name)
    if math.hypot(x[0], x[1]) <= 1e-12:
        raise ValueError(f"{name}: no component in the x_O-y_O plane (norm of (x, y) <= 1e-12)")
    return x / np.linalg.norm(x)


def wrap_angle(angle):
    """Wrap an angle [rad] to [-pi, pi) (compiled: the tick's own)."""
    return _core.wrap_angle(float(angle))


def target_angle(x_T):
    """Seed 000 eq. 25: theta = atan2(x_T . y_O, x_T . x_O) [rad], for the wire's tip angle theta_L2.

    x_T: vessel direction in frame O (need not be unit).  The seed writes the left side as theta_L1; we use it
    as the target of theta_L2, the tangent of the wire part that enters the vessel (module docstring).
    """
    return _core.target_angle(unit_direction(x_T))


def auto_orient_rate(tip_angle, target, max_rate, gain, tolerance):
    """Bounded proportional rate towards ``target`` for theta_L2; returns (angle_rate [rad/s], done).

    rate = clip(gain * wrap(target - tip_angle), -max_rate, max_rate), and 0 with done=True once
    |wrap(target - tip_angle)| <= tolerance.  gain [1/s] > 0, max_rate [rad/s] > 0, tolerance [rad] >= 0.
    Not in the seed (there the surgeon closes this loop by eye with the joystick, Sec. 6.1).
    """
    target, tip_angle = _finite_scalar(target, "target"), _finite_scalar(tip_angle, "tip_angle")
    if not (gain > 0 and max_rate > 0 and tolerance >= 0):
        raise ValueError("auto_orient_rate: need gain > 0, max_rate > 0, tolerance >= 0")
    return _core.auto_orient_rate(tip_angle, target, float(max_rate), float(gain), float(tolerance))


def apply_compensation(qdot, compensation=None):
    """Seed 000 eq. 28: multiply the stage part qdot[0:3] by the 3x3 ``compensation`` (identity when None).

    ``SEED_COMPENSATION`` = diag(0.75, 1, 1) is the seed's preset.  Returns a new (6,) array.
    """
    if compensation is None:
        return qdot
    return _core.apply_compensation(qdot, _finite_array(compensation, (3, 3), "compensation"))


def orient_matrix(J, a):
    """The 4x4 matrix of mode I: [[J[:, 0:3], J[:, angle_tube]], [a[0:3], a[angle_tube]]].

    Rows: tip velocity (3, [m/s] per joint rate) and tip-angle rate (1, [rad/s] per joint rate); columns:
    stage_x, stage_y, stage_z, angle_tube.  Singular when the angle tube cannot change theta_L2 once the tip
    is held (the supervisor watches its conditioning).
    """
    M = np.empty((4, 4))
    M[:3, :3] = J[:, STAGE]
    M[:3, 3] = J[:, ANGLE_TUBE]
    M[3, :3] = a[STAGE]
    M[3, 3] = a[ANGLE_TUBE]
    return M


def conditioning(M):
    """(sigma_min, condition number) of a law's square task matrix M (``orient_matrix`` with its angle row
    scaled by a length, or the stage block), which the supervisor's conditioning rule judges."""
    sv = np.linalg.svd(M, compute_uv=False)
    return float(sv[-1]), (float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf)


def prepare_model(q, tip_O, tip_angle, J, a, angle_row_length=5e-3):
    """The linearised robot model the compiled tick runs on (``_core.PreparedModel``), built by the slow side.

    q (6,) [m] the joints it was evaluated at (the tube joints matter), tip_O B in frame O [m] (2 or 3 values),
    tip_angle theta_L2 [rad], J 3x6 (rows v_B in frame O), a (6,) d theta_L2 / dq.  The law matrices are
    inverted here, once per model: mode I's [J_s J_I; a_s a_I] and mode II's stage block J_s (None when singular,
    which the tick then reports), with their conditioning (the angle row scaled by ``angle_row_length`` [m] to
    make mode I's matrix dimensionless).  ValueError on bad shapes or non-finite values."""
    tip = np.zeros(3)
    t = np.asarray(tip_O, dtype=float).ravel()
    tip[:min(3, t.size)] = t[:3]
    J = np.asarray(J, dtype=float)
    a = np.asarray(a, dtype=float).ravel()
    q = np.asarray(q, dtype=float).ravel()
    if J.shape != (3, N_JOINTS) or a.shape != (N_JOINTS,) or q.shape != (N_JOINTS,):
        raise ValueError(f"model: need J (3x6), a (6,), q (6,), got {J.shape}, {a.shape}, {q.shape}")
    if not (np.isfinite(J).all() and np.isfinite(a).all() and np.isfinite(tip).all() and np.isfinite(q).all()
            and math.isfinite(tip_angle)):
        raise ValueError("model: non-finite J, a, tip, tip_angle or q")
    tubes = [ANGLE_TUBE, STENT_PUSHER, GUIDE_WIRE]
    M = orient_matrix(J, a)
    Ms = M.copy()
    Ms[3] *= angle_row_length
    S = J[:, STAGE]

    def inverse(X):
        try:
            return np.linalg.inv(X)
        except np.linalg.LinAlgError:
            return None

    return _core.PreparedModel(q[tubes], tip, float(tip_angle), J[:, tubes], a[tubes], J, inverse(M), inverse(S),
                               conditioning(Ms), conditioning(S))


def mode_orient(J, a, angle_rate, correction=None, compensation=None, check=True):
    """Mode I (seed 000 eq. 24): joint rates (6,) that turn theta_L2 at ``angle_rate`` with the tip held.

    J: 3x6 tip Jacobian (rows v_B in frame O [m/s]); a: (6,) d theta_L2 / dq [rad/m]; angle_rate [rad/s];
    correction: optional tip velocity v_c [m/s] in frame O (the vision correction); compensation: eq. 28.
    Returns qdot with guide wire and stent pusher held (0) and (stage, angle tube) solving
    [J_s J_I; a_s a_I] x = [v_c; angle_rate] exactly, so J qdot = v_c (0 without correction) and
    a . qdot = angle_rate to rounding, before compensation.  A singular system raises ValueError.  The rates
    come from the compiled tick's law on the prepared model (``prepare_model``); ``check=False`` is accepted
    for compatibility (the arguments are always checked here, off the tick).
    """
    J = _finite_array(J, (3, N_JOINTS), "J")
    a = _finite_array(a, (N_JOINTS,), "a")
    angle_rate = _finite_scalar(angle_rate, "angle_rate")
    corr = np.zeros(3) if correction is None else _finite_array(correction, (3,), "correction")
    x = prepare_model(np.zeros(N_JOINTS), np.zeros(3), 0.0, J, a).orient_rates(corr, angle_rate)
    qdot = np.zeros(N_JOINTS)
    qdot[STAGE] = x[:3]
    qdot[ANGLE_TUBE] = x[3]
    return apply_compensation(qdot, compensation)


def mode_advance(J, x_T, feed_rate, stent_rate=0.0, correction=None, compensation=None,
                 insertion_speed=None, check=True):
    """Mode II (seed 000 eqs. 26-27): feed the wire, stage keeps the tip on the vessel direction x_T.

    J: 3x6 tip Jacobian (frame O); x_T: vessel direction (frame O, normalised here); feed_rate: guide-wire
    rate l_II dot [m/s]; stent_rate: stent-pusher rate [m/s]; insertion_speed: v_insertion [m/s] of eq. 27,
    default feed_rate (the tick's choice; another speed scales the x_T term here, off the tick); correction:
    tip velocity v_c [m/s] added to the target (the controller passes only the part normal to x_T);
    compensation: eq. 28.
    Eq. 27: qdot_s = J_s^-1 (v_insertion x_T + v_c - J_l l dot) with l dot = (0, stent_rate, feed_rate) for
    (angle_tube, stent_pusher, guide_wire); so J qdot = v_insertion x_T + v_c exactly (before compensation),
    parallel to x_T when v_c = 0.  A singular stage block raises ValueError.
    """
    J = _finite_array(J, (3, N_JOINTS), "J")
    x_T = unit_direction(x_T)
    feed_rate = _finite_scalar(feed_rate, "feed_rate")
    stent_rate = _finite_scalar(stent_rate, "stent_rate")
    corr = np.zeros(3) if correction is None else _finite_array(correction, (3,), "correction")
    v_ins = feed_rate if insertion_speed is None else _finite_scalar(insertion_speed, "insertion_speed")
    model = prepare_model(np.zeros(N_JOINTS), np.zeros(3), 0.0, J, np.zeros(N_JOINTS))
    # the tick's law takes v_insertion = feed: an other insertion speed adds (v_ins - feed) x_T to the target
    corr = corr + (v_ins - feed_rate) * x_T
    qdot = np.zeros(N_JOINTS)
    qdot[STAGE] = model.advance_stage(x_T, feed_rate, stent_rate, corr)
    qdot[STENT_PUSHER] = stent_rate
    qdot[GUIDE_WIRE] = feed_rate
    return apply_compensation(qdot, compensation)


@dataclass
class CorrectionGains:
    """Tip-position correction gains: v_c = kp e + ki int(e) dt, |v_c| <= max_speed.

    kp [1/s], ki [1/s^2], integral_limit [m] (anti-windup bound on |int e dt| per axis), max_speed [m/s].
    """

    kp: float = 4.0
    ki: float = 2.0
    integral_limit: float = 0.2e-3
    max_speed: float = 0.5e-3

    def __post_init__(self):
        _require_nonnegative(self, ("kp", "ki", "integral_limit", "max_speed"))

    def compiled(self):
        """These gains for the compiled tick (``_core.CorrectionGains``)."""
        return _core.CorrectionGains(self.kp, self.ki, self.integral_limit, self.max_speed)


def _require_nonnegative(obj, names):
    """ValueError naming ``<class>.<field>`` unless every named field of obj is finite and >= 0."""
    for name in names:
        v = getattr(obj, name)
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be finite and >= 0, got {v!r}")


def _require_blend_gain(value, what):
    """ValueError unless value (a complementary-filter gain, laws.TipEstimator) is in [0, 1]."""
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{what} must be in [0, 1], got {value!r}")


@dataclass
class FreeOrientGains:
    """Faster vision blend and tip correction in mode I while the wire is free (not in the seeds).

    Turning the angle tube with the tip held still (mode I), the observed tip differs from the 1 kHz
    prediction by model error only (the bore-clearance bias grows as the tube turns, backlash), which fast
    blending and a stiff correction remove: 0.046 mm drift against 0.094 mm with the base gains over the 30 deg
    turn (tests/test_closed_loop.py).  When the wire pushes on tissue the difference is the contact itself and
    the stiff correction drives the stage into it until the force hold stops everything (auto-orient in the
    vessel would stall); in mode II the vessel guides the tip and the extra stage reversals cost feed
    (backlash take-ups hold the tubes).  So these gains apply in ORIENT only, under the operator's angle rate
    (not auto-orient: in the procedure it aligns a wire already through the vessel wall, where the force
    estimate comes and goes, and with these gains the tube overshoots and the stent stays on the wire, as
    ctr_sim.closed_loop's run_procedure shows), and only while the wire is free: it counts as in contact from the tick
    the supervisor's upper force bound [N] reaches ``force_on`` until valid estimates have stayed below
    ``force_off`` for ``hold`` [s] (hysteresis; a tick without a valid estimate changes nothing).  In contact the
    core's contact laws apply (ControllerCore: contact_orient_correction, contact_advance).  estimator_gain [-],
    correction (CorrectionGains).
    """

    force_on: float = 3e-3
    force_off: float = 1.5e-3
    hold: float = 0.5
    estimator_gain: float = 0.8
    correction: CorrectionGains = field(default_factory=lambda: CorrectionGains(kp=10.0, ki=20.0))

    def __post_init__(self):
        if isinstance(self.correction, dict):
            self.correction = CorrectionGains(**self.correction)
        _require_nonnegative(self, ("force_on", "force_off", "hold"))
        if self.force_off > self.force_on:
            raise ValueError(f"FreeOrientGains.force_off ({self.force_off}) must not exceed force_on "
                             f"({self.force_on})")
        _require_blend_gain(self.estimator_gain, "FreeOrientGains.estimator_gain")

    def compiled(self):
        """This schedule for the compiled tick (``_core.FreeOrientGains``)."""
        return _core.FreeOrientGains(self.force_on, self.force_off, self.hold, self.estimator_gain,
                                     self.correction.compiled())


@dataclass
class ContactRelief:
    """The force-guided contact law's settings (not in the seeds; see :func:`contact_relief`).

    stiffness [N/m]: the wire's lateral load at the hole per metre of stage offset, k.  For a cantilever of
    length s from A to the hole H, k = 3 EI / s^3 to first order; the default 60 N/m is that of the 0.07 mm
    NiTi wire of robot.yaml (EI = 6.8e-8 N m^2) at s = 1.5 mm, the free length of the demo's poke.  A k above
    the true one only slows the relief; one below it speeds it up, to instability near k_true / 2 with the
    10 Hz estimate (discrete loop gain T / tau x k_true / k).
    time_constant [s]: tau of the first-order relief; max_speed [m/s]: the stage speed cap; max_age [s]: an
    estimate older than this (from its image stamp) moves nothing and the stage holds; band [N]: a dead band
    beyond the confidence band, so that estimate noise about a relieved wire does not reverse the stage (each
    reversal costs a backlash take-up, which holds the tubes and with them the feed).
    """

    stiffness: float = 60.0
    time_constant: float = 0.3
    max_speed: float = 0.3e-3
    max_age: float = 0.3
    band: float = 0.2e-3

    def __post_init__(self):
        for name in ("stiffness", "time_constant", "max_speed", "max_age"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ContactRelief.{name} must be finite and > 0, got {v!r}")
        _require_nonnegative(self, ("band",))

    def compiled(self):
        """These settings for the compiled tick (``_core.ReliefParams``)."""
        return _core.ReliefParams(self.stiffness, self.time_constant, self.max_speed, self.max_age, self.band)


def contact_relief(force, covariance, axis_angle, params: ContactRelief, z=1.645):
    """Stage velocity [m/s] (3,), frame O (z = 0), that relieves the load on the wire at the hole (compiled).

    force [N] (2,): the tissue's load on the wire, frame O (ctr_msgs/TipForce.force); covariance [N^2] (2, 2) of
    it; axis_angle [rad from x_O, counter-clockwise]: the unloaded wire's line through the hole, theta_L1 at A
    (the tick takes vision's exit angle); z: the force limit's one-sided confidence factor
    (SupervisorParams.force_z).

    Through the hole the wire carries no load when it runs straight from A along theta_L1 through H (seed 000
    Fig. 5 (c)-(d): the wire turns about the hole in mode I and slides through it in mode II).  A load pushes
    the wire back towards that line, so moving A, i.e. the stage, along the load's lateral part relieves it:
    with f = F . n, n = (-sin a, cos a), sigma^2 = n^T S n, b = params.band,

        v = sign(f) (|f| - z sigma - b) / (k tau) n   for |f| > z sigma + b, capped at max_speed; else 0,

    a first-order servo of the lateral load to zero within the confidence band of the force limit (an estimate
    within z sigma of zero cannot be told from no load, and moves nothing) widened by the dead band b.  The
    axial part, along the wire, is left alone: the shape barely shows it, and the stage moving along the wire
    only changes the inserted length.  Non-finite inputs give zero here (ValueError from this wrapper).  This is
    the intent of eqs. 26-27 (the tip kept on the x_T line through the hole) with the force estimate closing
    the loop instead of the tip position.  The tick (ControllerCore) runs it on the last two valid estimates and
    takes the smaller velocity when they agree in direction, else holds (one outlier moves nothing).
    """
    f = _finite_array(force, (2,), "force")
    cov = _finite_array(covariance, (2, 2), "covariance")
    return np.array(_core.contact_relief(f, cov, _finite_scalar(axis_angle, "axis_angle"), float(z),
                                         params.compiled()))


def ContactDetector(schedule: FreeOrientGains):
    """Contact from the force bound with FreeOrientGains' hysteresis and hold, tick by tick (compiled).

    ``update(t, force_bound)``: the upper force bound [N] at time t [s]; nan when there is no valid estimate,
    which changes nothing (a fit that failed is no evidence of contact or of none: on a wire kinked at a vessel
    entry the estimate fails for seconds while the tip stays in the vessel).  Returns True in contact;
    ``in_contact`` is the state."""
    return _core.ContactDetector(schedule.compiled())


def TipCorrector(gains: CorrectionGains | None = None):
    """Proportional + integral stage velocity towards the tip reference (compiled; not in the seed: seed 000 Sec.
    4.2 names visual servoing as the way past eq. 27's drift).

    Mode I, ``orient(tip_estimate, tip_reference, dt)``: e = tip_reference - tip_estimate (3-vector, frame W0
    [m]).  Mode II, ``advance(tip_estimate, line_point, x_T_unit, dt)``: e = the part of (line_point -
    tip_estimate) normal to x_T (lateral error only; the feed owns the along-x_T motion), and the output is normal
    to x_T by construction.  v_c = kp e + ki int(e) dt with the integral clipped to +-integral_limit per axis, then
    clipped to max_speed: a tip velocity [m/s] (3 floats) for the laws' ``correction``; dt [s] the tick period.
    ``reset()`` clears the integral (on every mode change); ``integral`` [m s]; ``gains`` settable."""
    return _core.TipCorrector((gains or CorrectionGains()).compiled())


def SampleHistory(capacity, dim):
    """Ring buffer of time-stamped samples (up to 4 floats), linearly interpolated at a past stamp (compiled).

    capacity: samples kept (at 1 kHz, 500 = 0.5 s); ``append(t, sample)`` with non-decreasing t [s];
    ``at(stamp)`` the sample at stamp [s], linear between recorded samples, None outside the history;
    ``latest``; ``clear()``."""
    if not 1 <= int(dim) <= 4:
        raise ValueError(f"SampleHistory: dim must be 1..4, got {dim!r}")
    return _core.SampleHistory(int(capacity), int(dim))


def TipEstimator(gain=0.5, history=0.5, period=1e-3, dim=4):
    """Complementary filter for the tip state s = (x, y, z, theta_L2) in frame W0 (compiled; not in the seed).

    The 1 kHz kinematic prediction p(t) (stage carriage model + forward kinematics, linearised between model
    refreshes) carries the model's slow errors (an unmodelled exit-angle bias, stage backlash left after the
    play model) but no noise; each 10 Hz vision observation y(t_obs) is unbiased but noisy and late.  The
    estimate is s(t) = p(t) + o, and at each observation the offset moves by gain g towards the innovation
    computed with the prediction *at the observation's stamp* (interpolated from a ``history`` [s] long record at
    ``period`` [s]), so vision latency does not bias it:  o <- o + g (y(t_obs) - p(t_obs) - o), the angle
    innovation wrapped to [-pi, pi).

    g = 0: kinematics only (the seed's open loop); g = 1: the offset jumps to each observation (all the vision
    noise passes).  In between, o is a first-order low-pass of the model error with time constant
    ~ T_obs / g and white vision noise is reduced by sqrt(g / (2 - g)).  Default g = 0.5 (controller.yaml):
    the drift it must track in mode I is slow (tens of micrometres per second), so a 0.2 s lag costs a few
    micrometres while the noise passed is 0.58 of vision's; and without the blend the correction term sees
    only the model and cannot remove model error at all (test_core shows drift with g = 0 and g = 0.5).
    ``predict(t, prediction)`` records p at t [s] and returns the estimate; ``observe(stamp, observation,
    mask=None)`` blends one observation (False, nothing changed, outside the history); ``estimate``,
    ``offset``, ``prediction``, ``gain`` (settable), ``reset()`` (forget the history and the offset).
    """
    _require_blend_gain(gain, "TipEstimator.gain")
    if not 1 <= int(dim) <= 4:
        raise ValueError(f"TipEstimator: dim must be 1..4, got {dim!r}")
    return _core.TipEstimator(float(gain), float(history), float(period), int(dim))
