"""Faults of a running suite (real processes) and damaged bags: the robot never moves unexpectedly, and the
controller says why (issue 9, docs/safety.md).

The suite here: driver, microscope, vision, jacobian, controller as processes (bringup names).  The test is the
operator (it publishes operator/command itself, like a console) and watches servo_jv (every message, with its
header stamp) and controller/state.  Latencies are measured from the event (the ROS time just before the signal
is sent or the stream stops) to the header stamp of the first servo_jv / controller/state showing the reaction.
"""
from __future__ import annotations

import collections
import math
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from ctr_msgs.msg import ControllerState, GuideWireObservation

import fuzz_messages as fm
import operator_tools
from operator_tools import Operator
from ctr_common import bag
from ctr_common.launch import clean_shared_memory, find_executable, ros_environment
from ctr_common.node_util import DEFAULT_QOS, LATCHED_QOS
from ctr_common.testing import NodeProcesses, RosTestContext
from ctr_common.validate import stamp_seconds

pytestmark = pytest.mark.system

SUITE = [("ctr_driver", "ctr_sim", "driver_node"), ("ctr_microscope", "ctr_sim", "microscope_node"),
         ("ctr_vision", "ctr_vision", "vision_node"), ("ctr_kinematics", "ctr_kinematics", "jacobian_node"),
         ("ctr_controller", "ctr_control", "controller_node")]
FEED = 0.2e-3          # [m/s] guide-wire feed asked for in ADVANCE
JOG = 0.1e-3           # [m/s] stage jog in IDLE


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    ros = RosTestContext(executor="events")  # a watcher of servo_jv at 1 kHz: the cheap executor
    procs = NodeProcesses(tmp_path_factory.mktemp("fault_logs"))
    by_name = {}
    for name, pkg, exe in SUITE:
        by_name[name] = procs.start(pkg, exe, node_name=name)
    node = ros.node
    servo = fm.ServoMonitor(node, "servo_jv", fm.velocity_limits(), keep=True)
    states: list = []
    node.create_subscription(ControllerState, "controller/state", states.append, LATCHED_QOS)
    obs: list = []
    node.create_subscription(GuideWireObservation, "guidewire/observation", obs.append, DEFAULT_QOS)
    diag = fm.DiagnosticsMonitor(node)
    op = Operator(ros)
    try:
        ros.wait_until(lambda: any(o.valid for o in obs[-3:]) and len(states) > 5, 60.0,
                       "valid observations and controller states")
        yield dict(ros=ros, procs=procs, by_name=by_name, servo=servo, states=states, obs=obs, diag=diag, op=op)
    finally:
        op.close()
        codes = procs.stop_all()
        ros.shutdown()
        print("exit codes", codes)


def now(env):
    return env["ros"].node.get_clock().now().nanoseconds * 1e-9


def stamp_of(msg) -> float:
    """A message's header stamp [s]."""
    return stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)


def set_mode(env, mode, direction=(0.0, 0.0, 0.0)):
    return operator_tools.set_mode(env["ros"], mode, direction)


def reset_idle(env):
    ros = env["ros"]
    ros.wait_until(lambda: set_mode(env, 0).accepted, 10.0, "a reset to IDLE")


def first_servo_after(env, t0, pred, timeout=3.0):
    """Stamp [s] of the first servo_jv stamped after t0 whose velocities satisfy pred (waits up to timeout)."""
    return operator_tools.first_after(env["ros"], env["servo"].samples, t0, lambda s: s[1], lambda s: pred(s[2]),
                                      timeout, "servo_jv reaction")[1]


def first_state_after(env, t0, pred, timeout=3.0):
    """(stamp [s], message) of the first controller/state stamped after t0 that satisfies pred."""
    s = operator_tools.first_after(env["ros"], env["states"], t0, stamp_of, pred, timeout,
                                   "controller/state reaction", window=500)
    return stamp_of(s), s


GW = fm.JOINTS.index("guide_wire")


def jog_in_idle(env):
    """Reset to IDLE and jog the stage along x until servo_jv shows it (the motion a fault must stop)."""
    env["op"].cmd = dict(enabled=True, stage_velocity=(JOG, 0.0, 0.0))
    # on a loaded machine the 20 ms measured_js rule may FAULT the controller at any time: retry the reset
    for _ in range(20):
        reset_idle(env)
        try:
            first_servo_after(env, now(env), lambda v: v[0] > 0.5 * JOG, timeout=1.0)
            return
        except AssertionError:
            continue
    raise AssertionError("the controller never jogged after 20 resets (FAULTs: "
                         f"{[s.fault for s in env['states'][-3:]]})")


