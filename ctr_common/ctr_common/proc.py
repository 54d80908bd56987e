"""CPU use of processes from Linux's /proc (pure: no rclpy): what each node of the suite costs.

A process's CPU time is utime + stime of /proc/<pid>/stat (fields 14 and 15, in clock ticks), summed over all
its threads; its share of a core over an interval is the CPU time it used then divided by the interval's wall
time (1.0 = one core busy the whole time; on 2 cores the whole machine is 2.0).
"""
from __future__ import annotations

import math
import os
import time


def cpu_seconds(pid: int) -> float:
    """CPU time [s] (user + system, all threads) the process has used so far; nan when it is gone."""
    try:
        with open(f"/proc/{int(pid)}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def tree_cpu_seconds(pid: int) -> float:
    """CPU time [s] of the process and of all its living descendants (a browser's renderer and GPU processes);
    nan when the process is gone.  A descendant that ended since the last call is no longer counted, so the sum
    can fall: use it over processes that live as long as the measurement."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", encoding="ascii") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    total, todo = cpu_seconds(pid), list(children.get(int(pid), []))
    while todo:
        child = todo.pop()
        c = cpu_seconds(child)
        total += c if c == c else 0.0
        todo += children.get(child, [])
    return total


class CpuMeter:
    """Share of a core of named processes between ``start`` and ``stop`` (wall time on time.monotonic).

    ``start({name: pid})``; ``sample()`` now and then keeps each process's latest CPU time, so that one that ends
    before ``stop()`` is counted up to its last sample; ``stop()`` -> {name: share of a core} and ``total`` (the
    sum of the finite shares), ``wall_s`` [s].  With ``tree`` each process is counted with its descendants
    (tree_cpu_seconds)."""

    def __init__(self, tree: bool = False):
        self._cpu = tree_cpu_seconds if tree else cpu_seconds
        self._t0 = None
        self._c0: dict[str, tuple[int, float]] = {}
        self.total = float("nan")
        self.wall_s = float("nan")

    def start(self, pids: dict[str, int]) -> None:
        self._t0 = time.monotonic()
        self._c0 = {name: (pid, self._cpu(pid)) for name, pid in pids.items()}
        self._last = {name: c for name, (_, c) in self._c0.items()}

    def sample(self) -> None:
        for name, (pid, _) in self._c0.items():
            c = self._cpu(pid)
            if c == c:
                self._last[name] = c

    def stop(self) -> dict[str, float]:
        if self._t0 is None:
            raise RuntimeError("CpuMeter.stop() before start()")
        self.sample()
        self.wall_s = time.monotonic() - self._t0
        shares = {name: (self._last[name] - c0) / self.wall_s for name, (_, c0) in self._c0.items()}
        self.total = sum(v for v in shares.values() if v == v)
        return shares


def reference_work_s(repeats: int = 5) -> float:
    """CPU time [s] of the calling thread for one fixed piece of work (the median of ``repeats``): a same-run
    yardstick for the CPU shares of a run.

    Why: on a shared virtual machine the same suite doing the same work has taken 20-25 % more CPU in some runs
    than in others, every process alike, with no steal time reported; a share of a core means little without the
    speed of the core it was measured on.  The work is what the suite's processes do between their system calls:
    interpreted Python (a loop of float arithmetic and small-list handling) and small numpy operations (3 x 3 to
    64 x 64), about 30 ms on this project's 2-core development machine.  Compare figures of the same machine
    only; a larger value means a slower core."""
    import numpy as np

    rng = np.random.default_rng(0)
    a = rng.standard_normal((64, 64))
    small = rng.standard_normal((3, 3))

    def work():
        acc, items = 0.0, []
        for i in range(200000):
            acc += (i % 7) * 0.5 - acc * 1e-3
            items.append(acc)
            if len(items) > 16:
                items.pop(0)
        m = a
        for _ in range(600):
            m = np.tanh(m @ a * 0.01)
            small[:] = np.linalg.inv(small + np.eye(3) * 3.0)
        return acc + float(m[0, 0]) + float(small[0, 0])

    times = []
    for _ in range(max(1, int(repeats))):
        t0 = time.thread_time()
        work()
        times.append(time.thread_time() - t0)
    times.sort()
    return times[len(times) // 2]


# The reference work's CPU time [s] on the core the suite's CPU and latency budgets were set on (the project's
# 2-core development machine on a normal day, reference_work_s about 25-29 ms).
BUDGET_REFERENCE_WORK_S = 0.027


def speed_factor(reference_s) -> float:
    """How much slower [1] this run's core was than the budgets' core: the mean of the run's reference_work_s
    values [s] (one float or an iterable) over BUDGET_REFERENCE_WORK_S; NaN when none is finite and positive.

    Why: a CPU share or a compute-bound latency measured on a slow core scales with the core's speed.  Dividing by
    this factor states a figure at the budgets' speed, the way a timing criterion is judged against a reference
    measured in the same run rather than as an absolute."""
    vals = [reference_s] if isinstance(reference_s, (int, float)) else list(reference_s)
    vals = [float(v) for v in vals if isinstance(v, (int, float)) and math.isfinite(v) and v > 0]
    return sum(vals) / len(vals) / BUDGET_REFERENCE_WORK_S if vals else float("nan")
