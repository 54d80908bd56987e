"""DeadlineLoop: catch-up counting, stop, real-time request and its refusal (no timing assertions)."""
import os
import threading
import time

import numpy as np
import pytest

from ctr_common.deadline import DeadlineLoop


def test_ticks_and_stops():
    calls = []
    loop = DeadlineLoop(0.002, calls.append)
    loop.start(switch_interval_s=None)
    time.sleep(0.2)
    loop.stop()
    n = len(calls)
    time.sleep(0.05)
    assert len(calls) == n and n > 10           # stopped; ticked
    assert all(k >= 1 for k in calls)
    rate, p99 = loop.stats(window_s=10.0)
    assert rate > 0 and p99 > 0


def test_a_late_tick_reports_the_elapsed_periods():
    calls = []

    def tick(k):
        calls.append(k)
        if len(calls) == 3:
            time.sleep(0.025)                    # 25 periods of 1 ms late

    loop = DeadlineLoop(0.001, tick, max_catchup=10)
    loop.start(switch_interval_s=None)
    time.sleep(0.1)
    loop.stop()
    assert max(calls) == 10                      # capped at max_catchup, not a burst of calls
    assert loop.lost_periods >= 10 and loop.late_ticks >= 20


def test_errors_are_reported_and_the_loop_goes_on():
    errors, calls = [], []

    def tick(k):
        calls.append(k)
        if len(calls) == 2:
            raise RuntimeError("boom")

    loop = DeadlineLoop(0.002, tick, on_error=errors.append)
    loop.start(switch_interval_s=None)
    time.sleep(0.05)
    loop.stop()
    assert len(errors) == 1 and len(calls) > 3


def _scheduling(tid: int) -> tuple[int, int, int]:
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority, os.getpriority(os.PRIO_PROCESS, tid)


@pytest.mark.parametrize("realtime_others", [False, True])
def test_realtime_request_and_refusal(realtime_others):
    """The loop thread at SCHED_FIFO p, the process's other threads at nice -10 (or FIFO p - 5, at least 1, with
    realtime_others) while it runs and back to their own scheduling after stop(); refused without the privilege
    or with p outside 1..99."""
    seen = {}
    me = threading.get_native_id()

    def tick(k):
        if not seen:
            seen["loop"] = _scheduling(0)[:2]
            seen["main"] = _scheduling(me)
    before = _scheduling(me)
    loop = DeadlineLoop(0.002, tick, realtime_priority=7, realtime_others=realtime_others)
    loop.start(switch_interval_s=None)
    deadline = time.monotonic() + 2.0
    while not seen and time.monotonic() < deadline:
        time.sleep(0.01)
    loop.stop()
    assert _scheduling(me) == before
    if os.geteuid() == 0:
        assert loop.realtime.startswith("SCHED_FIFO 7")
        assert seen["loop"] == (os.SCHED_FIFO, 7)
        if realtime_others:
            assert "at SCHED_FIFO 2" in loop.realtime and seen["main"][:2] == (os.SCHED_FIFO, 2)
        else:
            assert "at nice -10" in loop.realtime and seen["main"] == (before[0], before[1], -10)
    else:
        assert loop.realtime.startswith("refused") and seen["loop"][0] != os.SCHED_FIFO
    bad = DeadlineLoop(0.002, lambda k: None, realtime_priority=500)   # outside 1..99: refused, loop runs
    ran = threading.Event()
    bad._tick = lambda k: ran.set()
    bad.start(switch_interval_s=None)
    assert ran.wait(2.0)
    bad.stop()
    assert bad.realtime.startswith("refused")
    with pytest.raises(ValueError):
        DeadlineLoop(0.0, lambda k: None)


