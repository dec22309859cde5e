"""`autoland fly`, `replay` and `plot` as a user runs them."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

from ardrone_autoland.cli import main
from ardrone_autoland.config import LandingConfig, parse_config


def _autoland(*args: str, cwd: Path, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        [sys.executable, "-m", "ardrone_autoland", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


def test_print_config_prints_the_defaults_as_toml() -> None:
    result = CliRunner().invoke(main, ["fly", "--print-config"])
    assert result.exit_code == 0, result.output
    assert parse_config(result.output) == LandingConfig()
    assert "[controller.slicing]" in result.output


def test_print_config_shows_options_applied(tmp_path: Path) -> None:
    path = tmp_path / "landing.toml"
    path.write_text("[controller]\nstrategy = 'pid'\n", encoding="utf-8")
    result = CliRunner().invoke(
        main,
        [
            "fly",
            "--config",
            str(path),
            "--marker-id",
            "7",
            "--target-m",
            "0.5,-0.2",
            "--print-config",
        ],
    )
    assert result.exit_code == 0, result.output
    data = tomllib.loads(result.output)
    assert data["controller"]["strategy"] == "pid"
    assert data["marker"]["marker_id"] == 7
    assert data["mission"]["target_m"] == [0.5, -0.2]


def test_a_bad_config_file_names_the_key_and_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "landing.toml"
    path.write_text("[controller.yaw_pid]\nkp = 'fast'\n", encoding="utf-8")
    result = CliRunner().invoke(main, ["fly", "--config", str(path), "--print-config"])
    assert result.exit_code == 2
    assert "controller.yaw_pid.kp" in result.output


def test_a_bad_target_is_a_usage_error() -> None:
    result = CliRunner().invoke(main, ["fly", "--target-m", "north", "--print-config"])
    assert result.exit_code == 2
    assert "X,Y" in result.output


def test_scenario_options_are_offered_and_marker_options_not_duplicated() -> None:
    result = CliRunner().invoke(main, ["fly", "--help"])
    assert result.exit_code == 0
    assert "--video-stall-rate-hz" in result.output
    assert "--navdata-loss" in result.output
    assert result.output.count("--marker-id") == 1


def test_replay_and_plot_reject_a_folder_that_is_not_a_flight(tmp_path: Path) -> None:
    for command in (
        ["replay", str(tmp_path)],
        ["plot", str(tmp_path), "-o", str(tmp_path / "x.png")],
    ):
        result = CliRunner().invoke(main, command)
        assert result.exit_code == 1
        assert "flight.jsonl" in result.output


@pytest.mark.slow
def test_fly_sim_lands_and_leaves_a_recording_replay_and_plot_accept(tmp_path: Path) -> None:
    record = tmp_path / "flight"
    fly = _autoland("fly", "--sim", "--record", str(record), "--log-json", cwd=tmp_path)
    assert "Traceback" not in fly.stderr, fly.stderr[-3000:]
    assert fly.returncode == 0, fly.stdout + fly.stderr[-3000:]
    match = re.search(r"landed (\d+\.\d) cm from the marker centre in (\d+\.\d) s", fly.stdout)
    assert match, fly.stdout
    assert float(match.group(1)) < 6.5  # on the 13 cm marker
    assert "simulator ground truth" in fly.stdout
    # Off a terminal the status goes out as structlog JSON lines.
    events = [json.loads(line) for line in fly.stderr.splitlines() if line.startswith("{")]
    names = {e.get("event") for e in events}
    assert {"status", "phase_changed", "takeoff", "landing_finished"} <= names

    summary = json.loads((record / "summary.json").read_text())
    assert summary["outcome"] == "landed" and summary["on_marker"] is True
    assert summary["result"]["detections"] > 10
    assert (record / "video.mp4").stat().st_size > 10_000
    kinds = {json.loads(line)["kind"] for line in (record / "flight.jsonl").open()}
    assert {"header", "navdata", "detection", "tick", "phase", "event", "start"} <= kinds

    replay = _autoland("replay", str(record), "--strict", cwd=tmp_path)
    assert replay.returncode == 0, replay.stdout + replay.stderr
    m = re.search(r"commands identical in (\d+) of (\d+) ticks", replay.stdout)
    assert m and m.group(1) == m.group(2) and int(m.group(2)) > 50

    # With other gains the same inputs give other commands: replay finds them.
    tuned = tmp_path / "tuned.toml"
    tuned.write_text("[controller]\nvelocity_kp = 0.9\n", encoding="utf-8")
    other = _autoland("replay", str(record), "--config", str(tuned), "--json", cwd=tmp_path)
    assert other.returncode == 0, other.stderr
    assert len(json.loads(other.stdout)["differences"]) > 0

    png = tmp_path / "landing.png"
    plot = _autoland("plot", str(record), "-o", str(png), cwd=tmp_path)
    assert plot.returncode == 0, plot.stdout + plot.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_with_sim_the_known_video_latency_is_used_unless_the_config_sets_it(
    tmp_path: Path,
) -> None:
    result = CliRunner().invoke(
        main, ["fly", "--sim", "--video-latency-s", "0.2", "--print-config"]
    )
    assert result.exit_code == 0, result.output
    assert tomllib.loads(result.output)["mission"]["video_latency_s"] == pytest.approx(0.206)
    path = tmp_path / "landing.toml"
    path.write_text("[mission]\nvideo_latency_s = 0.05\n", encoding="utf-8")
    result = CliRunner().invoke(main, ["fly", "--sim", "--config", str(path), "--print-config"])
    assert tomllib.loads(result.output)["mission"]["video_latency_s"] == 0.05
    # Without --sim the default stays (a guess for a real drone over Wi-Fi).
    result = CliRunner().invoke(main, ["fly", "--print-config"])
    assert tomllib.loads(result.output)["mission"]["video_latency_s"] == 0.1


# ------------------------------------------------------------------------ landing pad


def test_landing_pad_options_set_the_config_and_the_simulated_pad_from_it() -> None:
    from ardrone_autoland.bench.world import sim_config_and_scenario
    from ardrone_autoland.cli.fly import build_config
    from ardrone_autoland.config import landing_pad
    from ardrone_autoland.sim.scenario import Scenario

    result = CliRunner().invoke(main, ["fly", "--sim", "--landing-pad", "--print-config"])
    assert result.exit_code == 0, result.output
    marker = tomllib.loads(result.output)["marker"]
    # Without --marker-id the pad's main marker is the simulator's.
    assert marker["pad"] == "ring" and marker["marker_id"] == Scenario().marker_id
    # One source: the scenario renders the pad the detector is built for.
    config = build_config(None, None, 23, None, None, pad="ring", pad_first_small_id=300)
    config, scenario = sim_config_and_scenario(config, Scenario())
    assert scenario.landing_pad and scenario.marker_id == 23
    pad = scenario.pad()
    assert pad is not None and pad == landing_pad(config) and pad.markers[1].marker_id == 300
    # No pad in the config: none in the simulator either.
    _, plain = sim_config_and_scenario(build_config(None, None, None, None, None), Scenario())
    assert not plain.landing_pad


def test_sim_renders_the_nested_pad_the_detector_looks_for() -> None:
    from ardrone_autoland.bench.world import sim_config_and_scenario
    from ardrone_autoland.cli.fly import build_config
    from ardrone_autoland.config import landing_pad
    from ardrone_autoland.sim.scenario import Scenario

    config = build_config(None, None, 7, None, None, pad="nested")
    config, scenario = sim_config_and_scenario(config, Scenario())
    assert scenario.landing_pad and scenario.pad_nested and scenario.marker_id == 7
    assert scenario.pad() == landing_pad(config)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        # A real drone: the pad's main marker must be named.
        (["--landing-pad"], "marker.marker_id: a landing pad"),
        # The simulator's default marker 0 has no room for the nested marker.
        (["--sim", "--nested-pad"], "no 2x2 square of white cells"),
        (["--sim", "--landing-pad", "--marker-id", "105"], "small pad marker"),
    ],
)
def test_a_pad_that_cannot_be_flown_is_a_config_error(args: list[str], message: str) -> None:
    result = CliRunner().invoke(main, ["fly", *args, "--no-record"])
    assert result.exit_code == 2, result.output
    assert message in result.output


@pytest.mark.slow
def test_fly_sim_landing_pad_lands_on_pad_poses(tmp_path: Path) -> None:
    record = tmp_path / "flight"
    fly = _autoland(
        "fly", "--sim", "--landing-pad", "--record", str(record), "--log-json", cwd=tmp_path
    )
    assert "Traceback" not in fly.stderr, fly.stderr[-3000:]
    assert fly.returncode == 0, fly.stdout + fly.stderr[-3000:]
    assert "landed" in fly.stdout and "simulator ground truth" in fly.stdout
    summary = json.loads((record / "summary.json").read_text())
    assert summary["on_marker"] is True
    assert summary["result"]["flew"] is True and summary["result"]["airborne"] is False
    rows = [json.loads(line) for line in (record / "flight.jsonl").open()]
    header = rows[0]
    assert header["scenario"]["landing_pad"] is True
    assert header["config"]["marker"]["pad"] == "ring"
    observations = [r["observation"] for r in rows if r["kind"] == "detection"]
    # The detector solved the pad (main marker and ring together), not the marker alone.
    assert any(0 in o["marker_ids"] and len(o["marker_ids"]) > 1 for o in observations if o)
    # Below 0.25 m the 13 cm marker no longer fits the image: a pose there is the ring's.
    # Whether one is recorded depends on the machine's load (the band lasts ~0.15 s);
    # the hand-over itself is asserted in virtual time, tests/bench/test_bench_trial.py.
    low = [o for o in observations if o and o["camera_position_m"][2] < 0.25]
    assert all(0 not in o["marker_ids"] for o in low)
