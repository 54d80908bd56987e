"""The shell shared by the command-line tools (`topic`, `service`, `param`; the environment has no ros2cli).

- Stopping: SIGINT and SIGTERM set a flag that every waiting loop looks at (rclpy's own handlers are not
  installed, so no rclpy call ends in an ExternalShutdownException traceback).  A verb that runs until it is
  stopped (echo, hz, pub at a rate) then exits 0; a verb stopped before it did its one job (a call still waiting
  for its service, pub --once still waiting for a subscriber) exits 128 + the signal (130 / 143, the shell's
  convention), so a script can tell the two apart.
- Discovery: ``wait_for_graph`` spins until the graph has settled (GraphSettle), as `ros2 topic list` gets its
  graph from a daemon that has been discovering all along.
- User errors (ToolError, and the ValueError of ctr_common.msg_yaml) print one line 'tool: error: ...' and
  exit 1; never a traceback.
"""
from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

EXIT_ERROR = 1


class ToolError(Exception):
    """A user error or a condition the user must fix (no such node, no service within the timeout...)."""


class WaitTimeout(ToolError):
    """What a tool waited for did not happen in time (ToolSession.spin_until)."""


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived before the verb did its job; exit code 128 + signal."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopFlag:
    """Set by SIGINT / SIGTERM (install() replaces their handlers); remembers which signal came first."""

    def __init__(self):
        self.signum: int | None = None

    def install(self) -> StopFlag:
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.signum is None:
            self.signum = signum

    def __bool__(self) -> bool:
        return self.signum is not None

    def check(self) -> None:
        """Raise Interrupted if a stop signal arrived."""
        if self.signum is not None:
            raise Interrupted(self.signum)


# Under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST a participant that started before the tool's is discovered through
# its own periodic announcement (Fast DDS's default announcement period: 3 s); the tool's first announcements do
# not make it answer at once.  Seen here: the driver's topics appeared 0.0-3.2 s after a tool's node started.
DISCOVERY_WAIT_S = 3.5


@dataclass
class GraphSettle:
    """When a freshly started participant has seen enough of the graph to report it (pure; fed by the shell).

    DDS discovers in two steps: participants first (a node's name arrives with them), each participant's
    publishers and subscriptions after.  The graph counts as settled when (1) at least ``min_wait`` [s] have
    passed (DISCOVERY_WAIT_S: every running participant has announced itself once), (2) no node, topic or service
    appeared or vanished for ``quiet`` [s], and (3) every node seen has at least one endpoint (every rclpy /
    rclcpp node publishes /rosout: a node without one is half discovered); at ``max_wait`` [s] it is reported
    whatever it is."""

    min_wait: float = DISCOVERY_WAIT_S
    quiet: float = 0.3
    max_wait: float = DISCOVERY_WAIT_S + 2.0
    _last: object = None
    _changed_at: float = 0.0
    started_at: float | None = field(default=None)

    def update(self, t: float, snapshot, nodes_without_endpoints: int) -> bool:
        """Feed the graph as seen at time ``t`` [s] (any comparable snapshot); True once it is settled."""
        if self.started_at is None:
            self.started_at = self._changed_at = t
        if snapshot != self._last:
            self._last, self._changed_at = snapshot, t
        age = t - self.started_at
        if age >= self.max_wait:
            return True
        return age >= self.min_wait and t - self._changed_at >= self.quiet and nodes_without_endpoints == 0


def graph_snapshot(node) -> tuple[frozenset, frozenset, frozenset, int]:
    """(nodes, topics with types, services with types, nodes seen without any endpoint yet) of the graph as the
    tool's node sees it (its own node left out of the last count)."""
    nodes = frozenset(node.get_node_names_and_namespaces())
    me = (node.get_name(), node.get_namespace())
    bare = 0
    for name, ns in nodes:
        if (name, ns) == me:
            continue
        try:
            if not node.get_publisher_names_and_types_by_node(name, ns):
                bare += 1
        except Exception:  # noqa: BLE001 - the node vanished between the two calls: the next look decides
            bare += 1
    topics = frozenset((t, tuple(ty)) for t, ty in node.get_topic_names_and_types())
    services = frozenset((s, tuple(ty)) for s, ty in node.get_service_names_and_types())
    return nodes, topics, services, bare