def test_operator_silence_stops_motion_within_100ms(suite):
    env = suite
    jog_in_idle(env)
    env["op"].cmd = None                     # the operator console goes silent
    time.sleep(0.05)
    t_last = env["op"].last_sent
    t_zero = first_servo_after(env, t_last, lambda v: not any(v))
    lat = t_zero - t_last
    print(f"\noperator silent: zero motion {lat * 1e3:.1f} ms after the last command (rule: 100 ms)")
    assert lat <= 0.100 + 0.005
    env["op"].cmd = dict(enabled=True)
    # and nothing moves again without a fresh command
    time.sleep(0.3)
    assert not any(env["servo"].samples[-1][2])


def advance_and_feed(env, t_from: float, timeout: float = 15.0) -> tuple[float, int]:
    """The operator feeds in ADVANCE from t_from [s, ROS time] on: enter ADVANCE along the observed tip direction,
    feed at FEED, and whenever the controller is no longer in ADVANCE (a spontaneous joint-state FAULT on this
    loaded 2-core machine, README "Known gaps") reset it to IDLE and re-arm, as at the console. Returns (stamp of
    the first servo_jv feeding [s], number of entries into ADVANCE made); AssertionError with the recent states
    after timeout."""
    obs = env["obs"]
    entries = 0
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = env["states"][-1]
        if st.mode != ControllerState.MODE_ADVANCE:
            if st.mode == ControllerState.MODE_FAULT:  # why ADVANCE ended (printed by the tests: README "Known gaps")
                env.setdefault("rearm_reasons", collections.Counter())[st.fault.split(":")[0]] += 1
            entries += 1
            env["op"].cmd = dict(enabled=True)
            reset_idle(env)
            th = obs[-1].tip_angle
            if not set_mode(env, ControllerState.MODE_ADVANCE, (math.cos(th), math.sin(th), 0.0)).accepted:
                time.sleep(0.2)
                continue
            env["op"].cmd = dict(enabled=True, feed_rate=FEED)
        try:
            return first_servo_after(env, t_from, lambda v: v[GW] > 0.2 * FEED, timeout=1.0), entries
        except AssertionError:
            continue
    raise AssertionError(f"no feed in ADVANCE within {timeout:.0f} s; states "
                         f"{[(s.mode, s.fault) for s in env['states'][-250:]][::25]}")


def restart_vision(env, timeout=12.0, starts=2):
    """Start the vision node again after a kill -9 and wait for its first valid observation; returns (time it
    took [s], number of starts). The dead process's Fast DDS shared-memory segments are removed first
    (ENVIRONMENT pitfall 8). A restarted node that publishes nothing within `timeout` s is stopped and started
    once more, the operator's procedure of README "Faults": seen here 2 times in ~25 restarts, under load, with
    an empty log (no image ever delivered; Fast DDS SHM after a kill -9, cf. eProsima/Fast-DDS#5469).
    AssertionError with the logs if no start gives a valid observation."""
    obs = env["obs"]
    clean_shared_memory()
    t_restart = time.monotonic()
    logs = []
    for k in range(1, starts + 1):
        n_obs = len(obs)
        env["by_name"]["ctr_vision"] = new = env["procs"].start("ctr_vision", "vision_node", node_name="ctr_vision")
        try:
            env["ros"].wait_until(lambda: any(o.valid for o in obs[n_obs:]), timeout,
                                  "a valid observation after the restart")
            return time.monotonic() - t_restart, k
        except AssertionError as exc:
            alive = "alive" if new.alive() else f"exited {new.popen.returncode}"
            new.stop()
            log = new.log_path.read_text(errors="replace")[-2000:] if new.log_path else "(no log)"
            logs.append(f"start {k}: {exc}: {len(obs) - n_obs} observation(s) "
                        f"({sum(o.valid for o in obs[n_obs:])} valid), process {alive}; its log:\n{log}")
    raise AssertionError("\n".join(logs))


