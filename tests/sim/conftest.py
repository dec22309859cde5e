"""Fixtures for tests that need a running fake drone.

``fake_drone``: a :class:`FakeDrone` on 127.0.0.1 with ephemeral ports, default
Scenario; pass another one with ``@pytest.mark.parametrize("fake_drone", [Scenario(...)],
indirect=True)``.

``raw_client``: a factory for :class:`RawClient`, a deliberately dumb client built only
from the codecs (no transport/, no drone.py), for testing the server's wire behaviour.

``start_autoland_sim``: a factory running ``autoland sim`` in a subprocess, as a user
does, returning it and its ready line; stopped with Ctrl-C at teardown.
"""

from __future__ import annotations

import asyncio
import os
import select
import signal
import subprocess
import sys
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Any

import pytest

from ardrone_autoland.protocol import at
from ardrone_autoland.protocol.navdata import Navdata, parse_navdata
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario


@pytest.fixture
async def fake_drone(request: pytest.FixtureRequest) -> AsyncIterator[FakeDrone]:
    scenario = getattr(request, "param", None) or Scenario()
    async with FakeDrone("127.0.0.1", scenario=scenario) as drone:
        yield drone


class _Collector(asyncio.DatagramProtocol):
    def __init__(self, sink: list[tuple[float, bytes]]) -> None:
        self.sink = sink

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.sink.append((asyncio.get_running_loop().time(), data))


class RawClient:
    """AT out, navdata in, by hand. ``received`` keeps (loop time, datagram) pairs."""

    def __init__(self, drone: FakeDrone) -> None:
        self.drone = drone
        self.seq = 0
        self.received: list[tuple[float, bytes]] = []
        self._at: asyncio.DatagramTransport | None = None
        self._nav: asyncio.DatagramTransport | None = None

    async def __aenter__(self) -> RawClient:
        loop = asyncio.get_running_loop()
        self._at, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, remote_addr=("127.0.0.1", self.drone.at_port)
        )
        self._nav, _ = await loop.create_datagram_endpoint(
            lambda: _Collector(self.received), remote_addr=("127.0.0.1", self.drone.navdata_port)
        )
        return self

    async def __aexit__(self, *exc: object) -> None:
        for transport in (self._at, self._nav):
            if transport is not None:
                transport.close()

    def subscribe(self) -> None:
        assert self._nav is not None
        self._nav.sendto(b"\x01\x00\x00\x00")

    def send(self, *commands: at.AtCommand) -> None:
        assert self._at is not None
        encoded = []
        for command in commands:
            self.seq += 1
            encoded.append(at.encode(command, self.seq))
        for datagram in at.pack(encoded):
            self._at.sendto(datagram)

    def send_raw(self, datagram: bytes) -> None:
        assert self._at is not None
        self._at.sendto(datagram)

    def navdata(self) -> list[Navdata]:
        return [parse_navdata(d) for _, d in self.received]

    def clear(self) -> None:
        self.received.clear()

    async def keep_alive(self, duration_s: float, *commands: at.AtCommand) -> None:
        """Send ``commands`` (or COMWDG) every 30 ms for ``duration_s``, like a client."""
        loop = asyncio.get_running_loop()
        end = loop.time() + duration_s
        while loop.time() < end:
            self.send(*(commands or (at.Comwdg(),)))
            await asyncio.sleep(0.03)

    async def until(
        self, predicate: Callable[[], bool], timeout_s: float, *commands: at.AtCommand
    ) -> bool:
        """Send ``commands`` every 30 ms until ``predicate()``; False on timeout."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while loop.time() < end:
            if predicate():
                return True
            self.send(*(commands or (at.Comwdg(),)))
            await asyncio.sleep(0.03)
        return predicate()


@pytest.fixture
def raw_client() -> type[RawClient]:
    return RawClient


@pytest.fixture
def start_autoland_sim() -> Iterator[Callable[..., tuple[subprocess.Popen[str], str]]]:
    """``start(*args)`` runs ``python -m ardrone_autoland sim *args`` as a user would and
    returns the process and its first stdout line (the test fails, with stderr, if no
    "ready" line comes within ``timeout_s``). Processes still running at teardown get a
    Ctrl-C (SIGINT), as a user would stop them, then a kill."""
    procs: list[subprocess.Popen[str]] = []

    def start(*args: str, timeout_s: float = 30.0) -> tuple[subprocess.Popen[str], str]:
        proc = subprocess.Popen(
            [sys.executable, "-m", "ardrone_autoland", "sim", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        procs.append(proc)
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
        line = proc.stdout.readline() if ready else ""
        if "ready" not in line:
            proc.kill()
            _, err = proc.communicate(timeout=5)
            pytest.fail(f"autoland sim did not start (ports busy?): {line!r} {err}")
        return proc, line

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
