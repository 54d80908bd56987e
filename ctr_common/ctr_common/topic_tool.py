"""`topic`: list, echo, measure and publish topics, with ros2cli's argument shapes (the environment has no ros2cli).

    ctr-run ctr_common topic list [-t] [--spin-time 3.5]
    ctr-run ctr_common topic echo measured_js [--once] [--count N] [--truncate-length 128] [--no-arr]
    ctr-run ctr_common topic hz measured_js [--window 2]
    ctr-run ctr_common topic pub [--once | -1] [-r RATE] [-t TIMES] estop std_msgs/msg/Bool '{data: true}'

A builtin_interfaces/Time field given as `now` is stamped at each publication ('{header: {stamp: now}}').
SIGINT / SIGTERM end every verb without a traceback (ctr_common.cli: 0 for a verb that runs until stopped,
130 / 143 for one stopped before its job was done).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ctr_common.cli import (ToolError, ToolSession, WaitTimeout, add_list_verb, print_list, run_tool,
                            split_ros_args)
from ctr_common.msg_yaml import import_interface, message_from_yaml, to_plain, to_yaml


def rate_line(stamps: list[float]) -> str:
    """hz's report of reception times ``stamps`` [s]: mean rate [Hz], period p50 / p99 / max [ms]."""
    if len(stamps) <= 2:
        return "no messages"
    d = np.diff(stamps)
    return (f"rate {1.0 / d.mean():.1f} Hz  period p50 {np.median(d) * 1e3:.3f} ms  "
            f"p99 {np.percentile(d, 99) * 1e3:.3f} ms  max {d.max() * 1e3:.3f} ms  (n={len(d)})")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="topic", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="verb", required=True)
    add_list_verb(sub, "topics")
    for verb, text in (("echo", "print the messages of a topic as YAML"), ("hz", "the rate of a topic")):
        s = sub.add_parser(verb, help=text)
        s.add_argument("topic")
        s.add_argument("--count", type=int, default=0, help="stop after N messages (0: run until Ctrl-C)")
        s.add_argument("--best-effort", action="store_true",
                       help="subscribe best effort whatever the publishers offer (images)")
        s.add_argument("--wait", type=float, default=10.0, help="how long to wait for a publisher [s]")
        if verb == "echo":
            s.add_argument("--once", action="store_true", help="print one message and exit")
            s.add_argument("--truncate-length", type=int, default=128,
                           help="show at most this many items of a list (0: all)")
            s.add_argument("--no-arr", action="store_true", help="show lists as their length only")
        else:
            s.add_argument("--window", type=float, default=2.0, help="report period [s]")
    pp = sub.add_parser("pub", help="publish a message (at 1 Hz until Ctrl-C, or --once, or --times N)")
    pp.add_argument("topic")
    pp.add_argument("type", help="message type, e.g. std_msgs/msg/Bool")
    pp.add_argument("values", nargs="?", default="{}", help="YAML mapping of the fields, e.g. '{data: true}'")
    pp.add_argument("-1", "--once", action="store_true", help="publish one message and exit")
    pp.add_argument("-r", "--rate", type=float, default=1.0, help="publishing rate [Hz]")
    pp.add_argument("-t", "--times", type=int, default=0, help="publish this many messages and exit")
    pp.add_argument("-w", "--wait-matching-subscriptions", type=int, default=None, metavar="N",
                    help="wait for N matching subscriptions first (default 1 with --once / --times, else 0)")
    pp.add_argument("--keep-alive", type=float, default=0.1,
                    help="keep the publisher this long after the last message [s] (late joiners of a latched "
                         "topic)")
    return p


def _resolve_type(s: ToolSession, topic: str, timeout: float) -> str:
    full = s.node.resolve_topic_name(topic)
    found: list[str] = []

    def seen() -> bool:
        found[:] = [t[0] for n, t in s.node.get_topic_names_and_types() if n == full and t]
        return bool(found)

    try:
        s.spin_until(seen, timeout, f"publisher of '{full}'")
    except WaitTimeout:
        raise ToolError(f"no publisher of '{full}' seen within {timeout:g} s (topic list shows the topics)") from None
    return found[0]


