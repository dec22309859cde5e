"""Real photographs: OpenCV's ChArUco tutorial photos (``real-aruco/img_00.jpg``,
``img_01.jpg``) of a printed board, 17 markers of 20 mm each (19-32 px), tilted 21-25 deg.

Ground truth is the board pose from its chessboard corners (``vision.boardcheck``). Before
the planar ambiguity was reported, 2 of these 34 markers came out flipped (normals 34-37
degrees off) and the median marker-centre error was 4.8 mm; these tests hold the detector
to: no flip with a prior, the right pose or a reported ambiguity without one, and a
median no worse.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import cast

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from ardrone_autoland.geometry import camera_rotation_world
from ardrone_autoland.vision import MarkerDetector, load_camera
from ardrone_autoland.vision.boardcheck import (
    BoardPose,
    MarkerCheck,
    charuco_board_pose,
    check_markers,
    marker_attitude_rad,
    marker_pose_from_board,
)
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.pose import CameraPose, resolve_pose

PHOTOS = ("img_00.jpg", "img_01.jpg")
SIZE_M = 0.02
MEDIAN_BEFORE_M = 0.0048  # marker-centre error before this change, same photos
Setup = tuple[CameraModel, cv2.aruco.CharucoBoard, list[tuple[NDArray[np.uint8], BoardPose]]]


@pytest.fixture(scope="module")
def setup(fixtures_dir: Path) -> Setup:
    real = fixtures_dir / "real-aruco"
    cam = load_camera(real / "tutorial_camera_charuco.yml")
    board = cv2.aruco.CharucoBoard(
        (5, 7), 0.04, SIZE_M, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    )
    shots = []
    for name in PHOTOS:
        img = cv2.imread(str(real / name))
        assert img is not None
        gray = cast(NDArray[np.uint8], cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
        pose = charuco_board_pose(gray, cam, board)
        assert pose is not None and pose.reprojection_error_px < 0.3 and pose.corners == 24
        shots.append((np.asarray(img, np.uint8), pose))
    return cam, board, shots


def _detector(cam: CameraModel) -> MarkerDetector:
    return MarkerDetector(cam, marker_size_m=SIZE_M, dictionary="DICT_6X6_250")


def _board_tilt_rad(board: cv2.aruco.CharucoBoard, pose: BoardPose) -> tuple[float, float]:
    # All markers share the board's orientation: any one gives the camera's tilt over it.
    r, _ = marker_pose_from_board(board, pose, 0, SIZE_M)
    return marker_attitude_rad(r)


def test_without_a_prior_every_marker_is_right_or_reported(setup: Setup) -> None:
    cam, board, shots = setup
    checks: list[MarkerCheck] = []
    for img, pose in shots:
        det = _detector(cam)
        obs = det.detect(img)
        assert sorted(o.marker_id for o in obs) == list(range(17))
        checks += check_markers(obs, board, pose, SIZE_M)
        for o in obs:
            if o.ambiguous:
                # Never at full weight.
                assert not o.reliable
                assert o.position_error_m >= o.ambiguity_m > 0.0
                assert o.alternative_position_m is not None
                assert math.isfinite(o.alternative_reprojection_error_px)
            else:
                assert o.ambiguity_m == 0.0
    wrong = [c.marker_id for c in checks if not c.right_or_reported]
    assert wrong == []
    # Not vacuous: flips happen on these photos and are reported with the right one beside.
    assert any(c.ambiguous for c in checks)
    assert all(c.alternative_normal_error_deg < 15.0 for c in checks if c.flipped)
    resolved = [c for c in checks if not c.ambiguous]
    assert all(not c.flipped for c in resolved)
    assert float(np.median([c.centre_error_m for c in checks])) <= MEDIAN_BEFORE_M


def test_with_the_attitude_no_pose_is_flipped(setup: Setup) -> None:
    cam, board, shots = setup
    checks = []
    for img, pose in shots:
        obs = _detector(cam).detect(img, attitude_rad=_board_tilt_rad(board, pose))
        assert len(obs) == 17
        assert not any(o.ambiguous for o in obs)
        checks += check_markers(obs, board, pose, SIZE_M)
    assert max(c.normal_error_deg for c in checks) < 5.0
    assert float(np.median([c.centre_error_m for c in checks])) <= MEDIAN_BEFORE_M


def test_the_previous_pose_resolves_every_marker(setup: Setup) -> None:
    cam, board, shots = setup
    for img, pose in shots:
        det = _detector(cam)
        roll, pitch = _board_tilt_rad(board, pose)
        # One frame with an attitude 3 degrees off (IMU error and a frame's motion) ...
        det.detect(img, attitude_rad=(roll + math.radians(2.0), pitch - math.radians(2.2)))
        # ... then the next frame without: each marker's pose of the frame before decides.
        obs = det.detect(img)
        checks = check_markers(obs, board, pose, SIZE_M)
        assert len(checks) == 17
        assert not any(c.ambiguous for c in checks)
        assert max(c.normal_error_deg for c in checks) < 5.0
        # A prior too old is not used: the ambiguities come back.
        blank = np.full(img.shape[:2], 255, np.uint8)
        for _ in range(det.prior_max_age_frames + 1):
            assert det.detect(blank) == []
        assert any(o.ambiguous for o in det.detect(img))


def test_edge_refinement_falls_back_to_cornersubpix_rarely(setup: Setup) -> None:
    cam, _board, shots = setup
    det = _detector(cam)
    for img, _pose in shots:
        det.detect_corners(img)
    counts = dict(det.refinement_counts)
    assert sum(counts.values()) == 34
    # At ~2.5 px per cell the black border is hardly wider than the blur: the profile
    # reaches the white code cells behind it (docs/vision.md). 2 of 34 today.
    assert counts.pop("edges") >= 31
    assert set(counts) <= {"too_few_edge_points", "moved_too_far"}


def _pose(tilt_deg: float, err_px: float) -> CameraPose:
    r = camera_rotation_world(0.0, math.radians(tilt_deg), 0.0)
    return CameraPose(r, np.array([0.0, 0.0, 1.0]), err_px)


def test_resolve_pose_order_of_trust() -> None:
    level, tilted = _pose(1.0, 0.10), _pose(30.0, 0.12)
    # No prior, errors alike: ambiguous, the more level one first.
    choice = resolve_pose([level, tilted])
    assert choice is not None and choice.ambiguous and choice.pose is level
    assert choice.alternative is tilted
    # A clear reprojection winner.
    choice = resolve_pose([level, _pose(30.0, 0.5)])
    assert choice is not None and choice.resolved_by == "reprojection"
    # The previous pose beats a reprojection ratio that is not clear, either way round.
    choice = resolve_pose([level, tilted], previous_r_world_cam=tilted.r_world_cam)
    assert choice is not None and choice.resolved_by == "previous" and choice.pose is tilted
    # A previous pose near neither is no evidence.
    far = camera_rotation_world(0.0, math.radians(-40.0), 0.0)
    choice = resolve_pose([level, tilted], previous_r_world_cam=far)
    assert choice is not None and choice.ambiguous
    # The attitude beats everything.
    choice = resolve_pose([level, _pose(30.0, 0.5)], attitude_rad=(math.radians(29.0), 0.0))
    assert choice is not None and choice.resolved_by == "attitude"
    assert choice.pose.reprojection_error_px == 0.5
    # Two refinements that met: one pose, nothing ambiguous.
    choice = resolve_pose([level, _pose(1.2, 0.1)])
    assert choice is not None and choice.resolved_by == "same" and choice.alternative is None


def test_an_ambiguous_observation_survives_the_flight_log(setup: Setup) -> None:
    import json

    from ardrone_autoland.recorder import from_jsonable, to_jsonable
    from ardrone_autoland.vision import MarkerObservation

    cam, _board, shots = setup
    obs = [o for o in _detector(cam).detect(shots[1][0]) if o.ambiguous]
    assert obs
    back = from_jsonable(MarkerObservation, json.loads(json.dumps(to_jsonable(obs[0]))))
    assert back.ambiguous and back.alternative_position_m == obs[0].alternative_position_m
    assert back.ambiguity_m == pytest.approx(obs[0].ambiguity_m)
    assert back.alternative_r_world_cam is not None
    expected = cast(NDArray[np.float64], obs[0].alternative_r_world_cam)
    np.testing.assert_allclose(back.alternative_r_world_cam, expected)
