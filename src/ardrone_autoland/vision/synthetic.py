"""Rendered bottom-camera images of a marker (or pad) at a known pose, for tests and benches.

A plane-to-image homography warps a marker texture (with its white quiet zone, at the mip
level the view needs) onto a textured floor, rendered ``supersample`` times larger with a
half-pixel optical blur and averaged down so edges are anti-aliased like a real sensor's
(no phase-dependent edge shift); then optional lens blur, sensor noise and an
H.264 round trip (PyAV libx264, as the drone compresses its stream). Pixel centres follow
OpenCV (pixel (0, 0) centred at (0, 0)), so the rendered corners are where
``cv2.projectPoints`` puts them, to a small fraction of a pixel.

This is ground truth for vision tests; the fake drone has its own renderer in ``sim``.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import cv2
import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.geometry import camera_rotation_world
from ardrone_autoland.images import Image
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.markers import LandingPad, marker_bits

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class RenderEffects:
    """Image degradations: Gaussian blur sigma and noise sigma, in output pixels / levels."""

    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0
    h264: bool = False


def _texture(bits: NDArray[np.uint8], px_per_cell: int, quiet_cells: float) -> Image:
    cells = bits.shape[0]
    q = round(quiet_cells * px_per_cell)
    body = np.kron(bits * 255, np.ones((px_per_cell, px_per_cell), dtype=np.uint8))
    tex = np.full((cells * px_per_cell + 2 * q,) * 2, 255, dtype=np.uint8)
    tex[q : q + body.shape[0], q : q + body.shape[1]] = body
    return tex


def _floor_texture(rng: np.random.Generator, size_px: int) -> Image:
    # Blobs of several scales: a concrete-like floor with no straight edges, so nothing in
    # it looks like a marker but the detector still sees clutter.
    acc = np.zeros((size_px, size_px), dtype=np.float32)
    for scale, weight in ((8, 40.0), (32, 25.0), (128, 15.0)):
        n = max(2, size_px // scale)
        small = rng.normal(0.0, 1.0, (n, n)).astype(np.float32)
        up = cv2.resize(small, (size_px, size_px), interpolation=cv2.INTER_CUBIC)
        acc += weight * np.asarray(up, dtype=np.float32)
    floor: Image = np.clip(110.0 + acc, 0, 255).astype(np.uint8)
    return floor


class SyntheticCamera:
    """Renders views of a marker (or a pad) on a floor for a given camera pose."""

    def __init__(
        self,
        camera: CameraModel,
        *,
        marker_id: int = 7,
        marker_size_m: float = 0.13,
        dictionary: str = "ARUCO_ORIGINAL",
        pad: LandingPad | None = None,
        supersample: int = 2,
        floor_size_m: float = 4.0,
        seed: int = 0,
    ) -> None:
        self.camera = camera
        self.supersample = supersample
        rng = np.random.default_rng(seed)
        self._floor = _floor_texture(rng, 1024)
        self._floor_size_m = floor_size_m
        markers = (
            [(m.marker_id, m.size_m, m.center_xy_m) for m in pad.markers]
            if pad is not None
            else [(marker_id, marker_size_m, (0.0, 0.0))]
        )
        # Per marker: its bits, side and centre; textures are made on demand at the
        # resolution each view needs (a mip level): never minified, because sampling a
        # texture coarser than its texels aliases the edges off their true place.
        self._markers: list[tuple[NDArray[np.uint8], float, tuple[float, float]]] = [
            (marker_bits(dictionary, mid), size, (cx, cy)) for mid, size, (cx, cy) in markers
        ]
        self._textures: dict[tuple[int, int], Image] = {}
        # A pad is printed on one white sheet: (x_min, x_max, y_min, y_max) with margin.
        self._sheet: tuple[float, float, float, float] | None = None
        if pad is not None:
            x0, x1, y0, y1 = pad.extent_m()
            margin = min(m.size_m for m in pad.markers) / 2
            self._sheet = (x0 - margin, x1 + margin, y0 - margin, y1 + margin)
        self._h264: _H264RoundTrip | None = None

    def _homography(
        self,
        k: FloatArray,
        r_world_cam: FloatArray,
        position_m: FloatArray,
        m_per_texel: float,
        top_left_m: tuple[float, float],
    ) -> FloatArray:
        r_cw = np.asarray(r_world_cam).T
        t = -r_cw @ np.asarray(position_m, dtype=np.float64)
        plane = np.column_stack([r_cw[:, 0], r_cw[:, 1], t])
        x0, y1 = top_left_m
        a = np.array(
            [
                [m_per_texel, 0.0, x0 + 0.5 * m_per_texel],
                [0.0, -m_per_texel, y1 - 0.5 * m_per_texel],
                [0.0, 0.0, 1.0],
            ]
        )
        homography: NDArray[np.float64] = k @ plane @ a
        return homography

    @staticmethod
    def _cell_px(
        k: FloatArray,
        r_world_cam: FloatArray,
        pos: FloatArray,
        size_m: float,
        centre: tuple[float, float],
    ) -> float:
        """Longest projected side of the marker in (supersampled) pixels."""
        half = size_m / 2
        pts = np.array(
            [
                [centre[0] + sx * half, centre[1] + sy * half, 0.0]
                for sx, sy in ((-1, 1), (1, 1), (1, -1), (-1, -1))
            ]
        )
        cam_pts = (pts - pos) @ np.asarray(r_world_cam)  # R^T (P - C), row-wise
        z = np.maximum(cam_pts[:, 2], 1e-3)
        uv = (cam_pts[:, :2] / z[:, None]) * np.array([k[0, 0], k[1, 1]])
        return float(np.max(np.linalg.norm(uv - np.roll(uv, -1, axis=0), axis=1)))

    def render(
        self,
        r_world_cam: FloatArray,
        position_m: FloatArray | tuple[float, float, float],
        *,
        effects: RenderEffects | None = None,
        rng: np.random.Generator | None = None,
        with_marker: bool = True,
    ) -> Image:
        """A BGR image of the scene seen from the camera at ``position_m`` (marker frame)."""
        cam = self.camera
        s = self.supersample
        k = cam.matrix.copy()
        k[0, 0] *= s
        k[1, 1] *= s
        k[0, 2] = (cam.cx_px + 0.5) * s - 0.5
        k[1, 2] = (cam.cy_px + 0.5) * s - 0.5
        size = (cam.width_px * s, cam.height_px * s)
        pos = np.asarray(position_m, dtype=np.float64)
        floor_px = self._floor.shape[0]
        m_per_floor_texel = self._floor_size_m / floor_px
        half = self._floor_size_m / 2
        h_floor = self._homography(k, r_world_cam, pos, m_per_floor_texel, (-half, half))
        out = cv2.warpPerspective(
            self._floor, h_floor, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
        )
        if with_marker and self._sheet is not None:
            x0, x1, y0, y1 = self._sheet
            white = np.full((8, 8), 255, dtype=np.uint8)
            m_per = (x1 - x0) / 8
            h_sheet = self._homography(k, r_world_cam, pos, m_per, (x0, y1))
            h_sheet = h_sheet @ np.diag([1.0, (y1 - y0) / (x1 - x0), 1.0])
            cv2.warpPerspective(
                white,
                h_sheet,
                size,
                dst=out,
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_TRANSPARENT,
            )
        if with_marker:
            for index, (bits, size_m, (mx, my)) in enumerate(self._markers):
                cells = bits.shape[0]
                need = self._cell_px(k, r_world_cam, pos, size_m, (mx, my)) / cells
                # The largest power of two not above the need: magnified by 1 to 2, so the
                # bilinear ramp at each edge spans at least one sample (no aliasing).
                ppc = 4
                while ppc * 2 <= need and ppc < 256:
                    ppc *= 2
                tex = self._textures.get((index, ppc))
                if tex is None:
                    # One white cell of quiet zone (the rest of the sheet is white too).
                    tex = self._textures.setdefault((index, ppc), _texture(bits, ppc, 1.0))
                m_per_texel = size_m / (cells * ppc)
                half = tex.shape[0] * m_per_texel / 2
                top_left = (mx - half, my + half)
                h = self._homography(k, r_world_cam, pos, m_per_texel, top_left)
                cv2.warpPerspective(
                    tex,
                    h,
                    size,
                    dst=out,
                    flags=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_TRANSPARENT,
                )
        # A little optical blur before the pixel integration: a step blurred by sigma >=
        # half a sample is sampled without phase error (Poisson summation: ~exp(-2 pi^2 s^2)).
        out = cv2.GaussianBlur(out, (0, 0), 0.5 * s)
        if s > 1:
            out = cv2.resize(out, cam.size_px, interpolation=cv2.INTER_AREA)
        img: NDArray[np.float32] = np.asarray(out, dtype=np.float32)
        fx = effects or RenderEffects()
        if fx.blur_sigma_px > 0:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), fx.blur_sigma_px), dtype=np.float32)
        if fx.noise_sigma > 0:
            gen = rng if rng is not None else np.random.default_rng()
            img = img + gen.normal(0.0, fx.noise_sigma, img.shape).astype(np.float32)
        gray = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        bgr = np.asarray(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
        if fx.h264:
            if self._h264 is None:
                self._h264 = _H264RoundTrip(cam.width_px, cam.height_px)
            bgr = self._h264(bgr)
        return bgr

    def render_at(
        self,
        position_m: tuple[float, float, float],
        yaw_rad: float = 0.0,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
        **kwargs: object,
    ) -> Image:
        """:meth:`render` with the camera angles of :mod:`ardrone_autoland.geometry`."""
        r = camera_rotation_world(yaw_rad, roll_rad, pitch_rad)
        return self.render(r, position_m, **kwargs)  # type: ignore[arg-type]


class _H264RoundTrip:
    """Encode each frame with libx264 (no B-frames, zero latency) and decode it back."""

    def __init__(self, width: int, height: int, bit_rate: int = 2_000_000, fps: int = 30) -> None:
        import av  # only needed for this effect

        self._av = av
        enc = av.CodecContext.create("libx264", "w")
        enc.width, enc.height = width, height
        enc.pix_fmt = "yuv420p"
        enc.time_base = Fraction(1, fps)
        enc.framerate = Fraction(fps, 1)
        enc.bit_rate = bit_rate
        enc.gop_size = 15
        enc.options = {"tune": "zerolatency", "preset": "veryfast", "bframes": "0"}
        enc.open()
        self._enc = enc
        self._dec = av.CodecContext.create("h264", "r")
        self._pts = 0

    def __call__(self, bgr: Image) -> Image:
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(bgr), format="bgr24")
        frame = frame.reformat(format="yuv420p")
        frame.pts = self._pts
        self._pts += 1
        out: Image | None = None
        for packet in self._enc.encode(frame):
            for decoded in self._dec.decode(packet):
                out = np.asarray(decoded.to_ndarray(format="bgr24"), dtype=np.uint8)
        if out is None:  # zerolatency should never hold a frame back
            raise RuntimeError("H.264 encoder delayed a frame")
        return out
