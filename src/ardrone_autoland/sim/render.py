"""The fake drone's cameras: a textured floor with ArUco markers, seen through a pinhole.

The floor is the world plane z = 0 (world = marker frame, see
:mod:`ardrone_autoland.geometry`). Every planar layer (the floor texture, each marker with
its white border) is mapped into the image by the plane-to-image homography
``K [r1 r2 t]`` and :func:`cv2.warpPerspective`; the markers are drawn ``supersample``
times larger, averaged down with ``INTER_AREA`` and laid over the floor by the fraction
of each pixel they cover, so edges are anti-aliased like a real sensor's. Each layer
keeps a mip pyramid so a far marker is sampled from a level whose resolution matches the
screen (no aliasing of the bit pattern).

Pixel centres follow OpenCV: pixel (i, j) is centred at (i, j), so a rendered corner lies
where :func:`cv2.projectPoints` puts it, to a small fraction of a pixel. Texture pixel
``(u, v)`` of a layer with ``ppm`` pixels per metre and top-left corner at world
``(x0, y_top)`` is centred at world ``(x0 + (u + 0.5) / ppm, y_top - (v + 0.5) / ppm)``:
texture rows run towards world -y, so a marker image appears upright when the camera's
yaw is 0 (image up = world +y).

The camera is rigid to the body (tilting the drone tilts the view): the caller passes the
camera position and its camera-to-world rotation, e.g. from
:func:`bottom_camera_rotation_world` (the bottom camera, ``geometry.CAM_TO_BODY``) or
:func:`front_camera_rotation_world`. The camera sits at the body origin (the real lens is
a few cm from the centre; the offset is below the model's other errors).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import structlog
from numpy.typing import NDArray

from ardrone_autoland.geometry import CAM_TO_BODY, body_rotation_world, rot_z
from ardrone_autoland.images import Image
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.markers import marker_bits

log = structlog.get_logger(__name__)

FloatArray = NDArray[np.float64]

# Columns: the front camera's axes in the body frame (x_cam = y_body right, y_cam = z_body
# down, z_cam = x_body forward: it looks ahead, image up = drone up).
FRONT_CAM_TO_BODY = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def bottom_camera_rotation_world(
    yaw_rad: float, theta_rad: float = 0.0, phi_rad: float = 0.0
) -> FloatArray:
    """Bottom camera-to-world rotation for the drone's world yaw and Parrot theta / phi.

    Equal to ``geometry.camera_rotation_world(yaw, *camera_tilt_from_navdata(theta, phi))``.
    """
    rotation: NDArray[np.float64] = body_rotation_world(yaw_rad, theta_rad, phi_rad) @ CAM_TO_BODY
    return rotation


def front_camera_rotation_world(
    yaw_rad: float, theta_rad: float = 0.0, phi_rad: float = 0.0
) -> FloatArray:
    """Front (horizontal) camera-to-world rotation, rigid to the body as well."""
    rotation: NDArray[np.float64] = (
        body_rotation_world(yaw_rad, theta_rad, phi_rad) @ FRONT_CAM_TO_BODY
    )
    return rotation


def ardrone2_front_camera() -> CameraModel:
    """The 2.0's front camera as sent on the 640x360 stream: about 92 degrees wide.

    Parrot quotes a 92-degree diagonal-ish field of view for the 720p front camera; this
    model uses it horizontally, which is close enough for a "simple render".
    """
    fx = 320.0 / math.tan(math.radians(92.0) / 2.0)
    return CameraModel(width_px=640, height_px=360, fx_px=fx, fy_px=fx, cx_px=319.5, cy_px=179.5)


@dataclass(frozen=True, slots=True)
class MarkerSpec:
    """One ArUco marker lying on the floor.

    ``size_m`` is the side of the black square (what pose estimation uses);
    ``white_border_m`` the width of the white quiet zone around it (rounded to a whole
    number of texture pixels). ``center_m`` and ``yaw_rad`` place it in the world (the
    landing marker of a scenario is at the origin with yaw 0, since the world *is* its
    frame). ``dictionary`` is an OpenCV predefined dictionary name (``ARUCO_ORIGINAL`` is
    ``cv2.aruco.DICT_ARUCO_ORIGINAL``).
    """

    marker_id: int = 0
    size_m: float = 0.13
    dictionary: str = "ARUCO_ORIGINAL"
    center_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0
    white_border_m: float = 0.03

    def corners_world(self) -> FloatArray:
        """4x3 corners in ArUco order (top-left, top-right, bottom-right, bottom-left of the
        printed marker), in the world frame, z = 0."""
        h = self.size_m / 2.0
        local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        offset = np.array([self.center_m[0], self.center_m[1], 0.0])
        corners: NDArray[np.float64] = local @ rot_z(self.yaw_rad).T + offset
        return corners


@dataclass(frozen=True, slots=True)
class Scene:
    """What the cameras see: a procedural floor and markers.

    ``floor_seed`` places the floor texture (one per process, shifted and turned by
    the seed), so a seed always shows the same floor; ``floor_half_size_m`` is the
    half-extent of the texture around its centre (beyond it the texture is mirrored, so the
    floor never ends); ``floor_px_per_m`` its finest resolution; ``floor_contrast`` its
    standard deviation in grey levels (low enough not to look like markers). Occluders
    are world rectangles ``(x_min, y_min, x_max, y_max)`` painted in ``occluder_bgr`` on top
    of everything (a sheet of paper lying on the marker, say). ``sky_bgr`` fills the
    front camera's view above the horizon.
    """

    markers: tuple[MarkerSpec, ...] = (MarkerSpec(),)
    floor_seed: int = 0
    floor_half_size_m: float = 4.0
    floor_px_per_m: float = 256.0
    floor_contrast: float = 28.0
    floor_bgr: tuple[int, int, int] = (105, 125, 140)
    occluders_m: tuple[tuple[float, float, float, float], ...] = ()
    occluder_bgr: tuple[int, int, int] = (60, 60, 160)
    sky_bgr: tuple[int, int, int] = (220, 200, 180)

    @classmethod
    def with_second_marker(
        cls,
        *,
        marker_id: int = 0,
        size_m: float = 0.13,
        dictionary: str = "ARUCO_ORIGINAL",
        second_id: int = 1,
        second_center_m: tuple[float, float] = (1.0, 0.5),
        second_size_m: float | None = None,
        floor_seed: int = 0,
    ) -> Scene:
        """The landing marker at the origin plus a decoy elsewhere."""
        main = MarkerSpec(marker_id=marker_id, size_m=size_m, dictionary=dictionary)
        decoy = MarkerSpec(
            marker_id=second_id,
            size_m=size_m if second_size_m is None else second_size_m,
            dictionary=dictionary,
            center_m=second_center_m,
            yaw_rad=0.6,
        )
        return cls(markers=(main, decoy), floor_seed=floor_seed)


@dataclass(frozen=True, slots=True)
class RenderEffects:
    """Image degradations, applied in this order: lighting, motion blur, sensor noise.

    ``exposure_s`` turns the camera's motion (``velocity_m_s`` / ``yaw_rate_rad_s`` passed
    to :meth:`Renderer.render`) into a blur streak; the AR.Drone 2.0's auto-exposure
    indoors is several ms. ``gain`` and ``offset`` change the brightness (lighting),
    ``light_gradient`` darkens one side of the image by that fraction (a window, a
    shadow) along ``light_direction_rad`` in the image; ``noise_std`` is the std of
    Gaussian sensor noise in grey levels (needs an ``rng``).
    """

    exposure_s: float = 0.0
    gain: float = 1.0
    offset: float = 0.0
    light_gradient: float = 0.0
    light_direction_rad: float = 0.0
    noise_std: float = 0.0


NO_EFFECTS = RenderEffects()
DEFAULT_EFFECTS = RenderEffects(exposure_s=0.008, noise_std=2.0)
"""Mild, realistic effects: 8 ms exposure blur and 2 grey levels of noise."""


@dataclass(frozen=True, slots=True)
class _Layer:
    """A planar texture with its mip pyramid; ``levels[k]`` has ``ppm / 2**k`` px per metre.

    The texture lies in its own plane frame (centre ``centre_m``, rotated by ``yaw_rad``
    about world z); texel ``(u, v)`` of level 0 is centred at local
    ``(x0_m + (u + 0.5) / ppm, y_top_m - (v + 0.5) / ppm)``.
    """

    levels: tuple[Image, ...]
    ppm: float
    x0_m: float
    y_top_m: float
    centre_m: tuple[float, float]
    yaw_rad: float
    corners_world: FloatArray = field(repr=False)  # 4x3 outline, for the screen ROI
    # Per level, an all-255 image of its size: warped like the texture, its coverage.
    opaque: tuple[Image, ...] = field(default=(), repr=False)

    def texture_to_world(self, level: int) -> FloatArray:
        """3x3 map from level-``level`` texel coordinates to world plane (x, y, 1)."""
        s = (2**level) / self.ppm
        local = np.array(
            [[s, 0.0, self.x0_m + 0.5 * s], [0.0, -s, self.y_top_m - 0.5 * s], [0.0, 0.0, 1.0]]
        )
        c, sn = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        place = np.array([[c, -sn, self.centre_m[0]], [sn, c, self.centre_m[1]], [0.0, 0.0, 1.0]])
        homography: NDArray[np.float64] = place @ local
        return homography


def _pyramid(image: Image, min_px: int) -> tuple[Image, ...]:
    """Mip levels by exact halving (INTER_AREA) while the size stays even."""
    levels = [image]
    while min(levels[-1].shape[:2]) // 2 >= min_px and all(
        n % 2 == 0 for n in levels[-1].shape[:2]
    ):
        prev = levels[-1]
        half = (prev.shape[1] // 2, prev.shape[0] // 2)
        levels.append(np.asarray(cv2.resize(prev, half, interpolation=cv2.INTER_AREA)))
    return tuple(levels)


# The floor texture is built from this seed once per process (per size, contrast and
# colour); a scene's own ``floor_seed`` only places it (see :func:`_floor_placement`).
_FLOOR_TEXTURE_SEED = 0


@functools.lru_cache(maxsize=4)
def _floor_pyramid(half_size_m: float, px_per_m: float, contrast: float) -> tuple[Image, ...]:
    """The grey floor texture's mip pyramid, built once per process and shared (read-only)
    by every renderer: building it costs 0.2-0.4 s, as much as 50 rendered frames."""
    levels = _pyramid(_floor_texture(_FLOOR_TEXTURE_SEED, half_size_m, px_per_m, contrast), 16)
    for level in levels:
        level.flags.writeable = False
    return levels


def _floor_tint(bgr: tuple[int, int, int]) -> tuple[Image, Image, Image]:
    """Per channel (B, G, R), a 256-entry lookup table from the floor's grey level (128 =
    mean) to its colour, so the floor is not a grey world; applied after the warp, which
    then moves one channel. (Three one-channel lookups and a merge cost half of one
    three-channel lookup of the grey image converted to BGR.)"""
    v = np.arange(256, dtype=np.float32) - 128.0
    b, g, r = (
        np.clip(base + v * tint, 0, 255).astype(np.uint8)
        for base, tint in zip(bgr, (1.0, 0.95, 0.85), strict=True)
    )
    return b, g, r


def _floor_placement(scene: Scene) -> tuple[tuple[float, float], float]:
    """Where the shared texture lies for this scene: centre (m) and yaw (rad) from its
    ``floor_seed``, so every seed sees a different, deterministic patch of floor.

    The centre stays within half the texture's half-size of the origin, so the view
    around the marker is of unmirrored texture (it mirrors beyond its edge); the turn is
    a multiple of 90 degrees, so the tile seams stay along the world axes as before.
    """
    rng = np.random.default_rng([0xF1003, scene.floor_seed % (1 << 64)])
    reach = scene.floor_half_size_m / 2.0
    cx, cy = (float(v) for v in rng.uniform(-reach, reach, 2))
    return (cx, cy), float(rng.integers(0, 4)) * (math.pi / 2.0)


def _floor_texture(seed: int, half_size_m: float, px_per_m: float, contrast: float) -> Image:
    """Deterministic procedural grey floor: multi-scale value noise plus faint tile seams."""
    rng = np.random.default_rng(seed)
    n = round(2 * half_size_m * px_per_m)
    n -= n % 64  # several exact pyramid levels
    n = max(n, 64)
    acc = np.zeros((n, n), np.float32)
    weight = 0.0
    # Octaves from ~50 cm blobs down to texel grain.
    for cells, w in ((n // 128, 1.0), (n // 32, 0.7), (n // 8, 0.5), (n // 2, 0.35)):
        noise = rng.standard_normal((max(cells, 2), max(cells, 2))).astype(np.float32)
        acc += np.float32(w) * cv2.resize(noise, (n, n), interpolation=cv2.INTER_CUBIC)
        weight += w * w
    acc *= np.float32(contrast / math.sqrt(weight))
    # Tile seams every 40 cm, like a tiled floor.
    tile_px = max(4, round(0.4 * n / (2 * half_size_m)))
    seam = np.zeros(n, np.float32)
    seam[::tile_px] = np.float32(-1.8 * contrast)
    acc += seam[None, :]
    acc += seam[:, None]
    return np.asarray(cv2.convertScaleAbs(np.clip(acc + 128.0, 0, 255)), np.uint8)  # 128 = mean


def _marker_texture(spec: MarkerSpec, px_per_cell: int) -> tuple[Image, float]:
    """Grey image of the marker with its white border, and its pixels per metre."""
    bits = marker_bits(spec.dictionary, spec.marker_id)
    cells = bits.shape[0]
    ppm = cells * px_per_cell / spec.size_m
    # Border rounded to a multiple of 16 px so the first pyramid levels stay exact.
    border_px = max(16, round(spec.white_border_m * ppm / 16.0) * 16)
    core = np.kron(bits, np.ones((px_per_cell, px_per_cell), np.uint8))
    side = cells * px_per_cell + 2 * border_px
    img = np.ones((side, side), np.uint8)
    img[border_px : border_px + core.shape[0], border_px : border_px + core.shape[1]] = core
    # Printed black is not pure black, paper not pure white.
    gray = np.where(img > 0, np.uint8(235), np.uint8(25)).astype(np.uint8)
    return gray, ppm


@functools.lru_cache(maxsize=64)
def _marker_pyramid(
    dictionary: str, marker_id: int, size_m: float, white_border_m: float
) -> tuple[tuple[Image, ...], tuple[Image, ...], float]:
    """A marker's grey mip pyramid, the matching all-255 (coverage) pyramid and the
    pixels per metre of level 0: built once per process (a pad has 17 markers) and shared
    read-only by every renderer."""
    # 128 px per cell for a 13 cm marker: 7 x 128 = 896 px over 13 cm = 6900 px/m,
    # enough for 0.3 m at 2x. Smaller markers (a landing pad's ring) need as many
    # texels per metre, not per cell: a power of two keeps the pyramid exact.
    need = 128.0 * size_m / 0.13
    px_per_cell = 16
    while px_per_cell < need and px_per_cell < 128:
        px_per_cell *= 2
    spec = MarkerSpec(marker_id, size_m, dictionary, white_border_m=white_border_m)
    tex, ppm = _marker_texture(spec, px_per_cell)
    levels = _pyramid(tex, 8)
    opaque = tuple(np.full_like(level, 255) for level in levels)
    for image in (*levels, *opaque):
        image.flags.writeable = False
    return levels, opaque, ppm


def _translate(dx: float, dy: float) -> FloatArray:
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


class Renderer:
    """Renders a :class:`Scene` through ``camera`` (intrinsics of the output stream).

    The floor is drawn at the output resolution from a pyramid level matched to the
    screen (it is low-contrast texture); each marker is drawn over its screen box
    ``supersample`` times larger and averaged down, which is where anti-aliasing
    matters. The floor texture, the marker pyramids and the noise bank are built once per
    process (0.2-0.4 s, then shared read-only); building a renderer then takes
    milliseconds, and :meth:`render` a few milliseconds. Not thread-safe: one renderer
    per thread.
    """

    def __init__(
        self, camera: CameraModel, scene: Scene | None = None, *, supersample: int = 2
    ) -> None:
        if supersample < 1:
            raise ValueError("supersample must be >= 1")
        self.camera = camera
        self.scene = scene if scene is not None else Scene()
        self.supersample = supersample
        s = float(supersample)
        # Pixel-centre convention at the supersampled size: big pixel k is centred at
        # output coordinate (k + 0.5) / s - 0.5, so cx_big = s (cx + 0.5) - 0.5.
        self._k1 = camera.matrix
        self._k_big = np.array(
            [
                [s * camera.fx_px, 0.0, s * (camera.cx_px + 0.5) - 0.5],
                [0.0, s * camera.fy_px, s * (camera.cy_px + 0.5) - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )
        self._size = (camera.width_px, camera.height_px)
        self._floor = self._make_floor()
        self._floor_lut = _floor_tint(self.scene.floor_bgr)
        self._markers = tuple(self._make_marker(m) for m in self.scene.markers)
        self._distort_maps = self._make_distortion_maps()
        w, h = self._size
        self._image_corners = np.array(
            [[0.0, 0.0, 1.0], [w - 1.0, 0.0, 1.0], [w - 1.0, h - 1.0, 1.0], [0.0, h - 1.0, 1.0]]
        )

    # -- preparation -------------------------------------------------------------------

    def _make_floor(self) -> _Layer:
        sc = self.scene
        levels = _floor_pyramid(sc.floor_half_size_m, sc.floor_px_per_m, sc.floor_contrast)
        hs = sc.floor_half_size_m
        ppm = levels[0].shape[0] / (2 * hs)
        centre, yaw = _floor_placement(sc)
        local = np.array([[-hs, hs, 0.0], [hs, hs, 0.0], [hs, -hs, 0.0], [-hs, -hs, 0.0]])
        corners = local @ rot_z(yaw).T + np.array([*centre, 0.0])
        return _Layer(levels, ppm, -hs, hs, centre, yaw, corners)

    def _make_marker(self, spec: MarkerSpec) -> _Layer:
        levels, opaque, ppm = _marker_pyramid(
            spec.dictionary, spec.marker_id, spec.size_m, spec.white_border_m
        )
        half_m = (levels[0].shape[0] / 2.0) / ppm
        local = np.array(
            [
                [-half_m, half_m, 0.0],
                [half_m, half_m, 0.0],
                [half_m, -half_m, 0.0],
                [-half_m, -half_m, 0.0],
            ]
        )
        corners = local @ rot_z(spec.yaw_rad).T + np.array([*spec.center_m, 0.0])
        return _Layer(levels, ppm, -half_m, half_m, spec.center_m, spec.yaw_rad, corners, opaque)

    def _make_distortion_maps(self) -> tuple[NDArray[np.float32], NDArray[np.float32]] | None:
        """Maps from each distorted output pixel to the ideal (pinhole) pixel it shows."""
        cam = self.camera
        if not np.any(cam.dist_coeffs):
            return None
        h, w = cam.height_px, cam.width_px
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
        pts = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(pts, cam.matrix, cam.dist_coeffs, P=cam.matrix)
        ideal = np.asarray(ideal, np.float32).reshape(h, w, 2)
        return np.ascontiguousarray(ideal[..., 0]), np.ascontiguousarray(ideal[..., 1])

    # -- geometry ----------------------------------------------------------------------

    def plane_homography(
        self, camera_position_m: tuple[float, float, float] | FloatArray, r_world_cam: FloatArray
    ) -> FloatArray:
        """World plane (x, y, 1) -> ideal (undistorted) output pixels."""
        return self._plane_h(self._k1, np.asarray(camera_position_m, np.float64), r_world_cam)

    @staticmethod
    def _plane_h(k: FloatArray, c: FloatArray, r_world_cam: FloatArray) -> FloatArray:
        r_cw = np.asarray(r_world_cam, np.float64).T
        t = -r_cw @ c.reshape(3)
        return np.asarray(k @ np.column_stack([r_cw[:, 0], r_cw[:, 1], t]), np.float64)

    def project_world(
        self,
        points_world: FloatArray,
        camera_position_m: tuple[float, float, float] | FloatArray,
        r_world_cam: FloatArray,
    ) -> FloatArray:
        """Nx2 pixel positions of world points (with the camera's distortion), via OpenCV."""
        r_cw = np.asarray(r_world_cam, np.float64).T
        t = -r_cw @ np.asarray(camera_position_m, np.float64).reshape(3)
        rvec, _ = cv2.Rodrigues(r_cw)
        px, _ = cv2.projectPoints(
            np.asarray(points_world, np.float64).reshape(-1, 1, 3),
            rvec,
            t,
            self.camera.matrix,
            self.camera.dist_coeffs,
        )
        return np.asarray(px, np.float64).reshape(-1, 2)

    # -- rendering ---------------------------------------------------------------------

    def render(
        self,
        camera_position_m: tuple[float, float, float] | FloatArray,
        r_world_cam: FloatArray,
        *,
        effects: RenderEffects = NO_EFFECTS,
        velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw_rate_rad_s: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> Image:
        """The BGR uint8 image (``camera.height_px`` x ``camera.width_px``) the camera sees.

        ``camera_position_m`` is in the world frame (z = height above the floor);
        ``r_world_cam`` the camera-to-world rotation (OpenCV camera axes), e.g.
        :func:`bottom_camera_rotation_world`. ``velocity_m_s`` (world) and
        ``yaw_rate_rad_s`` drive the motion blur when ``effects.exposure_s`` > 0; ``rng``
        is needed for ``effects.noise_std`` > 0 (without one there is no noise).
        """
        c = np.asarray(camera_position_m, np.float64).reshape(3)
        r_wc = np.asarray(r_world_cam, np.float64)
        w, h = self._size
        if c[2] <= 1e-6:
            # At or below the floor (landed: the bottom camera sees the ground up close).
            img = np.empty((h, w, 3), np.uint8)
            img[:] = self.scene.floor_bgr
        else:
            h1 = self._plane_h(self._k1, c, r_wc)
            img = self._warp_floor(h1, (w, h))
            h_big = self._plane_h(self._k_big, c, r_wc)
            # In the scene's order: a later marker (a pad's nested one) lies on top.
            for layer in self._markers:
                self._draw_marker(img, layer, h_big, c, r_wc)
            self._paint_occluders(img, c, r_wc)
            img = self._apply_horizon(img, c, r_wc)
        if self._distort_maps is not None:
            img = np.asarray(
                cv2.remap(
                    img, *self._distort_maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
                ),
                np.uint8,
            )
        return self._effects(img, c, r_wc, effects, velocity_m_s, yaw_rate_rad_s, rng)

    def _level_for(
        self, layer: _Layer, h_world: FloatArray, at_world: FloatArray, *, magnify: bool = False
    ) -> int:
        """Pyramid level matched to the screen pixels of ``h_world`` at ``at_world``.

        By default the finest level whose texel is no larger than a screen pixel (the
        texture is minified by 1-2x: sharp, fine for the soft floor). With ``magnify`` the
        coarsest level whose texel is no smaller than a pixel (magnified by 1-2x): the
        bilinear ramp at each edge then spans at least one sample, so where an edge falls
        between samples does not move it (minified, a step is sampled as a step and the
        downsampled edge moves by up to 0.1 output px with its phase).
        """
        p = h_world @ np.array([at_world[0], at_world[1], 1.0])
        wz = float(p[2])
        coarsest = len(layer.levels) - 1
        if wz <= 1e-9:
            return coarsest
        # Screen pixels per metre there, from the homography's Jacobian.
        jac = (h_world[:2, :2] * wz - np.outer(p[:2], h_world[2, :2])) / (wz * wz)
        screen_ppm = math.sqrt(abs(float(np.linalg.det(jac))))
        if screen_ppm <= 0.0:
            return coarsest
        ratio = layer.ppm / screen_ppm
        if ratio <= 1.0:
            return 0
        # The small epsilon keeps an exact power of two on the level it names.
        log_ratio = math.log2(ratio)
        level = math.ceil(log_ratio - 1e-9) if magnify else math.floor(log_ratio + 1e-9)
        return max(0, min(level, coarsest))

    def _floor_level_point(self, h_world: FloatArray, size: tuple[int, int]) -> FloatArray:
        """The floor point seen at the bottom-centre... or centre of a region (for the level)."""
        w, h = size
        centre = np.linalg.solve(h_world, np.array([(w - 1) / 2.0, (h - 1) / 2.0, 1.0]))
        if centre[2] > 0 and abs(centre[2]) > 1e-12:
            return np.asarray(centre[:2] / centre[2], np.float64)
        bottom = np.linalg.solve(h_world, np.array([(w - 1) / 2.0, h - 1.0, 1.0]))
        return np.asarray(bottom[:2] / bottom[2], np.float64)

    def _warp_floor(self, h_world: FloatArray, size: tuple[int, int]) -> Image:
        layer = self._floor
        level = self._level_for(layer, h_world, self._floor_level_point(h_world, size))
        gray = cv2.warpPerspective(
            layer.levels[level],
            h_world @ layer.texture_to_world(level),
            size,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT_101,
        )
        # Warping the grey texture and tinting after costs half of warping a colour one;
        # the tint is affine, so the two differ by rounding only (1 grey level).
        return np.asarray(cv2.merge([cv2.LUT(gray, lut) for lut in self._floor_lut]), np.uint8)

    def _roi(
        self, corners_world: FloatArray, c: FloatArray, r_wc: FloatArray
    ) -> tuple[int, int, int, int] | None:
        """Output-pixel box (x0, y0, x1, y1) around a world polygon, if it is in front."""
        cam_pts = (corners_world - c) @ r_wc  # rows: (R^T (X - c))^T
        if np.any(cam_pts[:, 2] <= 1e-3):
            return None
        uv = cam_pts @ self._k1.T
        uv = uv[:, :2] / uv[:, 2:3]
        w, h = self._size
        x0 = max(0, math.floor(float(uv[:, 0].min())) - 1)
        y0 = max(0, math.floor(float(uv[:, 1].min())) - 1)
        x1 = min(w, math.ceil(float(uv[:, 0].max())) + 2)
        y1 = min(h, math.ceil(float(uv[:, 1].max())) + 2)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, y0, x1, y1

    def _draw_marker(
        self, img: Image, layer: _Layer, h_big: FloatArray, c: FloatArray, r_wc: FloatArray
    ) -> None:
        """Draw a marker over ``img``: its screen box rendered supersampled, averaged down
        and laid over what is there by the fraction of each pixel the marker covers."""
        roi = self._roi(layer.corners_world, c, r_wc)
        if roi is None:
            return
        x0, y0, x1, y1 = roi
        s = self.supersample
        size = (x1 - x0, y1 - y0)
        # Magnified, not minified: a minified step lands on the supersampled grid as a
        # step, and its downsampled position then depends on its phase (edges at yaw 0
        # moved by up to 0.12 px with the height; a blur after sampling cannot undo it).
        level = self._level_for(layer, h_big, layer.corners_world.mean(axis=0)[:2], magnify=True)
        # Two one-channel warps with a zero border: the marker's grey texture, which
        # becomes the marker premultiplied by its coverage, and an opaque (255) texture
        # of the same size, which becomes the coverage itself, interpolated alike; so the
        # outline is anti-aliased like every inner edge and only the marker is drawn at
        # the supersampled size. (One four-channel warp of both cost 1.8x the pair; a
        # transparent colour warp over an upsampled floor about 2x.)
        to_big = _translate(-s * x0, -s * y0) @ h_big @ layer.texture_to_world(level)
        size_big = (size[0] * s, size[1] * s)
        planes = [
            cv2.warpPerspective(
                texture,
                to_big,
                size_big,
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=0,
            )
            for texture in (layer.levels[level], layer.opaque[level])
        ]
        if s > 1:
            planes = [cv2.resize(p, size, interpolation=cv2.INTER_AREA) for p in planes]
        premultiplied, coverage = planes
        # The marker's own grey where it covers a pixel at all (0 where it does not).
        grey = np.asarray(cv2.divide(premultiplied, coverage, scale=255.0), np.uint8)
        region = img[y0:y1, x0:x1]  # a view: written in place
        cv2.copyTo(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), cv2.inRange(coverage, 255, 255), region)
        # Along the outline (a few thousand pixels) the floor shows through by 1 - coverage.
        edge = np.nonzero(cv2.inRange(coverage, 1, 254))
        if edge[0].size:
            alpha = coverage[edge].astype(np.float32)[:, None] * np.float32(1.0 / 255.0)
            mixed = region[edge] * (np.float32(1.0) - alpha) + grey[edge][:, None] * alpha
            region[edge] = np.clip(mixed + np.float32(0.5), 0, 255).astype(np.uint8)

    def _paint_occluders(self, img: Image, c: FloatArray, r_wc: FloatArray) -> None:
        for x_min, y_min, x_max, y_max in self.scene.occluders_m:
            corners = np.array(
                [[x_min, y_max, 0.0], [x_max, y_max, 0.0], [x_max, y_min, 0.0], [x_min, y_min, 0.0]]
            )
            cam_pts = (corners - c) @ r_wc
            if np.any(cam_pts[:, 2] <= 1e-3):
                continue
            uv = cam_pts @ self._k1.T
            uv = uv[:, :2] / uv[:, 2:3]
            # Clip to a sane range: fillConvexPoly works in int32 with 4 fractional bits.
            pts = np.round(np.clip(uv, -1e5, 1e5) * 16).astype(np.int32)
            cv2.fillConvexPoly(img, pts, self.scene.occluder_bgr, cv2.LINE_AA, shift=4)

    def _apply_horizon(self, img: Image, c: FloatArray, r_wc: FloatArray) -> Image:
        """Paint the sky where rays do not hit the floor (front camera)."""
        ray_row = (r_wc @ np.linalg.inv(self._k1))[2]  # world z of each pixel's ray
        if np.all(self._image_corners @ ray_row < -1e-3):
            return img  # every ray goes down: no horizon in view
        w, h = self._size
        xs = np.arange(w, dtype=np.float32)[None, :]
        ys = np.arange(h, dtype=np.float32)[:, None]
        dz = np.float32(ray_row[0]) * xs + np.float32(ray_row[1]) * ys + np.float32(ray_row[2])
        scale = float(np.hypot(ray_row[0], ray_row[1])) + 1e-12
        # About one pixel of soft edge to anti-alias the horizon.
        floor_w = np.clip(-dz / np.float32(scale) + 0.5, 0.0, 1.0)[..., None]
        sky = np.array(self.scene.sky_bgr, np.float32)
        out = img.astype(np.float32) * floor_w + sky * (1.0 - floor_w)
        return np.asarray(np.clip(out + 0.5, 0, 255), np.uint8)

    # -- effects -----------------------------------------------------------------------

    def _effects(
        self,
        img: Image,
        c: FloatArray,
        r_wc: FloatArray,
        effects: RenderEffects,
        velocity_m_s: tuple[float, float, float],
        yaw_rate_rad_s: float,
        rng: np.random.Generator | None,
    ) -> Image:
        out: NDArray[np.float32] | None = None
        if effects.gain != 1.0 or effects.offset != 0.0 or effects.light_gradient != 0.0:
            out = img.astype(np.float32) * np.float32(effects.gain) + np.float32(effects.offset)
            if effects.light_gradient != 0.0:
                h, w = img.shape[:2]
                xs = np.linspace(-0.5, 0.5, w, dtype=np.float32)[None, :]
                ys = np.linspace(-0.5, 0.5, h, dtype=np.float32)[:, None]
                d = (
                    np.float32(math.cos(effects.light_direction_rad)) * xs
                    + np.float32(math.sin(effects.light_direction_rad)) * ys
                )
                shade = np.float32(1.0) - np.float32(effects.light_gradient) * (d + np.float32(0.5))
                out = out * shade[..., None]
        if effects.exposure_s > 0.0:
            du, dv, rot_px = self.motion_blur_px(
                c, r_wc, velocity_m_s, yaw_rate_rad_s, effects.exposure_s
            )
            if math.hypot(du, dv) >= 0.5:
                out = _line_blur(img if out is None else out, du, dv)
            if rot_px >= 0.5:
                src = img.astype(np.float32) if out is None else out
                out = np.asarray(cv2.GaussianBlur(src, (0, 0), rot_px / 2.0), np.float32)
        if effects.noise_std > 0.0 and rng is not None:
            noise, sign = _noise_window(img.shape, rng)
            # One pass: image + std * noise, rounded and saturated to uint8 (the numpy
            # version, four full-image float temporaries, cost 3-4 ms a frame).
            return np.asarray(
                cv2.addWeighted(
                    img if out is None else out,
                    1.0,
                    noise,
                    sign * effects.noise_std,
                    0.0,
                    dtype=cv2.CV_8U,
                ),
                np.uint8,
            )
        if out is None:
            return img
        return np.asarray(np.clip(out + 0.5, 0, 255), np.uint8)

    def motion_blur_px(
        self,
        camera_position_m: tuple[float, float, float] | FloatArray,
        r_world_cam: FloatArray,
        velocity_m_s: tuple[float, float, float],
        yaw_rate_rad_s: float,
        exposure_s: float,
    ) -> tuple[float, float, float]:
        """Blur streak ``(du, dv)`` in pixels of the floor at the optical axis during one
        exposure, and the streak length of the yaw rotation a quarter-width off centre."""
        c = np.asarray(camera_position_m, np.float64).reshape(3)
        r_wc = np.asarray(r_world_cam, np.float64)
        axis_world = r_wc[:, 2]
        depth = c[2] / -axis_world[2] if axis_world[2] < -1e-3 and c[2] > 0 else 3.0
        v_cam = r_wc.T @ np.asarray(velocity_m_s, np.float64)
        # A camera moving by v sees the static floor move by -v.
        du = -self.camera.fx_px * float(v_cam[0]) / depth * exposure_s
        dv = -self.camera.fy_px * float(v_cam[1]) / depth * exposure_s
        rot_px = abs(yaw_rate_rad_s) * exposure_s * self.camera.width_px / 4.0
        return du, dv, rot_px


@functools.lru_cache(maxsize=2)
def _noise_bank(height_px: int, width_px: int, channels: int) -> NDArray[np.float32]:
    """Unit Gaussian noise, ``(4, height + 64, width + 64, channels)``, the same value in
    every channel (grey sensor noise on a colour image): built once per process and
    image size (about 20 ms, 14 MB for 640x360 BGR) and shared read-only."""
    grey = np.random.default_rng(0x5EED).standard_normal(
        (4, height_px + 64, width_px + 64), dtype=np.float32
    )
    bank = np.ascontiguousarray(np.repeat(grey[..., None], channels, axis=-1))
    bank.flags.writeable = False
    return bank


def _noise_window(
    shape: tuple[int, ...], rng: np.random.Generator
) -> tuple[NDArray[np.float32], float]:
    """Unit Gaussian noise for one frame of ``shape`` (h, w, channels), and its sign: a
    window at a random offset into a tile of the precomputed bank, negated half the time.

    Drawing 230 k normals per frame cost more than the rest of the render; windows at
    random offsets of a few larger tiles are as good for a sensor-noise model and still
    fully determined by ``rng``.
    """
    h, w = shape[:2]
    bank = _noise_bank(h, w, shape[2] if len(shape) > 2 else 1)
    k, dy, dx = (int(v) for v in rng.integers(0, (4, 64, 64)))
    window = bank[k, dy : dy + h, dx : dx + w]
    return (window if len(shape) > 2 else window[..., 0]), (1.0 if rng.integers(0, 2) else -1.0)


def _line_blur(img: Image | NDArray[np.float32], du: float, dv: float) -> NDArray[np.float32]:
    """Convolve with a line segment of (du, dv) pixels (bilinear splat of its samples);
    float32 out (a uint8 image is read as is, not converted first)."""
    length = math.hypot(du, dv)
    n = max(3, math.ceil(length) | 1)
    k = np.zeros((n, n), np.float32)
    centre = (n - 1) / 2.0
    steps = max(2, math.ceil(length * 4))
    for i in range(steps + 1):
        f = i / steps - 0.5
        x, y = centre + f * du, centre + f * dv
        xi, yi = math.floor(x), math.floor(y)
        fx, fy = x - xi, y - yi
        for yy, xx, wt in (
            (yi, xi, (1 - fx) * (1 - fy)),
            (yi, xi + 1, fx * (1 - fy)),
            (yi + 1, xi, (1 - fx) * fy),
            (yi + 1, xi + 1, fx * fy),
        ):
            if 0 <= yy < n and 0 <= xx < n:
                k[yy, xx] += wt
    k /= k.sum()
    return np.asarray(cv2.filter2D(img, cv2.CV_32F, k, borderType=cv2.BORDER_REPLICATE), np.float32)
