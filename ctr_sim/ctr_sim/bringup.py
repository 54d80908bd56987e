"""Bring up the whole ctr-stent suite: every node as its own process (found through the ament index, as
`ros2 run` does), one parameters file, a wait until the graph is connected, and a clean shutdown on Ctrl-C, on
SIGTERM or when any node dies — leaving no process and no /dev/shm segment behind.

    ctr-run ctr_sim bringup [--config sim] [--params FILE] [--without joystick] [--log-dir DIR] [--duration S]

Configurations (which nodes run):
    sim           the simulated bench with the scripted joystick (the demo)
    sim-teleop    the simulated bench driven by a real joystick driver publishing `joy`
    hardware      everything but the simulator: a hardware driver provides measured_js and microscope/image_raw

The same processes start on a full ROS 2 install with `ros2 launch ctr_sim stent_sim.launch.py`.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ctr_common.config import config_file
from ctr_common.launch import NodeProcess, clean_shared_memory, start_node


@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    name: str


SIM_NODES = [NodeSpec("ctr_sim", "driver_node", "ctr_driver"),
             NodeSpec("ctr_sim", "microscope_node", "ctr_microscope")]
CORE_NODES = [NodeSpec("ctr_vision", "vision_node", "ctr_vision"),
              NodeSpec("ctr_kinematics", "jacobian_node", "ctr_kinematics"),
              NodeSpec("ctr_force", "force_node", "ctr_force"),
              NodeSpec("ctr_control", "controller_node", "ctr_controller"),
              NodeSpec("ctr_control", "teleop_node", "ctr_teleop")]
JOYSTICK = NodeSpec("ctr_sim", "joystick_node", "ctr_joystick")
# the operator's web console (ctr_console), beside any configuration: `make demo CONSOLE=1`
CONSOLE = NodeSpec("ctr_console", "console_node", "ctr_console")
CONFIGS = {"sim": SIM_NODES + CORE_NODES + [JOYSTICK],
           "sim-teleop": SIM_NODES + CORE_NODES,
           "hardware": CORE_NODES}
# (topic, needs a publisher, needs a subscriber) that must be connected before the suite is "up"
GRAPH_TOPICS = ["/measured_js", "/servo_jv", "/microscope/image_raw", "/guidewire/observation",
                "/kinematics/jacobian", "/force/estimate", "/operator/command"]


def default_params_file() -> Path:
    """The suite's parameters file, ctr_sim's config/suite.yaml."""
    return Path(config_file("ctr_sim", "suite.yaml"))


class Suite:
    """The running processes of one configuration."""

    def __init__(self, nodes: list[NodeSpec], params_file: Path, log_dir: Path, extra_parameters=None):
        self.nodes = nodes
        self.params_file = Path(params_file)
        self.log_dir = Path(log_dir)
        self.extra = extra_parameters or {}
        self.procs: list[NodeProcess] = []

    def start(self) -> None:
        if not self.params_file.is_file():
            raise FileNotFoundError(f"parameters file {self.params_file} does not exist")
        for spec in self.nodes:
            self.procs.append(start_node(spec.package, spec.executable, node_name=spec.name,
                                         params_file=self.params_file, parameters=self.extra.get(spec.name),
                                         log_dir=self.log_dir))

    def dead(self) -> list[tuple[NodeProcess, int]]:
        return [(p, p.popen.poll()) for p in self.procs if p.popen.poll() is not None]

    def stop(self) -> dict[str, int]:
        """Stop every node (SIGINT, then SIGTERM, then SIGKILL), in reverse start order; clean /dev/shm."""
        codes = {}
        for p in reversed(self.procs):
            codes[p.executable] = p.stop(timeout=5.0)
        self.procs.clear()
        clean_shared_memory()
        return codes


def wait_connected(nodes: list[NodeSpec], suite: Suite, timeout: float, topics=GRAPH_TOPICS,
                   node=None) -> float:
    """Wait until every node is in the graph and the key topics have publishers and subscribers.

    Looks through ``node`` (an rclpy node of the caller's), or, when None, through a probe node in a context of
    its own, destroyed at the end.  Returns the seconds it took; raises RuntimeError naming what is missing (or
    which node died) on timeout.
    """
    import rclpy
    from rclpy.node import Node

    from ctr_common.node_util import init_rclpy

    ctx = None
    probe = node
    if probe is None:
        ctx = rclpy.Context()
        init_rclpy(context=ctx)
        probe = Node("ctr_bringup_probe", context=ctx)
    t0 = time.monotonic()
    try:
        while True:
            for p, rc in suite.dead():
                raise RuntimeError(f"{p.package}/{p.executable} exited with code {rc} during start-up:\n"
                                   + p.log()[-2000:])
            names = {n for n, _ in probe.get_node_names_and_namespaces()}
            missing = [s.name for s in nodes if s.name not in names]
            present = {s.name for s in nodes}
            unconnected = []
            for t in topics:
                if t == "/microscope/image_raw" and "ctr_microscope" not in present:
                    continue
                if t == "/operator/command" and "ctr_teleop" not in present:
                    continue
                if probe.count_publishers(t) < 1 or probe.count_subscribers(t) < 1:
                    unconnected.append(t)
            if not missing and not unconnected:
                return time.monotonic() - t0
            if time.monotonic() - t0 > timeout:
                raise RuntimeError(f"graph not connected after {timeout:.0f} s: nodes missing {missing}, "
                                   f"topics without publisher or subscriber {unconnected}")
            time.sleep(0.1)
    finally:
        if ctx is not None:
            probe.destroy_node()
            rclpy.shutdown(context=ctx)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bringup", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", choices=sorted(CONFIGS), default="sim")
    p.add_argument("--params", type=Path, help="parameters file (default: share/ctr_sim/config/suite.yaml)")
    p.add_argument("--without", nargs="*", default=[], help="node names to leave out, e.g. ctr_joystick")
    p.add_argument("--log-dir", type=Path, default=Path("build/bringup_logs"), help="one log file per node")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: run until Ctrl-C)")
    p.add_argument("--connect-timeout", type=float, default=60.0, help="seconds to wait for the graph")
    a = p.parse_args(sys.argv[1:] if argv is None else argv)
    nodes = [n for n in CONFIGS[a.config] if n.name not in a.without]
    suite = Suite(nodes, a.params or default_params_file(), a.log_dir)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    rc = 0
    try:
        print(f"[bringup] starting {len(nodes)} nodes ({a.config}); logs in {a.log_dir}/", flush=True)
        suite.start()
        took = wait_connected(nodes, suite, a.connect_timeout)
        print(f"[bringup] graph connected in {took:.1f} s: {', '.join(n.name for n in nodes)}", flush=True)
        t_end = time.monotonic() + a.duration if a.duration > 0 else float("inf")
        finished: set[int] = set()
        while not stop.is_set() and time.monotonic() < t_end:
            for proc, code in suite.dead():
                if proc.pid in finished:
                    continue
                finished.add(proc.pid)
                if proc.executable == JOYSTICK.executable and code == 0:
                    print("[bringup] joystick script finished", flush=True)
                    continue
                print(f"[bringup] {proc.package}/{proc.executable} exited with code {code}; stopping everything. "
                      f"Last lines:\n{proc.log()[-1500:]}", file=sys.stderr, flush=True)
                rc = 1
                stop.set()
            time.sleep(0.1)
    except (RuntimeError, FileNotFoundError) as exc:
        print(f"[bringup] error: {exc}", file=sys.stderr, flush=True)
        rc = 1
    finally:
        codes = suite.stop()
        print(f"[bringup] stopped: {codes}", flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main())
