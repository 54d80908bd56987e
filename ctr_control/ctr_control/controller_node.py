"""Controller node (issue 7): ctr_control.core.ControllerCore at 1 kHz on a dedicated deadline-clock thread.

A thin adapter (DESIGN.md): parameters, topics, QoS, timing.  The mechanics and the control laws live in
ctr_control.core / laws / backlash / supervisor and ctr_kinematics.stent_robot.

Subscribes (relative names, DESIGN.md topic table); every input is taken by the control thread at the start of
each tick (ctr_common.node_util.PolledSubscription), none by the executor ("Threads" below)
  measured_js (sensor_msgs/JointState, SERVO_QOS): joint ENCODER positions [m] (all six joints required).
  kinematics/jacobian (ctr_msgs/CtrJacobian, DEFAULT_QOS): the tip Jacobian at the observed pose (3x6, rows
    v_B in frame O); used in place of the local model's J while no older than jacobian_max_age_s.
  guidewire/observation (ctr_msgs/GuideWireObservation, DEFAULT_QOS): frame O (placed at the stage encoders at
    the image stamp, core.py "Observation frame"); frame_id must be "ctr_O".
  force/estimate (ctr_msgs/TipForce, DEFAULT_QOS): the tip force and its covariance, frame O.
  measured_cf (geometry_msgs/WrenchStamped, DEFAULT_QOS, frame_id "ctr_O"): the force node's KNOWN force (a
    valid estimate, or zero for "no contact"); its stamp arms the supervisor's "force sensing lost" hold.
  operator/command (ctr_msgs/OperatorCommand, DEFAULT_QOS): the surgeon's rates; its header stamp dates it
    (older than command_timeout_s on arrival: dropped; the core zeroes motion when the latest one ages).
  estop (std_msgs/Bool, LATCHED_QOS): true -> zero command and FAULT until released and reset to IDLE.
Publishes
  servo_jv (sensor_msgs/JointState, SERVO_QOS): velocity [m/s] for the six joints, every tick (header stamp =
    node clock now).
  controller/state (ctr_msgs/ControllerState, LATCHED_QOS, state_rate_hz): mode; fault = the FAULT reason, else
    the latest refusal or the rules that acted (";"-joined); tip reference / estimate in W0 (frame_id
    "ctr_world"); loop_rate [Hz] and loop_period_p99 [s] over the last second.
  diagnostics (1 Hz): drop counters per input and cause, loop rate, p99, late ticks, mode.
Services
  controller/set_mode (ctr_msgs/srv/SetMode): ControllerCore.set_mode; the answer carries the reason.
  controller/auto_orient (std_srvs/Trigger): TOGGLES auto-orient (seed eq. 25 target for theta_L2, driven in
    ORIENT); success false with the reason when not in ORIENT or no vessel direction is known.  Chosen over an
    OperatorCommand flag because OperatorCommand is a continuous stream and the toggle is an event (the teleop
    node calls it on a button press, as it calls set_mode).

Threads.  The control thread does all the per-message work: at each tick it takes what arrived on every input
(measured_js: all; the others at most ``inputs_per_tick`` per topic and tick; an empty take costs ~4 us),
validates it, evaluates the model (StentRobot forward kinematics + Jacobians, ~0.12 ms) at the tick after each
valid observation and every model_period_s, calls core.step under a lock that only the services also take, and
publishes servo_jv and, every 1/state_rate_hz, controller/state.  The executor thread serves only the two
services, parameters and the 1 Hz diagnostics.  Why: any other thread that works holds the GIL meanwhile, and
when another process preempts it there, the control thread waits behind it (the priority inversion measured in
README "Timing").  The Python switch interval is lowered to switch_interval_s so the remaining executor work
cannot hold the control thread off for the default 5 ms.
"""
from __future__ import annotations

import math
import os
import sys
import threading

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

from ctr_common.node_util import DEFAULT_QOS, LATCHED_QOS, SERVO_QOS, Diagnostics, PolledSubscription, run
from ctr_common.inputs import FRAME_O, FRAME_WORLD, parse_observation
from ctr_common.validate import (InputError, check_stamp, joint_map, require_covariance, require_finite,
                                 require_frame, require_in_order, stamp_seconds)
from ctr_control.core import (ControllerCore, ControllerInputs, CoreParams, ForceInput, JacobianInput, KnownForce,
                              Observation)
