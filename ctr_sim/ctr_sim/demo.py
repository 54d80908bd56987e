"""`make demo`: the seed's microstent delivery (seed 000 Fig. 5, Sec. 6.2) in simulation, recorded and reported.

Starts the whole suite (ctr_sim.bringup, configuration `sim`: every node its own process, the scripted joystick
playing share/ctr_sim/config/demo_joystick.yaml), records every topic into runs/<timestamp>/bag (rosbag2, MCAP),
prints progress, and when the script has finished writes runs/<timestamp>/{summary.json, report.md, *.png} and a
summary table. Exit code 0 when the stent was delivered and no node failed.

``--scene`` picks the tissue scene (default share/ctr_sim/config/scene_rod.yaml, the independent world of
ctr_sim.rod_world): a name NAME for share/ctr_sim/config/scene_NAME.yaml (``--scene elastica``: the same tissue on
the elastica World the estimators also fit; ``--scene blocked``: the over-force scene, the channel blocked 1 mm
beyond the hole, on World) or a path; the microscope node (the world) and the scripted joystick get it.  With a
channel blockage the stent cannot be delivered; summary.json then holds the over-force figures
(ctr_sim.report.overforce_summary) and the exit code is 0 when every estimate at the force limit stopped the feed
within 2 control cycles and the true load stayed below 20 mN.

Runs in a ROS_DOMAIN_ID of its own (reserved like a test session's) with LOCALHOST discovery.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from ctr_common.config import config_file
from ctr_common.contract import JOINT_NAMES, Mode, mode_name
from ctr_sim.bringup import CONFIGS, CONSOLE, JOYSTICK, Suite, default_params_file, wait_connected


def _share(name: str) -> Path:
    return Path(config_file("ctr_sim", name))


def scene_path(scene: str | None) -> Path:
    """The scene YAML of ``--scene``: None = share/ctr_sim/config/scene_rod.yaml (the independent world), a name
    NAME (no '/', no '.yaml') = share/ctr_sim/config/scene_NAME.yaml, else a path.  FileNotFoundError when it does
    not exist."""
    if not scene:
        path = _share("scene_rod.yaml")
    elif "/" not in scene and not scene.endswith(".yaml"):
        path = _share(f"scene_{scene}.yaml")
    else:
        path = Path(scene).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"scene {scene!r}: {path} does not exist")
    return path


OVERFORCE_TRUE_BOUND = 0.020   # [N] issue 19: the true load must stay below it in the over-force scene
OVERFORCE_STOP_CYCLES = 2      # control cycles from the bound's crossing to the feed's stop (issue 19)


def _vessel_direction(scene_path: Path):
    from ctr_sim.world import scene_document

    try:
        d = scene_document(scene_path)["vessel"]["direction"]
        v = np.asarray(d, float)
        return v / np.linalg.norm(v)
    except Exception:  # noqa: BLE001 - the report then uses the measured direction of travel
        return None


def _finite_float(text) -> float | None:
    """A diagnostics value as a finite float, None when it is absent, not a number or not finite."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