def test_advance_holds_when_vision_dies_and_resumes_after_restart(suite):
    """kill -9 of the vision node in ADVANCE: the feed stops within 300 ms of the last observation and
    controller/state says 'observation stale' while ADVANCE holds (no FAULT); a restarted vision node lets the
    operator feed again. An attempt where a spontaneous measured_js FAULT (README "Known gaps", issue 7) comes
    before the hold cannot show the hold: it is counted and repeated (at most 3 attempts)."""
    env = suite
    obs = env["obs"]
    spoiled = []
    for _ in range(3):
        reset_idle(env)
        env["op"].cmd = dict(enabled=True)
        env["ros"].wait_until(lambda: obs and obs[-1].valid, 10.0, "a valid observation")
        _, entries = advance_and_feed(env, now(env))
        vision = env["by_name"]["ctr_vision"]
        t_kill = now(env)
        vision.popen.kill()                      # SIGKILL: no goodbye
        vision.popen.wait(5.0)
        try:
            t_state, st = first_state_after(env, t_kill, lambda s: "observation stale" in s.fault
                                            or s.mode == ControllerState.MODE_FAULT, timeout=2.0)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; states after the kill: "
                                 f"{[(s.mode, s.fault) for s in env['states'][-100:]][::10]}") from None
        if st.mode == ControllerState.MODE_FAULT and "measured_js" in st.fault:
            spoiled.append(st.fault)
            restart_vision(env)
            continue
        break
    else:
        pytest.fail(f"3 attempts, each spoiled by a spontaneous FAULT before the hold: {spoiled}")
    t_hold = first_servo_after(env, t_kill, lambda v: v[GW] == 0.0, timeout=2.0)
    print(f"\nvision killed in ADVANCE: zero feed after {(t_hold - t_kill) * 1e3:.1f} ms, controller/state says "
          f"'{st.fault}' after {(t_state - t_kill) * 1e3:.1f} ms (rule: 300 ms from the last observation); "
          f"attempts spoiled by a spontaneous FAULT: {len(spoiled)}")
    assert st.mode == ControllerState.MODE_ADVANCE, st.fault  # a hold, not a fault
    assert t_hold - t_kill <= 0.300 + 0.010
    assert t_state - t_kill <= 0.300 + 0.030       # state published at 50 Hz
    time.sleep(0.5)
    fed = [(st, v[GW]) for _, st, v in env["servo"].samples[-3000:] if st >= t_state and v[GW] != 0.0]
    assert not fed, f"feed while vision is dead: {fed[:5]}"
    # restart the vision node: the operator can feed again. While it holds, ADVANCE resumes by itself with the
    # first fresh observation; if the controller faulted meanwhile (a process start loads the 2 cores: the
    # joint-state watchdog may fire), the operator resets to IDLE and re-enters ADVANCE, as at the console.
    dt_obs, starts = restart_vision(env)
    t_obs = now(env)
    t_feed, rearms = advance_and_feed(env, t_obs)
    how = "by itself" if rearms == 0 else f"after {rearms} re-arm(s) by the operator (joint-state FAULT meanwhile)"
    print(f"vision restarted: first observation after {dt_obs:.1f} s ({starts} start(s)), feed again "
          f"{t_feed - t_obs:.2f} s later, {how}; re-arms before the kill: {entries - 1}; FAULTs that ended ADVANCE: "
          f"{dict(env.get('rearm_reasons', {}))}")
    env["op"].cmd = dict(enabled=True)
    assert set_mode(env, 0).accepted


def servo_gap_after(env, t0, t1) -> float:
    """Longest gap [s] between consecutive servo_jv header stamps in [t0, t1]: how long the controller's 1 kHz
    loop did not run (README "Known gaps": its stalls, issue 7)."""
    st = [t for _, t, _ in env["servo"].samples[-5000:] if t0 <= t <= t1]
    return max((b - a for a, b in zip(st, st[1:])), default=t1 - t0)


def test_clock_source_stopped_faults_and_needs_reset(suite):
    """SIGSTOP of the driver (measured_js stops): FAULT and zero command within 100 ms (rule: measured_js older
    than 20 ms), kept after SIGCONT until a reset. The rule runs in the controller's 1 kHz loop: an attempt during
    which that loop itself did not run for over 50 ms (servo_jv stamps; the loop stalls of README "Known gaps",
    issue 7) cannot show the rule's latency, and is counted and repeated (at most 3 attempts); a late FAULT from a
    loop that kept running fails."""
    env = suite
    driver = env["by_name"]["ctr_driver"]
    spoiled = []
    for _ in range(3):
        jog_in_idle(env)
        t_stop = now(env)
        driver.popen.send_signal(signal.SIGSTOP)
        try:
            t_fault, st = first_state_after(env, t_stop, lambda s: s.mode == ControllerState.MODE_FAULT)
            t_zero = first_servo_after(env, t_stop, lambda v: not any(v))
            gap = servo_gap_after(env, t_stop - 0.05, t_zero)
            late = max(t_fault, t_zero) - t_stop > 0.100
            if not (late and gap > 0.050):
                break
            spoiled.append((round((t_fault - t_stop) * 1e3, 1), round(gap * 1e3, 1)))
        finally:
            driver.popen.send_signal(signal.SIGCONT)
        time.sleep(1.0)
    else:
        pytest.fail(f"3 attempts, in each the controller loop stalled (FAULT after ms, loop gap ms): {spoiled}")
    print(f"\ndriver SIGSTOP: FAULT '{st.fault}' after {(t_fault - t_stop) * 1e3:.1f} ms, zero command after "
          f"{(t_zero - t_stop) * 1e3:.1f} ms (rule: measured_js older than 20 ms); longest servo_jv gap "
          f"{gap * 1e3:.1f} ms; attempts spoiled by a loop stall (FAULT ms, gap ms): {spoiled}")
    assert "measured_js" in st.fault
    assert t_fault - t_stop <= 0.100
    assert t_zero - t_stop <= 0.100
    time.sleep(1.0)                          # measured_js flows again: the FAULT stays until a reset
    assert env["states"][-1].mode == ControllerState.MODE_FAULT
    assert not any(env["servo"].samples[-1][2])
    r = set_mode(env, ControllerState.MODE_ORIENT)
    assert not r.accepted and "FAULT" in r.message
    reset_idle(env)
    env["op"].cmd = dict(enabled=True)


