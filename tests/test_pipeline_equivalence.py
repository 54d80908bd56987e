"""Issue 20, acceptance 4: the nodes and the closed-loop harness run the same pipelines from the same configuration.

One recorded input stream (tests/fixtures/<session>, recorded from the simulated suite) goes to a node and to the
harness's pipeline, and the two must give the same outputs, float for float:

- the node: in-process, built as the suite builds it (its ROS parameters from the installed suite.yaml under the
  suite's node name, parsed by rcl), on simulated time that the test sets to each input's stamp, fed the recorded
  measured_js/throttled, controller/state and one input at a time, each output awaited before the next input;
- the harness: the pipeline objects of ctr_sim.closed_loop.procedure_loop() (ClosedLoop as run_procedure builds it,
  its parameters merged from the yaml files by closed_loop itself), fed the same input, the same joints at its
  stamp and the same mode, through closed_loop's own adapters (seen_wire, vision_output).

The two paths share the pipeline code but not the way its configuration is found: a parameter the node reads
differently from the harness (a default, a file, a unit) gives different floats here.  The pipelines keep state from
frame to frame (warm starts, the tracked hole), so both see every input in the same order.

The controller core: the node runs with ``manual`` (no tick thread, no slow-side timer), so the test steps it: at
each recorded measured_js it sets the node's clock half a period past the sample, delivers what the recorder had
received by then (operator/command, force/estimate through the compiled taker; guidewire/observation and
kinematics/jacobian through the node's Python callbacks), the mode requests of the fixture's script, the sample
itself, then the slow side (``slow_tick``) where the harness's ControllerCore ran it, then one ``rt.tick_once()``;
the harness's ControllerCore (as closed_loop builds it) steps on the same inputs converted as closed_loop hands
them over (ControllerInputs).  The joint velocities of every tick must agree.  The CoreParams are also compared
field by field.
"""
from __future__ import annotations

import dataclasses
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest

for _name in ("ctr_sim", "ctr_vision", "ctr_control", "ctr_force", "ctr_kinematics"):
    if getattr(sys.modules.get(_name), "__file__", None) is None:  # importlib-mode placeholders
        sys.modules.pop(_name, None)

from ctr_msgs.msg import ControllerState, CtrJacobian, GuideWireObservation, TipForce  # noqa: E402
from ctr_msgs.msg import OperatorCommand as OperatorCommandMsg  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image, JointState  # noqa: E402

from ctr_common import bag  # noqa: E402
from ctr_common.inputs import JointHistory  # noqa: E402
from ctr_common.contract import JOINT_NAMES  # noqa: E402
from ctr_common.node_util import DEFAULT_QOS, IMAGE_QOS, LATCHED_QOS, SERVO_QOS  # noqa: E402
from ctr_common.validate import stamp_seconds  # noqa: E402
from ctr_sim.bringup import default_params_file  # noqa: E402
from ctr_sim.closed_loop import procedure_loop, seen_wire, vision_output  # noqa: E402

FIXTURES = Path(__file__).resolve().parent / "fixtures"
SESSIONS = ("mode1_orient", "mode2_contact")
TYPES = {"/measured_js/throttled": JointState, "/controller/state": ControllerState,
         "/guidewire/observation": GuideWireObservation, "/microscope/image_raw": Image}
CLOCK_AHEAD_S = 0.03   # [s] the node's clock this far past the input's stamp (recorded arrival: 5-16 ms later)
JOINT_WINDOW_S = 0.4   # [s] joints published from this far before the clock (younger than the nodes' 0.5 s age limit)
REL = 1e-12            # same code on the same floats: identical results expected; this bound only allows rounding


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def stamp_s(header) -> float:
    """The stamp [s] as the nodes read it (the same float)."""
    return stamp_seconds(header.stamp.sec, header.stamp.nanosec)


def recorded(session: str, topics) -> list[tuple[str, object]]:
    """(topic, rclpy message) of the chosen topics of a fixture, in recorded order."""
    return [(topic, deserialize_message(raw, TYPES[topic]))
            for topic, _, _, raw in bag.read_messages(FIXTURES / session, set(topics))]


