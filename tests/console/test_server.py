"""The console's server: the token, the Host and Origin checks, message limits, typed errors."""

from __future__ import annotations

import asyncio
import json
import threading
import time
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

pytest.importorskip("uvicorn")
pytest.importorskip("httpx")

import httpx
import websockets

with warnings.catch_warnings():  # starlette 1.x prefers the httpx2 fork; httpx works the same
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect
from websockets.asyncio.client import connect

from pixelpath.console.hub import ConsoleHub, Scene
from pixelpath.console.plan import ScenarioPlanner
from pixelpath.console.server import ConsoleServer, Security, create_app, is_loopback
from pixelpath.console.sim import SimConsole
from pixelpath.errors import ConfigError
from pixelpath.records import LoopOutput
from pixelpath.scenario import load_example


class Recorder:
    """An operator that records its calls (nothing else)."""

    robots = ("robot",)

    def __init__(self) -> None:
        self.calls: list[tuple[str, Any]] = []

    def set_task(self, robot: Any, task: Any, *, start: bool = True) -> None:
        self.calls.append(("set_task", robot))

    def go(self, robot: Any = None) -> None:
        self.calls.append(("go", robot))

    def pause(self, robot: Any = None) -> None:
        self.calls.append(("pause", robot))

    def stop(self, robot: Any, reason: str = "") -> None:
        self.calls.append(("stop", robot))

    def emergency_stop(self, reason: str = "") -> None:
        self.calls.append(("emergency_stop", None))

    def reset(self, robot: Any = None) -> None:
        self.calls.append(("reset", robot))


def _output(t: float = 0.0) -> LoopOutput:
    values = np.full((1, 11), np.nan)
    values[0, :6] = [0.0, 0.0, 110.0, 640.0, 0.0, 0.0]
    return LoopOutput(t, ("robot",), ("idle",), values, np.zeros((1, 4), dtype=bool))


@pytest.fixture
def hub() -> ConsoleHub:
    scenario = load_example("demo")
    h = ConsoleHub(
        Scene.from_scenario(scenario), operator=Recorder(), planner=ScenarioPlanner(scenario)
    )
    h.on_step(_output())
    return h


def _client(hub: ConsoleHub, host: str, token: str | None) -> TestClient:
    app = create_app(hub, Security(host, 8780, token=token))
    return TestClient(app, base_url="http://127.0.0.1:8780")


# ---------------------------------------------------------------------- tokens
def test_non_loopback_bind_requires_a_token() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")
    assert Security("127.0.0.1", 1).token is None
    generated = Security("0.0.0.0", 1).token
    assert generated is not None and len(generated) >= 32
    assert Security("0.0.0.0", 1).token != generated
    with pytest.raises(ConfigError, match="token"):
        Security("0.0.0.0", 1, token="")


def test_http_needs_the_token(hub: ConsoleHub) -> None:
    # configured as if bound to every interface, served here on loopback
    client = _client(hub, "0.0.0.0", "s3cret")
    for path in ("/", "/static/console.js", "/api/scene", "/nothing"):
        r = client.get(path)
        assert r.status_code == 403, path
        assert "token" in r.json()["message"]
    assert client.get("/?token=wrong").status_code == 403
    assert client.get("/", headers={"Authorization": "token wrong"}).status_code == 403
    ok = client.get("/?token=s3cret")
    assert ok.status_code == 200 and "pixelpath console" in ok.text
    assert "HttpOnly" in ok.headers["set-cookie"] and "SameSite=Strict" in ok.headers["set-cookie"]
    # the page's own requests carry the cookie it got
    assert client.get("/static/console.js").status_code == 200
    fresh = _client(hub, "0.0.0.0", "s3cret")
    assert fresh.get("/api/scene", headers={"Authorization": "token s3cret"}).status_code == 200


def test_websocket_needs_the_token(hub: ConsoleHub) -> None:
    client = _client(hub, "0.0.0.0", "s3cret")
    with pytest.raises(WebSocketDisconnect) as exc, client.websocket_connect("/ws"):
        pass
    assert exc.value.code == 1008
    with client.websocket_connect("/ws?token=s3cret") as ws:
        assert ws.receive_json()["type"] == "hello"


def test_loopback_without_a_token_refuses_foreign_host_names(hub: ConsoleHub) -> None:
    client = _client(hub, "127.0.0.1", None)
    assert client.get("/").status_code == 200
    assert client.get("/", headers={"Host": "localhost:8780"}).status_code == 200
    r = client.get("/", headers={"Host": "attacker.example:8780"})  # DNS rebinding
    assert r.status_code == 403


# ---------------------------------------------------------------------- a real server
@pytest.fixture
def server(hub: ConsoleHub) -> Iterator[ConsoleServer]:
    srv = ConsoleServer(hub, host="127.0.0.1", port=0, token="s3cret")
    srv.start()
    try:
        yield srv
    finally:
        srv.close()


def test_real_server_refuses_websockets_without_token_or_from_a_foreign_origin(
    server: ConsoleServer,
) -> None:
    base = f"ws://127.0.0.1:{server.port}/ws"
    own = f"http://127.0.0.1:{server.port}"

    async def attempt(url: str, origin: str | None) -> str:
        try:
            async with connect(url, origin=origin) as ws:  # type: ignore[arg-type]
                return str(json.loads(await ws.recv())["type"])
        except websockets.exceptions.InvalidStatus as exc:
            return f"refused {exc.response.status_code}"

    assert asyncio.run(attempt(base, own)) == "refused 403"
    assert asyncio.run(attempt(base + "?token=nope", own)) == "refused 403"
    assert asyncio.run(attempt(base + "?token=s3cret", "http://evil.example")) == "refused 403"
    assert asyncio.run(attempt(base + "?token=s3cret", f"http://127.0.0.1:{server.port + 1}")) == (
        "refused 403"
    )
    assert asyncio.run(attempt(base + "?token=s3cret", own)) == "hello"
    assert httpx.get(own + "/").status_code == 403
    assert httpx.get(own + "/?token=s3cret").status_code == 200


