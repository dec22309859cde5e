"""The simulator: a fake AR.Drone 2.0 that any client can fly, and its pure models.

* :class:`Scenario` (``sim.scenario``): every knob of a simulated flight, seeded.
* :class:`FakeDrone` (``sim.fake_drone``): the server on the real ports (or ephemeral
  ones), with ground truth for tests; ``autoland sim`` runs it standalone.
* ``sim.dynamics``, ``sim.sensors``, ``sim.render``, ``sim.encoder``: the pure flight and
  sensor models, the camera renderer and the H.264/PaVE source; ``ardrone_autoland.bench``
  flies the ground station against them in virtual time without sockets.
* ``sim.faults``: the wire faults, one implementation for the fake drone and the bench.

The click options of a Scenario are CLI code: ``ardrone_autoland.cli.options``.

Names are imported lazily so that ``import ardrone_autoland.sim.dynamics`` does not pull
in OpenCV, PyAV and asyncio servers.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["FakeDrone", "Scenario", "Truth"]

_LAZY = {
    "FakeDrone": "ardrone_autoland.sim.fake_drone",
    "Truth": "ardrone_autoland.sim.fake_drone",
    "Scenario": "ardrone_autoland.sim.scenario",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
