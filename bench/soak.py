"""Soak of the whole simulated suite (issue 9; `make soak`, not in CI): memory growth, missed control deadlines,
dropped messages.

    python bench/soak.py [--minutes 10] [--sample-s 10] [--params FILE]

Starts the bringup's "sim" configuration (ctr_sim.bringup.Suite, share/ctr_sim/config/suite.yaml) with the
scripted joystick looping (loop: true, exit_when_done: false), in a ROS_DOMAIN_ID of its own (reserved like a test
session's, ctr_common.testing.isolate_session).  Every --sample-s seconds it prints, per node: RSS [MB] (VmRSS of
/proc/<pid>/status) and
the total of its '<topic>.dropped' diagnostics counters; for the controller: loop rate [Hz] and period p99 [ms]
(controller/state) and its late_ticks (diagnostics: periods skipped because a tick came more than a period late,
i.e. a control period longer than 2 ms).  The probe subscribes only what it reports (controller/state at 50 Hz,
diagnostics): a 1 kHz servo_jv subscriber here would cost a sizeable share of the 2 cores, load the suite does not
carry, and would see its own losses as gaps.  Beside the suite it runs bench/reference_loop.py, an empty 1 kHz loop at
SCHED_FIFO 30: the windows no loop in this VM could keep, measured in the same run.
At the end: a table of memory growth per node (MB and %/min, from a least-squares line over the samples after the
first minute), missed control deadlines (> 2 ms) and dropped messages per node.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np


def rss_mb(pid: int) -> float:
    """Resident set size [MB] of a process (VmRSS of /proc/<pid>/status); nan when gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def steal_ticks() -> list[int]:
    """Per-CPU steal time [USER_HZ ticks, 10 ms here] from /proc/stat: time the hypervisor ran something else
    while this VM's vCPU wanted to run. A loop thread on a vCPU the host has descheduled stands still whatever
    its priority (traced: a 100 ms controller stall with 10 steal ticks on its vCPU)."""
    with open("/proc/stat", encoding="ascii") as fh:
        return [int(line.split()[8]) for line in fh if line.startswith("cpu") and line[3].isdigit()]


class StealMonitor(threading.Thread):
    """Samples steal_ticks() every 20 ms; ``summary()``: total steal per CPU [ms] and the bursts of at least 50 ms
    of steal within 100 ms on a CPU (a stall no scheduling setting inside the VM can prevent)."""

    def __init__(self):
        super().__init__(daemon=True, name="steal-monitor")
        self.samples: list = []
        self.stop = threading.Event()

    def run(self):
        while not self.stop.wait(0.02):
            self.samples.append((time.monotonic(), steal_ticks()))

    def summary(self) -> str:
        if len(self.samples) < 2:
            return "no steal samples"
        tick_ms = 1000.0 / os.sysconf("SC_CLK_TCK")
        total = [(b - a) * tick_ms for a, b in zip(self.samples[0][1], self.samples[-1][1])]
        t = np.array([x[0] for x in self.samples])
        v = np.array([x[1] for x in self.samples], float) * tick_ms
        j = np.searchsorted(t, t + 0.1)                    # the sample 100 ms later
        ok = j < len(t)
        hit = np.max(v[j[ok]] - v[ok], axis=1) >= 50.0 if ok.any() else np.zeros(0, bool)
        bursts = int(np.sum(hit[1:] & ~hit[:-1]) + (hit[0] if len(hit) else 0))   # runs of such windows
        return (f"hypervisor steal per CPU {', '.join(f'{x:.0f}' for x in total)} ms over {t[-1] - t[0]:.0f} s; "
                f"bursts of >= 50 ms steal within 100 ms on a CPU: {bursts}")


def growth(t_s, mb):
    """(growth [MB] over the run from a least-squares line, slope [%/min] of the first value)."""
    t, m = np.asarray(t_s, float), np.asarray(mb, float)
    ok = np.isfinite(m)
    t, m = t[ok], m[ok]
    if len(t) < 2 or t[-1] <= t[0]:
        return float("nan"), float("nan")
    slope = np.polyfit(t, m, 1)[0]                      # MB/s
    return float(slope * (t[-1] - t[0])), float(100.0 * slope * 60.0 / m[0])


