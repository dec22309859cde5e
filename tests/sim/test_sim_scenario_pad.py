"""Scenario pad knobs: the ring pad and the nested pad as the detector expects them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ardrone_autoland.geometry import camera_rotation_world
from ardrone_autoland.sim.render import Renderer
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.vision import CameraModel, LandingPad, MarkerDetector

CAM = CameraModel.ardrone2_bottom()
NESTED = Scenario(marker_id=7, landing_pad=True, pad_nested=True)


def _render(scenario: Scenario, pos: tuple[float, float, float], yaw: float) -> np.ndarray:
    return Renderer(CAM, scenario.scene()).render(
        pos, camera_rotation_world(yaw), effects=scenario.effects, rng=np.random.default_rng(2)
    )


def test_pad_nested_is_the_vision_nested_pad() -> None:
    assert NESTED.pad() == LandingPad.default(main_id=7, nested=True)
    ring = dataclasses.replace(NESTED, pad_nested=False)
    assert ring.pad() == LandingPad.default(main_id=7)
    # Without landing_pad the knob draws nothing.
    assert dataclasses.replace(NESTED, landing_pad=False).pad() is None
    pad = NESTED.pad()
    assert pad is not None
    inner = pad.markers[-1]
    specs = {m.marker_id: m for m in NESTED.scene().markers}
    assert set(specs) == set(pad.ids)
    assert specs[inner.marker_id].center_m == inner.center_xy_m
    assert specs[inner.marker_id].size_m == inner.size_m


def test_nested_pad_needs_a_main_marker_with_white_cells() -> None:
    # Marker 0 of ARUCO_ORIGINAL (the scenario default) has no 2x2 square of white cells.
    with pytest.raises(ValueError, match="no 2x2 square"):
        Scenario(marker_id=0, landing_pad=True, pad_nested=True)


@pytest.mark.parametrize("yaw_deg", [0.0, 45.0, 135.0])
def test_detector_gives_a_pose_at_20_cm_from_the_rendered_nested_pad(yaw_deg: float) -> None:
    pad = NESTED.pad()
    pos = (0.005, -0.005, 0.2)
    yaw = math.radians(yaw_deg)
    img = _render(NESTED, pos, yaw)
    for attitude in ((0.0, 0.0), None):
        [obs] = MarkerDetector(CAM, pad=pad).detect(img, attitude_rad=attitude)
        assert pad is not None and pad.markers[-1].marker_id in obs.marker_ids
        assert float(np.linalg.norm(np.subtract(obs.camera_position_m, pos))) < 0.003
        assert abs(math.degrees(obs.yaw_rad - yaw)) < 1.0


def test_ring_alone_gives_nothing_at_20_cm_and_45_degrees() -> None:
    # What the knob buys: the same view of the ring pad has no marker that fits.
    ring = dataclasses.replace(NESTED, pad_nested=False)
    img = _render(ring, (0.005, -0.005, 0.2), math.radians(45.0))
    assert MarkerDetector(CAM, pad=ring.pad()).detect(img, attitude_rad=(0.0, 0.0)) == []


def test_main_marker_still_decodes_with_the_nested_one_in_it() -> None:
    pad = NESTED.pad()
    for z, yaw in ((0.7, 0.0), (1.0, 0.5), (1.5, -2.0)):
        img = _render(NESTED, (0.02, 0.0, z), yaw)
        ids = {i for i, _ in MarkerDetector(CAM, pad=pad).detect_corners(img)}
        assert 7 in ids, z