def suite_node(ros, node_class, name: str, *parameters: str):
    """An in-process node as the suite starts it (node name ``name``, the installed suite.yaml as its params file),
    on simulated time; ``parameters``: more "name:=value" that change nothing the node computes."""
    args = ["--ros-args", "-r", f"__node:={name}", "--params-file", str(default_params_file()),
            "-p", "use_sim_time:=true", "-p", "worker_realtime_priority:=0"]
    for p in parameters:
        args += ["-p", p]
    return ros.add_node(node_class(context=ros.context, cli_args=args))


class Feed:
    """Plays a fixture's joints and controller states to an in-process node up to each input's stamp, and keeps the
    same joints in a history of its own (the harness's side) and the mode the node was given."""

    def __init__(self, ros, node, session: str, joint_names):
        self.ros, self.node = ros, node
        self.joints = [m for _, m in recorded(session, ("/measured_js/throttled",))]
        self.history = JointHistory(joint_names)
        self._next_joint = 0
        self.mode = None
        self._clock = ros.publisher(Clock, "/clock")
        self._js = ros.publisher(JointState, node.get_parameter("joints_topic").value, QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self._state = ros.publisher(ControllerState, "controller/state", LATCHED_QOS)
        for pub in (self._clock, self._js) + ((self._state,) if hasattr(node, "mode_watch") else ()):
            ros.wait_for_subscribers(pub)

    def set_clock(self, t_ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
        self._clock.publish(msg)
        self.ros.wait_until(lambda: self.node.get_clock().now().nanoseconds == t_ns, 5.0, "the node's clock")

    def up_to(self, stamp: int, state) -> None:
        """The node's clock CLOCK_AHEAD_S past ``stamp`` [ns], every recorded joint state up to that clock (the last
        JOINT_WINDOW_S of them) received, and ``state`` (a recorded ControllerState or None) received."""
        clock = stamp + int(CLOCK_AHEAD_S * 1e9)
        self.set_clock(clock)
        last = None
        while self._next_joint < len(self.joints) and stamp_ns(self.joints[self._next_joint].header) <= clock:
            m = self.joints[self._next_joint]
            self._next_joint += 1
            if stamp_ns(m.header) >= clock - int(JOINT_WINDOW_S * 1e9):
                self._js.publish(m)
                self.history.add(stamp_s(m.header), dict(zip(m.name, m.position)))
                last = stamp_s(m.header)
        if last is not None:
            self.ros.wait_until(lambda: self.node.joint_feed.update() >= 0 and self.node.joints.latest()[0] == last,
                                5.0, "the joint states at the node")
        if state is not None:
            counter = self.node.diag.counter("controller/state")
            n = counter.accepted
            self._state.publish(state)
            self.ros.wait_until(lambda: counter.accepted > n, 5.0, "controller/state at the node")
            self.mode = int(state.mode)
        if hasattr(self.node, "mode_watch"):    # (the Jacobian node does not read the mode)
            assert self.node.mode_watch.mode() == self.mode


def inputs_with_states(session: str, topic: str):
    """[(input message, the controller/state recorded last before it)] of one input topic, in recorded order."""
    msgs = recorded(session, (topic, "/controller/state"))
    out, state = [], None
    for t, m in msgs:
        if t == "/controller/state":
            state = m
        else:
            out.append((m, state))
    return out


def close(a, b, what: str, worst: list) -> None:
    """a == b to REL (relative to the larger magnitude); the worst relative difference is kept in ``worst``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, f"{what}: shapes {a.shape} vs {b.shape}"
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-300)
    both_nan = np.isnan(a) & np.isnan(b)
    rel = np.where(both_nan, 0.0, np.abs(a - b) / scale)
    worst.append(float(rel.max(initial=0.0)))
    assert np.all(rel <= REL), f"{what}: node {a.tolist()} vs harness {b.tolist()}"


@pytest.mark.parametrize("session", SESSIONS)
def test_force_node_and_harness_pipeline_give_the_same_estimates(ros, session):
    """Each recorded observation, with the recorded wire length at its stamp and the recorded mode: the force node's
    force/estimate and the harness's ForcePipeline.estimate agree in validity, reason, force, covariance,
    magnitude, vertical, direction and residual."""
    from ctr_force.force_node import ForceNode

    node = suite_node(ros, ForceNode, "ctr_force")
    feed = Feed(ros, node, session, ("guide_wire", "angle_tube"))
    harness = procedure_loop().force
    diff = {f.name: (getattr(node.config, f.name), getattr(harness.cfg, f.name))
            for f in dataclasses.fields(node.config) if getattr(node.config, f.name) != getattr(harness.cfg, f.name)}
    assert not diff, f"ForceConfig node vs harness: {diff}"
    got = ros.collect(TipForce, "force/estimate")
    pub = ros.publisher(GuideWireObservation, "guidewire/observation")
    ros.wait_for_subscribers(pub)
    worst, reasons = [], {}
    observations = inputs_with_states(session, "/guidewire/observation")
    for k, (obs, state) in enumerate(observations):
        stamp = stamp_ns(obs.header)
        feed.up_to(stamp, state)
        pub.publish(obs)
        ros.wait_until(lambda: len(got) == k + 1, 10.0, f"force/estimate of observation {k}")
        mine = got[k]
        assert stamp_ns(mine.header) == stamp
        if not obs.valid:   # the harness does not estimate an invalid observation (ClosedLoop._frame)
            assert not mine.valid and mine.reason == "observation invalid"
            continue
        joints = feed.history.at(stamp_s(obs.header), node.max_js_gap)
        length = joints["guide_wire"]
        ob = dict(exit=np.array([obs.exit.x, obs.exit.y]), tip=np.array([obs.tip.x, obs.tip.y]),
                  exit_angle=obs.exit_angle, tip_angle=obs.tip_angle,
                  centerline=np.column_stack([obs.centerline_x, obs.centerline_y]),
                  hole=np.array([obs.hole.x, obs.hole.y]) if obs.hole_valid else None,
                  inserted_length=obs.inserted_length if obs.hole_valid else None)
        out = harness.estimate(seen_wire(ob, stamp_s(obs.header)), length, feed.mode, joints["angle_tube"])
        what = f"{session} observation {k} (mode {feed.mode})"
        assert (mine.valid, mine.reason) == (out.valid, out.reason), what
        close([mine.force.x, mine.force.y], out.force, f"{what} force", worst)
        close(np.reshape(mine.covariance, (2, 2)), out.covariance, f"{what} covariance", worst)
        close([mine.magnitude, mine.vertical, mine.direction, mine.residual],
              [out.magnitude, out.vertical, out.direction, out.residual], f"{what} magnitude etc.", worst)
        outcome = re.sub(r"-?\d[\d.]*", "#", out.reason.split(":")[0])   # the verdict, without its numbers
        reasons[outcome] = reasons.get(outcome, 0) + 1
    modes = sorted({int(s.mode) for _, s in observations if s is not None})
    print(f"\n{session}: {len(observations)} observations (modes {modes}), {sum(m.valid for m in got)} valid "
          f"estimates; worst relative difference node vs harness {max(worst):.3g}; outcomes {reasons}")
    assert node.worker.skipped == 0 and len(got) == len(observations)


@pytest.mark.parametrize("session", SESSIONS)
def test_vision_node_and_harness_pipeline_give_the_same_observations(ros, session):
    """Each recorded microscope image, with the stage encoders at its stamp and the recorded mode: the vision node's
    guidewire/observation and the harness's VisionPipeline.process (as closed_loop.vision_output reads it) agree in
    validity, confidence, A, B, both angles, the centreline, the hole and the inserted length."""
    from ctr_vision.vision_node import VisionNode

    node = suite_node(ros, VisionNode, "ctr_vision", "overlay_every:=0")
    feed = Feed(ros, node, session, ("stage_x", "stage_y"))
    cl = procedure_loop()
    got = ros.collect(GuideWireObservation, "guidewire/observation")
    pub = ros.publisher(Image, "microscope/image_raw", IMAGE_QOS)
    ros.wait_for_subscribers(pub)
    worst, holes = [], 0
    images = inputs_with_states(session, "/microscope/image_raw")
    for k, (img, state) in enumerate(images):
        stamp = stamp_ns(img.header)
        feed.up_to(stamp, state)
        pub.publish(img)   # (best effort, as the camera's: on the loopback in one process nothing is lost)
        ros.wait_until(lambda: len(got) == k + 1, 10.0, f"guidewire/observation of image {k}")
        mine = got[k]
        assert stamp_ns(mine.header) == stamp
        stage = feed.history.at(stamp_s(img.header), node.max_js_gap)
        pixels = np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.width)
        res = cl.vision.process(pixels, np.array([stage["stage_x"], stage["stage_y"]]), feed.mode)
        out = vision_output(res)
        what = f"{session} image {k} (mode {feed.mode})"
        assert mine.valid == out["valid"], f"{what}: node valid {mine.valid}, harness {out}"
        if not out["valid"]:
            continue
        close([mine.exit.x, mine.exit.y, mine.tip.x, mine.tip.y], [*out["exit"], *out["tip"]], f"{what} A, B", worst)
        close([mine.exit_angle, mine.tip_angle], [out["exit_angle"], out["tip_angle"]], f"{what} angles", worst)
        close(np.column_stack([mine.centerline_x, mine.centerline_y]), out["centerline"], f"{what} centreline",
              worst)
        assert mine.hole_valid == (out["hole"] is not None), what
        if mine.hole_valid:
            holes += 1
            close([mine.hole.x, mine.hole.y, mine.inserted_length], [*out["hole"], out["inserted_length"]],
                  f"{what} hole", worst)
        # (float32 in the message; the harness passes no confidence on, closed_loop.seen_wire)
        close(mine.confidence, np.float32(res.confidence), f"{what} confidence", worst)
    modes = sorted({int(s.mode) for _, s in images if s is not None})
    print(f"\n{session}: {len(images)} images (modes {modes}), {sum(m.valid for m in got)} valid observations, "
          f"{holes} with a hole; worst relative difference node vs harness {max(worst):.3g}")
    assert node.worker.skipped == 0 and len(got) == len(images) and sum(m.valid for m in got) >= len(images) - 2


@pytest.mark.parametrize("session", SESSIONS)
def test_jacobian_node_and_harness_step_give_the_same_jacobians(ros, session):
    """Each recorded observation with the recorded joints at its stamp: the Jacobian node's kinematics/jacobian and
    the harness's JacobianStep (closed_loop's, on the observation as closed_loop.seen_wire reads it) agree."""
    from ctr_kinematics.jacobian_node import JacobianNode

    node = suite_node(ros, JacobianNode, "ctr_kinematics")
    feed = Feed(ros, node, session, JOINT_NAMES)
    step = procedure_loop().jacobian_step
    assert (step.assumption, step.max_force_age) == (node.assumption, node.max_force_age)
    got = ros.collect(CtrJacobian, "kinematics/jacobian")
    pub = ros.publisher(GuideWireObservation, "guidewire/observation")
    ros.wait_for_subscribers(pub)
    worst, n_valid = [], 0
    for obs, _ in inputs_with_states(session, "/guidewire/observation"):
        stamp = stamp_ns(obs.header)
        feed.up_to(stamp, None)
        counter = node.diag.counter("guidewire/observation")
        n = counter.accepted + counter.dropped
        pub.publish(obs)
        ros.wait_until(lambda: counter.accepted + counter.dropped > n, 10.0, "the observation at the node")
        if not obs.valid:
            continue
        n_valid += 1
        ros.wait_until(lambda: len(got) == n_valid, 10.0, f"kinematics/jacobian {n_valid}")
        mine = got[-1]
        assert stamp_ns(mine.header) == stamp and list(mine.joint_names) == list(JOINT_NAMES)
        q = feed.history.at(stamp_s(obs.header), node.max_js_gap)
        ob = dict(exit=np.array([obs.exit.x, obs.exit.y]), tip=np.array([obs.tip.x, obs.tip.y]),
                  exit_angle=obs.exit_angle, tip_angle=obs.tip_angle,
                  centerline=np.column_stack([obs.centerline_x, obs.centerline_y]), hole=None, inserted_length=None)
        J, _ = step.jacobian(seen_wire(ob, stamp_s(obs.header)), q)
        close(np.reshape(mine.data, (3, 6)), J, f"{session} observation at {stamp}", worst)
    print(f"\n{session}: {n_valid} Jacobians; worst relative difference node vs harness {max(worst):.3g}")
    assert n_valid >= 10


def test_controller_node_and_harness_build_the_core_from_the_same_parameters(ros):
    """The CoreParams of the controller node as the suite starts it (controller.yaml under its ROS parameters from
    suite.yaml, parsed by rcl) and of the harness's core (closed_loop's controller.yaml, the node's parameters it
    reads from suite.yaml, and its own options at their defaults), field by field: the compiled tick is built from
    them (CoreParams.compiled), so equal parameters and equal inputs give equal ticks.  The realtime_* and
    record_tap parameters (scheduling and recording, nothing the tick computes) are turned off in this process."""
    from ctr_control.controller_node import ControllerNode

    node = suite_node(ros, ControllerNode, "ctr_controller", "realtime_priority:=0", "realtime_executor:=false",
                      "realtime_cpu:=-1", "record_tap:=false")
    harness = procedure_loop().core.p
    a, b = dataclasses.asdict(node.params), dataclasses.asdict(harness)
    diff = {k: (a[k], b[k]) for k in a if not _same(a[k], b[k])}
    assert not diff, f"CoreParams node vs harness: {diff}"
    sup = a["supervisor"]
    print(f"\nCoreParams: {len(a)} fields equal, e.g. supervisor.command_timeout {sup['command_timeout']} s, "
          f"joint_state_timeout {sup['joint_state_timeout']} s, observation_moves_with_stage "
          f"{a['observation_moves_with_stage']}")


def _same(x, y) -> bool:
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    if x is None or y is None:
        return x is y
    if isinstance(x, (str, bool)):
        return x == y
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    return xa.shape == ya.shape and bool(np.all((xa == ya) | (np.isnan(xa) & np.isnan(ya))))


TICK_AFTER_SAMPLE_NS = 500_000   # the tick runs this long after the measured_js sample's stamp [ns]


def _wait(predicate, what: str, timeout: float = 5.0) -> None:
    """A tight poll (the controller replay waits thousands of times; RosTestContext.wait_until sleeps 5 ms)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.0002)


