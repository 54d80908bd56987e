"""rclpy plumbing shared by every ctr-stent node: the QoS of docs/architecture.md, diagnostics at 1 Hz, counted drops,
main()."""
from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable

import rclpy
import rclpy.task
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

from rcl_interfaces.msg import ParameterDescriptor

from ctr_common import dds
from ctr_common.deadline import SchedFifo
from ctr_common.inputs import wire_through_hole
from ctr_common.validate import DropCounter, InputError

# docs/architecture.md "Topics": images best effort keep last 2; servo_jv and measured_js reliable keep last 1;
# estop and controller/state transient local; everything else reliable, keep last 10.
IMAGE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
SERVO_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEFAULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


def qos_of_publishers(node: Node, topic: str, depth: int = 100, best_effort: bool = False) -> QoSProfile:
    """A reader QoS that matches what the publishers of ``topic`` offer (the recorder's and `topic echo`'s): best
    effort if any is (or if ``best_effort``: a best-effort reader matches a reliable writer too), transient
    local if all are (a latched topic's last message arrives); KEEP_LAST ``depth``."""
    infos = node.get_publishers_info_by_topic(topic)
    best_effort = best_effort or any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def now_seconds(node: Node) -> float:
    """The node's clock (ROS time) in seconds."""
    return node.get_clock().now().nanoseconds * 1e-9


