"""`autoland plot` marks the ground track's start where the estimate really knew it (issue 15)."""

from __future__ import annotations

from typing import Any

import pytest

from ardrone_autoland.cli.plot import flight_series, plot_landing


def _flight(*, fix: bool, target_m: tuple[float, float] = (0.0, 0.0)) -> tuple[list[Any], Any]:
    header = {"config": {"marker": {"marker_size_m": 0.13}, "mission": {"target_m": target_m}}}
    start = (-target_m[0], -target_m[1], 0.8)
    records: list[dict[str, Any]] = [
        {"kind": "start", "t_s": 10.0, "position_m": list(start)},
        {"kind": "phase", "t_s": 10.0, "phase": "APPROACH"},
    ]
    # Before the fix the filter sits at its start; the fix moves it 28 cm away.
    for i in range(5):
        records.append(_tick(10.1 + 0.1 * i, start))
    if fix:
        records.append(
            {
                "kind": "detection",
                "t_s": 10.6,
                "capture_s": 10.55,
                "observation": {"camera_position_m": [0.28, 0.02, 0.8]},
            }
        )
        for i in range(5):
            records.append(_tick(10.7 + 0.1 * i, (0.28 - 0.05 * i, 0.02, 0.8)))
    return records, header


def _tick(t_s: float, position: tuple[float, float, float]) -> dict[str, Any]:
    return {
        "kind": "tick",
        "t_s": t_s,
        "estimate": {"position_m": list(position)},
        "command": {"roll": 0.0, "pitch": 0.0, "gaz": 0.0, "yaw": 0.0},
    }


def _track(figure: Any) -> Any:
    return next(ax for ax in figure.axes if ax.get_title().startswith("ground track"))


def test_the_start_is_the_first_marker_fix_not_the_filters_origin() -> None:
    series = flight_series(*_flight(fix=True))
    assert series["est_x"][0] == 0.0  # the filter's state before the fix: the origin
    assert series["start_xy"] == pytest.approx((0.28, 0.02))
    assert series["start_source"] == "first marker fix"


def test_the_start_is_the_given_target_position() -> None:
    series = flight_series(*_flight(fix=True, target_m=(0.3, -0.1)))
    assert series["start_xy"] == pytest.approx((-0.3, 0.1))
    assert series["start_source"] == "--target-m"


def test_a_flight_that_never_saw_the_marker_marks_no_start_and_says_so() -> None:
    series = flight_series(*_flight(fix=False))
    assert series["start_xy"] is None
    track = _track(plot_landing(series))
    labels = [t.get_text() for t in track.get_legend().get_texts()]
    assert "no start: the marker was never seen" in labels
    assert not any(label.startswith("start") for label in labels)
    track = _track(plot_landing(flight_series(*_flight(fix=True))))
    start = next(line for line in track.get_lines() if line.get_label().startswith("start"))
    assert start.get_xdata()[0] == pytest.approx(28.0)  # cm, not the origin
