"""CPU use of processes from Linux's /proc (pure: no rclpy): what each node of the suite costs.

A process's CPU time is utime + stime of /proc/<pid>/stat (fields 14 and 15, in clock ticks), summed over all
its threads; its share of a core over an interval is the CPU time it used then divided by the interval's wall
time (1.0 = one core busy the whole time; on 2 cores the whole machine is 2.0).
"""
from __future__ import annotations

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


class CpuMeter:
    """Share of a core of named processes between ``start`` and ``stop`` (wall time on time.monotonic).

    ``start({name: pid})``; ``sample()`` now and then keeps each process's latest CPU time, so that one that ends
    before ``stop()`` is counted up to its last sample; ``stop()`` -> {name: share of a core} and ``total`` (the
    sum of the finite shares), ``wall_s`` [s]."""

    def __init__(self):
        self._t0 = None
        self._c0: dict[str, tuple[int, float]] = {}
        self.total = float("nan")
        self.wall_s = float("nan")

    def start(self, pids: dict[str, int]) -> None:
        self._t0 = time.monotonic()
        self._c0 = {name: (pid, cpu_seconds(pid)) for name, pid in pids.items()}
        self._last = {name: c for name, (_, c) in self._c0.items()}

    def sample(self) -> None:
        for name, (pid, _) in self._c0.items():
            c = cpu_seconds(pid)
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
