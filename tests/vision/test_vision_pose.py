"""Marker pose: projection round trips, axis/yaw conventions, solvers, ambiguity, pad."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from ardrone_autoland.geometry import camera_rotation_world, camera_tilt_from_navdata
from ardrone_autoland.vision import CameraModel, LandingPad, MarkerDetector
from ardrone_autoland.vision.pose import (
    choose_pose,
    marker_object_points,
    project_points,
    solve_epnp,
    solve_ippe_square,
    solve_with_attitude,
)
from ardrone_autoland.vision.synthetic import RenderEffects, SyntheticCamera

CAM = CameraModel.ardrone2_bottom()
SIZE_M = 0.13


@pytest.fixture(scope="module")
def scene() -> SyntheticCamera:
    return SyntheticCamera(CAM, marker_id=7, marker_size_m=SIZE_M, seed=3)


def _err(obs_pos: tuple[float, float, float], truth: tuple[float, float, float]) -> float:
    return float(np.linalg.norm(np.subtract(obs_pos, truth)))


POSES = [
    # (x, y, z), yaw, roll, pitch
    ((0.0, 0.0, 0.3), 0.0, 0.0, 0.0),
    ((0.0, 0.0, 0.78), 0.5, 0.0, 0.0),
    ((0.0, 0.0, 1.6), -2.0, 0.0, 0.0),
    ((0.28, 0.0, 0.78), 0.0, 0.0, 0.0),
    ((-0.1, 0.15, 1.0), 2.5, 0.04, -0.03),
    ((0.05, -0.08, 0.5), -0.8, -0.05, 0.06),
]


@pytest.mark.parametrize(("pos", "yaw", "roll", "pitch"), POSES)
def test_projection_round_trip_clean(
    scene: SyntheticCamera,
    pos: tuple[float, float, float],
    yaw: float,
    roll: float,
    pitch: float,
) -> None:
    img = scene.render_at(pos, yaw, roll, pitch)
    det = MarkerDetector(CAM, marker_size_m=SIZE_M)
    # The corners land where cv2.projectPoints puts them.
    r = camera_rotation_world(yaw, roll, pitch)
    truth_px = project_points(marker_object_points(SIZE_M), CAM, r, np.array(pos))
    [(marker_id, corners)] = det.detect_corners(img)
    assert marker_id == 7
    assert np.max(np.linalg.norm(corners - truth_px, axis=1)) < 0.1
    [obs] = det.detect(img)
    assert obs.marker_id == 7
    assert _err(obs.camera_position_m, pos) < 0.005 * pos[2] / 0.78 + 0.002
    assert abs(math.degrees(obs.yaw_rad - yaw + math.pi) % 360 - 180) < 0.3
    assert obs.reliable and obs.reprojection_error_px < 0.2
    # With the attitude given, millimetres everywhere.
    [fixed] = det.detect(img, attitude_rad=(roll, pitch))
    assert fixed.attitude_fixed
    assert _err(fixed.camera_position_m, pos) < 0.002
    assert abs(math.degrees(fixed.yaw_rad - yaw + math.pi) % 360 - 180) < 0.2
    assert (fixed.roll_rad, fixed.pitch_rad) == (roll, pitch)


@pytest.mark.parametrize(("pos", "yaw", "roll", "pitch"), POSES[1:5])
def test_projection_round_trip_with_blur_noise_and_h264(
    pos: tuple[float, float, float], yaw: float, roll: float, pitch: float
) -> None:
    scene = SyntheticCamera(CAM, seed=5)
    img = scene.render_at(
        pos,
        yaw,
        roll,
        pitch,
        effects=RenderEffects(0.7, 2.0, h264=True),
        rng=np.random.default_rng(1),
    )
    det = MarkerDetector(CAM)
    [fixed] = det.detect(img, attitude_rad=(roll, pitch))
    assert _err(fixed.camera_position_m, pos) < 0.005
    assert abs(fixed.camera_position_m[2] - pos[2]) < 0.01
    assert abs(math.degrees(fixed.yaw_rad - yaw + math.pi) % 360 - 180) < 1.0
    [free] = det.detect(img)
    assert abs(free.camera_position_m[2] - pos[2]) < 0.02


def test_axis_convention_camera_to_the_markers_right(scene: SyntheticCamera) -> None:
    # Camera 10 cm along the marker's +x axis: the marker is seen left of the image centre.
    det = MarkerDetector(CAM)
    img = scene.render_at((0.10, 0.0, 0.78))
    [obs] = det.detect(img)
    assert obs.corners_px[:, 0].mean() < CAM.cx_px - 50
    assert obs.camera_position_m[0] == pytest.approx(0.10, abs=0.01)
    [obs] = det.detect(img, attitude_rad=(0.0, 0.0))
    assert obs.camera_position_m[0] == pytest.approx(0.10, abs=0.001)
    assert obs.camera_position_m[1] == pytest.approx(0.0, abs=0.001)
    # Along +y (towards the printed marker's top): the marker is seen below the centre.
    img = scene.render_at((0.0, 0.10, 0.78))
    [obs] = det.detect(img, attitude_rad=(0.0, 0.0))
    assert obs.corners_px[:, 1].mean() > CAM.cy_px + 50
    assert obs.camera_position_m[1] == pytest.approx(0.10, abs=0.001)
    assert obs.camera_position_m[2] == pytest.approx(0.78, abs=0.002)


def test_yaw_convention_from_an_independently_built_rotation(scene: SyntheticCamera) -> None:
    # Camera image x axis at +30 degrees (counter-clockwise) from the marker's x axis, image
    # y (down the image) perpendicular, optical axis straight down; built by hand.
    yaw = math.radians(30.0)
    x_cam = [math.cos(yaw), math.sin(yaw), 0.0]
    y_cam = [math.sin(yaw), -math.cos(yaw), 0.0]
    r = np.column_stack([x_cam, y_cam, [0.0, 0.0, -1.0]])
    img = scene.render(r, (0.0, 0.0, 0.78))
    [obs] = MarkerDetector(CAM).detect(img)
    assert math.degrees(obs.yaw_rad) == pytest.approx(30.0, abs=0.2)
    # The marker's x axis (corner 0 -> 1) then runs down-right in the image: clockwise.
    edge = obs.corners_px[1] - obs.corners_px[0]
    assert math.degrees(math.atan2(edge[1], edge[0])) == pytest.approx(30.0, abs=0.3)
    assert obs.roll_rad == pytest.approx(0.0, abs=0.005)
    assert obs.pitch_rad == pytest.approx(0.0, abs=0.005)


def test_pitch_convention_tilts_the_view_towards_the_image_top(scene: SyntheticCamera) -> None:
    # Positive pitch (navdata theta, nose up) points the bottom camera towards the nose,
    # the top of the image: a marker straight below then appears lower in the image.
    roll, pitch = camera_tilt_from_navdata(theta_rad=math.radians(6.0), phi_rad=0.0)
    r = camera_rotation_world(0.0, roll, pitch)
    axis = r[:, 2]
    assert axis[1] > 0  # towards world +y, which is the image top at yaw 0
    [obs] = MarkerDetector(CAM).detect(scene.render(r, (0.0, 0.0, 0.78)))
    assert obs.corners_px[:, 1].mean() > CAM.cy_px + 20
    # Without the IMU, tilt is the weakly observed part of the pose (about a degree).
    assert math.degrees(obs.pitch_rad) == pytest.approx(6.0, abs=1.5)
    assert math.degrees(obs.roll_rad) == pytest.approx(0.0, abs=1.5)
    assert obs.camera_position_m[1] == pytest.approx(0.0, abs=0.02)


def test_ippe_square_beats_epnp_on_the_same_images(scene: SyntheticCamera) -> None:
    det = MarkerDetector(CAM)
    obj = marker_object_points(SIZE_M)
    ippe_err, epnp_err = [], []
    for x, z in ((0.0, 0.4), (0.1, 0.78), (0.25, 0.78), (0.0, 1.2), (-0.2, 1.6)):
        img = scene.render_at((x, 0.02, z), 0.1)
        [(_, corners)] = det.detect_corners(img)
        ippe = choose_pose(solve_ippe_square(corners, CAM, SIZE_M))
        epnp = solve_epnp(obj, corners, CAM)
        assert ippe is not None
        ippe_err.append(float(np.linalg.norm(ippe.position_m - (x, 0.02, z))))
        epnp_err.append(
            math.inf if epnp is None else float(np.linalg.norm(epnp.position_m - (x, 0.02, z)))
        )
    assert max(ippe_err) < 0.01
    assert max(epnp_err) > 5 * max(ippe_err)
    assert sum(e < i for e, i in zip(epnp_err, ippe_err, strict=True)) <= 1


def test_epnp_method_is_available_in_the_detector(scene: SyntheticCamera) -> None:
    det = MarkerDetector(CAM, method="epnp", reject_reprojection_error_px=1e9)
    img = scene.render_at((0.05, 0.0, 0.9), 0.4)
    [obs] = det.detect(img)
    [(_, corners)] = det.detect_corners(img)
    direct = solve_epnp(marker_object_points(SIZE_M), corners, CAM)
    assert direct is not None
    np.testing.assert_allclose(obs.camera_position_m, direct.position_m)
    # By default a wild EPnP pose is rejected, never reported.
    strict = MarkerDetector(CAM, method="epnp")
    for o in strict.detect(img):
        assert o.reprojection_error_px <= strict.reject_reprojection_error_px


def test_ambiguity_is_resolved_by_the_attitude() -> None:
    # A small marker far away: both IPPE poses reproject alike; the attitude decides.
    pos = np.array([0.1, 0.05, 1.5])
    roll, pitch = math.radians(6.0), math.radians(-4.0)
    r = camera_rotation_world(0.4, roll, pitch)
    corners = project_points(marker_object_points(SIZE_M), CAM, r, pos)
    corners += np.random.default_rng(2).normal(0.0, 0.15, corners.shape)
    cands = solve_ippe_square(corners, CAM, SIZE_M)
    assert len(cands) == 2
    chosen = choose_pose(cands, attitude_rad=(roll, pitch))
    assert chosen is not None
    _, r_roll, r_pitch = chosen.angles_rad
    other = cands[1] if chosen is cands[0] else cands[0]
    _, o_roll, o_pitch = other.angles_rad
    d_chosen = math.hypot(r_roll - roll, r_pitch - pitch)
    d_other = math.hypot(o_roll - roll, o_pitch - pitch)
    assert d_chosen < d_other
    # And by the previous pose.
    prev = choose_pose(cands, previous_r_world_cam=r)
    assert prev is chosen


def test_attitude_solver_is_exact_on_exact_points() -> None:
    pos = np.array([-0.12, 0.2, 0.9])
    yaw, roll, pitch = 2.8, -0.07, 0.05
    r = camera_rotation_world(yaw, roll, pitch)
    obj = marker_object_points(SIZE_M)
    px = project_points(obj, CAM, r, pos)
    pose = solve_with_attitude(obj, px, CAM, roll, pitch)
    assert pose is not None
    np.testing.assert_allclose(pose.position_m, pos, atol=1e-9)
    assert pose.angles_rad[0] == pytest.approx(yaw, abs=1e-9)
    assert pose.reprojection_error_px < 1e-6


def test_attitude_solver_with_distortion() -> None:
    cam = CameraModel(640, 360, 560.0, 560.0, 320.0, 180.0, (-0.3, 0.1, 0.001, -0.001, 0.0))
    pos = np.array([0.05, -0.02, 0.7])
    r = camera_rotation_world(-1.0, 0.03, 0.02)
    obj = marker_object_points(SIZE_M)
    px = project_points(obj, cam, r, pos)
    pose = solve_with_attitude(obj, px, cam, 0.03, 0.02)
    assert pose is not None
    np.testing.assert_allclose(pose.position_m, pos, atol=1e-7)


def test_bgr_and_gray_give_the_same_pose(scene: SyntheticCamera) -> None:
    img = scene.render_at((0.03, 0.02, 0.9), 1.0)
    det = MarkerDetector(CAM)
    [a] = det.detect(img)
    det.reset()
    [b] = det.detect(np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), np.uint8))
    np.testing.assert_allclose(a.camera_position_m, b.camera_position_m, atol=1e-9)


def test_other_resolution_uses_the_scaled_camera() -> None:
    big = SyntheticCamera(CAM.scaled(1280, 720), seed=1)
    img = big.render_at((0.05, 0.0, 0.78), 0.2)
    [obs] = MarkerDetector(CAM).detect(img, attitude_rad=(0.0, 0.0))
    assert _err(obs.camera_position_m, (0.05, 0.0, 0.78)) < 0.002


@pytest.mark.parametrize("dictionary", ["4X4_50", "DICT_6X6_250", "7X7_100", "APRILTAG_36h11"])
def test_any_predefined_dictionary(dictionary: str) -> None:
    scene = SyntheticCamera(CAM, marker_id=3, dictionary=dictionary)
    det = MarkerDetector(CAM, dictionary=dictionary)
    [obs] = det.detect(scene.render_at((0.0, 0.05, 0.7), 0.7), attitude_rad=(0.0, 0.0))
    assert obs.marker_id == 3
    assert _err(obs.camera_position_m, (0.0, 0.05, 0.7)) < 0.003


def test_unknown_dictionary_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown ArUco dictionary"):
        MarkerDetector(CAM, dictionary="5X5_7")


def test_marker_id_filter(scene: SyntheticCamera) -> None:
    img = scene.render_at((0.0, 0.0, 0.78))
    assert MarkerDetector(CAM, marker_id=8).detect(img) == []
    assert len(MarkerDetector(CAM, marker_id=7).detect(img)) == 1


# ------------------------------------------------------------------------------ pad


@pytest.fixture(scope="module")
def pad_scene() -> tuple[LandingPad, SyntheticCamera]:
    pad = LandingPad.default()
    return pad, SyntheticCamera(CAM, pad=pad, seed=4)


def test_pad_reports_one_pose_from_all_markers(
    pad_scene: tuple[LandingPad, SyntheticCamera],
) -> None:
    pad, scene = pad_scene
    pos = (0.01, -0.01, 0.42)
    img = scene.render_at(pos, 0.15)
    det = MarkerDetector(CAM, pad=pad)
    [obs] = det.detect(img)
    assert obs.marker_id == 7
    assert 7 in obs.marker_ids and len(obs.marker_ids) >= 12
    assert set(obs.marker_ids) <= set(pad.ids)
    assert _err(obs.camera_position_m, pos) < 0.003
    [fixed] = det.detect(img, attitude_rad=(0.0, 0.0))
    assert _err(fixed.camera_position_m, pos) < 0.001
    # The reported corners are the main marker's, projected from the pad pose.
    truth = project_points(
        marker_object_points(SIZE_M), CAM, camera_rotation_world(0.15), np.array(pos)
    )
    assert np.max(np.abs(fixed.corners_px - truth)) < 0.3


def test_pad_pose_when_the_main_marker_no_longer_fits(
    pad_scene: tuple[LandingPad, SyntheticCamera],
) -> None:
    pad, scene = pad_scene
    single = MarkerDetector(CAM, marker_id=7)
    det = MarkerDetector(CAM, pad=pad)
    for pos, yaw in (((0.0, 0.0, 0.2), 0.0), ((0.01, 0.02, 0.22), 0.3), ((0.0, 0.0, 0.23), 1.2)):
        img = scene.render_at(pos, yaw)
        assert single.detect(img) == []  # the 13 cm marker is cut by the image border
        [obs] = det.detect(img, attitude_rad=(0.0, 0.0))
        assert 7 not in obs.marker_ids and len(obs.marker_ids) >= 1
        assert _err(obs.camera_position_m, pos) < 0.003
        assert abs(math.degrees(obs.yaw_rad - yaw)) < 1.0


def test_macroblock_padded_frame_uses_the_pictures_intrinsics(scene: SyntheticCamera) -> None:
    # The 2.0 encodes the 640x360 picture as 640x368; a decoder that ignores the SPS
    # cropping gives 8 extra rows below it. Same pose as the cropped frame, not an error.
    pos = (0.04, -0.03, 0.7)
    img = scene.render_at(pos, 0.6)
    padded = np.concatenate([img, np.repeat(img[-1:], 8, axis=0)], axis=0)
    assert padded.shape[:2] == (368, 640)
    det = MarkerDetector(CAM)
    [ref] = det.detect(img, attitude_rad=(0.0, 0.0))
    [obs] = det.detect(padded, attitude_rad=(0.0, 0.0))
    np.testing.assert_allclose(obs.camera_position_m, ref.camera_position_m, atol=1e-6)
    assert _err(obs.camera_position_m, pos) < 0.002
    # Any other odd size is still refused rather than silently mis-scaled.
    with pytest.raises(ValueError, match="aspect ratio"):
        det.detect(np.zeros((400, 640, 3), np.uint8))


def test_nested_marker_sits_in_the_main_markers_white_cells() -> None:
    from ardrone_autoland.vision.markers import marker_bits, nested_marker

    pad = LandingPad.default(nested=True)
    assert len(pad.markers) == 18 and pad.markers[-1].marker_id == 116
    inner = pad.markers[-1]
    # Marker 7's only 2x2 white square is rows 4-5, columns 3-4 of its 7x7 cells.
    bits = marker_bits("ARUCO_ORIGINAL", 7)
    assert bits[4:6, 3:5].all()
    cell = SIZE_M / 7
    assert inner.center_xy_m == pytest.approx((-SIZE_M / 2 + 4 * cell, SIZE_M / 2 - 5 * cell))
    assert inner.size_m == pytest.approx(0.6 * cell)
    # Its white margin stays inside the white square.
    half_white = cell  # the 2x2 square's half side
    assert inner.size_m / 2 * (9 / 7) < half_white
    # A marker whose code has no 2x2 white square cannot take one.
    solid = next(
        i
        for i in range(1024)
        if not any(
            marker_bits("ARUCO_ORIGINAL", i)[r : r + 2, c : c + 2].all()
            for r in range(1, 5)
            for c in range(1, 5)
        )
    )
    assert nested_marker(pad.main.__class__(solid, SIZE_M, (0.0, 0.0)), 200) is None
    with pytest.raises(ValueError, match="no 2x2 square"):
        LandingPad.default(main_id=solid, nested=True)


def test_nested_pad_gives_a_pose_at_20_cm_at_45_degrees() -> None:
    ring = LandingPad.default()
    nested = LandingPad.default(nested=True)
    for yaw in (math.radians(45.0), math.radians(135.0)):
        pos = (0.005, -0.005, 0.2)
        img_ring = SyntheticCamera(CAM, pad=ring, seed=4).render_at(pos, yaw)
        # Nothing of the ring fits the 18.6 x 10.5 cm view at 45 degrees.
        assert MarkerDetector(CAM, pad=ring).detect(img_ring, attitude_rad=(0.0, 0.0)) == []
        img = SyntheticCamera(CAM, pad=nested, seed=4).render_at(pos, yaw)
        [obs] = MarkerDetector(CAM, pad=nested).detect(img, attitude_rad=(0.0, 0.0))
        assert 116 in obs.marker_ids
        assert _err(obs.camera_position_m, pos) < 0.002
        assert abs(math.degrees(obs.yaw_rad - yaw)) < 1.0
    # Higher up, the main marker still decodes with the nested one inside it.
    scene = SyntheticCamera(CAM, pad=nested, seed=4)
    for z, yaw in ((0.7, 0.0), (1.0, 0.5), (1.5, -2.0)):
        ids = {
            i
            for i, _ in MarkerDetector(CAM, pad=nested).detect_corners(
                scene.render_at((0.02, 0.0, z), yaw)
            )
        }
        assert 7 in ids
