"""Simulated stage + tube-actuator driver node: the ROS adapter of ctr_sim.axes.StageDriverModel.

It stands where the real hardware driver will (DESIGN.md "What runs"):

* subscribes ``servo_jv`` (sensor_msgs/JointState, the ``velocity`` field [m/s], SERVO_QOS; taken by the loop
  thread at each tick, ctr_common.node_util.PolledSubscription) and ``estop`` (std_msgs/Bool, LATCHED_QOS);
* runs the model's 1 kHz position loop (seed 000 Sec. 6.1) on a dedicated thread with a time.perf_counter deadline
  clock (sleep until ~0.4 ms before the deadline, then spin-wait);
* publishes ``measured_js/throttled``: the same samples decimated to ``throttled_rate_hz`` (default 100 Hz), for
  the 10 Hz nodes (their ``joints_topic``), so the 1 kHz stream has one Python subscriber: the controller;
* publishes ``measured_js`` (the ENCODER, motor-side positions [m], velocities [m/s] and drive forces [N] of
  stage_x, stage_y, stage_z, angle_tube, stent_pusher, guide_wire; SERVO_QOS, every tick = 1 kHz) and
  ``sim/true_js`` (the CARRIAGE positions [m] behind the backlash: the simulator's hidden truth, only ctr_sim and
  tests may subscribe; ``true_js_rate_hz``, default 200 Hz);
* diagnostics at 1 Hz: servo_jv drops by cause, the model's health (refused commands by cause, time since the
  last accepted command on the node clock and on the model's clock (they differ when the loop lost time), limit
  hits per joint, estop, timed-out and saturated joints) and the loop's achieved rate and period p99 over the last
  second.

Command semantics (stated here because the model alone keeps un-named joints' previous commands): a servo_jv
message may name a SUBSET of the six joints; the joints it does not name get ZERO velocity (the driver never
keeps moving a joint the controller stopped mentioning).  Each accepted message restarts the command timeout
(``timeout_s``, default 50 ms): when servo_jv is silent longer, every axis decelerates at its max_acceleration
(robot.yaml) and holds.  While ``estop`` is true the axes decelerate and hold and every command is ignored; after
release a fresh command is needed.

A servo_jv message is dropped (counted in diagnostics under the cause, one throttled log line per cause, never
passed to the model) when: its stamp is zero, older than ``max_command_age_s`` or more than 50 ms in the future
(node clock); it names no joint, an unknown joint or a joint twice; the velocity array's length differs from the
names'; a velocity is NaN or infinite.

Timing: the model advances by whole 1 ms periods.  A tick that is late by more than a period advances the model
by the missed periods at once (at most 1000, i.e. 1 s; beyond that the simulated time falls behind the clock and
the lost periods are counted as ``lost_ticks``) and publishes once: the simulated time keeps pace with the clock
and nothing is published in bursts (``late_ticks`` counts the periods caught up this way).  Each sample's stamp is
the tick's wake-up instant, the time its state belongs to.  Velocities above max_velocity are clamped by the model
(counted as ``velocity_clamped``).
"""
from __future__ import annotations

import math
import threading
import time

import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from ctr_common.deadline import DeadlineLoop
from ctr_common.node_util import (LATCHED_QOS, SERVO_QOS, Diagnostics, PolledSubscription, declare,
                                  declare_realtime, now_seconds, run, share_file)
from ctr_common.validate import InputError, check_stamp, joint_map, stamp_seconds
from ctr_sim.axes import CONTROL_PERIOD, JOINT_NAMES, StageDriverModel


