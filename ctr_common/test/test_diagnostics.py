"""ctr_common.node_util.Diagnostics: publishing tolerates a counter added while it runs (a worker thread's first
drop of a new cause, e.g. vision's frame_processing, may come in the middle of the 1 Hz publication)."""
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from ctr_common.node_util import Diagnostics
from ctr_common.validate import DropCounter


class _AddsACounterWhileRead(DropCounter):
    """A counter whose reading (as_dict, Python code inside the publication's loop) adds another counter, as a
    worker thread would at that moment: deterministic, where two threads would only race."""

    def __init__(self, diag):
        super().__init__()
        self.diag = diag

    def as_dict(self, prefix=""):
        self.diag.counter(f"added_while_publishing_{len(self.diag.counters)}").drop("late")
        return super().as_dict(prefix)


def test_a_counter_added_during_publication_neither_raises_nor_is_lost(ros):
    node = ros.add_node(Node("diag_under_test", context=ros.context))
    got = ros.collect(DiagnosticArray, "diagnostics")
    diag = Diagnostics(node, period_s=60.0)        # published by hand below
    diag.counter("first").ok()
    diag.counters["reader"] = _AddsACounterWhileRead(diag)
    diag.publish()                                  # iterating the live dict here raised RuntimeError
    diag.publish()
    ros.wait_until(lambda: len(got) >= 2, 5.0, "two diagnostics")
    keys = {kv.key for kv in got[-1].status[0].values}
    # the second publication shows the counter the first one added
    assert {"first.accepted", "reader.accepted", "added_while_publishing_2.dropped_late"} <= keys