def _loop_cpu(params) -> int | None:
    """The CPU the controller's compiled threads are pinned to in the suite's parameters (realtime_cpu; None: any)."""
    import yaml

    with open(params, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh) or {}
    cpu = ((doc.get("ctr_controller") or {}).get("ros__parameters") or {}).get("realtime_cpu", -1)
    return int(cpu) if isinstance(cpu, int) and cpu >= 0 else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--sample-s", type=float, default=10.0)
    ap.add_argument("--params", type=Path, help="suite parameters file (default: share/ctr_sim/config/suite.yaml)")
    ap.add_argument("--log-dir", type=Path, default=Path("build/soak_logs"))
    ap.add_argument("--reference-priority", type=int, default=20,
                    help="SCHED_FIFO priority of the empty reference loop (the controller's)")
    ap.add_argument("--kill", action="store_true",
                    help="SIGKILL two participants mid-run: a reader of the 1 kHz streams (at 1/3) and the scripted "
                         "joystick (at 2/3); the loops' longest period must stay at most 5 ms")
    a = ap.parse_args(argv)
    if not (a.minutes > 0 and a.sample_s > 0):
        ap.error("--minutes and --sample-s must be > 0")
    from ctr_common.testing import isolate_session

    isolate_session()

    import rclpy
    from ctr_msgs.msg import ControllerState
    from rclpy.node import Node

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import fuzz_messages as fm
    import reference_loop
    from ctr_common.node_util import LATCHED_QOS, init_rclpy
    from ctr_sim.bringup import CONFIGS, Suite, default_params_file, wait_connected

    nodes = CONFIGS["sim"]
    suite = Suite(nodes, a.params or default_params_file(), a.log_dir,
                  extra_parameters={"ctr_joystick": {"loop": True, "exit_when_done": False}})
    print(f"[soak] ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, {a.minutes:g} min, logs in {a.log_dir}/", flush=True)
    suite.start()
    init_rclpy()
    probe = Node("ctr_soak")
    try:
        took = wait_connected(nodes, suite, 90.0)
        print(f"[soak] graph connected in {took:.1f} s", flush=True)
        diag = fm.DiagnosticsMonitor(probe)
        last_state: list = []
        windows: list = []  # (loop_rate [Hz], loop_period_p99 [s]) of every controller/state (1 s windows, 50 Hz)

        def on_state(m):
            last_state[:] = [m]
            windows.append((m.loop_rate, m.loop_period_p99))

        probe.create_subscription(ControllerState, "controller/state", on_state, LATCHED_QOS)
        stop = threading.Event()
        ex = rclpy.executors.SingleThreadedExecutor()
        ex.add_node(probe)
        spin = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)],
                                daemon=True)
        spin.start()
        steal = StealMonitor()
        steal.start()
        # the machine's floor, same run: an empty 1 kHz loop at the controller's priority on the CPU the two 1 kHz
        # loops run on (suite.yaml realtime_cpu; bench/reference_loop.py), so that it meets what they meet there:
        # the interrupts and softirqs of that CPU and the FIFO threads pinned beside them
        ref = reference_loop.Reference(a.minutes * 60.0, a.reference_priority, a.log_dir,
                                       _loop_cpu(a.params or default_params_file()))
        # the loops' whole-run figures as the reference starts: the criterion compares the same interval
        diag.count = 0
        t_wait = time.monotonic()
        while diag.count < 4 and time.monotonic() - t_wait < 3.0:
            time.sleep(0.1)
        loops_start = {n: dict(diag.latest.get(f"/{n}", {})) for n in ("ctr_controller", "ctr_driver")}
        procs = {n.name: p for n, p in zip(nodes, suite.procs)}
        samples = {n: [] for n in procs}
        times, rows = [], []
        t0 = time.monotonic()
        t_end = t0 + a.minutes * 60.0
        kills = []   # (time [monotonic s], what) of the participants SIGKILLed
        reader = None
        if a.kill:
            from ctr_common.launch import start_node

            reader = start_node("ctr_common", "bag", extra_args=["record", "-o", str(a.log_dir / "kill_reader_bag"),
                                                                 "/measured_js", "/servo_jv"], log_dir=a.log_dir)
            import shutil

            shutil.rmtree(a.log_dir / "kill_reader_bag", ignore_errors=True)
        hdr = "  ".join(f"{n[4:]:>11}" for n in procs)
        print(f"{'t [s]':>6}  RSS [MB]: {hdr} | ctrl Hz  p99 ms  late  drops", flush=True)
        while time.monotonic() < t_end:
            time.sleep(min(a.sample_s, max(0.0, t_end - time.monotonic())))
            now = time.monotonic()
            if a.kill and reader is not None and now - t0 >= a.minutes * 20.0:
                reader.popen.kill()
                kills.append((now, "a reader of measured_js and servo_jv (bag record)"))
                print(f"[soak] SIGKILL the 1 kHz reader at t={now - t0:.1f} s", flush=True)
                reader = None
            if a.kill and not any("joystick" in k for _, k in kills) and now - t0 >= a.minutes * 40.0:
                procs["ctr_joystick"].popen.kill()
                kills.append((now, "the scripted joystick"))
                print(f"[soak] SIGKILL the joystick at t={now - t0:.1f} s", flush=True)
            dead = [(p, rc) for p, rc in suite.dead() if not (a.kill and p.executable == "joystick_node")]
            if dead:
                print(f"[soak] node(s) died: {[(p.executable, rc) for p, rc in dead]}", flush=True)
                break
            t = time.monotonic() - t0
            times.append(t)
            for n, p in procs.items():
                samples[n].append(rss_mb(p.pid))
            st = last_state[-1] if last_state else None
            drops = {n: sum(int(float(v)) for k, v in diag.latest.get(f"/{n}", {}).items() if k.endswith(".dropped"))
                     for n in procs}
            late = int(diag.value("/ctr_controller", "late_ticks"))
            rows.append((t, st.loop_rate if st else float("nan"), st.loop_period_p99 if st else float("nan"),
                         late, drops))
            mem = "  ".join(f"{samples[n][-1]:>11.1f}" for n in procs)
            print(f"{t:>6.0f}            {mem} | {rows[-1][1]:7.1f} {rows[-1][2] * 1e3:7.3f} {late:5d} "
                  f"{sum(drops.values())}", flush=True)
        stop.set()
        spin.join(2.0)
        steal.stop.set()
        ref_run, ref_lines = ref.result(timeout=max(0.0, t_end - time.monotonic()) + 30.0)
        loops = {n: diag.latest.get(f"/{n}", {}) for n in ("ctr_controller", "ctr_driver")}
    finally:
        codes = suite.stop()
        probe.destroy_node()
        rclpy.shutdown()
    if not rows:
        print("[soak] no samples", flush=True)
        return 1
    tt = np.asarray(times)
    keep = tt >= min(60.0, tt[-1] / 2)      # after the first minute (start-up allocations)
    print(f"\n[soak] summary over {times[-1]:.0f} s (exit codes {codes})")
    print(f"{'node':<16}{'RSS start MB':>13}{'RSS end MB':>12}{'growth MB':>11}{'%/min':>8}{'dropped':>9}")
    for n in procs:
        g, pct = growth(tt[keep], np.asarray(samples[n])[keep])
        print(f"{n:<16}{samples[n][0]:>13.1f}{samples[n][-1]:>12.1f}{g:>11.2f}{pct:>8.3f}{rows[-1][4][n]:>9d}")
    rates = np.array([r[1] for r in rows])
    p99 = np.array([r[2] for r in rows])
    print(f"controller loop rate min {np.nanmin(rates):.1f} Hz, median {np.nanmedian(rates):.1f} Hz; period p99 "
          f"max {np.nanmax(p99) * 1e3:.3f} ms; missed deadlines (> 2 ms): late_ticks {rows[-1][3]} (controller "
          f"diagnostics)")
    print(reference_loop.summary("controller/state, all", np.array(windows[50:], float).reshape(-1, 2)))
    print(ref_lines)
    print(steal.summary())
    return report_criterion(loops, ref_run, kills, loops_start)


