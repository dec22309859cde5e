"""The camera the fake drone really has: a calibration error, a mounting error and the
encoder's quality change only the video, each as much as it should, and by default
nothing (the ground station keeps the nominal calibration)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import cv2
import numpy as np
import pytest

from ardrone_autoland.sim.camera_model import mounting_rotation, true_bottom_camera
from ardrone_autoland.sim.encoder import PaveVideoSource
from ardrone_autoland.sim.render import NO_EFFECTS, bottom_camera_rotation_world
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.sim.video_out import RendererCache, VideoPipeline
from ardrone_autoland.vision.camera import CameraModel

CAM = CameraModel.ardrone2_bottom()
QUIET = Scenario(effects=NO_EFFECTS)  # no noise: the same image every time
ABOVE_MARKER_M = (0.0, 0.0, 1.0)


def _render(**knobs: Any) -> np.ndarray:
    pipeline = VideoPipeline(replace(QUIET, **knobs))
    return pipeline.render(ABOVE_MARKER_M, bottom_camera_rotation_world(0.0), True)


def _corners(image: np.ndarray) -> np.ndarray:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, params).detectMarkers(image)
    assert ids is not None and list(ids.ravel()) == [0]
    return np.asarray(corners[0], np.float64).reshape(4, 2)


def _side_px(corners: np.ndarray) -> float:
    return float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))


@pytest.fixture(scope="module")
def nominal() -> np.ndarray:
    return _corners(_render())


def test_the_defaults_are_the_calibrated_camera_mounted_as_designed() -> None:
    assert true_bottom_camera(Scenario(), CAM) is CAM
    assert mounting_rotation(Scenario()) is None
    assert RendererCache.for_scenario(Scenario()).bottom_camera == CAM


def test_a_focal_error_scales_the_marker_in_the_image(nominal: np.ndarray) -> None:
    longer = _corners(_render(camera_focal_error=0.1))
    assert _side_px(longer) / _side_px(nominal) == pytest.approx(1.1, rel=0.005)
    # About the principal point, where the marker is seen (straight below the camera).
    assert longer.mean(axis=0) == pytest.approx(nominal.mean(axis=0), abs=0.1)


def test_a_principal_point_offset_moves_the_marker(nominal: np.ndarray) -> None:
    moved = _corners(_render(camera_principal_point_offset_px=(12.0, -7.0)))
    assert moved.mean(axis=0) - nominal.mean(axis=0) == pytest.approx([12.0, -7.0], abs=0.1)
    assert _side_px(moved) == pytest.approx(_side_px(nominal), rel=0.005)


@pytest.mark.parametrize(
    ("angles_rad", "shift_px"),
    [
        ((0.02, 0.0), (0.0, CAM.fy_px * math.tan(0.02))),
        ((0.0, 0.02), (-CAM.fx_px * math.tan(0.02), 0.0)),
    ],
)
def test_a_misaligned_camera_shifts_the_image_by_f_times_the_angle(
    nominal: np.ndarray, angles_rad: tuple[float, float], shift_px: tuple[float, float]
) -> None:
    tilted = _corners(_render(camera_misalignment_rad=angles_rad))
    shift = tilted.mean(axis=0) - nominal.mean(axis=0)
    assert shift == pytest.approx(list(shift_px), abs=0.2)
    assert math.hypot(*shift) > 13.0  # about 13.75 px: fx * 0.02


def _stream_bytes(scenario: Scenario, frames: int = 6) -> list[bytes]:
    pipeline = VideoPipeline(scenario)
    pose = (ABOVE_MARKER_M, bottom_camera_rotation_world(0.0))
    return [pipeline.frame(*pose, True, 33 * i) for i in range(frames)]


def test_the_default_encoder_is_the_one_of_before() -> None:
    image = _render()
    source = PaveVideoSource(640, 360, 30, 15)
    before = [b"".join(source.encode(image, timestamp_ms=33 * i)) for i in range(6)]
    assert _stream_bytes(QUIET) == before


def test_a_worse_quality_or_a_lower_bitrate_sends_fewer_bytes() -> None:
    nominal = sum(map(len, _stream_bytes(QUIET)))
    assert sum(map(len, _stream_bytes(replace(QUIET, video_crf=40)))) < 0.5 * nominal
    assert sum(map(len, _stream_bytes(replace(QUIET, video_crf=10)))) > 1.5 * nominal
    low = sum(map(len, _stream_bytes(replace(QUIET, video_bitrate_kbps=200))))
    assert low < 0.5 * nominal


@pytest.mark.parametrize(
    ("knobs", "field"),
    [
        ({"camera_focal_error": 0.5}, "camera_focal_error"),
        ({"camera_focal_error": -0.5}, "camera_focal_error"),
        ({"camera_focal_error": math.nan}, "camera_focal_error"),
        ({"camera_principal_point_offset_px": (0.0, 91.0)}, "camera_principal_point_offset_px"),
        ({"camera_misalignment_rad": (-0.3, 0.0)}, "camera_misalignment_rad"),
        ({"video_crf": 52}, "video_crf"),
        ({"video_crf": -1}, "video_crf"),
        ({"video_bitrate_kbps": -5}, "video_bitrate_kbps"),
        ({"video_bitrate_kbps": 500, "video_crf": 30}, "video_crf"),
    ],
)
def test_bad_values_are_refused_naming_the_field(knobs: dict[str, Any], field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}"):
        Scenario(**knobs)