from ctr_control.laws import JOINT_NAMES
from ctr_control.modes import Mode
from ctr_control.supervisor import JointLimits
from ctr_control.teleop import OperatorCommand
from ctr_common.deadline import DeadlineLoop
from ctr_common.node_util import declare, declare_realtime, share_file


def _default_core_yaml() -> str:
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "config", "controller.yaml")
    if os.path.isfile(here):
        return here
    return share_file("ctr_control", "config", "controller.yaml")


class ControllerNode(Node):
    """controller: the 1 kHz mode I / mode II controller (module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        rate = declare(self, "rate_hz", 1000.0, "control loop rate [Hz] (seed 000 Sec. 6: 1 kHz)")
        state_rate = declare(self, "state_rate_hz", 50.0, "controller/state publishing rate [Hz]")
        core_yaml = declare(self, "core_config", "", "controller.yaml of the core (''= the installed one) [path]")
        robot_yaml = declare(self, "robot_config", "", "robot.yaml (''= ctr_kinematics' installed one) [path]")
        self._assumption = declare(self, "jacobian_assumption", "frozen_shape",
                                   "StentRobot Jacobian assumption of the local model [-] (frozen_shape)")
        self._use_jac_topic = declare(self, "use_jacobian_topic", True,
                                      "use kinematics/jacobian's J while fresh [bool]")
        self._jac_max_age = declare(self, "jacobian_max_age_s", 0.3, "kinematics/jacobian freshness [s]")
        model_period = declare(self, "model_period_s", 0.02, "local model re-evaluation period [s]")
        backlash = declare(self, "backlash_m", [0.2e-3, 0.2e-3, 0.2e-3],
                           "stage dead band per axis x, y, z [m] (calibrated; 0 disables the axis)")
        force_limit = declare(self, "force_limit_n", 0.015, "tip-force limit in ORIENT/ADVANCE [N]")
        idle_force = declare(self, "idle_force_limit_n", 0.05, "tip-force limit in IDLE (deliberate poke) [N]")
        cmd_timeout = declare(self, "command_timeout_s", 0.09, "operator command older -> zero motion [s] (90 ms: zero motion within 100 ms of silence, delivery and a tick included)")
        js_timeout = declare(self, "joint_state_timeout_s", 0.02, "measured_js older -> FAULT [s]")
        free_orient = declare(self, "free_orient_gains", True, "use controller.yaml's free_orient gains in manual "
                              "ORIENT with the wire free (ctr_control.laws.FreeOrientGains); false: base gains "
                              "everywhere [bool]")
        self._max_future = declare(self, "max_future_s", 0.05, "inputs stamped further ahead are dropped [s]")
        self._max_age = declare(self, "max_input_age_s", 1.0,
                                "observation/force/jacobian older on arrival are dropped [s]")
        per_tick = declare(self, "inputs_per_tick", 1, "messages taken per low-rate input topic (all but "
                           "measured_js) and tick at most: the FIFO loop's work under a flood stays bounded, the "
                           "reader keeps the newest; 1 per ms is 20-100x these topics' rates [-]")
        switch = declare(self, "switch_interval_s", 0.0005, "Python GIL switch interval [s]")
        if switch > 0:
            sys.setswitchinterval(switch)
        if not (rate > 0 and state_rate > 0 and model_period > 0 and per_tick >= 1):
            raise ValueError("rate_hz, state_rate_hz and model_period_s must be > 0, inputs_per_tick >= 1")
        self._per_tick = int(per_tick)
        self._model_period = float(model_period)
        self._model_due = -math.inf  # node clock [s] of the next periodic model re-evaluation
        self._model_on_obs = False  # a valid observation arrived: re-evaluate the model at the next tick

        from ctr_kinematics.stent_robot import StentRobot, default_robot_yaml

        robot_path = robot_yaml or str(default_robot_yaml())
        self.robot = StentRobot.from_yaml(robot_path, centerline_points=2)
        params = CoreParams.from_yaml(core_yaml or _default_core_yaml())
        params.period = 1.0 / rate
        if len(backlash) != 3:
            raise ValueError(f"backlash_m: need 3 values [m], got {list(backlash)}")
        params.backlash.widths = tuple(float(x) for x in backlash)
        params.backlash.__post_init__()
        params.supervisor.force_limit = float(force_limit)
        params.supervisor.idle_force_limit = float(idle_force)
        params.supervisor.command_timeout = float(cmd_timeout)
        params.supervisor.joint_state_timeout = float(js_timeout)
        params.supervisor.__post_init__()
        if not free_orient:
            params.free_orient = None
        self.core = ControllerCore(None, params, JointLimits.from_yaml(robot_path))
        self._lock = threading.Lock()

        # latest inputs (reference swaps; read by the control thread)
        self._js = None           # (q list, stamp)
        self._obs = None
        self._force = None
        self._known_force = None  # KnownForce from measured_cf
        self._cmd = None
        self._estop = False
        self._jac_msg = None      # (J ndarray 3x6, stamp)
        self._model = None        # JacobianInput, the latest evaluation
        self._model_core = None   # ... the one the core had at the previous tick
        self._model_stamp = 0
        self._model_key = None
        self._state = None
        self._refusal = ""
        self.ticks = 0

        self.diag = Diagnostics(self, status_fn=self._status)
        self._pub_servo = self.create_publisher(JointState, "servo_jv", SERVO_QOS)
        self._pub_state = self.create_publisher(ControllerState, "controller/state", LATCHED_QOS)
        # every input is taken by the control thread at each tick, none by the executor (module doc "Threads");
        # measured_js first, so that the other inputs are checked against the joints of this tick.  Each entry:
        # (subscription, handler, most messages taken per tick: all of measured_js, its QoS depth bounds them)
        self._inputs = [(PolledSubscription(self, typ, topic, qos), handler, limit)
                        for typ, topic, qos, handler, limit in (
            (JointState, "measured_js", SERVO_QOS, self._on_js, 100),
            (Bool, "estop", LATCHED_QOS, self._on_estop, self._per_tick),
            (OperatorCommandMsg, "operator/command", DEFAULT_QOS, self._on_cmd, self._per_tick),
            (CtrJacobian, "kinematics/jacobian", DEFAULT_QOS, self._on_jacobian, self._per_tick),
            (GuideWireObservation, "guidewire/observation", DEFAULT_QOS, self._on_obs, self._per_tick),
            (TipForce, "force/estimate", DEFAULT_QOS, self._on_force, self._per_tick),
            (WrenchStamped, "measured_cf", DEFAULT_QOS, self._on_known_force, self._per_tick))]
        self.create_service(SetMode, "controller/set_mode", self._srv_set_mode)
        self.create_service(Trigger, "controller/auto_orient", self._srv_auto_orient)
        # controller/state from the control thread every 1/state_rate_hz (module doc "Threads"): a thread of its
        # own held the GIL while it built and published the message, and when another process preempted it there
        # the control thread waited (measured in the whole-suite soak: wake-ups of the loop up to 48 ms late)
        self._state_period = 1.0 / state_rate
        self._state_due = -math.inf  # node clock [s] of the next controller/state
        self._servo_msg = JointState(name=list(JOINT_NAMES))
        rt = declare_realtime(self, 20, "the 1 kHz control thread; 0 = normal scheduling (then the loop shares the "
                              "CPU with every other node)")
        self.loop = DeadlineLoop(1.0 / rate, self._tick, name="controller-1kHz", on_error=self._on_loop_error, **rt)
        self.loop.start(switch_interval_s=None)  # set above from switch_interval_s

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def close(self):
        """Stop the control thread (before destroy_node)."""
        self.loop.stop()
        for sub, _, _ in self._inputs:
            sub.close()

    def _on_loop_error(self, exc):
        self.diag.drop("control_loop", "exception", repr(exc))

    def _status(self):
        rate, p99 = self.loop.stats()
        st = self._state
        mode = st.mode.name if st is not None else "starting"
        level = DiagnosticStatus.OK
        msg = f"{mode}, {rate:.1f} Hz"
        if st is not None and st.mode == Mode.FAULT:
            level, msg = DiagnosticStatus.ERROR, f"FAULT: {st.fault}"
        return level, msg, {"loop_rate_hz": f"{rate:.2f}", "loop_period_p99_s": f"{p99:.6f}",
                            "late_ticks": self.loop.late_ticks, "mode": mode, "ticks": self.ticks,
                            "realtime": self.loop.realtime}

    # ---- inputs (control thread, at each tick): validate, then keep the latest --------------------------------
    # Each handler gets one message and now_s [s], the tick's node clock.
    def _stamp(self, header, max_age, now_s: float):
        """The header stamp [s], checked against now_s [s]."""
        t = stamp_seconds(header.stamp.sec, header.stamp.nanosec)
        check_stamp(t, now_s, max_age, self._max_future)
        return t

    def _on_js(self, msg, now_s: float):
        try:
            # one stale or out-of-order message among fresh ones is dropped (it must not FAULT the controller);
            # when the stream itself goes stale, the last accepted stamp ages and the supervisor FAULTs on it.
            t = self._stamp(msg.header, self.core.p.supervisor.joint_state_timeout, now_s)
            j = joint_map(msg.name, msg.position, JOINT_NAMES)
            require_in_order(t, None if self._js is None else self._js[1])
        except InputError as err:
            self.diag.drop("measured_js", err)
            return
        self.diag.counter("measured_js").ok()
        self._js = ([j[n] for n in JOINT_NAMES], t)

    def _on_jacobian(self, msg, now_s: float):
        try:
            t = self._stamp(msg.header, self._max_age, now_s)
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
        self.diag.counter("kinematics/jacobian").ok()
        self._jac_msg = (J, t)

    def _on_obs(self, msg, now_s: float):
        try:  # every field, also those the core does not read: a half-corrupt observation is not trusted
            obs = parse_observation(msg, now_s, self._max_age, self._max_future)
            if obs.valid:
                require_finite("observation", msg.tip.z)
        except InputError as err:
            self.diag.drop("guidewire/observation", err)
            return
        self.diag.counter("guidewire/observation").ok()
        self._obs = Observation(tip=(msg.tip.x, msg.tip.y, msg.tip.z), tip_angle=float(msg.tip_angle),
                                stamp=obs.stamp, valid=obs.valid)
        if msg.valid:
            self._model_on_obs = True   # evaluated at the next tick, not in this one (see _tick)

    def _on_force(self, msg, now_s: float):
        try:
            t = self._stamp(msg.header, self._max_age, now_s)
            if msg.valid:
                require_finite("force", msg.force.x, msg.force.y, msg.force.z)
                # the force limit uses the covariance's upper bound: a non-covariance would void that margin
                require_covariance("force covariance", list(msg.covariance))
        except InputError as err:
            self.diag.drop("force/estimate", err)
            return
        self.diag.counter("force/estimate").ok()
        self._force = ForceInput(np.array([msg.force.x, msg.force.y, msg.force.z]),
                                 np.asarray(msg.covariance, dtype=float).reshape(2, 2), t, bool(msg.valid))

    def _on_known_force(self, msg, now_s: float):
        try:
            t = self._stamp(msg.header, self._max_age, now_s)
            f = msg.wrench.force
            require_finite("measured_cf", f.x, f.y, f.z)
            require_frame(msg.header, FRAME_O)
            require_in_order(t, None if self._known_force is None else self._known_force.stamp)
        except InputError as err:
            self.diag.drop("measured_cf", err)
            return
        self.diag.counter("measured_cf").ok()
        self._known_force = KnownForce(stamp=t, contact=bool(f.x != 0.0 or f.y != 0.0 or f.z != 0.0))

    def _on_cmd(self, msg, now_s: float):
        try:
            # older than command_timeout_s on arrival: dropped (it could only zero the motion, as the core does
            # when the latest command ages; and it must not replace a fresh one)
            t = self._stamp(msg.header, self.core.p.supervisor.command_timeout, now_s)
            require_finite("operator command", msg.angle_rate, msg.feed_rate, msg.stent_rate,
                           list(msg.stage_velocity))
        except InputError as err:
            self.diag.drop("operator/command", err)
            return
        self.diag.counter("operator/command").ok()
        self._cmd = OperatorCommand(enabled=bool(msg.enabled), angle_rate=float(msg.angle_rate),
                                    feed_rate=float(msg.feed_rate), stent_rate=float(msg.stent_rate),
                                    stage_velocity=tuple(float(v) for v in msg.stage_velocity), stamp=t)

    def _on_estop(self, msg, now_s: float):
        self.diag.counter("estop").ok()
        self._estop = bool(msg.data)

    # ---- the model (control thread) ------------------------------------------------------------------------
    def _update_model(self, now_s: float, force=False):
        """Re-evaluate the local model at the latest joints: on each valid observation (force) and every
        model_period_s when the tube joints or the kinematics/jacobian message changed since the last one;
        now_s [s] = the tick's node clock."""
        js = self._js
        if js is None:
            return
        q, t = js
        jm = self._jac_msg
        use_topic = self._use_jac_topic and jm is not None and now_s - jm[1] <= self._jac_max_age
        key = (tuple(q[3:]), jm[1] if use_topic else None)
        if not force and key == self._model_key:
            return
        self._model_key = key
        try:
            pose = self.robot.forward(dict(zip(JOINT_NAMES, q)))
            J = self.robot.jacobian(pose, self._assumption)
            a = self.robot.angle_jacobian(pose, self._assumption)
        except ValueError as err:
            self.diag.drop("model", "model_error", str(err))
            return
        if use_topic:
            J = jm[0]
        self._model_stamp += 1
        self._model = JacobianInput(J=J, a=a, tip=pose.tip, tip_angle=pose.tip_angle, q=np.asarray(q),
                                    stamp=self._model_stamp)

    # ---- the 1 kHz loop (control thread) -------------------------------------------------------------------
    def _tick(self, n):
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        # the model as of the previous tick: one re-evaluated in this tick reaches the core at the next, so that the
        # evaluation (~0.2 ms under load) and the core's law-matrix inversions for a new model (~0.3 ms) fall in
        # different ticks (each model carries its joints q; the core linearises about them)
        jac = self._model
        # an observation's model is evaluated one tick after the observation was taken and validated: the two
        # (~0.15 + ~0.23 ms under load) in one tick, with the core and the publish, ran past the 1 ms period
        # (per-part tick timing, whole-suite soak); 1 ms later than the observation's ~100 ms age is nothing
        on_obs, self._model_on_obs = self._model_on_obs, False
        for sub, handler, limit in self._inputs:
            for m in sub.take_all(limit=limit):
                handler(m, t)
        if on_obs:
            self._update_model(t, force=True)
        elif t >= self._model_due:
            self._model_due = t + self._model_period
            self._update_model(t)
        js = self._js
        if js is None:
            q, js_t = [math.nan] * len(JOINT_NAMES), -math.inf
        else:
            q, js_t = js
        inputs = ControllerInputs(joints=q, joints_stamp=js_t, observation=self._obs, force=self._force,
                                  known_force=self._known_force, command=self._cmd, estop=self._estop, jacobian=jac)
        with self._lock:
            qdot, state = self.core.step(t, inputs)
        self._state = state
        msg = self._servo_msg
        msg.header.stamp = now.to_msg()
        msg.velocity = qdot.tolist()
        self._pub_servo.publish(msg)
        self.ticks += 1
        # not in a tick that evaluated a model or gave the core a new one: with the state (~0.3 ms under load) such a
        # tick lasted ~1.5 ms, and with equal periods they always met (per-part tick timing, whole-suite soak)
        busy = self._model is not jac or jac is not self._model_core
        self._model_core = jac
        if t >= self._state_due and not busy:
            self._state_due = t + self._state_period
            try:
                self._publish_state(now)
            except Exception as exc:  # noqa: BLE001 - e.g. publishing during shutdown; counted, never fatal
                self.diag.drop("controller/state", "exception", repr(exc))

    # ---- state (control thread) and services (executor thread) ---------------------------------------------
    def _publish_state(self, now):
        """controller/state from the latest core state; now = the tick's node clock (rclpy Time)."""
        st = self._state
        rate, p99 = self.loop.stats()
        msg = ControllerState()
        msg.header.stamp = now.to_msg()
        msg.header.frame_id = FRAME_WORLD
        msg.mode = int(st.mode)
        msg.fault = st.fault_text(self._refusal)
        msg.tip_reference.x, msg.tip_reference.y, msg.tip_reference.z = (float(v) for v in st.tip_reference)
        msg.tip_estimate.x, msg.tip_estimate.y, msg.tip_estimate.z = (float(v) for v in st.tip_estimate)
        msg.loop_rate = float(rate)
        msg.loop_period_p99 = float(p99)
        self._pub_state.publish(msg)

    def _srv_set_mode(self, request, response):
        d = request.vessel_direction
        with self._lock:
            ok, text = self.core.set_mode(int(request.mode), (d.x, d.y, d.z))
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
        with self._lock:
            m = self.core.machine
            if not self.core.auto_orient and (m.mode != Mode.ORIENT or m.vessel_direction is None):
                response.success = False
                response.message = (f"refused: auto-orient needs ORIENT and a vessel direction (mode "
                                    f"{m.mode.name}, x_T {'set' if m.vessel_direction is not None else 'unset'})")
            else:
                self.core.set_auto_orient(not self.core.auto_orient)
                response.success = True
                response.message = f"auto-orient {'on' if self.core.auto_orient else 'off'}"
        self.get_logger().info(f"controller/auto_orient: {response.message}")
        return response


def main(args=None):
    return run(ControllerNode, args=args)


if __name__ == "__main__":
    main()