def _script_modes(session: str) -> list[tuple[float, int, object]]:
    """(time [s], mode, vessel direction or None) of the fixture's mode requests, in order."""
    import json

    steps = json.loads((FIXTURES / f"{session}.json").read_text())["steps"]
    return [(float(st["t"]), int(st["mode"]), st.get("vessel_direction")) for st in steps if "mode" in st]


def _harness_input(topic: str, m):
    """A recorded input as closed_loop hands it to ControllerCore (the types of ctr_control.core)."""
    from ctr_control.core import ForceInput, JacobianInput, ObservationInput
    from ctr_control.teleop import OperatorCommand

    t = stamp_s(m.header)
    if topic == "/operator/command":
        return OperatorCommand(bool(m.enabled), float(m.angle_rate), float(m.feed_rate), float(m.stent_rate),
                               np.array(m.stage_velocity, dtype=float), t)
    if topic == "/force/estimate":
        return ForceInput(np.array([m.force.x, m.force.y, m.force.z]), np.reshape(np.array(m.covariance), (2, 2)), t,
                          bool(m.valid))
    if topic == "/guidewire/observation":
        return ObservationInput(np.array([m.tip.x, m.tip.y, m.tip.z]), float(m.tip_angle), t, bool(m.valid),
                                np.array([m.exit.x, m.exit.y, m.exit.z]), float(m.exit_angle))
    cols = {n: i for i, n in enumerate(m.joint_names)}
    J = np.reshape(np.array(m.data, dtype=float), (m.rows, m.cols))[:, [cols[n] for n in JOINT_NAMES]]
    return JacobianInput(J, np.zeros(6), np.zeros(3), 0.0, np.zeros(6), t)


