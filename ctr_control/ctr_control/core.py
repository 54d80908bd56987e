"""The 1 kHz controller core: mode machine + resolved-rate law + vision blending + backlash model + safety.

No rclpy, no clocks or threads: the caller passes the time ``t`` [s] and the latest inputs on every tick.  SI
units.  Joint order ``ctr_common.contract.JOINT_NAMES``.

Compiled and Python parts.  Everything below that runs per tick is compiled (src/core.cpp, ``_core.Core``); the
controller node runs the same object at 1 kHz on a real-time thread (``_core.ControllerRt``), the closed-loop
harness and the tests call ``ControllerCore.step``.  Python keeps the slow side: the robot model's evaluation
and the law matrices' inversion (``ModelKeeper``, at each new observation and every ``model_refresh_period``),
the parameters, and the operator's requests.

Frames.  Joints and the robot model follow docs/architecture.md: ``robot.forward(joints)`` gives the tip B and its angle
theta_L2 in frame O (the support-tube tip, which the stage carries; axes parallel to the stage/world frame W).
The controller works in frame W0: the world frame with its origin where O is when the stage joints are zero,
so tip_W0 = (stage carriage position) + B_O.  ControllerState.tip_reference / tip_estimate are in W0.

Observation frame (``observation_moves_with_stage``, default True).  docs/architecture.md: GuideWireObservation is in
frame O.  The vision node places O from the stage ENCODER position of measured_js at the image stamp (the
camera is fixed to the world), so the world tip vision observed is encoder_stage(t_image) + observation.tip:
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
     about the hole) and mode II holds the stage (contact_orient_correction, contact_advance); through the hole
     mode I also feeds the guide wire against the tip's drift along the wire, -gain (B_est - B_hold) . t
     (contact_orient_feed_gain, _max_speed), where B_hold is the tip estimate at ORIENT's start: the wire
     slides through the hole as the stage pivots and relieves, and only the feed can take that back (not
     in the seed, whose mode I moves the stage and the angle tube only);
  5. through the hole, the tissue clearance (tissue_clearance): a command that would lower the angle tube's end A
     below it towards the tissue surface (the line along x_T through the tip where the stretch first saw it; A
     from vision, carried on with the encoders) holds the stage and the angle tube, in mode I also the feed
     (not in the seeds); in mode II guided with the relief, the advance line (advance_line_tolerance): the
     relieved wire runs straight from A through the hole and its tip leaves the x_T line at the slope h / d (A's
     height over its distance behind the hole), so the stage backs off along -x_T until the tip, L beyond the
     hole, is within the tolerance, L h / d <= tolerance, by at most advance_line_max_travel (not in the seeds;
     docs/architecture.md "Contact laws");
  6. the backlash take-up planner; 7. the supervisor (limits, force, stale inputs, conditioning).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from . import _core, laws
from .backlash import BacklashParams
from ctr_common.contract import JOINT_NAMES
from .modes import Mode, ModeContext
from .supervisor import FeedForceModel, JointLimits, SupervisorParams
from .teleop import OperatorCommand


@dataclass
class ObservationInput:
    """The tick's guide-wire observation (from ctr_msgs/GuideWireObservation; the validated message itself is
    ctr_common.inputs.Observation): tip (3,) [m], tip_angle theta_L2 [rad],
    stamp [s] (capture time), valid; optional: exit A (3,) [m] (with the tip, the tissue clearance) and exit_angle
    theta_L1 [rad] (the contact relief's axis), frame O."""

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
    """Latest inputs at a tick.  joints (6,) [m], joints_stamp [s]; the rest optional (None = never received).
    joint_velocity (6,) [m/s] and joint_effort (6,) [N]: the same measured_js sample's (the guide wire's feed the
    axial-load observer, CoreParams.feed_force)."""

    joints: np.ndarray
    joints_stamp: float
    observation: ObservationInput | None = None
    force: ForceInput | None = None
    command: OperatorCommand | None = None
    estop: bool = False
    jacobian: JacobianInput | None = None
    known_force: KnownForce | None = None
    joint_velocity: np.ndarray | None = None
    joint_effort: np.ndarray | None = None


CONTACT_ORIENT_CORRECTIONS = ("pivot", "full")
#: [m] pulled back this far past its guided-entry length, the wire is out of the hole (the tick's rule)
GUIDED_RETRACT_MARGIN = _core.GUIDED_RETRACT_MARGIN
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
    contact_relief: laws.ContactRelief | None = None  # in contact, pivot / guided: the stage relieves the load
    # mode I through the hole, pivot: the guide wire's feed holds the tip along the wire (ControllerCore); 0 = off
    contact_orient_feed_gain: float = 0.0       # [1/s]
    contact_orient_feed_max_speed: float = 0.2e-3  # [m/s]
    # through the hole: A's least height above the tissue surface (the line along x_T through the tip) [m]; 0 = off
    tissue_clearance: float = 0.0
    # mode II guided with the relief: the stage backs off along -x_T so that the straight wire's tip stays within
    # advance_line_tolerance [m] of the x_T line (0 = off), at gain [1/s] x the distance A still lacks, at most
    # advance_line_max_speed [m/s], and by at most advance_line_max_travel [m] in one ADVANCE stretch
    advance_line_tolerance: float = 0.0
    advance_line_gain: float = 5.0
    advance_line_max_speed: float = 0.3e-3
    advance_line_max_travel: float = 1.0e-3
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
    feed_force: FeedForceModel | None = None  # the guide wire's axial load from its effort joins the force hold
    # the slow side (ModelKeeper, the node's Python thread; not in the compiled tick): its period [s] (the node's
    # state_rate_hz), kinematics/jacobian's J in place of the model's while no older than jacobian_max_age [s],
    # and the StentRobot Jacobian assumption of the local model
    slow_period: float = 0.02
    jacobian_topic: bool = True
    jacobian_max_age: float = 0.3
    jacobian_assumption: str = "frozen_shape"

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
        if "contact_relief" in d:
            c = d.pop("contact_relief")
            kw["contact_relief"] = None if c is None else laws.ContactRelief(**c)
        if "feed_force" in d:
            c = d.pop("feed_force")
            kw["feed_force"] = None if c is None else FeedForceModel(**c)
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
        for name in ("contact_orient_feed_gain", "contact_orient_feed_max_speed", "tissue_clearance",
                     "advance_line_tolerance", "advance_line_gain", "advance_line_max_speed",
                     "advance_line_max_travel"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"controller.{name}: must be a finite number >= 0, got {v!r}")
        for name, allowed in (("contact_orient_correction", CONTACT_ORIENT_CORRECTIONS),
                              ("contact_advance", CONTACT_ADVANCES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"controller.{name}: {getattr(self, name)!r} is not one of {', '.join(allowed)}")

    @classmethod
    def from_yaml(cls, path):
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        return cls.from_dict(data.get("controller", {}))

    def compiled(self):
        """These parameters for the compiled tick (``_core.CoreParams``)."""
        return _core.CoreParams(
            period=float(self.period), estimator_gain=float(self.estimator_gain),
            estimator_history=float(self.estimator_history), correction=self.correction.compiled(),
            correction_enabled=bool(self.correction_enabled),
            free_orient=None if self.free_orient is None else self.free_orient.compiled(),
            contact_orient_correction=self.contact_orient_correction, contact_advance=self.contact_advance,
            contact_relief=None if self.contact_relief is None else self.contact_relief.compiled(),
            contact_orient_feed_gain=float(self.contact_orient_feed_gain),
            contact_orient_feed_max_speed=float(self.contact_orient_feed_max_speed),
            tissue_clearance=float(self.tissue_clearance),
            advance_line_tolerance=float(self.advance_line_tolerance),
            advance_line_gain=float(self.advance_line_gain),
            advance_line_max_speed=float(self.advance_line_max_speed),
            advance_line_max_travel=float(self.advance_line_max_travel),
            compensation=None if self.compensation is None else np.asarray(self.compensation, dtype=float),
            auto_orient_gain=float(self.auto_orient_gain), auto_orient_max_rate=float(self.auto_orient_max_rate),
            auto_orient_tolerance=float(self.auto_orient_tolerance),
            parallel_tolerance=float(self.parallel_tolerance), observation_max_age=float(self.observation_max_age),
            observation_moves_with_stage=bool(self.observation_moves_with_stage),
            supervisor=self.supervisor.compiled(), backlash=self.backlash.compiled(),
            feed_force=None if self.feed_force is None else self.feed_force.compiled())


# name -> (default, description): the controller node's ROS parameters that change the core's configuration over
# controller.yaml (node_core_params); the node declares them, ctr_sim.closed_loop reads suite.yaml's values of them
NODE_PARAMETERS = {
    "rate_hz": (1000.0, "control loop rate [Hz] (seed 000 Sec. 6: 1 kHz)"),
    "model_period_s": (0.0, "local model re-evaluation period [s] (and on each observation); 0 = controller.yaml's "
                            "model_refresh_period"),
    "backlash_m": ([0.2e-3, 0.2e-3, 0.2e-3], "stage dead band per axis x, y, z [m] (calibrated; 0 disables the axis)"),
    "force_limit_n": (0.015, "tip-force limit in ORIENT/ADVANCE [N]"),
    "idle_force_limit_n": (0.05, "tip-force limit in IDLE (deliberate poke) [N]"),
    "command_timeout_s": (0.09, "operator command older -> zero motion [s] (90 ms: zero motion within 100 ms of "
                                "silence, delivery and a tick included)"),
    "joint_state_timeout_s": (0.02, "measured_js older -> FAULT [s]"),
    "free_orient_gains": (True, "use controller.yaml's free_orient gains in manual ORIENT with the wire free "
                                "(ctr_control.laws.FreeOrientGains); false: base gains everywhere [bool]"),
    "state_rate_hz": (50.0, "the slow side's rate: controller/state and the model when due [Hz]"),
    "jacobian_assumption": ("frozen_shape", "StentRobot Jacobian assumption of the local model [-] (frozen_shape)"),
    "use_jacobian_topic": (True, "use kinematics/jacobian's J while fresh [bool]"),
    "jacobian_max_age_s": (0.3, "kinematics/jacobian freshness [s]"),
}


def node_core_params(core_yaml, values) -> CoreParams:
    """The CoreParams the controller node runs: controller.yaml at ``core_yaml`` with the node's parameters
    ``values`` (NODE_PARAMETERS' names; a missing one takes its default) applied.  ValueError for an unknown name
    or a bad value."""
    unknown = set(values) - set(NODE_PARAMETERS)
    if unknown:
        raise ValueError(f"unknown controller node parameter(s) {sorted(unknown)}")
    v = {k: values.get(k, d) for k, (d, _) in NODE_PARAMETERS.items()}
    rate, model_period, backlash = float(v["rate_hz"]), float(v["model_period_s"]), list(v["backlash_m"])
    if not (rate > 0 and model_period >= 0):
        raise ValueError("rate_hz must be > 0, model_period_s >= 0")
    if len(backlash) != 3:
        raise ValueError(f"backlash_m: need 3 values [m], got {backlash}")
    params = CoreParams.from_yaml(core_yaml)
    params.period = 1.0 / rate
    params.backlash.widths = tuple(float(x) for x in backlash)
    params.backlash.__post_init__()
    sup = params.supervisor
    sup.force_limit, sup.idle_force_limit = float(v["force_limit_n"]), float(v["idle_force_limit_n"])
    sup.command_timeout, sup.joint_state_timeout = float(v["command_timeout_s"]), float(v["joint_state_timeout_s"])
    sup.__post_init__()
    if not v["free_orient_gains"]:
        params.free_orient = None
    if model_period > 0:
        params.model_refresh_period = model_period
    state_rate, jac_age = float(v["state_rate_hz"]), float(v["jacobian_max_age_s"])
    if not (math.isfinite(state_rate) and state_rate > 0 and jac_age > 0):
        raise ValueError("state_rate_hz must be finite and > 0 [Hz], jacobian_max_age_s > 0 [s]")
    params.slow_period = 1.0 / state_rate
    params.jacobian_topic = bool(v["use_jacobian_topic"])
    params.jacobian_max_age = jac_age
    params.jacobian_assumption = str(v["jacobian_assumption"])
    return params


@dataclass
class CoreState:
    """What the core reports (ctr_msgs/ControllerState): mode, fault, message, tip_reference / tip_estimate
    (3 floats) [m] in W0 (NaN when unknown), tip_angle_estimate [rad], reasons (rules that acted this tick),
    auto_orient and auto_orient_done, force_bound [N], feed_load [N] (the guide wire's axial load, NaN without
    an estimate) and feed_bound [N] (its bound in the force hold, 0 without), backlash_takeup (a take-up is
    holding the motion),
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
    feed_load: float = math.nan
    feed_bound: float = 0.0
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


    @classmethod
    def from_compiled(cls, d: dict) -> "CoreState":
        """From the compiled tick's state (a dict of these fields, mode as an int)."""
        return cls(**{**d, "mode": Mode(d["mode"])})


class ModelKeeper:
    """The slow side of the model: when to evaluate the robot model and what the tick gets (one policy for the
    node and the harness).

    ``jacobian(J, stamp)`` takes kinematics/jacobian's J; ``update(robot, now, q, new_observation)`` is the slow
    side's step: the prepared model when one is due, with that J in place of the model's while it is fresh, else
    None.  ``due(t, q, new_observation, jacobian_stamp)`` says whether a new model is needed at time t [s] for
    joints q (6,) [m]: after each valid observation and each new Jacobian topic message, and every
    ``refresh_period`` [s] when the tube joints changed.  (The new J at once, not at the next period: the model made
    at an observation's arrival still has the previous frame's J, and waiting lets mode I's tip drift about half
    as far again in tests/test_closed_loop.py's free-wire turn.)  ``prepare(q, J, a, tip, tip_angle)`` builds the
    compiled model (laws.prepare_model); ``evaluate(robot, q, assumption, J_override)`` evaluates a StentRobot
    (forward kinematics, J, a: the expensive part) and prepares it."""

    def __init__(self, refresh_period: float, angle_row_length: float, jacobian_topic: bool = True,
                 jacobian_max_age: float = 0.3, assumption: str | None = None, check_period: float = 0.0):
        self.refresh_period = float(refresh_period)
        self.check_period = float(check_period)
        self.angle_row_length = float(angle_row_length)
        self.jacobian_topic = bool(jacobian_topic)
        self.jacobian_max_age = float(jacobian_max_age)
        self.assumption = assumption
        self._due = -math.inf
        self._key = None
        self._topic = None          # (J 3x6, stamp [s]) of the latest kinematics/jacobian
        self.last_jacobian = None   # the 3x6 J of the latest prepared model (frame O)

    @classmethod
    def from_params(cls, p: "CoreParams") -> "ModelKeeper":
        """The slow side as CoreParams configure it (model_refresh_period, angle_row_length, jacobian_*, checked
        every slow_period)."""
        return cls(p.model_refresh_period, p.angle_row_length, p.jacobian_topic, p.jacobian_max_age,
                   p.jacobian_assumption, p.slow_period)

    def jacobian(self, J, stamp: float) -> None:
        """kinematics/jacobian's J (3x6, rows v_B in frame O, columns JOINT_NAMES) at ``stamp`` [s].  ValueError
        for another shape or a non-finite value or stamp (the previous one is kept)."""
        J = np.asarray(J, dtype=float)
        if J.shape != (3, 6) or not np.all(np.isfinite(J)) or not math.isfinite(stamp):
            raise ValueError(f"jacobian: need a finite 3x6 J and stamp, got shape {J.shape}")
        self._topic = (J, float(stamp))

    def update(self, robot, now: float, q, new_observation: bool = False):
        """The slow side's step at time ``now`` [s], q (6,) [m] the joints the tick last saw: the prepared model
        when ``due`` (the Jacobian topic's J in place of the model's while no older than jacobian_max_age and
        jacobian_topic is on), else None.  ValueError from the model (the caller keeps the previous one)."""
        jm = self._topic
        use_topic = self.jacobian_topic and jm is not None and now - jm[1] <= self.jacobian_max_age
        if not self.due(now, q, new_observation, jm[1] if use_topic else None):
            return None
        return self.evaluate(robot, q, self.assumption, jm[0] if use_topic else None)

    def due(self, t, q, new_observation=False, jacobian_stamp=None) -> bool:
        """(See the class docstring.)  Asked every ``check_period`` [s] (the slow side's), a refresh due within half
        a check period is done at this check: with the two periods equal, the timer's jitter would otherwise find
        every other one a hair early and refresh at twice the period."""
        key = (tuple(float(x) for x in q[3:]), jacobian_stamp)
        now_due = t >= self._due - 0.5 * self.check_period
        fresh = jacobian_stamp is not None and (self._key is None or jacobian_stamp != self._key[1])
        if new_observation or fresh or (now_due and key != self._key):
            self._due = t + self.refresh_period
            self._key = key
            return True
        if now_due:
            self._due = t + self.refresh_period
        return False

    def prepare(self, q, J, a, tip, tip_angle):
        model = laws.prepare_model(q, tip, tip_angle, J, a, self.angle_row_length)
        self.last_jacobian = np.asarray(J, dtype=float)
        return model

    def evaluate(self, robot, q, assumption=None, J_override=None):
        """The prepared model of ``robot`` at joints q (ValueError from the model or a non-finite result)."""
        pose = robot.forward(dict(zip(JOINT_NAMES, (float(x) for x in q))))
        kw = {} if assumption is None else {"assumption": assumption}
        J = robot.jacobian(pose, **kw) if J_override is None else J_override
        a = robot.angle_jacobian(pose, **kw)
        return self.prepare(q, J, a, pose.tip, pose.tip_angle)


class ControllerCore:
    """ControllerCore(robot, params, limits) -- robot: an object with forward(joints_mapping) -> pose (.tip
    [m] frame O, 2 or 3 components, .tip_angle [rad]), jacobian(pose, assumption) -> 3x6,
    angle_jacobian(pose, assumption) -> (6,) (ctr_kinematics.stent_robot.StentRobot), or None when the inputs
    bring ``inputs.jacobian`` (which then is the whole model: q, J, a, tip, tip_angle; no forward kinematics);
    limits: JointLimits (robot.yaml ``joints``).  The tick is compiled (``_core.Core``, module docstring).

    With a robot, this class is the controller node's slow side on the node's schedule (what makes the harness
    predict the node): kinematics/jacobian's J (``inputs.jacobian.J`` and its stamp) goes to ModelKeeper.jacobian;
    the model is updated (ModelKeeper.update) with the joints the previous tick saw, first at each new valid
    observation, then every ``slow_period`` [s] from the first tick (the node's state_rate_hz timer); the model
    goes to the tick before it runs.  ``last_slow`` is the time [s] of the latest slow-side step.  Not
    thread-safe: the caller serialises step / set_mode / set_auto_orient (the controller node runs the compiled
    core on its own thread and hands everything over to it instead)."""

    def __init__(self, robot, params: CoreParams | None, limits: JointLimits):
        self.robot = robot
        self.p = params or CoreParams()
        self.core = _core.Core(self.p.compiled(), limits.compiled())
        self.models = ModelKeeper.from_params(self.p)
        self._jac_stamp = None
        self._obs_stamp = None
        self._q_seen = None       # the joints of the previous tick (what the node's slow side reads)
        self._next_slow = None    # [s] the next slow-side step
        self.last_slow = None
        self.model_errors, self.last_model_error = 0, ""

    # ---- the compiled core's parts (tests and diagnostics read them)
    @property
    def machine(self):
        return self.core.machine

    @property
    def supervisor(self):
        return self.core.supervisor

    @property
    def estimator(self):
        return self.core.estimator

    @property
    def corrector(self):
        return self.core.corrector

    @property
    def backlash(self):
        return self.core.backlash

    @property
    def auto_orient(self) -> bool:
        return self.core.auto_orient

    # ---- model ---------------------------------------------------------------------------------------------
    def set_model(self, q, tip_O, tip_angle, J, a):
        """Install a model evaluated at joints q (6,) [m] (only the tube joints matter): tip_O B in frame O
        [m], tip_angle theta_L2 [rad], J 3x6 (rows v_B, frame O), a (6,) d theta_L2 / dq.  ValueError on bad
        shapes or non-finite values (the previous model is kept)."""
        self.core.set_model(self.models.prepare(q, J, a, tip_O, tip_angle))

    def refresh_model(self, q):
        """Evaluate the robot model at joints q (6,) [m]: forward kinematics, J, a (the expensive part)."""
        self.core.set_model(self.models.evaluate(self.robot, q, self.models.assumption))

    @property
    def carriage(self):
        """The modelled stage carriage position [m] (3 floats, frame W), None before the first joint state."""
        return self.core.backlash.carriage

    # ---- operator entry points ---------------------------------------------------------------------------
    def context(self):
        """The ModeContext the last tick saw (what set_mode judges a request by)."""
        return ModeContext(**self.core.context())

    def set_mode(self, mode, vessel_direction=None):
        """ctr_msgs/srv/SetMode: (accepted, message).  vessel_direction x_T in frame O; zero keeps the current."""
        try:
            m = int(mode)
        except (ValueError, TypeError):
            return False, f"refused: unknown mode {mode!r} (expected 0..3)"
        return self.core.set_mode(m, vessel_direction)

    def set_auto_orient(self, on):
        """Auto-orient in ORIENT: theta_L2 driven towards target_angle(x_T) (laws.auto_orient_rate)."""
        self.core.auto_orient = bool(on)

    # ---- the tick ------------------------------------------------------------------------------------------
    def step(self, t, inputs: ControllerInputs):
        """One tick at time t [s]: returns (joint velocities (6,) [m/s] for servo_jv, CoreState)."""
        error = None
        j = inputs.joints
        try:
            q = [float(x) for x in j]
            q_ok = len(q) == len(JOINT_NAMES) and all(map(math.isfinite, q))
        except (TypeError, ValueError):
            q_ok = False
        if q_ok:
            obs = inputs.observation
            new_obs = obs is not None and obs.valid and obs.stamp != self._obs_stamp
            if new_obs:
                self._obs_stamp = obs.stamp
            jac = inputs.jacobian
            new_jac = jac is not None and jac.stamp != self._jac_stamp
            if new_jac:
                self._jac_stamp = jac.stamp
            try:
                if self.robot is None:
                    if new_jac:
                        self.core.set_model(self.models.prepare(jac.q, jac.J, jac.a, jac.tip, jac.tip_angle))
                else:
                    self._slow_side(t, jac if new_jac else None, new_obs)
            except ValueError as exc:
                error = str(exc)
            self._q_seen = q
        qdot, state = self.core.step(t, inputs, error)
        return qdot, CoreState.from_compiled(state)

    def _slow_side(self, t, jac, new_obs) -> None:
        """The node's slow side before the tick at t [s] (class docstring), in the order its inputs reach the node:
        the model at a new observation, then at the Jacobian topic's J (the Jacobian node answers that observation),
        then the timer's step when due.  A model that fails (ValueError) is counted in ``model_errors`` with its
        reason in ``last_model_error`` and the previous one kept, as the node does."""
        if self._next_slow is None:
            self._next_slow = t + self.p.slow_period
        slow = t >= self._next_slow - 1e-12
        if slow:
            self.last_slow = t
            while self._next_slow <= t + 1e-12:
                self._next_slow += self.p.slow_period
        if new_obs:
            self._update_model(t, True)
        if jac is not None:
            try:
                self.models.jacobian(jac.J, jac.stamp)
            except ValueError as exc:       # the node drops such a message at its input
                self.model_errors += 1
                self.last_model_error = str(exc)
            else:
                self._update_model(t, False)    # a new J makes the model due at once (ModelKeeper.due)
        if slow:
            self._update_model(t, False)

    def _update_model(self, t, new_obs) -> None:
        if self._q_seen is None:      # the node's slow side sees no joints before the first tick
            return
        try:
            model = self.models.update(self.robot, t, self._q_seen, new_obs)
        except ValueError as exc:
            self.model_errors += 1
            self.last_model_error = str(exc)
            return
        if model is not None:
            self.core.set_model(model)
