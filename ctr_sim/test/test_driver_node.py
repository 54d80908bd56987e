"""Node-level tests of ctr_sim.driver_node (issue 4, acceptance 1): the simulated driver in-process.

References independent of the code under test: the acceleration-limited integral of the velocity command AS SENT
(integrated here on a 0.1 ms grid; robot.yaml's max_acceleration), the dead-band geometry of driver.yaml's
backlash (encoder minus carriage = +-h/2 after travel in one direction), robot.yaml's joint limits, and the
kinematics of a stop: the command timeout, then deceleration at max_acceleration (v / a).
"""
import math
import os
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from ctr_common.node_util import DEFAULT_QOS, LATCHED_QOS, SERVO_QOS
from ctr_common.contract import JOINT_NAMES
from ctr_sim.driver_node import DriverNode

HERE = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(HERE, "..", "..", "ctr_kinematics", "config", "robot.yaml")) as fh:
    ROBOT = yaml.safe_load(fh)
with open(os.path.join(HERE, "..", "config", "driver.yaml")) as fh:
    DRIVE = yaml.safe_load(fh)
LIMITS = ROBOT["joints"]
STAGE_BACKLASH = float(DRIVE["axes"]["stage_default"]["backlash"])  # h [m]
IX = {j: i for i, j in enumerate(JOINT_NAMES)}
DEEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
SEND_PERIOD = 0.004  # [s] servo_jv at 250 Hz from the test


def start_driver(ros, **params):
    params.setdefault("diagnostics_period_s", 0.2)
    node = ros.add_node(DriverNode(context=ros.context,
                                   parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))
    return node


class Rig:
    """Publishers on servo_jv / estop and collectors of measured_js, sim/true_js, diagnostics."""

    def __init__(self, ros):
        self.ros = ros
        self.servo = ros.publisher(JointState, "servo_jv", SERVO_QOS)
        self.estop = ros.publisher(Bool, "estop", LATCHED_QOS)
        # a deep reader history, so that a loaded test executor does not lose the 1 kHz samples it is late for
        self.measured = ros.collect(JointState, "measured_js", DEEP_QOS)
        self.true = ros.collect(JointState, "sim/true_js", DEEP_QOS)
        self.diag = ros.collect(DiagnosticArray, "diagnostics")
        self.sent = []  # (stamp [s], {joint: velocity})
        ros.wait_for_subscribers(self.servo)
        ros.wait_until(lambda: len(self.measured) > 10 and len(self.true) > 2, 5.0, "measured_js and sim/true_js")

    def now(self):
        return self.ros.node.get_clock().now()

    def send(self, cmd=None, *, names=None, values=None, stamp=None):
        """Publish one servo_jv: `cmd` {joint: velocity} or raw names/values; stamp (rclpy Time) default now.
        Good commands (cmd, stamp now) are recorded in `sent` for the reference."""
        if cmd is not None:
            names, values = list(cmd), [float(v) for v in cmd.values()]
        now = self.now()
        msg = JointState(name=names, velocity=values)
        msg.header.stamp = (stamp if stamp is not None else now).to_msg()
        self.servo.publish(msg)
        if cmd is not None and stamp is None:
            self.sent.append((now.nanoseconds * 1e-9, dict(cmd)))

    def play(self, velocities, duration, until=None, timeout=10.0):
        """Send the same command every SEND_PERIOD for `duration` s (deadline clock), or until `until()` holds
        (then `duration` more seconds)."""
        t0 = time.perf_counter()
        if until is not None:
            while not until():
                assert time.perf_counter() - t0 < timeout, "the driver did not get there in time"
                self.play(velocities, SEND_PERIOD)
            t0 = time.perf_counter()
        k = 0
        while time.perf_counter() - t0 < duration:
            self.send(velocities)
            k += 1
            time.sleep(max(0.0, t0 + k * SEND_PERIOD - time.perf_counter()))

    def wait(self, seconds):
        """Let `seconds` pass on the node clock and wait until measured_js and sim/true_js samples stamped at
        least that late have been collected (a loaded executor delivers late; the deep history keeps them)."""
        t_until = self.now().nanoseconds * 1e-9 + seconds
        time.sleep(seconds)
        last = lambda msgs: msgs[-1].header.stamp.sec + 1e-9 * msgs[-1].header.stamp.nanosec  # noqa: E731
        self.ros.wait_until(lambda: last(self.measured) >= t_until and last(self.true) >= t_until - 0.02, 10.0,
                            "measured_js and sim/true_js to catch up")

    def series(self, msgs, joint, field="position"):
        msgs = list(msgs)  # one snapshot: the list grows while we read
        t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in msgs])
        x = np.array([getattr(m, field)[IX[joint]] for m in msgs])
        return t, x

    def diag_values(self, predicate=lambda v: True, timeout=10.0):
        """Key/values of the driver's next diagnostics status satisfying predicate."""
        start = len(self.diag)
        box = {}

        def ok():
            for arr in self.diag[start:]:
                for st in arr.status:
                    if st.hardware_id == "driver":
                        v = {kv.key: kv.value for kv in st.values}
                        if predicate(v):
                            box.update(v, _stamp=arr.header.stamp.sec + 1e-9 * arr.header.stamp.nanosec)
                            return True
            return False
        self.ros.wait_until(ok, timeout, "a driver diagnostics status matching the predicate")
        return box