def _echo(s: ToolSession, a) -> int:
    from ctr_common.node_util import qos_of_publishers

    cls = import_interface(_resolve_type(s, a.topic, a.wait))
    limit = 1 if a.once else a.count
    n = 0

    def on_msg(m):
        nonlocal n
        n += 1
        print(to_yaml(m, a.truncate_length or None, a.no_arr), "---", sep="\n", flush=True)

    s.node.create_subscription(cls, a.topic, on_msg, qos_of_publishers(s.node, a.topic, 100, a.best_effort))
    while not (limit and n >= limit):
        if s.stop:
            if limit:
                s.stop.check()   # stopped before the N messages asked for
            return 0
        s.spin(0.05)
    return 0


def _hz(s: ToolSession, a) -> int:
    """The rate from rmw's reception times, the messages taken raw in batches (a PolledSubscription): an
    executor callback per message could not keep up with a 1 kHz topic, and its own lag would be measured."""
    from ctr_common.node_util import PolledSubscription, qos_of_publishers

    cls = import_interface(_resolve_type(s, a.topic, a.wait))
    sub = PolledSubscription(s.node, cls, s.node.resolve_topic_name(a.topic),
                             qos_of_publishers(s.node, a.topic, 5000, a.best_effort), raw=True)
    stamps: list[float] = []
    n = 0
    last_report = time.monotonic()
    try:
        while not (a.count and n >= a.count):
            if s.stop:
                if a.count:
                    s.stop.check()
                return 0
            sub.wait(0.05)
            got = [t * 1e-9 for _, t in sub.take_all(limit=100000, stamped=True)]
            n += len(got)
            stamps += got
            if time.monotonic() - last_report >= a.window:
                last_report = time.monotonic()
                print(rate_line(stamps), flush=True)
                stamps = stamps[-1:]
        return 0
    finally:
        sub.close()


def _pub(s: ToolSession, a, cls) -> int:
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    clock = s.node.get_clock()

    def make():   # filled again for each message: a field given as `now` gets each publication's time
        return message_from_yaml(cls, a.values, now_ns=lambda: clock.now().nanoseconds)

    # reliable and transient local offer at least what any subscriber can ask for, so every reader matches
    # (a volatile writer does not match the transient-local readers of estop and controller/state); keep last 1:
    # a reader that joins late gets the last message, as from a latched topic, not a burst of old ones
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = s.node.create_publisher(cls, a.topic, qos)
    times = 1 if a.once else a.times
    wait_n = a.wait_matching_subscriptions if a.wait_matching_subscriptions is not None else (1 if times else 0)
    if pub.get_subscription_count() < wait_n:
        print(f"Waiting for at least {wait_n} matching subscription(s)...", file=sys.stderr, flush=True)
        s.spin_until(lambda: pub.get_subscription_count() >= wait_n, None, "matching subscription")
    print("publisher: beginning loop", flush=True)
    period = 1.0 / a.rate
    sent = 0
    next_t = time.monotonic()
    while not (times and sent >= times):
        if s.stop:
            if times:
                s.stop.check()
            return 0
        if time.monotonic() >= next_t:
            m = make()
            pub.publish(m)
            sent += 1
            print(f"publishing #{sent}: {to_plain(m, truncate=16)}", flush=True)
            next_t = max(next_t + period, time.monotonic())   # after a stall: on, not a burst to catch up
            continue
        s.spin(min(0.05, max(0.0, next_t - time.monotonic())))
    pub.wait_for_all_acked(Duration(seconds=1.0))   # the reliable readers have it before the writer goes
    t_end = time.monotonic() + a.keep_alive
    while time.monotonic() < t_end and not s.stop:
        s.spin(min(0.05, t_end - time.monotonic()))
    return 0


def main(argv: list[str] | None = None) -> int:
    own, ros_argv = split_ros_args(sys.argv[1:] if argv is None else argv)
    a = _parser().parse_args(own)

    def body() -> int:
        cls = None
        if a.verb == "pub":
            if a.rate <= 0 or a.times < 0:
                raise ToolError("pub: --rate must be > 0 Hz and --times >= 0")
            cls = import_interface(a.type)
            message_from_yaml(cls, a.values, now_ns=time.time_ns)   # bad values fail before any ROS set-up
        with ToolSession("ctr_topic_tool", ros_argv) as s:
            if a.verb == "list":
                return print_list(s, s.node.get_topic_names_and_types, a)
            if a.verb == "pub":
                return _pub(s, a, cls)
            return _echo(s, a) if a.verb == "echo" else _hz(s, a)

    return run_tool("topic", body)


if __name__ == "__main__":
    sys.exit(main())
