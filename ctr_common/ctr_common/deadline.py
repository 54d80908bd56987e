"""DeadlineLoop: a fixed-rate loop on a Python thread with a perf_counter deadline clock (pure: no rclpy).

The Python side's fixed-rate loops run on it (the microscope's camera, the bag player's clock); the 1 kHz ticks
of the controller and of the simulated driver are compiled (ctr_common/include/ctr_common/rt.hpp).  Also the
loops' shared window estimator (``window_stats``), the SCHED_FIFO helper and the CPU pinning of the 1 kHz
processes' threads (``pin_other_threads``).
"""
from __future__ import annotations

import gc
import math
import os
import sys
import threading
import time
from collections.abc import Callable

import numpy as np


def pin_other_threads(cpu: int) -> str:
    """Run every thread of this process but the calling one on CPU ``cpu`` (sched_setaffinity per thread);
    threads started later by the calling thread keep its own CPU set.  Returns a one-line account for the log.

    Why: the controller and the simulated driver send each other a message every millisecond (servo_jv,
    measured_js).  A message to a thread sleeping on the other CPU wakes it with an inter-processor interrupt,
    which in a virtual machine is a VM exit on both sides.  With the compiled threads and the DDS threads of
    both processes on one CPU the wake-up is a local one, and each process's share of a core falls by about a
    third (docs/timing.md, "CPU").  The calling thread (the executor: Python at 50 Hz or slower) stays free to
    run where there is room.  ``cpu`` < 0: nothing is pinned.  A CPU this process may not use (fewer CPUs, a
    cpuset) is reported, never an error."""
    if cpu < 0:
        return "threads not pinned (realtime_cpu -1)"
    allowed = os.sched_getaffinity(0)
    if cpu not in allowed:
        return f"realtime_cpu {cpu} is not among this process's CPUs {sorted(allowed)}: threads not pinned"
    me, pinned = threading.get_native_id(), 0
    for tid in map(int, os.listdir("/proc/self/task")):
        if tid != me:
            try:
                os.sched_setaffinity(tid, {cpu})
                pinned += 1
            except OSError:  # the thread has ended
                pass
    return f"{pinned} threads (compiled 1 kHz path, DDS) pinned to CPU {cpu}"


class SchedFifo:
    """The calling thread under SCHED_FIFO at ``priority`` inside the ``with`` (None: unchanged), the previous
    policy after it; ``reset_on_fork`` (default) adds SCHED_RESET_ON_FORK, so that processes started meanwhile do
    not inherit it.  ``active`` says whether the kernel accepted it; ``refused`` gives why not (no CAP_SYS_NICE),
    also printed once per process on stderr, prefixed with ``what``.  The one place that asks Linux for SCHED_FIFO
    (DeadlineLoop's thread, the bag player's loop)."""

    _warned = False

    def __init__(self, priority: int | None, what: str = "", reset_on_fork: bool = True, warn: bool = True):
        self.priority, self.what, self.reset_on_fork, self.warn = priority, what, reset_on_fork, warn
        self.active = False
        self.refused = ""

    def __enter__(self):
        if not self.priority:
            return self
        self._old = (os.sched_getscheduler(0), os.sched_getparam(0))
        policy = os.SCHED_FIFO | (os.SCHED_RESET_ON_FORK if self.reset_on_fork else 0)
        try:  # pid 0 = the calling thread on Linux
            os.sched_setscheduler(0, policy, os.sched_param(int(self.priority)))
            self.active = True
        except (OSError, AttributeError, ValueError) as exc:
            self.refused = f"{type(exc).__name__}: {exc}"
            if self.warn and not SchedFifo._warned:
                print(f"{self.what}: SCHED_FIFO {self.priority} refused ({self.refused}); normal priority",
                      file=sys.stderr)
                SchedFifo._warned = True
        return self

    def __exit__(self, *exc):
        if self.active:
            os.sched_setscheduler(0, self._old[0], self._old[1])
            self.active = False
        return False

    @classmethod
    def for_thread_life(cls, priority: int | None, what: str = "", warn: bool = True) -> SchedFifo:
        """The calling thread under SCHED_FIFO at ``priority`` for the rest of its life (entered, never left; no
        reset on fork: such a thread starts no process): the worker and feed threads of the perception nodes and
        DeadlineLoop's thread.  ``state`` says what the thread got."""
        return cls(priority, what, reset_on_fork=False, warn=warn).__enter__()

    @property
    def state(self) -> str:
        """"SCHED_FIFO <priority>", "refused (<why>); normal priority", or "off" (no priority asked)."""
        if self.active:
            return f"SCHED_FIFO {int(self.priority)}"
        return f"refused ({self.refused}); normal priority" if self.refused else "off"


class NormalPriority:
    """The calling thread at normal priority (SCHED_OTHER) inside the ``with``, its real-time policy after it: for
    work of a real-time thread that nothing waits for (vision's overlay image after the observation is out), so
    that it yields the CPU to the readers of what the thread just published.  Nothing when the thread is not
    real-time or the kernel refuses."""

    def __enter__(self):
        self._old = None
        try:  # pid 0 = the calling thread on Linux
            policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
            if policy in (os.SCHED_FIFO, os.SCHED_RR):
                self._old = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except (OSError, AttributeError, ValueError):
            self._old = None
        return self

    def __exit__(self, *exc):
        if self._old is not None:
            try:
                os.sched_setscheduler(0, self._old[0], self._old[1])
            except (OSError, ValueError):
                pass
        return False


