"""The simulated cameras: what OpenCV's ArUco detector finds in the H.264 stream must be
where the true pose projects, and the image must move the way the drone does."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from ardrone_autoland.geometry import camera_rotation_world, camera_tilt_from_navdata
from ardrone_autoland.h264 import H264Decoder, H264Encoder, split_nal_units, strip_sei
from ardrone_autoland.protocol.pave import FrameType, PaveFrame, PaveFramer
from ardrone_autoland.sim.encoder import PaveVideoSource
from ardrone_autoland.sim.render import (
    MarkerSpec,
    RenderEffects,
    Renderer,
    Scene,
    ardrone2_front_camera,
    bottom_camera_rotation_world,
    front_camera_rotation_world,
)
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.corners import refine_corners_from_edges

CAM = CameraModel.ardrone2_bottom()


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CAM, Scene())


def detector(subpix: bool = False) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    if subpix:
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL)
    return cv2.aruco.ArucoDetector(dictionary, params)


def detect(image: np.ndarray, det: cv2.aruco.ArucoDetector) -> dict[int, np.ndarray]:
    corners, ids, _ = det.detectMarkers(image)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for c, i in zip(corners, ids.ravel(), strict=True)}


def nal_types(payload: bytes) -> list[int]:
    out = []
    for nal in split_nal_units(payload):
        off = 4 if nal.startswith(b"\x00\x00\x00\x01") else 3
        out.append(nal[off] & 0x1F)
    return out


def decode_stream(packets: list[bytes]) -> tuple[list[PaveFrame], list[np.ndarray]]:
    frames = PaveFramer().feed(b"".join(packets))
    dec = H264Decoder()
    images = [img for f in frames for img in dec.decode(f)]
    return frames, images


# Poses (height, world yaw, Parrot theta, phi, x, y); at 0.3 m the 13 cm marker fills
# 300 of the 360 rows, so it must be centred and square to the image to be seen whole.
POSES = [
    (0.3, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.3, 0.05, 0.01, -0.01, 0.003, -0.002),
    (0.5, 0.7, 0.04, 0.03, 0.02, 0.01),
    (0.8, -1.2, -0.05, 0.02, -0.05, 0.04),
    (1.2, 2.5, 0.08, -0.06, 0.1, -0.08),
    (1.6, -2.9, -0.03, 0.1, -0.15, 0.1),
    (2.0, 0.4, 0.1, 0.05, 0.2, 0.15),
]


def test_marker_found_in_decoded_h264_stream_where_the_true_pose_projects(
    renderer: Renderer,
) -> None:
    source = PaveVideoSource()
    packets: list[bytes] = []
    truths = []
    for z, yaw, theta, phi, x, y in POSES:
        r = bottom_camera_rotation_world(yaw, theta, phi)
        c = np.array([x, y, z])
        # Three frames per pose, so that P frames (not only the IDR) are checked.
        for _ in range(3):
            packets += source.encode(renderer.render(c, r))
            truths.append(
                (z, renderer.project_world(renderer.scene.markers[0].corners_world(), c, r))
            )
    frames, images = decode_stream(packets)
    assert len(images) == len(truths) == len(frames)
    plain, refined = detector(), detector(subpix=True)
    worst_plain, worst_refined = 0.0, 0.0
    for (z, truth), image, frame in zip(truths, images, frames, strict=True):
        assert image.shape == (360, 640, 3)
        found = detect(image, plain)
        assert 0 in found, f"marker lost at z={z} (frame type {frame.frame_type})"
        worst_plain = max(worst_plain, float(np.abs(found[0] - truth).max()))
        found = detect(image, refined)
        worst_refined = max(worst_refined, float(np.abs(found[0] - truth).max()))
    # Corner order and position match cv2.projectPoints of the true pose.
    assert worst_plain < 1.5
    assert worst_refined < 0.8


def test_marker_size_in_pixels_follows_height(renderer: Renderer) -> None:
    # Corners from line fits to the edges (the project's detector): OpenCV's cornerSubPix
    # alone shrinks a 45 px marker by about 1 % whatever the renderer does.
    det = detector()
    for z in (0.5, 1.0, 2.0):
        img = renderer.render((0.0, 0.0, z), camera_rotation_world(0.0))
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        corners = refine_corners_from_edges(np.asarray(gray, np.uint8), detect(img, det)[0], CAM)
        assert corners is not None
        side = np.mean(np.linalg.norm(np.diff(np.vstack([corners, corners[:1]]), axis=0), axis=1))
        assert side == pytest.approx(0.13 * CAM.fx_px / z, rel=0.004)


def test_upright_marker_at_yaw_zero(renderer: Renderer) -> None:
    # World +x is image right and world +y image up at yaw 0: corner 0 is the top-left.
    found = detect(renderer.render((0.0, 0.0, 1.0), camera_rotation_world(0.0)), detector())
    c = found[0]
    assert c[0, 0] < c[1, 0] and abs(c[0, 1] - c[1, 1]) < 1.0  # top edge left to right
    assert c[0, 1] < c[3, 1]  # corner 0 above corner 3


def marker_centre(renderer: Renderer, yaw: float, theta: float, phi: float) -> np.ndarray:
    img = renderer.render((0.0, 0.0, 1.0), bottom_camera_rotation_world(yaw, theta, phi))
    found = detect(img, detector(subpix=True))
    return np.asarray(found[0].mean(axis=0))


def test_tilt_moves_the_marker_the_right_way(renderer: Renderer) -> None:
    level = marker_centre(renderer, 0.0, 0.0, 0.0)
    assert level == pytest.approx([CAM.cx_px, CAM.cy_px], abs=0.5)
    # Nose down (theta < 0, flying forward): the belly camera looks backwards, so the
    # marker below the drone moves to the image top (image up = the nose).
    nose_down = marker_centre(renderer, 0.0, -0.1, 0.0)
    assert nose_down[1] == pytest.approx(CAM.cy_px - CAM.fy_px * math.tan(0.1), abs=1.0)
    assert nose_down[0] == pytest.approx(CAM.cx_px, abs=1.0)
    # Right side down (phi > 0, flying right): the marker moves to the image right.
    right_down = marker_centre(renderer, 0.0, 0.0, 0.1)
    assert right_down[0] == pytest.approx(CAM.cx_px + CAM.fx_px * math.tan(0.1), abs=1.0)
    assert right_down[1] == pytest.approx(CAM.cy_px, abs=1.0)
    # The same mapping as the client's vision uses.
    for yaw, theta, phi in ((0.3, -0.1, 0.05), (-2.0, 0.15, -0.1)):
        assert np.allclose(
            bottom_camera_rotation_world(yaw, theta, phi),
            camera_rotation_world(yaw, *camera_tilt_from_navdata(theta, phi)),
        )


def test_hard_tilt_can_lose_the_marker(renderer: Renderer) -> None:
    # At 0.5 m a full 0.21 rad nose-down tilt moves the marker up by ~146 px, more than
    # half the 360-row image minus the marker: it leaves the view.
    img = renderer.render((0.0, 0.0, 0.5), bottom_camera_rotation_world(0.0, -0.21, 0.0))
    assert 0 not in detect(img, detector())


def test_second_marker_and_occluder() -> None:
    scene = Scene.with_second_marker(second_id=7, second_center_m=(0.35, 0.1))
    img = Renderer(CAM, scene).render((0.1, 0.0, 1.2), camera_rotation_world(0.2))
    found = detect(img, detector())
    assert set(found) == {0, 7}
    # A sheet of paper over half the landing marker hides it, not the decoy.
    covered = dataclasses.replace(scene, occluders_m=((-0.1, -0.1, 0.0, 0.1),))
    img = Renderer(CAM, covered).render((0.1, 0.0, 1.2), camera_rotation_world(0.2))
    assert set(detect(img, detector())) == {7}


def test_marker_id_size_and_dictionary_are_configurable() -> None:
    spec = MarkerSpec(marker_id=23, size_m=0.2, dictionary="4X4_50", center_m=(0.0, 0.0))
    img = Renderer(CAM, Scene(markers=(spec,))).render((0.0, 0.0, 1.5), camera_rotation_world(1.0))
    d = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    found = detect(img, d)
    assert set(found) == {23}
    assert detect(img, detector()) == {}


def test_floor_is_deterministic_per_seed() -> None:
    r = camera_rotation_world(0.0)
    a = Renderer(CAM, Scene(markers=(), floor_seed=3)).render((1.0, 1.0, 1.0), r)
    b = Renderer(CAM, Scene(markers=(), floor_seed=3)).render((1.0, 1.0, 1.0), r)
    c = Renderer(CAM, Scene(markers=(), floor_seed=4)).render((1.0, 1.0, 1.0), r)
    assert np.array_equal(a, b)
    assert np.mean(np.abs(a.astype(int) - c.astype(int))) > 5.0
    # Textured (optical flow needs texture) but low contrast (no fake markers).
    assert 5.0 < float(np.std(a)) < 60.0
    assert detect(a, detector()) == {}


def test_motion_blur_follows_the_velocity(renderer: Renderer) -> None:
    r = camera_rotation_world(0.0)
    pose = (0.3, 0.3, 0.8)
    sharp = renderer.render(pose, r)
    fx = RenderEffects(exposure_s=0.02)
    # Moving along world x = image x at yaw 0: horizontal streaks.
    blurred = renderer.render(pose, r, effects=fx, velocity_m_s=(2.0, 0.0, 0.0))
    du, dv, _ = renderer.motion_blur_px(pose, r, (2.0, 0.0, 0.0), 0.0, 0.02)
    assert du == pytest.approx(-CAM.fx_px * 2.0 / 0.8 * 0.02) and abs(dv) < 1e-9

    def grad_energy(img: np.ndarray) -> tuple[float, float]:
        g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
        return float(np.mean(np.abs(np.diff(g, axis=1)))), float(
            np.mean(np.abs(np.diff(g, axis=0)))
        )

    sx, sy = grad_energy(sharp)
    bx, by = grad_energy(blurred)
    # Smoothed across the streaks much more than along them.
    assert bx / sx < 0.5 * (by / sy)
    # And the other way round when flying along world y (image up at yaw 0).
    bx, by = grad_energy(renderer.render(pose, r, effects=fx, velocity_m_s=(0.0, 2.0, 0.0)))
    assert by / sy < 0.5 * (bx / sx)
    assert np.array_equal(renderer.render(pose, r, effects=fx), sharp)  # no motion, no blur


def test_noise_and_lighting(renderer: Renderer) -> None:
    r = camera_rotation_world(0.0)
    clean = renderer.render((0.0, 0.0, 1.0), r).astype(np.float64)
    noisy = renderer.render(
        (0.0, 0.0, 1.0), r, effects=RenderEffects(noise_std=4.0), rng=np.random.default_rng(0)
    ).astype(np.float64)
    assert np.std(noisy - clean) == pytest.approx(4.0, rel=0.1)
    dark = renderer.render((0.0, 0.0, 1.0), r, effects=RenderEffects(gain=0.5)).astype(np.float64)
    assert np.mean(dark) == pytest.approx(0.5 * np.mean(clean), rel=0.02)
    shaded = renderer.render(
        (0.0, 0.0, 1.0), r, effects=RenderEffects(light_gradient=0.6, light_direction_rad=0.0)
    ).astype(np.float64)
    # Darker on the right (direction 0 = image +x), unchanged on the far left.
    assert np.mean(shaded[:, -40:]) < 0.6 * np.mean(clean[:, -40:])
    assert np.mean(shaded[:, :10]) == pytest.approx(np.mean(clean[:, :10]), rel=0.05)
    # The marker stays detectable in dim, noisy light.
    dim = renderer.render(
        (0.0, 0.0, 1.0),
        r,
        effects=RenderEffects(gain=0.4, noise_std=3.0),
        rng=np.random.default_rng(1),
    )
    assert 0 in detect(dim, detector())


def test_lens_distortion_is_rendered_like_opencv_projects() -> None:
    cam = dataclasses.replace(CAM, distortion=(-0.3, 0.05, 0.0, 0.0, 0.0))
    rend = Renderer(cam)
    r = bottom_camera_rotation_world(0.3, 0.05, 0.02)
    c = np.array([0.3, -0.1, 1.0])  # marker off-centre, where distortion shows
    found = detect(rend.render(c, r), detector(subpix=True))
    truth = rend.project_world(rend.scene.markers[0].corners_world(), c, r)
    ideal = Renderer(CAM).project_world(rend.scene.markers[0].corners_world(), c, r)
    assert np.abs(truth - ideal).max() > 5.0  # the distortion matters here
    assert np.abs(found[0] - truth).max() < 0.8


def test_front_camera_sees_sky_and_floor() -> None:
    front = Renderer(ardrone2_front_camera())
    img = front.render((0.0, -1.5, 1.0), front_camera_rotation_world(0.0, -0.1, 0.0))
    sky = np.array(front.scene.sky_bgr, np.float64)
    assert np.allclose(img[:100].reshape(-1, 3).mean(axis=0), sky, atol=1.0)
    assert np.abs(img[-60:].reshape(-1, 3).mean(axis=0) - sky).max() > 40.0
    # Nose down by 0.1 rad: the horizon is above the image centre by f tan(0.1).
    col = img[:, 100].astype(np.float64)
    is_sky = np.all(np.abs(col - sky) < 2.0, axis=1)
    horizon_v = int(np.argmin(is_sky))
    expected = 179.5 - front.camera.fy_px * math.tan(0.1)
    assert horizon_v == pytest.approx(expected, abs=2.0)


def test_landed_camera_renders_without_error(renderer: Renderer) -> None:
    img = renderer.render((0.0, 0.0, 0.0), camera_rotation_world(0.0))
    assert img.shape == (360, 640, 3) and img.dtype == np.uint8


def test_h264_stream_looks_like_the_2_0_firmware(renderer: Renderer) -> None:
    source = PaveVideoSource(first_frame_number=1000)
    packets = []
    for i in range(32):
        img = renderer.render((0.01 * i, 0.0, 1.0), camera_rotation_world(0.0))
        out = source.encode(img)
        assert len(out) == 1  # zero latency: one frame out per image in
        packets += out
    frames, images = decode_stream(packets)
    assert len(frames) == 32 and len(images) == 32
    assert [f.frame_number for f in frames] == list(range(1000, 1032))
    assert [f.timestamp_ms for f in frames[:4]] == [0, 33, 66, 100]
    assert [i for i, f in enumerate(frames) if f.is_idr] == [0, 15, 30]
    for f, pkt in zip(frames, packets, strict=True):
        assert f.header_size == 68 and len(pkt) == 68 + f.payload_size
        assert (f.encoded_width, f.encoded_height, f.display_width, f.display_height) == (
            640,
            368,
            640,
            360,
        )
        types = nal_types(f.payload)
        assert 6 not in types  # no x264 SEI banner
        if f.is_idr:
            assert f.frame_type == FrameType.IDR
            assert types == [7, 8, 5]  # SPS, PPS, one IDR slice
            sps_pps = split_nal_units(f.payload)[:2]
            assert (f.header1_size, f.header2_size) == (len(sps_pps[0]), len(sps_pps[1]))
        else:
            assert f.frame_type == FrameType.P
            assert types == [1]  # one slice, no B frames
            assert (f.header1_size, f.header2_size) == (0, 0)
    assert images[-1].shape == (360, 640, 3)


def test_force_idr_and_sei_stripping() -> None:
    enc = H264Encoder()
    img = np.full((360, 640, 3), 128, np.uint8)
    kinds = [enc.encode(img)[0][1] for _ in range(4)]
    enc.force_idr()
    kinds += [enc.encode(img)[0][1] for _ in range(2)]
    assert kinds == [True, False, False, False, True, False]
    sei = b"\x00\x00\x00\x01\x06\x05\x01\x80" + b"\x00\x00\x01\x65\x88"
    assert strip_sei(sei) == b"\x00\x00\x01\x65\x88"
    with pytest.raises(ValueError):
        enc.encode(np.zeros((368, 640, 3), np.uint8))


def _edge_offsets_px(renderer: Renderer, z: float) -> np.ndarray:
    """Rendered minus projected position of the four outer edges at yaw 0 (pixels).

    Across a white-to-black step the normalised grey levels summed over a window give the
    edge position exactly for any symmetric blur (a blur keeps the sum), so this measures
    where the renderer put the edge, independently of any corner detector.
    """
    c = np.array([0.0123 * z, -0.007, z])
    r = bottom_camera_rotation_world(0.0)
    gray = cv2.cvtColor(renderer.render(c, r), cv2.COLOR_BGR2GRAY).astype(np.float64)
    p = renderer.project_world(renderer.scene.markers[0].corners_world(), c, r)
    white, black = 235.0, 25.0  # the printed levels of render._marker_texture
    (x0, y0), (x1, y1) = p[0], p[2]
    rows = gray[round(y0 + 0.3 * (y1 - y0)) : round(y0 + 0.7 * (y1 - y0))].mean(axis=0)
    cols = gray[:, round(x0 + 0.3 * (x1 - x0)) : round(x0 + 0.7 * (x1 - x0))].mean(axis=1)
    out = []
    edges = ((rows, x0, True), (rows, x1, False), (cols, y0, True), (cols, y1, False))
    for profile, edge, white_first in edges:
        a, b = round(edge) - 3, round(edge) + 3
        level = (profile[a : b + 1] - black) / (white - black)
        out.append(a - 0.5 + float(np.sum(level if white_first else 1.0 - level)) - edge)
    return np.array(out)


def test_grid_aligned_edges_land_where_cv2_project_points_puts_them(renderer: Renderer) -> None:
    # Heights span three pyramid levels of the marker texture, so every minification
    # phase is crossed; a texture sampled minified moved these edges by up to 0.12 px.
    offsets = np.array([_edge_offsets_px(renderer, z) for z in np.linspace(0.35, 2.0, 34)])
    assert np.abs(offsets).max() < 0.07
    assert abs(float(offsets.mean())) < 0.01  # no systematic growth or shrinkage
