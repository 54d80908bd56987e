"""In-process tests of ctr_control.controller_node (the `ros` fixture): the 1 kHz servo stream, stale inputs,
the force stop within two control cycles, set_mode / auto_orient answers, estop, malformed inputs."""
import math
import threading
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ctr_common.node_util import LATCHED_QOS, SERVO_QOS
from ctr_control.controller_node import ControllerNode
from ctr_common.contract import JOINT_NAMES
from ctr_msgs.msg import ControllerState, GuideWireObservation, OperatorCommand, TipForce
from ctr_msgs.srv import SetMode
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

Q0 = {"stage_x": 0.0, "stage_y": 0.0, "stage_z": 0.0, "angle_tube": 1.0e-3, "stent_pusher": 0.0,
      "guide_wire": 5.0e-3}


class Feeder:
    """Publishes measured_js at 500 Hz, the operator command at 50 Hz and a perfect observation at 10 Hz from
    a thread of its own, all stamped with the helper node's clock; each stream can be paused."""

    def __init__(self, ros, robot):
        self.ros = ros
        self.js_pub = ros.publisher(JointState, "measured_js", SERVO_QOS)
        self.cmd_pub = ros.publisher(OperatorCommand, "operator/command")
        self.obs_pub = ros.publisher(GuideWireObservation, "guidewire/observation")
        pose = robot.forward(Q0)
        self.tip, self.tip_angle = pose.tip, pose.tip_angle
        self.send_js = self.send_cmd = self.send_obs = True
        self.cmd = dict(enabled=True)
        self.js_values = dict(Q0)
        self.js_effort = None   # {joint: drive force [N]}: measured_js then carries velocities (0) and efforts
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        for p in (self.js_pub, self.cmd_pub, self.obs_pub):
            self.ros.wait_for_subscribers(p)
        self._thread.start()

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)

    def _run(self):
        k = 0
        while not self._stop.is_set():
            stamp = self.ros.node.get_clock().now().to_msg()
            if self.send_js:
                m = JointState(name=list(JOINT_NAMES), position=[self.js_values[n] for n in JOINT_NAMES])
                if self.js_effort is not None:
                    m.velocity = [0.0] * len(JOINT_NAMES)
                    m.effort = [float(self.js_effort.get(n, 0.0)) for n in JOINT_NAMES]
                m.header.stamp = stamp
                self.js_pub.publish(m)
            if self.send_cmd and k % 10 == 0:
                m = OperatorCommand(**self.cmd)
                m.header.stamp = stamp
                self.cmd_pub.publish(m)
                self.last_cmd_stamp = stamp.sec + 1e-9 * stamp.nanosec
            if self.send_obs and k % 50 == 0:
                m = GuideWireObservation(valid=True, confidence=1.0, tip_angle=float(self.tip_angle))
                m.header.stamp = stamp
                m.header.frame_id = "ctr_O"
                m.tip.x, m.tip.y = float(self.tip[0]), float(self.tip[1])
                self.obs_pub.publish(m)
            k += 1
            time.sleep(0.002)


@pytest.fixture
def ctl(ros, request):
    # the joints here do not move: no backlash take-up.  The measured_js timeout is widened (20 ms -> 250 ms)
    # except where a test asks for the default: this process runs the feeder, the executor and the 1 kHz loop
    # under one GIL on a shared 2-core machine, where a 20 ms gap in the feed is not rare.
    js_timeout = getattr(request, "param", 0.25)
    node = ros.add_node(ControllerNode(context=ros.context, parameter_overrides=[
        Parameter("backlash_m", value=[0.0, 0.0, 0.0]), Parameter("joint_state_timeout_s", value=js_timeout)]))
    feeder = Feeder(ros, node.robot)
    # persistent subscriptions and clients only: RosTestContext.wait_for_message destroys its subscription
    # while the executor thread may be waiting on it (rclpy InvalidHandle kills that thread; ctr_common issue)
    ros.states = ros.collect(ControllerState, "controller/state", LATCHED_QOS)
    ros.clients = {"controller/set_mode": ros.node.create_client(SetMode, "controller/set_mode"),
                   "controller/auto_orient": ros.node.create_client(Trigger, "controller/auto_orient")}
    feeder.start()
    yield node, feeder
    feeder.stop()


