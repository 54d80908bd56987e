"""LatestWorker: process the newest of a stream of inputs on a thread of its own (pure: no rclpy).

For the 10 Hz nodes whose work per input can last longer than the input's period (ctr_vision's segmentation,
ctr_force's shape fit).  A subscription callback that did that work itself would leave the inputs queued in the
executor and hand on ever older results: the lag grows with every input that arrives during a piece of work,
until force estimates reach the controller older than the supervisor's force-sensing timeout and the feed is
held although the force node is running.  With the work here, the callback only validates and submits; a result
is at most one piece of work older than its input.
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from ctr_common.deadline import SchedFifo


class LatestWorker:
    """Calls ``process(item)`` on a daemon thread for the newest item given to ``submit``.

    An item still waiting when a newer one is submitted is replaced (``skipped`` counts those: they are not
    errors, the newer input supersedes them).  ``rate_hz`` > 0 starts work at most that many times a second
    (the thread sleeps out the rest of the period, then takes whatever item is newest by then; a late start
    does not shorten the next wait); 0 = as soon as an item is there.  An exception in process() goes to
    ``on_error(exc)`` and the thread goes on; without on_error it is re-raised in the thread, which then ends.
    ``processed`` counts the calls.  close() stops the thread (an item still waiting is dropped).
    ``realtime_priority`` (1-99, None = off) runs the thread under SCHED_FIFO at that priority for its whole
    life (ctr_common.deadline.SchedFifo; refused without CAP_SYS_NICE, then at normal priority, said once on
    stderr): a perception step on the force limit's path then waits for no normal-priority thread of any process
    (recorder, monitor, teleop, another node's executor), only for the real-time ones above it.  ``realtime``
    says what the thread got.
    """

    def __init__(self, process: Callable[[object], None], name: str, rate_hz: float = 0.0,
                 on_error: Callable[[Exception], None] | None = None, realtime_priority: int | None = None):
        if not (math.isfinite(rate_hz) and rate_hz >= 0.0):
            raise ValueError(f"rate_hz must be finite and >= 0, got {rate_hz!r}")
        self._process = process
        self._period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self._on_error = on_error
        self._cond = threading.Condition()
        self._pending = None
        self._has_pending = False
        self._stop = False
        self.skipped = 0
        self.processed = 0
        self._rt_priority = realtime_priority
        self.realtime = "off"
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, item) -> None:
        """Hand over an item (returns at once); it replaces one still waiting."""
        with self._cond:
            if self._has_pending:
                self.skipped += 1
            self._pending, self._has_pending = item, True
            self._cond.notify_all()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread, waiting up to ``timeout`` [s] for the item in progress."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _run(self) -> None:
        if self._rt_priority:
            self.realtime = SchedFifo.for_thread_life(int(self._rt_priority), self._thread.name).state
        next_start = -math.inf
        while True:
            with self._cond:
                while not self._has_pending and not self._stop:
                    self._cond.wait(0.2)
                if self._stop:
                    return
                wait = next_start - time.monotonic()
                if wait > 0:  # rate limit: sleep, then take whatever item is newest by then
                    self._cond.wait_for(lambda: self._stop, wait)
                    if self._stop:
                        return
                item, self._pending, self._has_pending = self._pending, None, False
            next_start = time.monotonic() + self._period
            try:
                self._process(item)
            except Exception as exc:  # noqa: BLE001 - reported; the worker must survive any one input
                if self._on_error is None:
                    raise
                self._on_error(exc)
            self.processed += 1
