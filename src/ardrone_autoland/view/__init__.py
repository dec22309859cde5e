"""The ground-station view: a local web page of what the drone sees and the landing thinks.

Optional (``pip install 'ardrone-autoland[view]'``, which brings aiohttp). The view is a
consumer of what the mission already reports, ``recorder`` records and ``on_update``,
so a recorded flight replays in the same page (see docs/view.md).

* :func:`start_live_view` for ``autoland fly --view``: a :class:`LiveView` whose
  ``recorder(inner)`` and ``on_update(inner)`` wrap the flight's own recorder and status
  line for :func:`ardrone_autoland.mission.run_landing`.
* :func:`start_replay_view` for ``autoland view flights/<date-time>``.
"""

from __future__ import annotations

import asyncio
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ardrone_autoland.config import LandingConfig
    from ardrone_autoland.mission import MissionUpdate, RecorderLike
    from ardrone_autoland.view.hub import ViewSink
    from ardrone_autoland.view.server import Action, ViewServer
    from ardrone_autoland.vision.camera import CameraModel

__all__ = [
    "LiveView",
    "ViewOptions",
    "missing_dependency",
    "start_live_view",
    "start_replay_view",
]

DEFAULT_PORT = 8765


@dataclass(frozen=True, slots=True)
class ViewOptions:
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    control: bool = False


def missing_dependency() -> str | None:
    """A sentence saying what to install when the view's server cannot be imported."""
    if importlib.util.find_spec("aiohttp") is None:
        return "the view needs aiohttp: pip install 'ardrone-autoland[view]'"
    return None


def camera_for(config: LandingConfig) -> CameraModel:
    """The camera the detector uses (``[camera] file`` or the paper's calibration)."""
    from ardrone_autoland.vision.camera import CameraModel, load_camera

    return load_camera(config.camera.file) if config.camera.file else CameraModel.ardrone2_bottom()


class LiveView:
    """A running live view: wrap the flight's recorder and status line with it."""

    def __init__(self, server: ViewServer, sink: ViewSink) -> None:
        self.server = server
        self.sink = sink
        self.final: dict[str, Any] | None = None

    @property
    def url(self) -> str:
        return self.server.url

    def recorder(self, inner: RecorderLike | None) -> RecorderLike:
        self.sink.inner = inner
        return self.sink

    def on_update(
        self, inner: Callable[[MissionUpdate], object] | None
    ) -> Callable[[MissionUpdate], None]:
        self.sink.on_update_inner = inner
        return self.sink.on_update

    async def close(self) -> None:
        await self.server.close(self.final)


async def start_live_view(
    config: LandingConfig,
    options: ViewOptions,
    *,
    on_command: Callable[[Action], object] | None = None,
    page_info: dict[str, Any] | None = None,
) -> LiveView:
    """Serve the live view; raises OSError when the address cannot be bound."""
    from ardrone_autoland.view.hub import LiveHub, ViewSink
    from ardrone_autoland.view.model import ViewModel
    from ardrone_autoland.view.server import ViewServer

    camera = await asyncio.to_thread(camera_for, config)
    hub = LiveHub(ViewModel(config, camera))
    sink = ViewSink(hub)
    server = ViewServer(
        host=options.host,
        port=options.port,
        hub=hub,
        control=options.control,
        on_command=on_command if options.control else None,
        record_event=sink.record,
        page_info={"marker_size_m": config.marker.marker_size_m, **(page_info or {})},
    )
    await server.start()
    return LiveView(server, sink)


async def start_replay_view(directory: str | Path, options: ViewOptions) -> ViewServer:
    """Read a flight folder (decoding its video) and serve it; the caller closes it."""
    from ardrone_autoland.config import config_from_dict
    from ardrone_autoland.recorder import read_flight
    from ardrone_autoland.view.model import ViewModel
    from ardrone_autoland.view.replay import load_replay
    from ardrone_autoland.view.server import ViewServer

    if options.control:
        raise ValueError("a recorded flight has no drone to command")
    flight = await asyncio.to_thread(read_flight, directory)
    header = flight.header
    config = config_from_dict(header.get("config") or {})
    model = ViewModel(config, await asyncio.to_thread(camera_for, config))
    data = await asyncio.to_thread(load_replay, flight, model)
    server = ViewServer(
        host=options.host,
        port=options.port,
        replay=data,
        page_info={"marker_size_m": config.marker.marker_size_m, "sim": bool(header.get("sim"))},
    )
    await server.start()
    return server
