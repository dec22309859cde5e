"""The detector on the fake drone's renderer (sim/render.py): the paper's lateral bench."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ardrone_autoland.geometry import camera_rotation_world
from ardrone_autoland.sim.render import MarkerSpec, RenderEffects, Renderer, Scene
from ardrone_autoland.vision import CameraModel, MarkerDetector

CAM = CameraModel.ardrone2_bottom()


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CAM, Scene(markers=(MarkerSpec(marker_id=7, size_m=0.13),)))


def test_lateral_bench_every_offset_detected(renderer: Renderer) -> None:
    # With OpenCV's default minMarkerDistanceRate (0.125) marker 7 was lost at 0.26 m:
    # its code's large black quad shadowed the outer square.
    det = MarkerDetector(CAM, marker_id=7)
    rng = np.random.default_rng(0)
    fx = RenderEffects(exposure_s=0.008, noise_std=2.0)
    for x in np.arange(0.0, 0.281, 0.02):
        pos = (float(x), 0.0, 0.78)
        img = renderer.render(
            pos, camera_rotation_world(0.0), effects=fx, velocity_m_s=(0.03, -0.02, 0.0), rng=rng
        )
        [obs] = det.detect(img, attitude_rad=(0.0, 0.0))
        lateral = math.hypot(obs.camera_position_m[0] - x, obs.camera_position_m[1])
        assert lateral < 0.005, (x, obs.camera_position_m)
        assert abs(obs.camera_position_m[2] - 0.78) < 0.01


def test_height_bench_within_two_centimetres(renderer: Renderer) -> None:
    det = MarkerDetector(CAM, marker_id=7)
    rng = np.random.default_rng(1)
    for z in np.arange(0.3, 1.61, 0.1):
        img = renderer.render(
            (0.0, 0.0, float(z)),
            camera_rotation_world(0.0),
            effects=RenderEffects(noise_std=2.0),
            rng=rng,
        )
        [obs] = det.detect(img)
        assert abs(obs.camera_position_m[2] - z) < 0.02, (z, obs.camera_position_m)


def test_a_wrong_imposed_tilt_shows_in_the_tilt_residual(renderer: Renderer) -> None:
    # The camera level at 0.6 m; the detector told it is rolled 20 mrad and pitched -10:
    # each fix is then off by about the height times that, and the free pose's residual
    # says by how much (noisy per frame: the median of a few renders).
    rng = np.random.default_rng(2)
    wrong = (0.02, -0.01)
    residuals, offsets = [], []
    for x in (0.0, 0.02, -0.03, 0.04, 0.01):
        img = renderer.render(
            (x, 0.01, 0.6),
            camera_rotation_world(0.0),
            effects=RenderEffects(noise_std=2.0),
            rng=rng,
        )
        det = MarkerDetector(CAM, marker_id=7)
        [obs] = det.detect(img, attitude_rad=wrong)
        assert obs.tilt_residual_rad is not None
        residuals.append(obs.tilt_residual_rad)
        offsets.append(math.hypot(obs.camera_position_m[0] - x, obs.camera_position_m[1] - 0.01))
        [level] = det.detect(img, attitude_rad=(0.0, 0.0))
        assert level.tilt_residual_rad is not None and math.hypot(*level.tilt_residual_rad) < 0.006
    roll, pitch = np.median(np.asarray(residuals), axis=0)
    assert roll == pytest.approx(-wrong[0], abs=0.004)
    assert pitch == pytest.approx(-wrong[1], abs=0.004)
    assert min(offsets) > 0.6 * 0.015  # the fix itself is off by ~1.3 cm
    # Without an attitude nothing was imposed and nothing is measured.
    assert MarkerDetector(CAM, marker_id=7).detect(img)[0].tilt_residual_rad is None
