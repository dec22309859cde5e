"""ardrone_autoland: precision landing of a Parrot AR.Drone 2.0 on an ArUco marker.

The public names are imported lazily so that ``import ardrone_autoland`` stays cheap and
pulls in OpenCV or PyAV only when you use something that needs them.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> defining module
_EXPORTS: dict[str, str] = {
    "ArdroneError": "ardrone_autoland.errors",
    "ProtocolError": "ardrone_autoland.errors",
    "NavdataError": "ardrone_autoland.errors",
    "PaveError": "ardrone_autoland.errors",
    "AtCommandError": "ardrone_autoland.errors",
    "LinkLostError": "ardrone_autoland.errors",
    "MissionAborted": "ardrone_autoland.errors",
    "ConfigHandshakeError": "ardrone_autoland.errors",
    "StreamClosedError": "ardrone_autoland.errors",
    "Drone": "ardrone_autoland.drone",
    "DroneStats": "ardrone_autoland.drone",
    "NavdataSample": "ardrone_autoland.transport.navdata",
    "VideoFrame": "ardrone_autoland.transport.video",
    "CommandRefusedError": "ardrone_autoland.errors",
    "ConfigError": "ardrone_autoland.errors",
    "CameraModel": "ardrone_autoland.vision.camera",
    "MarkerDetector": "ardrone_autoland.vision.markers",
    "MarkerObservation": "ardrone_autoland.vision.markers",
    "LandingPad": "ardrone_autoland.vision.markers",
    "Command": "ardrone_autoland.control.types",
    "Observation": "ardrone_autoland.control.types",
    "Phase": "ardrone_autoland.control.types",
    "ControllerConfig": "ardrone_autoland.control.phases",
    "ControllerState": "ardrone_autoland.control.phases",
    "step": "ardrone_autoland.control.step",
    "run_landing": "ardrone_autoland.mission",
    "GroundStation": "ardrone_autoland.groundstation",
    "MissionUpdate": "ardrone_autoland.mission",
    "LandingResult": "ardrone_autoland.mission",
    "LandingDrone": "ardrone_autoland.mission",
    "Detector": "ardrone_autoland.mission",
    "Controller": "ardrone_autoland.mission",
    "LandingConfig": "ardrone_autoland.config",
    "load_config": "ardrone_autoland.config",
    "FlightRecorder": "ardrone_autoland.recorder",
    "read_flight": "ardrone_autoland.recorder",
    "FakeDrone": "ardrone_autoland.sim.fake_drone",
    "Scenario": "ardrone_autoland.sim.scenario",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module_name = _EXPORTS.get(name)
    if module_name is None:
        raise AttributeError(f"module 'ardrone_autoland' has no attribute {name!r}")
    value = getattr(importlib.import_module(module_name), name)
    globals()[name] = value
    return value