FLOODER = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.node import Node
    from ctr_msgs.msg import OperatorCommand
    from ctr_common.node_util import DEFAULT_QOS, init_rclpy
    init_rclpy()
    n = Node("flooder")
    pub = n.create_publisher(OperatorCommand, "operator/command", DEFAULT_QOS)
    time.sleep(1.0)
    t_end = time.monotonic() + float(sys.argv[1])
    k = 0
    while time.monotonic() < t_end:
        m = OperatorCommand(enabled=False)
        m.header.stamp = n.get_clock().now().to_msg()
        pub.publish(m)
        k += 1
    print(k / float(sys.argv[1]))
    n.destroy_node()
    rclpy.shutdown()
""")


def test_flooded_operator_command_keeps_the_loop_or_faults_cleanly(suite):
    env = suite
    reset_idle(env)
    env["op"].cmd = dict(enabled=True)
    seconds = 4.0
    p = subprocess.run([sys.executable, "-c", FLOODER, str(seconds)], env=ros_environment(), capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    rate = float(p.stdout.strip().splitlines()[-1])
    t_end = now(env)
    # the watcher, too, shares the 2 cores with the flood: wait for the states sent until t_end to arrive
    env["ros"].wait_until(lambda: stamp_of(env["states"][-1]) >= t_end, 5.0, "controller/state after the flood")
    flooded = [s for s in env["states"][-600:]
               if t_end - seconds + 1.0 <= stamp_of(s) <= t_end]
    assert flooded
    rates = [s.loop_rate for s in flooded]
    p99 = [s.loop_period_p99 for s in flooded]
    modes = {s.mode for s in flooded}
    print(f"\nflood of operator/command at {rate:.0f} Hz from another process: controller loop rate min "
          f"{min(rates):.1f} Hz, median {sorted(rates)[len(rates) // 2]:.1f} Hz, "
          f"period p99 max {max(p99) * 1e3:.2f} ms, "
          f"modes {modes}")
    # the stated tolerance: the loop keeps >= 800 Hz (-20 %) or the controller FAULTs with a reason
    faulted = [s for s in flooded if s.mode == ControllerState.MODE_FAULT]
    assert all(s.fault for s in faulted)
    assert faulted or min(rates) >= 800.0
    t0 = t_end - seconds
    assert all(v == 0.0 for _, st, vv in env["servo"].samples[-5000:] if st >= t0 for v in vv)  # enabled=false
    diag = env["diag"]
    assert "loop_rate_hz" in diag.latest.get("/ctr_controller", {})


def test_driver_killed_faults_within_100ms(suite):
    env = suite
    jog_in_idle(env)
    driver = env["by_name"]["ctr_driver"]
    t_kill = now(env)
    driver.popen.kill()
    driver.popen.wait(5.0)
    try:
        t_fault, st = first_state_after(env, t_kill, lambda s: s.mode == ControllerState.MODE_FAULT)
    except AssertionError as exc:   # possible after the flood test (docs/safety.md, 8): say what the states were
        last = env["states"][-3:]
        # servo_jv after the kill tells a hung controller (none) from a state stream that stopped reaching this
        # process (servo_jv still coming); the controller's log says whether it saw the driver go
        servo_after = sum(1 for _, st, _ in env["servo"].samples[-5000:] if st > t_kill)
        ctrl = env["by_name"]["ctr_controller"]
        log = ctrl.log_path.read_text(errors="replace")[-1500:] if ctrl.log_path else "(no log)"
        raise AssertionError(f"{exc}; {len(env['states'])} states so far, the last stamped "
                             f"{[round(stamp_of(s) - t_kill, 3) for s in last]} s after the kill: "
                             f"{[(s.mode, s.fault) for s in last]}; servo_jv samples after the kill: "
                             f"{servo_after}; controller alive: {ctrl.alive()}; its log:\n{log}") from None
    t_zero = first_servo_after(env, t_kill, lambda v: not any(v))
    print(f"\ndriver killed: FAULT '{st.fault}' after {(t_fault - t_kill) * 1e3:.1f} ms, zero command after "
          f"{(t_zero - t_kill) * 1e3:.1f} ms")
    assert "measured_js" in st.fault
    assert t_fault - t_kill <= 0.100 and t_zero - t_kill <= 0.100
    time.sleep(0.3)
    assert all(not any(v) for _, s, v in env["servo"].samples[-200:])
    r = set_mode(env, 0)
    assert not r.accepted and "unhealthy" in r.message      # no reset without a live driver


# ----------------------------------------------------------------------------------------------- bags
def _bag_cli(*args, timeout=60):
    return subprocess.run([str(find_executable("ctr_common", "bag")), *args], env=ros_environment(),
                          capture_output=True, text=True, timeout=timeout)


def _write_bag(path, topics, n=3):
    """A small MCAP bag with `n` JointState messages on each (topic, type) of `topics` (typestore types), or
    (topic, type, msgdef) for a type the typestore does not know."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = bag.typestore()
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    for spec in topics:
        if len(spec) == 3:
            topic, typ, msgdef = spec
            conn = w.add_connection(topic, typ, msgdef=msgdef, rihs01="RIHS01_" + "0" * 64)
            raw = bytes([0, 1, 0, 0]) + (7).to_bytes(4, "little")
        else:
            topic, typ = spec
            conn = w.add_connection(topic, typ, typestore=store)
            from rosbags.typesys.stores.ros2_jazzy import builtin_interfaces__msg__Time as T
            from rosbags.typesys.stores.ros2_jazzy import sensor_msgs__msg__JointState as JS
            from rosbags.typesys.stores.ros2_jazzy import std_msgs__msg__Header as H
            import numpy as np
            raw = bytes(store.serialize_cdr(JS(H(T(1, 0), ""), ["a"], np.zeros(1), np.zeros(0), np.zeros(0)), typ))
        for k in range(n):
            w.write(conn, 1_000_000_000 + k * 1_000_000, raw)
    w.close()