def wait_for_graph(session: ToolSession, spin_time: float) -> None:
    """Spin until the graph has settled (GraphSettle: at least ``spin_time`` [s], at most 2 s more); a stop
    signal ends it early."""
    settle = GraphSettle(min_wait=spin_time, max_wait=spin_time + 2.0)
    while not session.stop:
        nodes, topics, services, bare = graph_snapshot(session.node)
        if settle.update(time.monotonic(), (nodes, topics, services), bare):
            return
        session.spin(0.05)


def add_list_verb(subparsers, what: str) -> None:
    """The `list` verb of `topic` and `service`: -t and the discovery wait."""
    pl = subparsers.add_parser("list", help=f"the {what} on the graph (after a discovery wait, as ros2cli's "
                                            "daemon has discovered all along)")
    pl.add_argument("-t", "--show-types", action="store_true", help="each one's type(s) too")
    pl.add_argument("--spin-time", "--wait", type=float, default=DISCOVERY_WAIT_S,
                    help="discovery wait [s]: a participant that runs already announces itself every 3 s "
                         "(Fast DDS); the list is printed once the graph has settled after it")


def print_list(session: ToolSession, names_and_types: Callable[[], list], a) -> int:
    """Wait for the graph (wait_for_graph), then print each name (with its types for -t), sorted."""
    wait_for_graph(session, a.spin_time)
    for name, types in sorted(names_and_types()):
        print(f"{name} [{', '.join(types)}]" if a.show_types else name)
    return 0


class ToolSession:
    """rclpy for one tool run: stop flag installed first, rclpy initialised without its signal handlers, one
    node, a single-threaded executor; close() (or leaving a ``with`` block) tears it all down."""

    def __init__(self, node_name: str, ros_argv: list[str]):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        from ctr_common.node_util import init_rclpy

        self.stop = StopFlag().install()
        self._rclpy = rclpy
        init_rclpy(args=[node_name, *ros_argv], signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(node_name, start_parameter_services=False)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def spin(self, timeout_s: float) -> None:
        """Run callbacks for up to ``timeout_s`` [s] (returns after the first one)."""
        self.executor.spin_once(timeout_sec=timeout_s)

    def spin_until(self, done: Callable[[], bool], timeout_s: float | None, what: str) -> None:
        """Spin until done(); WaitTimeout('no <what> within <timeout> s') at the timeout (None: no timeout),
        Interrupted at a stop signal."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not done():
            self.stop.check()
            if deadline is not None and time.monotonic() > deadline:
                raise WaitTimeout(f"no {what} within {timeout_s:g} s")
            self.spin(0.05)

    def __enter__(self) -> "ToolSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        if self._rclpy.ok():
            self._rclpy.shutdown()


def run_tool(prog: str, body: Callable[[], int]) -> int:
    """Run a tool's body and turn its endings into exit codes: its own code; 128 + signal when Interrupted (or
    a Ctrl-C before the stop flag was installed); 1 with one line on stderr for a ToolError, a ValueError, a
    name rcl refuses or ROS arguments it cannot parse; 0 when the reader of its output went away (a closed
    pipe)."""
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.exceptions import NameValidationException

    try:
        return body()
    except (NameValidationException, RCLError) as exc:
        # a name rcl cannot take ('bad name') or ROS arguments it cannot parse: the user's to fix
        text = " ".join(str(exc).split()).split(", at /")[0].rstrip(" ^")
        print(f"{prog}: error: {text}", file=sys.stderr)
        return EXIT_ERROR
    except Interrupted as exc:
        return 128 + exc.signum
    except KeyboardInterrupt:
        return 128 + signal.SIGINT
    except (ToolError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except BrokenPipeError:          # `topic echo x | head`: the reader has gone, which ends the tool
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # no second error at interpreter exit
        return 0


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the tool's own arguments, ROS arguments from '--ros-args' on), so that ROS's -r / -p never reach the
    tool's parser (pub has a -r of its own)."""
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return list(argv), []


def full_name(name: str) -> str:
    """A node, topic or service name made absolute as the tool's node in '/' resolves it ('driver' ->
    '/driver')."""
    return name if name.startswith("/") else "/" + name
