"""The 1 kHz controller core: mode machine + resolved-rate law + vision blending + safety supervisor.

Pure numpy, no rclpy, no clocks or threads: the caller passes the time ``t`` [s] and the latest inputs on
every tick (the ROS node is a thin adapter).  SI units.  Joint order ``laws.JOINT_NAMES``.

Frames.  Joints and the robot model follow DESIGN.md: ``robot.forward(joints)`` gives the tip B and its angle
theta_L2 in frame O (the support-tube tip, which the stage carries; axes parallel to the stage/world frame W).
The controller works in frame W0: the world frame with its origin where O is when the stage joints are zero,
so tip_W0 = (stage_x, stage_y, stage_z) + B_O.  ControllerState.tip_reference / tip_estimate are in W0.
Vision observations are taken to be camera-fixed, i.e. already in W0 (``observation_moves_with_stage``
False, the default: a fixed microscope sees the stage's real motion, backlash included); set it True if the
vision node reports B relative to the support tube it sees, and the core adds the encoders' stage position.

Per tick, cheaply (no scipy, a 4x4 solve, a few small numpy operations):
  1. estop -> FAULT; measured_js stale -> FAULT (supervisor); non-finite inputs -> zero motion + reason;
  2. the kinematic prediction of (tip_W0, theta_L2) from the model evaluated at q_base and linearised:
     p(q) = p(q_base) + [J; a] (q - q_base).  The model (forward kinematics + Jacobians) is re-evaluated only
     at a new observation or every ``model_refresh_period`` [s] (default 20 ms), or taken from
     ``inputs.jacobian`` (the kinematics/jacobian topic) when given;
  3. the complementary filter (laws.TipEstimator) blends each new observation at its stamp;
  4. the law of the mode (laws.mode_orient / mode_advance, seed 000 eqs. 24-27, with the optional eq. 28
     compensation and the vision correction laws.TipCorrector), or direct joint jogs in IDLE;
  5. the supervisor (velocity / acceleration scaling, limits, force, stale, conditioning).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from . import laws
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


@dataclass
class CoreParams:
    """Controller parameters (controller.yaml).  Units in the comments of that file."""

    period: float = 1e-3
    model_refresh_period: float = 0.02
    estimator_gain: float = 0.5
    estimator_history: float = 0.5
    correction: laws.CorrectionGains = field(default_factory=laws.CorrectionGains)
    correction_enabled: bool = True
    compensation: np.ndarray | None = None
    auto_orient_gain: float = 1.0
    auto_orient_max_rate: float = 0.05
    auto_orient_tolerance: float = math.radians(0.5)
    parallel_tolerance: float = math.radians(2.0)
    observation_max_age: float = 0.3
    observation_moves_with_stage: bool = False
    angle_row_length: float = 5e-3
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)

    @classmethod
    def from_dict(cls, d):
        """From the ``controller`` mapping of controller.yaml; unknown keys raise ValueError."""
        d = dict(d)
        kw = {}
        if "correction" in d:
            kw["correction"] = laws.CorrectionGains(**d.pop("correction"))
        if "supervisor" in d:
            kw["supervisor"] = SupervisorParams(**d.pop("supervisor"))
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

    @classmethod
    def from_yaml(cls, path):
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        return cls.from_dict(data.get("controller", {}))


@dataclass
class CoreState:
    """What the core reports (ctr_msgs/ControllerState): mode, fault, message, tip_reference / tip_estimate
    (3,) [m] in W0 (NaN when unknown), tip_angle_estimate [rad], reasons (rules that acted this tick),
    auto_orient and auto_orient_done, force_bound [N]."""

    mode: Mode
    fault: str
    message: str
    tip_reference: np.ndarray
    tip_estimate: np.ndarray
    tip_angle_estimate: float
    reasons: list
    auto_orient: bool = False
    auto_orient_done: bool = False
    force_bound: float = 0.0


def _finite(x):
    return x is not None and bool(np.isfinite(x).all())


class ControllerCore:
    """ControllerCore(robot, params, limits) -- robot: an object with forward(joints_mapping) -> pose (.tip
    [m] frame O, 2 or 3 components, .tip_angle [rad]), jacobian(pose) -> 3x6, angle_jacobian(pose) -> (6,)
    (ctr_kinematics.stent_robot.StentRobot), or None when the inputs bring ``inputs.jacobian`` (which, when
    present, replaces the robot model: no forward kinematics is evaluated in the core then);
    limits: JointLimits (robot.yaml ``joints``)."""

    def __init__(self, robot, params: CoreParams | None, limits: JointLimits):
        self.robot = robot
        self.p = params or CoreParams()
        self.machine = ModeMachine(self.p.parallel_tolerance, self.p.observation_max_age)
        self.supervisor = Supervisor(limits, self.p.supervisor)
        self.estimator = laws.TipEstimator(self.p.estimator_gain, self.p.estimator_history, self.p.period)
        self.corrector = laws.TipCorrector(self.p.correction)
        self.auto_orient = False
        self._q_base = None
        self._base = np.zeros(4)          # (tip_W0 at q_base, theta_L2 at q_base)
        self._JA = np.zeros((4, N_JOINTS))  # rows: J (3) and a (1)
        self._cond = {}
        self._t_refresh = -math.inf
        self._jac_stamp = None
        self._obs_stamp = None
        self._tip_ref = np.full(3, np.nan)
        self._line_point = np.full(3, np.nan)
        self._ctx = ModeContext()
        self._t = None
        self._estimate = np.full(4, np.nan)

    # ---- model -------------------------------------------------------------------------------------------
    def _set_model(self, q, tip_O, tip_angle, J, a):
        tip = np.zeros(3)
        tip_O = np.asarray(tip_O, dtype=float).ravel()
        tip[:tip_O.size] = tip_O[:3]
        J = np.asarray(J, dtype=float)
        a = np.asarray(a, dtype=float).ravel()
        if J.shape != (3, N_JOINTS) or a.shape != (N_JOINTS,) or not (_finite(J) and _finite(a) and _finite(tip)):
            raise ValueError("model: need finite J (3x6), a (6,), tip")
        self._q_base = np.array(q, dtype=float)
        self._base[:3] = self._q_base[STAGE] + tip
        self._base[3] = float(tip_angle)
        self._JA[:3] = J
        self._JA[3] = a
        M = laws.orient_matrix(J, a)
        M[3] *= self.p.angle_row_length          # make the angle row dimensionless [rad/m * m]
        self._cond = {Mode.ORIENT: Supervisor.conditioning(M), Mode.ADVANCE: Supervisor.conditioning(J[:, STAGE])}

    def refresh_model(self, q):
        """Evaluate the robot model at joints q (6,) [m]: forward kinematics, J, a (the expensive part)."""
        pose = self.robot.forward(dict(zip(JOINT_NAMES, (float(x) for x in q))))
        self._set_model(q, pose.tip, pose.tip_angle, self.robot.jacobian(pose), self.robot.angle_jacobian(pose))

    # ---- operator entry points ---------------------------------------------------------------------------
    def set_mode(self, mode, vessel_direction=None):
        """ctr_msgs/srv/SetMode: (accepted, message).  vessel_direction x_T in frame O; zero keeps the current."""
        return self.machine.request(mode, vessel_direction, self._ctx)

    def set_auto_orient(self, on):
        """Auto-orient in ORIENT: theta_L2 driven towards target_angle(x_T) (laws.auto_orient_rate)."""
        self.auto_orient = bool(on)

    # ---- the tick ------------------------------------------------------------------------------------------
    def step(self, t, inputs: ControllerInputs):
        """One tick at time t [s]: returns (joint velocities (6,) [m/s] for servo_jv, CoreState)."""
        p = self.p
        reasons = []
        bad_input = False            # a non-finite input seen this tick: zero motion, with its reason
        dt = p.period
        q = np.asarray(inputs.joints, dtype=float)
        q_ok = q.shape == (N_JOINTS,) and _finite(q) and math.isfinite(inputs.joints_stamp)
        if not q_ok:
            reasons.append("non-finite or malformed measured_js")
        if inputs.estop:
            self.machine.fault("estop")
        # model refresh
        obs = inputs.observation
        new_obs = (obs is not None and obs.valid and obs.stamp != self._obs_stamp)
        jac = inputs.jacobian
        if q_ok:
            try:
                if jac is not None and jac.stamp != self._jac_stamp:
                    self._set_model(jac.q, jac.tip, jac.tip_angle, jac.J, jac.a)
                    self._jac_stamp = jac.stamp
                elif jac is None and self.robot is not None and (self._q_base is None or new_obs or
                                                 t - self._t_refresh >= p.model_refresh_period):
                    self.refresh_model(q)
                    self._t_refresh = t
            except ValueError as exc:
                reasons.append(f"model: {exc}")
                bad_input = True
        have_model = self._q_base is not None
        # prediction and vision blending
        if q_ok and have_model:
            pred = self._base + self._JA @ (q - self._q_base)
            self._estimate = self.estimator.predict(inputs.joints_stamp, pred)
        if new_obs:
            y = np.empty(4)
            y[:3] = obs.tip
            y[3] = obs.tip_angle
            if not _finite(y):
                reasons.append("non-finite observation")
                bad_input = True
            else:
                if p.observation_moves_with_stage and q_ok:
                    y[:3] += q[STAGE]
                self.estimator.observe(obs.stamp, y)
                self._estimate = self.estimator.estimate
            self._obs_stamp = obs.stamp
        est = self._estimate
        # context for mode requests
        obs_age = (t - obs.stamp) if (obs is not None and obs.valid) else math.inf
        js_age = t - inputs.joints_stamp if q_ok else math.inf
        problems = []
        if inputs.estop:
            problems.append("estop")
        if not q_ok or js_age >= p.supervisor.joint_state_timeout:
            problems.append("measured_js stale or non-finite")
        self._ctx = ModeContext(observation_valid=obs is not None and obs.valid and _finite(obs.tip),
                                observation_age=obs_age, tip_angle=float(est[3]) if _finite(est[3]) else None,
                                inputs_healthy=not problems, problem=", ".join(problems))
        m = self.machine
        if m.changed:
            m.changed = False
            self.corrector.reset()
            self.auto_orient = self.auto_orient and m.mode == Mode.ORIENT
            self._tip_ref = est[:3].copy() if m.mode in (Mode.ORIENT, Mode.ADVANCE) else np.full(3, np.nan)
            self._line_point = self._tip_ref.copy()
        # the law
        qdot = np.zeros(N_JOINTS)
        cmd = inputs.command
        done = False
        enabled = cmd is not None and cmd.enabled and m.mode != Mode.FAULT
        use_corr = p.correction_enabled and _finite(est)
        J, a = self._JA[:3], self._JA[3]
        try:
            if enabled and m.mode == Mode.IDLE:
                qdot[STAGE] = cmd.stage_velocity
                qdot[STENT_PUSHER] = cmd.stent_rate
                qdot[GUIDE_WIRE] = cmd.feed_rate
                if have_model and abs(a[ANGLE_TUBE]) > 0:
                    qdot[ANGLE_TUBE] = cmd.angle_rate / a[ANGLE_TUBE]
            elif enabled and have_model and m.mode == Mode.ORIENT:
                rate = cmd.angle_rate
                if self.auto_orient and m.vessel_direction is not None and _finite(est[3]):
                    rate, done = laws.auto_orient_rate(est[3], laws.target_angle(m.vessel_direction),
                                                       p.auto_orient_max_rate, p.auto_orient_gain,
                                                       p.auto_orient_tolerance)
                corr = self.corrector.orient(est[:3], self._tip_ref, dt) if use_corr else None
                qdot = laws.mode_orient(J, a, rate, corr, p.compensation, check=False)
            elif enabled and have_model and m.mode == Mode.ADVANCE:
                xT = m.vessel_direction
                corr = self.corrector.advance(est[:3], self._line_point, xT, dt) if use_corr else None
                qdot = laws.mode_advance(J, xT, cmd.feed_rate, cmd.stent_rate, corr, p.compensation, check=False)
            elif enabled and not have_model:
                reasons.append("no kinematic model yet")
        except (ValueError, TypeError) as exc:
            reasons.append(str(exc))
            qdot = np.zeros(N_JOINTS)
        if not _finite(qdot):
            reasons.append("non-finite command from the law (operator command or model)")
            bad_input = True
        # the supervisor
        force = inputs.force
        res = self.supervisor.check(
            t, qdot, q if q_ok else np.full(N_JOINTS, np.nan), inputs.joints_stamp if q_ok else -math.inf,
            cmd.stamp if cmd is not None else None, m.mode, dt,
            obs_stamp=obs.stamp if (obs is not None and obs.valid) else None,
            force=None if force is None else force.force, force_cov=None if force is None else force.covariance,
            force_valid=force is not None and force.valid,
            J=J if have_model else None, tip=est[:3] if _finite(est[:3]) else None,
            conditioning=self._cond.get(m.mode) if enabled else None)
        if res.fault:
            m.fault(res.fault)
        reasons.extend(res.reasons)
        out = res.qdot
        if m.mode == Mode.FAULT or not q_ok or bad_input:
            out = np.zeros(N_JOINTS)
        state = CoreState(mode=m.mode, fault=m.fault_reason, message=m.message, tip_reference=self._tip_ref.copy(),
                          tip_estimate=est[:3].copy(), tip_angle_estimate=float(est[3]), reasons=reasons,
                          auto_orient=self.auto_orient, auto_orient_done=done, force_bound=res.force_bound)
        return out, state
