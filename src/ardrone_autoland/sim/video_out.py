"""The fake drone's video side: render the true view, encode H.264, wrap it in PaVE.

Blocking and CPU-bound (OpenCV warps, libx264): the server runs :meth:`VideoPipeline.frame`
in its one video worker thread, never on the event loop. One pipeline per video
connection (a fresh encoder, so every new client starts with an IDR frame like on the
real drone), sharing one :class:`RendererCache` per scene so a reconnecting client does
not wait for the textures to be built again.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.h264.encode import H264Encoder
from ardrone_autoland.sim.camera_model import mounting_rotation, sensor_view, true_bottom_camera
from ardrone_autoland.sim.encoder import PaveVideoSource
from ardrone_autoland.sim.render import Renderer, Scene, ardrone2_front_camera
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.vision.camera import CameraModel

WIDTH_PX = 640
HEIGHT_PX = 360  # the 2.0 streams 640x360 (encoded as 640x368 macroblocks)


class RendererCache:
    """The renderers of one scene, built once (0.2-0.3 s of texture preparation each)
    and shared by the video connections that follow one another.

    Not thread-safe, like :class:`Renderer`: the fake drone uses it from its one video
    worker thread only.
    """

    def __init__(self, scene: Scene, bottom_camera: CameraModel | None = None) -> None:
        self.scene = scene
        self.bottom_camera = bottom_camera or CameraModel.ardrone2_bottom()
        self._renderers: dict[bool, Renderer] = {}

    @classmethod
    def for_scenario(
        cls, scenario: Scenario, calibrated: CameraModel | None = None
    ) -> RendererCache:
        """The scenario's scene through the bottom camera its drone really has: the
        ``calibrated`` one (the ground station's, by default the paper's) with the
        scenario's calibration error."""
        camera = calibrated or CameraModel.ardrone2_bottom()
        return cls(scenario.scene(), true_bottom_camera(scenario, camera))

    def get(self, bottom: bool) -> Renderer:
        renderer = self._renderers.get(bottom)
        if renderer is None:
            camera = self.bottom_camera if bottom else ardrone2_front_camera()
            renderer = Renderer(camera, self.scene)
            self._renderers[bottom] = renderer
        return renderer


class VideoPipeline:
    """Render -> H.264 -> PaVE for one video connection (not thread-safe: one thread).

    ``renderers`` lets successive connections share the scene's renderers (the server
    keeps one :class:`RendererCache`); without it the pipeline makes its own.
    """

    def __init__(
        self,
        scenario: Scenario,
        bottom_camera: CameraModel | None = None,
        *,
        renderers: RendererCache | None = None,
    ) -> None:
        self.scenario = scenario
        if renderers is None:
            renderers = RendererCache.for_scenario(scenario, bottom_camera)
        self.renderers = renderers
        self.scene = renderers.scene
        # A fresh encoder per connection: its first frame is an IDR with SPS and PPS.
        fps = max(1, round(scenario.video_fps))
        encoder = H264Encoder(
            WIDTH_PX,
            HEIGHT_PX,
            fps,
            scenario.video_gop,
            bitrate_kbps=scenario.video_bitrate_kbps or None,
            crf=scenario.video_crf,
        )
        self._source = PaveVideoSource(WIDTH_PX, HEIGHT_PX, fps, encoder=encoder)
        self._rng = scenario.rng("camera")
        self._mounting = mounting_rotation(scenario)

    def render(
        self,
        position_m: tuple[float, float, float],
        r_world_cam: NDArray[np.float64],
        bottom: bool,
        velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw_rate_rad_s: float = 0.0,
    ) -> NDArray[np.uint8]:
        if bottom and self._mounting is not None:
            r_world_cam = r_world_cam @ self._mounting
        image = self.renderers.get(bottom).render(
            position_m,
            r_world_cam,
            effects=self.scenario.effects,
            velocity_m_s=velocity_m_s,
            yaw_rate_rad_s=yaw_rate_rad_s,
            rng=self._rng,
        )
        return sensor_view(image, self.scenario, bottom)

    def frame(
        self,
        position_m: tuple[float, float, float],
        r_world_cam: NDArray[np.float64],
        bottom: bool,
        timestamp_ms: int,
        velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw_rate_rad_s: float = 0.0,
    ) -> bytes:
        """The PaVE bytes of the next frame (may be empty while the encoder buffers)."""
        image = self.render(position_m, r_world_cam, bottom, velocity_m_s, yaw_rate_rad_s)
        return b"".join(self._source.encode(image, timestamp_ms=timestamp_ms & 0xFFFFFFFF))
