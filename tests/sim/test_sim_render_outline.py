"""A marker's outline (its white quiet zone against the floor) lands where the camera
projects the printed sheet's edge, anti-aliased by the fraction of each pixel it covers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ardrone_autoland.geometry import camera_rotation_world
from ardrone_autoland.sim.render import MarkerSpec, Renderer, Scene
from ardrone_autoland.vision.camera import CameraModel

FLOOR_BLUE = 105  # Scene.floor_bgr, a uniform floor with floor_contrast 0
PAPER = 235  # the marker's white


def _edge_px(row: np.ndarray, start: int, stop: int, rising: bool) -> float:
    """Sub-pixel position of a floor -> paper step in ``row[start:stop]`` (pixel ``i``
    covers ``[i - 0.5, i + 0.5]``): the step is where the covered fraction adds up."""
    cover = (row[start:stop].astype(np.float64) - FLOOR_BLUE) / (PAPER - FLOOR_BLUE)
    if rising:  # floor on the left
        return stop - 0.5 - float(np.sum(cover))
    return start - 0.5 + float(np.sum(cover))


@pytest.mark.parametrize("height_m", [0.4, 1.0, 2.0])
def test_outline_is_where_the_sheet_edge_projects(height_m: float) -> None:
    renderer = Renderer(CameraModel.ardrone2_bottom(), Scene(floor_contrast=0.0))
    r = camera_rotation_world(0.0)
    pose = (0.0, 0.0, height_m)
    img = renderer.render(pose, r)
    outline = renderer.project_world(renderer._markers[0].corners_world, pose, r)
    left_px = 0.5 * (outline[0, 0] + outline[3, 0])
    right_px = 0.5 * (outline[1, 0] + outline[2, 0])
    top, bottom = outline[:, 1].min(), outline[:, 1].max()
    rows = range(int(top) + 3, int(bottom) - 3, 5)
    lo, hi = int(left_px), int(right_px)
    found_left = np.mean([_edge_px(img[v, :, 0], lo - 3, lo + 4, rising=True) for v in rows])
    found_right = np.mean([_edge_px(img[v, :, 0], hi - 3, hi + 4, rising=False) for v in rows])
    # Before, the outline was drawn half a texel inside the sheet (0.1-0.4 px).
    assert found_left == pytest.approx(left_px, abs=0.05)
    assert found_right == pytest.approx(right_px, abs=0.05)


def test_a_marker_looks_the_same_beside_another() -> None:
    """Two sheets side by side (their screen boxes overlap, the sheets do not): away from
    the first sheet, the picture is the one of the second sheet alone (each marker is
    drawn once; before, the second one's outline was blended twice inside the first
    one's box, up to 40 grey levels off)."""
    cam = CameraModel.ardrone2_bottom()
    second = MarkerSpec(marker_id=3, center_m=(0.215, 0.06), yaw_rad=0.6)
    both = Renderer(cam, Scene(markers=(MarkerSpec(), second), floor_contrast=0.0))
    alone = Renderer(cam, Scene(markers=(second,), floor_contrast=0.0))
    r = camera_rotation_world(0.2)
    pose = (0.1, 0.03, 1.0)
    first_box = both._roi(both._markers[0].corners_world, np.array(pose), r)
    second_box = both._roi(both._markers[1].corners_world, np.array(pose), r)
    assert first_box is not None and second_box is not None
    assert first_box[2] > second_box[0]  # the boxes overlap
    outline = both.project_world(both._markers[0].corners_world, pose, r).astype(np.float32)
    h, w = cam.height_px, cam.width_px
    sheet = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(sheet, np.round(outline).astype(np.int32), 1)
    near_first = cv2.dilate(sheet, np.ones((5, 5), np.uint8)) > 0
    diff = np.abs(both.render(pose, r).astype(np.int16) - alone.render(pose, r))
    assert np.max(diff[~near_first]) <= 1
    # And the second sheet is really in the first one's box.
    x0, y0, x1, y1 = first_box
    inside = np.zeros((h, w), bool)
    inside[y0:y1, x0:x1] = True
    assert (
        np.count_nonzero(inside & ~near_first & (alone.render(pose, r)[..., 0] != FLOOR_BLUE)) > 30
    )