class Monitor:
    """Subscribes to what the terminal shows: controller mode, ground truth (the true load as "force"), the
    controller's estimate of the guide wire's axial load ("axial", from its diagnostics), the joystick's progress."""

    def __init__(self, node):
        from ctr_msgs.msg import ControllerState, SimGroundTruth
        from diagnostic_msgs.msg import DiagnosticArray

        from ctr_common.node_util import DEFAULT_QOS, LATCHED_QOS

        self.mode = None
        self.fault = ""
        self.gt = None
        self.rate = 0.0
        self.p99 = 0.0
        self.mode_changes: list[tuple[float, int]] = []
        self.diag: dict[str, dict] = {}   # the latest diagnostics values of each node, live (not from the bag)
        node.create_subscription(ControllerState, "controller/state", self._state, LATCHED_QOS)
        node.create_subscription(SimGroundTruth, "sim/ground_truth", self._gt, DEFAULT_QOS)
        node.create_subscription(DiagnosticArray, "diagnostics", self._diag, DEFAULT_QOS)

    def _diag(self, m):
        for st in m.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}

    def live(self, node_part: str, key: str, default=""):
        """The latest live diagnostics value ``key`` of the node whose name contains ``node_part``."""
        return next((v.get(key, default) for k, v in self.diag.items() if node_part in k), default)

    def _state(self, m):
        if m.mode != self.mode:
            self.mode_changes.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.mode))
        self.mode, self.fault, self.rate, self.p99 = m.mode, m.fault, m.loop_rate, m.loop_period_p99

    def _gt(self, m):
        self.gt = m

    def line(self, t: float) -> str:
        s = f"[demo] t={t:6.1f} s  mode={'-' if self.mode is None else mode_name(self.mode):8s}"
        if self.gt is not None:
            g = self.gt
            f = float(np.hypot(g.tip_force.x, g.tip_force.y))
            s += (f" tip angle {np.degrees(g.tip_angle):5.1f} deg  force {f * 1e3:5.2f} mN  "
                  f"{'punctured' if g.punctured else 'outside  '}  stent {g.stent_position * 1e3:4.2f} mm")
        s += f"  loop {self.rate:6.1f} Hz p99 {self.p99 * 1e3:.3f} ms"
        axial = _finite_float(self.live("controller", "feed_load_n"))
        if axial is not None:   # the guide wire's axial load as the controller estimates it (1 Hz diagnostics)
            s += f"  axial {abs(axial) * 1e3:5.2f} mN"
        if self.mode == Mode.FAULT and self.fault:
            s += f"  FAULT: {self.fault}"
        elif "tip force hold" in self.fault:   # what the operator is told when the force estimate stops the robot
            s += "  HOLD: " + next(r for r in self.fault.split("; ") if "tip force hold" in r)
        return s


def main(argv=None) -> int:
    """The demo: the suite started and the procedure recorded (_run_live), the bag analysed (_summarise), the
    verdict (_verdict), the report and the summary table written.  Exit code 0 when the stent was delivered (the
    over-force scene: the feed stopped in time) and no node failed."""
    a = _parse_args(argv)
    scene = scene_path(a.scene)
    from ctr_sim.world import Scene

    blocked = np.isfinite(Scene.from_yaml(str(scene)).blockage_depth)

    from ctr_common.testing import isolate_session
    from ctr_sim import report

    t_wall0 = time.monotonic()
    run_dir = a.runs / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir.mkdir(parents=True, exist_ok=False)
    isolate_session()
    print(f"[demo] run folder {run_dir}  (ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, LOCALHOST discovery)",
          flush=True)
    live = _run_live(a, scene, run_dir)
    if live.failure:
        print(f"[demo] FAILED: {live.failure}\n[demo] node exit codes {live.codes}; logs in {run_dir / 'logs'}",
              file=sys.stderr, flush=True)
    if live.recorder is None:
        return 1
    run, summary, x_t = _summarise(live, run_dir, scene, blocked, a.no_record_images, t_wall0)
    failure = _verdict(summary, live.failure, blocked)
    if failure:
        summary["failure"] = failure
    figs = report.figures(run, run_dir, vessel_direction=x_t)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    report.write_report(run_dir, summary, figs)
    _print_table(summary, blocked)
    print(f"\n[demo] report: {run_dir / 'report.md'}", flush=True)
    if blocked:   # no stent can be delivered past the blockage: the over-force outcome is the verdict
        return 0 if not failure else 1
    return 0 if (summary.get("stent_delivered") and not failure) else 1


