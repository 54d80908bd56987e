"""The 1 kHz controller core: mode machine + resolved-rate law + vision blending + backlash model + safety.

Pure Python/numpy, no rclpy, no clocks or threads: the caller passes the time ``t`` [s] and the latest inputs
on every tick (the ROS node is a thin adapter).  SI units.  Joint order ``laws.JOINT_NAMES``.

Frames.  Joints and the robot model follow DESIGN.md: ``robot.forward(joints)`` gives the tip B and its angle
theta_L2 in frame O (the support-tube tip, which the stage carries; axes parallel to the stage/world frame W).
The controller works in frame W0: the world frame with its origin where O is when the stage joints are zero,
so tip_W0 = (stage carriage position) + B_O.  ControllerState.tip_reference / tip_estimate are in W0.

Observation frame (``observation_moves_with_stage``, default True).  DESIGN.md: GuideWireObservation is in
frame O.  The vision node places O from the stage ENCODER position of measured_js at the image stamp (the
camera is fixed to the world), so the world tip vision measured is encoder_stage(t_image) + observation.tip:
exactly what the fixed camera saw, backlash included.  The core therefore adds the encoder stage position
interpolated at the observation's stamp (a 0.5 s history), not the current one (at 0.5 mm/s and 50 ms of
vision latency the difference would be 25 micrometres).  False: the observation is already in W0.

Stage backlash (ctr_control.backlash, not in the seed).  measured_js reports the encoder (motor); the carriage
lags it by the dead band after a reversal.  A play-operator model gives the carriage position c from the
encoder; the kinematic prediction uses c (tip_W0 = c + B_O).  When the law needs an axis to reverse, the core
traverses the dead band quickly with that axis alone and HOLDS the tubes and the other stage axes until the
take-up is done, so the tip does not drift while the carriage stands still (``backlash`` widths 0 disable).

Per tick, cheaply (plain floats on 3- to 6-vectors; the 4x4 / 3x3 law matrices are inverted once per model):
  1. estop -> FAULT; measured_js stale -> FAULT (supervisor); non-finite inputs -> zero motion + reason;
  2. the kinematic prediction of (tip_W0, theta_L2) from the model evaluated at the tube joints q_t0 and
     linearised: tip = c + B_O(q_t0) + J_t (q_t - q_t0), theta = theta(q_t0) + a_t (q_t - q_t0).  The model
     (forward kinematics + Jacobians) is re-evaluated only at a new observation or every
     ``model_refresh_period`` [s], or taken from ``inputs.jacobian`` when its stamp is new (the ROS node
     computes it outside the 1 kHz loop);
  3. the complementary filter (laws.TipEstimator) blends each new observation at its stamp;
  4. the law of the mode (seed 000 eqs. 24-27 as laws.mode_orient / mode_advance, with the optional eq. 28
     compensation and the vision correction laws.TipCorrector), or direct joint jogs in IDLE; with the wire
     in contact (tip held by tissue), mode I corrects the model's own tip onto the held tip (the wire turns
     about the hole) and mode II holds the stage (contact_orient_correction, contact_advance);
  5. the backlash take-up planner; 6. the supervisor (limits, force, stale inputs, conditioning).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from . import laws
from .backlash import BacklashModel, BacklashParams
from .laws import ANGLE_TUBE, GUIDE_WIRE, JOINT_NAMES, N_JOINTS, STAGE, STENT_PUSHER
from .modes import Mode, ModeContext, ModeMachine
from .supervisor import JointLimits, Supervisor, SupervisorParams
from .teleop import OperatorCommand


@dataclass
class Observation:
    """Guide-wire observation (ctr_msgs/GuideWireObservation): tip (3,) [m], tip_angle theta_L2 [rad],
    stamp [s] (capture time), valid; exit (3,) [m] and exit_angle [rad] optional (not used by the laws)."""

    tip: np.ndarray
    tip_angle: float
    stamp: float
    valid: bool = True
    exit: np.ndarray | None = None
    exit_angle: float | None = None


@dataclass
class ForceInput:
    """Tip-force estimate (ctr_msgs/TipForce): force (3,) [N] frame O, covariance 2x2 [N^2] of (x, y)."""

    force: np.ndarray
    covariance: np.ndarray
    stamp: float
    valid: bool = True


@dataclass
class KnownForce:
    """The newest KNOWN tip force (ctr_msgs measured_cf: a valid estimate, or zero for "no contact"; the force
    node sends none when its estimate failed): its stamp [s] and whether it was a contact (non-zero force).
    What the supervisor's "force sensing lost" rule needs (supervisor.py)."""

    stamp: float
    contact: bool


