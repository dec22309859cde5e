"""The camera's image effects keep their documented meaning on the fast paths: Gaussian
sensor noise of ``noise_std`` grey levels, the same in every channel, fresh each frame;
motion blur along the streak; one rounding at the end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ardrone_autoland.geometry import camera_rotation_world
from ardrone_autoland.sim.render import (
    DEFAULT_EFFECTS,
    RenderEffects,
    Renderer,
    Scene,
    _line_blur,
    _noise_window,
)
from ardrone_autoland.vision.camera import CameraModel

CAM = CameraModel.ardrone2_bottom()
POSE = (0.1, -0.05, 1.0)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CAM, Scene())


def _noise_of(renderer: Renderer, std: float, seed: int, frames: int) -> np.ndarray:
    """Rendered minus clean, over ``frames`` frames, at the pixels that cannot clip (the
    floor's dark tile seams reach 0 in blue)."""
    r = camera_rotation_world(0.3)
    clean = renderer.render(POSE, r).astype(np.float64)
    inside = np.all((clean > 5 * std) & (clean < 255 - 5 * std), axis=2)
    rng = np.random.default_rng(seed)
    fx = RenderEffects(noise_std=std)
    return np.stack(
        [
            renderer.render(POSE, r, effects=fx, rng=rng).astype(np.float64) - clean
            for _ in range(frames)
        ]
    )[:, inside]


@pytest.mark.parametrize("std", [1.0, 2.0, 4.0])
def test_rendered_noise_has_the_std_of_the_knob(renderer: Renderer, std: float) -> None:
    noise = _noise_of(renderer, std, seed=3, frames=12)
    # Rounding to whole grey levels adds 1/12 level^2 of variance; 12 frames of 230 k
    # pixels pin the std to a fraction of a percent.
    assert np.std(noise) == pytest.approx(math.sqrt(std**2 + 1.0 / 12.0), rel=0.02)
    assert abs(float(np.mean(noise))) < 0.02 * std
    # Grey sensor noise: the same draw in B, G and R (each rounded on its own).
    assert np.max(np.abs(noise[..., 0] - noise[..., 1])) <= 1.0
    assert np.max(np.abs(noise[..., 0] - noise[..., 2])) <= 1.0


def test_noise_is_fresh_every_frame(renderer: Renderer) -> None:
    noise = _noise_of(renderer, 4.0, seed=11, frames=8)[..., 0]
    corr = np.corrcoef(noise)
    off_diagonal = corr[~np.eye(8, dtype=bool)]
    assert np.max(np.abs(off_diagonal)) < 0.05
    # And it is a function of the generator only: the same seed, the same frames.
    assert np.array_equal(noise, _noise_of(renderer, 4.0, seed=11, frames=8)[..., 0])


def test_fused_effects_equal_blur_plus_noise_rounded_once(renderer: Renderer) -> None:
    """The one-pass OpenCV version against the plain definition, with the same draws."""
    r = camera_rotation_world(0.7)
    velocity = (0.6, -0.3, 0.0)
    got = renderer.render(
        POSE, r, effects=DEFAULT_EFFECTS, velocity_m_s=velocity, rng=np.random.default_rng(5)
    )
    sharp = renderer.render(POSE, r)
    du, dv, _ = renderer.motion_blur_px(POSE, r, velocity, 0.0, DEFAULT_EFFECTS.exposure_s)
    assert math.hypot(du, dv) > 1.0  # the streak is really there
    noise, sign = _noise_window(sharp.shape, np.random.default_rng(5))
    want = _line_blur(sharp.astype(np.float32), du, dv) + sign * DEFAULT_EFFECTS.noise_std * noise
    want_u8 = np.clip(np.floor(want + 0.5), 0, 255).astype(np.uint8)
    diff = np.abs(got.astype(np.int16) - want_u8)
    # Float rounding of the last bit may turn a tie: one level, on a handful of pixels.
    assert diff.max() <= 1
    assert np.count_nonzero(diff) < 1e-4 * diff.size