def _parse_args(argv):
    """The demo's command line (sys.argv[1:] when argv is None)."""
    p = argparse.ArgumentParser(prog="demo", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--runs", type=Path, default=Path("runs"), help="parent folder of the run folders")
    p.add_argument("--params", type=Path, help="suite parameters (default share/ctr_sim/config/suite.yaml)")
    p.add_argument("--timeout", type=float, default=170.0, help="give up after S seconds of procedure")
    p.add_argument("--no-record-images", action="store_true", help="leave microscope images out of the bag")
    p.add_argument("--scene", help="tissue scene: NAME for share/ctr_sim/config/scene_NAME.yaml (blocked: the "
                                   "over-force scene; elastica: the tissue on the elastica World) or a path (default "
                                   "scene_rod.yaml, the independent world)")
    p.add_argument("--console", action="store_true", help="also start the operator's web console "
                                                           "(ctr_console console_node, http://127.0.0.1:8090/) "
                                                           "and an operator's page on it (headless chromium)")
    p.add_argument("--no-page", action="store_true", help="with --console: no browser page on the console")
    p.add_argument("--screenshot", type=Path, help="with --console: the page's picture in ADVANCE also here "
                                                   "(always in the run folder as console.png)")
    return p.parse_args(sys.argv[1:] if argv is None else argv)


@dataclass
class _Live:
    """What the live run leaves for the analysis: the recorder (None when it never started), the monitor, the
    failure (None: none), the nodes' exit codes, the CPU meter and each node's CPU share over the procedure, and
    the machine's speed (ctr_common.proc.reference_work_s [s]) before the suite started and after it stopped."""

    recorder: Any = None
    monitor: Optional[Monitor] = None
    failure: Optional[str] = None
    codes: Any = None
    cpu: Any = None
    cpu_shares: Optional[dict] = None
    browser: Any = None          # the operator's page on the console (subprocess.Popen of ctr_console.browser)
    browser_cpu: Any = None      # its CpuMeter (the browser with its renderer processes)
    speed: dict = field(default_factory=dict)


def _run_live(a, scene: Path, run_dir: Path) -> _Live:
    """Start the suite (every node its own process, the scripted joystick waiting for joystick/start) and the
    recorder, play the procedure to its end (_play_procedure), stop everything; a RuntimeError or
    FileNotFoundError on the way is the run's failure."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from ctr_common.node_util import init_rclpy
    from ctr_common.proc import CpuMeter, reference_work_s

    # Every process joins the graph before the procedure starts: the recorder first, then the whole suite with the
    # scripted joystick waiting for joystick/start: a participant that joins while the robot moves can stall a DDS
    # writer for hundreds of milliseconds (docs/timing.md), and no discovery traffic should meet the procedure.
    speed = {"start": reference_work_s()}   # the machine's speed before the suite starts, and after it stopped
    print(f"[demo] scene {scene}", flush=True)
    nodes = CONFIGS["sim"] + ([CONSOLE] if a.console else [])
    suite = Suite(nodes, a.params or default_params_file(), run_dir / "logs",
                  extra_parameters={JOYSTICK.name: {"wait_for_start": True, "scene_yaml": str(scene)},
                                    "ctr_microscope": {"scene_yaml": str(scene)}})
    init_rclpy()
    node = Node("ctr_demo")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)],
                               daemon=True)
    live = _Live(cpu=CpuMeter(), speed=speed)
    try:
        from std_srvs.srv import Trigger

        live.recorder = _recorder(node, run_dir, a.no_record_images)
        live.monitor = Monitor(node)
        start_joystick = node.create_client(Trigger, "joystick/start")
        spinner.start()
        suite.start()
        _start_procedure(suite, node, start_joystick, Trigger)
        if a.console and not a.no_page:
            live.browser = _open_page(a, run_dir)
        live.failure = _play_procedure(suite, live, a.timeout)
    except (RuntimeError, FileNotFoundError) as exc:
        live.failure = str(exc)
    finally:
        # the spinner first: destroying the recorder's subscriptions while another thread waits on them raised
        # rclpy's InvalidHandle in the spinner ("destruction was requested"), printed at the end of a demo
        stop.set()
        if spinner.is_alive():
            spinner.join(timeout=2)
        if live.recorder is not None:
            live.recorder.close()
        node.destroy_node()
        rclpy.shutdown()
        _close_page(live, a, run_dir)
        live.codes = suite.stop()
        speed["end"] = reference_work_s()
    return live


def _recorder(node, run_dir: Path, no_record_images: bool):
    """The recorder of every topic into run_dir/bag.

    The 1 kHz streams and sim/true_js come from the real-time nodes' record taps (suite.yaml record_tap; shared
    memory, no DDS reader for their writers to serve); if a tap is missing, best effort on the 1 kHz streams (no
    acknowledgements for their writers to process), with 5 s of reader history for them, and its take thread at
    normal priority: at nice 10 beside two busy processes it fell more than the 1 s history behind and the bag
    lost most of both streams.  measured_js/throttled is left out: the driver's decimated copy of measured_js
    (every 10th sample, for the 10 Hz nodes), which the bag holds whole; one reader fewer on the driver."""
    from ctr_common.bag import Recorder

    return Recorder(node, run_dir / "bag", all_topics=True,
                    exclude=r"image_raw|overlay|measured_js/throttled" if no_record_images
                    else r"measured_js/throttled",
                    best_effort_topics=("measured_js", "servo_jv"),
                    depths={"measured_js": 5000, "servo_jv": 5000, "sim/true_js": 2000},
                    tap_topics=("measured_js", "servo_jv", "sim/true_js"))


def _open_page(a, run_dir: Path):
    """The operator's page on the console (ctr_console.browser in its own process, log in run_dir/logs): it streams
    the live view through the procedure and saves the page in ADVANCE to run_dir/console.png."""
    import subprocess

    import yaml

    with open(a.params or default_params_file(), encoding="utf-8") as fh:    # the console's port in the suite
        port = int(((yaml.safe_load(fh) or {}).get(CONSOLE.name) or {}).get("ros__parameters", {}).get("port", 8090))
    log = open(run_dir / "logs" / "browser.log", "w", encoding="utf-8")   # noqa: SIM115 - closed by _close_page
    proc = subprocess.Popen([sys.executable, "-m", "ctr_console.browser", "--url", f"http://127.0.0.1:{port}/",
                             "--screenshot", str(run_dir / "console.png"), "--mode", "ADVANCE"],
                            stdout=log, stderr=subprocess.STDOUT)
    proc.log = log
    print(f"[demo] an operator's page on the console (http://127.0.0.1:{port}/, headless chromium)", flush=True)
    return proc


def _close_page(live: _Live, a, run_dir: Path) -> None:
    """Close the page (SIGTERM, then SIGKILL after 10 s), report its CPU and copy its picture to --screenshot."""
    proc = live.browser
    if proc is None:
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10.0)
        except Exception:  # noqa: BLE001 - subprocess.TimeoutExpired: the page did not close; kill it
            proc.kill()
            proc.wait()
    proc.log.close()
    shot = run_dir / "console.png"
    if proc.returncode == 2:
        print(f"[demo] no page on the console: {(run_dir / 'logs' / 'browser.log').read_text().strip()}",
              file=sys.stderr, flush=True)
    elif shot.exists():
        print(f"[demo] the console in ADVANCE: {shot}", flush=True)
        if a.screenshot is not None:
            import shutil

            shutil.copyfile(shot, a.screenshot)
            print(f"[demo] copied to {a.screenshot}", flush=True)
    else:
        print("[demo] the page took no picture of the console in ADVANCE (logs/browser.log)", file=sys.stderr,
              flush=True)


def _start_procedure(suite, node, start_joystick, trigger) -> None:
    """Wait until every node is up and connected, let them settle (first frames, first estimates) for 2 s, then
    start the scripted joystick (joystick/start); RuntimeError when it offers no service or refuses."""
    took = wait_connected(suite.nodes, suite, 60.0, node=node)
    print(f"[demo] {len(suite.nodes)} nodes up and connected in {took:.1f} s; recording every topic", flush=True)
    time.sleep(2.0)  # let every node settle (first frames, first estimates) before the procedure starts
    if not start_joystick.wait_for_service(timeout_sec=10.0):
        raise RuntimeError("the scripted joystick offers no joystick/start service")
    answer = start_joystick.call_async(trigger.Request())
    t_call = time.monotonic()
    while not answer.done() and time.monotonic() - t_call < 10.0:
        time.sleep(0.01)
    if not (answer.done() and answer.result().success):
        raise RuntimeError(f"joystick/start was not accepted: {answer.result() if answer.done() else 'no answer'}")


def _play_procedure(suite, live: _Live, timeout: float) -> Optional[str]:
    """Watch the procedure until the scripted joystick finishes (the failure: None), a node dies or ``timeout``
    [s] passes (the failure says which); progress printed every 2 s, each node's CPU (/proc) over the procedure
    measured, the demo's own process (recorder and monitor) among them."""
    cpu, monitor = live.cpu, live.monitor
    joy = next(pr for pr in suite.procs if pr.executable == JOYSTICK.executable)
    cpu.start({**{spec.name: pr.pid for spec, pr in zip(suite.nodes, suite.procs)},
               "demo (recorder, monitor)": os.getpid()})
    if live.browser is not None:     # sampled at the start and the end only (a whole /proc scan each)
        from ctr_common.proc import CpuMeter

        live.browser_cpu = CpuMeter(tree=True)
        live.browser_cpu.start({"browser": live.browser.pid})
    t0 = time.monotonic()
    last_print = 0.0
    while True:
        time.sleep(0.1)
        cpu.sample()
        t = time.monotonic() - t0
        if t - last_print >= 2.0:
            print(monitor.line(t), flush=True)
            last_print = t
        dead = [(pr, rc) for pr, rc in suite.dead() if pr is not joy]
        if dead:
            return "; ".join(f"{pr.executable} exited with code {rc}" for pr, rc in dead)
        if joy.popen.poll() is not None:
            print(f"[demo] joystick script finished at t={t:.1f} s", flush=True)
            live.cpu_shares = cpu.stop()
            if live.browser_cpu is not None:
                live.browser_cpu.stop()
            time.sleep(1.0)
            return None
        if t > timeout:
            return f"procedure did not finish within {timeout:.0f} s"