@dataclass
class JacobianInput:
    """An externally computed Jacobian: J 3x6 (rows v_B, frame O), a (6,) d theta_L2/dq, and the model's
    tip_O (3,) [m] and tip_angle [rad] at joints q (6,), stamp [s]."""

    J: np.ndarray
    a: np.ndarray
    tip: np.ndarray
    tip_angle: float
    q: np.ndarray
    stamp: float


@dataclass
class ControllerInputs:
    """Latest inputs at a tick.  joints (6,) [m], joints_stamp [s]; the rest optional (None = never received)."""

    joints: np.ndarray
    joints_stamp: float
    observation: Observation | None = None
    force: ForceInput | None = None
    command: OperatorCommand | None = None
    estop: bool = False
    jacobian: JacobianInput | None = None
    known_force: KnownForce | None = None


CONTACT_ORIENT_CORRECTIONS = ("pivot", "full")
GUIDED_RETRACT_MARGIN = 0.05e-3  # [m] pulled back this far past its guided-entry length, the wire is out of the hole
CONTACT_ADVANCES = ("guided", "law")


@dataclass
class CoreParams:
    """Controller parameters (controller.yaml).  Units in the comments of that file."""

    period: float = 1e-3
    model_refresh_period: float = 0.02
    estimator_gain: float = 0.5
    estimator_history: float = 0.5
    correction: laws.CorrectionGains = field(default_factory=laws.CorrectionGains)
    correction_enabled: bool = True
    free_orient: laws.FreeOrientGains | None = None  # mode I gains, wire free (laws.FreeOrientGains); None: off
    contact_orient_correction: str = "pivot"  # mode I correction in contact: pivot | full (ControllerCore)
    contact_advance: str = "guided"  # mode II entered in contact: guided (the stage holds) | law (ControllerCore)
    compensation: np.ndarray | None = None
    auto_orient_gain: float = 1.0
    auto_orient_max_rate: float = 0.05
    auto_orient_tolerance: float = math.radians(0.5)
    parallel_tolerance: float = math.radians(2.0)
    observation_max_age: float = 0.3
    observation_moves_with_stage: bool = True
    angle_row_length: float = 5e-3
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    backlash: BacklashParams = field(default_factory=BacklashParams)

    @classmethod
    def from_dict(cls, d):
        """From the ``controller`` mapping of controller.yaml; unknown keys raise ValueError."""
        d = dict(d)
        kw = {}
        if "correction" in d:
            kw["correction"] = laws.CorrectionGains(**d.pop("correction"))
        if "supervisor" in d:
            kw["supervisor"] = SupervisorParams(**d.pop("supervisor"))
        if "free_orient" in d:
            c = d.pop("free_orient")
            kw["free_orient"] = None if c is None else laws.FreeOrientGains(**c)
        if "backlash" in d:
            b = dict(d.pop("backlash"))
            extra = set(b) - set(BacklashParams.__dataclass_fields__)
            if extra:
                raise ValueError(f"controller.backlash: unknown keys {sorted(extra)}")
            if "widths" in b:
                b["widths"] = tuple(b["widths"])
            kw["backlash"] = BacklashParams(**b)
        comp = d.pop("compensation", "identity")
        if isinstance(comp, str):
            presets = {"identity": None, "seed_eq28": laws.SEED_COMPENSATION}
            if comp not in presets:
                raise ValueError(f"controller.compensation: unknown preset {comp!r} (identity, seed_eq28)")
            kw["compensation"] = presets[comp]
        else:
            kw["compensation"] = laws._finite_array(comp, (3, 3), "controller.compensation")
        extra = set(d) - set(cls.__dataclass_fields__)
        if extra:
            raise ValueError(f"controller: unknown keys {sorted(extra)}")
        kw.update(d)
        return cls(**kw)

    def __post_init__(self):
        for name, allowed in (("contact_orient_correction", CONTACT_ORIENT_CORRECTIONS),
                              ("contact_advance", CONTACT_ADVANCES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"controller.{name}: {getattr(self, name)!r} is not one of {', '.join(allowed)}")

    @classmethod
    def from_yaml(cls, path):
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        return cls.from_dict(data.get("controller", {}))


@dataclass
class CoreState:
    """What the core reports (ctr_msgs/ControllerState): mode, fault, message, tip_reference / tip_estimate
    (3 floats) [m] in W0 (NaN when unknown), tip_angle_estimate [rad], reasons (rules that acted this tick),
    auto_orient and auto_orient_done, force_bound [N], backlash_takeup (a take-up is holding the motion),
    carriage (3 floats) [m]: the modelled stage carriage position (W); in_contact: laws.ContactDetector's
    state; free_orient_gains: laws.FreeOrientGains are in use."""

    mode: Mode
    fault: str
    message: str
    tip_reference: tuple
    tip_estimate: tuple
    tip_angle_estimate: float
    reasons: list
    auto_orient: bool = False
    auto_orient_done: bool = False
    force_bound: float = 0.0
    backlash_takeup: bool = False
    carriage: tuple = (math.nan, math.nan, math.nan)
    in_contact: bool = False
    free_orient_gains: bool = False

    def fault_text(self, refusal: str = "") -> str:
        """ctr_msgs/ControllerState.fault: the FAULT reason in FAULT, else the latest refusal (the caller's) and the
        rules that acted this tick, '; '-joined."""
        if self.mode == Mode.FAULT:
            return self.fault
        return "; ".join(r for r in (refusal, *self.reasons) if r)


_NAN3 = (math.nan, math.nan, math.nan)
_TUBES = (ANGLE_TUBE, STENT_PUSHER, GUIDE_WIRE)


def _all_finite(values):
    """True when every float is finite (a sum of floats is finite iff every term is, or it overflowed)."""
    return math.isfinite(sum(values))


class _Model:
    """The linearised robot model at tube joints qt0, as plain floats, with the law matrices pre-inverted."""

    __slots__ = ("qt0", "tip", "angle", "Jt", "at", "J", "Minv", "Sinv", "cond")

    def __init__(self, q, tip_O, tip_angle, J, a, angle_row_length):
        tip = [0.0, 0.0, 0.0]
        tip_O = np.asarray(tip_O, dtype=float).ravel()
        tip[:min(3, tip_O.size)] = tip_O[:3].tolist()
        J = np.asarray(J, dtype=float)
        a = np.asarray(a, dtype=float).ravel()
        q = np.asarray(q, dtype=float).ravel()
        if J.shape != (3, N_JOINTS) or a.shape != (N_JOINTS,) or q.shape != (N_JOINTS,):
            raise ValueError(f"model: need J (3x6), a (6,), q (6,), got {J.shape}, {a.shape}, {q.shape}")
        if not (np.isfinite(J).all() and np.isfinite(a).all() and _all_finite(tip) and np.isfinite(q).all()
                and math.isfinite(tip_angle)):
            raise ValueError("model: non-finite J, a, tip, tip_angle or q")
        self.qt0 = [float(q[i]) for i in _TUBES]
        self.tip = tip
        self.angle = float(tip_angle)
        self.Jt = [[float(J[r, i]) for i in _TUBES] for r in range(3)]
        self.at = [float(a[i]) for i in _TUBES]
        self.J = J.tolist()
        M = laws.orient_matrix(J, a)
        Ms = M.copy()
        Ms[3] *= angle_row_length          # make the angle row dimensionless [rad/m * m]
        self.cond = {Mode.ORIENT: Supervisor.conditioning(Ms), Mode.ADVANCE: Supervisor.conditioning(J[:, STAGE])}
        try:
            self.Minv = np.linalg.inv(M).tolist()
        except np.linalg.LinAlgError:
            self.Minv = None
        try:
            self.Sinv = np.linalg.inv(J[:, STAGE]).tolist()
        except np.linalg.LinAlgError:
            self.Sinv = None


def _matvec(A, x):
    if len(x) == 4:
        x0, x1, x2, x3 = x
        return [r[0] * x0 + r[1] * x1 + r[2] * x2 + r[3] * x3 for r in A]
    x0, x1, x2 = x
    return [r[0] * x0 + r[1] * x1 + r[2] * x2 for r in A]


class ControllerCore:
    """ControllerCore(robot, params, limits) -- robot: an object with forward(joints_mapping) -> pose (.tip
    [m] frame O, 2 or 3 components, .tip_angle [rad]), jacobian(pose) -> 3x6, angle_jacobian(pose) -> (6,)
    (ctr_kinematics.stent_robot.StentRobot), or None when the inputs bring ``inputs.jacobian`` (which, when
    present, replaces the robot model: no forward kinematics is evaluated in the core then);
    limits: JointLimits (robot.yaml ``joints``).  Not thread-safe: the caller serialises step / set_mode /
    set_auto_orient (the ROS node holds one lock)."""

    def __init__(self, robot, params: CoreParams | None, limits: JointLimits):
        self.robot = robot
        self.p = params or CoreParams()
        p = self.p
        self.machine = ModeMachine(p.parallel_tolerance, p.observation_max_age)
        self.supervisor = Supervisor(limits, p.supervisor)
        self.estimator = laws.TipEstimator(p.estimator_gain, p.estimator_history, p.period)
        self.corrector = laws.TipCorrector(p.correction)
        self.contact = laws.ContactDetector(p.free_orient) if p.free_orient is not None else None
        self._free_gains = False  # FreeOrientGains in use
        self.backlash = BacklashModel(p.backlash)
        self._encoders = laws.SampleHistory(int(math.ceil(p.estimator_history / p.period)) + 1, 3)
        self._comp = None if p.compensation is None else np.asarray(p.compensation, dtype=float).tolist()
        self.auto_orient = False
        self._model = None
        self._t_refresh = -math.inf
        self._jac_stamp = None
        self._obs_stamp = None
        self._tip_ref = _NAN3
        self._line_point = _NAN3
        self._t = -math.inf
        self._ctx_raw = (False, -math.inf, None, True, "")
        self._estimate = [math.nan] * 4
        self._prediction = [math.nan] * 4   # the model's own (tip_W0, theta_L2), before vision blending
        self._guided = False
        self._guided_l2 = None     # [m] guide_wire at the first guided ADVANCE entry (None: not through a hole)

    # ---- model -------------------------------------------------------------------------------------------
    def set_model(self, q, tip_O, tip_angle, J, a):
        """Install a model evaluated at joints q (6,) [m] (only the tube joints matter): tip_O B in frame O
        [m], tip_angle theta_L2 [rad], J 3x6 (rows v_B, frame O), a (6,) d theta_L2 / dq.  ValueError on bad
        shapes or non-finite values (the previous model is kept)."""
        self._model = _Model(q, tip_O, tip_angle, J, a, self.p.angle_row_length)

    def refresh_model(self, q):
        """Evaluate the robot model at joints q (6,) [m]: forward kinematics, J, a (the expensive part)."""
        pose = self.robot.forward(dict(zip(JOINT_NAMES, (float(x) for x in q))))
        self.set_model(q, pose.tip, pose.tip_angle, self.robot.jacobian(pose), self.robot.angle_jacobian(pose))

    @property
    def carriage(self):
        """The modelled stage carriage position [m] (3 floats, frame W), None before the first joint state."""
        c = self.backlash.carriage
        return None if c is None else list(c)

    # ---- operator entry points ---------------------------------------------------------------------------
    def context(self):
        """The ModeContext the last tick saw (what set_mode judges a request by)."""
        valid, stamp, angle, healthy, problem = self._ctx_raw
        return ModeContext(observation_valid=valid, observation_age=self._t - stamp if valid else math.inf,
                           tip_angle=angle, inputs_healthy=healthy, problem=problem)

    def set_mode(self, mode, vessel_direction=None):
        """ctr_msgs/srv/SetMode: (accepted, message).  vessel_direction x_T in frame O; zero keeps the current."""
        return self.machine.request(mode, vessel_direction, self.context())

    def set_auto_orient(self, on):
        """Auto-orient in ORIENT: theta_L2 driven towards target_angle(x_T) (laws.auto_orient_rate)."""
        self.auto_orient = bool(on)

    def _orient_correction(self, est, dt):
        """Mode I vision correction (laws.TipCorrector, a tip velocity [m/s] for laws.mode_orient).

        While the wire is free: the blended estimate ``est`` (model + vision) towards the tip reference.
        While it is in contact (the ContactDetector of ``free_orient``, as of the last tick) and
        ``contact_orient_correction`` is "pivot" (default): the MODEL's own tip prediction, before vision
        blending, towards the reference.  The model is the unloaded wire, straight from A along the exit
        tangent; the reference is the tip where the tissue holds it (the estimate at mode entry, which vision had
        pulled onto the real tip).  Holding the unloaded tip there is placing the straight wire through the
        held tip: the stage takes the deflection out and the wire then turns about the hole (or the anchored
        point on the surface).  Correcting the blended estimate instead ("full", the former law) fights a tip
        that does not follow the stage: vision shows it held, the integral winds up and the stage loads the
        wall (measured in the procedure harness, run_procedure over vision seeds 0-3: "full" delivered the stent
        in 1 of 4 with the wire jammed at 13-21 mN or out of the hole in the others; "pivot" with
        ``contact_advance`` "guided" in 4 of 4, mode I force falling from the 10 mN of the puncture, drift
        11-15 um).  Not in the seeds (seed 000 Sec. 4.2's mode I holds the tip of a free wire)."""
        if self.contact is not None and self.contact.in_contact and self.p.contact_orient_correction == "pivot":
            return self.corrector.orient(self._prediction, self._tip_ref, dt)
        return self.corrector.orient(est, self._tip_ref, dt)

    # ---- the tick ------------------------------------------------------------------------------------------
    def step(self, t, inputs: ControllerInputs):
        """One tick at time t [s]: returns (joint velocities (6,) [m/s] for servo_jv, CoreState)."""
        p = self.p
        reasons = []
        bad_input = False            # a non-finite input seen this tick: zero motion, with its reason
        dt = p.period
        isf = math.isfinite
        self._t = t
        j = inputs.joints
        try:
            q = j.tolist() if isinstance(j, np.ndarray) else list(map(float, j))
        except (TypeError, ValueError):
            q = []
        js_stamp = inputs.joints_stamp
        try:
            q_ok = len(q) == N_JOINTS and _all_finite(q) and isf(js_stamp)
        except TypeError:
            q_ok = False
        if inputs.estop:
            self.machine.fault("estop")
        if not q_ok and self.backlash.carriage is None:
            # no joint state ever: nothing to supervise yet (a controller started before its driver must not
            # latch a FAULT); zero motion until the first valid measured_js
            m = self.machine
            return np.zeros(N_JOINTS), CoreState(
                mode=m.mode, fault=m.fault_reason, message=m.message, tip_reference=self._tip_ref,
                tip_estimate=_NAN3, tip_angle_estimate=math.nan, reasons=["waiting for the first measured_js"])
        if not q_ok:
            reasons.append("non-finite or malformed measured_js")
        # the carriage model (play operator on the stage encoders) and the modelled joints
        if q_ok:
            carriage = self.backlash.update(q[:3])
            self._encoders.append(js_stamp, q[:3])
        else:
            carriage = self.backlash.carriage
        # model refresh
        obs = inputs.observation
        new_obs = obs is not None and obs.valid and obs.stamp != self._obs_stamp
        jac = inputs.jacobian
        if q_ok:
            try:
                if jac is not None and jac.stamp != self._jac_stamp:
                    self._jac_stamp = jac.stamp
                    self.set_model(jac.q, jac.tip, jac.tip_angle, jac.J, jac.a)
                elif jac is None and self.robot is not None and (self._model is None or new_obs or
                                                                 t - self._t_refresh >= p.model_refresh_period):
                    self._t_refresh = t
                    self.refresh_model(carriage + q[3:])
            except ValueError as exc:
                reasons.append(f"model: {exc}")
                bad_input = True
        mdl = self._model
        # prediction and vision blending
        if q_ok and mdl is not None:
            dq = [q[i] - q0 for i, q0 in zip(_TUBES, mdl.qt0)]
            Jt, at = mdl.Jt, mdl.at
            pred = [carriage[k] + mdl.tip[k] + Jt[k][0] * dq[0] + Jt[k][1] * dq[1] + Jt[k][2] * dq[2]
                    for k in range(3)]
            pred.append(mdl.angle + at[0] * dq[0] + at[1] * dq[1] + at[2] * dq[2])
            self._estimate = self.estimator.predict(js_stamp, pred)
            self._prediction = pred
        if new_obs:
            self._obs_stamp = obs.stamp
            try:
                y = [float(obs.tip[0]), float(obs.tip[1]), float(obs.tip[2]) if len(obs.tip) > 2 else 0.0,
                     float(obs.tip_angle)]
            except (TypeError, ValueError, IndexError):
                y = [math.nan]
            if not _all_finite(y) or not isf(obs.stamp):
                reasons.append("non-finite observation")
                bad_input = True
            else:
                ok = True
                if p.observation_moves_with_stage:
                    enc = self._encoders.at(obs.stamp)
                    if enc is None:
                        latest = self._encoders.latest
                        if latest is not None and 0.0 <= obs.stamp - js_stamp <= 0.05:
                            enc = latest       # the image is slightly newer than the joint state
                    if enc is None:
                        ok = False
                        reasons.append("observation stamp outside the joint-state history: not blended")
                    else:
                        y[0] += enc[0]
                        y[1] += enc[1]
                        y[2] += enc[2]
                if ok and self.estimator.observe(obs.stamp, y):
                    self._estimate = self.estimator.estimate
        est = self._estimate
        est_ok = _all_finite(est)
        # context for mode requests (ModeContext built only when a request comes)
        obs_ok = obs is not None and obs.valid
        js_age = t - js_stamp if q_ok else math.inf
        problems = []
        if inputs.estop:
            problems.append("estop")
        if not q_ok or js_age >= p.supervisor.joint_state_timeout:
            problems.append("measured_js stale or non-finite")
        self._ctx_raw = (obs_ok and not bad_input, obs.stamp if obs_ok else -math.inf,
                         est[3] if isf(est[3]) else None, not problems, ", ".join(problems))
        m = self.machine
        if m.changed:
            m.changed = False
            self.corrector.reset()
            self.auto_orient = self.auto_orient and m.mode == Mode.ORIENT
            self._tip_ref = tuple(est[:3]) if m.mode in (Mode.ORIENT, Mode.ADVANCE) else _NAN3
            # mode II through a puncture (contact_advance "guided"): the wire slides through the hole and the
            # vessel guides the tip along x_T, so the stage holds still for the whole interval; the law's stage
            # term would move the model's (free) tip along x_T, i.e. the stage sideways by feed * sin(x_T, exit
            # tangent), which the hole takes as a wall load (measured in the harness: 20-48 mN by the end of
            # the stent push, with no valid force estimate to stop it)
            # The wire stays through the hole until it is pulled back past its length at the first guided entry
            # or the robot is moved otherwise (ORIENT, an IDLE stage jog), so a re-entry after a FAULT reset is
            # guided too: the force estimate of a wire fed on reads low and may have let the detector go free
            # (a fresh clone's demo run: re-entered unguided, the stage loaded the hole to 11 mN).
            inserted = (self._guided_l2 is not None and q_ok
                        and q[GUIDE_WIRE] >= self._guided_l2 - GUIDED_RETRACT_MARGIN)
            self._guided = (m.mode == Mode.ADVANCE and self.p.contact_advance == "guided"
                            and ((self.contact is not None and self.contact.in_contact) or inserted))
            if self._guided and not inserted and q_ok:
                self._guided_l2 = q[GUIDE_WIRE]
            if m.mode == Mode.ORIENT:
                self._guided_l2 = None
            self._line_point = self._tip_ref
        # the law
        qdot = [0.0] * N_JOINTS
        cmd = inputs.command
        done = False
        enabled = cmd is not None and cmd.enabled and m.mode != Mode.FAULT
        use_corr = p.correction_enabled and est_ok
        try:
            if enabled and m.mode == Mode.IDLE:
                sv = cmd.stage_velocity
                qdot[0], qdot[1], qdot[2] = float(sv[0]), float(sv[1]), float(sv[2])
                if qdot[0] or qdot[1] or qdot[2]:
                    self._guided_l2 = None          # the robot moved: contact must be shown again
                qdot[STENT_PUSHER] = float(cmd.stent_rate)
                qdot[GUIDE_WIRE] = float(cmd.feed_rate)
                if mdl is not None and mdl.at[0] != 0.0:
                    qdot[ANGLE_TUBE] = float(cmd.angle_rate) / mdl.at[0]
            elif enabled and mdl is not None and m.mode == Mode.ORIENT:
                rate = float(cmd.angle_rate)
                if self.auto_orient and m.vessel_direction is not None and isf(est[3]):
                    rate, done = laws.auto_orient_rate(est[3], laws.target_angle(m.vessel_direction),
                                                       p.auto_orient_max_rate, p.auto_orient_gain,
                                                       p.auto_orient_tolerance)
                corr = self._orient_correction(est, dt) if use_corr else (0.0, 0.0, 0.0)
                if mdl.Minv is None:
                    raise ValueError("mode_orient: singular orient matrix [J_s J_I; a_s a_I]")
                x = _matvec(mdl.Minv, (corr[0], corr[1], corr[2], rate))
                qdot[0], qdot[1], qdot[2], qdot[ANGLE_TUBE] = x
            elif enabled and mdl is not None and m.mode == Mode.ADVANCE:
                xT = m.vessel_direction
                u = (float(xT[0]), float(xT[1]), float(xT[2]))
                feed, stent = float(cmd.feed_rate), float(cmd.stent_rate)
                if self._guided:     # entered in contact: the vessel guides the tip, the stage holds
                    qdot[0] = qdot[1] = qdot[2] = 0.0
                else:
                    corr = self.corrector.advance(est, self._line_point, u, dt) if use_corr else (0.0, 0.0, 0.0)
                    if mdl.Sinv is None:
                        raise ValueError("mode_advance: singular stage block J[:, 0:3]")
                    Jt = mdl.Jt          # columns angle_tube, stent_pusher, guide_wire; l dot = (0, stent, feed)
                    target = [feed * u[k] - Jt[k][1] * stent - Jt[k][2] * feed + corr[k] for k in range(3)]
                    qdot[0], qdot[1], qdot[2] = _matvec(mdl.Sinv, target)
                qdot[STENT_PUSHER] = stent
                qdot[GUIDE_WIRE] = feed
            elif enabled and mdl is None:
                reasons.append("no kinematic model yet")
        except (ValueError, TypeError) as exc:
            reasons.append(str(exc))
            qdot = [0.0] * N_JOINTS
        if self._comp is not None and m.mode in (Mode.ORIENT, Mode.ADVANCE):
            qdot[0], qdot[1], qdot[2] = _matvec(self._comp, qdot[:3])     # seed eq. 28
        if not _all_finite(qdot):
            reasons.append("non-finite command from the law (operator command or model)")
            bad_input = True
            qdot = [0.0] * N_JOINTS
        # backlash: cross a dead band with that axis alone, everything else held
        takeup = False
        if q_ok and enabled and self.backlash.enabled:
            stage, takeup = self.backlash.plan(qdot[:3], dt)
            if takeup:
                qdot = [stage[0], stage[1], stage[2], 0.0, 0.0, 0.0]
                axes = ",".join(JOINT_NAMES[i] for i in range(3) if self.backlash.active[i])
                reasons.append(f"backlash take-up on {axes}: tubes and other axes held")
            else:
                qdot[0], qdot[1], qdot[2] = stage
        # the supervisor
        force = inputs.force
        res = self.supervisor.check(
            t, qdot, q if q_ok else [math.nan] * N_JOINTS, js_stamp if q_ok else -math.inf,
            cmd.stamp if cmd is not None else None, m.mode, dt,
            obs_stamp=obs.stamp if obs_ok else None,
            force=None if force is None else force.force, force_cov=None if force is None else force.covariance,
            force_valid=force is not None and force.valid,
            J=mdl.J if mdl is not None else None, tip=est[:3] if est_ok else None,
            conditioning=mdl.cond.get(m.mode) if (enabled and mdl is not None and not takeup) else None,
            ramp=not takeup,
            known_force_stamp=None if inputs.known_force is None else inputs.known_force.stamp,
            known_force_contact=inputs.known_force is not None and inputs.known_force.contact)
        if res.fault:
            m.fault(res.fault)
        reasons.extend(res.reasons)
        if self.contact is not None:  # gains for the next tick (laws.FreeOrientGains)
            known = force is not None and force.valid      # an estimate that failed is no evidence either way
            free = not self.contact.update(t, res.force_bound if known else math.nan) and m.mode == Mode.ORIENT \
                and not self.auto_orient
            if free != self._free_gains:
                self._free_gains = free
                self.estimator.gain = p.free_orient.estimator_gain if free else p.estimator_gain
                self.corrector.gains = p.free_orient.correction if free else p.correction
        out = res.qdot
        if m.mode == Mode.FAULT or not q_ok or bad_input:
            out = np.zeros(N_JOINTS)
        state = CoreState(mode=m.mode, fault=m.fault_reason, message=m.message, tip_reference=self._tip_ref,
                          tip_estimate=tuple(est[:3]), tip_angle_estimate=float(est[3]), reasons=reasons,
                          auto_orient=self.auto_orient, auto_orient_done=done, force_bound=res.force_bound,
                          backlash_takeup=takeup, carriage=tuple(carriage) if carriage is not None else _NAN3,
                          in_contact=self.contact is not None and self.contact.in_contact,
                          free_orient_gains=self._free_gains)
        return out, state
