"""The view's server in-process on 127.0.0.1: commands, refusals, and clients that do not
read, too many clients, and garbage from clients."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
import pytest

from ardrone_autoland.config import LandingConfig
from ardrone_autoland.recorder import FlightRecorder, read_flight
from ardrone_autoland.view.hub import FRAME_MAGIC, LiveHub, ViewSink
from ardrone_autoland.view.model import ViewModel
from ardrone_autoland.view.server import TOKEN_HEADER, ViewServer


def _server(hub: LiveHub, **kwargs: Any) -> ViewServer:
    return ViewServer(host="127.0.0.1", port=0, hub=hub, **kwargs)


def _hub() -> LiveHub:
    return LiveHub(ViewModel(LandingConfig()), state_hz=50.0)


async def test_read_only_server_refuses_commands_and_has_no_token_in_the_page() -> None:
    async with _server(_hub()) as server, aiohttp.ClientSession() as http:
        page = await (await http.get(server.url)).text()
        assert '"control": false' in page and '"token": null' in page
        for headers in ({}, {TOKEN_HEADER: server.token}):
            r = await http.post(
                server.url + "api/command", json={"action": "land"}, headers=headers
            )
            assert r.status == 403
        assert server.commands == []


async def test_control_needs_the_pages_token_and_a_confirmed_emergency() -> None:
    actions: list[str] = []
    recorded: list[tuple[str, dict[str, Any]]] = []
    server = _server(
        _hub(),
        control=True,
        on_command=actions.append,
        record_event=lambda kind, t_s, **f: recorded.append((kind, f)),
    )
    async with server, aiohttp.ClientSession() as http:
        page = await (await http.get(server.url)).text()
        config = json.loads(page.split('type="application/json">')[1].split("</script>")[0])
        token = config["token"]
        url = server.url + "api/command"
        assert (await http.post(url, json={"action": "land"})).status == 403
        bad = {TOKEN_HEADER: token[:-1] + "x"}
        assert (await http.post(url, json={"action": "land"}, headers=bad)).status == 403
        ok = {TOKEN_HEADER: token}
        assert (await http.post(url, data="not json", headers=ok)).status == 400
        assert (await http.post(url, json={"action": "takeoff"}, headers=ok)).status == 400
        assert (await http.post(url, json={"action": "emergency"}, headers=ok)).status == 400
        assert actions == []
        assert (await http.post(url, json={"action": "land"}, headers=ok)).status == 200
        r = await http.post(url, json={"action": "emergency", "confirm": True}, headers=ok)
        assert r.status == 200
    assert actions == ["land", "emergency"]
    assert [(k, f["event"], f["action"]) for k, f in recorded] == [
        ("event", "view_command", "land"),
        ("event", "view_command", "emergency"),
    ]


async def test_a_foreign_host_header_is_refused_on_loopback() -> None:
    async with _server(_hub()) as server, aiohttp.ClientSession() as http:
        r = await http.get(server.url, headers={"Host": "attacker.example:80"})
        assert r.status == 403
        r = await http.get(server.url, headers={"Host": f"localhost:{server.port}"})
        assert r.status == 200
        assert (await http.get(server.url + "static/..%2fserver.py")).status == 404
        assert (await http.get(server.url + "static/view.js")).status == 200


def _frame_image() -> np.ndarray:
    rng = np.random.default_rng(0)
    # Noise does not compress: about 200 kB of JPEG per frame, to fill socket buffers.
    return rng.integers(0, 255, (360, 640, 3), dtype=np.uint8)


async def _feed_frames(hub: LiveHub, n: int, period_s: float = 0.02) -> None:
    image = _frame_image()
    for i in range(n):
        hub.feed("tick", float(i), {"estimate": _est(i), "controller": {"phase": "CENTER"}})
        hub.add_frame(image, float(i), None)
        await asyncio.sleep(period_s)


def _est(i: int) -> dict[str, Any]:
    return {
        "time_s": float(i),
        "position_m": [0.01 * i, 0.0, 1.0],
        "velocity_m_s": [0.0, 0.0, 0.0],
        "yaw_rad": 0.0,
        "position_std_m": [0.01, 0.01, 0.01],
        "last_fix_s": None,
    }


async def test_a_client_that_never_reads_is_dropped_and_others_keep_getting_frames() -> None:
    hub = _hub()
    server = _server(hub, send_timeout_s=0.5, writer_limit_bytes=64 * 1024)
    async with server, aiohttp.ClientSession() as http:
        # A raw websocket handshake, then silence: it never reads a byte.
        host, port = "127.0.0.1", server.port
        stalled = socket.create_connection((host, port))
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.sendall(
            (
                f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                "Sec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )
        frames = 0

        async def count_frames(ws: aiohttp.ClientWebSocketResponse) -> None:
            nonlocal frames
            async for msg in ws:
                if msg.type == aiohttp.WSMsgType.BINARY:
                    assert msg.data[:4] == FRAME_MAGIC
                    n = struct.unpack("<I", msg.data[4:8])[0]
                    assert json.loads(msg.data[8 : 8 + n])["width"] == 640
                    frames += 1

        async with http.ws_connect(server.url + "ws") as ws:
            counter = asyncio.create_task(count_frames(ws))
            await _feed_frames(hub, 150)
            await asyncio.sleep(0.5)
            counter.cancel()
        await asyncio.sleep(0.1)
        assert hub.clients == 0  # the stalled one was cut off, not left holding a place
        stalled.close()
    assert server.clients_dropped == 1
    assert frames >= 20
    # Newest wins: each frame was encoded at most once, whatever the number of clients.
    assert hub.frames_encoded <= 150


async def test_clients_beyond_the_cap_are_refused_and_garbage_is_ignored() -> None:
    hub = _hub()
    async with _server(hub, max_clients=3) as server, aiohttp.ClientSession() as http:
        sockets = [await http.ws_connect(server.url + "ws") for _ in range(3)]
        with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
            await http.ws_connect(server.url + "ws")
        assert refused.value.status == 503
        # A client sending junk (text, binary, too big) is closed or ignored, not fatal.
        await sockets[0].send_str("{not json")
        await sockets[0].send_bytes(b"\x00" * 10_000)
        hub.feed("tick", 1.0, {"estimate": _est(1), "controller": {"phase": "CENTER"}})
        async with asyncio.timeout(5.0):
            while True:
                msg = await sockets[1].receive()
                snapshot = json.loads(msg.data)["snapshot"]
                if "x_m" in snapshot:
                    break
        assert snapshot["x_m"] == 0.01
        # The oversized message cut its sender off (the server answers 1009, message too
        # big, and drops the connection); only it.
        async with asyncio.timeout(5.0):
            while (msg := await sockets[0].receive()).type == aiohttp.WSMsgType.TEXT:
                pass
        assert msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED)
        assert sockets[0].closed and not sockets[1].closed
        for ws in sockets:
            await ws.close()
        await asyncio.sleep(0.05)
        assert hub.clients == 0
        # The cap counts open sockets: a new client gets in again.
        ws = await http.ws_connect(server.url + "ws")
        await ws.close()


async def test_view_sink_writes_the_same_flight_file_as_the_recorder_alone(tmp_path: Path) -> None:
    est = {"time_s": 1.0, "position_m": [0.1, 0.0, 1.0], "velocity_m_s": [0, 0, 0],
           "yaw_rad": 0.0, "position_std_m": [0.1, 0.1, 0.1], "last_fix_s": None}  # fmt: skip
    records: list[tuple[str, float, dict[str, Any]]] = [
        ("start", 1.0, {"position_m": (0.0, 0.0, 1.0)}),
        ("phase", 1.0, {"previous": "takeoff", "phase": "APPROACH"}),
        ("tick", 1.01, {"estimate": est, "controller": {"phase": "APPROACH"}}),
        ("detection", 1.02, {"received_s": 1.0, "capture_s": 0.99, "observation": None}),
        ("strange", 1.03, {"value": float("nan")}),
    ]
    for name, use_sink in (("direct", False), ("sink", True)):
        rec = FlightRecorder(tmp_path / name, video=False).open({"config": {}})
        target: Any = ViewSink(_hub(), rec) if use_sink else rec
        for kind, t, fields in records:
            target.record(kind, t, **fields)
        rec.close()
    a, b = read_flight(tmp_path / "direct"), read_flight(tmp_path / "sink")
    assert a.records == b.records and len(a.records) == 5


def test_a_view_bug_never_reaches_the_mission() -> None:
    hub = _hub()
    sink = ViewSink(hub)
    sink.record("tick", 1.0, estimate={"broken": True})  # the model cannot read it
    sink.add_frame(np.zeros((2, 2, 3), np.uint8), 1.0, None)
    assert hub.errors == 1
