"""The bench flies the code that flies the drone: one scenario and seed, through
`autoland fly --sim` (sockets, real time) and through the bench (virtual time)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from ardrone_autoland.bench import TrialConfig, believed_target_m, run_trial
from ardrone_autoland.bench.world import config_for_scenario
from ardrone_autoland.config import config_from_dict
from ardrone_autoland.sim.scenario import Scenario

pytestmark = pytest.mark.slow

SCENARIO = Scenario(
    seed=7,
    start_airborne=True,
    start_position_m=(0.3, -0.2, 1.2),
    start_altitude_m=1.2,
    start_yaw_rad=0.5,
    video_latency_s=0.1,
)
# Where the user says the marker is: 5 cm off the truth.
ERROR_M = (0.05, 0.0)


def _scenario_args(scenario: Scenario) -> list[str]:
    x, y, z = scenario.start_position_m
    args = [
        "--seed", str(scenario.seed),
        "--start-airborne",
        "--start-position-m", str(x), str(y), str(z),
        "--start-altitude-m", str(scenario.start_altitude_m),
        "--start-yaw-rad", str(scenario.start_yaw_rad),
        "--video-latency-s", str(scenario.video_latency_s),
    ]  # fmt: skip
    if scenario.video_stall_rate_hz:
        args += ["--video-stall-rate-hz", str(scenario.video_stall_rate_hz)]
        args += ["--video-stall-s", str(scenario.video_stall_s)]
    return args


def _fly(tmp_path: Path, scenario: Scenario) -> dict[str, Any]:
    """`autoland fly --sim` in its own process; its summary and recorded phases."""
    forward, right = believed_target_m(scenario, ERROR_M)
    record = tmp_path / "flight"
    cmd = [
        sys.executable, "-m", "ardrone_autoland", "fly", "--sim", "--log-json",
        "--record", str(record), "--target-m", f"{forward},{right}",
        *_scenario_args(scenario),
    ]  # fmt: skip
    done = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        timeout=180,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    summary = json.loads((record / "summary.json").read_text())
    phases = ["preflight"]
    for line in (record / "flight.jsonl").read_text().splitlines():
        entry = json.loads(line)
        if entry.get("kind") == "phase":
            phases.append(entry["phase"])
    return {"returncode": done.returncode, "summary": summary, "phases": phases}


def _bench(scenario: Scenario) -> Any:
    target = believed_target_m(scenario, ERROR_M)
    # fly --sim assumes the fake's video latency (loopback adds ~6 ms in real time).
    landing = config_from_dict(
        {"mission": {"target_m": list(target), "video_latency_s": scenario.video_latency_s}}
    )
    return run_trial(scenario, TrialConfig(landing=config_for_scenario(landing, scenario)))


def test_fly_sim_and_bench_land_in_the_same_place_through_the_same_phases(
    tmp_path: Path,
) -> None:
    fly = _fly(tmp_path, SCENARIO)
    bench = _bench(SCENARIO)
    summary = fly["summary"]
    assert fly["returncode"] == 0, summary
    assert bench.success, bench.summary()
    x, y, _ = summary["sim_truth"]["position_m"]
    bench_xy = bench.trace[-1].true_position_m[:2] if bench.trace else None
    assert bench_xy is None  # no trace asked for: the final error is the truth's
    fly_error_m = math.hypot(x, y)
    # fly --sim runs in real time on a shared machine: its scheduling adds its own spread
    # (measured 0.4 cm apart on a quiet moment, 2.0 cm at load 8).
    assert abs(fly_error_m - bench.final_error_m) < 0.025
    assert summary["result"]["outcome"] == bench.outcome == "landed"
    # The same phases in the same order (the bench's list includes the start).
    assert fly["phases"] == [p for p in bench.phases if p != "takeoff"], (
        fly["phases"],
        bench.phases,
    )


def test_fly_sim_and_bench_give_the_same_abort_under_the_same_fault(tmp_path: Path) -> None:
    # Video stalls of 10 s starting almost at once: the stall watchdog hovers, then lands.
    stalled = replace(SCENARIO, video_stall_rate_hz=20.0, video_stall_s=10.0)
    fly = _fly(tmp_path, stalled)
    bench = _bench(stalled)
    summary = fly["summary"]
    assert summary["result"]["outcome"] == bench.outcome == "video_lost"
    # The same sentence, but for its numbers (frames counted, seconds).
    words = re.compile(r"[0-9.]+")
    assert words.sub("#", summary["result"]["reason"]) == words.sub("#", bench.reason)
    assert bench.reason.startswith(("video lost for 5.", "no video from the bottom camera"))