def command_events(sent, joint, timeout):
    """The command as sent, as events (stamp [s], target velocity [m/s]): the first command, every change of
    value, and zero `timeout` after the last one."""
    events = []
    for stamp, cmd in sent:
        v = cmd.get(joint, 0.0)
        if not events or v != events[-1][1]:
            events.append((stamp, v))
    return events + [(sent[-1][0] + timeout, 0.0)]


def _ramp(tau, v0, target, a, x0):
    """Closed form: position and velocity tau [s] after an event, approaching `target` at |dv/dt| = a."""
    s = np.sign(target - v0)
    T = abs(target - v0) / a
    tr = np.minimum(tau, T)
    x = x0 + v0 * tr + 0.5 * s * a * tr**2 + target * np.maximum(tau - T, 0.0)
    return x, np.where(tau < T, v0 + s * a * tau, target)


def reference_position(events, a_max, x0, t):
    """Independent reference: from rest at x0, the velocity approaches each event's target with |dv/dt| = a_max
    (robot.yaml; the accel-limited setpoint of a 1 kHz loop), position at times t (closed form per segment)."""
    t = np.asarray(t, float)
    x_out = np.full(t.shape, float(x0))
    x, v = float(x0), 0.0
    for i, (ti, target) in enumerate(events):
        te = events[i + 1][0] if i + 1 < len(events) else np.inf
        sel = (t >= ti) & (t < te)
        x_out[sel] = _ramp(t[sel] - ti, v, target, a_max, x)[0]
        if np.isfinite(te):
            x, v = (float(q) for q in _ramp(te - ti, v, target, a_max, x))
    return x_out


def fit_latencies(events, a_max, x0, t, x, lags=(-0.05, 0.1)):
    """Each event takes effect some latency after its stamp: fit them one after the other (grid 0.25 ms in
    `lags`), each on the samples before the next event could act.  Returns the shifted events.  The latency is
    usually the delivery time (> 0); after a stall of the driver's thread it can be < 0: a command that arrives
    while the model's clock lags is applied from the model's (earlier) time by the catch-up steps."""
    shifted = []
    for i, (ti, target) in enumerate(events):
        t_next = events[i + 1][0] if i + 1 < len(events) else ti + 0.3
        sel = (t >= ti + lags[0]) & (t < t_next)
        best = None
        for d in np.arange(lags[0], lags[1] + 1e-9, 2.5e-4):
            err = np.abs(x[sel] - reference_position(shifted + [(ti + d, target)], a_max, x0, t[sel])).max() \
                if sel.any() else 0.0
            if best is None or err < best[0]:
                best = (err, d)
        shifted.append((ti + best[1], target))
    return shifted