def _summarise(live: _Live, run_dir: Path, scene: Path, blocked: bool, no_record_images: bool,
               t_wall0: float) -> tuple:
    """(the run, summary.json's content, the vessel direction x_T or None) from the bag (ctr_sim.report.metrics,
    the frames at the first mode changes), the over-force figures in the blocked scene, and the live run's own
    record: the nodes' exit codes, the messages the recorder lost (an incomplete bag: the stent's delivery as the
    live run saw it), CPU shares, the machine's speed, the design topics without messages."""
    from ctr_sim import report

    monitor, recorder = live.monitor, live.recorder
    print("[demo] analysing the bag ...", flush=True)
    frame_times = [t for t, _ in monitor.mode_changes][:4] + [monitor.mode_changes[-1][0] + 1.0] \
        if monitor.mode_changes else None
    run = report.load_run(run_dir / "bag", frame_times=frame_times)
    x_t = _vessel_direction(scene)
    summary = report.metrics(run, vessel_direction=x_t, wall_time_s=time.monotonic() - t_wall0)
    summary["scene"] = str(scene)
    if blocked:
        from ctr_control.core import CoreParams

        from ctr_control.supervisor import JointLimits
        from ctr_kinematics.stent_robot import default_robot_yaml

        # the controller node's own limits and feed-force model (its core_config default; suite.yaml sets none)
        core = CoreParams.from_yaml(config_file("ctr_control", "controller.yaml"))
        sup = core.supervisor
        a_max = JointLimits.from_yaml(str(default_robot_yaml())).a_max[JOINT_NAMES.index("guide_wire")]
        summary.update(report.overforce_summary(run, sup.force_limit, sup.force_z, core.feed_force, a_max))
    summary["node_exit_codes"] = live.codes
    # the record: what the recorder never received, per topic (the publishers' sequence numbers); an incomplete bag
    # is reported as such, and the procedure's outcome then comes from the live run, not from the bag
    lost = recorder.lost()
    summary["bag_messages_lost"] = lost
    summary["bag_complete"] = not any(lost.values())
    live_delivered = str(monitor.live("microscope", "stent_delivered", "")).lower()
    if live_delivered in ("true", "false"):
        summary["stent_delivered_live"] = live_delivered == "true"
        if not summary["bag_complete"]:
            summary["stent_delivered"] = summary["stent_delivered_live"]
    if live.cpu_shares is not None:
        summary["cpu_share"] = {k: round(v, 4) for k, v in live.cpu_shares.items()}
        summary["cpu_share_total"] = round(live.cpu.total, 4)
    if live.browser_cpu is not None and live.browser_cpu.wall_s == live.browser_cpu.wall_s:
        summary["cpu_share_browser"] = round(live.browser_cpu.total, 4)   # beside the suite, not in its total
    if (run_dir / "console.png").exists():
        summary["console_screenshot"] = str(run_dir / "console.png")
    summary["cpu_reference_work_s"] = {k: round(v, 5) for k, v in live.speed.items()}
    summary.update(_at_budget_speed(summary))
    empty = report.empty_design_topics(run_dir / "bag", images=not no_record_images)
    if not summary["bag_complete"]:
        print(f"[demo] the record is INCOMPLETE: messages lost {({t: n for t, n in lost.items() if n})}",
              file=sys.stderr, flush=True)
    summary["bag_topics_without_messages"] = empty
    return run, summary, x_t


