"""Landing pad: no pose from lone small markers too small in pixels to be good to ~1 cm.

Rendered with the fake drone's renderer (its default noise and motion blur) through
``sim.Scenario``: ``marker_occlusion=1.0`` lays a sheet over the main marker, so at 1 m
only one 2 cm ring marker (~14 px) is left in view.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ardrone_autoland.geometry import camera_rotation_world
from ardrone_autoland.sim.render import MarkerSpec, Renderer, Scene
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.vision import CameraModel, LandingPad, MarkerDetector
from ardrone_autoland.vision.imageops import polygon_size_px
from ardrone_autoland.vision.pose import (
    marker_object_points,
    position_sigma_m,
    project_points,
    solve_with_attitude,
)

CAM = CameraModel.ardrone2_bottom()


def _err(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return float(np.linalg.norm(np.subtract(a, b)))


@pytest.fixture(scope="module")
def occluded() -> tuple[LandingPad, Renderer, Scenario]:
    scenario = Scenario(marker_id=7, landing_pad=True, marker_occlusion=1.0)
    pad = scenario.pad()
    assert pad is not None
    return pad, Renderer(CAM, scenario.scene()), scenario


@pytest.fixture(scope="module")
def open_pad() -> tuple[LandingPad, Renderer, Scenario]:
    scenario = Scenario(marker_id=7, landing_pad=True)
    pad = scenario.pad()
    assert pad is not None
    return pad, Renderer(CAM, scenario.scene()), scenario


def _render(
    setup: tuple[LandingPad, Renderer, Scenario],
    pos: tuple[float, float, float],
    yaw: float,
    seed: int = 0,
) -> np.ndarray:
    _, renderer, scenario = setup
    return renderer.render(
        pos,
        camera_rotation_world(yaw),
        effects=scenario.effects,
        rng=np.random.default_rng(seed),
    )


@pytest.fixture(scope="module")
def lone_small() -> tuple[LandingPad, Renderer, Scenario]:
    # One ring marker on its own sheet: the rest of the pad hidden or out of view.
    pad = LandingPad.default(main_id=7)
    pm = pad.marker(107)
    assert pm is not None
    spec = MarkerSpec(107, pm.size_m, center_m=pm.center_xy_m, white_border_m=0.01)
    scenario = Scenario(marker_id=7, landing_pad=True)
    return pad, Renderer(CAM, Scene(markers=(spec,))), scenario


VIEWS_1M = [((0.1, 0.05, 1.0), 0.0), ((0.05, 0.05, 1.0), 1.0), ((0.1, -0.05, 1.1), 2.0)]


@pytest.mark.parametrize(("pos", "yaw"), VIEWS_1M)
def test_one_small_marker_at_1_m_gives_no_pad_pose(
    lone_small: tuple[LandingPad, Renderer, Scenario],
    pos: tuple[float, float, float],
    yaw: float,
) -> None:
    pad = lone_small[0]
    img = _render(lone_small, pos, yaw)
    det = MarkerDetector(CAM, pad=pad)
    found = det.detect_corners(img)
    # The situation of the bug: no main marker, one 2 cm ring marker of ~14 px.
    assert [i for i, _ in found] == [107]
    assert polygon_size_px(found[0][1]) < 15.0
    assert det.detect(img, attitude_rad=(0.0, 0.0)) == []
    assert det.detect(img) == []
    # Without the gate the same corners give a pose with a large error bound, and the
    # bound is honest: the pose is off by more than half a centimetre (with the attitude,
    # the height) or by several (without it).
    ungated = MarkerDetector(CAM, pad=pad, pad_accuracy_m=math.inf)
    for attitude, worse_than_m in (((0.0, 0.0), 0.005), (None, 0.03)):
        [obs] = ungated.detect(img, attitude_rad=attitude)
        assert obs.marker_ids == (107,)
        assert obs.position_error_m > 0.02
        assert _err(obs.camera_position_m, pos) > worse_than_m
        assert _err(obs.camera_position_m, pos) < 1.5 * obs.position_error_m
        ungated.reset()


@pytest.mark.parametrize(("pos", "yaw"), [((0.0, 0.05, 1.0), 0.0), ((0.05, 0.05, 0.9), 1.0)])
def test_several_small_markers_at_1_m_give_the_pose_with_the_attitude(
    occluded: tuple[LandingPad, Renderer, Scenario],
    pos: tuple[float, float, float],
    yaw: float,
) -> None:
    # The main marker hidden, the ring's 14 px markers together: their spread fixes the
    # scale that each one alone gets wrong by centimetres.
    pad = occluded[0]
    img = _render(occluded, pos, yaw)
    det = MarkerDetector(CAM, pad=pad)
    [obs] = det.detect(img, attitude_rad=(0.0, 0.0))
    assert pad.main.marker_id not in obs.marker_ids and len(obs.marker_ids) >= 3
    assert obs.position_error_m < 0.01
    assert _err(obs.camera_position_m, pos) < 0.003
    # Without the attitude their tilt is still too loose at that size: no pose.
    assert det.detect(img) == []


def test_a_small_marker_big_enough_in_pixels_still_gives_a_pose(
    lone_small: tuple[LandingPad, Renderer, Scenario],
) -> None:
    # At 0.6 m a 2 cm marker is 23 px: with the attitude its bound is under 1 cm and so
    # is its error. The rule is about pixels, not about "small markers never alone".
    pad = lone_small[0]
    pos = (0.1, 0.05, 0.6)
    img = _render(lone_small, pos, 0.0)
    [obs] = MarkerDetector(CAM, pad=pad).detect(img, attitude_rad=(0.0, 0.0))
    assert pad.main.marker_id not in obs.marker_ids and len(obs.marker_ids) == 1
    assert obs.position_error_m < 0.01
    assert _err(obs.camera_position_m, pos) < 0.005
    # Without the attitude the tilt of one 23 px square is too loose: no pose.
    assert MarkerDetector(CAM, pad=pad).detect(img) == []


@pytest.mark.parametrize(
    ("pos", "yaw"),
    [((0.0, 0.005, 0.22), 0.0), ((0.01, 0.005, 0.22), 1.0), ((0.004, -0.003, 0.2), 0.3)],
)
def test_small_markers_give_the_pose_at_low_height(
    open_pad: tuple[LandingPad, Renderer, Scenario],
    pos: tuple[float, float, float],
    yaw: float,
) -> None:
    pad = open_pad[0]
    img = _render(open_pad, pos, yaw)
    for attitude in ((0.0, 0.0), None):
        det = MarkerDetector(CAM, pad=pad)
        [obs] = det.detect(img, attitude_rad=attitude)
        assert pad.main.marker_id not in obs.marker_ids
        assert obs.size_px > 30.0
        assert obs.position_error_m < 0.01
        assert _err(obs.camera_position_m, pos) < 0.005


def test_main_marker_pad_pose_is_not_gated(
    open_pad: tuple[LandingPad, Renderer, Scenario],
) -> None:
    pad = open_pad[0]
    pos = (0.02, 0.0, 1.0)
    [obs] = MarkerDetector(CAM, pad=pad).detect(_render(open_pad, pos, 0.4))
    assert pad.main.marker_id in obs.marker_ids
    assert _err(obs.camera_position_m, pos) < 0.01


@pytest.mark.parametrize(("z_m", "size_m"), [(1.0, 0.02), (0.6, 0.02), (0.78, 0.13)])
def test_position_sigma_matches_monte_carlo(z_m: float, size_m: float) -> None:
    # The predicted spread against the spread of solve_with_attitude over noisy corners.
    rng = np.random.default_rng(5)
    obj = marker_object_points(size_m, (0.05, 0.0))
    truth = np.array([0.02, -0.01, z_m])
    r = camera_rotation_world(0.3)
    clean = project_points(obj, CAM, r, truth)
    noise_px = 0.3
    errs = []
    for _ in range(300):
        pose = solve_with_attitude(obj, clean + rng.normal(0.0, noise_px, clean.shape), CAM, 0, 0)
        assert pose is not None
        errs.append(pose.position_m - truth)
    empirical = float(np.sqrt(np.mean(np.sum(np.square(errs), axis=1))))
    predicted = position_sigma_m(obj, CAM, r, truth, noise_px, attitude_fixed=True)
    assert predicted == pytest.approx(empirical, rel=0.2)
    # Height error grows with the square of the distance for a fixed marker.
    farther = position_sigma_m(
        obj, CAM, r, truth * np.array([1, 1, 2]), noise_px, attitude_fixed=True
    )
    assert farther == pytest.approx(4 * predicted, rel=0.15)
    # Freeing the tilt only loosens the position.
    assert position_sigma_m(obj, CAM, r, truth, noise_px, attitude_fixed=False) > predicted
