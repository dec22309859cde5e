"""The bench's virtual-time trials: the ground-station core that `autoland fly` runs lands on
the marker, repeats exactly, and meets the scenario's faults as the fake drone deals them."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ardrone_autoland.bench import (
    TrialConfig,
    TrialResult,
    believed_target_m,
    run_trial,
    trial_position_error,
    trial_scenario,
)
from ardrone_autoland.bench.world import config_for_scenario
from ardrone_autoland.config import config_from_dict
from ardrone_autoland.control import Phase
from ardrone_autoland.sim.scenario import Scenario

BASE = Scenario(video_latency_s=0.1)


def _config(scenario: Scenario, seed: int, **kw: object) -> TrialConfig:
    """What the bench gives the ground station for trial ``seed`` (see bench.runner)."""
    target = believed_target_m(scenario, trial_position_error(seed))
    landing = config_from_dict(
        {"mission": {"target_m": list(target), "video_latency_s": scenario.video_latency_s}}
    )
    return TrialConfig(landing=config_for_scenario(landing, scenario), **kw)  # type: ignore[arg-type]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 11])
def test_seeded_trials_land_on_the_marker(seed: int) -> None:
    scenario = trial_scenario(BASE, seed)
    config = _config(scenario, seed, record=True)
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
    config = _config(scenario, 5, max_time_s=4.0)
    a = run_trial(scenario, config)
    b = run_trial(scenario, config)
    assert a.summary() == b.summary()


def test_without_video_a_drone_taken_over_hovers_then_lands_as_in_fly() -> None:
    # No frames at all: the core (the one `autoland fly` runs) never starts its approach
    # blind; it hovers for [mission] preflight_video_timeout_s, then lands.
    scenario = trial_scenario(BASE, 1)
    result = run_trial(scenario, _config(scenario, 1, video=False, max_time_s=40.0))
    assert not result.success
    assert result.outcome == "video_lost" and result.failure == "video_lost"
    assert result.reason.startswith("no video from the bottom camera: 0 decoded frame(s)")
    assert result.events[-3:] == ("no_usable_video", "landing_finished", "on_ground")
    assert result.landed  # it lands in place
    assert result.frames == 0 and result.frames_with_marker == 0
    assert result.landing_time_s is not None and 5.0 < result.landing_time_s < 15.0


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
    from ardrone_autoland.bench import summarize
    from ardrone_autoland.cli.bench import format_table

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
        "--workers",
        "2",  # the spec and every trial's config cross a process boundary
        "--trials",
        "2",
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
    assert report["trials"] == 2 and report["seed"] == 4 and report["controller"] == "slicing"
    assert set(report["final_error_m"]) == {"mean", "p95", "max"}
    assert set(report["landing_time_s"]) == {"mean", "p95"}
    assert report["scenario"]["video_latency_s"] == pytest.approx(0.1)
    # 3 s is too short to land: a timeout, reported as such.
    assert report["failures"] == {"timeout": 2}
    # The report says how it was produced: every scenario knob, the ground station's config.
    assert report["scenario"]["video_fps"] == 30.0 and "effects" in report["scenario"]
    assert report["spec"]["processing_latency_s"] == pytest.approx(0.03)


@pytest.mark.slow
def test_a_trial_over_the_landing_pad_lands_on_ring_poses_below_the_main_marker_s_reach() -> None:
    # The bench renders the scenario's own scene, so the pad is flown when asked for,
    # and its detector knows the same layout.
    scenario = trial_scenario(Scenario(video_latency_s=0.1, landing_pad=True), 3)
    result = run_trial(scenario, _config(scenario, 3, record=True))
    assert result.success, result.summary()
    assert result.final_error_m <= 0.05
    # The hand-over: once the 13 cm marker no longer fits the image (below ~0.28 m), the
    # small ring markers alone give the pose down to the 0.20 m motor cut. In real time
    # (`fly --sim`) that band lasts ~0.15 s and a loaded machine may process no frame in
    # it; in virtual time the same core sees it every run.
    assert result.ring_only_fixes >= 2, (result.ring_only_fixes, result.main_marker_lowest_m)
    assert result.main_marker_lowest_m is not None and result.main_marker_lowest_m > 0.25


# --- the scenario's wire faults, applied as the fake drone applies them ----------------

FAULT_BASE = trial_scenario(BASE, 3)
SHORT = _config(FAULT_BASE, 3, max_time_s=3.0)


@pytest.fixture(scope="module")
def clean() -> TrialResult:
    return run_trial(FAULT_BASE, SHORT)


def test_fault_free_trial_counts_no_faults(clean: TrialResult) -> None:
    result = clean
    assert set(result.faults.values()) == {0}
    assert "video_disconnects" in result.summary()["faults"]
    # 30 fps for 3 s, less the latency still in flight at the end.
    assert result.frames >= 80


@pytest.mark.slow
def test_video_stalls_cut_the_frames_and_the_pilot_still_sees_the_marker(
    clean: TrialResult,
) -> None:
    stalled = run_trial(replace(FAULT_BASE, video_stall_rate_hz=1.0, video_stall_s=0.5), SHORT)
    f = stalled.faults
    assert f["video_frames_stalled"] >= 10
    assert stalled.frames <= clean.frames - f["video_frames_stalled"] + 2
    assert stalled.frames_with_marker > 20  # it recovers after each stall


@pytest.mark.slow
def test_video_disconnects_lose_frames_and_reconnect_to_a_fresh_idr(clean: TrialResult) -> None:
    dropped = run_trial(replace(FAULT_BASE, video_disconnect_rate_hz=1.0), SHORT)
    f = dropped.faults
    assert f["video_disconnects"] >= 1
    # Each drop loses the frames in flight plus the 0.1 s reconnect (3 frames at 30 fps).
    assert dropped.frames <= clean.frames - 3 * f["video_disconnects"]
    # The new connection starts with an IDR, so decoding resumes at once.
    assert f["video_frames_skipped"] == 0
    assert dropped.frames_with_marker > 40


@pytest.mark.slow
def test_corrupted_video_bytes_go_through_resync_and_decoder_recovery(clean: TrialResult) -> None:
    result = run_trial(replace(FAULT_BASE, video_corruption=0.3), SHORT)
    f = result.faults
    assert f["video_bytes_corrupted"] >= 10
    # The flipped bytes reached the framer and decoder (the flight differs from the clean
    # one), which resynced and concealed them: the marker is still seen all along.
    assert result.summary() != clean.summary()
    assert result.frames_with_marker > 20


def test_navdata_corruption_duplication_and_reordering_are_dropped_like_the_client() -> None:
    sc = replace(FAULT_BASE, navdata_corruption=0.3, navdata_duplication=0.2, navdata_reorder=0.2)
    result = run_trial(sc, replace(SHORT, video=False, max_time_s=2.0))
    f = result.faults
    assert f["navdata_corrupted"] >= 3 and f["navdata_duplicated"] >= 2
    # A flipped byte fails the checksum (or another rule): never fused.
    assert f["navdata_dropped_invalid"] >= f["navdata_corrupted"] - 1
    # Duplicates and the held-back packet of a reorder arrive with an old sequence.
    assert f["navdata_dropped_old"] >= f["navdata_duplicated"]
    assert result.abort_reason is None  # the link stays up


def test_fault_pattern_repeats_for_a_seed() -> None:
    sc = replace(FAULT_BASE, navdata_corruption=0.5, navdata_duplication=0.5, navdata_loss=0.3)
    cfg = replace(SHORT, video=False, max_time_s=2.0)
    faults = run_trial(sc, cfg).faults
    assert faults == run_trial(sc, cfg).faults
    others = [run_trial(replace(sc, seed=sc.seed + k), cfg).faults for k in (1, 2, 3)]
    assert any(o != faults for o in others)


@pytest.mark.slow
def test_a_decoy_in_view_the_bench_lands_on_the_locked_marker() -> None:
    # The decoy (id 7) 30 cm from the landing marker, both in view from the start: the
    # core picks the marker where the estimate expects it, locks its id, lands on it.
    scenario = replace(
        trial_scenario(BASE, 4),
        start_position_m=(0.1, 0.0, 1.0),
        start_altitude_m=1.0,
        second_marker_id=7,
        second_marker_position_m=(0.3, 0.0),
    )
    result = run_trial(scenario, _config(scenario, 4))
    assert result.marker_id == 0
    assert result.success, result.summary()


def test_a_video_stall_hovers_then_the_video_comes_back() -> None:
    # One 1.5 s stall early on: the watchdog hovers after 1 s (video_stalled), the frames
    # come back before the 5 s abort, and the flight goes on.
    scenario = replace(FAULT_BASE, video_stall_rate_hz=0.5, video_stall_s=1.5)
    result = run_trial(scenario, _config(scenario, 3, max_time_s=6.0))
    assert result.faults["video_frames_stalled"] >= 40
    assert result.outcome != "video_lost"
    assert "video_stalled" in result.events and "video_resumed" in result.events
    assert result.events.index("video_stalled") < result.events.index("video_resumed")
    assert result.frames_with_marker > 30
