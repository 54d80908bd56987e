"""Bag tools: record what the graph publishes, read it back with an independent reader (mcap), play it with its
original timing, and fail clearly (never hang) on damaged or foreign bags."""
import shutil
import subprocess
import time

import numpy as np
import pytest
from sensor_msgs.msg import Image, JointState

from ctr_common import bag
from ctr_common.launch import find_executable, ros_environment
from ctr_common.node_util import IMAGE_QOS, SERVO_QOS


def _record_fixture(ros, path, seconds=1.0):
    js_pub = ros.publisher(JointState, "measured_js", SERVO_QOS)
    img_pub = ros.publisher(Image, "microscope/image_raw", IMAGE_QOS)
    rec = bag.Recorder(ros.node, path, ["measured_js", "microscope/image_raw"])
    ros.wait_until(lambda: len(rec.subs) == 2, 5.0, "the recorder to subscribe")
    ros.wait_until(lambda: js_pub.get_subscription_count() and img_pub.get_subscription_count(), 5.0, "matching")
    sent = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        m = JointState(name=["stage_x"], position=[sent * 1e-6])
        m.header.stamp = ros.node.get_clock().now().to_msg()
        js_pub.publish(m)
        if sent % 20 == 0:
            img = Image(height=4, width=5, encoding="mono8", step=5, data=bytes(range(20)))
            img_pub.publish(img)
        sent += 1
        time.sleep(0.005)
    time.sleep(0.3)
    rec.close()
    return sent


