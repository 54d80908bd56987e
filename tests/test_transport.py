"""The DDS transport of the project's processes (ctr_common.dds): data between two processes goes by UDP on
the loopback and no process opens a Fast DDS shared-memory port, whose interprocess mutex stalled the 1 kHz loops
(docs/safety.md finding 8).  Checked with and without the profile, so that the check itself can fail."""
import subprocess
import sys
import textwrap

import pytest

from ctr_common import dds
from ctr_common.launch import ros_environment

CHILD = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
    from ctr_common.node_util import init_rclpy
    # KEEP_ALL reliable: every sample must reach the reader whatever the scheduling (a keep-last-1 writer may
    # replace a sample the reader has not yet taken, which says nothing about the transport)
    role, n_msgs, qos = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    QOS = (QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE) if qos == "reliable"
           else QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

    def udp_sent():  # datagrams this host has sent, IPv4 and IPv6 (the kernel's counters)
        n = 0
        for path, key in (("/proc/net/snmp", "OutDatagrams"), ("/proc/net/snmp6", "Udp6OutDatagrams")):
            lines = [ln.split() for ln in open(path)]
            if path.endswith("6"):
                n += sum(int(v) for k, v in lines if k == key)
            else:
                rows = [ln for ln in lines if ln[0] == "Udp:"]
                n += int(rows[1][rows[0].index(key)])
        return n
    sent = -1
    init_rclpy()
    node = Node("transport_" + role)
    got = []
    if role == "pub":
        pub = node.create_publisher(JointState, "transport_check", QOS)
        t0 = time.time()
        while pub.get_subscription_count() == 0 and time.time() - t0 < 20:
            time.sleep(0.05)
        time.sleep(0.5)
        u0 = udp_sent()
        for k in range(n_msgs):
            m = JointState(); m.position = [float(k)]; pub.publish(m); time.sleep(0.002)
        sent = udp_sent() - u0
        time.sleep(1.0)
    else:
        node.create_subscription(JointState, "transport_check", lambda m: got.append(m.position[0]), QOS)
        t0 = time.time()
        t_end = 25 if qos == "reliable" else 8
        while time.time() - t0 < t_end and (not got or got[-1] < n_msgs - 1):
            rclpy.spin_once(node, timeout_sec=0.05)
    ports = sorted({l.split()[-1] for l in open("/proc/self/maps") if "/dev/shm/fastrtps_port" in l})
    print("RESULT", role, len(got), ";".join(ports) or "-", sent, flush=True)
    node.destroy_node(); rclpy.shutdown()
""")


def run_pair(env, n_msgs=300, qos="reliable"):
    """{role: (messages received, shared-memory ports mapped, UDP datagrams the host sent while the publisher
    published)} of a publisher and a subscriber process."""
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, role, str(n_msgs), qos], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for role in ("sub", "pub")]
    out = {}
    for p in procs:
        text, _ = p.communicate(timeout=60)
        line = [ln for ln in text.splitlines() if ln.startswith("RESULT")]
        assert p.returncode == 0 and line, text
        _, role, got, ports, sent = line[-1].split()
        out[role] = (int(got), ports, int(sent))
    return out


def test_data_goes_by_udp_and_no_shared_memory_port_is_opened():
    n = 300
    out = run_pair(ros_environment(), n)
    # every message arrived, and with no shared-memory port open in either process UDP carried them
    assert out["sub"][0] == n, f"the subscriber got {out['sub'][0]} of {n} reliable messages"
    assert out["sub"][1] == "-" and out["pub"][1] == "-", f"shared-memory ports mapped: {out}"


def test_without_the_profile_fast_dds_uses_shared_memory():
    """The control experiment: Fast DDS's defaults under LOCALHOST map shared-memory ports (what the profile
    prevents); if this stops holding, the test above no longer shows anything."""
    out = run_pair(ros_environment({"CTR_STENT_DDS_PROFILE": "none", "FASTRTPS_DEFAULT_PROFILES_FILE": ""}), 50)
    assert out["sub"][0] == 50
    if out["pub"][1] == "-":
        pytest.fail(f"no shared-memory port even with Fast DDS's defaults: {out}")


def test_each_sample_is_sent_once():
    """rmw_fastrtps adds a UDPv4 transport of its own under LOCALHOST, and Fast DDS sends a sample through every
    transport that supports the reader's locator: the profile's data locator (UDPv6 ::1) is one that only its own
    transport reaches.  Counted with the kernel's datagram counters while 500 best-effort samples go out (no
    acknowledgements to count besides); the control is the UDPv4 profile, which sends each twice."""
    if not dds.ipv6_loopback_works():
        pytest.skip("no IPv6 loopback here: the suite runs on localhost_udp4.xml, which sends every sample twice")
    n = 500
    out = run_pair(ros_environment(), n, qos="best_effort")
    assert out["sub"][0] >= 0.9 * n, f"the subscriber got {out['sub'][0]} of {n}"
    assert out["pub"][2] < 1.5 * n, f"{out['pub'][2]} datagrams sent for {n} samples"
    twice = run_pair(ros_environment({"CTR_STENT_DDS_PROFILE": str(dds.LOCALHOST4_PROFILE)}), n, qos="best_effort")
    if twice["pub"][2] < 1.8 * n:
        pytest.fail(f"the UDPv4 profile sent {twice['pub'][2]} datagrams for {n} samples: rmw_fastrtps no longer "
                    "duplicates them, and localhost_udp.xml's reason is gone")
