"""Simulated stage + tube-actuator driver node: the ROS adapter of ctr_sim.axes.StageDriverModel.

It stands where the real hardware driver will (docs/architecture.md "What runs"):

* subscribes ``servo_jv`` (sensor_msgs/JointState, the ``velocity`` field [m/s], SERVO_QOS; taken by the loop
  thread at each tick, ctr_common.node_util.PolledSubscription) and ``estop`` (std_msgs/Bool, LATCHED_QOS);
* subscribes ``sim/joint_loads`` (sensor_msgs/JointState, the ``effort`` field [N], DEFAULT_QOS; compiled taker):
  the world's load on the named axes' carriages (the microscope node's world: the guide wire's axial load,
  ctr_sim.world WorldState.feed_load), applied to the plant until the next message (ctr_sim.axes item 3), so the
  drive forces in measured_js carry it as a real actuator's would.  Dropped (counted) when stale or future as
  servo_jv, with an unknown joint, lengths that differ, a non-finite value or one beyond the axis's force_limit;
* runs the model's 1 kHz position loop (seed 000 Sec. 6.1) in compiled code (src/driver_core.cpp, DriverRt): a
  SCHED_FIFO thread that sleeps to absolute deadlines (clock_nanosleep) and never holds the GIL, beside a taker
  thread (rcl_wait / rcl_take of servo_jv and estop) and a publisher thread (rcl_publish), so that neither a
  Python executor nor a blocking DDS call can hold the tick (ctr_common/include/ctr_common/rt.hpp);
* publishes ``measured_js/throttled``: the same samples decimated to ``throttled_rate_hz`` (default 100 Hz), for
  the 10 Hz nodes (their ``joints_topic``), so the 1 kHz stream has one Python subscriber: the controller;
* publishes ``measured_js`` (the ENCODER, motor-side positions [m], velocities [m/s] and drive forces [N] of
  stage_x, stage_y, stage_z, angle_tube, stent_pusher, guide_wire; SERVO_QOS, every tick = 1 kHz) and
  ``sim/true_js`` (the CARRIAGE positions [m] behind the backlash: the simulator's hidden truth, only ctr_sim and
  tests may subscribe; ``true_js_rate_hz``, default 200 Hz);
* diagnostics at 1 Hz (Python, from the compiled side's counters): servo_jv drops by cause, samples the publisher
  thread could not send (``publish.<topic>.*``), the model's health (refused commands by cause, time since the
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

Timing: the model advances by whole 1 ms periods.  Each accepted servo_jv applies from the tick after the taker
thread received it (arrival = that tick's instant).  A tick that is late by more than a period advances the model
by the missed periods at once (at most 1000, i.e. 1 s; beyond that the simulated time falls behind the clock and
the lost periods are counted as ``lost_ticks``) and publishes once: the simulated time keeps pace with the clock
and nothing is published in bursts (``late_ticks`` counts the periods caught up this way).  Each sample's stamp is
the tick's wake-up instant, the time its state belongs to.  Velocities above max_velocity are clamped by the model
(counted as ``velocity_clamped``).
"""
from __future__ import annotations

import math

import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from ctr_common.config import config_file
from ctr_common.deadline import pin_other_threads
from ctr_common.node_util import (DEFAULT_QOS, LATCHED_QOS, SERVO_QOS, Diagnostics, PolledSubscription, declare,
                                  declare_realtime, declare_record_taps, now_seconds, run)
from ctr_common.rt import DropBridge, loop_rate, loop_values, pointer, publisher_values
from ctr_sim import _driver_core
from ctr_common.contract import JOINT_NAMES
from ctr_sim.axes import CONTROL_PERIOD, StageDriverModel, health_of

MAX_FUTURE_S = 0.05  # [s] servo_jv stamped further ahead of the node clock is dropped ("future")
MAX_CATCHUP = 1000  # periods a late tick may catch up at once (1 s); beyond, simulated time is lost (lost_ticks)


class RunningModel:
    """The running model's health as its 1 kHz thread last published it (the compiled DriverRt's snapshot)."""

    def __init__(self, rt, model: StageDriverModel):
        self._rt, self._fmax, self._timeout = rt, model._fmax, model.command_timeout

    def snapshot(self) -> dict:
        return self._rt.snapshot()

    def health(self):
        s = self._rt.snapshot()
        return health_of(s["time"], s["command_times"], s["effort"], self._fmax, s["limit_hits"], s["estop"],
                         s["counts"], self._timeout)