def test_record_info_and_independent_reader(ros, tmp_path):
    path = tmp_path / "b"
    sent = _record_fixture(ros, path)
    bi = bag.info(path)
    assert bi.topics["/measured_js"][0] == "sensor_msgs/msg/JointState"
    assert bi.topics["/measured_js"][1] == sent          # reliable: nothing lost
    assert bi.topics["/microscope/image_raw"][1] >= 1
    # an independent reader: the mcap library with its ROS 2 decoder
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = path.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        xs = [m.position[0] for _, ch, _, m in reader.iter_decoded_messages() if ch.topic == "/measured_js"]
    assert np.allclose(xs, np.arange(sent) * 1e-6)
    out = subprocess.run([str(find_executable("ctr_common", "bag")), "info", str(path)], env=ros_environment(),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "/measured_js" in out.stdout and str(sent) in out.stdout


def test_record_a_best_effort_topic_whose_subscriber_came_first(ros, tmp_path):
    """A topic seen with only a subscriber (the vision node started before the microscope node): the recorder
    waits for its publisher, whose QoS it then takes (best effort), and records its messages."""
    from rclpy.node import Node

    other = ros.add_node(Node("early_subscriber", context=ros.context))
    other.create_subscription(Image, "microscope/image_raw", lambda m: None, IMAGE_QOS)
    path = tmp_path / "b"
    rec = bag.Recorder(ros.node, path, ["microscope/image_raw"], discover_period_s=0.05)
    ros.wait_until(lambda: any(t == "/microscope/image_raw" for t, _ in ros.node.get_topic_names_and_types()),
                   5.0, "the subscriber-only topic on the graph")
    time.sleep(0.3)                                  # several polls with the subscriber alone
    img_pub = ros.publisher(Image, "microscope/image_raw", IMAGE_QOS)
    ros.wait_until(lambda: img_pub.get_subscription_count() >= 2, 5.0, "the recorder to match the publisher")
    for _ in range(10):
        img_pub.publish(Image(height=4, width=5, encoding="mono8", step=5, data=bytes(range(20))))
        time.sleep(0.02)
    time.sleep(0.3)
    rec.close()
    assert bag.info(path).topics["/microscope/image_raw"][1] >= 5


def test_recorder_yields_to_the_suite_best_effort_and_nice(ros, tmp_path):
    """best_effort_topics: the recorder's reader of a reliable 1 kHz topic is best effort (the graph shows it), and
    still records; nice: its take thread runs at that niceness (/proc), the calling thread keeps its own."""
    import os

    from rclpy.qos import ReliabilityPolicy

    js_pub = ros.publisher(JointState, "measured_js", SERVO_QOS)
    before = os.getpriority(os.PRIO_PROCESS, 0)
    rec = bag.Recorder(ros.node, tmp_path / "b", ["measured_js"], best_effort_topics=("measured_js",), nice=7)
    ros.wait_until(lambda: len(rec.subs) == 1 and js_pub.get_subscription_count(), 5.0, "the recorder to match")
    infos = ros.node.get_subscriptions_info_by_topic("/measured_js")
    assert [i.qos_profile.reliability for i in infos] == [ReliabilityPolicy.BEST_EFFORT]
    for k in range(50):
        m = JointState(name=["stage_x"], position=[k * 1e-6])
        m.header.stamp = ros.node.get_clock().now().to_msg()
        js_pub.publish(m)
        time.sleep(0.005)
    with open(f"/proc/self/task/{rec._thread.native_id}/stat", encoding="ascii") as fh:
        nice = int(fh.read().rsplit(")", 1)[1].split()[16])     # field 19 of stat: nice
    assert nice == min(before + 7, 19) and os.getpriority(os.PRIO_PROCESS, 0) == before
    time.sleep(0.3)
    rec.close()
    assert bag.info(tmp_path / "b").topics["/measured_js"][1] >= 40   # best effort on loopback: few or no losses
    with pytest.raises(ValueError, match="nice"):
        bag.Recorder(ros.node, tmp_path / "c", ["measured_js"], nice=25)


def test_play_keeps_timing_and_selection(ros, tmp_path):
    path = tmp_path / "b"
    sent = _record_fixture(ros, path)
    from rclpy.qos import QoSProfile

    got = ros.collect(JointState, "measured_js", QoSProfile(depth=1000))  # deep: a loaded machine loses none
    imgs = ros.collect(Image, "microscope/image_raw", IMAGE_QOS)
    from rclpy.node import Node

    player = ros.add_node(Node("player", context=ros.context))
    t0 = time.monotonic()
    err = bag.play(player, path, rate=2.0, topics=["/measured_js"], wait_for_subscribers_s=5.0)
    wall = time.monotonic() - t0
    ros.wait_until(lambda: len(got) == sent, 5.0, f"every replayed joint state ({sent})")
    assert not imgs                                  # topic selection
    span = (bag.info(path).end_ns - bag.info(path).start_ns) * 1e-9
    assert wall == pytest.approx(span / 2.0, abs=0.25)   # rate factor 2
    print(f"playback timing error p50 {np.median(err) * 1e3:.3f} ms p99 {np.percentile(err, 99) * 1e3:.3f} ms")
    assert np.percentile(err, 99) < 0.02             # logic check only; `make bench` reports the figure
    # start offset skips the beginning
    got.clear()
    bag.play(player, path, rate=4.0, topics=["/measured_js"], start_offset_s=span / 2)
    ros.wait_until(lambda: len(got) > 0, 5.0, "replayed joint states")
    time.sleep(0.2)
    assert 0.3 * sent < len(got) < 0.7 * sent
    # under SCHED_FIFO: every message, the same schedule, and the thread's policy restored afterwards
    import os

    got.clear()
    policy = os.sched_getscheduler(0)
    t0 = time.monotonic()
    err = bag.play(player, path, rate=2.0, topics=["/measured_js"], realtime_priority=10)
    assert time.monotonic() - t0 == pytest.approx(span / 2.0, abs=0.25)
    ros.wait_until(lambda: len(got) == sent, 5.0, f"every joint state replayed under SCHED_FIFO ({sent})")
    assert len(err) == sent and os.sched_getscheduler(0) == policy
    print(f"SCHED_FIFO 10: timing error p99 {np.percentile(err, 99) * 1e3:.3f} ms")


def test_damaged_bags_fail_clearly(tmp_path, ros):
    path = tmp_path / "b"
    _record_fixture(ros, path, seconds=0.3)
    (mcap_file,) = path.glob("*.mcap")
    # truncated
    trunc = tmp_path / "trunc"
    shutil.copytree(path, trunc)
    f = next(trunc.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    # corrupt: garbage inside the first (zstd-compressed) chunk, located with the independent mcap reader
    from mcap.reader import make_reader

    corrupt = tmp_path / "corrupt"
    shutil.copytree(path, corrupt)
    f = next(corrupt.glob("*.mcap"))
    with open(f, "rb") as fh:
        chunk = make_reader(fh).get_summary().chunk_indexes[0]
    data = bytearray(f.read_bytes())
    at = chunk.chunk_start_offset + 60
    data[at: at + 64] = b"\xa5" * 64
    f.write_bytes(bytes(data))
    # wrong version in metadata.yaml
    wrong = tmp_path / "wrong"
    shutil.copytree(path, wrong)
    meta = wrong / "metadata.yaml"
    meta.write_text(meta.read_text().replace("version: 9", "version: 99"))
    for bad in (trunc, corrupt, wrong, tmp_path / "missing"):
        t0 = time.monotonic()
        with pytest.raises(bag.BagError):
            bag.info(bad)
            list(bag.read_messages(bad))
        assert time.monotonic() - t0 < 10.0
        r = subprocess.run([str(find_executable("ctr_common", "bag")), "play", str(bad)], env=ros_environment(),
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "bag: error:" in r.stderr, (bad, r.stderr)
    assert mcap_file.exists()


def test_play_with_clock_drives_sim_time(ros, tmp_path):
    """--clock: a use_sim_time node's clock follows the bag's time, so recorded stamps are not stale to it."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    path = tmp_path / "b"
    _record_fixture(ros, path, seconds=0.5)
    bi = bag.info(path)
    listener = ros.add_node(Node("sim_time_listener", context=ros.context,
                                 parameter_overrides=[Parameter("use_sim_time", value=True)]))
    ages = []
    listener.create_subscription(JointState, "measured_js", lambda m: ages.append(
        listener.get_clock().now().nanoseconds * 1e-9 - (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)), 10)
    player = ros.add_node(Node("clock_player", context=ros.context))
    bag.play(player, path, topics=["/measured_js"], clock=True, wait_for_subscribers_s=5.0)
    ros.wait_until(lambda: len(ages) > 20, 5.0, "replayed joint states")
    now = listener.get_clock().now().nanoseconds
    assert bi.start_ns <= now <= bi.end_ns + 1               # the node's clock is the bag's time
    assert np.percentile(np.abs(ages[5:]), 95) < 0.05        # recorded stamps look fresh on that clock


def _count_at_500_hz(ros, pub, seconds):
    """Publish JointStates whose stage_x is a counter 0, 1, 2, ... every 2 ms for ``seconds``; returns how many."""
    sent = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        m = JointState(name=["stage_x"], position=[float(sent)])
        m.header.stamp = ros.node.get_clock().now().to_msg()
        pub.publish(m)
        sent += 1
        time.sleep(0.002)
    return sent


def test_sequence_gaps_count_what_a_writer_sent_and_the_reader_missed():
    # one writer: exact; a second writer numbering from 1 starts a run of its own and hides no loss
    g = bag.SequenceGaps()
    for s in [3, 4, 5, 8, 9, 12]:
        g.add(s)
    assert g.lost == 2 + 2 and g.received == 6
    g2 = bag.SequenceGaps()
    for a, b in zip(range(1, 50), range(1, 50)):
        g2.add(a)
        g2.add(b)
    assert g2.lost == 0
    g2.add(None)  # a middleware without sequence numbers: ignored
    assert g2.received == 98


def test_recorder_counts_the_messages_it_lost_and_stores_them(ros, tmp_path):
    """A reader history of 5 messages taken every 0.3 s loses what a 500 Hz writer sends in between: the count in
    lost() and in the bag's metadata is the writer's count minus what the bag holds (an independent tally)."""
    pub = ros.publisher(JointState, "measured_js", SERVO_QOS)
    path = tmp_path / "lossy"
    rec = bag.Recorder(ros.node, path, ["measured_js"], depth=5, take_period_s=0.3)
    ros.wait_until(lambda: len(rec.subs) == 1 and pub.get_subscription_count(), 5.0, "matching")
    sent = _count_at_500_hz(ros, pub, 1.5)
    time.sleep(0.5)
    rec.close()
    bi = bag.info(path)
    held = bi.topics["/measured_js"][1]
    first = next(m.position[0] for _, _, m in bag.decode_messages(path, ["/measured_js"]))
    last = [m.position[0] for _, _, m in bag.decode_messages(path, ["/measured_js"])][-1]
    expected = int(last - first + 1) - held     # the writer's samples between the first and last kept ones
    print(f"sent {sent}, bag holds {held}, lost {bi.lost}")
    assert expected > 50                         # the test can fail: the reader did fall behind
    assert bi.lost["/measured_js"] == expected == rec.lost()["/measured_js"]
    assert "lost" in bi.text() and str(expected) in bi.text()


def test_a_killed_recorder_leaves_a_bag_readable_up_to_its_last_chunk(ros, tmp_path):
    """SIGKILL the recorder's process mid-recording: the bag has no metadata (said clearly), and `bag recover`
    keeps every message of its complete chunks (closed every second), in order, with an independent check of the
    content (the published counter values)."""
    pub = ros.publisher(JointState, "measured_js", SERVO_QOS)
    path = tmp_path / "killed"
    proc = subprocess.Popen([str(find_executable("ctr_common", "bag")), "record", "-o", str(path), "/measured_js"],
                            env=ros_environment(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        ros.wait_until(lambda: pub.get_subscription_count() >= 1, 20.0, "the recorder's subscription")
        sent = _count_at_500_hz(ros, pub, 3.5)
    finally:
        proc.kill()
        proc.wait(10)
    with pytest.raises(bag.BagError, match="did not finish"):
        bag.info(path)
    out, n = bag.recover(path)
    xs = [m.position[0] for _, _, m in bag.decode_messages(out, ["/measured_js"])]
    print(f"sent {sent}, recovered {n} after SIGKILL")
    assert n == len(xs) and n >= sent // 3      # at least the complete chunks of the first ~2.5 s
    assert np.all(np.diff(xs) >= 1)              # in order, nothing invented
    assert bag.info(out).recovered
