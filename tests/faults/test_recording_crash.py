"""Recordings survive a crash: SIGKILL mid-flight, a missing, garbage or wrong-typed summary.

Issue 10, items 6 and 7: after a SIGKILL of `autoland fly` video.mp4 had no moov atom (6 of
6 runs) and summary.json was missing; a garbage summary.json made `replay` refuse an
intact flight, a wrong-typed field gave a traceback.
"""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys
from pathlib import Path

import av
import pytest
from click.testing import CliRunner
from fly_process import start_fly

from ardrone_autoland.cli import main
from ardrone_autoland.recorder import read_flight

# A child that records 45 frames and 45 ticks, then kills itself with SIGKILL, as the
# kernel or a power cut would: no close, no flush, no summary.
_CRASHING_WRITER = """
import os, signal, sys
import numpy as np
from ardrone_autoland.recorder import FlightRecorder
rec = FlightRecorder(sys.argv[1]).open({"config": {}})
for i in range(45):
    image = np.random.default_rng(i).integers(0, 255, (360, 640, 3), dtype=np.uint8)
    while not rec._video.put(image, i / 30.0, None):  # never drop: the test counts frames
        import time; time.sleep(0.005)
    estimate = {"position_m": [0.1, 0.0, 1.0 - i / 100.0]}
    command = {"roll": 0.0, "pitch": 0.1, "gaz": 0.0, "yaw": 0.0}
    rec.record("tick", i / 30.0, estimate=estimate, command=command)
import time; time.sleep(1.0)  # let the encoder thread catch up, as a flight would
os.kill(os.getpid(), signal.SIGKILL)
"""


def _crash(directory: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", _CRASHING_WRITER, str(directory)],
        capture_output=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]


def _frames(path: Path) -> int:
    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))


def test_after_a_sigkill_the_video_and_the_log_read_back(tmp_path: Path) -> None:
    directory = tmp_path / "flight"
    _crash(directory)
    assert not (directory / "summary.json").exists()
    # Every frame the encoder had before the kill is readable (fragmented MP4), but the
    # last one: the muxer writes a frame's fragment when the next frame arrives.
    assert _frames(directory / "video.mp4") == 44
    flight = read_flight(directory)
    assert flight.summary is None
    assert len(flight.of_kind("tick")) == 45


def test_replay_and_plot_work_without_a_summary(tmp_path: Path) -> None:
    directory = tmp_path / "flight"
    _crash(directory)
    runner = CliRunner()
    replayed = runner.invoke(main, ["replay", str(directory)])
    assert replayed.exit_code == 0, replayed.output
    assert "replayed" in replayed.output
    plotted = runner.invoke(main, ["plot", str(directory), "-o", str(tmp_path / "p.png")])
    assert plotted.exit_code == 0, plotted.output
    assert (tmp_path / "p.png").stat().st_size > 1000


SUMMARIES = {
    "garbage": b"\x00\xff{{{ not json",
    "truncated": b'{"outcome": "landed", "exit_',
    "a-list": b"[1, 2, 3]",
    "wrong-types": json.dumps(
        {"outcome": 3, "exit_code": "zero", "distance_m": "far", "on_marker": "yes"}
    ).encode(),
}


@pytest.mark.parametrize("name", sorted(SUMMARIES))
def test_a_damaged_summary_is_a_warning_and_the_flight_is_used(tmp_path: Path, name: str) -> None:
    directory = tmp_path / "flight"
    _crash(directory)
    (directory / "summary.json").write_bytes(SUMMARIES[name])
    flight = read_flight(directory)
    assert flight.warnings and all("summary.json" in w for w in flight.warnings)
    assert len(flight.of_kind("tick")) == 45
    if name == "wrong-types":
        # The wrong-typed keys are dropped, one warning each.
        assert flight.summary == {} and len(flight.warnings) == 4
    else:
        assert flight.summary is None
    result = CliRunner().invoke(main, ["replay", str(directory)])
    assert result.exit_code == 0, result.output
    assert "warning: summary.json" in result.output
    assert "Traceback" not in result.output


def test_wrong_typed_records_and_header_are_skipped_or_refused_cleanly(tmp_path: Path) -> None:
    """replay and plot skip what they cannot read; a bad header is a one-line refusal."""
    directory = tmp_path / "flight"
    _crash(directory)
    log = directory / "flight.jsonl"
    lines = log.read_text(encoding="utf-8").splitlines()
    lines[3] = '{"kind": "start", "t_s": "soon", "reading": 7}'
    lines[5] = "42"
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
    result = CliRunner().invoke(main, ["replay", str(directory)])
    assert result.exit_code == 0, result.output
    assert "flight.jsonl:6: not a record" in result.output
    assert "1 damaged records" in result.output
    plotted = CliRunner().invoke(main, ["plot", str(directory), "-o", str(tmp_path / "p.png")])
    assert plotted.exit_code == 0, plotted.output
    assert "Traceback" not in plotted.output
    lines[7] = '{"kind": "tick", "t_s": 0.2, "estimate": {"position_m": "here"}}'
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
    plotted = CliRunner().invoke(main, ["plot", str(directory), "-o", str(tmp_path / "p.png")])
    assert plotted.exit_code == 0, plotted.output
    assert "warning: 2 damaged records were left out" in plotted.output  # start and tick
    lines[0] = lines[0].replace('"version":1', '"version":"one"')
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
    result = CliRunner().invoke(main, ["replay", str(directory)])
    assert result.exit_code == 1
    assert "version is 'one'" in result.output and result.exception is not None
    assert isinstance(result.exception, SystemExit)


@pytest.mark.slow
async def test_sigkill_of_autoland_fly_keeps_a_replayable_recording(tmp_path: Path) -> None:
    """The real thing: `autoland fly --sim` killed mid-flight."""
    record = tmp_path / "flight"
    proc = await start_fly(record, "--sim")
    assert proc.stderr is not None
    try:
        async with asyncio.timeout(60):
            while b'"airborne"' not in await proc.stderr.readline():
                pass
        await asyncio.sleep(3.0)
    finally:
        proc.kill()
        await proc.wait()
    assert not (record / "summary.json").exists()
    assert _frames(record / "video.mp4") > 30  # ~3 s of video at 30 fps, minus the tail
    flight = read_flight(record)
    assert flight.of_kind("tick")
    result = CliRunner().invoke(main, ["replay", str(record), "--strict"])
    assert result.exit_code == 0, result.output
    assert "commands identical in" in result.output
