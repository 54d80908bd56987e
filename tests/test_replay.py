"""Replay of recorded bags through the nodes (issue 8): tests/fixtures/<session>/ were recorded from the simulated
suite by tests/tools/record_fixtures.py (its docstring says what each session does; <session>.json holds the
script and the parameters that differed from suite.yaml).

Each test starts ONE node as a process with use_sim_time:=true, plays the recorded inputs of that node with
/clock (= the bag time, `ros2 bag play --clock`), and compares what the node publishes with
  - the recorded GOLDEN outputs of the same node (matched by header stamp): a regression guard, with tolerances
    that a re-implementation of the same method must meet (re-record the fixtures after a deliberate change);
  - the simulator's recorded GROUND TRUTH (sim/ground_truth), with the accuracy bounds of the node's own issue.
The playback's timing error (actual minus scheduled publication) is measured on every message.
"""
from __future__ import annotations

import collections
import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from ctr_msgs.msg import ControllerState, GuideWireObservation, TipForce
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

import operator_tools
from ctr_common import bag
from ctr_common.node_util import DEFAULT_QOS, LATCHED_QOS, PolledSubscription
from ctr_common.testing import NodeProcesses, RosTestContext
from ctr_sim.bringup import default_params_file

pytestmark = pytest.mark.system

FIXTURES = Path(__file__).resolve().parent / "fixtures"
SESSIONS = ("mode1_orient", "mode2_contact")
PLAYBACK_P99_S = 2e-3       # issue 8 acceptance 3: playback timing error p99 [s]: measured by `make bench`
PLAYBACK_P99_LOGIC_S = 0.02  # here only a logic bound (no timing assertions in CI: the machines are shared)


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def recorded(session: str, topic: str) -> list[tuple[int, object]]:
    """(log time [ns], decoded message) of one topic of a fixture."""
    return [(t, m) for _, t, m in bag.decode_messages(FIXTURES / session, {topic})]


def meta(session: str) -> dict:
    return json.loads((FIXTURES / f"{session}.json").read_text())


class Replay:
    """One node under test as a process (use_sim_time) and a player for its inputs, in this test's context."""

    def __init__(self, tmp_path, session: str, package: str, executable: str, name: str, inputs: list[str],
                 parameters: dict | None = None):
        self.session = session
        self.ros = RosTestContext(executor="events")
        self.procs = NodeProcesses(tmp_path / "logs")
        params = {"use_sim_time": True, **meta(session)["parameters"].get(name, {}), **(parameters or {})}
        self.procs.start(package, executable, node_name=name, params_file=default_params_file(), parameters=params)
        self.player = self.ros.add_node(Node("replay_player", context=self.ros.context))
        self.inputs = inputs

    def play(self, wait_for: list[str], during=None) -> np.ndarray:
        """Wait until the node subscribes `wait_for`, play the inputs with /clock; `during()` runs in a thread
        alongside (e.g. the operator's set_mode calls). Returns the playback timing errors [s]."""
        node = self.ros.node
        self.ros.wait_until(lambda: all(node.count_subscribers(t) >= 1 for t in wait_for), 30.0,
                            f"the node under test subscribed to {wait_for}")
        time.sleep(0.5)
        side = None
        if during is not None:
            side = threading.Thread(target=during, daemon=True)
            side.start()
        # SCHED_FIFO 10 (below the controller's loop at 20): p99 0.14-0.18 ms in `make bench` against 1-4 ms
        errors = bag.play(self.player, FIXTURES / self.session, topics=self.inputs, clock=True,
                          wait_for_subscribers_s=5.0, realtime_priority=10)
        if side is not None:
            side.join(10.0)
        time.sleep(0.5)                               # the last outputs arrive
        return errors

    def close(self):
        self.procs.stop_all()
        self.ros.shutdown()