class DriverNode(Node):
    """The simulated driver (module docstring).  Parameters: see ``config/driver_node.yaml``."""

    def __init__(self, **kwargs):
        super().__init__("driver", **kwargs)
        robot_yaml = declare(self, "robot_yaml", "",
                             "robot description YAML (joint limits; SI units); '' = "
                             "share/ctr_kinematics/config/robot.yaml") or share_file("ctr_kinematics", "config",
                                                                                     "robot.yaml")
        driver_yaml = declare(self, "driver_yaml", "",
                              "drive model YAML (mass [kg], damping [N s/m], force limit [N], bandwidth [rad/s], "
                              "backlash [m]); '' = share/ctr_sim/config/driver.yaml") or share_file(
                                  "ctr_sim", "config", "driver.yaml")
        with open(robot_yaml, "r", encoding="utf-8") as fh:
            wire_free_length = float(yaml.safe_load(fh)["robot"]["wire_free_length"])
        timeout_s = declare(self, "timeout_s", 0.05, "servo_jv silence after which the axes stop [s]")
        self._max_age = declare(self, "max_command_age_s", 0.1,
                                "servo_jv older than this (header stamp vs node clock) is dropped as stale [s]")
        true_rate = declare(self, "true_js_rate_hz", 200.0,
                            "rate of sim/true_js [Hz]; 1000 / rate must be a whole number of 1 ms ticks")
        throttled_rate = declare(self, "throttled_rate_hz", 100.0,
                                 "rate of measured_js/throttled [Hz] (a decimated copy of measured_js for the 10 Hz "
                                 "nodes: each 1 kHz Python subscriber costs ~15 % of a core here); 0 = off")
        diag_period = declare(self, "diagnostics_period_s", 1.0, "period of the diagnostics status [s]")
        initial = {}
        for joint in JOINT_NAMES:
            default = wire_free_length if joint == "guide_wire" else 0.0
            initial[joint] = float(declare(
                self, f"initial_{joint}_m", default,
                f"initial position of {joint} [m]" + (" (default: robot.yaml wire_free_length)"
                                                      if joint == "guide_wire" else "")))
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"parameter timeout_s must be finite and > 0 s, got {timeout_s!r}")
        if not (math.isfinite(self._max_age) and self._max_age > 0.0):
            raise ValueError(f"parameter max_command_age_s must be finite and > 0 s, got {self._max_age!r}")
        ticks = 1.0 / (true_rate * CONTROL_PERIOD) if true_rate > 0 else math.inf
        if not (math.isfinite(ticks) and ticks >= 1.0 and abs(ticks - round(ticks)) < 1e-6):
            raise ValueError(f"parameter true_js_rate_hz must divide 1000 Hz into whole ticks, got {true_rate!r}")
        self._true_every = int(round(ticks))
        self._throttled_every = int(round(1.0 / (throttled_rate * CONTROL_PERIOD))) if throttled_rate > 0 else 0

        self.model = StageDriverModel.from_yaml(robot_yaml, driver_yaml, command_timeout=float(timeout_s),
                                                initial_positions=initial)
        self._lock = threading.Lock()  # guards the model between the loop thread and the executor callbacks
        self._ticks = 0
        self._loop_errors = 0
        self._last_command_s = -math.inf  # node clock [s] when the newest accepted servo_jv arrived

        self._pub_measured = self.create_publisher(JointState, "measured_js", SERVO_QOS)
        self._pub_true = self.create_publisher(JointState, "sim/true_js", SERVO_QOS)
        self._pub_throttled = (self.create_publisher(JointState, "measured_js/throttled", SERVO_QOS)
                               if self._throttled_every else None)
        # servo_jv (1 kHz) is taken by the loop thread at each tick, not by the executor (PolledSubscription)
        self._servo_sub = PolledSubscription(self, JointState, "servo_jv", SERVO_QOS)
        self.create_subscription(Bool, "estop", self._on_estop, LATCHED_QOS)
        self.diag = Diagnostics(self, status_fn=self._status, period_s=float(diag_period))
        self._measured_msg = JointState(name=list(JOINT_NAMES))
        self._true_msg = JointState(name=list(JOINT_NAMES))
        # catch up to 1 s of missed periods at once (a stalled thread): 1000 model steps take ~0.2 s here, so the
        # catch-up converges (each one is shorter than the stall it repairs)
        rt = declare_realtime(self, 15, "the 1 kHz loop thread; 0 = normal scheduling (the real hardware's driver "
                              "runs its own real-time loop)")
        self.loop = DeadlineLoop(CONTROL_PERIOD, self._tick, name="driver-1khz", max_catchup=1000,
                                 on_error=self._loop_error, **rt)
        self.loop.start()

    # ------------------------------------------------------------------ inputs (executor thread)
    def _on_servo(self, msg: JointState, now: float) -> None:
        """One servo_jv message, taken by the loop thread at its tick; now [s] = the tick's clock (the stamp check
        and the arrival time).  Called with self._lock held."""
        try:
            check_stamp(stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec), now, self._max_age)
            names = list(msg.name)
            if not names:
                raise InputError("missing_joint", "servo_jv names no joint")
            unknown = [n for n in names if n not in JOINT_NAMES]
            if unknown:
                raise InputError("unknown_joint", f"unknown joint name(s) {unknown}; known: {list(JOINT_NAMES)}")
            given = joint_map(names, msg.velocity, names, field="velocity")
        except InputError as err:
            self.diag.drop("servo_jv", err)
            return
        velocity = [given.get(j, 0.0) for j in JOINT_NAMES]  # joints not named: zero velocity
        accepted = self.model.command(JOINT_NAMES, velocity)  # arrival = the model's (real-time) clock
        if accepted:
            self._last_command_s = now
            self.diag.counter("servo_jv").ok()

    def _on_estop(self, msg: Bool) -> None:
        with self._lock:
            self.model.set_estop(bool(msg.data))
        self.get_logger().warning(f"estop {'ENGAGED' if msg.data else 'released'}")

    # ------------------------------------------------------------------ the 1 kHz loop (its own thread)
    def _tick(self, periods: int) -> None:
        # the stamp is the wake-up instant: the model state after stepping to the current deadline belongs to it
        # (not to the end of a long catch-up step)
        now = self.get_clock().now()
        stamp = now.to_msg()
        now_s = now.nanoseconds * 1e-9
        commands = self._servo_sub.take_all()
        with self._lock:
            for msg in commands:  # the commands that arrived since the last tick apply from this tick on
                self._on_servo(msg, now_s)
            self.model.step(periods * CONTROL_PERIOD)
            meas = self.model.measured()
            self._ticks += periods
            publish_true = self._ticks % self._true_every < periods
            publish_throttled = self._throttled_every and self._ticks % self._throttled_every < periods
            true = self.model.true_positions() if publish_true else None
        m = self._measured_msg
        m.header.stamp = stamp
        m.position = meas["position"].tolist()
        m.velocity = meas["velocity"].tolist()
        m.effort = meas["effort"].tolist()
        self._pub_measured.publish(m)
        if publish_throttled:
            self._pub_throttled.publish(m)
        if true is not None:
            t = self._true_msg
            t.header.stamp = stamp
            t.position = [true[j] for j in JOINT_NAMES]
            self._pub_true.publish(t)

    def _loop_error(self, exc: Exception) -> None:
        self._loop_errors += 1
        if self._loop_errors == 1 or self._loop_errors % 1000 == 0:
            self.get_logger().error(f"driver loop error ({self._loop_errors} so far): {exc!r}")

    # ------------------------------------------------------------------ diagnostics
    def _status(self) -> tuple[int, str, dict]:
        with self._lock:
            h = self.model.health()
        rate, p99 = self.loop.stats()
        values = {"loop_rate_hz": f"{rate:.1f}", "loop_period_p99_s": f"{p99:.6f}", "realtime": self.loop.realtime,
                  "late_ticks": self.loop.late_ticks, "lost_ticks": self.loop.lost_periods,
                  "loop_errors": self._loop_errors,
                  "time_since_last_command_s": f"{now_seconds(self) - self._last_command_s:.4f}",
                  "model_time_since_last_command_s": f"{h.time_since_last_command:.4f}", "estop": h.estop,
                  "rejected_nonfinite": h.rejected_nonfinite, "rejected_unknown_joint": h.rejected_unknown_joint,
                  "rejected_malformed": h.rejected_malformed, "ignored_during_estop": h.ignored_during_estop,
                  "velocity_clamped": h.velocity_clamped, "timed_out": ",".join(h.timed_out),
                  "saturated": ",".join(h.saturated)}
        values.update({f"limit_hits.{j}": c for j, c in h.limit_hits.items()})
        if self._loop_errors:
            return DiagnosticStatus.ERROR, f"driver loop raised {self._loop_errors} times", values
        if h.estop:
            return DiagnosticStatus.WARN, "estop engaged: axes stopped", values
        if rate < 0.98 / CONTROL_PERIOD:
            return DiagnosticStatus.WARN, f"loop rate {rate:.1f} Hz below 1 kHz", values
        return DiagnosticStatus.OK, "ok", values

    def close(self) -> None:
        """Stop the 1 kHz thread (called by ctr_common.node_util.run and the test fixture before destroy_node)."""
        self.loop.stop()
        self._servo_sub.close()


def main(args=None):
    return run(DriverNode, args=args)


if __name__ == "__main__":
    main()