class Diagnostics:
    """Publishes one DiagnosticStatus for a node on `diagnostics` at 1 Hz, with its drop counters.

    `status_fn()` may return (level, message, {key: value}) with level one of DiagnosticStatus.OK/WARN/ERROR
    (bytes) to add node-specific health; the worst of it and the
    counters' state (WARN when anything was dropped in the last period) is reported.
    """

    def __init__(self, node: Node, name: str | None = None,
                 status_fn: Callable[[], tuple[int, str, dict]] | None = None, period_s: float = 1.0):
        self.node = node
        self.name = name or node.get_fully_qualified_name()
        self.counters: dict[str, DropCounter] = {}
        self.status_fn = status_fn
        self._last_dropped = 0
        self._pub = node.create_publisher(DiagnosticArray, "diagnostics", DEFAULT_QOS)
        self._timer = node.create_timer(period_s, self.publish)

    def counter(self, topic: str) -> DropCounter:
        """The drop counter of one input topic (created on first use)."""
        return self.counters.setdefault(topic, DropCounter())

    def drop(self, topic: str, err: InputError | str, detail: str = "") -> None:
        """Count a dropped message on `topic` and log one throttled warning line per cause."""
        cause, text = (err.cause, str(err)) if isinstance(err, InputError) else (str(err), f"{err}: {detail}")
        if self.counter(topic).drop(cause):
            self.node.get_logger().warning(f"dropped message on '{topic}': {text} "
                                           f"(counted in diagnostics; logged at most every 5 s per cause)")

    def publish(self) -> None:
        level, message, extra = DiagnosticStatus.OK, "ok", {}
        if self.status_fn is not None:
            try:
                level, message, extra = self.status_fn()
            except Exception as exc:  # noqa: BLE001 - a node's health report must never take the node down
                level, message = DiagnosticStatus.ERROR, f"status failed: {type(exc).__name__}: {exc}"
        dropped = sum(c.dropped for c in list(self.counters.values()))   # a snapshot (see below)
        if dropped > self._last_dropped and level == DiagnosticStatus.OK:
            level, message = DiagnosticStatus.WARN, f"{dropped - self._last_dropped} malformed inputs dropped"
        self._last_dropped = dropped
        values = {}
        # a snapshot: worker threads (vision, force) may add a counter meanwhile; iterating the dict itself while
        # Python runs in the loop body could then raise "dictionary changed size during iteration"
        for topic, c in list(self.counters.items()):
            values.update(c.as_dict(prefix=f"{topic}."))
        values.update({k: str(v) for k, v in extra.items()})
        st = DiagnosticStatus(level=level,
                              name=self.name, message=message, hardware_id=self.node.get_name(),
                              values=[KeyValue(key=k, value=v) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self._pub.publish(arr)


def default_executor():
    """rclpy's EventsExecutor (C++, event driven), or SingleThreadedExecutor with CTR_EXECUTOR=single.

    The events executor is the default because SingleThreadedExecutor rebuilds its wait set on every spin_once:
    with a 1 kHz measured_js in the whole suite on 2 cores it falls seconds behind its input. docs/environment.md
    pitfall 9: an exception inside an EventsExecutor callback does not stop spin(); run() therefore spins with
    spin_once and stops through a flag, and the nodes' callbacks catch their input errors themselves.
    """
    import os

    if os.environ.get("CTR_EXECUTOR", "events") == "single":
        return rclpy.executors.SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


def _process_age_s() -> float:
    """Wall time since this process started [s] (Linux /proc; nan elsewhere): a start-up log figure."""
    try:
        with open("/proc/self/stat", encoding="ascii") as fh:
            start_ticks = int(fh.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime", encoding="ascii") as fh:
            uptime = float(fh.read().split()[0])
        return uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def init_rclpy(args=None, context=None, **kwargs) -> str:
    """rclpy.init for every ctr-stent process (nodes, tools, tests): first the process's DDS transport
    (ctr_common.dds.configure: UDP, no shared memory, which the 1 kHz loops need), then rclpy.init(args,
    context, **kwargs).  Returns the transport's one-line description."""
    how = dds.configure()
    rclpy.init(args=args, context=context, **kwargs)
    return how


def run(node_factory: Callable[[], Node], executor_factory=None, args=None) -> int:
    """Standard main(): init rclpy, create the node, spin until SIGINT/SIGTERM, shut down cleanly. Returns 0.

    SIGTERM is turned into a clean shutdown like Ctrl-C, so stopping a node never leaves DDS state behind.  The
    handlers are installed before the node is built: a Ctrl-C while the constructor runs only sets the stop flag,
    the constructor finishes, and the node is closed and destroyed like any other.  (With rclpy's own handler the
    signal shut the context down mid-constructor; the half-built node was then left to the interpreter's
    finalisation, whose destruction of its rcl handles after the context's segfaulted.)  A second signal while
    the node is still being built raises KeyboardInterrupt, so a constructor that hangs can still be stopped.
    """
    transport = init_rclpy(args=args)
    stop = threading.Event()
    node = None

    def _term(signum, frame):
        if stop.is_set() and node is None:
            raise KeyboardInterrupt
        stop.set()

    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGINT, _term)
    try:
        node = node_factory()
        executor = (executor_factory or default_executor)()
        executor.add_node(node)
        node.get_logger().info(f"up and spinning, pid {os.getpid()}, {_process_age_s():.1f} s after the process "
                               f"started (CPU used {time.process_time():.1f} s); DDS: {transport}")
        # Spin in slices of 0.2 s: the executor runs every callback inside (in C++ for the EventsExecutor) and
        # returns to Python only to look at the stop flag. spin_once() returns after every single event, and this
        # loop and its rclpy.ok() would then cost most of a node's CPU with a 1 kHz input (a py-spy profile shows it).
        never = rclpy.task.Future()
        while not stop.is_set() and rclpy.ok():
            executor.spin_until_future_complete(never, timeout_sec=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def declare(node: Node, name: str, default, text: str):
    """Declare a parameter with a default and a description (which states its unit); returns its value."""
    return node.declare_parameter(name, default, ParameterDescriptor(description=text)).value


def declare_realtime(node: Node, default_priority: int, thread: str) -> dict:
    """Declare a 1 kHz node's ``realtime_priority``, ``realtime_executor`` and ``realtime_cpu`` parameters;
    returns dict(realtime_priority=None for 0, realtime_others=bool, realtime_cpu=int): the compiled tick's
    priority, whether its taker and publisher threads run under SCHED_FIFO too (at realtime_priority - 5), and the
    CPU its threads but the executor's are pinned to after start (ctr_common.deadline.pin_other_threads; -1 =
    none).  ``thread`` completes the priority's description (e.g. "the 1 kHz control thread; 0 = normal
    scheduling (...)")."""
    prio = declare(node, "realtime_priority", int(default_priority), f"SCHED_FIFO priority of {thread} [1-99]")
    others = declare(node, "realtime_executor", False, "also run the compiled taker and publisher threads under "
                     "SCHED_FIFO (realtime_priority - 5): their DDS calls are not preempted by the normal nodes, "
                     "at the other processes' expense (set in ctr_sim's suite.yaml) [bool]")
    cpu = declare(node, "realtime_cpu", -1, "CPU for the compiled 1 kHz threads and the DDS threads of this "
                  "process; the controller and the driver on the same CPU wake each other without an "
                  "inter-processor interrupt (set in ctr_sim's suite.yaml); -1 = wherever Linux puts them [index]")
    return dict(realtime_priority=prio or None, realtime_others=bool(others), realtime_cpu=int(cpu))


def declare_worker_priority(node: Node) -> int | None:
    """Declare a perception node's ``worker_realtime_priority``: the SCHED_FIFO priority of the thread that does
    its work per input (vision's segmentation and force's fit: LatestWorker; the camera's render: DeadlineLoop),
    0 = normal scheduling; returns the priority or None."""
    prio = declare(node, "worker_realtime_priority", 0, "SCHED_FIFO priority of the thread that does this node's "
                   "work per frame (below the 1 kHz threads; suite.yaml sets it); 0 = normal scheduling [0-99]")
    if not 0 <= int(prio) <= 99:
        raise ValueError(f"parameter worker_realtime_priority must be in 0..99, got {prio!r}")
    return int(prio) or None


def declare_record_taps(node: Node, topics) -> dict:
    """Declare a real-time node's ``record_tap`` parameter; with it true, the record taps (ctr_common.tap) of its
    compiled publisher's ``topics`` (relative names) as the compiled start() takes them: {topic: (shared-memory
    name, fully qualified topic)}; {} without."""
    from ctr_common.tap import remove_stale, tap_name

    on = declare(node, "record_tap", False, "also write every message of the 1 kHz streams into a shared-memory "
                 "ring (ctr_common.tap) that the project's recorder reads instead of subscribing (one DDS reader "
                 "fewer per stream; nothing leaves the host) [bool]")
    if not on:
        return {}
    remove_stale()   # the taps of this domain's nodes that were killed (a SIGKILLed writer cannot unlink its own)
    out = {}
    for topic in topics:
        full = node.resolve_topic_name(topic)
        out[topic] = (tap_name(full), full)
    return out


def record_joints(node, history, msg, max_age_s: float) -> bool:
    """A node's measured_js callback body: validate, add to ``history``, count in ``node.diag``; False if dropped."""
    from ctr_common.inputs import parse_joint_state

    try:
        stamp, q = parse_joint_state(msg, history.names, now_seconds(node), max_age_s)
        history.add(stamp, q)
    except InputError as err:
        node.diag.drop("measured_js", err)
        return False
    node.diag.counter("measured_js").ok()
    return True


class PolledSubscription:
    """A subscription that no executor waits on: the caller's own thread takes its messages (``take_all``).

    For the inputs of the 1 kHz loops (every input of the controller, the driver's servo_jv) and for the bag
    recorder's thread.  Taken by the executor, each message costs a callback in the executor thread, which must
    hold the GIL; when that thread is preempted while holding it the loop thread waits behind it (stalls of tens
    of milliseconds with the whole suite on 2 cores, ctr_common.deadline).  Taken at the start of the loop's tick
    instead, the executor thread stays idle, and the message is as fresh as it was in the callback.
    rcl resolves and remaps the topic like any subscription, and the graph shows it as the node's.  Built on
    rclpy's own ``_rclpy.Subscription`` (what Node.create_subscription wraps) and its ``take_message``, as the
    executors use them (rclpy 7.1.6, requirements.lock).  close() before the node is destroyed.

    raw=True gives the serialized CDR bytes instead of a message (the bag recorder's way, no deserialization).
    """

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile, raw: bool = False):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_is_valid_msg_type

        check_is_valid_msg_type(msg_type)  # also loads the type support
        self.msg_type = msg_type
        self.topic = topic
        self.raw = bool(raw)
        with node.handle:
            self._handle = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
        self._context = node.context
        self._closed = False

    def wait(self, timeout_s: float) -> bool:
        """Block the calling thread (rcl's wait: the GIL released) until a message is waiting or ``timeout_s``
        [s] has passed; True if one is.  False at once after close()."""
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        if self._closed:
            return False
        with self._context.handle, self._handle:
            ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, self._context.handle)
            ws.clear_entities()
            ws.add_subscription(self._handle)
            ws.wait(int(max(0.0, timeout_s) * 1e9))
            return bool(ws.get_ready_entities("subscription"))

    def take_all(self, limit: int = 100, stamped: bool = False, info: bool = False):
        """The messages received since the last call, oldest first (at most ``limit``; the QoS depth bounds the
        queue anyway).  stamped=True: (message, reception time [ns]) pairs, the time being rmw's
        received_timestamp (system clock, ns since the epoch); info=True: (message, rmw's message info dict:
        source_timestamp, received_timestamp [ns], publication_sequence_number) pairs.  [] after close()."""
        out = []
        if self._closed:
            return out
        with self._handle:
            while len(out) < limit:
                got = self._handle.take_message(self.msg_type, self.raw)
                if got is None:
                    break
                out.append(got if info else (got[0], got[1]["received_timestamp"]) if stamped else got[0])
        return out

    @property
    def handle(self):
        """rclpy's subscription handle (its ``pointer`` is the rcl_subscription_t a compiled tick takes from)."""
        return self._handle

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._handle.destroy_when_not_in_use()


class SubscriptionFeed:
    """``callback(msg)`` for every message of one topic, in arrival order, on a thread of its own that waits
    for and takes them itself (a PolledSubscription): no executor thread on the way.

    For the perception chain's inputs (vision's images, force's observations): the executor thread of a node
    runs at normal priority beside every other process, so a message waited there behind whatever else was
    running; this thread runs at ``realtime_priority`` (SCHED_FIFO, ctr_common.deadline.SchedFifo; None =
    normal), like the worker it hands over to.  An exception in callback() goes to ``on_error(exc)`` and the
    thread goes on.  ``realtime`` says what the thread got.  close() before destroy_node (it waits for the
    thread, at most ``WAIT_S`` plus one callback)."""

    WAIT_S = 0.1  # [s] longest wait before the thread checks for close()

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile, callback, name: str,
                 realtime_priority: int | None = None, on_error=None):
        self._sub = PolledSubscription(node, msg_type, topic, qos)
        self._callback, self._on_error, self._prio = callback, on_error, realtime_priority
        self.realtime = "off"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        if self._prio:
            self.realtime = SchedFifo.for_thread_life(int(self._prio), self._thread.name).state
        while not self._stop.is_set():
            try:
                if not self._sub.wait(self.WAIT_S):
                    continue
                for msg in self._sub.take_all():
                    self._callback(msg)
            except Exception as exc:  # noqa: BLE001 - reported; the feed must survive any one message
                if self._stop.is_set():
                    return
                if self._on_error is None:
                    raise
                self._on_error(exc)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(self.WAIT_S + 5.0)
        self._sub.close()


