"""MarkerDetector's search near the last markers: the same corners as the whole frame, to
the bit, on the fake drone's H.264 video; the whole frame where the window cannot be
trusted (a jump, a new marker elsewhere, after reset)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ardrone_autoland.h264 import H264Decoder
from ardrone_autoland.protocol.pave import PaveFramer
from ardrone_autoland.sim.encoder import PaveVideoSource
from ardrone_autoland.sim.render import (
    DEFAULT_EFFECTS,
    MarkerSpec,
    Renderer,
    Scene,
    bottom_camera_rotation_world,
)
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.vision import MarkerDetector, MarkerObservation, load_camera
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.markers import CornerRefinement, LandingPad

CAM = CameraModel.ardrone2_bottom()


@pytest.fixture(scope="module")
def descent() -> list[np.ndarray]:
    """A landing's frames as the ground station gets them: rendered with the camera's
    effects, H.264 encoded and decoded; 1.5 m down to 0.4 m, drifting and turning."""
    renderer = Renderer(CAM, Scene())
    rng = np.random.default_rng(4)
    source, framer, decoder = PaveVideoSource(), PaveFramer(), H264Decoder()
    images: list[np.ndarray] = []
    n = 70
    for i in range(n):
        f = i / n
        c = np.array(
            [0.25 * (1 - f) * np.cos(3 * f), -0.15 * (1 - f) * np.sin(3 * f), 1.5 - 1.1 * f]
        )
        r = bottom_camera_rotation_world(0.3 + 0.4 * f, 0.03 * np.sin(9 * f), 0.03 * np.cos(7 * f))
        img = renderer.render(c, r, effects=DEFAULT_EFFECTS, velocity_m_s=(0.3, 0.1, -0.2), rng=rng)
        for frame in framer.feed(b"".join(source.encode(img))):
            images += decoder.decode(frame)
    return images


def _same(a: list[MarkerObservation], b: list[MarkerObservation], corners_px: float = 0.0) -> bool:
    """The same markers; corners and poses identical (or corners within ``corners_px``)."""
    if corners_px > 0.0:
        return len(a) == len(b) and all(
            p.marker_id == q.marker_id
            and float(np.max(np.abs(p.corners_px - q.corners_px))) <= corners_px
            for p, q in zip(a, b, strict=True)
        )
    return len(a) == len(b) and all(
        p.marker_id == q.marker_id
        and np.array_equal(p.corners_px, q.corners_px)
        and p.camera_position_m == q.camera_position_m
        and p.yaw_rad == q.yaw_rad
        for p, q in zip(a, b, strict=True)
    )


@pytest.mark.parametrize(
    ("marker_id", "refinement"), [(None, "edges"), (0, "edges"), (None, "subpix")]
)
def test_window_gives_the_corners_of_the_whole_frame(
    descent: list[np.ndarray], marker_id: int | None, refinement: CornerRefinement
) -> None:
    whole = MarkerDetector(
        CAM, marker_id=marker_id, corner_refinement=refinement, search_window=False
    )
    windowed = MarkerDetector(CAM, marker_id=marker_id, corner_refinement=refinement)
    for i, image in enumerate(descent):
        attitude = (0.01, -0.02) if i % 2 else None
        a = whole.detect(image, attitude_rad=attitude)
        b = windowed.detect(image, attitude_rad=attitude)
        # ArUco's own sub-pixel step works in float32 at the window's coordinates: the
        # corners agree to its rounding; the edge fit (the default) is the same to the bit.
        assert _same(a, b, 1e-4 if refinement == "subpix" else 0.0), i
    assert whole.window_frames == 0
    # Not vacuous: most frames went through the window (the last ones are too close: the
    # marker's window would be most of the image).
    assert windowed.window_frames > len(descent) // 2


def _view(scene: Scene, x_m: float) -> np.ndarray:
    renderer = Renderer(CAM, scene)
    return renderer.render((x_m, 0.0, 1.2), bottom_camera_rotation_world(0.0))


def test_a_marker_that_jumped_is_found_by_the_whole_frame() -> None:
    det = MarkerDetector(CAM)
    assert [o.marker_id for o in det.detect(_view(Scene(), 0.35))] == [0]
    # The camera moved 0.6 m at once: the marker is far outside the window.
    obs = det.detect(_view(Scene(), -0.25))
    assert [o.marker_id for o in obs] == [0]
    assert det.window_frames == 0


def test_a_new_marker_elsewhere_is_reported_within_the_refresh() -> None:
    one = Scene(markers=(MarkerSpec(marker_id=0, center_m=(0.0, 0.0)),))
    two = Scene(markers=(*one.markers, MarkerSpec(marker_id=5, center_m=(0.55, 0.15))))
    first, both = _view(one, 0.25), _view(two, 0.25)
    det = MarkerDetector(CAM, full_frame_every_frames=5)
    assert [o.marker_id for o in det.detect(first)] == [0]
    seen = [sorted(o.marker_id for o in det.detect(both)) for _ in range(5)]
    # The window around marker 0 does not see marker 5; the whole frame, at the latest
    # every full_frame_every_frames frames, does.
    assert seen[0] == [0]
    assert [0, 5] in seen
    assert det.window_frames >= 1
    # Without the window, at once; with a marker id, only that marker is ever reported.
    assert sorted(o.marker_id for o in MarkerDetector(CAM, search_window=False).detect(both)) == [
        0,
        5,
    ]
    with pytest.raises(ValueError, match="full_frame_every_frames"):
        MarkerDetector(CAM, full_frame_every_frames=0)


def test_reset_forgets_the_window(descent: list[np.ndarray]) -> None:
    det = MarkerDetector(CAM)
    det.detect(descent[0])
    det.detect(descent[1])
    assert det.window_frames == 1
    det.reset()
    det.detect(descent[2])
    assert det.window_frames == 1


def test_real_photos_give_the_same_markers_twice(fixtures_dir: Path) -> None:
    real = fixtures_dir / "real-aruco"
    cam = load_camera(real / "tutorial_camera_charuco.yml")
    for name in ("img_00.jpg", "img_01.jpg"):
        read = cv2.imread(str(real / name))
        assert read is not None
        img = np.asarray(read, np.uint8)
        whole = MarkerDetector(
            cam, marker_size_m=0.02, dictionary="DICT_6X6_250", search_window=False
        )
        windowed = MarkerDetector(cam, marker_size_m=0.02, dictionary="DICT_6X6_250")
        for _ in range(2):
            a, b = whole.detect(img), windowed.detect(img)
            assert len(a) == 17
            assert _same(a, b)


def test_window_with_a_landing_pad_gives_the_whole_frames_pose() -> None:
    scenario = Scenario(landing_pad=True)
    renderer = Renderer(CAM, scenario.scene())
    pad = LandingPad.default(main_id=scenario.scene().markers[0].marker_id)
    rng = np.random.default_rng(1)
    whole = MarkerDetector(CAM, marker_id=pad.main.marker_id, pad=pad, search_window=False)
    windowed = MarkerDetector(CAM, marker_id=pad.main.marker_id, pad=pad)
    n = 40
    for i in range(n):
        f = i / n
        c = np.array([0.15 * (1 - f), -0.1 * (1 - f), 1.2 - 0.9 * f])
        r = bottom_camera_rotation_world(0.3 + 0.4 * f, 0.02 * np.sin(9 * f), 0.0)
        image = renderer.render(c, r, effects=DEFAULT_EFFECTS, rng=rng)
        a = whole.detect(image, attitude_rad=(0.01, 0.0))
        b = windowed.detect(image, attitude_rad=(0.01, 0.0))
        assert _same(a, b), i
        assert [o.marker_ids for o in a] == [o.marker_ids for o in b]
    assert windowed.window_frames > n // 3