def test_tracks_velocity_profile_partial_commands(ros):
    # a long command timeout here, so that a stall of the loaded test executor cannot stop the axes mid-profile
    # (the 50 ms default has its own test below)
    timeout = 0.3
    start_driver(ros, timeout_s=timeout)
    rig = Rig(ros)
    # a partial command: only stage_x and guide_wire are named, the other four must get zero velocity
    rig.play({"stage_x": 1.5e-3, "guide_wire": 1.0e-3}, 0.35)
    rig.play({"stage_x": -1.0e-3, "guide_wire": 1.0e-3}, 0.30)
    t_end = rig.sent[-1][0]
    rig.wait(timeout + 0.25)  # the timeout and the stop
    # servo_jv is keep-last-1 (docs/architecture.md): a command the loaded executor has not taken yet is replaced by the
    # next one (same value here); many must still arrive
    v = rig.diag_values(lambda v: int(v.get("servo_jv.accepted", 0)) >= len(rig.sent) // 4)
    assert float(v["loop_rate_hz"]) > 0.0  # a sign of life; the achieved figure is a bench number
    lost = int(v["lost_ticks"]) * 1e-3  # simulated time lost to a thread stalled > 1 s (a loaded machine)
    wire0 = ROBOT["robot"]["wire_free_length"]
    for joint, x0 in (("stage_x", 0.0), ("guide_wire", wire0)):
        t, x = rig.series(rig.measured, joint)
        sel = (t > rig.sent[0][0]) & (t <= t_end + timeout + 0.2)
        a_max = LIMITS[joint]["max_acceleration"]
        events = command_events(rig.sent, joint, timeout)
        shifted = fit_latencies(events, a_max, x0, t[sel], x[sel])
        err_all = np.abs(x[sel] - reference_position(shifted, a_max, x0, t[sel]))
        err, err_max = np.percentile(err_all, 95), err_all.max()
        # left over: 4 ms of stamp jitter at the largest speed (a tick's stamp vs the model's 1 ms steps and its
        # catch-up after a stall of the loaded machine), plus the PID's lag to the accelerating setpoint,
        # b a / Ki ~ 1 um for these gains (type-2 loop: no ramp error).
        # On 95 % of the samples; a single sample's stamp can be late by a preemption between the loop's wake-up
        # and its clock read (up to ~20 ms on a loaded 2-core machine), which bounds the maximum.
        vmax = max(abs(c.get(joint, 0.0)) for _, c in rig.sent)
        tol = 4e-3 * vmax + 2e-6 + lost * vmax
        lat = ", ".join(f"{(s - e[0]) * 1e3:.1f}" for s, e in zip((s for s, _ in shifted), events))
        print(f"{joint}: latencies [{lat}] ms, error p95 {err * 1e6:.2f} um, max {err_max * 1e6:.2f} um "
              f"(tolerance {tol * 1e6:.1f} um)")
        assert err < tol, (joint, err)
        assert err_max < tol + 20e-3 * vmax, (joint, err_max)
        # the test can fail: without the acceleration limit the same fit misses by far more
        no_limit_events = fit_latencies(events, 1e3, x0, t[sel], x[sel])
        no_limit = np.abs(x[sel] - reference_position(no_limit_events, 1e3, x0, t[sel])).max()
        print(f"{joint}: without the acceleration limit {no_limit * 1e6:.1f} um")
        assert no_limit > tol, (joint, no_limit)
    for joint in ("stage_y", "stage_z", "angle_tube", "stent_pusher"):
        _, x = rig.series(rig.measured, joint)
        assert np.abs(x).max() < 1e-9, joint


def test_backlash_on_reversal_between_encoder_and_carriage(ros):
    start_driver(ros)
    rig = Rig(ros)
    h = STAGE_BACKLASH
    enc_now = lambda: rig.measured[-1].position[IX["stage_x"]]  # noqa: E731
    rig.play({"stage_x": 2.0e-3}, 0.1, until=lambda: enc_now() > 2 * h)  # forward: the carriage trails by h/2
    turn_at = enc_now()
    # back: the encoder crosses the dead band first, then drags the carriage
    rig.play({"stage_x": -2.0e-3}, 0.1, until=lambda: enc_now() < turn_at - 1.5 * h)
    rig.wait(0.3)
    tm, xm = rig.series(rig.measured, "stage_x")
    _, vm = rig.series(rig.measured, "stage_x", "velocity")
    tt, xt = rig.series(rig.true, "stage_x")
    # true_js is published on the same ticks as measured_js, with the same stamp: pair them exactly (the
    # driver's keep-last-1 writer may still replace a sample now and then, so not every true_js has its partner)
    n = min(len(tm), len(vm))
    tm, xm, vm = tm[:n], xm[:n], vm[:n]
    same = np.isin(tt, tm)
    assert same.sum() > 0.5 * len(tt)
    tt, xt = tt[same], xt[same]
    k = np.searchsorted(tm, tt)
    enc, vel = xm[k], vm[k]
    diff = enc - xt
    assert np.abs(diff).max() <= 0.5 * h + 1e-9  # never more than half the play
    # selected by the motion, not by time (a loaded machine delays it): moving forward beyond h/2 from the start;
    # moving back more than h (plus the PID's overshoot) from the turning point; at rest at the end
    turn = int(np.argmax(enc))
    before = diff[:turn][(enc[:turn] > 0.5 * h + 1e-6) & (vel[:turn] > 0.5e-3)]
    after = diff[turn:][(enc[turn] - enc[turn:] > h + 5e-6) & (vel[turn:] < -0.5e-3)]
    rest = diff[turn:][(enc[turn] - enc[turn:] > h + 5e-6) & (np.abs(vel[turn:]) < 1e-6)]
    assert before.size and after.size and rest.size, (before.size, after.size, rest.size)
    np.testing.assert_allclose(before, 0.5 * h, atol=1e-9)  # dragged forward at the band edge
    np.testing.assert_allclose(after, -0.5 * h, atol=1e-9)  # dragged back at the other edge
    # at rest the encoder's settling (the PID's overshoot, < 2 um here) happens inside the band: carriage still
    assert np.all((rest >= -0.5 * h - 1e-9) & (rest < -0.5 * h + 2e-6))
    # on the tube actuators there is no play: true = encoder
    _, gm = rig.series(rig.measured, "guide_wire")
    _, gt = rig.series(rig.true, "guide_wire")
    np.testing.assert_allclose(gt, gm[0], atol=1e-12)


def test_limits_are_honoured(ros):
    x_hi = LIMITS["stage_x"]["max"]
    w_lo = LIMITS["guide_wire"]["min"]
    start_driver(ros, initial_stage_x_m=x_hi - 0.3e-3, initial_guide_wire_m=w_lo + 0.1e-3)
    rig = Rig(ros)
    pos = lambda j: rig.measured[-1].position[IX[j]]  # noqa: E731
    # 0.3 s more after both are within 5 um of their limits: at 2 and 1 mm/s they would travel 0.6 and 0.3 mm
    rig.play({"stage_x": 2.0e-3, "guide_wire": -1.0e-3}, 0.3,
             until=lambda: pos("stage_x") > x_hi - 5e-6 and pos("guide_wire") < w_lo + 5e-6)
    rig.wait(0.1)
    _, xm = rig.series(rig.measured, "stage_x")
    _, xt = rig.series(rig.true, "stage_x")
    _, wm = rig.series(rig.measured, "guide_wire")
    assert xm.max() <= x_hi + 1e-6 and xt.max() <= x_hi + 1e-9
    assert wm.min() >= w_lo - 1e-6
    assert abs(xm[-1] - x_hi) < 2e-6 and abs(wm[-1] - w_lo) < 2e-6  # it got there and stopped there
    v = rig.diag_values(lambda v: int(v["limit_hits.stage_x"]) >= 1 and int(v["limit_hits.guide_wire"]) >= 1)
    assert int(v["limit_hits.stage_y"]) == 0


def stop_times(t, vel, t_cmd, v0):
    """(first time after t_cmd with |v| < 0.95 v0, first time with |v| < 0.01 v0), relative to t_cmd [s]."""
    after = t > t_cmd
    slow = np.nonzero(after & (np.abs(vel) < 0.95 * abs(v0)))[0]
    still = np.nonzero(after & (np.abs(vel) < 0.01 * abs(v0)))[0]
    first = lambda idx: t[idx[0]] - t_cmd if idx.size else math.inf  # noqa: E731
    return first(slow), first(still)


def test_stops_after_the_timeout_when_commands_stop(ros):
    timeout = 0.05
    start_driver(ros, timeout_s=timeout)
    rig = Rig(ros)
    v0 = 1.0e-3
    rig.play({"guide_wire": v0}, 0.3)
    rig.wait(0.4)
    # when the driver received the last command: its diagnostics say how long ago that was (node clock)
    v = rig.diag_values(lambda v: float(v["time_since_last_command_s"]) > 0.4)
    t_last = v["_stamp"] - float(v["time_since_last_command_s"])
    t, vel = rig.series(rig.measured, "guide_wire", "velocity")
    t_slow, t_still = stop_times(t, vel, t_last, v0)
    decel = v0 / LIMITS["guide_wire"]["max_acceleration"]  # 0.1 s at max_acceleration
    print(f"timeout stop: deceleration starts {t_slow * 1e3:.1f} ms and the axis is still "
          f"{t_still * 1e3:.1f} ms after the last command arrived ({(t_last - rig.sent[-1][0]) * 1e3:.1f} ms after "
          f"its stamp; timeout {timeout * 1e3:.0f} ms, v/a {decel * 1e3:.0f} ms)")
    # it keeps the command for the timeout (not stopping early), then stops within the deceleration time plus
    # the loop's settling (triple pole at 100 rad/s: < 1 % of v after ~60 ms) and 15 ms of scheduling slack
    assert timeout - 0.005 < t_slow < timeout + 0.04  # 5 % of v/a = 5 ms, the loop lag (~3/omega), jitter
    assert timeout + decel - 0.01 < t_still < timeout + decel + 0.075
    t, x = rig.series(rig.measured, "guide_wire")
    assert np.ptp(x[t > t_last + timeout + decel + 0.1]) < 1e-7  # and holds


def test_estop_stops_and_ignores_commands_until_released(ros):
    node = start_driver(ros)
    rig = Rig(ros)
    v0 = 2.0e-3
    rig.play({"stage_y": v0}, 0.25)
    msg = Bool(data=True)
    t_e = rig.now().nanoseconds * 1e-9
    rig.estop.publish(msg)
    rig.play({"stage_y": v0}, 0.35)  # keeps commanding: ignored
    rig.wait(0.0)
    t, vel = rig.series(rig.measured, "stage_y", "velocity")
    _, t_still = stop_times(t, vel, t_e, v0)
    decel = v0 / LIMITS["stage_y"]["max_acceleration"]
    assert t_still < decel + 0.075, t_still
    t, x = rig.series(rig.measured, "stage_y")
    hold = x[t > t_e + decel + 0.1]
    assert hold.size and np.ptp(hold) < 1e-7
    v = rig.diag_values(lambda v: v["estop"] == "True" and int(v["ignored_during_estop"]) > 10)
    assert v["estop"] == "True"
    rig.estop.publish(Bool(data=False))
    ros.wait_until(lambda: not node.model.health().estop, 3.0, "the release (in-process peek, for sequencing)")
    # moves again after the release with fresh commands (play() fails if it does not within 10 s)
    rig.play({"stage_y": v0}, 0.0, until=lambda: rig.measured[-1].position[IX["stage_y"]] > hold[-1] + 0.1e-3)


def test_malformed_servo_jv_dropped_and_counted_good_ones_work(ros):
    node = start_driver(ros)
    rig = Rig(ros)
    # stamps relative to the send time (the counts reach diagnostics at its period, so the sends are spread out)
    bad = [  # (expected cause, send kwargs): every bad one would move stage_z
        ("non_finite", dict(names=["stage_z"], values=[math.nan])),
        ("non_finite", dict(names=["stage_z"], values=[math.inf])),
        ("unknown_joint", dict(names=["stage_z", "stage_w"], values=[1e-3, 1e-3])),
        ("missing_joint", dict(names=[], values=[])),
        ("bad_size", dict(names=["stage_z", "stage_x"], values=[1e-3])),
        ("bad_names", dict(names=["stage_z", "stage_z"], values=[1e-3, 1e-3])),
        ("stale", dict(names=["stage_z"], values=[1e-3], stamp=-1.0)),
        ("future", dict(names=["stage_z"], values=[1e-3], stamp=1.0)),
        ("no_stamp", dict(names=["stage_z"], values=[1e-3], stamp=None)),
    ]
    expected = {}
    for cause, kw in bad:
        if "stamp" in kw:
            offset, now = kw.pop("stamp"), rig.now()
            kw["stamp"] = (Time(seconds=0, clock_type=now.clock_type) if offset is None
                           else now + Duration(seconds=offset))
        rig.send(**kw)
        expected[cause] = expected.get(cause, 0) + 1
        # keep-last-1 QoS: wait until this one was taken before the next (in-process peek, for sequencing only)
        ros.wait_until(lambda: node.diag.counter("servo_jv").counts.get(cause, 0) == expected[cause], 10.0,
                       f"the driver to take the {cause} message")
        rig.play({"stage_x": 1.0e-3}, 0.02)  # good ones in between keep working
    v = rig.diag_values(lambda v: all(int(v.get(f"servo_jv.dropped_{c}", 0)) >= n for c, n in expected.items()))
    for cause, n in expected.items():
        assert int(v[f"servo_jv.dropped_{cause}"]) == n, cause
    assert int(v["servo_jv.dropped"]) == len(bad)
    assert int(v["servo_jv.accepted"]) >= len(rig.sent) // 4
    rig.wait(0.15)
    _, z = rig.series(rig.measured, "stage_z")
    _, x = rig.series(rig.measured, "stage_x")
    assert np.abs(z).max() < 1e-9  # nothing bad reached the model
    assert x[-1] > 0.1e-3  # the good ones moved stage_x


def test_record_taps_give_the_recorder_every_message_as_sent(ros, tmp_path):
    """record_tap: the driver's compiled publisher also writes measured_js and sim/true_js into shared-memory taps
    (ctr_common.tap), and the recorder with tap_topics reads them there instead of subscribing.  The bag holds
    every message the publisher wrote into the tap since the recorder started (none lost), in order, each one as
    long as the CDR an independent serializer (rosbags) makes of its content (the tap's length is the message's,
    not rmw's size estimate), and a DDS subscriber receives the same stream."""
    from ctr_common import bag, tap

    node = start_driver(ros, record_tap=True)
    rig = Rig(ros)
    stats = node.rt.publisher_stats()
    names = {t: stats[t]["tap"] for t in ("measured_js", "sim/true_js")}
    assert tap.find("/measured_js") == [names["measured_js"]]
    rec = bag.Recorder(ros.node, tmp_path / "b", ["measured_js", "sim/true_js"],
                       tap_topics=("measured_js", "sim/true_js"))
    ros.wait_until(lambda: len(rec.taps) == 2, 5.0, "the recorder on both taps")
    assert not rec.subs                                      # no DDS reader for them
    rig.play({"stage_x": 1e-3}, 1.0)
    time.sleep(0.2)
    rec.close()
    info = bag.info(tmp_path / "b")
    assert info.lost == {"/measured_js": 0, "/sim/true_js": 0}
    n_js = info.topics["/measured_js"][1]
    assert n_js >= 900 and info.topics["/sim/true_js"][1] >= 150
    store = bag.typestore()
    seen, stamps = 0, []
    for topic, typ, _, raw in bag.read_messages(tmp_path / "b", ["/measured_js", "/sim/true_js"]):
        msg = store.deserialize_cdr(raw, typ)
        # the same length (sim/true_js: velocity and effort empty, where rmw's estimate is 4 bytes long; the
        # padding's value is free)
        again = bytes(store.serialize_cdr(msg, typ))
        assert len(again) == len(raw) and np.array_equal(store.deserialize_cdr(again, typ).position, msg.position)
        if topic == "/measured_js":
            stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            seen += 1
    assert seen == n_js and np.all(np.diff(stamps) > 0)
    # the same stream by DDS: the collector's messages of the recorded span are the bag's (its reliable deep queue
    # loses none, but on a loaded machine the collector's executor may still be taking them)
    def span():
        return [m for m in list(rig.measured)
                if stamps[0] <= m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec <= stamps[-1]]
    try:
        ros.wait_until(lambda: len(span()) >= n_js, 10.0, "the DDS collector to catch up")
    except AssertionError:
        pass  # the count below says how many are missing
    assert len(span()) == n_js


def test_joint_loads_reach_the_drive_force_and_bad_ones_are_dropped(ros):
    """sim/joint_loads (the world's axial load on the guide wire): held at rest, the guide wire's drive force in
    measured_js settles at -f (the PID holds the position against the load, plant m dv/dt = u + f - b v); loads
    with an unknown joint, lengths that differ, a non-finite value, one beyond the axis's force limit or a stale
    stamp are dropped and counted by cause, and leave the applied load as it was."""
    node = start_driver(ros)
    rig = Rig(ros)
    loads = ros.publisher(JointState, "sim/joint_loads", DEFAULT_QOS)
    ros.wait_for_subscribers(loads)

    def send(names, efforts, stamp=None):
        msg = JointState(name=names, effort=efforts)
        msg.header.stamp = (stamp or rig.now()).to_msg()
        loads.publish(msg)

    f = -0.03
    send(["guide_wire"], [f])
    ros.wait_until(lambda: node.diag.counter("sim/joint_loads").accepted >= 1, 10.0, "the load")
    rig.wait(0.5)
    _, u = rig.series(rig.measured, "guide_wire", "effort")
    assert u[-1] == pytest.approx(-f, abs=1e-4)
    bad = [("unknown_joint", (["wire"], [0.01])), ("bad_size", (["guide_wire"], [])),
           ("non_finite", (["guide_wire"], [math.nan])), ("out_of_range", (["guide_wire"], [1e3])),
           ("stale", (["guide_wire"], [0.01], rig.now() + Duration(seconds=-1.0)))]
    for cause, args in bad:
        send(*args)
        ros.wait_until(lambda: node.diag.counter("sim/joint_loads").counts.get(cause, 0) >= 1, 10.0, cause)
    rig.wait(0.3)
    _, u = rig.series(rig.measured, "guide_wire", "effort")
    assert u[-1] == pytest.approx(-f, abs=1e-4)    # the last good load still applies
