"""The console bound outside loopback (issue 21 acceptance 3), end to end: the console node runs inside a network
namespace this test creates (a veth pair with addresses of its own, 10.213.x.0/30, removed afterwards) and binds
the namespace's end of the pair; the test talks to it from the other end and to no other address.  Without the
token it prints at start, every control action and the stream are refused (401); with it they are served; a
cross-origin request is refused (403) even with it."""
from __future__ import annotations

import asyncio
import json
import os
import re
import shutil
import signal
import subprocess
import time
import urllib.error
import urllib.request

import aiohttp
import pytest

from ctr_common.launch import find_executable, ros_environment

pytestmark = [pytest.mark.system, pytest.mark.timeout(120)]
PORT = 8090


def _ip(*args, ns=None):
    cmd = ["ip", *(["netns", "exec", ns, "ip"] if ns else []), *args]
    subprocess.run(cmd, check=True, capture_output=True, text=True)


@pytest.fixture
def netns():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.fail("the console's network-namespace test needs root and iproute2's `ip` (it creates a namespace "
                    "and a veth pair of its own)", pytrace=False)
    tag = os.getpid() % 100000
    ns, outer, inner = f"ctrc{tag}", f"cc{tag}a", f"cc{tag}b"
    third = 1 + tag % 250
    here, there = f"10.213.{third}.1", f"10.213.{third}.2"
    try:
        _ip("netns", "add", ns)
        _ip("link", "add", outer, "type", "veth", "peer", "name", inner)
        _ip("link", "set", inner, "netns", ns)
        _ip("addr", "add", f"{here}/30", "dev", outer)
        _ip("link", "set", outer, "up")
        _ip("addr", "add", f"{there}/30", "dev", inner, ns=ns)
        _ip("link", "set", inner, "up", ns=ns)
        _ip("link", "set", "lo", "up", ns=ns)       # the node's own DDS traffic stays on the namespace's loopback
        yield ns, there
    finally:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)          # takes its end of the pair
        subprocess.run(["ip", "link", "del", outer], capture_output=True)        # if it is still there


def _request(method, url, body=None, headers=None):
    req = urllib.request.Request(url, method=method, data=None if body is None else json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=3.0) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


async def _ws_status(url) -> int:
    async with aiohttp.ClientSession() as s:
        try:
            async with s.ws_connect(url, timeout=aiohttp.ClientWSTimeout(ws_close=3.0)) as ws:
                m = await ws.receive(timeout=3.0)
                return 200 if m.type == aiohttp.WSMsgType.TEXT else -1
        except aiohttp.WSServerHandshakeError as e:
            return e.status


def test_outside_loopback_the_console_needs_its_token(netns, tmp_path):
    ns, addr = netns
    exe = find_executable("ctr_console", "console_node")
    log = open(tmp_path / "console.log", "w")
    proc = subprocess.Popen(["ip", "netns", "exec", ns, str(exe), "--ros-args", "-p", f"host:={addr}",
                             "-p", f"port:={PORT}"], env=ros_environment(), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    base = f"http://{addr}:{PORT}"
    try:
        token, t_end = None, time.monotonic() + 30.0
        while time.monotonic() < t_end and proc.poll() is None:
            m = re.search(r"token (\S+)", (tmp_path / "console.log").read_text())
            if m and _request("GET", base + "/")[0] == 200:
                token = m.group(1)
                break
            time.sleep(0.3)
        assert token, "the console printed no token / did not serve:\n" + (tmp_path / "console.log").read_text()
        actions = [("POST", "/api/mode", {"mode": "IDLE"}), ("POST", "/api/estop", {"value": True}),
                   ("POST", "/api/auto_orient", {}), ("POST", "/api/vessel", {"start": [0, 0], "end": [80, 0]}),
                   ("GET", "/api/state", None)]
        for method, path, body in actions:
            assert _request(method, base + path, body)[0] == 401, path
            assert _request(method, base + path, body, {"X-Console-Token": "wrong"})[0] == 401, path
        assert asyncio.run(_ws_status(base + "/ws")) == 401
        assert asyncio.run(_ws_status(base + "/ws?token=wrong")) == 401
        # with the token: served (no controller in the namespace: the mode request is answered, not accepted)
        status, text = _request("POST", base + "/api/mode", {"mode": "IDLE"}, {"X-Console-Token": token})
        assert status == 200 and "not available" in json.loads(text)["message"]
        assert _request("GET", base + f"/api/state?token={token}")[0] == 200
        assert asyncio.run(_ws_status(base + f"/ws?token={token}")) == 200
        # cross-origin, even with the token
        assert _request("POST", base + "/api/estop", {"value": True},
                        {"X-Console-Token": token, "Origin": "http://evil.example"})[0] == 403
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
    assert proc.returncode == 0, (tmp_path / "console.log").read_text()
    assert "Traceback" not in (tmp_path / "console.log").read_text()
