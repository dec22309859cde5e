"""The view's command-line options: refusals before anything flies, the Ctrl-C path of the
buttons, and `fly --sim --view` with a hundred rough clients."""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from view_helpers import fly_with_view, read_records

from ardrone_autoland.cli import main
from ardrone_autoland.cli.fly import _Interrupts


@pytest.mark.parametrize(
    "args",
    [["--view-control"], ["--view-port", "9000"], ["--view-host", "127.0.0.2"]],
)
def test_view_options_without_view_are_refused(args: list[str]) -> None:
    result = CliRunner().invoke(main, ["fly", "--sim", *args])
    assert result.exit_code == 2
    assert "needs --view" in result.output


def test_a_busy_view_port_stops_before_take_off(tmp_path: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        result = subprocess.run(
            [sys.executable, "-m", "ardrone_autoland", "fly", "--sim", "--view", "--view-port",
             str(port), "--record", str(tmp_path / "f"), "--log-json"],
            capture_output=True, text=True, timeout=60, cwd=tmp_path, check=False,
        )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert "cannot serve the view" in result.stdout
    kinds = [r["kind"] for r in read_records(tmp_path / "f")]
    assert "tick" not in kinds and not any(k == "event" for k in kinds)  # never took off


def test_autoland_view_refuses_a_folder_that_is_not_a_flight(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["view", str(tmp_path), "--view-port", "0"])
    assert result.exit_code == 1
    assert "no flight.jsonl" in result.output


class _Drone:
    airborne = True  # what the Ctrl-C handler asks before it lands

    def __init__(self) -> None:
        self.sent: list[str] = []

    def land(self) -> None:
        self.sent.append("land")

    def emergency(self) -> None:
        self.sent.append("emergency")


async def test_buttons_are_the_first_and_second_ctrl_c() -> None:
    async def flying() -> None:
        await asyncio.sleep(10)

    for action, sent, count in (("land", ["land"], 1), ("emergency", ["land", "emergency"], 2)):
        interrupts = _Interrupts(None)
        drone = _Drone()
        interrupts.drone = drone  # type: ignore[assignment]
        task = asyncio.create_task(flying())
        interrupts.landing_task = task
        interrupts.request(action)  # type: ignore[arg-type]
        interrupts.request(action)  # type: ignore[arg-type]  # a double click does not add
        assert drone.sent == sent and interrupts.count == count
        await asyncio.sleep(0)
        assert task.cancelled()
    # Not flying (connecting, or landed): a button does nothing.
    idle = _Interrupts(None)
    idle.request("emergency")
    assert idle.count == 0


async def _rough_clients(
    url: str, n: int, seconds: float, stalled: list[socket.socket]
) -> dict[str, int]:
    """n clients for ``seconds``: a third read everything, a third connect, send junk and
    leave, and a third never read (left in ``stalled``, for the caller to close: they
    are cut off once their buffers fill, after the send deadline). Bounded in count and
    time, loopback only."""
    import aiohttp

    counts = {"frames": 0, "states": 0, "refused": 0, "readers": 0}
    host_port = url.split("//")[1].rstrip("/")
    host, port = host_port.rsplit(":", 1)

    async def reader(http: aiohttp.ClientSession) -> None:
        try:
            async with http.ws_connect(url + "ws") as ws:
                counts["readers"] += 1
                async for msg in ws:
                    if msg.type == aiohttp.WSMsgType.BINARY:
                        counts["frames"] += 1
                    elif msg.type == aiohttp.WSMsgType.TEXT:
                        counts["states"] += 1
        except aiohttp.WSServerHandshakeError:
            counts["refused"] += 1

    async def junk(http: aiohttp.ClientSession) -> None:
        for _ in range(3):
            try:
                async with http.ws_connect(url + "ws") as ws:
                    await ws.send_bytes(b"\xff" * 5000)
                    await ws.send_str("hello")
            except (aiohttp.ClientError, ConnectionError):
                pass
            await asyncio.sleep(0.3)

    def stall() -> None:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connect: the window
        s.connect((host, int(port)))
        s.sendall(
            (
                f"GET /ws HTTP/1.1\r\nHost: {host_port}\r\nUpgrade: websocket\r\n"
                "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                "Sec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )
        stalled.append(s)

    async with aiohttp.ClientSession() as http:
        for _ in range(n // 3):
            stall()
        tasks = [asyncio.create_task(reader(http)) for _ in range(n // 3)]
        tasks += [asyncio.create_task(junk(http)) for _ in range(n - 2 * (n // 3))]
        await asyncio.sleep(seconds)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return counts


@pytest.mark.slow
def test_a_hundred_rough_clients_do_not_disturb_the_landing(tmp_path: Path) -> None:
    proc, url, record = fly_with_view(tmp_path)
    stalled: list[socket.socket] = []
    try:
        counts = asyncio.run(_rough_clients(url, 100, 8.0, stalled))
    finally:
        code = proc.wait(timeout_s=90.0)
        for s in stalled:
            s.close()
    assert code == 0, proc.stdout + "\n".join(proc.stderr_lines[-20:])
    assert "landed" in proc.stdout
    assert counts["readers"] >= 30 and counts["frames"] > 100, counts
    summary: dict[str, Any] = json.loads((record / "summary.json").read_text())
    assert summary["on_marker"] is True
    dropped = [e for e in proc.log_events() if e.get("event") == "view_client_dropped"]
    assert dropped, "the clients that never read were not cut off"
    errors = [e for e in proc.log_events() if e.get("event") == "view_error"]
    assert not errors, errors
    assert "tick" in {r["kind"] for r in read_records(record)}