class DriverNode(Node):
    """The simulated driver (module docstring).  Parameters: see ``config/driver_node.yaml``."""

    def __init__(self, **kwargs):
        super().__init__("driver", **kwargs)
        robot_yaml = declare(self, "robot_yaml", "",
                             "robot description YAML (joint limits; SI units); '' = "
                             "share/ctr_kinematics/config/robot.yaml") or config_file("ctr_kinematics", "robot.yaml")
        driver_yaml = declare(self, "driver_yaml", "",
                              "drive model YAML (mass [kg], damping [N s/m], force limit [N], bandwidth [rad/s], "
                              "backlash [m]); '' = share/ctr_sim/config/driver.yaml") \
            or config_file("ctr_sim", "driver.yaml")
        with open(robot_yaml, "r", encoding="utf-8") as fh:
            wire_free_length = float(yaml.safe_load(fh)["robot"]["wire_free_length"])
        timeout_s = declare(self, "timeout_s", 0.05, "servo_jv silence after which the axes stop [s]")
        max_age = declare(self, "max_command_age_s", 0.1,
                          "servo_jv older than this (header stamp vs node clock) is dropped as stale [s]")
        true_rate = declare(self, "true_js_rate_hz", 200.0,
                            "rate of sim/true_js [Hz]; 1000 / rate must be a whole number of 1 ms ticks")
        throttled_rate = declare(self, "throttled_rate_hz", 100.0,
                                 "rate of measured_js/throttled [Hz] (a decimated copy of measured_js for the 10 Hz "
                                 "nodes, so that only the controller reads the 1 kHz stream); 0 = off")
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
        if not (math.isfinite(max_age) and max_age > 0.0):
            raise ValueError(f"parameter max_command_age_s must be finite and > 0 s, got {max_age!r}")
        ticks = 1.0 / (true_rate * CONTROL_PERIOD) if true_rate > 0 else math.inf
        if not (math.isfinite(ticks) and ticks >= 1.0 and abs(ticks - round(ticks)) < 1e-6):
            raise ValueError(f"parameter true_js_rate_hz must divide 1000 Hz into whole ticks, got {true_rate!r}")
        throttled_every = int(round(1.0 / (throttled_rate * CONTROL_PERIOD))) if throttled_rate > 0 else 0
        rt = declare_realtime(self, 15, "the 1 kHz loop thread; 0 = normal scheduling (the real hardware's driver "
                              "runs its own real-time loop)")

        model = StageDriverModel.from_yaml(robot_yaml, driver_yaml, command_timeout=float(timeout_s),
                                           initial_positions=initial)
        self._pub_measured = self.create_publisher(JointState, "measured_js", SERVO_QOS)
        self._pub_true = self.create_publisher(JointState, "sim/true_js", SERVO_QOS)
        self._pub_throttled = (self.create_publisher(JointState, "measured_js/throttled", SERVO_QOS)
                               if throttled_every else None)
        # taken by the compiled taker thread, never by the executor
        self._servo_sub = PolledSubscription(self, JointState, "servo_jv", SERVO_QOS)
        self._estop_sub = PolledSubscription(self, Bool, "estop", LATCHED_QOS)
        self._loads_sub = PolledSubscription(self, JointState, "sim/joint_loads", DEFAULT_QOS)
        self.rt = _driver_core.DriverRt(model.core, float(max_age), MAX_FUTURE_S, int(round(ticks)),
                                        max(throttled_every, 1), MAX_CATCHUP)
        self.model = RunningModel(self.rt, model)
        self.diag = Diagnostics(self, status_fn=self._status, period_s=float(diag_period))
        self._drops = DropBridge(self.diag, self.rt.drop_counts, self.get_logger(),
                                 topics=("servo_jv", "estop", "sim/joint_loads"))
        self._estop_seen = False
        self.create_timer(0.1, self._watch_estop)
        prio = rt["realtime_priority"] or 0
        io_prio = max(1, prio - 5) if (prio and rt["realtime_others"]) else 0
        taps = declare_record_taps(self, ("measured_js", "sim/true_js"))
        self.rt.start(pointer(self.context.handle), pointer(self.get_clock().handle), pointer(self._servo_sub.handle),
                      pointer(self._estop_sub.handle),
                      pointer(self._pub_measured.handle), pointer(self._pub_true.handle),
                      pointer(self._pub_throttled.handle) if self._pub_throttled else 0, int(prio), int(io_prio),
                      taps=taps, loads_sub=pointer(self._loads_sub.handle))
        self.get_logger().info(pin_other_threads(rt["realtime_cpu"]))

    # ------------------------------------------------------------------ slow side (executor thread)
    def _watch_estop(self) -> None:
        estop = bool(self.rt.snapshot()["estop"])
        if estop != self._estop_seen:
            self._estop_seen = estop
            self.get_logger().warning(f"estop {'ENGAGED' if estop else 'released'}")

    def loop_stats(self) -> tuple[float, float]:
        """(rate [Hz], period p99 [s]) of the 1 kHz thread over the last second."""
        return loop_rate(self.rt.loop_stats())

    def _status(self) -> tuple[int, str, dict]:
        self._drops.sync()
        self.diag.counter("servo_jv").accepted = int(self.rt.accepted)  # counted by the tick (the model accepted)
        snap = self.rt.snapshot()
        h = self.model.health()
        stats = self.rt.loop_stats()
        values = loop_values(stats)
        values.update(publisher_values(self.rt.publisher_stats()))
        values.update({"time_since_last_command_s": f"{now_seconds(self) - snap['last_command_s']:.4f}",
                       "model_time_since_last_command_s": f"{h.time_since_last_command:.4f}", "estop": h.estop,
                       "rejected_nonfinite": h.rejected_nonfinite,
                       "rejected_unknown_joint": h.rejected_unknown_joint,
                       "rejected_malformed": h.rejected_malformed, "ignored_during_estop": h.ignored_during_estop,
                       "velocity_clamped": h.velocity_clamped, "timed_out": ",".join(h.timed_out),
                       "saturated": ",".join(h.saturated)})
        values.update({f"limit_hits.{j}": c for j, c in h.limit_hits.items()})
        rate = float(values["loop_rate_hz"])
        if int(stats["errors"]):
            return DiagnosticStatus.ERROR, f"driver loop raised {stats['errors']} times", values
        if h.estop:
            return DiagnosticStatus.WARN, "estop engaged: axes stopped", values
        if rate < 0.98 / CONTROL_PERIOD:
            return DiagnosticStatus.WARN, f"loop rate {rate:.1f} Hz below 1 kHz", values
        return DiagnosticStatus.OK, "ok", values

    def close(self) -> None:
        """Stop the compiled threads (called by ctr_common.node_util.run and the test fixture before destroy_node):
        the rcl entities they use belong to this node."""
        self.rt.stop()
        self._servo_sub.close()
        self._estop_sub.close()
        self._loads_sub.close()


def main(args=None):
    return run(DriverNode, args=args)


if __name__ == "__main__":
    main()
