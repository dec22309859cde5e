"""Faults end to end: `autoland fly` in a subprocess, over loopback sockets, against the
in-process fake drone, with a fault-injecting proxy in between.

The proxy forwards the three channels (AT and navdata over UDP, video over TCP) and can,
at a moment the test picks (once the fake drone is really airborne), drop navdata, stall
the video, or cut every channel. Each flight must end with the fake drone on the ground
(landed) or with its motors cut, as specified, and with no traceback.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
from pathlib import Path
from typing import Any

import pytest

from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario

pytestmark = pytest.mark.slow

HOST = "127.0.0.1"


class _Udp(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Any) -> None:
        self.on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.on_datagram(data, addr)


class FaultProxy:
    """A loopback man in the middle with switches for the faults."""

    def __init__(self, fake: FakeDrone) -> None:
        self.fake = fake
        self.drop_navdata = False
        self.drop_at = False
        self.stall_video = False
        self.navdata_client: Any = None
        self._closers: list[Any] = []
        self._tasks: set[asyncio.Task[None]] = set()

    async def __aenter__(self) -> FaultProxy:
        loop = asyncio.get_running_loop()
        at_up, _ = await loop.create_datagram_endpoint(
            lambda: _Udp(lambda d, a: None), local_addr=(HOST, 0)
        )
        at_in, _ = await loop.create_datagram_endpoint(
            lambda: _Udp(self._at_from_client), local_addr=(HOST, 0)
        )
        self._at_up = at_up
        nav_up, _ = await loop.create_datagram_endpoint(
            lambda: _Udp(self._navdata_from_drone), local_addr=(HOST, 0)
        )
        nav_in, _ = await loop.create_datagram_endpoint(
            lambda: _Udp(self._navdata_from_client), local_addr=(HOST, 0)
        )
        self._nav_up, self._nav_in = nav_up, nav_in
        video = await asyncio.start_server(self._video_client, HOST, 0)
        self._closers += [at_up, at_in, nav_up, nav_in]
        self._video_server = video
        self.at_port = at_in.get_extra_info("sockname")[1]
        self.navdata_port = nav_in.get_extra_info("sockname")[1]
        self.video_port = video.sockets[0].getsockname()[1]
        return self

    async def __aexit__(self, *exc: object) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._video_server.close()
        for transport in self._closers:
            transport.close()

    def cut_link(self) -> None:
        self.drop_navdata = self.drop_at = self.stall_video = True

    def _at_from_client(self, data: bytes, addr: Any) -> None:
        if not self.drop_at:
            self._at_up.sendto(data, (HOST, self.fake.at_port))

    def _navdata_from_client(self, data: bytes, addr: Any) -> None:
        self.navdata_client = addr
        if not self.drop_at:
            self._nav_up.sendto(data, (HOST, self.fake.navdata_port))

    def _navdata_from_drone(self, data: bytes, addr: Any) -> None:
        if self.navdata_client is not None and not self.drop_navdata:
            self._nav_in.sendto(data, self.navdata_client)

    async def _video_client(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(HOST, self.fake.video_port)
        except OSError:
            writer.close()
            return

        async def pump(src: asyncio.StreamReader, dst: asyncio.StreamWriter, down: bool) -> None:
            with contextlib.suppress(OSError, asyncio.IncompleteReadError):
                while data := await src.read(65536):
                    if down and self.stall_video:
                        continue  # read and drop, so the fake drone never blocks
                    dst.write(data)
                    await dst.drain()
            dst.close()

        tasks = [
            asyncio.create_task(pump(up_reader, writer, True)),
            asyncio.create_task(pump(reader, up_writer, False)),
        ]
        self._tasks.update(tasks)
        await asyncio.gather(*tasks, return_exceptions=True)


async def _start_fly(proxy: FaultProxy, record: Path, *extra: str) -> asyncio.subprocess.Process:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "ardrone_autoland",
        "fly",
        "--host",
        HOST,
        "--at-port",
        str(proxy.at_port),
        "--navdata-port",
        str(proxy.navdata_port),
        "--video-port",
        str(proxy.video_port),
        "--record",
        str(record),
        "--log-json",
        *extra,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
        env=env,
    )


async def _wait_for(predicate: Any, timeout_s: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


def _airborne(fake: FakeDrone) -> bool:
    return fake.truth.flying and fake.truth.position_m[2] > 0.6


def _on_ground(fake: FakeDrone) -> bool:
    return not fake.truth.flying and fake.truth.position_m[2] < 0.05


async def _finish(
    proc: asyncio.subprocess.Process, timeout_s: float = 40.0
) -> tuple[int, str, str]:
    try:
        out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    except TimeoutError:
        proc.kill()
        out, err = await proc.communicate()
        raise AssertionError(f"autoland fly did not exit: {err.decode()[-2000:]}") from None
    assert proc.returncode is not None
    return proc.returncode, out.decode(), err.decode()


def _assert_clean(out: str, err: str) -> None:
    assert "Traceback" not in out + err, err[-3000:]


async def _fly_with_fault(tmp_path: Path, fault: str) -> tuple[int, str, str, FakeDrone]:
    scenario = Scenario(seed=3)
    async with FakeDrone(HOST, scenario=scenario) as fake, FaultProxy(fake) as proxy:
        proc = await _start_fly(proxy, tmp_path / "flight")
        try:
            await _wait_for(lambda: _airborne(fake), 30.0, "take-off")
            await asyncio.sleep(0.5)
            if fault == "navdata":
                proxy.drop_navdata = True
            elif fault == "video":
                proxy.stall_video = True
            elif fault == "link":
                proxy.cut_link()
            elif fault == "sigint":
                proc.send_signal(signal.SIGINT)
            elif fault == "sigint-twice":
                proc.send_signal(signal.SIGINT)
                await asyncio.sleep(0.3)
                proc.send_signal(signal.SIGINT)
            code, out, err = await _finish(proc)
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
        if fault != "sigint-twice":
            # Without commands the fake drone's own watchdog lands it (2 s, then descent).
            await _wait_for(lambda: _on_ground(fake), 20.0, "the drone on the ground")
        return code, out, err, fake


async def test_navdata_loss_says_the_watchdog_lands_and_exits_non_zero(tmp_path: Path) -> None:
    code, out, err, fake = await _fly_with_fault(tmp_path, "navdata")
    _assert_clean(out, err)
    assert code == 3, out + err[-2000:]
    assert "link lost" in out and "watchdog" in out
    assert not fake.truth.emergency
    assert (tmp_path / "flight" / "summary.json").is_file()


async def test_link_loss_mid_flight_ends_landed_by_the_drone(tmp_path: Path) -> None:
    code, out, err, fake = await _fly_with_fault(tmp_path, "link")
    _assert_clean(out, err)
    assert code == 3, out + err[-2000:]
    assert "watchdog" in out
    assert not fake.truth.emergency


async def test_video_stall_hovers_then_aborts_and_lands(tmp_path: Path) -> None:
    code, out, err, fake = await _fly_with_fault(tmp_path, "video")
    _assert_clean(out, err)
    assert code == 1, out + err[-2000:]
    assert "aborted: video lost for" in out
    assert '"video_stalled"' in err
    assert not fake.truth.emergency


async def test_ctrl_c_while_airborne_lands(tmp_path: Path) -> None:
    code, out, err, fake = await _fly_with_fault(tmp_path, "sigint")
    _assert_clean(out, err)
    assert code == 130, out + err[-2000:]
    assert "interrupted: landed" in out
    assert not fake.truth.emergency


async def test_second_ctrl_c_cuts_the_motors(tmp_path: Path) -> None:
    code, out, err, fake = await _fly_with_fault(tmp_path, "sigint-twice")
    _assert_clean(out, err)
    assert code == 4, out + err[-2000:]
    assert "emergency" in out
    assert fake.truth.emergency


async def test_no_drone_is_a_clear_error_not_a_traceback(tmp_path: Path) -> None:
    async with FakeDrone(HOST, scenario=Scenario()) as fake, FaultProxy(fake) as proxy:
        proxy.drop_navdata = True  # nothing ever answers
        proc = await _start_fly(proxy, tmp_path / "flight")
        code, out, err = await _finish(proc)
    _assert_clean(out, err)
    assert code == 3
    assert "cannot reach the drone" in out
    assert not fake.truth.flying


async def test_ctrl_c_while_connecting_stops_cleanly(tmp_path: Path) -> None:
    async with FakeDrone(HOST, scenario=Scenario()) as fake, FaultProxy(fake) as proxy:
        proxy.drop_navdata = True  # keep it connecting
        proc = await _start_fly(proxy, tmp_path / "flight")
        # The client subscribing to navdata means it is inside the connection attempt.
        await _wait_for(lambda: proxy.navdata_client is not None, 30.0, "the navdata request")
        proc.send_signal(signal.SIGINT)
        code, out, err = await _finish(proc)
    _assert_clean(out, err)
    assert code == 130
    assert "interrupted before take-off" in out
    assert not fake.truth.flying