def report_criterion(loops: dict, ref_run, kills, loops_start=None) -> int:
    """Print the loop criterion (ctr_common.rt.loop_criterion) of the controller's and the driver's compiled loops
    against the reference loop of the same run, and, after SIGKILLs, each loop's longest period around them
    (at most 5 ms); 0 when everything holds."""
    from ctr_common.rt import between, loop_criterion, whole_run_from_values

    from reference_loop import run_text

    ok = True
    if ref_run is None:
        print("[soak] the loop criterion cannot be judged: no reference loop result")
        return 1
    for name, values in loops.items():
        if "loop_run.rate_hz" not in values:
            print(f"[soak] {name}: no whole-run loop figures in its diagnostics")
            ok = False
            continue
        run = whole_run_from_values(values)
        start = (loops_start or {}).get(name, {})
        if "loop_run.rate_hz" in start:   # the interval the reference ran (its start: the nodes' last status then)
            run = between(whole_run_from_values(start), run)
        print(run_text(f"{name} loop", run))
        crit = loop_criterion(run, ref_run)
        for point, (holds, text) in crit.items():
            print(f"  {'ok ' if holds else 'NO '} {point:5s} {text}")
        ok = ok and crit["all"][0]
        for t_kill, what in kills:
            near = [g for t, g in run["gaps"] if t_kill - 0.5 <= t <= t_kill + 3.0]
            worst = max(near, default=0.0)
            print(f"  {'ok ' if worst <= 0.005 else 'NO '} kill  {what} SIGKILLed: longest gap over 5 ms in the 3 s "
                  f"after it {worst * 1e3:.2f} ms (none: {not near})")
            ok = ok and worst <= 0.005
    return 0 if ok else 2


if __name__ == "__main__":
    sys.exit(main())
