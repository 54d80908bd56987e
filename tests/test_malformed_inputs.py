"""Every subscriber of every node, fed malformed messages interleaved with good ones, with the nodes running as
their own processes (issue 9, docs/safety.md).

Set-up: driver, microscope, vision, jacobian, force, controller and teleop run as processes.  Their OUTPUTS are
remapped to private names (/fz/...) and this test relays the good ones back onto the real input topics, so the
test is the only publisher on every input topic and knows exactly how many good and bad messages each subscriber
was sent:

    test: measured_js (100 Hz good) ............................ -> vision, jacobian, force, controller
    test: sim/true_js (100 Hz good) ............................ -> microscope -> /fz/image_raw -> relay
    relay: microscope/image_raw (10 Hz good frames) ............ -> vision -> /fz/observation -> relay
    relay: guidewire/observation ............................... -> jacobian, force, controller
    relay: kinematics/jacobian, force/estimate, measured_cf .... -> controller
    test: joy (50 Hz good) ..................................... -> teleop -> /fz/command -> relay
    relay: operator/command .................................... -> controller -> /fz/servo_jv (checked)
    test: servo_jv (100 Hz zero velocity) ...................... -> driver
plus two bad messages every 2 ms, round robin over the topics (tests/fuzz_messages.py: one defect each), and
bad controller/set_mode requests.

QoS accounting.  Each node reports per input topic `accepted` and `dropped` (ctr_common.node_util.Diagnostics).
With S = good + bad messages sent to it, lost L = S - accepted - dropped are the messages the subscription never
handed to a callback or took (the controller's keep-last-1 measured_js overwritten between two ticks, best-effort
images, observations beyond a busy node's queue of 10; the vision, Jacobian and force nodes read measured_js from a
deep polled queue, ctr_common.node_util.JointFeed, and lose next to none), plus the messages still queued at the
second snapshot.  Every bad message that was delivered must be dropped: dropped >= bad - L, which is the same as
accepted <= good (no bad message was accepted).  The losses are printed.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from ctr_msgs.msg import ControllerState, CtrJacobian, GuideWireObservation, OperatorCommand, TipForce
from ctr_msgs.srv import SetMode
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import Image, JointState, Joy

import fuzz_messages as fm
from ctr_common.node_util import DEFAULT_QOS, IMAGE_QOS, LATCHED_QOS, SERVO_QOS
from ctr_common.validate import stamp_seconds

pytestmark = pytest.mark.system

BAD_PER_TICK = 2       # bad messages per 2 ms tick (1000 per second, interleaved with the good streams)
TICK_S = 0.002
FUZZ_S = 10.5          # seconds of fuzzing: 1000+ bad messages for each of the 10 families

NODES = {  # bringup name: (package, executable, remaps of its outputs)
    "ctr_driver": ("ctr_sim", "driver_node", {"measured_js": "/fz/driver_js", "sim/true_js": "/fz/true_js"}),
    "ctr_microscope": ("ctr_sim", "microscope_node", {"microscope/image_raw": "/fz/image_raw",
                                                      "sim/ground_truth": "/fz/ground_truth"}),
    "ctr_vision": ("ctr_vision", "vision_node", {"guidewire/observation": "/fz/observation",
                                                 "guidewire/overlay": "/fz/overlay"}),
    "ctr_kinematics": ("ctr_kinematics", "jacobian_node", {"kinematics/jacobian": "/fz/jacobian",
                                                           "measured_cp": "/fz/measured_cp"}),
    "ctr_force": ("ctr_force", "force_node", {"force/estimate": "/fz/force", "measured_cf": "/fz/measured_cf"}),
    "ctr_controller": ("ctr_control", "controller_node", {"servo_jv": "/fz/servo_jv"}),
    "ctr_teleop": ("ctr_control", "teleop_node", {"operator/command": "/fz/command"}),
}

# This test process is not a real-time joint-state source (its 100 Hz stream has gaps of tens of ms on 2 busy
# cores), so the controller's measured_js timeout is relaxed here; timing faults are tests/test_faults.py's.
PARAMETERS = {"ctr_controller": {"joint_state_timeout_s": 3.0}}   # < fuzz_messages.STALE_S

# (topic, generator, kinds {kind: cause}, consumers (node names) that must drop every one of them)
JS_CONSUMERS = ("ctr_vision", "ctr_kinematics", "ctr_force", "ctr_controller")
OBS_CONSUMERS = ("ctr_kinematics", "ctr_force", "ctr_controller")


def _bad_schedule():
    """Round robin of (topic, kind, make(now_s)) over every input topic."""
    js = [("measured_js", k, (lambda k: lambda t: fm.bad_joint_state(k, t))(k)) for k in fm.JOINT_KINDS]
    tj = [("sim/true_js", k, (lambda k: lambda t: fm.bad_joint_state(k, t))(k)) for k in fm.JOINT_KINDS]
    sv = [("servo_jv", k, (lambda k: lambda t: fm.bad_joint_state(k, t, {j: 0.0 for j in fm.JOINTS},
                                                                   "velocity"))(k)) for k in fm.SERVO_KINDS]
    im = [("microscope/image_raw", k, (lambda k: lambda t: fm.bad_image(k, t))(k)) for k in fm.IMAGE_KINDS]
    ob = [("guidewire/observation", k, (lambda k: lambda t: fm.bad_observation(k, t))(k))
          for k in {**fm.OBSERVATION_KINDS, **fm.OBSERVATION_PARTIAL_KINDS}]
    jc = [("kinematics/jacobian", k, (lambda k: lambda t: fm.bad_jacobian(k, t))(k)) for k in fm.JACOBIAN_KINDS]
    fo = [("force/estimate", k, (lambda k: lambda t: fm.bad_force(k, t))(k))
          for k in {**fm.FORCE_KINDS, **fm.FORCE_NON_PSD_KINDS}]
    cf = [("measured_cf", k, (lambda k: lambda t: fm.bad_wrench(k, t))(k)) for k in fm.WRENCH_KINDS]
    cm = [("operator/command", k, (lambda k: lambda t: fm.bad_command(k, t))(k))
          for k in (*fm.COMMAND_KINDS, *fm.CONTRADICTORY_KINDS)]
    jy = [("joy", k, (lambda k: lambda t: fm.bad_joy(k, t))(k)) for k in fm.JOY_KINDS]
    families = [js, tj, sv, im, ob, jc, fo, cf, cm, jy]
    longest = max(len(f) for f in families)
    # one cycle: every family in turn, each stepping through its kinds; every kind of every family occurs
    return [f[i % len(f)] for i in range(longest) for f in families]


def test_every_subscriber_drops_malformed_input(ros, node_procs):
    node = ros.node
    for name, (pkg, exe, remaps) in NODES.items():
        node_procs.start(pkg, exe, node_name=name, remaps=remaps, parameters=PARAMETERS.get(name))
    diag = fm.DiagnosticsMonitor(node)
    limits = fm.velocity_limits()
    servo = fm.ServoMonitor(node, "/fz/servo_jv", limits)
    states: list = []
    node.create_subscription(ControllerState, "controller/state", states.append, LATCHED_QOS)

    pubs = {"measured_js": (JointState, SERVO_QOS), "sim/true_js": (JointState, SERVO_QOS),
            "servo_jv": (JointState, SERVO_QOS), "microscope/image_raw": (Image, IMAGE_QOS),
            "guidewire/observation": (GuideWireObservation, DEFAULT_QOS),
            "kinematics/jacobian": (CtrJacobian, DEFAULT_QOS), "force/estimate": (TipForce, DEFAULT_QOS),
            "measured_cf": (WrenchStamped, DEFAULT_QOS),
            "operator/command": (OperatorCommand, DEFAULT_QOS), "joy": (Joy, DEFAULT_QOS)}
    pub = {t: ros.publisher(typ, t, qos) for t, (typ, qos) in pubs.items()}
    good_t: dict[str, list] = {t: [] for t in pubs}  # ROS time [s] of each good message sent, per topic
    bad = {t: 0 for t in pubs}
    bad_kinds: dict[tuple[str, str], int] = {}
    lock = threading.Lock()

    def now():
        return node.get_clock().now().nanoseconds * 1e-9

    def send_good(topic, msg, t):
        with lock:
            good_t[topic].append(t)
        pub[topic].publish(msg)

    def relay(src, dst, typ, qos):
        node.create_subscription(typ, src, lambda msg: send_good(dst, msg, now()), qos)

    relay("/fz/image_raw", "microscope/image_raw", Image, IMAGE_QOS)
    relay("/fz/observation", "guidewire/observation", GuideWireObservation, DEFAULT_QOS)
    relay("/fz/jacobian", "kinematics/jacobian", CtrJacobian, DEFAULT_QOS)
    relay("/fz/force", "force/estimate", TipForce, DEFAULT_QOS)
    relay("/fz/measured_cf", "measured_cf", WrenchStamped, DEFAULT_QOS)
    relay("/fz/command", "operator/command", OperatorCommand, DEFAULT_QOS)
    # how many subscribers each input topic must reach before anything is sent
    needs = {"measured_js": 4, "sim/true_js": 1, "servo_jv": 1, "microscope/image_raw": 1,
             "guidewire/observation": 3, "kinematics/jacobian": 1, "force/estimate": 1, "measured_cf": 1,
             "operator/command": 1,
             "joy": 1}
    for t, n in needs.items():
        ros.wait_for_subscribers(pub[t], n, timeout=40.0)
    ros.wait_until(lambda: node.count_publishers("/fz/servo_jv") >= 1 and node.count_publishers("/fz/command") >= 1,
                   30.0, "controller and teleop outputs")

    stop = threading.Event()
    gaps: list = []

    def good_streams(k, t):
        if k % 5 == 0:
            send_good("measured_js", fm.good_joint_state(t), t)
            send_good("sim/true_js", fm.good_joint_state(t), t)
            send_good("servo_jv", fm.good_joint_state(t, {j: 0.0 for j in fm.JOINTS}, "velocity"), t)
        if k % 10 == 0:
            send_good("joy", fm.good_joy(t), t)

    def run(seconds, schedule, n_ticks=None):
        k, deadline, last = 0, time.perf_counter(), time.perf_counter()
        t_end = last + seconds
        while not stop.is_set() and time.perf_counter() < t_end and (n_ticks is None or k < n_ticks):
            deadline += TICK_S
            dt = deadline - time.perf_counter()
            if dt > 0:
                time.sleep(dt)
            else:
                deadline = time.perf_counter()
            p = time.perf_counter()
            gaps.append(p - last)
            last = p
            t = now()
            good_streams(k, t)
            js_bad = False
            for i in range(BAD_PER_TICK if schedule else 0):
                topic, kind, make = schedule[(BAD_PER_TICK * k + i) % len(schedule)]
                pub[topic].publish(make(t))
                with lock:
                    bad[topic] += 1
                bad_kinds[(topic, kind)] = bad_kinds.get((topic, kind), 0) + 1
                js_bad = js_bad or topic == "measured_js"
            if js_bad:
                # the controller keeps the last measured_js only (keep-last-1): a bad one sent just after the good
                # one replaces it, and with this 1 kHz sender in phase with the 1 kHz loop that went on for 3 s in
                # a fresh clone's run (FAULT: measured_js stale 3.0 s); a good one after the bad ones of a tick
                send_good("measured_js", fm.good_joint_state(t), t)
            k += 1

    # warm-up with good traffic only: vision observes the straight wire, the chain runs end to end
    obs_seen: list = []
    node.create_subscription(GuideWireObservation, "/fz/observation", obs_seen.append, DEFAULT_QOS)
    warm = threading.Thread(target=run, args=(25.0, None), daemon=True)
    warm.start()
    try:
        ros.wait_until(lambda: any(o.valid for o in obs_seen[-3:]) and len(good_t["kinematics/jacobian"]) > 2
                       and len(good_t["force/estimate"]) > 2 and servo.count > 100
                       and len(good_t["operator/command"]) > 5,
                       25.0, "valid observations, jacobians, force estimates, operator commands and servo_jv")
        # the controller may have faulted while the processes started (measured_js not yet flowing): reset it
        client = node.create_client(SetMode, "controller/set_mode")
        assert client.wait_for_service(timeout_sec=10.0)
        fut = client.call_async(SetMode.Request(mode=ControllerState.MODE_IDLE))
        ros.wait_until(fut.done, 5.0, "set_mode IDLE")
        assert fut.result().accepted, fut.result().message
        n0 = len(states)
        ros.wait_until(lambda: len(states) >= n0 + 25, 5.0, "controller states")
    finally:
        stop.set()
        warm.join()
    assert all(s.mode == ControllerState.MODE_IDLE for s in states[-20:]), [(s.mode, s.fault) for s in states[-5:]]
    # counters before fuzzing (diagnostics are cumulative): wait for a fresh publication of every node
    ros.wait_until(lambda: all(f"/{n}" in diag.latest for n in NODES), 5.0, "diagnostics of every node")
    diag.wait_fresh(ros, [f"/{n}" for n in NODES])
    base = {n: dict(diag.latest[f"/{n}"]) for n in NODES}
    base_stamp = {n: diag.stamps[f"/{n}"] for n in NODES}
    base_good, base_bad = {t: len(v) for t, v in good_t.items()}, dict(bad)
    n_states = len(states)

    # bad set_mode requests (paced, from a thread of the test's own): every one must be refused
    answers: list = []

    def ask_bad_modes():
        for _ in range(4):
            for kind, req in fm.bad_set_mode_requests():
                if stop.is_set():
                    return
                fut = client.call_async(req)
                t0 = time.monotonic()
                while not fut.done() and time.monotonic() - t0 < 5.0:
                    time.sleep(0.005)
                answers.append((kind, fut.result() if fut.done() else None))
                time.sleep(0.05)

    stop.clear()
    schedule = _bad_schedule()
    # whole cycles of the schedule, enough for 1000 bad messages per family (so >= 1000 per node)
    n_families = len({topic for topic, _, _ in schedule})
    n_ticks = math.ceil(len(schedule) * math.ceil(n_families * 1000 / len(schedule)) / BAD_PER_TICK)
    # the time is only a cap against a hang: on a loaded 2-core VM a starved sender can manage a few thousand
    # ticks in 3 x FUZZ_S, too few for the driver's 1000 bad messages asserted below, hence 6 x
    fuzz = threading.Thread(target=run, args=(6 * FUZZ_S, schedule, n_ticks), daemon=True)
    modes = threading.Thread(target=ask_bad_modes, daemon=True)
    servo_before = servo.count
    t_fuzz0, wall0 = now(), time.perf_counter()
    fuzz.start()
    modes.start()
    fuzz.join()
    t_fuzz1, fuzz_wall = now(), time.perf_counter() - wall0
    stop.set()
    modes.join(timeout=10.0)
    # good traffic keeps flowing while the nodes publish their last counters
    stop.clear()
    tail = threading.Thread(target=run, args=(2.5, None), daemon=True)
    tail.start()
    tail.join()
    n_end = len(states)          # the good streams stop here (the controller then FAULTs on stale measured_js)
    stop.set()
    diag.wait_fresh(ros, [f"/{n}" for n in NODES])

    # ---- report
    def delta(nm, key):
        return int(float(diag.latest[f"/{nm}"].get(key, 0))) - int(float(base[nm].get(key, 0)))

    sent_good = {t: len(v) - base_good[t] for t, v in good_t.items()}
    end_stamp = {n: diag.stamps[f"/{n}"] for n in NODES}

    def good_for(topic, nm):
        """Good messages of `topic` that `nm`'s counters can hold between its two snapshots: those sent between
        the two statuses' stamps (the relayed streams never stop: a node keeps publishing, teleop at 50 Hz), the
        first one 0.1 s early (a message sent just before the first status may reach the node after it: counted
        there, so it must be counted here; the margin can only add to `lost`)."""
        with lock:
            return sum(1 for t in good_t[topic] if base_stamp[nm] - 0.1 < t <= end_stamp[nm])
    sent_bad = {t: bad[t] - base_bad[t] for t in bad}
    consumers = {"measured_js": JS_CONSUMERS, "sim/true_js": ("ctr_microscope",), "servo_jv": ("ctr_driver",),
                 "microscope/image_raw": ("ctr_vision",), "guidewire/observation": OBS_CONSUMERS,
                 "kinematics/jacobian": ("ctr_controller",), "force/estimate": ("ctr_controller",),
                 "measured_cf": ("ctr_controller",),
                 "operator/command": ("ctr_controller",), "joy": ("ctr_teleop",)}
    # bad messages that a consumer ACCEPTS by design (fields it does not read; contradictory commands)
    accepted_by_design = {("ctr_controller", "operator/command"): set(fm.CONTRADICTORY_KINDS)}
    per_node_bad = {n: 0 for n in NODES}
    rows, problems = [], []
    for topic, nodes in consumers.items():
        for nm in nodes:
            benign = accepted_by_design.get((nm, topic), set())
            n_benign = sum(v for (t, k), v in bad_kinds.items() if t == topic and k in benign)
            g, b = good_for(topic, nm) + n_benign, sent_bad[topic] - n_benign
            acc, drp = delta(nm, f"{topic}.accepted"), delta(nm, f"{topic}.dropped")
            lost = g + b - acc - drp
            per_node_bad[nm] += b
            rows.append((nm, topic, g, b, acc, drp, lost))
            if acc > g:
                problems.append(f"{nm} accepted {acc - g} more '{topic}' messages than good ones were sent "
                                f"(dropped {drp} of {b} bad, lost {lost})")
            if lost < 0:
                problems.append(f"{nm} counted {-lost} more '{topic}' messages than were sent")
            if drp < b - lost:
                problems.append(f"{nm} dropped {drp} '{topic}' but {b} bad were sent and only {lost} lost")
            if b and drp == 0:
                problems.append(f"{nm} received none of the {b} bad '{topic}' messages (lost {lost})")
    print(f"\n{'node':<16}{'topic':<24}{'good':>7}{'bad':>7}{'accepted':>10}{'dropped':>9}{'lost':>7}")
    for r in rows:
        print(f"{r[0]:<16}{r[1]:<24}{r[2]:>7}{r[3]:>7}{r[4]:>10}{r[5]:>9}{r[6]:>7}")
    for nm in NODES:
        print(f"  {nm}: causes", {t: diag.causes(f"/{nm}", t) for t in consumers if nm in consumers[t]})
    refused = [(k, a.accepted, a.message) for k, a in answers if a is not None]
    print(f"set_mode: {len(answers)} bad requests, {sum(1 for _, acc, _ in refused if not acc)} refused; e.g. "
          f"{refused[:2]}")
    p = sorted(gaps)
    print(f"test sender: {len(gaps)} ticks, period p99 {p[int(0.99 * len(p))] * 1e3:.2f} ms, max {p[-1] * 1e3:.1f} "
          f"ms; servo_jv seen {servo.count - servo_before}, max |v| {servo.max_abs}")

    # ---- assertions
    for nm in NODES:
        assert per_node_bad[nm] >= 1000, (nm, per_node_bad[nm])
    assert not problems, "\n".join(problems)
    assert len(answers) >= 50 and all(a is not None and not a.accepted and a.message for _, a in answers), refused
    fuzz_states = states[n_states:n_end]
    assert fuzz_states, "no controller/state during the fuzzing"
    faults = [(s.mode, s.fault) for s in fuzz_states if s.mode != ControllerState.MODE_IDLE]
    assert not faults, f"the controller left IDLE under malformed input: {faults[:3]}"
    assert max(s.loop_rate for s in fuzz_states[-10:]) > 500.0   # keeps its loop (1 kHz nominal; load-dependent)
    # servo_jv: never non-finite, never over the limits; and with only zero-motion good commands, always zero
    # (this process's own keep-last-1 subscription sees only part of the 1 kHz stream on a loaded machine)
    assert servo.count - servo_before > 2000, servo.count - servo_before
    assert servo.nonfinite == 0 and servo.over_limit == 0 and servo.bad_names == 0
    assert servo.nonzero == 0, f"malformed or contradictory input moved the robot: max |v| {servo.max_abs}"
    # the good messages around the bad ones were processed: vision kept observing, force kept estimating
    # (liveness, not throughput: on 2 shared cores the 10 Hz vision slows when other sessions load the machine;
    # measured 94 observations in a 19 s fuzz with three more test sessions running)
    obs_t = sorted(stamp_seconds(o.header.stamp.sec, o.header.stamp.nanosec) for o in obs_seen)
    obs_t = [t for t in obs_t if t_fuzz0 <= t <= t_fuzz1]
    worst_gap = max(np.diff([t_fuzz0, *obs_t, t_fuzz1]))
    print(f"vision during the fuzz: {len(obs_t)} observations in {fuzz_wall:.1f} s, longest gap {worst_gap:.2f} s")
    assert worst_gap <= 2.0, f"vision stalled for {worst_gap:.2f} s under malformed input"
    assert sent_good["guidewire/observation"] >= 0.3 * 10 * fuzz_wall
    assert sent_good["force/estimate"] >= 0.5 * sent_good["guidewire/observation"]
    assert sent_good["kinematics/jacobian"] >= 0.8 * sent_good["guidewire/observation"]
    assert sent_good["operator/command"] >= 0.8 * 50 * FUZZ_S
    # every node alive, and each exits cleanly on SIGINT
    dead = [(p.executable, p.popen.poll()) for p in node_procs.procs if not p.alive()]
    assert not dead, dead
    codes = node_procs.stop_all()
    assert all(c == 0 for c in codes.values()), codes