def stamp_s(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def call(ros, srv_type, name, request, timeout=5.0):
    client = ros.clients[name]
    assert client.wait_for_service(timeout_sec=timeout), f"{name} not available"
    fut = client.call_async(request)
    ros.wait_until(fut.done, timeout, f"the answer of {name}")
    return fut.result()


def latest_state(ros, predicate, timeout=3.0):
    """The first controller/state received from now on that satisfies predicate."""
    n = len(ros.states)
    box = []

    def check():
        for m in ros.states[n:]:
            if predicate(m):
                box.append(m)
                return True
        return False

    ros.wait_until(check, timeout, "a controller/state matching the predicate")
    return box[0]


def start_jog(ros, feeder):
    """Collect servo_jv and jog stage_x at 0.1 mm/s in IDLE until the controller passes it on."""
    servo = ros.collect(JointState, "servo_jv", SERVO_QOS)
    feeder.cmd = dict(enabled=True, stage_velocity=[1e-4, 0.0, 0.0])
    ros.wait_until(lambda: servo and servo[-1].velocity[0] > 0, 5.0, "servo_jv jogging stage_x")
    return servo


def test_servo_stream_rate_and_idle_jog(ros, ctl):
    node, feeder = ctl
    servo = start_jog(ros, feeder)
    n0, k0, t0 = len(servo), node.ticks, time.monotonic()
    time.sleep(1.0)
    n, k, dt = len(servo) - n0, node.ticks - k0, time.monotonic() - t0
    st = latest_state(ros, lambda m: m.loop_rate > 0)
    print(f"controller ticks {k / dt:.1f}/s (each publishes servo_jv), received by the test's single-threaded "
          f"executor {n / dt:.1f} msg/s; controller/state: {st.loop_rate:.1f} Hz, "
          f"p99 {st.loop_period_p99 * 1e3:.3f} ms")
    # sanity bounds only (a shared 2-core machine; the rate itself is measured by bench/bench_control.py)
    assert k / dt > 50 and n / dt > 20
    assert st.loop_rate > 50 and st.loop_period_p99 > 0
    m = servo[-1]
    assert list(m.name) == list(JOINT_NAMES) and len(m.velocity) == 6
    ros.wait_until(lambda: servo[-1].velocity[0] == pytest.approx(1e-4) and not any(servo[-1].velocity[1:]), 3.0,
                   "the jog at its commanded speed (after the acceleration ramp)")
    assert st.mode == ControllerState.MODE_IDLE


def test_stale_command_gives_zero_motion(ros, ctl):
    node, feeder = ctl
    servo = start_jog(ros, feeder)
    feeder.send_cmd = False
    ros.wait_until(lambda: servo and not any(servo[-1].velocity), 2.0, "zero motion after the command went stale")
    last = feeder.last_cmd_stamp
    moving = [stamp_s(m) for m in servo if m.velocity[0] > 0]
    print(f"last motion {1e3 * (moving[-1] - last):.1f} ms after the last command's stamp")
    assert moving[-1] < last + 0.1                    # never used once 100 ms old (supervisor rule)
    assert not any(servo[-1].velocity)
    st = latest_state(ros, lambda m: "operator command stale" in m.fault)
    assert st.mode == ControllerState.MODE_IDLE


@pytest.mark.parametrize("ctl", [0.02], indirect=True)
def test_stale_measured_js_faults_with_reason_and_estop(ros, ctl):
    node, feeder = ctl
    assert node.params.supervisor.joint_state_timeout == 0.02
    servo = ros.collect(JointState, "servo_jv", SERVO_QOS)
    latest_state(ros, lambda m: True)
    # a load hiccup of the in-process feeder may already have tripped the 20 ms rule: reset first
    ros.wait_until(lambda: call(ros, SetMode, "controller/set_mode", SetMode.Request(mode=0)).accepted, 5.0,
                   "a reset to IDLE")
    feeder.send_js = False
    time.sleep(0.1)
    st = latest_state(ros, lambda m: m.mode == ControllerState.MODE_FAULT)
    assert "measured_js" in st.fault and "stale" in st.fault
    ros.wait_until(lambda: servo and not any(servo[-1].velocity), 1.0, "zero command in FAULT")
    r = call(ros, SetMode, "controller/set_mode", SetMode.Request(mode=0))
    assert not r.accepted and "unhealthy" in r.message
    feeder.send_js = True
    ros.wait_until(lambda: call(ros, SetMode, "controller/set_mode", SetMode.Request(mode=0)).accepted, 5.0,
                   "the reset accepted once measured_js is back")


def test_estop_faults_until_released_and_reset(ros, ctl):
    node, feeder = ctl
    servo = start_jog(ros, feeder)
    pub = ros.publisher(Bool, "estop", LATCHED_QOS)
    pub.publish(Bool(data=True))
    st = latest_state(ros, lambda m: m.mode == ControllerState.MODE_FAULT)
    assert st.fault == "estop"
    ros.wait_until(lambda: servo and not any(servo[-1].velocity), 1.0, "zero command under estop")
    r = call(ros, SetMode, "controller/set_mode", SetMode.Request(mode=0))
    assert not r.accepted and "estop" in r.message
    pub.publish(Bool(data=False))
    ros.wait_until(lambda: not node.estop, 2.0, "estop released")
    ros.wait_until(lambda: call(ros, SetMode, "controller/set_mode", SetMode.Request(mode=0)).accepted, 5.0,
                   "the reset accepted after the release")


def test_set_mode_answers_and_auto_orient(ros, ctl):
    node, feeder = ctl
    latest_state(ros, lambda m: m.mode == ControllerState.MODE_IDLE)
    r = call(ros, Trigger, "controller/auto_orient", Trigger.Request())
    assert not r.success and "ORIENT" in r.message
    # ADVANCE with x_T 0.2 rad off the wire's tip angle: refused (seed eq. 25 parallel check)
    bad = feeder.tip_angle + 0.2
    req = SetMode.Request(mode=ControllerState.MODE_ADVANCE)
    req.vessel_direction.x, req.vessel_direction.y = math.cos(bad), math.sin(bad)
    r = call(ros, SetMode, "controller/set_mode", req)
    assert not r.accepted and "parallel" in r.message
    st = latest_state(ros, lambda m: "parallel" in m.fault)       # the refusal shows in controller/state
    assert st.mode == ControllerState.MODE_IDLE
    req = SetMode.Request(mode=ControllerState.MODE_ORIENT)
    req.vessel_direction.x, req.vessel_direction.y = math.cos(bad), math.sin(bad)
    r = call(ros, SetMode, "controller/set_mode", req)
    assert r.accepted, r.message
    st = latest_state(ros, lambda m: m.mode == ControllerState.MODE_ORIENT)
    assert st.tip_reference.x == pytest.approx(feeder.tip[0], abs=1e-6)
    r = call(ros, Trigger, "controller/auto_orient", Trigger.Request())
    assert r.success and "on" in r.message
    r = call(ros, Trigger, "controller/auto_orient", Trigger.Request())
    assert r.success and "off" in r.message
    r = call(ros, SetMode, "controller/set_mode", SetMode.Request(mode=7))
    assert not r.accepted and "unknown mode" in r.message


def test_request_ledger_carries_out_each_request_once_whatever_its_answer_slot_does():
    """The tick's book of requests (ControllerRt): a request is carried out once and its answer written when the
    slot is free.  A toggle driven through it with an answer slot busy every other tick flips once per request;
    the tick's former rule (carried out again until its answer was written) flipped it twice and answered "off"
    to the first press."""
    from ctr_control._core import RequestLedger

    ledger, state, written = RequestLedger(), {"on": False}, []
    busy = iter([True, False] * 100)

    def write(rid, ok, msg):
        if next(busy):
            return False
        written.append((rid, msg))
        return True

    for rid in range(1, 21):
        for _ in range(2):                       # the ticks that see request rid
            if ledger.due(rid):
                state["on"] = not state["on"]
                ledger.record(rid, True, "on" if state["on"] else "off")
            ledger.answer(write)
    assert [m for _, m in written] == ["on" if k % 2 == 0 else "off" for k in range(20)]
    assert [r for r, _ in written] == list(range(1, 21)) and ledger.executed == ledger.answered == 20


def test_each_auto_orient_request_toggles_exactly_once(ros, ctl):
    """The tick carries out each request once, whatever becomes of its answer: 60 toggles alternate on / off.
    (Were a request carried out again when the answer's slot was busy, a toggle could undo itself: auto-orient
    'off' at the first press, and the wire never turning.)"""
    node, feeder = ctl
    latest_state(ros, lambda m: m.mode == ControllerState.MODE_IDLE)
    req = SetMode.Request(mode=ControllerState.MODE_ORIENT)
    req.vessel_direction.x, req.vessel_direction.y = math.cos(feeder.tip_angle), math.sin(feeder.tip_angle)
    assert call(ros, SetMode, "controller/set_mode", req).accepted
    answers = [call(ros, Trigger, "controller/auto_orient", Trigger.Request()).message for _ in range(60)]
    expected = ["auto-orient on" if k % 2 == 0 else "auto-orient off" for k in range(60)]
    assert answers == expected


def test_force_above_limit_stops_feed_within_two_cycles(ros, ctl):
    node, feeder = ctl
    servo = ros.collect(JointState, "servo_jv", SERVO_QOS)
    latest_state(ros, lambda m: m.mode == ControllerState.MODE_IDLE)
    req = SetMode.Request(mode=ControllerState.MODE_ADVANCE)
    req.vessel_direction.x, req.vessel_direction.y = math.cos(feeder.tip_angle), math.sin(feeder.tip_angle)
    r = call(ros, SetMode, "controller/set_mode", req)
    assert r.accepted, r.message
    feeder.cmd = dict(enabled=True, feed_rate=3e-4)
    gw = JOINT_NAMES.index("guide_wire")
    ros.wait_until(lambda: servo and servo[-1].velocity[gw] > 0, 5.0, "the feed in ADVANCE")
    pub = ros.publisher(TipForce, "force/estimate")
    ros.wait_for_subscribers(pub)
    lim = node.params.supervisor.force_limit
    f = TipForce(valid=True, magnitude=1.5 * lim, covariance=[1e-10, 0.0, 0.0, 1e-10])
    f.force.x = 1.5 * lim
    f.header.stamp = ros.node.get_clock().now().to_msg()
    pub.publish(f)
    ros.wait_until(lambda: node.force_arrivals, 2.0, "the force message at the controller")
    t_in = node.force_arrivals[0]
    ros.wait_until(lambda: servo and stamp_s(servo[-1]) > t_in + 0.05, 2.0, "50 ms of servo_jv after it")
    after = [m for m in servo if stamp_s(m) >= t_in]
    moving = [m for m in after if m.velocity[gw] != 0.0]
    print(f"servo_jv messages still feeding after the force arrived: {len(moving)} of {len(after)}")
    assert len(moving) <= 2
    assert all(not any(m.velocity) for m in after[2:])
    st = latest_state(ros, lambda m: "tip force" in m.fault)
    assert st.mode == ControllerState.MODE_ADVANCE


def test_force_sensing_lost_holds_the_jog_after_a_contact(ros, ctl):
    # measured_cf (the known force) arms the supervisor's rule: a contact, then no known force for
    # force_sensing_timeout, holds even the IDLE jog; a known "no contact" (zero) releases it
    node, feeder = ctl
    servo = start_jog(ros, feeder)
    pub = ros.publisher(WrenchStamped, "measured_cf")
    ros.wait_for_subscribers(pub)
    timeout = node.params.supervisor.force_sensing_timeout
    c = node.diag.counters

    def send(fx, frame="ctr_O"):
        w = WrenchStamped()
        w.header.stamp = ros.node.get_clock().now().to_msg()
        w.header.frame_id = frame
        w.wrench.force.x = fx
        pub.publish(w)

    send(math.nan)
    send(5e-3, frame="ctr_world")
    counts = lambda: c["measured_cf"].counts if "measured_cf" in c else {}  # noqa: E731
    ros.wait_until(lambda: counts().get("non_finite", 0) and counts().get("bad_frame", 0), 3.0,
                   "the malformed measured_cf counted")
    assert not node.known_force                 # malformed: not armed
    send(5e-3)                                  # a contact, then silence
    t_sent = time.monotonic()
    ros.wait_until(lambda: node.known_force, 2.0, "the contact at the controller")
    st = latest_state(ros, lambda m: "force sensing lost" in m.fault, timeout=timeout + 2.0)
    held_after = time.monotonic() - t_sent
    assert held_after >= timeout - 0.05, held_after          # not before the timeout (stamp = send time)
    assert st.mode == ControllerState.MODE_IDLE and "a contact" in st.fault
    n = len(servo)
    ros.wait_until(lambda: len(servo) > n + 20, 2.0, "servo_jv while held")
    assert all(not any(m.velocity) for m in servo[n + 5:])
    send(0.0)                                   # known again: free
    ros.wait_until(lambda: servo[-1].velocity[0] > 0, 3.0, "the jog resumed once the force is known")


def test_malformed_inputs_are_dropped_and_counted(ros, ctl):
    node, feeder = ctl
    servo = start_jog(ros, feeder)
    now = ros.node.get_clock().now().to_msg()
    bad_js = JointState(name=list(JOINT_NAMES), position=[math.nan] + [0.0] * 5)
    bad_js.header.stamp = now
    short_js = JointState(name=list(JOINT_NAMES[:5]), position=[0.0] * 5)
    short_js.header.stamp = now
    bad_cmd = OperatorCommand(enabled=True, feed_rate=math.inf)
    bad_cmd.header.stamp = now
    bad_obs = GuideWireObservation(valid=True, tip_angle=0.1)
    bad_obs.header.stamp = now
    bad_obs.header.frame_id = "ctr_world"
    c = node.diag.counters

    def published_and_counted():
        # the feeder's own publishers (already matched); measured_js keeps only the last sample (SERVO_QOS
        # depth 1) and the feeder writes at 500 Hz, so a bad sample may be overwritten before it is taken: repeat,
        # stamped now (the counts reach diagnostics at its period, the messages must not go stale meanwhile)
        now = ros.node.get_clock().now().to_msg()
        for m in (bad_js, short_js, bad_cmd, bad_obs):
            m.header.stamp = now
        feeder.js_pub.publish(bad_js)
        feeder.js_pub.publish(short_js) if c["measured_js"].counts.get("non_finite") else None
        feeder.cmd_pub.publish(bad_cmd)
        feeder.obs_pub.publish(bad_obs)
        time.sleep(0.02)
        return (c["measured_js"].counts.get("non_finite", 0) >= 1 and
                c["measured_js"].counts.get("missing_joint", 0) >= 1 and
                c["operator/command"].counts.get("non_finite", 0) >= 1 and
                c["guidewire/observation"].counts.get("bad_frame", 0) >= 1)

    ros.wait_until(published_and_counted, 5.0, "the drops counted")
    n = len(servo)
    ros.wait_until(lambda: len(servo) > n + 100, 3.0, "servo_jv going on")
    # good inputs still processed, nothing malformed passed on
    ros.wait_until(lambda: servo[-1].velocity[0] == pytest.approx(1e-4), 3.0, "the jog going on")
    assert node.mode() != 3


def test_kinematics_jacobian_topic_replaces_the_local_J(ros, ctl):
    """A CtrJacobian with its columns in another order is used, reordered, in the next model; a malformed one
    (two rows) is dropped and counted."""
    from ctr_msgs.msg import CtrJacobian

    node, feeder = ctl
    ros.wait_until(lambda: node._model is not None, 5.0, "a first model")
    names = list(reversed(JOINT_NAMES))
    J = np.arange(18, dtype=float).reshape(3, 6) * 1e-2 + np.hstack([np.zeros((3, 3)), np.eye(3)])
    pub = ros.publisher(CtrJacobian, "kinematics/jacobian")
    ros.wait_for_subscribers(pub)
    bad = CtrJacobian(joint_names=names, rows=2, cols=6, data=[0.0] * 12)
    c = node.diag.counter("kinematics/jacobian")

    def sent_and_used():
        m = CtrJacobian(joint_names=names, rows=3, cols=6, data=J.ravel().tolist())
        m.header.stamp = ros.node.get_clock().now().to_msg()
        m.header.frame_id = "ctr_O"
        bad.header.stamp = m.header.stamp
        pub.publish(m)
        pub.publish(bad)
        time.sleep(0.05)
        model = node._model
        return c.counts.get("bad_size", 0) >= 1 and np.array_equal(model.J, J[:, ::-1])

    ros.wait_until(sent_and_used, 5.0, "the topic's J in the model and the malformed one counted")


def test_the_guide_wires_axial_load_from_measured_js_holds_the_jog(ros, tmp_path):
    """measured_js with velocities and drive forces (the compiled taker's optional fields): a wire at rest whose
    actuator pushes with u holds an axial load f = -u (the plant m dv/dt = u + f - b v at v = 0); beyond the IDLE
    limit's bound it holds the jog with the axial load named, and a drive force back to zero releases it.  The
    feeder's 500 Hz needs a wider sample gap than the 1 kHz default (controller.yaml feed_force.max_gap)."""
    import yaml

    from ctr_common.config import config_file

    doc = yaml.safe_load(open(config_file("ctr_control", "controller.yaml")))
    doc["controller"]["feed_force"]["max_gap"] = 0.05
    core_yaml = tmp_path / "controller.yaml"
    core_yaml.write_text(yaml.safe_dump(doc))
    node = ros.add_node(ControllerNode(context=ros.context, parameter_overrides=[
        Parameter("backlash_m", value=[0.0, 0.0, 0.0]), Parameter("joint_state_timeout_s", value=0.25),
        Parameter("core_config", value=str(core_yaml))]))
    feeder = Feeder(ros, node.robot)
    ros.states = ros.collect(ControllerState, "controller/state", LATCHED_QOS)
    feeder.start()
    try:
        servo = start_jog(ros, feeder)
        limit = node.params.supervisor.idle_force_limit
        feeder.js_effort = {"guide_wire": 1.2 * limit}
        st = latest_state(ros, lambda m: "axial load" in m.fault, timeout=5.0)
        assert st.mode == ControllerState.MODE_IDLE and "tip force hold" in st.fault
        snap = node.snapshot()
        assert snap["feed_load"] == pytest.approx(-1.2 * limit, rel=1e-9)
        values = node._status()[2]
        assert float(values["feed_load_n"]) == pytest.approx(-1.2 * limit, rel=1e-5)
        n = len(servo)
        ros.wait_until(lambda: len(servo) > n + 20, 2.0, "servo_jv while held")
        assert all(not any(m.velocity) for m in servo[n + 5:])
        feeder.js_effort = {"guide_wire": 0.0}
        ros.wait_until(lambda: servo[-1].velocity[0] > 0, 3.0, "the jog resumed once the load is gone")
    finally:
        feeder.stop()
