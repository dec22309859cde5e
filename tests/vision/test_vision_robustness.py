"""No marker, cut markers, blur, bad light, bad geometry: rejected or flagged, never wild."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ardrone_autoland.vision import CameraModel, MarkerDetector
from ardrone_autoland.vision.synthetic import RenderEffects, SyntheticCamera

CAM = CameraModel.ardrone2_bottom()


@pytest.fixture(scope="module")
def scene() -> SyntheticCamera:
    return SyntheticCamera(CAM, seed=11)


def _err(obs_pos: tuple[float, float, float], truth: tuple[float, float, float]) -> float:
    return float(np.linalg.norm(np.subtract(obs_pos, truth)))


def test_images_without_a_marker(scene: SyntheticCamera) -> None:
    det = MarkerDetector(CAM)
    rng = np.random.default_rng(0)
    images = [
        np.zeros((360, 640, 3), np.uint8),
        np.full((360, 640), 255, np.uint8),
        rng.integers(0, 256, (360, 640, 3), dtype=np.uint8),
    ]
    for seed, z in ((1, 0.4), (2, 1.0), (3, 1.6)):
        floor = SyntheticCamera(CAM, seed=seed)
        images.append(
            floor.render_at(
                (0.0, 0.0, z),
                with_marker=False,
                effects=RenderEffects(0.7, 3.0, h264=True),
                rng=rng,
            )
        )
    for img in images:
        assert det.detect(img) == []
        assert det.detect(img, attitude_rad=(0.0, 0.0)) == []


def test_marker_sliding_out_of_view_never_gives_a_wild_pose(scene: SyntheticCamera) -> None:
    det = MarkerDetector(CAM)
    seen = 0
    for x in np.linspace(0.25, 0.40, 16):
        pos = (float(x), 0.0, 0.78)
        img = scene.render_at(pos)
        for obs in det.detect(img) + det.detect(img, attitude_rad=(0.0, 0.0)):
            seen += 1
            assert _err(obs.camera_position_m, pos) < 0.02
            assert obs.corners_px[:, 0].min() >= 0.0
    assert seen > 0  # the first positions are fully in view
    # Once half the marker is beyond the border nothing is reported.
    assert det.detect(scene.render_at((0.42, 0.0, 0.78))) == []


def test_marker_touching_the_border_has_lower_quality(scene: SyntheticCamera) -> None:
    det = MarkerDetector(CAM)
    [centre] = det.detect(scene.render_at((0.0, 0.0, 0.78)), attitude_rad=(0.0, 0.0))
    near = [
        o
        for x in np.linspace(0.28, 0.33, 11)
        for o in det.detect(scene.render_at((float(x), 0.0, 0.78)), attitude_rad=(0.0, 0.0))
    ]
    assert near, "expected a detection near the border"
    assert min(o.quality for o in near) < centre.quality


@pytest.mark.parametrize("sigma", [1.5, 3.0, 5.0])
def test_blurred_images(scene: SyntheticCamera, sigma: float) -> None:
    det = MarkerDetector(CAM)
    pos = (0.05, -0.02, 0.9)
    img = scene.render_at(pos, 0.4, effects=RenderEffects(sigma, 2.0), rng=np.random.default_rng(1))
    for obs in det.detect(img, attitude_rad=(0.0, 0.0)):
        assert _err(obs.camera_position_m, pos) < 0.01


@pytest.mark.parametrize("gain", [0.15, 0.4])
def test_dim_images(scene: SyntheticCamera, gain: float) -> None:
    det = MarkerDetector(CAM)
    pos = (0.0, 0.05, 0.78)
    img = scene.render_at(pos, -0.3)
    dim = np.clip(
        img.astype(np.float32) * gain + np.random.default_rng(2).normal(0, 2, img.shape), 0, 255
    ).astype(np.uint8)
    found = det.detect(dim, attitude_rad=(0.0, 0.0))
    for obs in found:
        assert _err(obs.camera_position_m, pos) < 0.01
    if gain >= 0.4:
        assert found, "a 40 % exposure with noise should still be detected"


@pytest.mark.parametrize("shear", [0.04, 0.06, 0.3])
def test_non_projective_image_is_flagged_or_dropped(scene: SyntheticCamera, shear: float) -> None:
    # Shear the image about the marker: no pose of a square explains the corners any
    # more, so the observation is flagged (moderate shear) or dropped, never "reliable".
    pos = (0.0, 0.0, 0.5)
    img = scene.render_at(pos, 0.3)
    det = MarkerDetector(CAM)
    [clean] = det.detect(img)
    assert clean.reliable
    _cx, cy = clean.corners_px.mean(axis=0)
    m = np.array([[1.0, shear, -shear * cy], [0.0, 1.0, 0.0]], dtype=np.float32)
    warped = np.asarray(cv2.warpAffine(img, m, (640, 360), flags=cv2.INTER_LINEAR), np.uint8)
    found = det.detect(warped) + det.detect(warped, attitude_rad=(0.0, 0.0))
    for obs in found:
        assert not obs.reliable
        assert obs.reprojection_error_px > det.max_reprojection_error_px
        assert obs.quality < clean.quality
    if shear >= 0.3:
        assert found == []
    else:
        assert found, "a moderate shear is still reported, flagged"


def test_large_reprojection_error_is_flagged() -> None:
    det = MarkerDetector(CAM, max_reprojection_error_px=1.0, reject_reprojection_error_px=50.0)
    from ardrone_autoland.vision.pose import CameraPose

    corners = np.array([[300.0, 150.0], [360.0, 150.0], [366.0, 222.0], [300.0, 210.0]])
    pose = CameraPose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1.0]), 4.0)
    obs = det._observation(7, corners, pose, CAM, (360, 640), None, (7,))
    assert obs is not None and not obs.reliable and obs.quality < 0.1
    pose_bad = CameraPose(pose.r_world_cam, pose.position_m, 80.0)
    assert det._observation(7, corners, pose_bad, CAM, (360, 640), None, (7,)) is None


class _FakeAruco:
    """Stands in for cv2.aruco.ArucoDetector and returns what a given OpenCV returns."""

    def __init__(self, result: tuple[object, object, object]) -> None:
        self.result = result
        self.calls = 0

    def detectMarkers(self, gray: np.ndarray) -> tuple[object, object, object]:
        assert gray.ndim == 2 and gray.dtype == np.uint8
        self.calls += 1
        return self.result


@pytest.mark.parametrize(
    "nothing",
    [
        ((), None, ()),  # OpenCV 4.x
        ((), np.zeros((0,), np.int32), ()),  # OpenCV 5.x
        ((), np.zeros((0, 1), np.int32), ()),
    ],
    ids=["none", "empty-5x", "empty-2d"],
)
def test_no_marker_in_either_opencv_convention(
    scene: SyntheticCamera, nothing: tuple[object, object, object]
) -> None:
    # Every detect path (single marker, pad, attitude given, EPnP) on "nothing found".
    from ardrone_autoland.vision import LandingPad

    img = scene.render_at((0.0, 0.0, 0.78))
    for det in (
        MarkerDetector(CAM),
        MarkerDetector(CAM, pad=LandingPad.default()),
        MarkerDetector(CAM, method="epnp"),
    ):
        fake = _FakeAruco(nothing)
        # Both passes (the fast one-window pass, then the full one) see "nothing".
        det._aruco = fake  # type: ignore[assignment]
        det._aruco_fast = fake  # type: ignore[assignment]
        assert det.detect_corners(img) == []
        assert det.detect(img) == []
        assert det.detect(img, attitude_rad=(0.0, 0.0)) == []
        assert fake.calls == 6 if det.fast_threshold_window_px else 3


def test_the_real_detector_returns_what_the_wrapper_expects(scene: SyntheticCamera) -> None:
    # The installed OpenCV, on an empty image and on a marker: ids None/empty vs (N, 1).
    from ardrone_autoland.vision.imageops import detected_ids

    det = MarkerDetector(CAM)
    _c, ids, _r = det._aruco.detectMarkers(np.full((360, 640), 128, np.uint8))
    assert detected_ids(ids).size == 0
    gray = cv2.cvtColor(scene.render_at((0.0, 0.0, 0.78)), cv2.COLOR_BGR2GRAY)
    corners, ids, _r = det._aruco.detectMarkers(gray)
    assert detected_ids(ids).tolist() == [7] and len(corners) == 1


def test_bgra_and_single_channel_input(scene: SyntheticCamera) -> None:
    img = scene.render_at((0.02, 0.01, 0.8), 0.3)
    det = MarkerDetector(CAM)
    [ref] = det.detect(img, attitude_rad=(0.0, 0.0))
    bgra = cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
    one = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)[:, :, None]
    for variant in (bgra, one):
        [obs] = det.detect(np.asarray(variant, np.uint8), attitude_rad=(0.0, 0.0))
        assert _err(obs.camera_position_m, ref.camera_position_m) < 1e-3
    with pytest.raises(ValueError, match="gray, BGR or BGRA"):
        det.detect(np.zeros((360, 640, 2), np.uint8))