def _at_budget_speed(summary: dict) -> dict:
    """The run's CPU shares and perception latencies stated at the speed of the core the budgets were set on:
    ``speed_factor`` (this run's reference work over ctr_common.proc.BUDGET_REFERENCE_WORK_S [1]),
    ``cpu_share_at_budget_speed`` (each node's share and ``total`` [cores]) and
    ``latency_p95_at_budget_speed_s`` (image stamp to observation and to force estimate arrival [s]), each figure
    divided by the factor.  Empty when the run has no finite reference."""
    from ctr_common.proc import speed_factor

    f = speed_factor((summary.get("cpu_reference_work_s") or {}).values())
    if not f == f:
        return {}
    out = {"speed_factor": round(f, 3)}
    if summary.get("cpu_share"):
        shares = {k: round(v / f, 4) for k, v in summary["cpu_share"].items() if v == v}
        shares["total"] = round(summary.get("cpu_share_total", float("nan")) / f, 4)
        out["cpu_share_at_budget_speed"] = shares
    chain = summary.get("latency_chain_s") or {}
    lat = {k: round(chain[k]["p95"] / f, 5) for k in ("image_to_observation_arrival", "image_to_force_arrival")
           if k in chain and chain[k].get("p95") == chain[k].get("p95")}
    if lat:
        out["latency_p95_at_budget_speed_s"] = lat
    return out


