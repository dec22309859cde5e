"""The bench's reproducibility and scale-out: unchanged defaults, refusals, --rerun,
Dask, --sweep, --randomize."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from ardrone_autoland.bench.envelope import ENVELOPE, FIXED, draw
from ardrone_autoland.bench.runner import BenchSpec, run_bench
from ardrone_autoland.cli import bench as bench_cli
from ardrone_autoland.sim.scenario import Scenario

DATA = Path(__file__).parent / "data"


def _bench(args: list[str]) -> Any:
    result = CliRunner().invoke(bench_cli.command, ["--no-progress", *args])
    return result


def _report(tmp_path: Path, args: list[str], name: str = "r.json") -> dict[str, Any]:
    out = tmp_path / name
    result = _bench([*args, "--json", str(out)])
    assert result.exit_code == 0, (result.output, result.exception)
    report: dict[str, Any] = json.loads(out.read_text())
    return report


def _same(a: Any, b: Any) -> bool:
    """Equal, floats to 1e-9 relative: the stored reports were taken on another CPU, whose
    libm and numpy kernels may round the last bit differently (seen: 1e-16 in a bias)."""
    if isinstance(a, float) or isinstance(b, float):
        return (
            isinstance(a, int | float)
            and isinstance(b, int | float)
            and (math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12))
        )
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def test_same_is_strict_beyond_rounding() -> None:
    assert _same({"a": [1.0, 2]}, {"a": [1.0 + 1e-15, 2]})
    assert not _same({"a": [1.0, 2]}, {"a": [1.0001, 2]})
    assert not _same({"a": [1.0]}, {"a": [1.0, 2]})
    assert not _same({"a": "x"}, {"a": "y"})


def test_no_new_option_gives_the_results_of_before(tmp_path: Path) -> None:
    expected = json.loads((DATA / "expected_seed7_2s.json").read_text())
    report = _report(tmp_path, ["--trials", "1", "--seed", "7", "--max-time-s", "2"])
    assert _same(report["per_trial"], expected["per_trial"])


@pytest.mark.slow
def test_a_whole_default_landing_is_the_one_of_before(tmp_path: Path) -> None:
    expected = json.loads((DATA / "expected_seed0_full.json").read_text())
    report = _report(tmp_path, ["--trials", "1", "--seed", "0"])
    assert _same(report["per_trial"], expected["per_trial"])
    assert report["per_trial"][0]["success"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--command-latency-ms", "200", "--dynamics-command-latency-s", "0.1"], "same knob"),
        (["--video-latency-ms", "200", "--video-latency-s", "0.1"], "same knob"),
        (["--gust-mps", "0.2", "--dynamics-gust-std-m-s", "0.1"], "same knob"),
        (["--wind-mps", "1", "--dynamics-wind-m-s", "0.1", "0"], "would replace"),
        (["--start-position-m", "0.1", "0.1", "0", "--max-offset-m", "0.5"], "fixes what"),
        (["--start-altitude-m", "1.2", "--min-height-m", "1.1"], "fixes what"),
        (["--navdata-full-rate-hz", "100"], "needs --navdata-full"),
        (["--navdata-full", "--navdata-demo-rate-hz", "5"], "does nothing"),
        (["--randomize", "envelope", "--video-fps", "20"], "draws"),
        (["--plot", "x.png"], "--sweep"),
    ],
)
def test_combinations_that_would_ignore_an_option_are_refused(
    args: list[str], message: str
) -> None:
    result = _bench(["--trials", "1", *args])
    assert result.exit_code == 2, result.output
    assert message in result.output


def test_the_same_latency_twice_is_accepted(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[BenchSpec] = []

    def fake(spec: BenchSpec, *a: Any, **k: Any) -> Any:
        seen.append(spec)
        raise SystemExit(0)

    monkeypatch.setattr(bench_cli, "run_bench", fake)
    _bench(["--command-latency-ms", "200", "--dynamics-command-latency-s", "0.2"])
    _bench(["--video-latency-s", "0"])  # 0 means 0, not the 100 ms default
    assert seen[0].base.dynamics.command_latency_s == pytest.approx(0.2)
    assert seen[1].base.video_latency_s == 0.0


def test_rerun_repeats_a_report(tmp_path: Path) -> None:
    args = ["--trials", "2", "--seed", "3", "--max-time-s", "1.5", "--video-fps", "20"]
    first = _report(tmp_path, [*args, "--start-yaw-rad", "0.5"], "a.json")
    again = _report(tmp_path, ["--rerun", str(tmp_path / "a.json")], "b.json")
    assert again["per_trial"] == first["per_trial"]
    assert again["spec"] == first["spec"]
    refused = _bench(["--rerun", str(tmp_path / "a.json"), "--seed", "4"])
    assert refused.exit_code == 2
    assert "--seed" in refused.output


def test_randomize_records_each_trials_draw(tmp_path: Path) -> None:
    report = _report(
        tmp_path, ["--trials", "2", "--seed", "1", "--max-time-s", "1", "--randomize", "envelope"]
    )
    draws = [t["drawn"] for t in report["per_trial"]]
    assert draws[0] != draws[1]
    assert draws[0] == draw("envelope", report["per_trial"][0]["seed"])
    for r in ENVELOPE:
        if not r.choices:
            assert r.low <= draws[0][r.path] <= r.high
    assert {k: draws[0][k] for k in FIXED} == FIXED


def test_pessimistic_is_the_bad_end_of_every_range() -> None:
    corner = draw("pessimistic", 1)
    assert corner == draw("pessimistic", 2)
    for r in ENVELOPE:
        assert corner[r.path] == ("body" if r.choices else r.bad)
        if not r.choices:
            assert r.low <= r.bad <= r.high


def test_sweep_prints_a_row_per_grid_point(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep.toml"
    sweep.write_text("[sweep]\nmarker_error_m = [0.0, 0.3]\n")
    args = ["--trials", "1", "--max-time-s", "1", "--sweep", "video_fps=15,30"]
    result = _bench([*args, "--sweep", str(sweep), "--json", str(tmp_path / "s.json")])
    assert result.exit_code == 0, (result.output, result.exception)
    lines = result.output.strip().splitlines()
    assert lines[0].split()[:3] == ["video_fps", "marker_error_m", "success"]
    points = json.loads((tmp_path / "s.json").read_text())["sweep"]
    assert [p["point"] for p in points] == [
        {"video_fps": 15.0, "marker_error_m": 0.0},
        {"video_fps": 15.0, "marker_error_m": 0.3},
        {"video_fps": 30.0, "marker_error_m": 0.0},
        {"video_fps": 30.0, "marker_error_m": 0.3},
    ]
    assert points[0]["scenario"]["video_fps"] == 15.0
    assert points[0]["per_trial"][0]["frames"] < points[2]["per_trial"][0]["frames"]


def test_sweep_plot(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    plot = tmp_path / "sweep.png"
    args = ["--trials", "1", "--max-time-s", "0.5", "--sweep", "controller=slicing,pid"]
    result = _bench([*args, "--plot", str(plot)])
    assert result.exit_code == 0, (result.output, result.exception)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweep_refuses_unknown_keys_and_bad_values() -> None:
    for item in ("nope=1,2", "video_fps=fast", "dynamics=1"):
        result = _bench(["--trials", "1", "--sweep", item])
        assert result.exit_code == 2, result.output


@pytest.mark.slow
def test_dask_cluster_gives_the_same_results() -> None:
    distributed = pytest.importorskip("dask.distributed")
    spec = BenchSpec(base=Scenario(video_latency_s=0.1), max_time_s=1.0)
    local = run_bench(spec, 2, 11, 1, progress=False)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        remote = run_bench(spec, 2, 11, 2, progress=False, scheduler=cluster.scheduler_address)
    assert remote["per_trial"] == local["per_trial"]
    assert remote["scheduler"] == cluster.scheduler_address