# ---------------------------------------------------------------------- messages
def _exchange(client: TestClient, messages: list[str]) -> list[dict[str, Any]]:
    replies = []
    with client.websocket_connect("/ws", headers={"host": "127.0.0.1:8780"}) as ws:
        assert ws.receive_json()["type"] == "hello"
        assert ws.receive_json()["type"] == "paths"
        for m in messages:
            ws.send_text(m)
            while True:
                reply = ws.receive_json()
                if reply["type"] in ("error", "ok", "preview"):
                    replies.append(reply)
                    break
    return replies


def test_bad_messages_get_typed_errors_and_change_nothing(hub: ConsoleHub) -> None:
    client = _client(hub, "127.0.0.1", None)
    bad = [
        "not json",
        "[1, 2]",
        json.dumps({"type": "warp"}),
        json.dumps({"type": "go", "robot": "robot", "extra": 1}),
        json.dumps({"type": "preview", "robot": "robot", "waypoints_px": [[1, "x"]]}),
        '{"type": "set_path", "robot": "robot", "waypoints_px": [[300, NaN]]}',
        json.dumps({"type": "set_path", "robot": "robot", "waypoints_px": [[300, 600]] * 201}),
        json.dumps({"type": "go", "robot": "nobody", "id": 7}),
        json.dumps({"type": "set_path", "robot": "robot", "waypoints_px": [[400, 300]], "id": 8}),
        json.dumps({"type": "set_path", "robot": "robot", "waypoints_px": [[2000, 300]]}),
        json.dumps({"type": "go", "robot": "robot", "pad": "x" * 70_000}),
    ]
    replies = _exchange(client, bad)
    codes = [r["code"] for r in replies]
    assert codes == ["bad_message"] * 7 + ["unknown_robot", "infeasible", "infeasible", "too_large"]
    assert all(r["type"] == "error" and r["message"] for r in replies)
    assert replies[7]["ref"] == 7 and replies[8]["ref"] == 8
    assert "crate" in replies[8]["message"]
    assert "outside the image" in replies[9]["message"]
    assert hub.operator is not None and hub.operator.calls == []  # type: ignore[attr-defined]
    # good ones still work after the bad ones
    ok = _exchange(client, [json.dumps({"type": "go", "robot": "robot"})])
    assert ok[0]["type"] == "ok"
    assert hub.operator.calls == [("go", "robot")]  # type: ignore[attr-defined]


def test_rate_limit() -> None:
    scenario = load_example("demo")
    hub = ConsoleHub(Scene.from_scenario(scenario), operator=Recorder())
    app = create_app(hub, Security("127.0.0.1", 8780, rate_per_s=1.0, burst=3.0))
    client = TestClient(app, base_url="http://127.0.0.1:8780")
    replies = _exchange(client, [json.dumps({"type": "pause"})] * 5)
    assert [r["type"] for r in replies[:3]] == ["ok"] * 3
    assert [r.get("code") for r in replies[3:]] == ["rate_limited"] * 2
    assert len(hub.operator.calls) == 3  # type: ignore[union-attr]


def test_read_only_hub_refuses_commands() -> None:
    hub = ConsoleHub(Scene.from_scenario(load_example("demo")))
    client = TestClient(
        create_app(hub, Security("127.0.0.1", 8780)), base_url="http://127.0.0.1:8780"
    )
    replies = _exchange(client, [json.dumps({"type": "emergency_stop"})])
    assert replies[0]["code"] == "read_only"


def test_garbage_does_not_disturb_the_running_loop() -> None:
    """A flood of bad and oversized messages against the live world: the loop keeps its pace,
    no robot changes state, nothing reaches the operator queue."""
    con = SimConsole(load_example("demo"), port=0, speed=1.0)
    con.start()
    thread = threading.Thread(target=con.run, daemon=True)
    thread.start()
    try:
        time.sleep(0.3)
        steps0, t0 = con.steps, time.monotonic()

        async def flood() -> list[str]:
            url = f"ws://127.0.0.1:{con.server.port}/ws"
            codes = []
            async with connect(url, max_size=None) as ws:
                for m in ["{", json.dumps({"type": "go", "robot": 3}), "x" * 100_000] * 10:
                    await ws.send(m)
                while len(codes) < 30:
                    msg = await ws.recv()
                    if isinstance(msg, str) and json.loads(msg)["type"] == "error":
                        codes.append(json.loads(msg)["code"])
                # beyond the protocol's limit (1 MiB): the connection is closed
                await ws.send("y" * (2 << 20))
                try:
                    while True:
                        await ws.recv()
                except websockets.exceptions.ConnectionClosed as exc:
                    codes.append(f"closed {exc.rcvd.code if exc.rcvd else None}")
            return codes

        codes = asyncio.run(flood())
        assert codes[:30].count("bad_message") == 10 and codes[:30].count("too_large") == 10
        assert codes[:30].count("unknown_robot") == 10
        assert codes[-1] == "closed 1009"
        time.sleep(0.3)
        # the loop kept (at least half) its 30 Hz pace through the flood, whatever the machine's load
        assert con.steps - steps0 >= 0.5 * 30 * (time.monotonic() - t0) >= 0.5 * 30 * 0.3
        assert all(o.state == ("idle",) for o in list(con.hub.trace))
        assert list(con.hub.commands) == []
        assert not con.loop._ops
    finally:
        con.close()
        thread.join(10.0)
