"""Every option of `autoland bench` acts: a walk over the click command's params.

Each option is given a value other than its default (with the options it needs, e.g. the
second marker's id for its position) and the test shows that what the bench then runs
differs from the run without it (same prerequisites): the fast test compares what
``run_bench`` is handed (the spec, the trial count and seed, and trial 0's scenario and
ground-station config); the slow one flies trial 0 for 2 s and compares the per-trial
summary. Options that say how to run rather than what (``RUN_CONTROL``) and those that
cannot change a 2 s trial (``NOT_IN_2_S``) are listed with the reason and the test that
checks them instead.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import click
import pytest
from click.testing import CliRunner

from ardrone_autoland.bench import runner
from ardrone_autoland.bench.runner import trial_setup
from ardrone_autoland.bench.trial import run_trial
from ardrone_autoland.cli import bench as bench_cli
from ardrone_autoland.sim.scenario import Scenario

# option name -> (its arguments, the arguments it needs, given to both sides)
SPECIAL: dict[str, tuple[list[str], list[str]]] = {
    "trials": (["--trials", "3"], []),
    "seed": (["--seed", "5"], []),
    "controller": (["--controller", "pid"], []),
    "randomize": (["--randomize", "envelope"], []),
    "navdata_full": (["--navdata-full"], []),
    "min_height_m": (["--min-height-m", "1.2"], []),
    "scenario__start_battery_pct": (["--start-battery-pct", "10"], []),
    "scenario__dynamics__battery_land_pct": (["--dynamics-battery-land-pct", "99.9"], []),
    "scenario__dynamics__max_substep_s": (["--dynamics-max-substep-s", "0.001"], []),
    "scenario__effects__light_direction_rad": (
        ["--effects-light-direction-rad", "1.0"],
        ["--effects-light-gradient", "0.5"],
    ),
    "scenario__video_latency_step_s": (
        ["--video-latency-step-s", "0.2"],
        ["--dynamics-latency-step-rate-hz", "5"],
    ),
    "scenario__video_stall_rate_hz": (["--video-stall-rate-hz", "2"], []),
    "scenario__video_disconnect_rate_hz": (["--video-disconnect-rate-hz", "2"], []),
    "max_time_s": (["--max-time-s", "2.5"], []),
    "scenario__start_position_m": (["--start-position-m", "0.3", "0.2", "0"], []),
    "scenario__start_airborne": (["--no-start-airborne"], []),
    "scenario__marker_in_view": (["--no-marker-in-view"], []),
    "scenario__marker_id": (["--marker-id", "3"], []),
    "scenario__marker_dictionary": (["--marker-dictionary", "DICT_4X4_50"], []),
    "scenario__second_marker_id": (["--second-marker-id", "5"], []),
    "scenario__second_marker_position_m": (
        ["--second-marker-position-m", "0.5", "0.2"],
        ["--second-marker-id", "5"],
    ),
    "scenario__second_marker_size_m": (
        ["--second-marker-size-m", "0.1"],
        ["--second-marker-id", "5"],
    ),
    "scenario__second_marker_yaw_rad": (
        ["--second-marker-yaw-rad", "0.1"],
        ["--second-marker-id", "5"],
    ),
    "scenario__landing_pad": (["--landing-pad"], []),
    "scenario__pad_small_size_m": (["--pad-small-size-m", "0.025"], ["--landing-pad"]),
    "scenario__pad_first_small_id": (["--pad-first-small-id", "120"], ["--landing-pad"]),
    "scenario__pad_nested": (["--pad-nested"], ["--landing-pad", "--marker-id", "7"]),
    "scenario__sensors__velocity_frame": (["--sensors-velocity-frame", "body"], []),
    "scenario__camera_native_width_px": (
        ["--camera-native-width-px", "160"],  # the last one given wins
        ["--camera-native-width-px", "320", "--camera-native-height-px", "240"],
    ),
    "scenario__camera_native_height_px": (
        ["--camera-native-height-px", "120"],
        ["--camera-native-width-px", "320", "--camera-native-height-px", "240"],
    ),
    "scenario__navdata_full_rate_hz": (["--navdata-full-rate-hz", "100"], ["--navdata-full"]),
    "scenario__dynamics__latency_walk_time_constant_s": (
        ["--dynamics-latency-walk-time-constant-s", "1.0"],
        ["--dynamics-command-latency-walk-std-s", "0.03"],
    ),
    "scenario__dynamics__latency_step_rate_hz": (
        ["--dynamics-latency-step-rate-hz", "2.0"],
        ["--dynamics-command-latency-step-s", "0.1"],
    ),
    "scenario__video_stall_s": (["--video-stall-s", "0.2"], ["--video-stall-rate-hz", "1.0"]),
    "scenario__dynamics__gust_time_constant_s": (
        ["--dynamics-gust-time-constant-s", "0.5"],
        ["--dynamics-gust-std-m-s", "0.3"],
    ),
    "scenario__sensors__flow_bias_time_constant_s": (
        ["--sensors-flow-bias-time-constant-s", "2.0"],
        ["--sensors-flow-bias-std-m-s", "0.04"],
    ),
}
PROBABILITIES = {"marker_occlusion", "at_loss", "navdata_loss", "navdata_duplication"}
PROBABILITIES |= {"navdata_reorder", "navdata_corruption", "video_corruption"}
PROBABILITIES |= {"sonar_outlier_prob", "sonar_dropout_prob"}

# How to run, not what: they cannot change a trial. Each is checked by the test named.
RUN_CONTROL = {
    "workers": "the pool size: test_bench_trial::test_bench_cli_writes_a_repeatable_report",
    "scheduler": "the executor: test_bench_cluster::test_dask_cluster_gives_the_same_results",
    "json_path": "where the report goes: test_bench_rerun::test_rerun_repeats_a_report",
    "progress": "the progress bar on stderr",
    "rerun_path": "takes every option from a report: test_bench_rerun",
    "sweeps": "one run per grid point: test_bench_sweep",
    "plot_path": "needs --sweep: test_bench_sweep::test_sweep_plot",
}

# They change trial 0's inputs (the fast test) but cannot change its first 2 s; the
# reason, and where they are shown to act.
NOT_IN_2_S = {
    "trials": "the number of trials, not one trial: run_bench is handed it (fast test)",
    "scenario__second_marker_id": "the core ignores a decoy once locked: "
    "test_bench_trial::test_a_decoy_in_view_the_bench_lands_on_the_locked_marker",
    "scenario__second_marker_position_m": "the decoy, as above",
    "scenario__second_marker_size_m": "the decoy, as above",
    "scenario__second_marker_yaw_rad": "the decoy, as above",
    "scenario__dynamics__control_vz_max_m_s": "no gaz in the first 2 s (descent after centring)",
    "scenario__dynamics__vz_time_constant_s": "no gaz in the first 2 s",
    "scenario__dynamics__altitude_max_m": "no gaz in the first 2 s; the drone is below it",
    "scenario__dynamics__altitude_min_m": "no gaz in the first 2 s",
    "scenario__sensors__sonar_noise_m": "the height loop acts only in the descent, after 2 s",
    "scenario__sensors__sonar_min_m": "the drone is above 0.2 m in the first 2 s",
    "scenario__sensors__sonar_max_m": "the drone flies below 1.5 m",
    "scenario__dynamics__hover_drift_max_m_s": "the drift (std 1 cm/s) does not reach 3 cm/s",
    "scenario__sensors__flow_bias_max_m_s": "the bias (std 1 cm/s) does not reach 5 cm/s",
    "scenario__dynamics__takeoff_altitude_m": "the bench starts airborne: "
    "tests/sim/test_sim_dynamics.py",
    "scenario__dynamics__takeoff_spinup_s": "the bench starts airborne, as above",
    "scenario__dynamics__takeoff_vz_m_s": "the bench starts airborne, as above",
    "scenario__dynamics__landing_vz_m_s": "TRANS_LANDING comes after 2 s",
    "scenario__dynamics__ground_effect_height_m": "the drone is above 0.3 m in the first 2 s",
    "scenario__dynamics__ground_effect_turbulence_m_s2": "the drone is above 0.2 m",
    "scenario__dynamics__ground_effect_authority": "the drone is above 0.2 m",
    "scenario__dynamics__battery_drain_flying_pct_s": "navdata reports whole %: 2 s drain < 1 %",
    "scenario__dynamics__battery_drain_idle_pct_s": "drains only on the ground",
    "scenario__dynamics__link_loss_timeout_s": "the ground station never goes 2 s silent: "
    "tests/sim/test_sim_dynamics.py",
    "scenario__dynamics__link_loss_land_after_s": "as above",
    "scenario__com_watchdog_s": "the client sends every 30 ms: the watchdog never fires",
}


def _value(param: click.Parameter) -> list[str]:
    name = param.name or ""
    if name in SPECIAL:
        return SPECIAL[name][0]
    opt = param.opts[0]
    field = name.split("__")[-1]
    if isinstance(param, click.Option) and param.is_flag:
        return [opt] if not param.default else [param.secondary_opts[0]]
    default: Any = param.default
    if name.startswith("scenario__"):
        default = Scenario()
        for part in name.split("__")[1:]:
            default = getattr(default, part)
    if field in PROBABILITIES:
        return [opt, "0.2"]
    if isinstance(default, tuple):
        return [opt, *(str(1.5 * float(v) + 0.1) for v in default)]
    if isinstance(default, int):
        return [opt, str(default + 1)]
    if isinstance(default, float):
        return [opt, str(1.5 * default + 0.05)]
    if default is None and name in ("command_latency_ms", "video_latency_ms"):
        return [opt, "200"]
    if default is None and name == "gust_mps":
        return [opt, "0.3"]
    raise AssertionError(f"no test value for {name} (default {default!r}): add it to SPECIAL")


class _Captured(Exception):
    def __init__(self, spec: Any, trials: int, seed: int) -> None:
        self.spec, self.trials, self.seed = spec, trials, seed


def _capture(args: list[str], monkeypatch: pytest.MonkeyPatch) -> _Captured:
    def fake(spec: Any, trials: int, seed: int, workers: int, **_: Any) -> Any:
        raise _Captured(spec, trials, seed)

    monkeypatch.setattr(bench_cli, "run_bench", fake)
    # Seed 10's trial 0 starts 0.26 m from the marker at 1.23 m: in view, so the vision
    # options act within 2 s (a later --seed or --max-time-s wins).
    result = CliRunner().invoke(bench_cli.command, ["--max-time-s", "2", "--seed", "10", *args])
    assert isinstance(result.exception, _Captured), (args, result.output, result.exception)
    return result.exception


def _inputs(c: _Captured) -> str:
    scenario, config = trial_setup(c.spec, c.seed, 0)
    return repr((c.trials, c.seed, scenario, config))


def _walk(tmp_path: Path) -> list[tuple[str, list[str], list[str]]]:
    config = tmp_path / "landing.toml"
    config.write_text("[mission]\nvideo_latency_s = 0.25\n")
    SPECIAL["config_path"] = (["--config", str(config)], [])
    walk = []
    for param in bench_cli.command.params:
        name = param.name or ""
        if name in RUN_CONTROL:
            continue
        args = _value(param)
        walk.append((name, args, SPECIAL.get(name, ([], []))[1]))
    return walk


def test_every_option_is_walked() -> None:
    names = {p.name for p in bench_cli.command.params}
    assert set(RUN_CONTROL) <= names
    assert set(NOT_IN_2_S) <= names
    assert len(names) > 100  # the scenario options are there


def test_every_option_changes_what_the_bench_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    unchanged = []
    for name, args, needs in _walk(tmp_path):
        with_it = _inputs(_capture([*needs, *args], monkeypatch))
        without = _inputs(_capture(needs, monkeypatch))
        if with_it == without:
            unchanged.append(name)
    assert unchanged == []


def _trial_summary(job: tuple[Any, int]) -> dict[str, Any]:
    spec, seed = job
    return run_trial(*trial_setup(spec, seed, 0)).summary()


@pytest.mark.slow
def test_every_option_changes_a_2_s_trial(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # About 120 trials of 2 s: run on two processes (the specs are what run_bench sends).
    walk = _walk(tmp_path)
    jobs: dict[tuple[str, ...], tuple[Any, int]] = {}
    for _, args, needs in walk:
        for key in (tuple(needs), (*needs, *args)):
            if key not in jobs:
                c = _capture(list(key), monkeypatch)
                jobs[key] = (c.spec, c.seed)
    keys = list(jobs)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(2, mp_context=context, initializer=runner.one_thread) as pool:
        summaries = dict(zip(keys, pool.map(_trial_summary, [jobs[k] for k in keys]), strict=True))
    unchanged, changed_anyway = [], []
    for name, args, needs in walk:
        same = summaries[(*needs, *args)] == summaries[tuple(needs)]
        if same and name not in NOT_IN_2_S:
            unchanged.append(name)
        if not same and name in NOT_IN_2_S:
            changed_anyway.append(name)
    assert unchanged == [], f"no effect in 2 s: {unchanged}"
    assert changed_anyway == [], f"acts in 2 s after all: {changed_anyway}"


def test_run_bench_is_what_the_cli_calls() -> None:
    # run_bench is imported, not re-exported, by the CLI module: the test looks at that binding.
    assert bench_cli.run_bench is runner.run_bench  # type: ignore[attr-defined]