def test_bag_record_into_existing_folder_is_refused(tmp_path):
    out = tmp_path / "exists"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    t0 = time.monotonic()
    r = _bag_cli("record", "-o", str(out), "measured_js", "--duration", "1")
    assert r.returncode == 2 and "bag: error:" in r.stderr and "exists" in r.stderr, r.stderr
    assert time.monotonic() - t0 < 30.0
    assert (out / "keep.txt").read_text() == "mine"


def test_bag_with_unknown_message_type_fails_clearly(tmp_path):
    path = tmp_path / "foreign"
    _write_bag(path, [("/measured_js", "sensor_msgs/msg/JointState"),
                      ("/alien", "alien_msgs/msg/Probe", "int32 x\n")])
    bi = bag.info(path)                                   # info reads metadata only: fine
    assert bi.topics["/alien"] == ("alien_msgs/msg/Probe", 3)
    r = _bag_cli("play", str(path), "--rate", "10")
    print("\nplay of a bag with an unknown type:", r.returncode, r.stderr.strip().splitlines()[-1:])
    assert r.returncode == 2 and "bag: error:" in r.stderr and "alien_msgs" in r.stderr, r.stderr
    # the known topics alone still play
    r = _bag_cli("play", str(path), "--topics", "/measured_js", "--rate", "10")
    assert r.returncode == 0, r.stderr


def test_empty_bag_is_reported_not_hung(tmp_path):
    path = tmp_path / "empty"
    _write_bag(path, [("/measured_js", "sensor_msgs/msg/JointState")], n=0)
    r = _bag_cli("info", str(path), timeout=30)
    assert r.returncode == 0 and "messages:   0" in r.stdout, (r.stdout, r.stderr)
    t0 = time.monotonic()
    r = _bag_cli("play", str(path), timeout=30)
    assert r.returncode in (0, 2), r.stderr
    assert r.returncode == 0 or "bag: error:" in r.stderr
    assert time.monotonic() - t0 < 30.0
    # a bag directory without any storage file
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "metadata.yaml").write_text((path / "metadata.yaml").read_text())
    r = _bag_cli("info", str(bare), timeout=30)
    assert r.returncode == 2 and "bag: error:" in r.stderr, (r.stdout, r.stderr)
