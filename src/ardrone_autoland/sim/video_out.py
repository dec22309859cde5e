"""The fake drone's video side: render the true view, encode H.264, wrap it in PaVE.

Blocking and CPU-bound (OpenCV warps, libx264): the server runs :meth:`VideoPipeline.frame`
in its one video worker thread, never on the event loop. One pipeline per video
connection, so every new client starts with an IDR frame like on the real drone.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.sim.encoder import PaveVideoSource
from ardrone_autoland.sim.render import MarkerSpec, Renderer, Scene, ardrone2_front_camera
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.vision.camera import CameraModel

WIDTH_PX = 640
HEIGHT_PX = 360  # the 2.0 streams 640x360 (encoded as 640x368 macroblocks)


def scene_of(scenario: Scenario) -> Scene:
    """The rendered world of a scenario: its marker(s), occlusion and floor seed."""
    main = MarkerSpec(
        marker_id=scenario.marker_id,
        size_m=scenario.marker_size_m,
        dictionary=scenario.marker_dictionary,
    )
    markers = [main]
    if scenario.second_marker_id is not None:
        markers.append(
            MarkerSpec(
                marker_id=scenario.second_marker_id,
                size_m=scenario.second_marker_size_m,
                dictionary=scenario.marker_dictionary,
                center_m=scenario.second_marker_position_m,
                yaw_rad=scenario.second_marker_yaw_rad,
            )
        )
    occluders: tuple[tuple[float, float, float, float], ...] = ()
    if scenario.marker_occlusion > 0.0:
        # A sheet lying over the marker from its left edge (marker x < 0), covering that
        # fraction of the black square and the white border beyond it.
        h = scenario.marker_size_m / 2.0
        margin = main.white_border_m + 0.02
        x_max = -h + scenario.marker_occlusion * scenario.marker_size_m
        occluders = ((-h - margin, -h - margin, x_max, h + margin),)
    return Scene(markers=tuple(markers), floor_seed=scenario.seed, occluders_m=occluders)


class VideoPipeline:
    """Render -> H.264 -> PaVE for one video connection (not thread-safe: one thread)."""

    def __init__(self, scenario: Scenario, bottom_camera: CameraModel | None = None) -> None:
        self.scenario = scenario
        self.scene = scene_of(scenario)
        self._bottom_camera = bottom_camera or CameraModel.ardrone2_bottom()
        self._renderers: dict[bool, Renderer] = {}
        # A fresh encoder per connection: its first frame is an IDR with SPS and PPS.
        self._source = PaveVideoSource(
            WIDTH_PX, HEIGHT_PX, max(1, round(scenario.video_fps)), scenario.video_gop
        )
        self._rng = scenario.rng("camera")

    def _renderer(self, bottom: bool) -> Renderer:
        renderer = self._renderers.get(bottom)
        if renderer is None:
            camera = self._bottom_camera if bottom else ardrone2_front_camera()
            renderer = Renderer(camera, self.scene)
            self._renderers[bottom] = renderer
        return renderer

    def render(
        self,
        position_m: tuple[float, float, float],
        r_world_cam: NDArray[np.float64],
        bottom: bool,
        velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw_rate_rad_s: float = 0.0,
    ) -> NDArray[np.uint8]:
        return self._renderer(bottom).render(
            position_m,
            r_world_cam,
            effects=self.scenario.effects,
            velocity_m_s=velocity_m_s,
            yaw_rate_rad_s=yaw_rate_rad_s,
            rng=self._rng,
        )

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
