"""A process that echoes every ctr_msgs message type: subscribes `echo_in/<Type>`, republishes on
`echo_out/<Type>`. Used by the two-process round-trip test of the interfaces."""
import sys
from pathlib import Path

from rclpy.node import Node

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from msg_tools import CTR_MESSAGES, rclpy_type  # noqa: E402

from ctr_common.node_util import DEFAULT_QOS, run  # noqa: E402


class Echo(Node):
    def __init__(self):
        super().__init__("ctr_msgs_echo")
        self._pubs = {}
        for name in CTR_MESSAGES:
            t = rclpy_type(f"ctr_msgs/msg/{name}")
            pub = self.create_publisher(t, f"echo_out/{name}", DEFAULT_QOS)
            self.create_subscription(t, f"echo_in/{name}", pub.publish, DEFAULT_QOS)
            self._pubs[name] = pub


if __name__ == "__main__":
    sys.exit(run(Echo))
