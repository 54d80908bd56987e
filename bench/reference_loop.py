"""The machine's floor for a 1 kHz loop: the compiled RtLoop of the suite's real-time nodes with an EMPTY tick, in
a process of its own, at the controller's SCHED_FIFO priority (bench/soak.py and bench_control.py run it beside
the suite, same run).

    python bench/reference_loop.py --seconds 60 [--priority 20] [--cpu 1] --out reference.json

The loop is the one the controller and the simulated driver tick on (ctr_common/include/ctr_common/rt.hpp: the
same clock_nanosleep on absolute CLOCK_MONOTONIC deadlines, same thread priority), with nothing to do: a window,
a late period or a gap it shows is one no loop inside this VM could have avoided (the vCPU was not running it, or
the kernel did not switch to it).  The file holds ctr_common.rt.whole_run's figures (JSON) and the 1 s windows'
(rate, p99) every 20 ms; the last line on stdout sums them up.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ctr_common.deadline import window_stats
from ctr_common.rt import whole_run


def within_share(rates) -> float:
    """The share [%] of 1 s windows whose rate [Hz] is within 0.1 % of 1 kHz."""
    return 100.0 * float(np.mean(np.abs(np.asarray(rates, dtype=float) - 1000.0) <= 1.0))


def summary(what: str, w) -> str:
    """One line on (rate [Hz], period p99 [s]) 1 s windows, w (N, 2): the share of windows within 0.1 % of 1 kHz,
    with the extremes."""
    w = np.asarray(w, float).reshape(-1, 2)
    if not len(w):
        return f"{what}: no windows"
    return (f"{what} {len(w)} 1 s windows (50 Hz): loop rate within 0.1 % of 1 kHz in {within_share(w[:, 0]):.2f} %, "
            f"min {w[:, 0].min():.1f} Hz, median {np.median(w[:, 0]):.1f} Hz; period p99 median "
            f"{np.median(w[:, 1]) * 1e3:.3f} ms, max {w[:, 1].max() * 1e3:.3f} ms")


def run_text(what: str, r: dict) -> str:
    """One line of whole_run figures."""
    return (f"{what}: {r['rate_hz']:.3f} Hz over {r['seconds']:.1f} s, late periods (> 1.1 ms) {r['late_periods']}, "
            f"p99 {r['p99_s'] * 1e3:.3f} ms, max {r['max_s'] * 1e3:.2f} ms, gaps > 5 ms {len(r['gaps'])}")


class Reference:
    """This script as a process beside a measured run: ``Reference(seconds, priority, log_dir, cpu)`` starts it (cpu:
    the CPU to run on, that of the loops it is the reference for; None: any),
    ``result(timeout)`` waits for it: (whole_run dict or None, summary text)."""

    def __init__(self, seconds: float, priority: int, log_dir: Path, cpu: int | None = None):
        self.priority = int(priority)
        self.cpu = cpu
        self.out = Path(log_dir) / "reference.json"
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.out.unlink(missing_ok=True)
        cmd = [sys.executable, __file__, "--seconds", f"{seconds:.1f}", "--priority", str(self.priority),
               "--out", str(self.out)]
        if cpu is not None:
            cmd += ["--cpu", str(int(cpu))]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)

    def result(self, timeout: float):
        try:
            text = self.proc.communicate(timeout=timeout)[0].strip()
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return None, "reference loop: no result (it did not end in time)"
        if not self.out.is_file():
            return None, f"reference loop: no result ({text or 'no output'})"
        doc = json.loads(self.out.read_text())
        where = "" if self.cpu is None else f", CPU {self.cpu}"
        what = f"reference loop (compiled, empty tick, SCHED_FIFO {self.priority}{where}, same run)"
        return doc["run"], f"{summary(what, doc['windows'])}\n  {run_text(what, doc['run'])}"


def main(argv=None) -> int:
    from ctr_control._core import ReferenceLoop

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seconds", type=float, required=True, help="run time [s]")
    ap.add_argument("--priority", type=int, default=20, help="SCHED_FIFO priority [1-99], 0 = normal")
    ap.add_argument("--out", type=Path, required=True, help="where to save the figures (.json)")
    ap.add_argument("--cpu", type=int, default=None,
                    help="run on this CPU only (the CPU of the loops it is the reference for); default: any")
    a = ap.parse_args(argv)
    if a.cpu is not None:
        os.sched_setaffinity(0, {a.cpu})
    if not a.seconds > 2.0:
        ap.error("--seconds must be > 2")
    loop = ReferenceLoop()
    loop.start(0.001, a.priority)
    windows = []
    t_end = time.monotonic() + a.seconds
    while time.monotonic() < t_end:   # every 20 ms, the last second's window, as controller/state reports it
        time.sleep(0.02)
        st = loop.loop_stats(1.0)
        windows.append(window_stats(st["times"], st["now"], 1.0))
    stats = loop.loop_stats(1.0)
    loop.stop()
    run = whole_run(stats)
    a.out.write_text(json.dumps({"run": run, "windows": windows[50:], "realtime": stats["realtime"]}))
    print(f"reference loop: {stats['realtime']}; {run_text('whole run', run)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
