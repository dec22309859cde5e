"""The flight recorder: values to JSON and back, the folder it writes, reading it back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import av
import numpy as np
import pytest

from ardrone_autoland.control import Command, Phase
from ardrone_autoland.estimation import NavReading
from ardrone_autoland.recorder import (
    FlightRecorder,
    default_flight_dir,
    draw_observation,
    from_jsonable,
    read_flight,
    to_jsonable,
)
from ardrone_autoland.vision import MarkerObservation


def _observation() -> MarkerObservation:
    return MarkerObservation(
        marker_id=7,
        corners_px=np.array([[300.0, 160.0], [340.5, 160.0], [340.5, 200.25], [300.0, 200.0]]),
        camera_position_m=(0.1, -0.05, 0.8),
        yaw_rad=0.3,
        roll_rad=0.01,
        pitch_rad=-0.02,
        reprojection_error_px=0.2,
        size_px=40.2,
        quality=0.9,
        r_world_cam=np.diag([1.0, -1.0, -1.0]),
        marker_ids=(7,),
    )


def test_values_survive_json_exactly() -> None:
    reading = NavReading(1.5, 0.8, 0.1, -0.2, 0.0, 0.01, -0.02, 1.2, 55.0, True, False, 4)
    assert from_jsonable(NavReading, json.loads(json.dumps(to_jsonable(reading)))) == reading
    obs = _observation()
    back = from_jsonable(MarkerObservation, json.loads(json.dumps(to_jsonable(obs))))
    np.testing.assert_array_equal(back.corners_px, obs.corners_px)
    np.testing.assert_array_equal(back.r_world_cam, obs.r_world_cam)
    assert back.camera_position_m == obs.camera_position_m
    assert back.marker_ids == (7,) and back.quality == 0.9
    command = Command.move(0.1, -0.2, 0.3, 0.0)
    assert from_jsonable(Command, to_jsonable(command)) == command
    assert to_jsonable(Phase.DESCEND) == "DESCEND"
    assert from_jsonable(Phase, "DESCEND") is Phase.DESCEND
    # JSON has no NaN: it becomes null, and a float field reads it back as NaN.
    assert to_jsonable({"x": math.nan, "y": math.inf}) == {"x": None, "y": None}
    assert math.isnan(from_jsonable(float, None))


def test_recorder_writes_log_video_and_summary(tmp_path: Path) -> None:
    directory = tmp_path / "flight"
    with FlightRecorder(directory) as rec:
        rec.record("navdata", 0.0, reading={"altitude_m": 1.0}, extra=np.float64(2.5))
        for i in range(20):
            image = np.full((360, 640, 3), 10 * i, np.uint8)
            rec.add_frame(image, i / 30.0, _observation() if i % 2 else None)
            rec.record("tick", i / 30.0, command=Command.move(0.1, 0.0, 0.0, 0.0))
    rec.write_summary({"outcome": "landed", "distance_m": 0.012})
    flight = read_flight(directory)
    assert flight.header["format"] == "ardrone_autoland.flight"
    assert flight.header["version"] == 1
    assert len(flight.of_kind("tick")) == 20
    assert flight.of_kind("navdata")[0]["extra"] == 2.5
    assert not flight.truncated
    assert flight.summary is not None and flight.summary["outcome"] == "landed"
    # Frames come faster than real time here: the encoder may drop some rather than
    # hold up the caller, and counts what it dropped.
    written = flight.summary["video_frames"]
    assert written + flight.summary["video_frames_dropped"] == 20
    assert written >= 8  # the queue holds 8 frames, so at least those are encoded
    assert flight.summary["records"] == 22
    assert flight.video_path is not None
    with av.open(str(flight.video_path)) as container:
        frames = list(container.decode(video=0))
    assert len(frames) == written
    assert (frames[0].width, frames[0].height) == (640, 360)


def test_a_cut_last_line_and_a_broken_middle_line_are_skipped_with_a_warning(
    tmp_path: Path,
) -> None:
    directory = tmp_path / "f"
    with FlightRecorder(directory, video=False) as rec:
        rec.record("tick", 1.0, a=1)
        rec.record("tick", 1.5, a=2)
    log = directory / "flight.jsonl"
    log.write_text(log.read_text() + '{"kind": "tick", "t_s": 2.0, "a"', encoding="utf-8")
    flight = read_flight(directory)
    assert flight.truncated and len(flight.records) == 2
    assert not flight.warnings  # a cut last line is what a crash leaves: no warning
    log.write_text(log.read_text().replace('"a":1', '"a":'), encoding="utf-8")
    flight = read_flight(directory)
    # The damaged middle line is skipped and named; the intact ones are kept.
    assert [r["a"] for r in flight.records] == [2]
    assert len(flight.warnings) == 1 and "flight.jsonl:2: not a JSON line" in flight.warnings[0]


def test_not_a_flight_folder(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"flight\.jsonl"):
        read_flight(tmp_path)
    (tmp_path / "flight.jsonl").write_text('{"kind": "tick"}\n')
    with pytest.raises(ValueError, match="no header"):
        read_flight(tmp_path)


def test_default_folders_are_dated_and_unique(tmp_path: Path) -> None:
    import datetime as dt

    when = dt.datetime(2026, 12, 14, 21, 5, 9)
    first = default_flight_dir(tmp_path, when)
    assert first.name == "2026-12-14_21-05-09"
    first.mkdir()
    assert default_flight_dir(tmp_path, when).name == "2026-12-14_21-05-09_2"


def test_the_detection_is_drawn_on_a_copy() -> None:
    image = np.zeros((360, 640, 3), np.uint8)
    out = draw_observation(image, _observation())
    assert not image.any()
    # The marker outline is drawn in green along its top edge.
    assert out[160, 320, 1] == 255