def collect_replay(r: Replay, msg_type, topic: str, wait_for: list[str]):
    """Play r's inputs and collect the node's messages on `topic`: (messages, playback timing errors [s])."""
    got: list = []
    r.ros.node.create_subscription(msg_type, topic, got.append, DEFAULT_QOS)
    try:
        err = r.play(wait_for)
    finally:
        r.close()
    return got, err


def golden_pairs(session: str, topic: str, got: list):
    """(truth by stamp, [(replayed, golden)] matched by header stamp) for a node's output topic."""
    golden = {stamp_ns(m.header): m for _, m in recorded(session, topic)}
    truth = {stamp_ns(m.header): m for _, m in recorded(session, "/sim/ground_truth")}
    return truth, [(m, golden[stamp_ns(m.header)]) for m in got if stamp_ns(m.header) in golden], golden


def report_timing(err: np.ndarray, what: str) -> float:
    p99 = float(np.percentile(err, 99))
    print(f"\n{what}: playback of {len(err)} messages, timing error p50 {np.median(err) * 1e3:.3f} ms, "
          f"p99 {p99 * 1e3:.3f} ms, max {err.max() * 1e3:.2f} ms")
    return p99


def test_fixtures_are_small_and_complete():
    """The fixtures exist, are under 5 MB each and hold what the replay tests need."""
    for s in SESSIONS:
        size = sum(f.stat().st_size for f in (FIXTURES / s).iterdir())
        assert size < 5e6, f"{s}: {size / 1e6:.2f} MB"
        topics = bag.info(FIXTURES / s).topics
        for t in ("/microscope/image_raw", "/sim/ground_truth", "/measured_js", "/measured_js/throttled",
                  "/guidewire/observation", "/force/estimate", "/kinematics/jacobian", "/servo_jv",
                  "/controller/state", "/operator/command"):
            assert topics.get(t, ("", 0))[1] > 0, (s, t)
    # the sessions did what their names say (ground truth): mode I turned the wire, mode II touched the agar
    gt1 = [m for _, m in recorded("mode1_orient", "/sim/ground_truth")]
    assert max(m.tip_angle for m in gt1) - min(m.tip_angle for m in gt1) > math.radians(3.0)
    assert not any(m.in_contact for m in gt1)
    gt2 = [m for _, m in recorded("mode2_contact", "/sim/ground_truth")]
    assert any(m.in_contact for m in gt2)
    modes = {s: {m.mode for _, m in recorded(s, "/controller/state")} for s in SESSIONS}
    assert ControllerState.MODE_ORIENT in modes["mode1_orient"] and ControllerState.MODE_ADVANCE in modes[
        "mode2_contact"]
    assert ControllerState.MODE_FAULT not in modes["mode1_orient"] | modes["mode2_contact"]


