"""Generators of good and bad messages, one family per input type of the suite (tests/test_malformed_inputs.py,
tests/test_faults.py, bench/soak.py).

Every bad message has exactly ONE defect, named by its `kind`, and `expected_cause` says under which diagnostics
cause (ctr_common.validate.InputError.cause) the consuming nodes count it.  Stamps are built from `now_s`, the
sender's ROS time [s] (all processes share the system clock).  SI units as in docs/architecture.md: joints [m],
velocities [m/s], angles [rad], forces [N].

    good_joint_state(now_s, positions)                      measured_js / sim/true_js / servo_jv (field=...)
    bad_joint_state(kind, now_s, positions, field)          JOINT_KINDS
    good_image(...) / bad_image(kind, now_s)                microscope/image_raw, IMAGE_KINDS
    bad_observation(kind, now_s)                            guidewire/observation, OBSERVATION_KINDS
    bad_jacobian(kind, now_s)                               kinematics/jacobian, JACOBIAN_KINDS
    bad_force(kind, now_s)                                  force/estimate, FORCE_KINDS
    good_wrench / bad_wrench(kind, now_s)                   measured_cf, WRENCH_KINDS
    good_command / bad_command(kind, now_s)                 operator/command, COMMAND_KINDS (+ CONTRADICTORY)
    good_joy / bad_joy(kind, now_s)                         joy, JOY_KINDS
    bad_set_mode_requests()                                 controller/set_mode requests that must be refused
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from ctr_msgs.msg import CtrJacobian, GuideWireObservation, OperatorCommand, TipForce
from ctr_msgs.srv import SetMode
from sensor_msgs.msg import Image, JointState, Joy

JOINTS = ("stage_x", "stage_y", "stage_z", "angle_tube", "stent_pusher", "guide_wire")
REST = {"stage_x": 0.0, "stage_y": 0.0, "stage_z": 0.0, "angle_tube": 0.0, "stent_pusher": 0.0,
        "guide_wire": 5.0e-3}          # robot.yaml wire_free_length: a straight free wire
STALE_S = 5.0                          # older than every node's age limit (largest: controller inputs 1 s)
FUTURE_S = 5.0                         # further ahead than every node's max_future_s (50 ms)
FRAME_O = "ctr_O"


def stamp(t_s: float) -> Time:
    """builtin_interfaces/Time of t_s [s] (t_s <= 0 gives the zero stamp)."""
    if t_s <= 0:
        return Time()
    sec = int(math.floor(t_s))
    return Time(sec=sec, nanosec=min(int(round((t_s - sec) * 1e9)), 999_999_999))


def _stamped_time(kind: str, now_s: float) -> float:
    return {"stale": now_s - STALE_S, "future": now_s + FUTURE_S, "zero_stamp": 0.0}.get(kind, now_s)


# stamp defects shared by every stamped type, with the cause of ctr_common.validate.check_stamp
STAMP_KINDS = {"stale": "stale", "future": "future", "zero_stamp": "no_stamp"}


# ---------------------------------------------------------------------------------------------- JointState
def good_joint_state(now_s: float, positions: dict | None = None, field: str = "position") -> JointState:
    """All six joints, in JOINTS order, with `positions` [m] (or velocities [m/s] when field='velocity')."""
    p = dict(REST if positions is None else positions)
    m = JointState(name=list(JOINTS))
    m.header.stamp = stamp(now_s)
    setattr(m, field, [float(p[j]) for j in JOINTS])
    return m


# Every kind below is malformed for every consumer of the joint state, whichever joints it needs (the vision
# node needs stage_x/y, the force node guide_wire, the others all six): the defect touches all of them.
JOINT_KINDS = {
    "nan": "non_finite", "inf": "non_finite", "neg_inf": "non_finite",
    "too_few_values": "bad_size", "too_many_values": "bad_size", "empty_values": "bad_size",
    "duplicate_name": "bad_names",
    "missing_joints": "missing_joint", "unknown_names": "missing_joint", "no_names": "missing_joint",
    **STAMP_KINDS,
}


def bad_joint_state(kind: str, now_s: float, positions: dict | None = None, field: str = "position") -> JointState:
    """A JointState with one defect `kind` (a key of JOINT_KINDS)."""
    m = good_joint_state(_stamped_time(kind, now_s), positions, field)
    vals = list(getattr(m, field))
    names = list(m.name)
    if kind in ("nan", "inf", "neg_inf"):
        vals = [{"nan": math.nan, "inf": math.inf, "neg_inf": -math.inf}[kind]] * len(vals)
    elif kind == "too_few_values":
        vals = vals[:-1]
    elif kind == "too_many_values":
        vals = vals + [0.0]
    elif kind == "empty_values":
        vals = []
    elif kind == "duplicate_name":
        names[1] = names[0]
    elif kind == "missing_joints":   # every consumer needs at least one of stage_x / guide_wire
        keep = [i for i, n in enumerate(names) if n not in ("stage_x", "stage_y", "guide_wire")]
        names, vals = [names[i] for i in keep], [vals[i] for i in keep]
    elif kind == "unknown_names":
        names = [n if n not in ("stage_x", "stage_y", "guide_wire") else n + "_typo" for n in names]
    elif kind == "no_names":
        names, vals = [], []
    elif kind not in STAMP_KINDS:
        raise KeyError(kind)
    m.name = names
    setattr(m, field, vals)
    return m


# servo_jv at the driver: an unknown joint name is its own cause there (the driver knows all six)
SERVO_KINDS = {**{k: v for k, v in JOINT_KINDS.items() if k not in ("missing_joints", "unknown_names")},
               "unknown_names": "unknown_joint", "no_names": "missing_joint"}


# ---------------------------------------------------------------------------------------------------- Image
def good_image(now_s: float, pixels: np.ndarray) -> Image:
    """mono8 Image of a (H, W) uint8 array."""
    h, w = pixels.shape
    m = Image(height=h, width=w, encoding="mono8", is_bigendian=0, step=w, data=pixels.tobytes())
    m.header.stamp = stamp(now_s)
    m.header.frame_id = "ctr_camera"
    return m


IMAGE_KINDS = {
    "rgb8": "encoding", "mono16": "encoding", "bgr8": "encoding", "empty_encoding": "encoding",
    "zero_size": "empty", "zero_height": "empty",
    "padded_step": "bad_step", "short_step": "bad_step",
    "truncated": "bad_size", "oversized": "bad_size", "no_data": "bad_size",
    **STAMP_KINDS,
}


def bad_image(kind: str, now_s: float, h: int = 48, w: int = 64) -> Image:
    """A small Image with one defect `kind` (a key of IMAGE_KINDS); well-formed apart from it."""
    img = good_image(_stamped_time(kind, now_s), np.full((h, w), 128, np.uint8))
    if kind in ("rgb8", "mono16", "bgr8"):
        img.encoding = kind
        bpp = 2 if kind == "mono16" else 3
        img.step = bpp * w
        img.data = bytes(bpp * w * h)
    elif kind == "empty_encoding":
        img.encoding = ""
    elif kind == "zero_size":
        img.height, img.width, img.step, img.data = 0, 0, 0, b""
    elif kind == "zero_height":
        img.height, img.data = 0, b""
    elif kind == "padded_step":
        img.step = w + 4
        img.data = bytes((w + 4) * h)
    elif kind == "short_step":
        img.step = w - 1
        img.data = bytes((w - 1) * h)
    elif kind == "truncated":
        img.data = bytes(w * h - w // 2)
    elif kind == "oversized":
        img.data = bytes(w * h + 7)
    elif kind == "no_data":
        img.data = b""
    elif kind not in STAMP_KINDS:
        raise KeyError(kind)
    return img


# ------------------------------------------------------------------------------------------ observations
def good_observation(now_s: float) -> GuideWireObservation:
    """A valid observation of a straight 5 mm wire along x_O (frame O)."""
    m = GuideWireObservation(valid=True, confidence=0.9, exit_angle=0.0, tip_angle=0.0)
    m.header.stamp = stamp(now_s)
    m.header.frame_id = FRAME_O
    m.tip.x = 5e-3
    m.centerline_x = list(np.linspace(0, 5e-3, 11))
    m.centerline_y = [0.0] * 11
    return m


# Defects that EVERY consumer must reject (the controller reads the stamp, frame, tip and tip_angle).
OBSERVATION_KINDS = {"nan_tip": "non_finite", "inf_tip": "non_finite", "nan_tip_angle": "non_finite",
                     "inf_tip_angle": "non_finite", "frame_world": "bad_frame", "frame_empty": "bad_frame",
                     **STAMP_KINDS}
# Defects in fields only the Jacobian and force nodes read (the controller ignores these fields).
OBSERVATION_PARTIAL_KINDS = {"nan_exit": "non_finite", "nan_exit_angle": "non_finite",
                             "nan_centerline": "non_finite", "centerline_mismatch": "bad_size",
                             "confidence_high": "bad_confidence", "confidence_negative": "bad_confidence",
                             "nan_hole": "bad_hole", "negative_inserted_length": "bad_hole"}


def bad_observation(kind: str, now_s: float) -> GuideWireObservation:
    m = good_observation(_stamped_time(kind, now_s))
    if kind == "nan_tip":
        m.tip.y = math.nan
    elif kind == "inf_tip":
        m.tip.x = math.inf
    elif kind == "nan_tip_angle":
        m.tip_angle = math.nan
    elif kind == "inf_tip_angle":
        m.tip_angle = -math.inf
    elif kind == "frame_world":
        m.header.frame_id = "ctr_world"
    elif kind == "frame_empty":
        m.header.frame_id = ""
    elif kind == "nan_exit":
        m.exit.x = math.nan
    elif kind == "nan_exit_angle":
        m.exit_angle = math.nan
    elif kind == "nan_centerline":
        m.centerline_y = [0.0] * 5 + [math.nan] + [0.0] * 5
    elif kind == "centerline_mismatch":
        m.centerline_y = [0.0] * 7
    elif kind == "confidence_high":
        m.confidence = 1.5
    elif kind == "confidence_negative":
        m.confidence = -0.2
    elif kind == "nan_hole":
        m.hole_valid, m.hole.x, m.hole.y, m.inserted_length = True, math.nan, 0.0, 1e-3
    elif kind == "negative_inserted_length":
        m.hole_valid, m.hole.x, m.hole.y, m.inserted_length = True, 4e-3, 0.0, -1e-3
    elif kind not in STAMP_KINDS:
        raise KeyError(kind)
    return m


# ------------------------------------------------------------------------------------------------ Jacobian
def good_jacobian(now_s: float) -> CtrJacobian:
    m = CtrJacobian(joint_names=list(JOINTS), rows=3, cols=6)
    m.header.stamp = stamp(now_s)
    m.header.frame_id = FRAME_O
    J = np.zeros((3, 6))
    J[:, :3] = np.eye(3)
    J[0, 5] = 1.0
    m.data = J.ravel().tolist()
    return m


JACOBIAN_KINDS = {"data_short": "bad_size", "data_long": "bad_size", "rows_2": "bad_size",
                  "cols_vs_names": "bad_size", "rows_cols_zero": "bad_size", "nan_data": "non_finite",
                  "inf_data": "non_finite", "missing_column": "missing_joint", "frame_world": "bad_frame",
                  **STAMP_KINDS}


def bad_jacobian(kind: str, now_s: float) -> CtrJacobian:
    m = good_jacobian(_stamped_time(kind, now_s))
    d = list(m.data)
    if kind == "data_short":
        m.data = d[:-1]
    elif kind == "data_long":
        m.data = d + [0.0, 0.0, 0.0]
    elif kind == "rows_2":
        m.rows, m.data = 2, d[:12]
    elif kind == "cols_vs_names":
        m.cols = 5
        m.data = d[:15]
    elif kind == "rows_cols_zero":
        m.rows, m.cols = 0, 0
    elif kind == "nan_data":
        d[4] = math.nan
        m.data = d
    elif kind == "inf_data":
        d[0] = math.inf
        m.data = d
    elif kind == "missing_column":
        m.joint_names = list(JOINTS[:-1]) + ["guide_wire_typo"]
    elif kind == "frame_world":
        m.header.frame_id = "ctr_world"
    elif kind not in STAMP_KINDS:
        raise KeyError(kind)
    return m


# --------------------------------------------------------------------------------------------------- force
def good_force(now_s: float) -> TipForce:
    """A valid, small (0.1 mN) force estimate with a PSD covariance."""
    m = TipForce(valid=True, magnitude=1e-4, vertical=1e-4, direction=0.0, residual=1e-6)
    m.header.stamp = stamp(now_s)
    m.header.frame_id = FRAME_O
    m.force.y = 1e-4
    m.covariance = [1e-10, 0.0, 0.0, 1e-10]
    return m


FORCE_KINDS = {"nan_force": "non_finite", "inf_force": "non_finite", "nan_covariance": "non_finite",
               **STAMP_KINDS}
# Finite but not a covariance: negative variance, indefinite, asymmetric (dropped: the force limit's upper bound
# would lose its margin).
FORCE_NON_PSD_KINDS = {"negative_variance": "non_psd", "indefinite": "non_psd", "asymmetric": "non_psd"}


def bad_force(kind: str, now_s: float) -> TipForce:
    m = good_force(_stamped_time(kind, now_s))
    if kind == "nan_force":
        m.force.x = math.nan
    elif kind == "inf_force":
        m.force.y = math.inf
    elif kind == "nan_covariance":
        m.covariance = [math.nan, 0.0, 0.0, 1e-10]
    elif kind == "negative_variance":
        m.covariance = [-1e-6, 0.0, 0.0, -1e-6]
    elif kind == "indefinite":
        m.covariance = [1e-10, 1e-6, 1e-6, 1e-10]
    elif kind == "asymmetric":
        m.covariance = [1e-10, 1e-6, -1e-6, 1e-10]
    elif kind not in STAMP_KINDS:
        raise KeyError(kind)
    return m


def good_wrench(now_s: float, fx: float = 0.0) -> WrenchStamped:
    """measured_cf: a known tip force fx [N] along x_O (0: the force node's "no contact")."""
    m = WrenchStamped()
    m.header.stamp = stamp(now_s)
    m.header.frame_id = FRAME_O
    m.wrench.force.x = float(fx)
    return m


WRENCH_KINDS = {"nan_force": "non_finite", "inf_force": "non_finite", "wrong_frame": "bad_frame", **STAMP_KINDS}


def bad_wrench(kind: str, now_s: float) -> WrenchStamped:
    m = good_wrench(_stamped_time(kind, now_s), 1e-4)
    if kind == "nan_force":
        m.wrench.force.x = math.nan
    elif kind == "inf_force":
        m.wrench.force.z = -math.inf
    elif kind == "wrong_frame":
        m.header.frame_id = "ctr_world"
    elif kind not in STAMP_KINDS:
        raise KeyError(kind)
    return m


# --------------------------------------------------------------------------------------------- operator
def good_command(now_s: float, enabled: bool = True, **rates) -> OperatorCommand:
    """An operator command; rates angle_rate [rad/s], feed_rate, stent_rate [m/s], stage_velocity (3,) [m/s]."""
    m = OperatorCommand(enabled=enabled, angle_rate=float(rates.get("angle_rate", 0.0)),
                        feed_rate=float(rates.get("feed_rate", 0.0)), stent_rate=float(rates.get("stent_rate", 0.0)),
                        stage_velocity=[float(v) for v in rates.get("stage_velocity", (0.0, 0.0, 0.0))])
    m.header.stamp = stamp(now_s)
    return m


COMMAND_KINDS = {"nan_angle_rate": "non_finite", "inf_feed_rate": "non_finite", "nan_stent_rate": "non_finite",
                 "nan_stage": "non_finite", "inf_stage": "non_finite", **STAMP_KINDS}
# Well-formed but contradictory: the deadman released with rates set.  Accepted (counted as accepted) and
# must give zero motion.
CONTRADICTORY_KINDS = ("disabled_with_rates", "disabled_with_stage_jog")


def bad_command(kind: str, now_s: float) -> OperatorCommand:
    m = good_command(_stamped_time(kind, now_s))
    if kind == "nan_angle_rate":
        m.angle_rate = math.nan
    elif kind == "inf_feed_rate":
        m.feed_rate = math.inf
    elif kind == "nan_stent_rate":
        m.stent_rate = math.nan
    elif kind == "nan_stage":
        m.stage_velocity = [0.0, math.nan, 0.0]
    elif kind == "inf_stage":
        m.stage_velocity = [-math.inf, 0.0, 0.0]
    elif kind == "disabled_with_rates":
        m.enabled, m.angle_rate, m.feed_rate, m.stent_rate = False, 0.1, 1e-3, 1e-3
    elif kind == "disabled_with_stage_jog":
        m.enabled = False
        m.stage_velocity = [1e-3, -1e-3, 1e-3]
    elif kind not in STAMP_KINDS:
        raise KeyError(kind)
    return m


# ------------------------------------------------------------------------------------------------------ Joy
N_AXES, N_BUTTONS = 6, 5   # ctr_control.teleop: axes 0..5, buttons 0 (deadman) .. 4


def good_joy(now_s: float, deadman: bool = True, axes=None) -> Joy:
    """Deadman held (by default), no mode button, axes inside [-1, 1] (zero by default)."""
    m = Joy(axes=[float(a) for a in (axes if axes is not None else [0.0] * N_AXES)],
            buttons=[1 if deadman else 0] + [0] * (N_BUTTONS - 1))
    m.header.stamp = stamp(now_s)
    return m


# teleop's cause names (ctr_control.teleop_node._cause); out-of-range axes are reported under non_finite there
JOY_KINDS = {"nan_axis": "non_finite", "inf_axis": "non_finite", "axis_over": "out_of_range",
             "axis_under": "out_of_range", "too_few_axes": "too_few", "no_axes": "too_few",
             "too_few_buttons": "too_few", "no_buttons": "too_few"}


def bad_joy(kind: str, now_s: float) -> Joy:
    """A Joy with one defect; each also holds the deadman and presses a mode button (ADVANCE, index 3), so a
    leak would show as a mode request or motion."""
    m = good_joy(now_s)
    m.buttons = [1, 0, 0, 1, 0]
    ax = [0.0] * N_AXES
    if kind == "nan_axis":
        ax[4] = math.nan
    elif kind == "inf_axis":
        ax[0] = math.inf
    elif kind == "axis_over":
        ax[3] = 1.5
    elif kind == "axis_under":
        ax[1] = -7.0
    elif kind == "too_few_axes":
        ax = ax[:3]
    elif kind == "no_axes":
        ax = []
    elif kind == "too_few_buttons":
        m.buttons = [1, 0]
    elif kind == "no_buttons":
        m.buttons = []
    else:
        raise KeyError(kind)
    m.axes = ax
    return m


# --------------------------------------------------------------------------------------------- set_mode
def bad_set_mode_requests() -> list[tuple[str, SetMode.Request]]:
    """(kind, request) pairs that the controller must refuse from IDLE with a straight wire along x_O:
    invalid mode numbers, non-finite or out-of-plane vessel directions, ADVANCE with x_T not parallel."""
    out = []

    def req(mode, d=(0.0, 0.0, 0.0)):
        r = SetMode.Request(mode=mode)
        r.vessel_direction.x, r.vessel_direction.y, r.vessel_direction.z = (float(v) for v in d)
        return r

    for mode in (4, 5, 17, 128, 255):
        out.append((f"mode_{mode}", req(mode)))
    for name, d in (("nan", (math.nan, 0, 0)), ("inf", (0, math.inf, 0)), ("neg_inf", (-math.inf, 1, 0))):
        out.append((f"orient_{name}_direction", req(1, d)))
        out.append((f"advance_{name}_direction", req(2, d)))
    out.append(("advance_out_of_plane", req(2, (0.0, 0.0, 1.0))))
    out.append(("advance_perpendicular", req(2, (0.0, 1.0, 0.0))))
    out.append(("advance_backwards", req(2, (-1.0, 0.0, 0.0))))
    out.append(("idle_nan_direction", req(0, (math.nan, math.nan, math.nan))))
    return out


# ----------------------------------------------------------------------------------- monitors (for tests)
class DiagnosticsMonitor:
    """The latest diagnostics values per node (status.name, e.g. '/ctr_controller') as {key: str}."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticArray

        from ctr_common.node_util import DEFAULT_QOS

        self.latest: dict[str, dict[str, str]] = {}
        self.levels: dict[str, int] = {}
        self.messages: dict[str, str] = {}
        self.count = 0
        self.updates: dict[str, int] = {}  # statuses received per node
        self.stamps: dict[str, float] = {}  # header stamp [s] of each node's latest status (its clock)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on, DEFAULT_QOS)

    def _on(self, msg):
        for st in msg.status:
            self.latest[st.name] = {kv.key: kv.value for kv in st.values}
            self.levels[st.name] = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
            self.messages[st.name] = st.message
            self.updates[st.name] = self.updates.get(st.name, 0) + 1
            self.stamps[st.name] = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.count += 1

    def wait_fresh(self, ros, names, n: int = 2, timeout: float = 5.0) -> None:
        """Wait until every node in `names` ('/ctr_x') has published `n` more statuses than now: its counters
        then include everything it received before this call (a status counted in an earlier period may not)."""
        start = {nm: self.updates.get(nm, 0) for nm in names}
        ros.wait_until(lambda: all(self.updates.get(nm, 0) >= start[nm] + n for nm in names), timeout,
                       f"{n} fresh diagnostics of each of {sorted(names)}")

    def value(self, node: str, key: str, default: float = 0.0) -> float:
        v = self.latest.get(node, {}).get(key)
        try:
            return float(v) if v is not None else default
        except ValueError:
            return default

    def dropped(self, node: str, topic: str, cause: str | None = None) -> int:
        return int(self.value(node, f"{topic}.dropped" if cause is None else f"{topic}.dropped_{cause}"))

    def accepted(self, node: str, topic: str) -> int:
        return int(self.value(node, f"{topic}.accepted"))

    def causes(self, node: str, topic: str) -> dict[str, int]:
        pre = f"{topic}.dropped_"
        return {k[len(pre):]: int(v) for k, v in self.latest.get(node, {}).items() if k.startswith(pre)}


class ServoMonitor:
    """Checks every servo_jv (JointState velocities) it receives: finite, named joints, within the limits of
    robot.yaml; keeps the largest |v| per joint [m/s], the count of violations and (receive time, stamp, v)."""

    def __init__(self, node, topic: str, limits: dict[str, float], keep: bool = False):
        from ctr_common.node_util import SERVO_QOS

        self.limits = dict(limits)
        self.max_abs = {j: 0.0 for j in limits}
        self.count = 0
        self.nonfinite = 0
        self.over_limit = 0
        self.bad_names = 0
        self.nonzero = 0
        self.keep = keep
        self.samples: list = []
        self._clock = node.get_clock()
        node.create_subscription(JointState, topic, self._on, SERVO_QOS)

    def _on(self, msg):
        self.count += 1
        v = list(msg.velocity)
        if list(msg.name) != list(self.limits) or len(v) != len(msg.name):
            self.bad_names += 1
            return
        if not all(math.isfinite(x) for x in v):
            self.nonfinite += 1
            return
        nz = False
        for j, x in zip(msg.name, v):
            a = abs(x)
            if a > self.max_abs[j]:
                self.max_abs[j] = a
            if a > self.limits[j] * (1 + 1e-9):
                self.over_limit += 1
            nz = nz or a > 0.0
        self.nonzero += nz
        if self.keep:
            self.samples.append((self._clock.now().nanoseconds * 1e-9,
                                 msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, v))


def velocity_limits(robot_yaml=None) -> dict[str, float]:
    """{joint: max_velocity [m/s]} from ctr_kinematics/config/robot.yaml, in JOINTS order."""
    from pathlib import Path

    import yaml

    default = Path(__file__).resolve().parents[1] / "ctr_kinematics" / "config" / "robot.yaml"
    path = Path(robot_yaml) if robot_yaml else default
    doc = yaml.safe_load(path.read_text())
    table = doc.get("joints") or doc.get("joint_limits") or {}
    return {j: float(table[j]["max_velocity"]) for j in JOINTS}
