"""ctr_common.worker.LatestWorker: the newest input is processed, older waiting ones are skipped and counted."""
import threading
import time

import pytest

from ctr_common.worker import LatestWorker


def _wait(pred, timeout=5.0):
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.002)


def test_items_waiting_behind_a_slow_one_are_replaced_by_the_newest():
    release = threading.Event()
    seen = []

    def process(item):
        seen.append(item)
        if item == 0:
            release.wait(5.0)  # the first item blocks while 1..9 arrive

    w = LatestWorker(process, "test-worker")
    try:
        w.submit(0)
        _wait(lambda: seen == [0])
        for i in range(1, 10):
            w.submit(i)
        release.set()
        _wait(lambda: w.processed == 2)
        time.sleep(0.05)
        # 1..8 were each replaced while waiting; only the newest, 9, follows the slow one
        assert seen == [0, 9] and w.skipped == 8 and w.processed == 2
    finally:
        w.close()


def test_each_item_is_processed_when_the_work_keeps_up():
    seen = []
    w = LatestWorker(seen.append, "test-worker")
    try:
        for i in range(20):
            w.submit(i)
            _wait(lambda: len(seen) == i + 1)
        assert seen == list(range(20)) and w.skipped == 0
    finally:
        w.close()


def test_rate_limit_spaces_the_starts_and_takes_the_newest():
    starts, items = [], []

    def process(item):
        starts.append(time.monotonic())
        items.append(item)

    w = LatestWorker(process, "test-worker", rate_hz=20.0)
    stop = threading.Event()

    def feed():  # 1 kHz of inputs for a 20 Hz worker
        k = 0
        while not stop.is_set():
            w.submit(k)
            k += 1
            time.sleep(0.001)

    t = threading.Thread(target=feed, daemon=True)
    t.start()
    try:
        _wait(lambda: len(starts) >= 8)
    finally:
        stop.set()
        t.join()
        w.close()
    gaps = [b - a for a, b in zip(starts, starts[1:])]
    assert min(gaps) >= 0.05 - 0.002, gaps          # never faster than 20 Hz (sleep granularity: 2 ms)
    assert items == sorted(items) and w.skipped > 8 * 10  # newer inputs only, most of the 1 kHz skipped


def test_an_exception_is_reported_and_the_worker_goes_on():
    errors, seen = [], []

    def process(item):
        if item == "bad":
            raise ValueError("bad input")
        seen.append(item)

    w = LatestWorker(process, "test-worker", on_error=errors.append)
    try:
        w.submit("bad")
        _wait(lambda: errors)
        w.submit("good")
        _wait(lambda: seen == ["good"])
        assert isinstance(errors[0], ValueError) and w.processed == 2
    finally:
        w.close()


def test_close_stops_the_thread_and_bad_rates_are_refused():
    w = LatestWorker(lambda item: None, "test-worker")
    w.close()
    assert not w._thread.is_alive()
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="rate_hz"):
            LatestWorker(lambda item: None, "test-worker", rate_hz=bad)


def test_realtime_worker_runs_its_thread_under_sched_fifo():
    """The worker thread's own policy (read from inside process()) is SCHED_FIFO at the priority asked for, or
    the refusal is stated; the caller's thread keeps its policy."""
    import os
    import threading

    from ctr_common.worker import LatestWorker

    seen, done = [], threading.Event()

    def process(_):
        seen.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))
        done.set()

    before = os.sched_getscheduler(0)
    w = LatestWorker(process, "rt-worker", realtime_priority=3)
    try:
        w.submit(1)
        assert done.wait(5)
    finally:
        w.close()
    assert os.sched_getscheduler(0) == before
    if w.realtime.startswith("refused"):
        assert seen[0][0] != os.SCHED_FIFO
    else:
        assert w.realtime == "SCHED_FIFO 3" and seen[0] == (os.SCHED_FIFO, 3)
