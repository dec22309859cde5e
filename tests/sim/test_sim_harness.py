"""The socket-free closed loop: a few seeded trials land on the marker, and repeat exactly."""

from __future__ import annotations

import math

import pytest

from ardrone_autoland.control import Phase
from ardrone_autoland.sim.harness import (
    HarnessConfig,
    run_trial,
    trial_position_error,
    trial_scenario,
)
from ardrone_autoland.sim.scenario import Scenario

BASE = Scenario(video_latency_s=0.1)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 11])
def test_seeded_trials_land_on_the_marker(seed: int) -> None:
    scenario = trial_scenario(BASE, seed)
    config = HarnessConfig(position_error_m=trial_position_error(seed), record=True)
    result = run_trial(scenario, config)
    assert result.success, result.summary()
    assert result.landed and result.phase == Phase.TOUCHDOWN.value
    assert result.final_error_m <= 0.05
    assert result.landing_time_s is not None and result.landing_time_s < 30.0
    # The vision pipeline really ran: frames were decoded and the marker was seen.
    assert result.frames > 50 and result.frames_with_marker > 20
    # The trace starts where the scenario put the drone and ends on the floor.
    first, last = result.trace[0], result.trace[-1]
    assert math.dist(first.true_position_m, scenario.start_position()) < 0.05
    assert last.true_position_m[2] < 0.2


@pytest.mark.slow
def test_trials_repeat_exactly() -> None:
    scenario = trial_scenario(BASE, 5)
    config = HarnessConfig(position_error_m=trial_position_error(5), max_time_s=4.0)
    a = run_trial(scenario, config)
    b = run_trial(scenario, config)
    assert a.summary() == b.summary()


def test_without_video_the_marker_is_never_seen_and_search_gives_up() -> None:
    # No camera: APPROACH on the filter, SEARCH, then abort (fast: no rendering).
    scenario = trial_scenario(BASE, 1)
    result = run_trial(scenario, HarnessConfig(video=False, max_time_s=40.0))
    assert not result.success
    assert result.abort_reason == "marker_not_found"
    assert result.failure == "abort:marker_not_found"
    assert result.landed  # an abort lands in place
    assert result.frames_with_marker == 0
    assert result.phase_time_s.get("search", 0.0) > 10.0


def test_trial_draws_follow_the_issue() -> None:
    for seed in range(50):
        s = trial_scenario(BASE, seed)
        x, y, z = s.start_position_m
        assert math.hypot(x, y) <= 1.0 and 1.0 <= z <= 1.5
        assert -math.pi <= s.start_yaw_rad <= math.pi and s.start_airborne
        assert math.hypot(*trial_position_error(seed)) <= 0.3
    assert trial_scenario(BASE, 7) == trial_scenario(BASE, 7)
    assert trial_scenario(BASE, 7).start_position_m != trial_scenario(BASE, 8).start_position_m


def test_bench_summary_and_table() -> None:
    from ardrone_autoland.cli.bench import format_table, summarize

    def trial(ok: bool, err: float, t: float | None, failure: str | None) -> dict[str, object]:
        return {
            "success": ok,
            "landed": t is not None,
            "failure": failure,
            "final_error_m": err,
            "landing_time_s": t,
            "phase_time_s": {"center": 2.0},
            "center_crossings": 1,
        }

    rows = [
        trial(True, 0.01, 8.0, None),
        trial(True, 0.03, 10.0, None),
        trial(False, 0.08, 9.0, "missed"),
        trial(False, 0.5, None, "timeout"),
    ]
    s = summarize(rows)
    assert s["trials"] == 4 and s["successes"] == 2 and s["success_rate"] == 0.5
    # Final error over the landed trials, landing time over the successful ones.
    assert s["final_error_m"]["mean"] == pytest.approx((0.01 + 0.03 + 0.08) / 3)
    assert s["final_error_m"]["max"] == pytest.approx(0.08)
    assert s["landing_time_s"]["mean"] == pytest.approx(9.0)
    assert s["failures"] == {"missed": 1, "timeout": 1}
    table = format_table(
        {**s, "controller": "slicing", "seed": 0, "workers": 1, "wall_time_s": 1.0}
    )
    assert "50.0 % (2/4)" in table and "missed: 1" in table


@pytest.mark.slow
def test_bench_cli_writes_a_repeatable_report(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json

    from click.testing import CliRunner

    from ardrone_autoland.cli.bench import command

    out = tmp_path / "r.json"
    args = [
        "--trials",
        "1",
        "--seed",
        "4",
        "--no-progress",
        "--max-time-s",
        "3",
        "--json",
        str(out),
    ]
    result = CliRunner().invoke(command, args)
    assert result.exit_code == 0, result.output
    assert "success rate" in result.output
    report = json.loads(out.read_text())
    assert report["trials"] == 1 and report["seed"] == 4 and report["controller"] == "slicing"
    assert set(report["final_error_m"]) == {"mean", "p95", "max"}
    assert set(report["landing_time_s"]) == {"mean", "p95"}
    assert report["scenario"]["video_latency_s"] == pytest.approx(0.1)
    # 3 s is too short to land: a timeout, reported as such.
    assert report["failures"] == {"timeout": 1}


@pytest.mark.slow
def test_a_trial_over_the_landing_pad_lands() -> None:
    # The harness renders the scenario's own scene, so the pad is flown when asked for,
    # and its detector knows the same layout.
    scenario = trial_scenario(Scenario(video_latency_s=0.1, landing_pad=True), 3)
    config = HarnessConfig(position_error_m=trial_position_error(3), record=True)
    result = run_trial(scenario, config)
    assert result.success, result.summary()
    assert result.final_error_m <= 0.05