@pytest.mark.parametrize("session", SESSIONS)
def test_vision_replay_matches_golden_and_ground_truth(session, tmp_path):
    # every replayed frame (the bag keeps every 2nd camera frame; its observations are the golden ones)
    # controller/state too: with suite.yaml's load_in_vessel (transverse) the shape fit depends on the mode
    r = Replay(tmp_path, session, "ctr_vision", "vision_node", "ctr_vision",
               ["/microscope/image_raw", "/measured_js/throttled", "/controller/state"], parameters={"rate_hz": 0.0})
    got, err = collect_replay(r, GuideWireObservation, "guidewire/observation", ["/microscope/image_raw"])
    truth, pairs, _ = golden_pairs(session, "/guidewire/observation", got)
    n_images = len(recorded(session, "/microscope/image_raw"))
    print(f"\n{session}: {n_images} images replayed, {len(got)} observations, {len(pairs)} matched to golden")
    # (the node processes the newest frame: one arriving while it is busy may replace an unprocessed one)
    assert len(got) >= n_images - 2 and len(pairs) >= 0.85 * n_images
    for m, g in pairs:
        assert m.valid == g.valid
        if g.valid:   # the same method on the same image: the same wire, to a small fraction of a pixel / degree
            assert m.tip_angle == pytest.approx(g.tip_angle, abs=math.radians(0.05))
            assert m.exit_angle == pytest.approx(g.exit_angle, abs=math.radians(0.1))
            assert math.hypot(m.tip.x - g.tip.x, m.tip.y - g.tip.y) <= 0.25 * 20e-6
    # against the truth where the wire is visible (outside the tissue). Positions as B - A: vision places frame O
    # from the stage's ENCODERS, which the 0.2 mm backlash offsets from the true stage by up to 0.1 mm per axis
    # (measured here: A and B both ~100 um off in x and y once the stage has reversed), B - A is free of it.
    # Tip angle: issue 5's 0.3 deg RMS (measured 0.049 deg in mode I, 0.21 deg in mode II over 19 / 15 frames
    # since the centreline takes the wire's own edges; 0.33 / 0.26 deg before, with a 0.5 deg bound).
    errs = []
    for m in got:
        gt = truth.get(stamp_ns(m.header))
        if gt is not None and m.valid and not gt.punctured:
            d = ((m.tip.x - m.exit.x) - (gt.tip.x - gt.exit.x), (m.tip.y - m.exit.y) - (gt.tip.y - gt.exit.y))
            errs.append((m.tip_angle - gt.tip_angle, math.hypot(*d)))
    e = np.array(errs)
    rms_angle, rms_tip = float(np.sqrt(np.mean(e[:, 0] ** 2))), float(np.sqrt(np.mean(e[:, 1] ** 2)))
    print(f"{session}: vs ground truth over {len(e)} frames: tip angle RMS {math.degrees(rms_angle):.3f} deg, "
          f"B - A RMS {rms_tip * 1e6:.2f} um")
    assert len(e) >= 5
    assert rms_angle <= math.radians(0.3) and rms_tip <= 10e-6
    assert report_timing(err, f"{session} vision") <= PLAYBACK_P99_LOGIC_S


def test_force_replay_matches_golden_and_ground_truth(tmp_path):
    session = "mode2_contact"
    r = Replay(tmp_path, session, "ctr_force", "force_node", "ctr_force",     # (the prior and the through-hole
               ["/guidewire/observation", "/measured_js/throttled", "/controller/state"])  # fit follow the mode)
    got, err = collect_replay(r, TipForce, "force/estimate", ["/guidewire/observation"])
    truth, pairs, golden = golden_pairs(session, "/force/estimate", got)
    print(f"\n{session}: {len(got)} force estimates, {len(pairs)} matched to golden, "
          f"{sum(g.valid for _, g in pairs)} valid")
    assert len(pairs) >= 0.9 * len(golden)
    assert sum(g.valid for _, g in pairs) >= 2
    flips = []
    for m, g in pairs:
        if m.valid != g.valid:
            # the node's contact test (normal force beyond 3 std of zero) may decide either way on the same data
            # only near its threshold: a flip is allowed where the valid one of the two lies within 4 std
            v = g if g.valid else m
            cov = np.asarray(v.covariance).reshape(2, 2)
            f = np.array([v.force.x, v.force.y])
            z = float(np.sqrt(f @ np.linalg.solve(cov, f))) if np.all(np.isfinite(cov)) else math.inf
            flips.append(z)
            assert z < 4.0, f"valid {g.valid} (golden) vs {m.valid} (replayed) at {z:.1f} std from zero"
            continue
        if g.valid:
            assert m.force.x == pytest.approx(g.force.x, rel=0.02, abs=0.05e-3)
            assert m.force.y == pytest.approx(g.force.y, rel=0.02, abs=0.05e-3)
            assert m.magnitude == pytest.approx(g.magnitude, rel=0.02, abs=0.05e-3)
    print(f"{session}: validity flips between golden and replay: {len(flips)} (at {[round(z, 2) for z in flips]} "
          f"std from zero)")
    # against the truth: the force component normal to the wire at its tip (issue 6 end to end: 10 % above 0.5 mN)
    rel = []
    observed = {stamp_ns(o.header): o for _, o in recorded(session, "/guidewire/observation")}
    for m in got:
        gt = truth.get(stamp_ns(m.header))
        obs = observed.get(stamp_ns(m.header))
        if gt is None or obs is None or not m.valid:
            continue
        nrm = np.array([-math.sin(obs.tip_angle), math.cos(obs.tip_angle)])
        f_true = float(np.dot([gt.tip_force.x, gt.tip_force.y], nrm))
        if abs(f_true) > 0.5e-3:
            rel.append(abs(float(np.dot([m.force.x, m.force.y], nrm)) - f_true) / abs(f_true))
    print(f"{session}: normal component vs ground truth: {len(rel)} estimates above 0.5 mN, relative errors "
          f"{[round(x, 3) for x in rel]}")
    assert rel and max(rel) <= 0.15
    assert report_timing(err, f"{session} force") <= PLAYBACK_P99_LOGIC_S


