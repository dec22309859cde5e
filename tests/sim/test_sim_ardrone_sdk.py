"""A client nobody here wrote flies the fake drone: ardrone-sdk (PyPI, import ``ardrone``).

ardrone-sdk has no port options: it talks to ``host`` on the standard ports 5556 / 5554 /
5555, so this test runs ``autoland sim`` on those ports on 127.0.0.1 in a subprocess
(exactly what a user would run) and drives the client from a fresh interpreter.

ardrone-sdk 0.4.4's pure-Python video decoder reads ``header_size`` and ``payload_size``
from the wrong header fields (tuple indices 2 and 3, which are ``video_codec`` and
``header_size``), so it rejects every real PaVE frame: the real 2.0 capture in
``fixtures/real/pave-68.bin`` fails exactly like our stream does. The ``sdk_video``
fixture detects that bug on the real capture and corrects the two indices (the forked
network process inherits the fix); nothing else of the client is changed.
"""

from __future__ import annotations

import asyncio
import importlib
import json
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from ardrone_autoland.protocol.pave import PaveFrame, PaveFramer, pave_bytes
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario

ardrone = pytest.importorskip("ardrone", reason="ardrone-sdk is a dev dependency")

HOST = "127.0.0.1"


def _real_frames(fixtures_dir: Path) -> list[bytes]:
    data = (fixtures_dir / "real" / "pave-68.bin").read_bytes()
    return [pave_bytes(f) for f in PaveFramer().feed(data)]


@pytest.fixture
def sdk_video(fixtures_dir: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    """``ardrone.video``, with the upstream header-index bug corrected if present."""
    video = importlib.import_module("ardrone.video")
    frame = _real_frames(fixtures_dir)[0]  # an IDR with SPS/PPS from a real drone
    try:
        video.Decoder().decode(frame)
    except video.DecodeError:
        fields = struct.unpack_from(video._PAVE_HEADER_FMT, frame)
        assert fields[video._F_HEADER_SIZE] + fields[video._F_PAYLOAD_SIZE] != len(frame)
        assert fields[3] + fields[4] == len(frame)  # the right indices
        monkeypatch.setattr(video, "_F_HEADER_SIZE", 3)
        monkeypatch.setattr(video, "_F_PAYLOAD_SIZE", 4)
        monkeypatch.setattr(video, "_decoder", video.Decoder())
    return video


def test_sdk_decoder_reads_the_real_capture_and_our_stream_alike(
    sdk_video: Any, fixtures_dir: Path
) -> None:
    real = [sdk_video.Decoder().decode(f)[:2] for f in _real_frames(fixtures_dir)[:1]]
    assert real == [(640, 360)]

    async def ours() -> list[tuple[int, int]]:
        scenario = Scenario(start_airborne=True, start_position_m=(0.0, 0.0, 1.0))
        async with FakeDrone(scenario=scenario) as fake:
            reader, writer = await asyncio.open_connection(HOST, fake.video_port)
            framer, frames = PaveFramer(), list[PaveFrame]()
            async with asyncio.timeout(5.0):
                while len(frames) < 5:
                    frames.extend(framer.feed(await reader.read(65536)))
            writer.close()
        decoder = sdk_video.Decoder()
        return [decoder.decode(pave_bytes(f))[:2] for f in frames]

    assert asyncio.run(ours()) == [(640, 360)] * 5


@pytest.fixture
def autoland_sim(
    start_autoland_sim: Callable[..., tuple[subprocess.Popen[str], str]],
) -> subprocess.Popen[str]:
    # Stopped with Ctrl-C at teardown, as a user would (the fixture factory does it).
    proc, line = start_autoland_sim("--host", HOST, "--duration-s", "60")
    assert "at 5556/udp navdata 5554/udp video 5555/tcp" in line
    return proc


# The client side, run in a fresh interpreter: ardrone-sdk forks its network process, and a
# fork of a process that has run PyAV/x264 threads (the tests above) can deadlock in the
# child. The script prints one JSON object with what the client saw.
DRIVER = r"""
import json, sys, time
import numpy as np
import ardrone, ardrone.video as video

if sys.argv[2] == "fix-video":
    video._F_HEADER_SIZE, video._F_PAYLOAD_SIZE = 3, 4
    video._decoder = video.Decoder()

def wait(predicate, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()

def demo():
    return dict(drone.navdata.get("demo", {}))

def flying():
    return bool(drone.navdata.get("state", {}).get("fly"))

out = {}
drone = ardrone.ARDrone(sys.argv[1])
blank = drone.image
try:
    out["demo_navdata"] = wait(lambda: "demo" in drone.navdata, 10.0)
    out["flying_before"] = flying()
    out["state_before"] = demo().get("ctrl_state", -1) >> 16
    drone.takeoff()
    out["hovering"] = wait(lambda: flying() and demo()["ctrl_state"] >> 16 == 4, 10.0)
    out["altitude_mm"] = demo().get("altitude")
    out["got_image"] = wait(lambda: drone.image is not blank, 10.0)
    image = np.asarray(drone.image)
    out["image_shape"] = list(image.shape)
    out["image_std"] = float(image.std())
    drone.land()
    out["landed"] = wait(lambda: not flying(), 10.0)
    out["state_after"] = demo().get("ctrl_state", -1) >> 16
    out["altitude_after_mm"] = demo().get("altitude")
    out["navdata_sequence"] = drone.navdata.get("sequence")
finally:
    drone.halt()
print(json.dumps(out))
"""


@pytest.mark.slow
def test_ardrone_sdk_takes_off_sees_video_and_lands(
    sdk_video: Any, autoland_sim: subprocess.Popen[str]
) -> None:
    fixed = sdk_video._F_HEADER_SIZE == 3  # the fixture had to correct the upstream bug
    result = subprocess.run(
        [sys.executable, "-c", DRIVER, HOST, "fix-video" if fixed else "as-is"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    seen = json.loads(result.stdout.strip().splitlines()[-1])
    assert seen["demo_navdata"], seen
    assert not seen["flying_before"] and seen["state_before"] == 2  # LANDED
    assert seen["hovering"], seen  # FLY bit and HOVERING after REF takeoff
    assert 900 <= seen["altitude_mm"] <= 1100, seen  # about 1 m
    assert seen["got_image"], seen  # its own H.264 decoder produced a picture
    assert seen["image_shape"] == [360, 640, 3]
    assert seen["image_std"] > 10  # a rendered floor and marker, not a blank picture
    assert seen["landed"] and seen["state_after"] == 2, seen
    assert seen["altitude_after_mm"] == 0
    assert autoland_sim.poll() is None  # the fake survived the client