def _verdict(summary: dict, failure: Optional[str], blocked: bool) -> Optional[str]:
    """The run's failure (None: none), each new one printed: the live run's, else a design topic without
    messages, in the over-force scene a bound that never reached the force limit, a feed that stopped more than
    OVERFORCE_STOP_CYCLES control cycles after it, or a true load of OVERFORCE_TRUE_BOUND or more, and a scripted
    operator who gave up (but in the over-force scene, where the stent cannot reach its target)."""
    empty = summary["bag_topics_without_messages"]
    if empty and not failure:
        failure = f"the bag holds no message of {', '.join(empty)}"
        print(f"[demo] FAILED: {failure}", file=sys.stderr, flush=True)
    if blocked and not failure:
        cycles, true_max = summary.get("overforce_stop_cycles"), summary.get("overforce_true_max_n", float("nan"))
        if not summary.get("overforce_crossings"):
            failure = "over-force scene: the estimate's bound never reached the force limit in ADVANCE"
        elif cycles is None or cycles > OVERFORCE_STOP_CYCLES:
            failure = f"over-force scene: the feed stopped {cycles} cycles after the bound's crossing"
        if not true_max < OVERFORCE_TRUE_BOUND:
            failure = (f"{failure + '; ' if failure else 'over-force scene: '}the true load reached "
                       f"{true_max * 1e3:.1f} mN (>= {OVERFORCE_TRUE_BOUND * 1e3:g} mN)")
        if failure:
            print(f"[demo] FAILED: {failure}", file=sys.stderr, flush=True)
    if summary.get("operator_gave_up") and not failure:
        if blocked:   # the obstacle holds the wire short of the stent's target: the scene's expected end
            print(f"[demo] over-force scene: the operator stopped waiting, as expected here "
                  f"({summary['operator_gave_up']})", flush=True)
        else:
            failure = f"the scripted operator gave up: {summary['operator_gave_up']}"
            print(f"[demo] FAILED: {failure}", file=sys.stderr, flush=True)
    return failure


def _print_table(summary: dict, blocked: bool) -> None:
    """The summary table on the terminal: the headline figures (the over-force ones in the blocked scene)."""
    keys = ["stent_delivered", "bag_complete", "cpu_share_total", "speed_factor", "duration_s",
            "mode_orient_tip_drift_m", "mode_advance_lateral_error_m", "mode_advance_stage_travel_m",
            "vision_tip_angle_rms_rad", "vision_tip_angle_rms_all_rad", "vision_exit_angle_rms_rad",
            "vision_tip_position_rms_m",
            "force_magnitude_error_p95_rel",
            "control_rate_hz", "control_period_p99_s", "max_tip_force_n"]
    if blocked:
        keys += ["overforce_crossing_t_s", "overforce_crossing_bound_n", "overforce_stop_cycles",
                 "overforce_true_max_n", "overforce_reason"]
    print("\n  figure                           value")
    print("  -------------------------------  ------------")
    for k in keys:
        v = summary.get(k)
        print(f"  {k:31s}  {v:.6g}" if isinstance(v, float) else f"  {k:31s}  {v}")


if __name__ == "__main__":
    sys.exit(main())