def test_window_stats_counts_ticks_and_periods():
    """window_stats (controller/state's loop_rate and loop_period_p99) on tick times built by hand: the closed
    forms (ticks - 1) / span and the 99th percentile of the periods."""
    from ctr_common.deadline import window_stats

    t = 100.0 + 1e-3 * np.arange(3001)          # 3 s of exact 1 ms ticks
    rate, p99 = window_stats(t, end=t[-1], window_s=1.0)
    assert rate == pytest.approx(1000.0, rel=1e-9) and p99 == pytest.approx(1e-3, rel=1e-9)
    # one deadline skipped (a 2 ms period) inside the window: 999 ticks in the second, 998 periods over 0.999 s,
    # already beyond issue 7's 0.1 %
    gap = np.delete(t, 2500)
    rate, _ = window_stats(gap, end=gap[-1], window_s=1.0)
    assert rate == pytest.approx(998.0 / 0.999, rel=1e-9) and abs(rate - 1000.0) > 1.0
    # p99 of 1000 periods, ten of them 3 ms: sorted, rank 0.99 * 999 = 989.01 lies 0.01 of the way from the last
    # 1 ms period (index 989) to the first 3 ms one, so p99 = 1 + 0.01 * 2 = 1.02 ms (linear interpolation)
    periods = np.full(1000, 1e-3)
    periods[::100] = 3e-3
    tt = np.concatenate([[0.0], np.cumsum(periods)])
    _, p99 = window_stats(tt, end=tt[-1], window_s=2.0)
    assert p99 == pytest.approx(1.02e-3, rel=1e-9)
    assert window_stats(t, end=t[0] - 1.0) == (0.0, pytest.approx(float("nan"), nan_ok=True))
    # the partial-sort percentile against numpy's np.percentile (linear), on random periods and every short window
    rng = np.random.default_rng(7)
    for m in (1, 2, 3, 50, 101, 999, 1000):
        tt = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5e-3, 3e-3, m))])
        rate, p99 = window_stats(tt, end=tt[-1], window_s=10.0)
        assert p99 == pytest.approx(np.percentile(np.diff(tt), 99), rel=1e-12)
        assert rate == pytest.approx(m / tt[-1], rel=1e-12)


def test_pin_other_threads_pins_all_but_the_caller():
    import os
    import threading

    from ctr_common.deadline import pin_other_threads

    allowed = os.sched_getaffinity(0)
    cpu = max(allowed)
    started, release, tids = threading.Event(), threading.Event(), []

    def worker():
        tids.append(threading.get_native_id())
        started.set()
        release.wait(10)

    t = threading.Thread(target=worker)
    t.start()
    started.wait(5)
    try:
        assert "not pinned" in pin_other_threads(-1) and os.sched_getaffinity(tids[0]) == allowed
        assert "not among" in pin_other_threads(max(allowed) + 1000) and os.sched_getaffinity(tids[0]) == allowed
        text = pin_other_threads(cpu)
        assert f"pinned to CPU {cpu}" in text
        assert os.sched_getaffinity(tids[0]) == {cpu}
        assert os.sched_getaffinity(0) == allowed      # the caller keeps its CPUs
    finally:
        release.set()
        t.join()
        for tid in map(int, os.listdir("/proc/self/task")):  # this test process's other threads back as they were
            try:
                os.sched_setaffinity(tid, allowed)
            except OSError:
                pass


def test_normal_priority_inside_a_realtime_thread_and_back():
    """A SCHED_FIFO thread is at SCHED_OTHER inside NormalPriority and at its FIFO priority again after it; a
    normal thread is left alone."""
    import os
    import threading

    from ctr_common.deadline import NormalPriority, SchedFifo

    seen = {}

    def body():
        fifo = SchedFifo.for_thread_life(3, "test", warn=False)
        if not fifo.active:
            seen["skip"] = fifo.refused
            return
        with NormalPriority():
            seen["inside"] = os.sched_getscheduler(0)
        seen["after"] = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)

    th = threading.Thread(target=body)
    th.start()
    th.join()
    if "skip" in seen:
        pytest.skip(f"SCHED_FIFO refused here: {seen['skip']}")
    assert seen["inside"] == os.SCHED_OTHER
    assert seen["after"] == (os.SCHED_FIFO, 3)
    before = os.sched_getscheduler(0)
    with NormalPriority():
        assert os.sched_getscheduler(0) == before