class JointFeed:
    """measured_js for a node that places its (10 Hz) inputs in time: the vision, Jacobian and force nodes.

    Subscribes the joint states named by the parameter ``joints_topic`` (declared here): measured_js (1 kHz,
    docs/architecture.md) by default, or the simulated driver's 100 Hz measured_js/throttled, which is enough to place
    10 Hz frames.  The subscription is a ``PolledSubscription`` with a deep queue (``depth`` messages, reliable): no
    executor callback per message, and no sample overwritten before it is read, as a keep-last-1 reader loses them
    whenever its node is busy, and the observations between the lost samples then fail for joint gaps
    (tests/test_malformed_inputs.py loads the Jacobian node this way).  ``update()`` takes everything received,
    validates each message (``record_joints``) and adds it to ``history`` (a ctr_common.inputs.JointHistory):
    call it before reading the history; a timer calls it every ``drain_period_s`` [s] too, so that the counters
    stay current and the queue short when no input arrives.  Thread-safe.  close() before destroy_node.
    """

    def __init__(self, node: Node, history, max_age_s: float, depth: int = 1000, drain_period_s: float = 0.05):
        from sensor_msgs.msg import JointState

        topic = declare(node, "joints_topic", "measured_js", "joint-state topic: measured_js (1 kHz), "
                        "or the simulated driver's 100 Hz measured_js/throttled, which is enough to place this "
                        "node's 10 Hz frames")
        self.node, self.history, self.max_age_s, self.depth = node, history, float(max_age_s), int(depth)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self._sub = PolledSubscription(node, JointState, topic, qos)
        self._lock = threading.Lock()
        self._timer = node.create_timer(drain_period_s, self.update)

    def update(self) -> int:
        """Take, validate and record every joint state received since the last call; returns how many."""
        with self._lock:
            msgs = self._sub.take_all(limit=self.depth)
            for msg in msgs:
                record_joints(self.node, self.history, msg, self.max_age_s)
        return len(msgs)

    def close(self) -> None:
        self._timer.cancel()
        with self._lock:
            self._sub.close()


