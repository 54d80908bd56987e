"""ctr_console.server with a stand-in backend (no ROS): the page, the stream, the control actions, the access rule
applied to each, and malformed input answered and counted without ending the stream."""
import asyncio
import concurrent.futures
import json

import pytest
from aiohttp.test_utils import TestClient, TestServer

from ctr_console.server import make_app

TOKEN = "tok-123"


class Backend:
    def __init__(self):
        self.calls, self.drops, self.jogs = [], [], []

    def snapshot(self):
        return {"controller": {"mode": 0, "tip_reference": [float("nan"), 1.0, float("inf")]}, "stale": []}

    def frame(self):
        return (1, b"\xff\xd8jpeg")

    def _done(self, what):
        self.calls.append(what)
        f = concurrent.futures.Future()
        f.set_result((True, what))
        return f

    def set_mode(self, name):
        return self._done(f"mode {name}")

    def auto_orient(self):
        return self._done("auto")

    def set_vessel(self, start, end):
        if start is None:
            raise ValueError("drag needs two finite pixel points")
        return self._done(f"vessel {start} {end}")

    def estop(self, value):
        self.calls.append(f"estop {value}")

    def jog(self, msg):
        if msg.get("deadman") not in (True, False):
            raise ValueError("jog: 'deadman' must be true or false")
        self.jogs.append(msg)

    def dropped(self, cause):
        self.drops.append(cause)


def run(bind_host, token, body):
    backend = Backend()

    async def main():
        async with TestClient(TestServer(make_app(backend, bind_host, token))) as client:
            await body(client, backend)

    asyncio.run(main())
    return backend


def test_loopback_console_serves_page_stream_and_actions():
    async def body(client, backend):
        r = await client.get("/")
        assert r.status == 200 and "E-STOP" in await r.text()
        assert (await client.get("/static/console.js")).status == 200
        r = await client.post("/api/mode", json={"mode": "ORIENT"})
        assert (await r.json()) == {"accepted": True, "message": "mode ORIENT"}
        assert (await client.post("/api/mode", json={"mode": "WARP"})).status == 400
        assert (await client.post("/api/estop", json={"value": True})).status == 200
        assert (await client.post("/api/vessel", json={"start": [1, 2], "end": [40, 50]})).status == 200
        assert (await client.post("/api/vessel", json={})).status == 400
        r = await client.post("/api/mode", data="{not json", headers={"Content-Type": "application/json"})
        assert r.status == 400
        ws = await client.ws_connect("/ws")
        got = {"text": 0, "bytes": 0}
        await ws.send_str("{malformed")
        await ws.send_str(json.dumps({"type": "jog", "deadman": "yes"}))
        await ws.send_str(json.dumps({"type": "jog", "deadman": True, "axes": {"stage_x": 0.5}}))
        errors = []
        for _ in range(8):
            m = await ws.receive(timeout=2.0)
            if m.type.name == "BINARY":
                got["bytes"] += 1
            else:
                got["text"] += 1
                if "error" in json.loads(m.data):
                    errors.append(json.loads(m.data)["error"])
        state = json.loads((await (await client.get("/api/state")).text()).replace("NaN", "bad"))
        assert state["controller"]["tip_reference"] == [None, 1.0, None]     # JSON without NaN
        assert got["bytes"] == 1 and got["text"] >= 3       # the frame once (one sequence number), state repeated
        assert any("malformed JSON" in e for e in errors) and any("deadman" in e for e in errors)
        await ws.close()
        await asyncio.sleep(0.05)
        assert backend.jogs[0]["axes"] == {"stage_x": 0.5} and backend.jogs[-1]["deadman"] is False  # closed page
        assert backend.calls == ["mode ORIENT", "estop True", "vessel [1, 2] [40, 50]"]
        assert backend.drops.count("ws_malformed") == 2

    run("127.0.0.1", "", body)


@pytest.mark.parametrize("bind", ["0.0.0.0", "10.200.1.1"])
def test_outside_loopback_every_action_and_the_stream_need_the_token(bind):
    async def body(client, backend):
        assert (await client.get("/")).status == 200              # the page itself holds nothing
        for path, js in (("/api/mode", {"mode": "IDLE"}), ("/api/estop", {"value": True}), ("/api/auto_orient", {}),
                         ("/api/vessel", {"start": [0, 0], "end": [50, 0]})):
            assert (await client.post(path, json=js)).status == 401, path
            assert (await client.post(path, json=js, headers={"X-Console-Token": "bad"})).status == 401, path
        assert (await client.get("/api/state")).status == 401
        r = await client.get("/ws")
        assert r.status == 401
        assert backend.calls == []
        ok = await client.post("/api/mode?token=" + TOKEN, json={"mode": "IDLE"})
        assert ok.status == 200
        ws = await client.ws_connect("/ws?token=" + TOKEN)
        assert (await ws.receive(timeout=2.0)).type.name == "TEXT"
        await ws.close()
        # cross-origin, even with the token
        r = await client.post("/api/estop", json={"value": True},
                              headers={"X-Console-Token": TOKEN, "Origin": "http://evil.example"})
        assert r.status == 403
        assert backend.calls == ["mode IDLE"]

    run(bind, TOKEN, body)
