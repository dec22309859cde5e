"""Every example in examples/ runs, against the fake drone, and does what it says."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(name: str, *args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def test_every_example_is_exercised_here() -> None:
    source = Path(__file__).read_text(encoding="utf-8")
    for example in EXAMPLES.glob("*.py"):
        assert f'"{example.name}"' in source, f"{example.name} has no test"


def test_read_streams_prints_navdata_and_frames() -> None:
    result = _run("read_streams.py", "--samples", "5", "--frames", "3")
    assert result.returncode == 0, result.stderr[-3000:]
    assert len(re.findall(r"^navdata .*state=LANDED", result.stdout, re.M)) >= 3
    assert len(re.findall(r"^frame #\d+ 640x360", result.stdout, re.M)) == 3


def test_calibrate_camera_writes_a_camera_file_the_mission_can_load(
    tmp_path: Path, fixtures_dir: Path
) -> None:
    from ardrone_autoland.vision import load_camera

    out = tmp_path / "camera.yaml"
    images = sorted(str(p) for p in (fixtures_dir / "chessboard").glob("*.jpg"))
    result = _run("calibrate_camera.py", *images, "-o", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    rms = float(re.search(r"RMS reprojection error ([\d.]+) px", result.stdout).group(1))  # type: ignore[union-attr]
    assert 0.05 < rms < 0.5
    camera = load_camera(out)
    assert (camera.width_px, camera.height_px) == (640, 480)
    # OpenCV's sample calibration of these photos has fx about 536 px.
    assert 520 < camera.fx_px < 550


@pytest.mark.slow
def test_land_with_run_landing_lands_and_records(tmp_path: Path) -> None:
    result = _run("land_with_run_landing.py", "--record", str(tmp_path / "f"), "--timeout-s", "60")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    assert "result: landed" in result.stdout
    assert (tmp_path / "f" / "flight.jsonl").stat().st_size > 1000


@pytest.mark.slow
def test_custom_control_loop_lands_with_step() -> None:
    result = _run("custom_control_loop.py", "--timeout-s", "40")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    assert "hovering at" in result.stdout
    assert "final phase TOUCHDOWN" in result.stdout
