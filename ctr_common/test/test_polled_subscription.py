"""ctr_common.node_util.PolledSubscription: messages taken by the caller, never by the executor."""
import time

from sensor_msgs.msg import JointState

from ctr_common.node_util import SERVO_QOS, PolledSubscription


def _wait(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_take_all_gives_each_message_once_in_order_and_nothing_after_close(ros):
    pub = ros.publisher(JointState, "polled_js", SERVO_QOS)
    sub = PolledSubscription(ros.node, JointState, "polled_js", SERVO_QOS)
    try:
        assert _wait(lambda: pub.get_subscription_count() >= 1), "the polled reader never matched"
        got = []

        def taken(count):
            got.extend(sub.take_all())
            return len(got) >= count
        for k in range(5):
            pub.publish(JointState(name=["a"], position=[float(k)]))
            assert _wait(lambda: taken(k + 1), 2.0), f"message {k} not taken"
        assert [m.position[0] for m in got] == [0.0, 1.0, 2.0, 3.0, 4.0]
        assert sub.take_all() == []                     # each message once
        # KEEP_LAST 1 (SERVO_QOS, docs/architecture.md): of a burst between two takes only the newest is kept
        for k in (10.0, 11.0, 12.0):
            pub.publish(JointState(name=["a"], position=[k]))
        time.sleep(0.2)
        assert [m.position[0] for m in sub.take_all()] == [12.0]
        # in the ROS graph, but not among the node's subscriptions that an executor waits on
        assert ros.node.count_subscribers("polled_js") >= 1
        assert all(s.topic_name != "/polled_js" for s in ros.node.subscriptions)
    finally:
        sub.close()
    pub.publish(JointState(name=["a"], position=[1.0]))
    time.sleep(0.1)
    assert sub.take_all() == []
    sub.close()                                         # idempotent


def test_wait_blocks_until_a_message_and_a_feed_calls_back_in_order(ros):
    import threading

    from ctr_common.node_util import DEFAULT_QOS, SubscriptionFeed

    pub = ros.publisher(JointState, "polled_wait", DEFAULT_QOS)
    sub = PolledSubscription(ros.node, JointState, "polled_wait", DEFAULT_QOS)
    got, thread_names, done = [], set(), threading.Event()

    def callback(msg):
        got.append(msg.position[0])
        thread_names.add(threading.current_thread().name)
        if len(got) == 3:
            done.set()
    feed = SubscriptionFeed(ros.node, JointState, "polled_wait", DEFAULT_QOS, callback, "test-feed")
    try:
        assert _wait(lambda: pub.get_subscription_count() >= 2), "the polled readers never matched"
        t0 = time.monotonic()
        assert sub.wait(0.3) is False and time.monotonic() - t0 >= 0.25   # nothing there: the whole timeout
        pub.publish(JointState(name=["a"], position=[1.0]))
        assert sub.wait(2.0) is True and [m.position[0] for m in sub.take_all()] == [1.0]
        for k in (2.0, 3.0):
            pub.publish(JointState(name=["a"], position=[k]))
        assert done.wait(5.0), f"the feed called back {got}"
        assert got == [1.0, 2.0, 3.0] and thread_names == {"test-feed"}   # in order, on the feed's thread
    finally:
        feed.close()
        sub.close()
    assert sub.wait(0.1) is False
