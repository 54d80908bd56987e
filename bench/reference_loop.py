"""The machine's floor for a 1 kHz loop: ctr_common.deadline.DeadlineLoop with an EMPTY tick, in a process of its
own, under SCHED_FIFO above the suite's loops (bench/soak.py runs it beside the suite, same run).

    python bench/reference_loop.py --seconds 60 [--priority 30] --out windows.npy

It keeps every tick's time and, at the end, computes the achieved rate [Hz] and the period p99 [s] over 1 s
windows every 20 ms (as controller/state, 50 Hz) with the estimator the controller publishes
(ctr_common.deadline.window_stats).  Threads: the main thread only sleeps, so the loop thread never waits for the
GIL (sampling stats() from it every 20 ms, a normal-priority thread the suite's FIFO threads preempt while it held
the GIL, cost the loop 316 late ticks a minute).  A window this loop misses (it does no work,
holds no lock, shares no GIL and outranks every thread of the suite) is one no loop inside this VM could have
kept: the vCPU was not running it (hypervisor steal) or the kernel did not switch to it.  The file holds an
(N, 2) array of (rate, p99) after the first second; the last line on stdout gives late ticks and the maximum
period [ms].
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ctr_common.deadline import DeadlineLoop, window_stats


def within_share(rates) -> float:
    """Issue 7's rate criterion: the share [%] of 1 s windows whose rate [Hz] is within 0.1 % of 1 kHz."""
    return 100.0 * float(np.mean(np.abs(np.asarray(rates, dtype=float) - 1000.0) <= 1.0))


def summary(what: str, w) -> str:
    """One line on (rate [Hz], period p99 [s]) 1 s windows, w (N, 2): issue 7's criteria (rate within 0.1 % of
    1 kHz, p99 <= 1.25 ms) as the share of windows meeting them, with the extremes."""
    if not len(w):
        return f"{what}: no windows"
    return (f"{what} {len(w)} 1 s windows (50 Hz): loop rate within 0.1 % of 1 kHz in {within_share(w[:, 0]):.2f} %, "
            f"min {w[:, 0].min():.1f} Hz, median {np.median(w[:, 0]):.1f} Hz; period p99 median "
            f"{np.median(w[:, 1]) * 1e3:.3f} ms, max {w[:, 1].max() * 1e3:.3f} ms (issue 7: <= 1.25 ms)")


class Reference:
    """This script as a process beside a measured run: ``Reference(seconds, priority, log_dir)`` starts it,
    ``result(timeout)`` waits for it and gives its summary lines (``summary`` plus the late ticks)."""

    def __init__(self, seconds: float, priority: int, log_dir: Path):
        self.priority = int(priority)
        self.out = Path(log_dir) / "reference_windows.npy"
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.out.unlink(missing_ok=True)
        self.proc = subprocess.Popen([sys.executable, __file__, "--seconds", f"{seconds:.1f}", "--priority",
                                      str(self.priority), "--out", str(self.out)], stdout=subprocess.PIPE, text=True)

    def result(self, timeout: float) -> str:
        try:
            text = self.proc.communicate(timeout=timeout)[0].strip()
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return "reference loop: no result (it did not end in time)"
        if not self.out.is_file():
            return f"reference loop: no result ({text or 'no output'})"
        what = f"reference loop (empty tick, SCHED_FIFO {self.priority}, same run), all"
        return f"{summary(what, np.load(self.out))}\n  {text}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seconds", type=float, required=True, help="run time [s]")
    ap.add_argument("--priority", type=int, default=30, help="SCHED_FIFO priority [1-99], 0 = normal")
    ap.add_argument("--out", type=Path, required=True, help="where to save the (rate, p99) windows (.npy)")
    a = ap.parse_args(argv)
    if not a.seconds > 2.0:
        ap.error("--seconds must be > 2")
    times: list[float] = []
    tick = lambda n: times.append(time.perf_counter())  # noqa: E731 - the empty tick: its time only
    loop = DeadlineLoop(0.001, tick, name="reference-1kHz", realtime_priority=a.priority or None)
    loop.start()
    time.sleep(a.seconds)  # no other Python thread runs meanwhile (no GIL to wait for: "Threads" in the doc)
    loop.stop()
    t = np.asarray(times)
    ends = np.arange(t[0] + 1.0, t[-1], 0.02)  # 1 s windows every 20 ms, as controller/state
    np.save(a.out, np.array([window_stats(t, e) for e in ends], float).reshape(-1, 2))
    periods = np.diff(t)
    print(f"reference loop: {loop.realtime}; late ticks {loop.late_ticks}; periods > 1.5 ms "
          f"{int(np.sum(periods > 0.0015))}, max {periods.max() * 1e3:.2f} ms", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
