"""`topic`: list, echo and measure topics (the project's environment has no ros2cli).

    ctr-run ctr_common topic list
    ctr-run ctr_common topic echo measured_js [--once] [--count N]
    ctr-run ctr_common topic hz measured_js [--window 5]
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from ctr_common.node_util import DEFAULT_QOS, init_rclpy


def msg_class(type_name: str):
    """'sensor_msgs/msg/JointState' -> class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _resolve_type(node: Node, topic: str, timeout: float) -> str:
    full = topic if topic.startswith("/") else node.resolve_topic_name(topic)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for name, types in node.get_topic_names_and_types():
            if name == full and types:
                return types[0]
        rclpy.spin_once(node, timeout_sec=0.1)
    raise SystemExit(f"topic: no publisher of '{full}' seen within {timeout:.0f} s")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="topic", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("verb", choices=["list", "echo", "hz"])
    p.add_argument("topic", nargs="?")
    p.add_argument("--once", action="store_true", help="echo: print one message and exit")
    p.add_argument("--count", type=int, default=0, help="echo/hz: stop after N messages (0: run until Ctrl-C)")
    p.add_argument("--window", type=float, default=2.0, help="hz: report period [s]")
    p.add_argument("--best-effort", action="store_true", help="subscribe best effort (for images)")
    p.add_argument("--wait", type=float, default=10.0, help="how long to wait for a publisher [s]")
    a, ros_argv = p.parse_known_args(sys.argv[1:] if argv is None else argv)
    if a.verb != "list" and not a.topic:
        p.error("echo and hz need a topic")
    init_rclpy(args=["ctr_topic_tool", *ros_argv])
    node = Node("ctr_topic_tool")
    try:
        if a.verb == "list":
            t_end = time.monotonic() + 1.0
            while time.monotonic() < t_end:
                rclpy.spin_once(node, timeout_sec=0.1)
            for name, types in sorted(node.get_topic_names_and_types()):
                print(f"{name} [{', '.join(types)}]")
            return 0
        cls = msg_class(_resolve_type(node, a.topic, a.wait))
        stamps: list[float] = []
        n = 0

        def on_msg(m):
            nonlocal n
            n += 1
            if a.verb == "echo":
                print(m, flush=True)
                print("---", flush=True)
            else:
                stamps.append(time.monotonic())

        node.create_subscription(cls, a.topic, on_msg, qos_profile_sensor_data if a.best_effort else DEFAULT_QOS)
        last_report = time.monotonic()
        limit = 1 if a.once else a.count
        while rclpy.ok() and not (limit and n >= limit):
            rclpy.spin_once(node, timeout_sec=0.05)
            if a.verb == "hz" and time.monotonic() - last_report >= a.window:
                last_report = time.monotonic()
                if len(stamps) > 2:
                    d = np.diff(stamps)
                    print(f"rate {1.0 / d.mean():.1f} Hz  period p50 {np.median(d) * 1e3:.3f} ms  "
                          f"p99 {np.percentile(d, 99) * 1e3:.3f} ms  max {d.max() * 1e3:.3f} ms  (n={len(d)})",
                          flush=True)
                else:
                    print("no messages", flush=True)
                stamps = stamps[-1:]
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
