"""The record taps (ctr_common/include/ctr_common/tap.hpp through ctr_common._tap, and ctr_common.tap): what a
writer puts in is what a reader takes out, in order, with its stamp; a reader lapped by the writer counts exactly
what it lost; a late reader starts at the next message; names, liveness and stale taps.  No ROS."""
import os
import subprocess
import sys

import pytest

from ctr_common import tap
from ctr_common._tap import TapReader, TapWriter


def _writer(name, n_slots=64, slot_size=128):
    return TapWriter(name, "/test/topic", "sensor_msgs/msg/JointState", n_slots, slot_size)


def test_messages_come_out_whole_in_order_with_their_stamps():
    name = f"/ctr_stent_tap_test.{os.getpid()}.a"
    w = _writer(name)
    r = TapReader(name)
    assert (r.topic, r.type, r.writer_pid, r.n_slots) == ("/test/topic", "sensor_msgs/msg/JointState", os.getpid(), 64)
    sent = [(bytes([k % 251]) * (1 + k % 100), 1_000_000 * k) for k in range(150)]
    got = []
    for i, (data, stamp) in enumerate(sent):
        assert w.write(data, stamp)
        if i % 40 == 39:                     # read in bursts, as the recorder does
            got += r.read()
    got += r.read()
    assert [g[0] for g in got] == list(range(1, 151))
    assert [(g[2], g[1]) for g in got] == sent
    assert r.lost == 0 and w.written == 150 and r.read() == []
    assert r.read(limit=0) == []


def test_a_lapped_reader_counts_exactly_what_it_lost_and_a_late_one_starts_at_the_next_message():
    name = f"/ctr_stent_tap_test.{os.getpid()}.b"
    w = _writer(name, n_slots=16)
    r = TapReader(name)
    for k in range(50):
        w.write(b"x%d" % k, k)
    got = r.read()
    assert [g[0] for g in got] == list(range(35, 51))       # the ring holds the last 16
    assert r.lost == 34 and [g[2] for g in got][0] == b"x34"
    late = TapReader(name)
    assert late.read() == []
    w.write(b"next", 99)
    assert late.read() == [(51, 99, b"next")] and late.lost == 0
    # limit: the rest stays for the next read
    for k in range(5):
        w.write(b"y", k)
    assert len(late.read(limit=2)) == 2 and len(late.read()) == 3


def test_a_message_larger_than_a_slot_is_refused_and_counted():
    w = _writer(f"/ctr_stent_tap_test.{os.getpid()}.c", slot_size=64)
    assert not w.write(b"z" * 100, 1) and w.too_big == 1 and w.written == 0
    assert w.write(b"z" * 40, 1) and w.written == 1


def test_bad_names_and_foreign_objects_are_refused():
    with pytest.raises(RuntimeError, match="no shared-memory object"):
        TapReader("/ctr_stent_tap_test.none")
    other = f"/dev/shm/ctr_stent_tap_test.{os.getpid()}.d"
    with open(other, "wb") as fh:
        fh.write(b"\0" * 4096)
    try:
        with pytest.raises(RuntimeError, match="not a version-1"):
            TapReader("/" + os.path.basename(other))
    finally:
        os.unlink(other)
    with pytest.raises(ValueError):
        _writer(f"/ctr_stent_tap_test.{os.getpid()}.e", n_slots=1)
    with pytest.raises(ValueError, match="fully qualified"):
        tap.tap_name("measured_js")


def test_names_find_only_live_writers_and_stale_taps_are_removed():
    domain = 200 + os.getpid() % 30
    mine = tap.tap_name("/measured_js", domain=domain)
    assert mine == f"/ctr_stent_tap.{domain}.measured_js.{os.getpid()}"
    assert tap.tap_name("/sim/true_js", pid=7, domain=3) == "/ctr_stent_tap.3.sim.true_js.7"
    w = _writer(mine)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale_name = tap.tap_name("/measured_js", pid=int(dead.stdout), domain=domain)
    stale = _writer(stale_name)
    del stale            # the writer unlinks its own; recreate it as a killed writer would leave it
    with open("/dev/shm" + stale_name, "wb") as fh:
        fh.write(b"\0" * 64)
    assert tap.find("/measured_js", domain=domain) == [mine]
    assert tap.remove_stale(domain=domain) == 1 and not os.path.exists("/dev/shm" + stale_name)
    assert tap.open_reader(mine).writer_pid == os.getpid()
    del w
    assert tap.find("/measured_js", domain=domain) == []