@pytest.mark.parametrize("session", SESSIONS)
def test_controller_replay_matches_golden(session, tmp_path):
    r = Replay(tmp_path, session, "ctr_control", "controller_node", "ctr_controller",
               ["/measured_js", "/guidewire/observation", "/force/estimate", "/kinematics/jacobian",
                "/operator/command"])
    states: list = []
    # the two 1 kHz streams of this process (servo_jv in, /clock from the player) are taken by polling, not by
    # executor callbacks: those compete with the player's thread for the GIL (measured: playback timing error
    # p99 2-23 ms with callbacks)
    servo_sub = PolledSubscription(r.ros.node, JointState, "servo_jv", QoSProfile(
        depth=50_000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE))
    clock_sub = PolledSubscription(r.ros.node, Clock, "/clock", QoSProfile(depth=10))
    r.ros.node.create_subscription(ControllerState, "controller/state", states.append, LATCHED_QOS)
    golden_states = recorded(session, "/controller/state")
    # the operator's mode requests, at the bag times where the recorded controller changed mode
    changes, prev = [], None
    for t, m in golden_states:
        if m.mode != prev:
            changes.append((t, m.mode))
            prev = m.mode
    directions = [s["vessel_direction"] for s in meta(session)["steps"] if "mode" in s]

    seen_obs: list = []
    r.ros.node.create_subscription(GuideWireObservation, "guidewire/observation", seen_obs.append, DEFAULT_QOS)

    # the requests follow the PLAYED clock (the player's /clock), not the wall clock: play() first loads the bag
    bag_now = [0]

    def bag_time_ns() -> int:
        for c in clock_sub.take_all(limit=10_000):
            bag_now[0] = c.clock.sec * 1_000_000_000 + c.clock.nanosec
        return bag_now[0]

    def operator():
        for (t, mode), x_t in zip(changes, directions[-len(changes):]):
            r.ros.wait_until(lambda: bag_time_ns() >= t - 150_000_000, 30.0, f"bag time {t} ns")
            if mode != 0:  # as the recorder did: just after an observation (ORIENT/ADVANCE need one < 0.3 s old)
                n = len(seen_obs)
                r.ros.wait_until(lambda: len(seen_obs) > n, 2.0, "a replayed observation")
            res = operator_tools.set_mode(r.ros, mode, x_t or (0.0, 0.0, 0.0))
            print(f"replayed set_mode {mode}: {res.accepted} {res.message}")

    try:
        err = r.play(["/measured_js", "/operator/command"], during=operator)
        servo = [(stamp_ns(m.header), list(m.velocity)) for m in servo_sub.take_all(limit=10**6)]
    finally:
        servo_sub.close()
        clock_sub.close()
        r.close()
    got_modes = [s.mode for s in states]
    print(f"\n{session}: golden modes {[m for _, m in changes]}, replayed modes seen {sorted(set(got_modes))}")
    assert ControllerState.MODE_FAULT not in got_modes, [s.fault for s in states if s.mode == 3][:2]
    assert [m for _, m in changes][-1] in got_modes
    # servo_jv against the golden one, in 100 ms windows of the stamps (the loop is paced by the wall clock, so
    # tick-by-tick equality is not expected; each window's mean joint velocity is)
    gold = [(stamp_ns(m.header), list(m.velocity)) for _, m in recorded(session, "/servo_jv")]
    g_t = np.array([t for t, _ in gold]) * 1e-9
    g_v = np.array([v for _, v in gold])
    r_t = np.array([t for t, _ in servo]) * 1e-9
    r_v = np.array([v for _, v in servo])
    scale = np.maximum(np.abs(g_v).max(axis=0), 1e-6)
    edges = np.arange(g_t[0] + 0.2, g_t[-1] - 0.2, 0.1)
    # windows in which either controller held for a stale input are left out (the replay's observations arrive at
    # the RECORDER's receive time, later than the live controller got them (by the recorder's own latency), so the
    # 0.3 s observation-age hold of ADVANCE does not fall on the same ticks).
    # Likewise windows in which either controller's state gives any reason (a hold, a backlash take-up, a
    # saturation: stateful supervision whose onset follows tick timing) or the two are not in the same mode: the
    # comparison is of the control law itself.
    g_states = [(t * 1e-9, m) for t, m in golden_states]
    r_states = [(stamp_ns(m.header) * 1e-9, m) for m in states]

    def in_window(states_with_t, a, b):
        return [m for t, m in states_with_t if a - 0.05 <= t <= b + 0.05]

    def reasons(sts):
        return collections.Counter(why.split(":")[0] for _, m in sts for why in m.fault.split("; ") if why
                                   ).most_common(4)
    print(f"  reasons in controller/state, golden: {reasons(g_states)}; replayed: {reasons(r_states)}")
    skipped, windows = 0, []   # windows: (start [s], joint-wise |mean difference| / peak, golden mean, replayed mean)
    for a, b in zip(edges[:-1], edges[1:]):
        gi, ri = (g_t >= a) & (g_t < b), (r_t >= a) & (r_t < b)
        if gi.sum() < 20 or ri.sum() < 20:
            continue
        gw, rw = in_window(g_states, a, b), in_window(r_states, a, b)
        mg, mr = {m.mode for m in gw}, {m.mode for m in rw}
        if any(m.fault for m in gw + rw) or len(mg) != 1 or mg != mr:
            skipped += 1
            continue
        g_mean, r_mean = g_v[gi].mean(axis=0), r_v[ri].mean(axis=0)
        windows.append((a, np.abs(g_mean - r_mean) / scale, g_mean, r_mean))
    diffs = [float(d.max()) for _, d, _, _ in windows]
    compared = len(windows)
    worst = max(diffs, default=0.0)
    print(f"{session}: servo_jv {len(servo)} replayed vs {len(gold)} golden; {compared} windows of 100 ms compared "
          f"({skipped} with a hold, a take-up or a mode change left out), worst "
          f"window-mean difference {worst * 100:.1f} % of each joint's peak")
    if worst > 0:
        a, d, g_mean, r_mean = windows[int(np.argmax(diffs))]
        print(f"  worst window at {a - g_t[0]:.2f} s, joint {int(d.argmax())}: golden {np.round(g_mean * 1e6, 1)} "
              f"um/s, replayed {np.round(r_mean * 1e6, 1)} um/s; peaks {np.round(scale * 1e6, 1)} um/s")
    med, p90 = float(np.median(diffs)), float(np.percentile(diffs, 90))
    print(f"  window differences: median {med * 100:.1f} %, p90 {p90 * 100:.1f} % of each joint's peak")
    # the same control law on the same inputs (measured: median 0.9 %, p90 1.3 % in mode I; 0.0 / 0.8 % in the
    # mode II session, whose comparable windows are mostly its IDLE jog: its ADVANCE part holds on stale
    # observations or takes up backlash most of the time)
    assert compared >= 0.25 * len(edges) and compared >= 5
    assert med <= 0.05 and p90 <= 0.15
    assert report_timing(err, f"{session} controller") <= PLAYBACK_P99_LOGIC_S
