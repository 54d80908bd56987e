"""Controller node: the compiled 1 kHz tick (ctr_control._core.ControllerRt) and its slow side in Python.

A thin adapter (the house rule): parameters, topics, QoS, timing.  The laws, the supervisor, the backlash model and
the mode machine are compiled (src/core.cpp) and documented in ctr_control.core / laws / backlash / supervisor /
modes; the robot model in ctr_kinematics.stent_robot.

Threads.  Three compiled threads of this process hold no GIL and never wait on the middleware or on Python:
the tick (SCHED_FIFO ``realtime_priority``, absolute 1 ms deadlines), the taker (rcl_wait / rcl_take of
measured_js, operator/command, estop, force/estimate and measured_cf, each validated and handed over through a
try-lock slot) and the publisher (servo_jv through rcl_publish).  The executor thread (Python) keeps what runs at
50 Hz or slower: the observations and the Jacobian topic (validated, handed over), the robot model's evaluation
and the law matrices (core.ModelKeeper: at each valid observation and, at state_rate_hz, every model_period_s when
the joints or the Jacobian changed), the services, controller/state at state_rate_hz and the diagnostics.  The
closed-loop harness runs the same slow side on the same schedule (core.ControllerCore); a test steps this node by
hand (``manual``) beside it.

Subscribes (relative names)
  measured_js (sensor_msgs/JointState, SERVO_QOS; compiled taker): joint ENCODER positions [m], all six joints;
    older than joint_state_timeout_s on arrival, out of order, non-finite, duplicate or missing names: dropped.
  operator/command (ctr_msgs/OperatorCommand, DEFAULT_QOS; compiled taker): older than command_timeout_s on
    arrival or non-finite: dropped (the tick zeroes motion when the latest one ages).
  estop (std_msgs/Bool, LATCHED_QOS; compiled taker): true -> zero command and FAULT until released and reset.
  force/estimate (ctr_msgs/TipForce, DEFAULT_QOS; compiled taker): the tip force and its covariance, frame O; a
    valid one with a non-finite force or a covariance that is not symmetric positive semi-definite: dropped.
  measured_cf (geometry_msgs/WrenchStamped, DEFAULT_QOS, frame_id "ctr_O"; compiled taker): the force node's
    KNOWN force (a valid estimate, or zero for "no contact"); its stamp arms the "force sensing lost" hold.
  guidewire/observation (ctr_msgs/GuideWireObservation, DEFAULT_QOS; Python): frame O (placed at the stage
    encoders at the image stamp, core.py "Observation frame"); frame_id must be "ctr_O".
  kinematics/jacobian (ctr_msgs/CtrJacobian, DEFAULT_QOS; Python): the tip Jacobian at the observed pose (3x6,
    rows v_B in frame O); used in place of the local model's J while no older than jacobian_max_age_s.
Publishes
  servo_jv (sensor_msgs/JointState, SERVO_QOS; compiled publisher): velocity [m/s] for the six joints, every
    tick (header stamp = the tick's wake-up instant).
  controller/state (ctr_msgs/ControllerState, LATCHED_QOS, state_rate_hz): mode; fault = the FAULT reason, else
    the latest refusal or the rules that acted (";"-joined); tip reference / estimate in W0 (frame_id
    "ctr_world"); loop_rate [Hz] and loop_period_p99 [s] over the last second.
  diagnostics (1 Hz): drop counters per input and cause, loop rate, p99, late ticks, gaps, samples the publisher
    thread could not send, mode, ``feed_load_n`` / ``feed_bound_n`` (the guide wire's axial load from measured_js
    and its bound in the force hold, with controller.yaml feed_force; nan / 0 without an estimate), and
    ``latency.{observation,force}_to_tick_p{50,95}_s``: from the image stamp to the first tick that used the
    observation / force estimate (the last 256 of each).
Services
  controller/set_mode (ctr_msgs/srv/SetMode): answered by the tick (ModeMachine) within a few periods.
  controller/auto_orient (std_srvs/Trigger): TOGGLES auto-orient (seed eq. 25 target for theta_L2, driven in
    ORIENT); success false with the reason when not in ORIENT or no vessel direction is known.  Chosen over an
    OperatorCommand flag because OperatorCommand is a continuous stream and the toggle is an event (the teleop
    node calls it on a button press, as it calls set_mode).
"""
from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
from ctr_msgs.msg import ControllerState, CtrJacobian, GuideWireObservation
from ctr_msgs.msg import OperatorCommand as OperatorCommandMsg
from ctr_msgs.msg import TipForce
from ctr_msgs.srv import SetMode
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from ctr_common.config import config_file
from ctr_common.contract import JOINT_NAMES
from ctr_common.deadline import pin_other_threads
from ctr_common.inputs import FRAME_O, FRAME_WORLD, parse_observation
from ctr_common.node_util import (DEFAULT_QOS, LATCHED_QOS, SERVO_QOS, Diagnostics, PolledSubscription, declare,
                                  declare_realtime, declare_record_taps, now_seconds, run)