class DeadlineLoop:
    """Calls ``tick(n)`` every ``period_s`` on a dedicated thread with a time.perf_counter deadline clock.

    n >= 1 is the number of periods since the previous call: 1 normally; when a tick is late by more than a period
    the deadline skips forward to the next one still ahead (no burst of catch-up calls) and n says how many
    periods elapsed (at most ``max_catchup``), so a simulation can keep pace with the clock.  The thread sleeps
    until ``spin_s`` before the deadline and spin-waits the rest: at normal priority the kernel's wake-up is late
    by tens to hundreds of microseconds, and a short spin absorbs that at a few per cent of a core, where a longer
    one costs a large share of a core on 2 cores and loses ticks under load.  spin_s=None (default): 0.1 ms at
    normal priority, none under SCHED_FIFO, where the kernel wakes the thread in time and a spin would only take
    CPU the other nodes lack.  ``stats()`` gives the achieved rate [Hz] and the period p99 [s] over the last
    second.  An exception in tick() is passed to ``on_error`` and the loop goes on.

    ``realtime_priority`` (1-99, None = off) asks Linux to run the loop's thread under SCHED_FIFO at that
    priority, and the process's other threads (executor, DDS) at nice -10, as robot control loops are run: with
    the whole suite on 2 cores, a normal-priority thread waits behind the other nodes' work and the loop drops to
    ~500 Hz.  ``realtime_others`` puts those other threads under SCHED_FIFO 5 levels lower instead (at least 1):
    no priority inversion on the GIL, at a price in CPU for every other process (``_set_realtime``).  stop()
    gives the other threads their scheduling back.  It needs CAP_SYS_NICE (root has it); without it the loop
    runs at normal priority and ``realtime`` says why.  The kernel's RT throttling (sched_rt_runtime_us, 95 % by
    default) keeps a runaway FIFO thread from freezing the machine, and the loop sleeps between ticks.
    """

    SPIN_NORMAL_S = 0.0001  # default spin at normal priority [s]; none under SCHED_FIFO (class doc)
    OTHER_THREADS_NICE = -10  # the process's other threads while the loop runs under SCHED_FIFO
    OTHER_THREADS_BELOW = 5  # ... or, with realtime_others, SCHED_FIFO (priority - 5), at least 1

    def __init__(self, period_s: float, tick: Callable[[int], None], name: str = "deadline-loop",
                 spin_s: float | None = None, max_catchup: int = 50,
                 on_error: Callable[[Exception], None] | None = None, realtime_priority: int | None = None,
                 realtime_others: bool = False):
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be finite and > 0, got {period_s!r}")
        self.period = float(period_s)
        self._tick = tick
        self._spin = None if spin_s is None else max(0.0, float(spin_s))
        self._max_catchup = max(1, int(max_catchup))
        self._on_error = on_error
        self._stop = threading.Event()
        n = int(math.ceil(2.0 / self.period)) + 2  # tick times of the last ~2 s
        self._times = np.full(n, np.nan)
        self._k = 0
        self._lock = threading.Lock()
        self.late_ticks = 0  # periods skipped because a tick came late
        self.lost_periods = 0  # periods beyond max_catchup: not passed on to tick() (simulated time lost)
        self._rt_priority = realtime_priority
        self.realtime = "off"  # "SCHED_FIFO <prio>", "off", or why it was refused
        self._realtime_others = bool(realtime_others)
        self._rescheduled: list[tuple] = []  # (tid, policy, param, nice) of the other threads before start()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self, switch_interval_s: float | None = 0.0005) -> None:
        """Start the thread. switch_interval_s sets the process's GIL switch interval (sys.setswitchinterval,
        default 5 ms in CPython) so that this thread gets the interpreter back within that time when an
        executor thread holds it; None leaves it alone."""
        if switch_interval_s:
            sys.setswitchinterval(min(sys.getswitchinterval(), float(switch_interval_s)))
        # Garbage collection stops every thread of the process; a full collection over the start-up objects
        # (rclpy, numpy, scipy, the robot model) lasts tens of ms: a 1 kHz loop then misses its deadlines and its
        # 20 ms joint-state watchdog fires. Freezing them into the permanent generation keeps collections small.
        gc.collect()
        gc.freeze()
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread and give the process's other threads back the scheduling they had before start()
        (a loop in a test process must not leave the test runner at SCHED_FIFO)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        while self._rescheduled:
            tid, policy, param, nice = self._rescheduled.pop()
            try:
                os.sched_setscheduler(tid, policy, param)
                os.setpriority(os.PRIO_PROCESS, tid, nice)
            except OSError:  # the thread has ended
                pass

    def _set_realtime(self) -> None:
        """This thread at SCHED_FIFO priority p; the process's other threads (executor, DDS) at nice -10, or at
        SCHED_FIFO p - OTHER_THREADS_BELOW with ``realtime_others`` (threads started later keep their scheduling).

        The loop thread needs the GIL: a normal executor thread that holds it and is preempted by other processes
        stalls the loop (priority inversion).  With the other threads at nice -10 the FIFO loop thread itself is
        never kept from a CPU (its run-queue delay, /proc/thread-self/schedstat, stays near zero), yet it stalls
        for tens of milliseconds while its executor thread, runnable but not running, holds the GIL.
        ``realtime_others`` removes that inversion.  Its price: FIFO executor threads that take 1 kHz messages
        would take most of the 2 cores and starve every normal process (camera, bag player, test tools), so it
        suits only loops that take their own inputs (PolledSubscription), whose executors are then idle; ctr_sim's
        suite.yaml sets it for the driver and the controller.  Even then the normal-priority nodes get less CPU:
        the vision node's frame rate drops in the busiest stretch of mode I.  Off by a node's default.
        """
        if not self._rt_priority:
            return
        prio = int(self._rt_priority)
        # for the thread's whole life (it ends with the loop); the loop reports a refusal
        fifo = SchedFifo.for_thread_life(prio, warn=False)
        if not fifo.active:
            self.realtime = fifo.state
            return
        me, others = threading.get_native_id(), 0
        others_prio = max(1, prio - self.OTHER_THREADS_BELOW)
        for tid in map(int, os.listdir("/proc/self/task")):
            if tid != me:
                try:
                    before = (os.sched_getscheduler(tid), os.sched_getparam(tid),
                              os.getpriority(os.PRIO_PROCESS, tid))
                    if self._realtime_others:
                        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(others_prio))
                    else:
                        os.setpriority(os.PRIO_PROCESS, tid, self.OTHER_THREADS_NICE)
                    self._rescheduled.append((tid, *before))
                    others += 1
                except OSError:
                    pass
        how = f"SCHED_FIFO {others_prio}" if self._realtime_others else f"nice {self.OTHER_THREADS_NICE}"
        self.realtime = f"SCHED_FIFO {prio}; {others} other threads at {how}"

    def _run(self) -> None:
        self._set_realtime()
        if self._spin is None:
            self._spin = 0.0 if self.realtime.startswith("SCHED_FIFO") else self.SPIN_NORMAL_S
        period = self.period
        deadline = time.perf_counter() + period
        while not self._stop.is_set():
            now = time.perf_counter()
            wait = deadline - now - self._spin
            if wait > 0.01:  # long waits (slow loops) end at once on stop()
                if self._stop.wait(wait):
                    break
            elif wait > 0.0:
                time.sleep(wait)
            while time.perf_counter() < deadline:
                pass
            now = time.perf_counter()
            n = 1 + int((now - deadline) // period)  # periods elapsed since the previous deadline
            if n > 1:
                self.late_ticks += n - 1
            if n > self._max_catchup:
                self.lost_periods += n - self._max_catchup
            deadline += n * period
            with self._lock:
                self._times[self._k % len(self._times)] = now
                self._k += 1
            try:
                self._tick(min(n, self._max_catchup))
            except Exception as exc:  # noqa: BLE001 - reported, the loop must go on
                if self._on_error is not None:
                    self._on_error(exc)

    def stats(self, window_s: float = 1.0) -> tuple[float, float]:
        """(achieved rate [Hz], period p99 [s]) over the last window_s seconds; (0, nan) before two ticks.

        Cheap enough for a 50 Hz state message: the tick times are a ring buffer in time order, so the window is
        its last k entries (no sort)."""
        with self._lock:
            k, n = self._k, len(self._times)
            m = min(k, n, int(window_s / self.period) + 2)
            idx = (np.arange(k - m, k)) % n
            t = self._times[idx]
        return window_stats(t[np.isfinite(t)], time.perf_counter(), window_s)


def window_stats(times, end: float, window_s: float = 1.0) -> tuple[float, float]:
    """(achieved rate [Hz], period p99 [s]) of a loop from its tick times [s] (ascending, one clock) in the window
    (end - window_s, end]: (ticks - 1) / (last - first) and the 99th percentile of the periods between them;
    (0, nan) with fewer than two ticks.  DeadlineLoop.stats (hence controller/state's loop_rate and
    loop_period_p99) and bench/reference_loop.py use it."""
    t = np.asarray(times, dtype=float)
    t = t[(t > end - window_s) & (t <= end)]
    m = len(t) - 1
    if m < 1:
        return 0.0, math.nan
    periods = np.diff(t)
    # numpy's default ('linear') percentile, by a partial sort: np.percentile's own overhead was 56 us of the state
    # message's ~100 us (this runs in the 1 kHz control thread, 50 times a second)
    rank = 0.99 * (m - 1)
    lo = int(rank)
    if lo + 1 < m:
        part = np.partition(periods, (lo, lo + 1))
        p99 = part[lo] + (rank - lo) * (part[lo + 1] - part[lo])
    else:
        p99 = periods[lo]
    return float(m / (t[-1] - t[0])), float(p99)
