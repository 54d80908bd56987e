"""The console node fed malformed messages on every input, interleaved with good ones, and a malformed websocket
stream (issue 21: bad input is dropped and counted, never a crash).  The node runs as its own process on a free
loopback port; this test is the only publisher on its inputs (tests/fuzz_messages.py's defects).  The console
judges what it shows (non-finite numbers, sizes, encodings); stale stamps and frame ids are the controller's to
refuse, and a keep-last queue overwrites some messages between two drains, so fewer are counted than sent."""
from __future__ import annotations

import asyncio
import json
import math
import socket
import time
import urllib.request

import aiohttp
import numpy as np
import pytest
from ctr_msgs.msg import ControllerState, GuideWireObservation, TipForce
from sensor_msgs.msg import Image, JointState

import fuzz_messages as fm
from ctr_common.node_util import DEFAULT_QOS, IMAGE_QOS, LATCHED_QOS

pytestmark = [pytest.mark.system, pytest.mark.timeout(120)]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _state(port) -> dict:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=3.0) as r:
        return json.loads(r.read())


def _bad_state(i: int) -> ControllerState:
    m = ControllerState(mode=[7, 3, 1][i % 3], fault=["", "x" * 2000, "refused: \u2603"][i % 3],
                        loop_rate=math.nan, loop_period_p99=math.inf)
    m.tip_estimate.x = math.nan
    m.tip_reference.y = math.inf
    return m


async def _ws_flood(port) -> tuple[int, int]:
    """200 malformed messages and 5 binary ones on the stream; (error answers, state updates) received after."""
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
            for i in range(200):
                await ws.send_str(["{", "[]", '{"type": 5}', '{"type": "jog", "deadman": true, "axes": '
                                   '{"stage_x": NaN}}', '{"type": "warp"}', "x" * 10000][i % 6])
            for _ in range(5):
                await ws.send_bytes(b"\x00" * 100)
            errors = states = 0
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end and states < 5:
                m = await ws.receive(timeout=3.0)
                if m.type == aiohttp.WSMsgType.TEXT:
                    d = json.loads(m.data)
                    errors += "error" in d
                    states += "controller" in d
            return errors, states


def test_console_drops_and_counts_malformed_input(ros, node_procs):
    port = _free_port()
    proc = node_procs.start("ctr_console", "console_node", node_name="ctr_console",
                            parameters={"port": port, "joints_topic": "measured_js/throttled"})
    pubs = {"img": ros.publisher(Image, "microscope/image_raw", IMAGE_QOS),
            "obs": ros.publisher(GuideWireObservation, "guidewire/observation", DEFAULT_QOS),
            "force": ros.publisher(TipForce, "force/estimate", DEFAULT_QOS),
            "state": ros.publisher(ControllerState, "controller/state", LATCHED_QOS),
            "js": ros.publisher(JointState, "measured_js/throttled", DEFAULT_QOS)}
    for p in pubs.values():
        ros.wait_for_subscribers(p, 1, timeout=30.0)
    bad = {"img": [lambda t, k=k: fm.bad_image(k, t) for k in fm.IMAGE_KINDS],
           "obs": [lambda t, k=k: fm.bad_observation(k, t) for k in fm.OBSERVATION_KINDS]
           + [lambda t, k=k: fm.bad_observation(k, t) for k in fm.OBSERVATION_PARTIAL_KINDS],
           "force": [lambda t, k=k: fm.bad_force(k, t) for k in {**fm.FORCE_KINDS, **fm.FORCE_NON_PSD_KINDS}],
           "state": [lambda t, i=i: _bad_state(i) for i in range(3)],
           "js": [lambda t, k=k: fm.bad_joint_state(k, t) for k in fm.JOINT_KINDS]}
    good = {"img": lambda t: fm.good_image(t, np.full((48, 64), 120, np.uint8)), "obs": fm.good_observation,
            "force": fm.good_force, "state": lambda t: ControllerState(mode=0), "js": fm.good_joint_state}
    sent = 0
    for i in range(300):                          # 3 s: a bad and a good message on every input every 10 ms
        t = ros.node.get_clock().now().nanoseconds * 1e-9
        for name, p in pubs.items():
            p.publish(bad[name][i % len(bad[name])](t))
            p.publish(good[name](t))
            sent += 1
        if i % 25 == 0:
            _state(port)                          # the page's pace: the node drains its inputs when asked
        time.sleep(0.01)
    time.sleep(0.3)
    st = _state(port)
    dropped = st["dropped"]
    print(f"\n{sent} bad messages sent; the console dropped {dropped}")
    for cause in ("image_malformed", "observation_non_finite", "observation_malformed", "force_non_finite",
                  "joints_non_finite", "joints_malformed"):
        assert dropped.get(cause, 0) > 0, (cause, dropped)
    assert st["controller"]["mode"] == 0 and st["joints"]["stage_x"] == fm.REST["stage_x"]
    errors, states = asyncio.run(_ws_flood(port))
    assert errors >= 150 and states >= 5, (errors, states)
    assert _state(port)["dropped"]["ws_malformed"] >= 150
    assert proc.alive(), proc.log()
    assert "Traceback" not in proc.log()