@pytest.mark.parametrize("session", SESSIONS)
def test_controller_node_and_harness_core_give_the_same_ticks(ros, session):
    """Every recorded measured_js sample is one tick of the node's compiled tick (manual) and of the harness's
    ControllerCore, on the same inputs delivered at their recorded arrival (module docstring): the joint velocities
    agree to REL in every tick, and so do the modes."""
    from ctr_control.controller_node import ControllerNode
    from ctr_control.core import ControllerInputs

    node = suite_node(ros, lambda **kw: ControllerNode(manual=True, **kw), "ctr_controller", "realtime_priority:=0",
                      "realtime_executor:=false", "realtime_cpu:=-1", "record_tap:=false")
    core = procedure_loop().core
    pubs = {t: ros.publisher(typ, t.lstrip("/"), qos) for t, typ, qos in (
        ("/measured_js", JointState, SERVO_QOS), ("/operator/command", OperatorCommandMsg, DEFAULT_QOS),
        ("/force/estimate", TipForce, DEFAULT_QOS), ("/guidewire/observation", GuideWireObservation, DEFAULT_QOS),
        ("/kinematics/jacobian", CtrJacobian, DEFAULT_QOS))}
    for pub in pubs.values():
        ros.wait_for_subscribers(pub)
    types = {"/measured_js": JointState, "/operator/command": OperatorCommandMsg, "/force/estimate": TipForce,
             "/guidewire/observation": GuideWireObservation, "/kinematics/jacobian": CtrJacobian}
    msgs = [(topic, t_ns, deserialize_message(raw, types[topic]))
            for topic, _, t_ns, raw in bag.read_messages(FIXTURES / session, set(types))]
    samples = [m for topic, _, m in msgs if topic == "/measured_js"]
    arrivals = [(t_ns, topic, m) for topic, t_ns, m in msgs if topic != "/measured_js"]
    modes = _script_modes(session)
    taker = {"/measured_js": "measured_js", "/operator/command": "operator/command",
             "/force/estimate": "force/estimate"}
    python_side = {"/guidewire/observation": "guidewire/observation", "/kinematics/jacobian": "kinematics/jacobian"}

    def handled(topic) -> int:   # inputs the node has taken in (accepted or dropped) on a topic
        if topic in taker:
            drops, accepted = node.rt.drop_counts()
            name = taker[topic]
            return accepted.get(name, 0) + sum(n for n, _ in drops.get(name, {}).values())
        c = node.diag.counter(python_side[topic])
        return c.accepted + c.dropped

    def deliver(topic, m) -> None:
        n = handled(topic)
        pubs[topic].publish(m)
        _wait(lambda: handled(topic) > n, f"{topic} at the node")

    latest, delivered = {}, {}
    worst, slow_steps, mode_requests, moving = [], 0, 0, 0
    for k, js in enumerate(samples):
        t_ns = stamp_ns(js.header) + TICK_AFTER_SAMPLE_NS
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(t_ns, 1_000_000_000)
        node._time_source.clock_callback(clock)
        t = node.get_clock().now().nanoseconds * 1e-9
        assert node.get_clock().now().nanoseconds == t_ns
        while arrivals and arrivals[0][0] <= t_ns:
            _, topic, m = arrivals.pop(0)
            deliver(topic, m)
            latest[topic] = _harness_input(topic, m)
            delivered[topic] = delivered.get(topic, 0) + 1
        while modes and modes[0][0] <= t:
            _, mode, direction = modes.pop(0)
            node.rt.set_mode(mode, direction, 0.0)     # answered by the next tick (as the service's request is)
            core.set_mode(mode, None if direction is None else np.asarray(direction, float))
            mode_requests += 1
        deliver("/measured_js", js)
        pos = dict(zip(js.name, js.position))
        vel, eff = dict(zip(js.name, js.velocity)), dict(zip(js.name, js.effort))
        inputs = ControllerInputs(
            joints=np.array([pos[n] for n in JOINT_NAMES]), joints_stamp=stamp_s(js.header),
            joint_velocity=np.array([vel[n] for n in JOINT_NAMES]) if vel else None,
            joint_effort=np.array([eff[n] for n in JOINT_NAMES]) if eff else None,
            observation=latest.get("/guidewire/observation"), force=latest.get("/force/estimate"),
            command=latest.get("/operator/command"), jacobian=latest.get("/kinematics/jacobian"))
        qdot_h, state = core.step(t, inputs)
        if core.last_slow == t:
            node.slow_tick()
            slow_steps += 1
        qdot_n = node.rt.tick_once()
        close(qdot_n, qdot_h, f"{session} tick {k} (t {t:.4f} s)", worst)
        assert node.snapshot()["mode"] == int(state.mode), f"{session} tick {k}: modes"
        moving += bool(np.any(np.asarray(qdot_h) != 0.0))
    print(f"\n{session}: {len(samples)} ticks ({moving} with motion), {mode_requests} mode requests, {slow_steps} "
          f"slow-side steps, final mode {int(state.mode)}, inputs {delivered}; worst relative difference node vs "
          f"harness {max(worst):.3g}")
    assert moving > len(samples) // 4 and core.model_errors == 0 and len(delivered) == 4