class ControllerModeWatch:
    """The controller's mode from controller/state (ctr_msgs/ControllerState, LATCHED_QOS), for a node whose model
    depends on the procedure's phase.  ``in_vessel()``: ctr_common.inputs.wire_through_hole of the mode (ORIENT
    or ADVANCE).  A state older than ``max_age_s`` [s] counts as none; a mode outside 0..3 is dropped and counted
    on ``diag`` ("controller/state", cause bad_mode)."""

    def __init__(self, node: Node, diag: "Diagnostics", max_age_s: float = 1.0):
        from ctr_msgs.msg import ControllerState

        self._node, self._diag, self._max_age = node, diag, float(max_age_s)
        self._max_mode = ControllerState.MODE_FAULT   # the highest mode number
        self._mode = None  # (mode, node clock [s] when received)
        node.create_subscription(ControllerState, "controller/state", self._on_state, LATCHED_QOS)

    def _on_state(self, msg) -> None:
        if msg.mode > self._max_mode:
            self._diag.drop("controller/state", InputError("bad_mode", f"mode {msg.mode} is not 0..3"))
            return
        self._diag.counter("controller/state").ok()
        self._mode = (int(msg.mode), now_seconds(self._node))

    def mode(self):
        """The controller's mode (ControllerState.MODE_*), None without a state of the last ``max_age_s``."""
        m = self._mode
        return m[0] if m is not None and now_seconds(self._node) - m[1] <= self._max_age else None

    def in_vessel(self) -> bool:
        return wire_through_hole(self.mode())
