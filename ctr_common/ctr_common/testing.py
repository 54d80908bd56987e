"""Test scaffolding for ctr-stent (and for users' own tests): in-process rclpy nodes and node processes.

- RosTestContext: an rclpy Context of its own, an executor spinning in a background thread, nodes added to it,
  wait_for_message()/collect()/wait_until() helpers that fail with a clear message on timeout.
- NodeProcesses: starts nodes as their own processes through the ament index (ctr_common.launch, as `ros2 run`
  does) and stops them all, leaving no process and no /dev/shm segment behind.
- domain_id_for_session(): a ROS_DOMAIN_ID no other test session on this machine holds (a lock file per id);
  isolate_session() reserves one and sets it, with LOCALHOST discovery, for a tool's whole process.
"""
from __future__ import annotations

import fcntl
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

from ctr_common.launch import NodeProcess, clean_shared_memory, start_node
from ctr_common.node_util import DEFAULT_QOS, init_rclpy

_LOCK_DIR = Path(os.environ.get("CTR_DOMAIN_LOCK_DIR", "/tmp"))
_held_locks: list = []


def domain_id_for_session(first: int = 1, last: int = 100) -> int:
    """Reserve a ROS_DOMAIN_ID in [first, last] that no other live process on this machine holds.

    The reservation is an exclusive flock on /tmp/ctr_stent_domain_<id>.lock held until this process exits, so
    two `make test` runs at once get different domains and never hear each other. The search starts at an offset
    from the pid to spread sessions.
    """
    n = last - first + 1
    start = os.getpid() % n
    for k in range(n):
        d = first + (start + k) % n
        f = open(_LOCK_DIR / f"ctr_stent_domain_{d}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        f.write(str(os.getpid()))
        f.flush()
        _held_locks.append(f)
        return d
    raise RuntimeError(f"every ROS_DOMAIN_ID in [{first}, {last}] is held by another test session")


def isolate_session() -> int:
    """Make this process (and every child it starts) a ROS session of its own on the loopback: reserve a
    ROS_DOMAIN_ID (domain_id_for_session) and set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST in os.environ.
    For the project's tools (demo, benchmarks, soak, fixture recorder); returns the domain id."""
    d = domain_id_for_session()
    os.environ["ROS_DOMAIN_ID"] = str(d)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return d


class WaitTimeout(AssertionError):
    """A test waited for something that did not happen in time."""


class RosTestContext:
    """rclpy in-process: an own Context, one executor spinning in a background thread, helpers to wait.

    executor: "single" (default): rclpy's SingleThreadedExecutor; an exception raised in a callback is collected
    and re-raised by shutdown(), so node tests see their nodes' errors. "events": rclpy's EventsExecutor, for
    tests that only watch a running suite (system tests): several times less CPU per message, which matters
    when the watcher takes servo_jv at 1 kHz on 2 shared cores; but an exception in a callback is not seen by
    shutdown() (docs/environment.md "Pitfalls seen"), so its callbacks must be plain appends.
    """

    def __init__(self, domain_id: int | None = None, executor: str = "single"):
        if executor not in ("single", "events"):
            raise ValueError(f"executor: 'single' or 'events', got {executor!r}")
        self.context = rclpy.Context()
        init_rclpy(context=self.context,
                   domain_id=int(os.environ["ROS_DOMAIN_ID"]) if domain_id is None else domain_id)
        if executor == "events":
            from rclpy.experimental import EventsExecutor

            self.executor = EventsExecutor(context=self.context)
        else:
            self.executor = SingleThreadedExecutor(context=self.context)
        self._events = executor == "events"
        self._helper = Node("ctr_test_helper", context=self.context)
        self.executor.add_node(self._helper)
        self._nodes: list[Node] = [self._helper]
        self._stop = threading.Event()
        self.errors: list[BaseException] = []  # exceptions raised by callbacks while spinning
        self._thread = threading.Thread(target=self._spin, name="ros-test-executor", daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy._rclpy_pybind11 import InvalidHandle

        never = Future()
        while not self._stop.is_set() and self.context.ok():
            try:
                if self._events:  # callbacks run in C++ for a slice; back to Python only for the stop flag
                    self.executor.spin_until_future_complete(never, timeout_sec=0.05)
                else:
                    self.executor.spin_once(timeout_sec=0.02)
            except InvalidHandle:
                continue  # a subscription destroyed while the executor was waiting on it (wait_for_message)
            except Exception as exc:  # noqa: BLE001 - keep spinning; shutdown() re-raises the first error
                if self._stop.is_set():
                    break
                self.errors.append(exc)

    @property
    def node(self) -> Node:
        """A helper node for the test's own publishers and subscriptions."""
        return self._helper

    def add_node(self, node: Node) -> Node:
        """Spin a node under test (created with context=self.context)."""
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def publisher(self, msg_type, topic: str, qos=DEFAULT_QOS):
        return self._helper.create_publisher(msg_type, topic, qos)

    def collect(self, msg_type, topic: str, qos=DEFAULT_QOS) -> list:
        """Subscribe and return the (growing) list of received messages."""
        got: list = []
        self._helper.create_subscription(msg_type, topic, got.append, qos)
        return got

    def wait_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Poll predicate() until true; raise WaitTimeout('<what> ... after <timeout> s') otherwise."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.005)
        raise WaitTimeout(f"timed out after {timeout:.1f} s waiting for {what}")

    def wait_for_message(self, msg_type, topic: str, timeout: float = 5.0,
                         predicate: Callable | None = None, qos=DEFAULT_QOS):
        """The first message on `topic` (satisfying predicate, if given) within timeout, else WaitTimeout."""
        box: list = []
        sub = self._helper.create_subscription(
            msg_type, topic, lambda m: box.append(m) if (predicate is None or predicate(m)) else None, qos)
        try:
            self.wait_until(lambda: bool(box), timeout,
                            f"a {msg_type.__name__} on '{topic}'" + (" matching the predicate" if predicate else ""))
            return box[0]
        finally:
            self._helper.destroy_subscription(sub)

    def wait_for_subscribers(self, pub, count: int = 1, timeout: float = 5.0) -> None:
        """Wait until `pub` has `count` matched subscriptions (ENVIRONMENT pitfall 7: early messages are lost)."""
        self.wait_until(lambda: pub.get_subscription_count() >= count, timeout,
                        f"{count} subscriber(s) on '{pub.topic_name}'")

    def shutdown(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        for n in reversed(self._nodes):
            close = getattr(n, "close", None)
            if callable(close):
                close()
            try:
                self.executor.remove_node(n)
            except Exception:  # noqa: BLE001
                pass
            n.destroy_node()
        self.executor.shutdown()
        if self.context.ok():
            rclpy.shutdown(context=self.context)
        if self.errors:
            raise RuntimeError(f"{len(self.errors)} exception(s) in callbacks during the test; first: "
                               f"{type(self.errors[0]).__name__}: {self.errors[0]}") from self.errors[0]


class NodeProcesses:
    """Nodes started as their own processes (found through the ament index); stop_all() ends them all."""

    def __init__(self, log_dir: str | os.PathLike):
        self.log_dir = Path(log_dir)
        self.procs: list[NodeProcess] = []

    def start(self, package: str, executable: str, **kw) -> NodeProcess:
        p = start_node(package, executable, log_dir=self.log_dir, **kw)
        self.procs.append(p)
        return p

    def stop_all(self) -> dict[str, int]:
        codes = {}
        for p in reversed(self.procs):
            codes[f"{p.package}/{p.executable}"] = p.stop()
        self.procs.clear()
        clean_shared_memory()
        return codes