from ctr_common.rt import DropBridge, loop_rate, loop_values, pointer, publisher_values
from ctr_common.validate import InputError, check_stamp, require_finite, require_frame, stamp_seconds
from ctr_control import _core
from ctr_control.core import NODE_PARAMETERS, CoreParams, CoreState, ModelKeeper, node_core_params
from ctr_control.modes import Mode
from ctr_control.supervisor import JointLimits

MODE_ANSWER_TIMEOUT_S = 0.25  # [s] a mode request the tick has not answered by then is refused with that reason
LOOP_STATS_PERIOD_S = 0.25  # [s] how often controller/state's loop_rate and loop_period_p99 are recomputed


def _default_core_yaml() -> str:
    return config_file("ctr_control", "controller.yaml")


class ControllerNode(Node):
    """controller: the 1 kHz mode I / mode II controller (module docstring)."""

    def __init__(self, manual: bool = False, **kwargs):
        """``manual``: for tests that step the node themselves: no tick thread and no slow-side timer; the test
        calls ``rt.tick_once()`` and ``slow_tick()`` (the same tick and the same slow side)."""
        super().__init__("controller", **kwargs)
        # the core's configuration: controller.yaml and these (core.node_core_params, which the harness runs too)
        core_values = {name: declare(self, name, default, text) for name, (default, text) in NODE_PARAMETERS.items()}
        core_yaml = declare(self, "core_config", "", "controller.yaml of the core (''= the installed one) [path]")
        robot_yaml = declare(self, "robot_config", "", "robot.yaml (''= ctr_kinematics' installed one) [path]")
        self._max_future = declare(self, "max_future_s", 0.05, "inputs stamped further ahead are dropped [s]")
        self._max_age = declare(self, "max_input_age_s", 1.0,
                                "observation/force/jacobian older on arrival are dropped [s]")
        rt = declare_realtime(self, 20, "the 1 kHz control thread; 0 = normal scheduling (then the loop shares the "
                              "CPU with every other node)")

        from ctr_kinematics.stent_robot import StentRobot, default_robot_yaml

        robot_path = robot_yaml or str(default_robot_yaml())
        self.robot = StentRobot.from_yaml(robot_path, centerline_points=2)
        params = node_core_params(core_yaml or _default_core_yaml(), core_values)
        self.params = params  # the core's configuration (CoreParams), as the node runs it
        self.models = ModelKeeper.from_params(params)
        self.rt = _core.ControllerRt(params.compiled(), JointLimits.from_yaml(robot_path).compiled(),
                                     list(JOINT_NAMES), self._rt_settings(params, rt))

        self._model = None        # the latest model handed over: SimpleNamespace(J, a, q, tip, tip_angle)
        self._refusal = ""
        self._loop_figures = None  # (monotonic time [s], rate [Hz], period p99 [s]) for controller/state

        self.diag = Diagnostics(self, status_fn=self._status)
        self._drops = DropBridge(self.diag, self.rt.drop_counts, self.get_logger(), topics=(
            "measured_js", "operator/command", "estop", "force/estimate", "measured_cf"))
        self._pub_servo = self.create_publisher(JointState, "servo_jv", SERVO_QOS)
        self._pub_state = self.create_publisher(ControllerState, "controller/state", LATCHED_QOS)
        self._rt_inputs = [PolledSubscription(self, typ, topic, qos) for typ, topic, qos in (
            (JointState, "measured_js", SERVO_QOS), (OperatorCommandMsg, "operator/command", DEFAULT_QOS),
            (Bool, "estop", LATCHED_QOS), (TipForce, "force/estimate", DEFAULT_QOS),
            (WrenchStamped, "measured_cf", DEFAULT_QOS))]
        self.create_subscription(GuideWireObservation, "guidewire/observation", self._on_obs, DEFAULT_QOS)
        self.create_subscription(CtrJacobian, "kinematics/jacobian", self._on_jacobian, DEFAULT_QOS)
        self.create_service(SetMode, "controller/set_mode", self._srv_set_mode)
        self.create_service(Trigger, "controller/auto_orient", self._srv_auto_orient)
        if not manual:
            self.create_timer(params.slow_period, self.slow_tick)
        self.rt.start(pointer(self.context.handle), pointer(self.get_clock().handle),
                      *(pointer(s.handle) for s in self._rt_inputs),
                      pointer(self._pub_servo.handle), taps=declare_record_taps(self, ("servo_jv",)), manual=manual)
        self.get_logger().info(pin_other_threads(rt["realtime_cpu"]))

    def _rt_settings(self, params: CoreParams, rt: dict):
        """The compiled tick's settings: its period [s], the inputs' timeouts and ages [s] and the threads' SCHED_FIFO
        priorities (``rt``: declare_realtime's dict; the taker and publisher at realtime_priority - 5 with
        realtime_executor, else normal)."""
        settings = _core.RtSettings()
        settings.period = params.period
        settings.joint_state_timeout = params.supervisor.joint_state_timeout
        settings.command_timeout = params.supervisor.command_timeout
        settings.max_input_age = float(self._max_age)
        settings.max_future = float(self._max_future)
        prio = rt["realtime_priority"] or 0
        settings.priority = int(prio)
        settings.io_priority = max(1, prio - 5) if (prio and rt["realtime_others"]) else 0
        return settings

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def close(self):
        """Stop the compiled threads (before destroy_node: the rcl entities they use are this node's)."""
        self.rt.stop()
        for sub in self._rt_inputs:
            sub.close()

    # ---- what the tick last reported ------------------------------------------------------------------------
    def snapshot(self):
        """The tick's latest state (a dict: CoreState's fields, joints, context, ticks, estop), None before the
        first tick."""
        return self.rt.snapshot()

    @property
    def ticks(self) -> int:
        s = self.snapshot()
        return 0 if s is None else int(s["ticks"])

    @property
    def estop(self) -> bool:
        s = self.snapshot()
        return bool(s and s["estop"])

    @property
    def known_force(self) -> bool:
        """A measured_cf has been accepted (the "force sensing lost" rule is armed)."""
        s = self.snapshot()
        return bool(s and s["known_force"])

    @property
    def force_arrivals(self) -> list:
        """Node-clock times [s] at which the last valid force/estimate messages were taken in (compiled taker)."""
        return self.rt.force_arrivals()

    def mode(self):
        s = self.snapshot()
        return None if s is None else Mode(s["mode"])

    def loop_stats(self) -> tuple[float, float]:
        """(rate [Hz], period p99 [s]) of the 1 kHz thread over the last second."""
        return loop_rate(self.rt.loop_stats())

    # ---- slow side (executor thread) ------------------------------------------------------------------------
    def _status(self):
        self._drops.sync()
        stats = self.rt.loop_stats()
        values = loop_values(stats)
        values.update(publisher_values(self.rt.publisher_stats()))
        s = self.snapshot()
        mode = Mode(s["mode"]).name if s is not None else "starting"
        values.update({"mode": mode, "ticks": self.ticks})
        if self.params.feed_force is not None and s is not None:
            # the guide wire's axial load (nan: no estimate, e.g. measured_js without efforts or samples too sparse)
            values["feed_load_n"] = f"{s['feed_load']:.6g}"
            values["feed_bound_n"] = f"{s['feed_bound']:.6g}"
        # the latency chain's last link: image stamp to the first tick that used its observation / force estimate
        for key, lat in (("observation", self.rt.observation_latencies()), ("force", self.rt.force_latencies())):
            if lat:
                p50, p95 = np.percentile(lat, [50, 95])
                values[f"latency.{key}_to_tick_p50_s"] = f"{p50:.4f}"
                values[f"latency.{key}_to_tick_p95_s"] = f"{p95:.4f}"
        level, msg = DiagnosticStatus.OK, f"{mode}, {values['loop_rate_hz']} Hz"
        if s is not None and s["mode"] == Mode.FAULT:
            level, msg = DiagnosticStatus.ERROR, f"FAULT: {s['fault']}"
        return level, msg, values

    def _stamp(self, header, max_age, now_s: float):
        t = stamp_seconds(header.stamp.sec, header.stamp.nanosec)
        check_stamp(t, now_s, max_age, self._max_future)
        return t

    def _on_jacobian(self, msg):
        try:
            t = self._stamp(msg.header, self._max_age, now_seconds(self))
            if msg.rows != 3 or msg.cols != len(msg.joint_names) or len(msg.data) != msg.rows * msg.cols:
                raise InputError("bad_size", f"rows {msg.rows} x cols {msg.cols} vs {len(msg.data)} values and "
                                 f"{len(msg.joint_names)} joint names (need 3 rows)")
            require_frame(msg.header, "", FRAME_O)
            data = np.asarray(msg.data, dtype=float).reshape(3, msg.cols)
            require_finite("jacobian data", data)
            cols = {n: i for i, n in enumerate(msg.joint_names)}
            missing = [n for n in JOINT_NAMES if n not in cols]
            if missing:
                raise InputError("missing_joint", f"jacobian lacks column(s) {missing}")
            J = data[:, [cols[n] for n in JOINT_NAMES]]
        except InputError as err:
            self.diag.drop("kinematics/jacobian", err)
            return
        self.models.jacobian(J, t)
        self._update_model(now_seconds(self))     # a new J makes the model due at once (core.ModelKeeper.due)
        self.diag.counter("kinematics/jacobian").ok()   # after the hand-over: a test that waits on it sees it done

    def _on_obs(self, msg):
        now = now_seconds(self)
        try:  # every field, also those the core does not read: a half-corrupt observation is not trusted
            obs = parse_observation(msg, now, self._max_age, self._max_future)
            if obs.valid:
                require_finite("observation", msg.tip.z)
        except InputError as err:
            self.diag.drop("guidewire/observation", err)
            return
        self.rt.set_observation((msg.tip.x, msg.tip.y, msg.tip.z), float(msg.tip_angle), obs.stamp, bool(obs.valid),
                                float(msg.exit_angle), (msg.exit.x, msg.exit.y, msg.exit.z))
        if obs.valid:
            self._update_model(now, new_observation=True)
        self.diag.counter("guidewire/observation").ok()  # after the hand-overs (as _on_jacobian)

    def _update_model(self, now_s: float, new_observation=False):
        """Evaluate the local model at the latest joints (core.ModelKeeper's policy) and hand it to the tick."""
        s = self.snapshot()
        if s is None or s["joints"] is None:
            return
        q = np.asarray(s["joints"], dtype=float)
        try:
            model = self.models.update(self.robot, now_s, q, new_observation)
        except ValueError as err:
            self.diag.drop("model", "model_error", str(err))
            return
        if model is None:
            return
        self.rt.set_model(model)
        self._model = SimpleNamespace(J=self.models.last_jacobian, q=q, stamp=now_s)

    def slow_tick(self):
        """state_rate_hz: the model when due, then controller/state."""
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        self._update_model(t)
        s = self.snapshot()
        if s is None:
            return
        try:
            self._publish_state(now, s)
        except Exception as exc:  # noqa: BLE001 - e.g. publishing during shutdown; counted, never fatal
            self.diag.drop("controller/state", "exception", repr(exc))

    def _publish_state(self, now, s):
        """controller/state from the tick's latest snapshot; now = the node clock (rclpy Time)."""
        st = CoreState.from_compiled({k: s[k] for k in CoreState.__dataclass_fields__})
        # the loop's figures over the last second, refreshed every LOOP_STATS_PERIOD_S (reading the tick's window
        # of ~1000 tick times at every 50 Hz state cost this process 1 % of a core)
        t = time.monotonic()
        if self._loop_figures is None or t - self._loop_figures[0] >= LOOP_STATS_PERIOD_S:
            self._loop_figures = (t, *self.loop_stats())
        rate, p99 = self._loop_figures[1:]
        msg = ControllerState()
        msg.header.stamp = now.to_msg()
        msg.header.frame_id = FRAME_WORLD
        msg.mode = int(st.mode)
        msg.fault = st.fault_text(self._refusal)
        msg.tip_reference.x, msg.tip_reference.y, msg.tip_reference.z = (float(v) for v in st.tip_reference)
        msg.tip_estimate.x, msg.tip_estimate.y, msg.tip_estimate.z = (float(v) for v in st.tip_estimate)
        msg.loop_rate = float(rate)
        msg.loop_period_p99 = float(p99) if math.isfinite(p99) else 0.0
        self._pub_state.publish(msg)

    def _srv_set_mode(self, request, response):
        d = request.vessel_direction
        ok, text = self.rt.set_mode(int(request.mode), (d.x, d.y, d.z), MODE_ANSWER_TIMEOUT_S)
        self._refusal = "" if ok else text
        if not ok:
            self.diag.counter("controller/set_mode").drop("refused")
        else:
            self.diag.counter("controller/set_mode").ok()
        response.accepted = bool(ok)
        response.message = text
        self.get_logger().info(f"set_mode {request.mode}: {'accepted' if ok else 'refused'}: {text}")
        return response

    def _srv_auto_orient(self, request, response):
        ok, text = self.rt.toggle_auto_orient(MODE_ANSWER_TIMEOUT_S)
        response.success, response.message = bool(ok), text
        self.get_logger().info(f"controller/auto_orient: {response.message}")
        return response


def main(args=None):
    return run(ControllerNode, args=args)


if __name__ == "__main__":
    main()
