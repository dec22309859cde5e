"""A Scenario: every knob of a simulated flight, and the click options that expose them.

One frozen value describes a run completely (start, marker, physics, sensors, protocol
rates, faults, seed), so the fake drone server, the socket-free harness and every CLI
(`autoland sim`, `autoland fly --sim`, `autoland bench`) simulate the same thing from the
same options. :func:`ardrone_autoland.cli.options.scenario_options` turns the fields into
click options, so a knob added here shows up in every command without touching them.

All randomness comes from ``seed`` through :meth:`Scenario.rng` (one independent
generator per named channel), so a run that does not depend on wall-clock scheduling (the
harness) repeats exactly, and the server's fault pattern per packet repeats too.
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ardrone_autoland.sim.dynamics import DynamicsParams
from ardrone_autoland.sim.render import DEFAULT_EFFECTS, MarkerSpec, RenderEffects, Scene
from ardrone_autoland.sim.sensors import SensorParams
from ardrone_autoland.vision.dictionaries import aruco_dictionary
from ardrone_autoland.vision.markers import LandingPad

# At 1 m the bottom camera sees about +-0.47 m across (320 px / fx 687.6); 2.5 m sideways
# keeps the marker out of view up to about 5 m.
OUT_OF_VIEW_OFFSET_M = 2.5
_DEFAULT_CRF = 23  # x264's own default, what the fake drone has always encoded with


def _knob(default: Any, help: str) -> Any:
    return field(default=default, metadata={"help": help})


@dataclass(frozen=True, slots=True)
class Scenario:
    """Everything that defines a simulated flight. Positions are in the world (marker) frame."""

    seed: int = _knob(0, "seed of every random draw (noise, faults, drift)")

    # --- start -----------------------------------------------------------------------
    start_position_m: tuple[float, float, float] = _knob(
        (0.25, -0.15, 0.0), "start position x y z in the marker frame (z: height)"
    )
    start_yaw_rad: float = _knob(0.3, "start world yaw (counter-clockwise about marker z)")
    start_airborne: bool = _knob(False, "start hovering at --start-altitude-m instead of landed")
    start_altitude_m: float = _knob(1.0, "hover height when starting airborne")
    start_battery_pct: float = _knob(100.0, "battery charge at the start (with battery sag)")
    marker_in_view: bool = _knob(
        True, f"False moves the start {OUT_OF_VIEW_OFFSET_M} m aside: marker not in view"
    )

    # --- marker(s) -------------------------------------------------------------------
    marker_id: int = _knob(0, "id of the landing marker")
    marker_size_m: float = _knob(0.13, "side of the marker's black square (13 cm in the paper)")
    marker_dictionary: str = _knob("ARUCO_ORIGINAL", "OpenCV ArUco dictionary name")
    marker_occlusion: float = _knob(0.0, "fraction of the marker covered (0..1), from one side")
    second_marker_id: int | None = _knob(None, "id of a distracting second marker (none: absent)")
    second_marker_position_m: tuple[float, float] = _knob(
        (0.6, 0.35), "second marker centre x y in the marker frame"
    )
    second_marker_size_m: float = _knob(0.13, "second marker size")
    second_marker_yaw_rad: float = _knob(0.6, "second marker rotation about world z")
    landing_pad: bool = _knob(
        False,
        "render the multi-marker landing pad (vision.LandingPad.default: the marker ringed "
        "by small ones) instead of the single marker",
    )
    pad_small_size_m: float = _knob(0.02, "with --landing-pad: side of the small markers")
    pad_first_small_id: int = _knob(100, "with --landing-pad: id of the first small marker")
    pad_nested: bool = _knob(
        False,
        "with --landing-pad: also draw the marker nested in the main marker's white cells "
        "(LandingPad.default(nested=True), autoland marker --pad --nested)",
    )

    # --- physics, sensors, image effects (their modules' parameter sets) -------------
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    effects: RenderEffects = field(default_factory=lambda: DEFAULT_EFFECTS)

    # --- protocol rates and watchdogs (firmware behaviour) ----------------------------
    navdata_demo_rate_hz: float = _knob(15.0, "navdata rate with general:navdata_demo TRUE")
    navdata_full_rate_hz: float = _knob(200.0, "navdata rate with general:navdata_demo FALSE")
    physics_rate_hz: float = _knob(200.0, "fixed physics step rate of the server")
    video_fps: float = _knob(30.0, "video frames per second")
    video_gop: int = _knob(15, "frames between IDR frames (2.0 firmware: 15)")
    camera_native_width_px: int = _knob(
        0, "bottom camera sensor width; the frame is reduced to it and upscaled (0: stream size)"
    )
    camera_native_height_px: int = _knob(
        0, "bottom camera sensor height (the 2.0: QVGA 320x240 streamed as 640x360; 0: stream)"
    )
    # The camera the renderer really has, against the calibration the ground station uses
    # (CameraModel.ardrone2_bottom, the paper's): what a calibration error looks like.
    camera_focal_error: float = _knob(
        0.0, "bottom camera's true focal length over the calibrated one, minus 1 (0.03: 3 % longer)"
    )
    camera_principal_point_offset_px: tuple[float, float] = _knob(
        (0.0, 0.0), "bottom camera's true principal point minus the calibrated one, x y"
    )
    camera_misalignment_rad: tuple[float, float] = _knob(
        (0.0, 0.0),
        "bottom camera's mounting error: rotation about the camera's x then y axis (a "
        "positive x angle moves the image down by about fx * angle px, a positive y left)",
    )
    video_crf: int = _knob(_DEFAULT_CRF, "x264 constant quality of the video (0-51, higher: worse)")
    video_bitrate_kbps: int = _knob(
        0,
        "x264 target bitrate instead of --video-crf (0: constant quality; the 2.0's "
        "video:max_bitrate is 4000)",
    )
    com_watchdog_s: float = _knob(0.05, "silence after which state bit 30 (com watchdog) is set")

    # --- faults: AT channel (client -> drone) ----------------------------------------
    at_latency_s: float = _knob(0.0, "extra one-way delay of AT datagrams")
    at_jitter_s: float = _knob(0.0, "uniform random extra AT delay, 0..jitter")
    at_loss: float = _knob(0.0, "probability an AT datagram is lost")

    # --- faults: navdata (drone -> client) -------------------------------------------
    navdata_latency_s: float = _knob(0.0, "extra one-way delay of navdata datagrams")
    navdata_jitter_s: float = _knob(0.0, "uniform random extra navdata delay, 0..jitter")
    navdata_loss: float = _knob(0.0, "probability a navdata datagram is lost")
    navdata_duplication: float = _knob(0.0, "probability a navdata datagram is sent twice")
    navdata_reorder: float = _knob(
        0.0, "probability a navdata datagram is held back and sent after the next one"
    )
    navdata_corruption: float = _knob(0.0, "probability one byte of a navdata datagram flips")

    # --- faults: video (drone -> client, TCP) ----------------------------------------
    video_latency_s: float = _knob(0.0, "extra delay of each video frame")
    video_jitter_s: float = _knob(0.0, "uniform random extra video delay, 0..jitter")
    video_latency_walk_std_s: float = _knob(
        0.0, "std of a random walk of the video latency within a flight (0: constant)"
    )
    video_latency_step_s: float = _knob(
        0.0, "largest random step of the video latency (redrawn in [0, step] at random times)"
    )
    video_stall_rate_hz: float = _knob(0.0, "mean rate of video stalls (no frames sent)")
    video_stall_s: float = _knob(0.5, "length of one video stall")
    video_disconnect_rate_hz: float = _knob(0.0, "mean rate at which the server drops video TCP")
    video_corruption: float = _knob(0.0, "probability one byte of a video packet flips")

    def __post_init__(self) -> None:
        for name in (
            "at_loss",
            "navdata_loss",
            "navdata_duplication",
            "navdata_reorder",
            "navdata_corruption",
            "video_corruption",
            "marker_occlusion",
        ):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {value}")
        for name in (
            "navdata_demo_rate_hz",
            "navdata_full_rate_hz",
            "physics_rate_hz",
            "video_fps",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be positive")
        if (self.camera_native_width_px > 0) != (self.camera_native_height_px > 0):
            raise ValueError("set both camera_native_width_px and camera_native_height_px")
        if not abs(self.camera_focal_error) < 0.5:  # NaN too
            raise ValueError(
                f"camera_focal_error must be a fraction within +-0.5, got {self.camera_focal_error}"
            )
        # A quarter of the stream's height: further off is another camera, not an error.
        if not all(abs(v) <= 90.0 for v in self.camera_principal_point_offset_px):
            raise ValueError(
                "camera_principal_point_offset_px must be within +-90 px, got "
                f"{self.camera_principal_point_offset_px}"
            )
        if not all(abs(v) <= 0.2 for v in self.camera_misalignment_rad):
            raise ValueError(
                "camera_misalignment_rad must be within +-0.2 rad, got "
                f"{self.camera_misalignment_rad}"
            )
        if not 0 <= self.video_crf <= 51:
            raise ValueError(f"video_crf must be in 0..51 (x264), got {self.video_crf}")
        if self.video_bitrate_kbps < 0:
            raise ValueError(
                f"video_bitrate_kbps must not be negative, got {self.video_bitrate_kbps}"
            )
        if self.video_bitrate_kbps > 0 and self.video_crf != _DEFAULT_CRF:
            raise ValueError("video_crf does nothing with a video_bitrate_kbps: give one of them")
        if self.landing_pad:
            pad = self.pad()
            assert pad is not None
            known = aruco_dictionary(self.marker_dictionary).bytesList.shape[0]
            if max(pad.ids) >= known:
                raise ValueError(
                    f"landing pad ids up to {max(pad.ids)} do not fit {self.marker_dictionary}"
                    f" (0..{known - 1}): choose another --pad-first-small-id"
                )
            if len(set(pad.ids)) != len(pad.ids):
                raise ValueError(f"marker id {self.marker_id} is also a small pad marker's id")
            if self.second_marker_id is not None and self.second_marker_id in pad.ids:
                raise ValueError(f"second marker id {self.second_marker_id} is on the pad")

    def pad(self) -> LandingPad | None:
        """The landing pad drawn around the marker (None without ``landing_pad``).

        The layout the vision side detects: ``LandingPad.default`` with this scenario's
        marker as the main one, as ``autoland marker --pad [--nested]`` prints it.
        """
        if not self.landing_pad:
            return None
        # The dictionary matters only to the nested marker: it sits in the main marker's
        # white cells, which depend on the code.
        return LandingPad.default(
            main_id=self.marker_id,
            main_size_m=self.marker_size_m,
            small_size_m=self.pad_small_size_m,
            first_small_id=self.pad_first_small_id,
            nested=self.pad_nested,
            dictionary=self.marker_dictionary,
        )

    def scene(self) -> Scene:
        """The rendered world: the marker (or the pad), the decoy, occlusion, floor seed."""
        main = MarkerSpec(
            marker_id=self.marker_id,
            size_m=self.marker_size_m,
            dictionary=self.marker_dictionary,
        )
        markers = [main]
        pad = self.pad()
        if pad is not None:
            # One printed sheet: the main marker's white border is the sheet, wide enough
            # for the ring plus half a small marker of margin (vision.synthetic does the
            # same); the small markers are drawn on it with no border of their own.
            x0, x1, y0, y1 = pad.extent_m()
            half_extent_m = max(-x0, x1, -y0, y1)
            margin_m = min(m.size_m for m in pad.markers) / 2
            main = replace(main, white_border_m=half_extent_m - main.size_m / 2 + margin_m)
            markers = [main]
            markers += [
                MarkerSpec(
                    marker_id=m.marker_id,
                    size_m=m.size_m,
                    dictionary=self.marker_dictionary,
                    center_m=m.center_xy_m,
                    white_border_m=0.0,
                )
                for m in pad.markers[1:]
            ]
        if self.second_marker_id is not None:
            markers.append(
                MarkerSpec(
                    marker_id=self.second_marker_id,
                    size_m=self.second_marker_size_m,
                    dictionary=self.marker_dictionary,
                    center_m=self.second_marker_position_m,
                    yaw_rad=self.second_marker_yaw_rad,
                )
            )
        occluders: tuple[tuple[float, float, float, float], ...] = ()
        if self.marker_occlusion > 0.0:
            # A sheet lying over the marker from its left edge (marker x < 0), covering that
            # fraction of the black square and the white border beyond it.
            h = self.marker_size_m / 2.0
            margin = main.white_border_m + 0.02
            x_max = -h + self.marker_occlusion * self.marker_size_m
            occluders = ((-h - margin, -h - margin, x_max, h + margin),)
        return Scene(markers=tuple(markers), floor_seed=self.seed, occluders_m=occluders)

    def start_position(self) -> tuple[float, float, float]:
        """Where the drone really starts: ``start_position_m``, moved aside if out of view."""
        x, y, z = self.start_position_m
        if not self.marker_in_view:
            x += OUT_OF_VIEW_OFFSET_M
        if self.start_airborne:
            z = max(z, self.start_altitude_m)
        return (x, y, z)

    def rng(self, channel: str) -> np.random.Generator:
        """An independent generator per named channel ("dynamics", "navdata", ...).

        Separate streams keep one channel's draws from shifting another's when, say,
        the video client connects a little later in one run than in another.
        """
        key = zlib.crc32(channel.encode())
        return np.random.default_rng(np.random.SeedSequence([self.seed, key]))


def replace_paths(obj: Any, values: dict[tuple[str, ...], Any]) -> Any:
    """``obj`` (nested frozen dataclasses) with the fields at ``values``' paths replaced
    (``("dynamics", "wind_m_s")``); a tuple value takes the element types of the old one."""
    direct = {p[0]: v for p, v in values.items() if len(p) == 1}
    groups: dict[str, dict[tuple[str, ...], Any]] = {}
    for p, v in values.items():
        if len(p) > 1:
            groups.setdefault(p[0], {})[p[1:]] = v
    for name, sub in groups.items():
        direct[name] = replace_paths(getattr(obj, name), sub)
    for name, v in list(direct.items()):
        current = getattr(obj, name)
        if isinstance(current, tuple) and isinstance(v, tuple):
            direct[name] = tuple(type(c)(x) for c, x in zip(current, v, strict=True))
    return dataclasses.replace(obj, **direct) if direct else obj
