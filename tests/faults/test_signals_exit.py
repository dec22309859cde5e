"""Signals and words: what `autoland fly` says and returns is what happened.

Issue 10, items 10 and 11: SIGTERM, and SIGINT before take-off, exited 130 with messages
saying "Ctrl-C" and "landed"; after a third SIGINT the process died by the signal while
summary.json said exit code 4; the link-loss message read "link lost: link lost:".

Each flight here is `autoland fly` in a subprocess against an in-process fake drone on
loopback, so the test sees the drone's ground truth.
"""

from __future__ import annotations

import asyncio
import json
import signal
from pathlib import Path

import pytest
from fly_process import HOST, start_fly_at

from ardrone_autoland.cli.fly import _link_lost_reason
from ardrone_autoland.errors import LinkLostError
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario


def test_the_link_lost_sentence_is_said_once() -> None:
    mission_words = LinkLostError(
        "link lost: no navdata for 1.0 s; the drone's watchdog will hover and land it"
    )
    assert _link_lost_reason(mission_words) == "no navdata for 1.0 s"
    assert _link_lost_reason(LinkLostError("the navdata stream ended")) == (
        "the navdata stream ended"
    )


def _ports(fake: FakeDrone) -> tuple[int, int, int]:
    return fake.at_port, fake.navdata_port, fake.video_port


async def _until(predicate: object, timeout_s: float, what: str) -> None:
    assert callable(predicate)
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


async def _finish(proc: asyncio.subprocess.Process, timeout_s: float = 40.0) -> tuple[int, str]:
    try:
        out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        raise AssertionError("autoland fly did not exit") from None
    assert proc.returncode is not None
    text = out.decode() + err.decode()
    assert "Traceback" not in text, text[-3000:]
    return proc.returncode, out.decode()


def _summary(record: Path) -> dict[str, object]:
    data = json.loads((record / "summary.json").read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def _airborne(fake: FakeDrone) -> bool:
    return fake.truth.flying and fake.truth.position_m[2] > 0.6


def _logged(record: Path, needle: str) -> bool:
    path = record / "flight.jsonl"
    return path.is_file() and needle in path.read_text(encoding="utf-8")


@pytest.mark.slow
async def test_sigterm_in_flight_lands_and_says_sigterm(tmp_path: Path) -> None:
    record = tmp_path / "flight"
    async with FakeDrone(HOST, scenario=Scenario(seed=4)) as fake:
        proc = await start_fly_at(_ports(fake), record)
        await _until(lambda: _airborne(fake), 30.0, "take-off")
        proc.send_signal(signal.SIGTERM)
        code, out = await _finish(proc)
        await _until(lambda: not fake.truth.flying, 20.0, "the landing")
    assert code == 143, out
    assert "interrupted: landed (SIGTERM)" in out
    assert "Ctrl-C" not in out
    summary = _summary(record)
    assert summary["exit_code"] == 143 and summary["signal"] == "SIGTERM"
    assert summary["outcome"] == "interrupted" and summary["landed"] is True
    assert not fake.truth.emergency


@pytest.mark.slow
@pytest.mark.parametrize(
    ("signum", "word", "code"), [(signal.SIGINT, "Ctrl-C", 130), (signal.SIGTERM, "SIGTERM", 143)]
)
async def test_a_signal_before_take_off_says_the_drone_did_not_fly(
    tmp_path: Path, signum: int, word: str, code: int
) -> None:
    record = tmp_path / "flight"
    # AT commands arrive 0.5 s late: between the preflight and the take-off there is
    # flat trim and the camera switch (a config round trip), time to send the signal.
    async with FakeDrone(HOST, scenario=Scenario(seed=5, at_latency_s=0.5)) as fake:
        proc = await start_fly_at(_ports(fake), record)
        await _until(lambda: _logged(record, '"event":"preflight"'), 30.0, "the preflight")
        proc.send_signal(signum)
        status, out = await _finish(proc)
        await asyncio.sleep(1.0)  # anything sent late would reach the drone by now
        flew = fake.truth.flying
    assert not flew
    assert status == code, out
    assert f"interrupted before take-off ({word}): the drone did not fly" in out
    assert "landed" not in out
    summary = _summary(record)
    assert summary["exit_code"] == code and summary["signal"] == word


@pytest.mark.slow
async def test_a_signal_while_connecting_exits_with_its_own_status(tmp_path: Path) -> None:
    record = tmp_path / "flight"
    # A "drone" that never answers: the client keeps trying to connect.
    loop = asyncio.get_running_loop()
    silent, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, local_addr=(HOST, 0))
    mute = await asyncio.start_server(lambda r, w: None, HOST, 0)
    try:
        udp = silent.get_extra_info("sockname")[1]
        tcp = mute.sockets[0].getsockname()[1]
        proc = await start_fly_at((udp, udp, tcp), record)
        await _until(lambda: _logged(record, '"kind":"header"'), 30.0, "the recording")
        await asyncio.sleep(0.3)
        assert proc.returncode is None  # still connecting
        proc.send_signal(signal.SIGTERM)
        status, out = await _finish(proc)
    finally:
        silent.close()
        mute.close()
    assert status == 143, out
    assert "interrupted before take-off (SIGTERM): the drone did not fly" in out
    assert _summary(record)["exit_code"] == 143


@pytest.mark.slow
async def test_three_signals_the_exit_status_is_the_summary_s(tmp_path: Path) -> None:
    record = tmp_path / "flight"
    async with FakeDrone(HOST, scenario=Scenario(seed=6)) as fake:
        proc = await start_fly_at(_ports(fake), record)
        await _until(lambda: _airborne(fake), 30.0, "take-off")
        for _ in range(3):
            proc.send_signal(signal.SIGINT)
            await asyncio.sleep(0.15)
        status, out = await _finish(proc)
    assert status > 0, out  # exited, not killed by the signal
    summary = _summary(record)
    assert summary["exit_code"] == status
    assert fake.truth.emergency  # the second Ctrl-C cut the motors
    assert status == 4 and summary["outcome"] == "emergency"


@pytest.mark.slow
async def test_link_loss_says_link_lost_once_and_exits_3(tmp_path: Path) -> None:
    record = tmp_path / "flight"
    async with FakeDrone(HOST, scenario=Scenario(seed=7)) as fake:
        proc = await start_fly_at(_ports(fake), record)
        await _until(lambda: _airborne(fake), 30.0, "take-off")
    # The fake drone is gone (its sockets closed): no navdata, no video.
    status, out = await _finish(proc)
    assert status == 3, out
    assert out.count("link lost") == 1, out
    assert "link lost: link lost" not in out and "watchdog" in out
    summary = _summary(record)
    assert summary["exit_code"] == 3 and summary["outcome"] == "link_lost"
    assert "link lost" not in str(summary["reason"])
