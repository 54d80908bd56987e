"""ctr_msgs: every interface round-trips through rclpy between two processes, and rclpy's serialisation reads
back identically with rosbags (an independent CDR implementation), compared as decoded messages."""
import random
import subprocess
import sys
from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys import get_types_from_msg

from ctr_common.launch import ros_environment
from msg_tools import CTR_MESSAGES, MSG_DIR, fill, plain, rclpy_type

SERVICES = sorted(p.stem for p in (MSG_DIR / "srv").glob("*.srv"))


def _typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in CTR_MESSAGES:
        types.update(get_types_from_msg((MSG_DIR / "msg" / f"{name}.msg").read_text(), f"ctr_msgs/msg/{name}"))
    for name in SERVICES:
        req, resp = (MSG_DIR / "srv" / f"{name}.srv").read_text().split("---")
        for part, text in (("Request", req), ("Response", resp)):
            # rosbags names a parsed definition <pkg>/<kind>/msg/<Name>; services are <pkg>/srv/<Name>_<Part>
            (defn,) = get_types_from_msg(text, f"ctr_msgs/srv/{name}_{part}").values()
            types[f"ctr_msgs/srv/{name}_{part}"] = defn
    store.register(types)
    return store


def test_every_design_interface_exists():
    assert set(CTR_MESSAGES) == {"GuideWireObservation", "TipForce", "CtrJacobian", "ControllerState",
                                 "OperatorCommand", "SimGroundTruth"}
    assert SERVICES == ["SetMode"]
    from ctr_msgs.msg import ControllerState
    assert (ControllerState.MODE_IDLE, ControllerState.MODE_ORIENT, ControllerState.MODE_ADVANCE,
            ControllerState.MODE_FAULT) == (0, 1, 2, 3)


@pytest.mark.parametrize("full", [f"ctr_msgs/msg/{n}" for n in CTR_MESSAGES]
                         + [f"ctr_msgs/srv/{n}_{p}" for n in SERVICES for p in ("Request", "Response")])
def test_rclpy_serialisation_reads_back_with_rosbags(full):
    store = _typestore()
    pkg, kind, name = full.split("/")
    if kind == "srv":
        srv, part = name.rsplit("_", 1)
        cls = getattr(getattr(__import__(f"{pkg}.srv", fromlist=[srv]), srv), part)
    else:
        cls = rclpy_type(full)
    for seed in range(5):
        msg = fill(cls(), random.Random(seed))
        decoded = store.deserialize_cdr(serialize_message(msg), full)
        assert plain(decoded) == plain(msg)
        # and back: rosbags' serialisation decodes to the same message in rclpy
        from rclpy.serialization import deserialize_message
        again = deserialize_message(bytes(store.serialize_cdr(decoded, full)), cls)
        assert plain(again) == plain(msg)


@pytest.mark.timeout(60)
def test_round_trip_between_two_processes(ros, tmp_path):
    echo = subprocess.Popen([sys.executable, str(Path(__file__).parent / "tools" / "echo_node.py")],
                            env=ros_environment(), stdout=open(tmp_path / "echo.log", "wb"),
                            stderr=subprocess.STDOUT)
    try:
        for i, name in enumerate(CTR_MESSAGES):
            cls = rclpy_type(f"ctr_msgs/msg/{name}")
            sent = fill(cls(), random.Random(100 + i))
            got = ros.collect(cls, f"echo_out/{name}")
            pub = ros.publisher(cls, f"echo_in/{name}")
            ros.wait_for_subscribers(pub, timeout=20.0)
            ros.wait_until(lambda: ros.node.count_publishers(f"echo_out/{name}") >= 1, 20.0, "the echo publisher")
            # matched both ways before the first message (ENVIRONMENT pitfall 7); then publish until echoed
            ros.wait_until(lambda: (pub.publish(sent) or True) and bool(got), 10.0, f"the echo of {name}")
            assert plain(got[0]) == plain(sent), name
    finally:
        echo.terminate()
        echo.wait(timeout=10)
