"""Bag playback timing (issue 8 acceptance 3: timing error p99 at most 2 ms): the replay fixtures
(tests/fixtures/<session>/, every topic, /clock on) played by ctr_common.bag.play from this process to a
subscriber in another process (ctr_sim's nodes are not running: the figure is the player's own).

Timing error = actual minus scheduled publication instant of each message (original timing, rate 1). Printed next
to the naive player measured in the same run: the same loop with the bag read and decompressed inline (how the
player worked before its read-ahead thread), the way `ros2 bag play` is often approximated in Python scripts.
The player is measured twice: at normal priority and with realtime_priority=10 (SCHED_FIFO while it plays).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "tests" / "fixtures"


def naive_play(node, path) -> np.ndarray:
    """Reference: read, decompress and publish in one loop (no read-ahead)."""
    from ctr_common import bag
    from ctr_common.msg_yaml import import_interface

    bi = bag.info(path)
    pubs = {t: node.create_publisher(import_interface(typ), t + "_naive", 10) for t, (typ, _) in bi.topics.items()}
    errors = []
    wall0 = time.perf_counter()
    for topic, _typ, t_ns, raw in bag.read_messages(path):
        target = wall0 + (t_ns - bi.start_ns) * 1e-9
        while (dt := target - time.perf_counter()) > 0:
            time.sleep(dt - 0.0005) if dt > 0.001 else None
        pubs[topic].publish(raw)
        errors.append(time.perf_counter() - target)
    return np.asarray(errors)


def main() -> int:
    import rclpy
    from rclpy.node import Node

    from ctr_common import bag
    from ctr_common.launch import ros_environment
    from ctr_common.node_util import init_rclpy
    from ctr_common.testing import isolate_session

    isolate_session()
    import subprocess

    sessions = sorted(p for p in FIXTURES.iterdir() if p.is_dir()) if FIXTURES.is_dir() else []
    if not sessions:
        print("no fixtures in tests/fixtures (record them: python tests/tools/record_fixtures.py)")
        return 1
    # a subscriber process for every topic (so that publishing really sends)
    sub_code = ("import sys; from rclpy.node import Node; from rclpy.qos import qos_profile_sensor_data as be\n"
                "from ctr_common import bag; from ctr_common.msg_yaml import import_interface; "
                "from ctr_common.node_util import run\n"
                "class Sink(Node):\n"
                "    def __init__(self):\n"
                "        super().__init__('bench_replay_sink'); self.subs = []\n"
                "        for p in sys.argv[1:]:\n"
                "            for t, (typ, _) in bag.info(p).topics.items():\n"
                "                self.subs.append(self.create_subscription(import_interface(typ), t, lambda m: None,"
                " be, raw=True))\n"
                "run(Sink)\n")
    sink = subprocess.Popen([sys.executable, "-c", sub_code, *map(str, sessions)], env=ros_environment())
    init_rclpy()
    node = Node("bench_replay_player")
    try:  # (the player node is not spun: publishing needs no executor)
        time.sleep(2.0)
        print(f"{'session':<16}{'player':<25}{'messages':>9}{'p50 [ms]':>10}{'p99 [ms]':>10}"
              f"{'max [ms]':>10}   goal p99")
        for path in sessions:
            for name, fn in (("ctr_common.bag.play", lambda p: bag.play(node, p, clock=True,
                                                                          wait_for_subscribers_s=5.0)),
                             ("bag.play, SCHED_FIFO 10", lambda p: bag.play(node, p, clock=True,
                                                                           wait_for_subscribers_s=5.0,
                                                                           realtime_priority=10)),
                             ("naive (inline read)", lambda p: naive_play(node, p))):
                err = fn(path)
                print(f"{path.name:<16}{name:<25}{len(err):>9}{np.median(err) * 1e3:>10.3f}"
                      f"{np.percentile(err, 99) * 1e3:>10.3f}{err.max() * 1e3:>10.2f}   <= 2 ms", flush=True)
    finally:
        sink.terminate()
        sink.wait(10)
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
