"""The landing configuration: one TOML file for every tunable.

The file's tables mirror frozen dataclasses: the mission, marker, camera, recorder and
detector sections defined here, and the controller and estimator parameters of
``control`` and ``estimation``. Nothing is listed twice: the reader and the
``--print-config`` writer walk :func:`dataclasses.fields` of those classes, so a field
added to one is configurable the moment it exists. The comment printed beside each key is
the field's ``doc`` metadata (:func:`setting`).

Every value is checked when the config is built (:func:`validate_config`, run by
``LandingConfig`` itself): unknown keys and bad values raise
:class:`~ardrone_autoland.errors.ConfigError` naming the dotted key
(``controller.yaw_pid.kp: expected a number, got 'fast'``,
``mission.tick_hz: must be positive, got 0.0``), before anything connects to a drone.
"""

from __future__ import annotations

import ast
import dataclasses
import enum
import functools
import inspect
import math
import tomllib
import types
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from ardrone_autoland.control import ControllerConfig
from ardrone_autoland.errors import CameraFileError, ConfigError
from ardrone_autoland.estimation import EstimatorParams

if TYPE_CHECKING:
    from ardrone_autoland.vision.camera import CameraModel
    from ardrone_autoland.vision.markers import LandingPad, MarkerDetector

# Field-name suffixes whose values are durations, rates, sizes or percentages: negative
# values are always a typo and would make the mission misbehave silently.
_NON_NEGATIVE_SUFFIXES = ("_s", "_hz", "_pct", "_px", "size_m")
# ... but velocities end in "_s" too, and may have either sign.
_SIGNED_SUFFIXES = ("_m_s", "_rad_s")


def setting(default: Any, doc: str) -> Any:
    """A config field with its documentation (printed by ``--print-config``)."""
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True, slots=True)
class MissionConfig:
    """How the mission runner drives the drone around the pure controller."""

    tick_hz: float = setting(
        30.0, "The controller runs at this fixed rate, and once more on every new video frame."
    )
    min_battery_pct: float = setting(
        20.0, "Refuse to take off below this battery level (the drone itself cuts at about 10 %)."
    )
    navdata_timeout_s: float = setting(
        1.0,
        "No valid navdata for this long: the link is lost. The landing stops (land is sent\n"
        "in case commands still arrive) and the drone's own watchdog hovers and lands it.\n"
        "The one link timeout: the controller's link watchdog uses this value too.",
    )
    video_stall_s: float = setting(
        1.0, "No video frame for this long: hover in place and wait for the stream to come back."
    )
    video_abort_s: float = setting(
        5.0, "Video still silent after this long: abort the landing and land where we are."
    )
    video_latency_s: float = setting(
        0.1,
        "Delay from image capture to reception that the fastest frame still had (encoding,\n"
        "Wi-Fi, decoding); the PaVE timestamps give the extra delay of each slower frame.",
    )
    measure_video_latency: bool = setting(
        True,
        "Measure that base latency in flight, from the marker fixes against the navdata\n"
        "velocities (estimation/latency.py), and use the measurement once the drone has\n"
        "moved enough to tell; video_latency_s is the value until then\n"
        "(benchmarks/bench_latency.py, docs/tuning.md).",
    )
    measure_camera_tilt: bool = setting(
        True,
        "Measure the error of the camera tilt the IMU gives (a flat trim on a floor that\n"
        "was not level, a camera mounted a little tilted) against the marker's free pose,\n"
        "and correct the tilt the detector fixes by it (estimation/tilt.py). Uncorrected,\n"
        "every fix is off by the height times that error.",
    )
    measure_command_latency: bool = setting(
        True,
        "Measure the drone's response to our own commands in flight: the delay from a\n"
        "PCMD to the attitude it asks for in the navdata, and the attitude lag\n"
        "(estimation/response.py). The controller then limits its velocity-loop gains to\n"
        "what that delay allows (controller.gain_margin) and leads its landing point by it.",
    )
    preflight_video_frames: int = setting(
        5,
        "Before take-off, decoded frames from the bottom camera must flow: at least this\n"
        "many, at preflight_video_min_fps or faster, within preflight_video_timeout_s;\n"
        "otherwise the take-off is refused (a drone found flying lands).",
    )
    preflight_video_min_fps: float = setting(5.0, "See preflight_video_frames.")
    preflight_video_timeout_s: float = setting(5.0, "See preflight_video_frames.")
    takeoff_timeout_s: float = setting(
        10.0, "Waiting for the drone to report flying after the takeoff command."
    )
    land_timeout_s: float = setting(
        10.0, "Waiting for the drone to report landed after the land command."
    )
    mission_timeout_s: float = setting(
        90.0, "The whole landing (from takeoff) must finish within this time."
    )
    flat_trim: bool = setting(
        True, "Flat trim on the ground before takeoff (the drone must stand on a level floor)."
    )
    target_m: tuple[float, float] = setting(
        (0.0, 0.0),
        "Approximate marker position relative to the take-off point, metres, in the drone's\n"
        "heading frame at take-off: (forward, right).",
    )


@dataclass(frozen=True, slots=True)
class MarkerConfig:
    """The landing marker."""

    marker_id: int = setting(
        -1, "Only this marker id is landed on; -1 accepts any id of the dictionary."
    )
    marker_size_m: float = setting(
        0.13, "Side of the black square, metres (the paper's marker: 13 cm)."
    )
    dictionary: str = setting(
        "ARUCO_ORIGINAL",
        "OpenCV predefined dictionary name (ARUCO_ORIGINAL, 4X4_50, APRILTAG_36h11, ...) or\n"
        "the path of an OpenCV dictionary YAML file (nmarkers, markersize, marker_0, ...).",
    )
    min_quality: float = setting(
        0.0, "Detections of a lower quality (0..1: partly hidden, blurred) are not fused."
    )
    pad: Literal["none", "ring", "nested"] = setting(
        "none",
        'A landing pad around the marker (autoland marker --pad): "none", "ring" (small\n'
        "markers around it: a pose down to about 0.22 m, where the 13 cm marker no longer\n"
        'fits the image) or "nested" (the ring plus one inside the main marker: down to about\n'
        "0.16 m). The pad's main marker is marker_id, which a pad therefore needs.",
    )
    pad_small_size_m: float = setting(
        0.02, "With a pad: side of the small markers, metres (vision.LandingPad.default's default)."
    )
    pad_first_small_id: int = setting(
        100, "With a pad: id of the first small marker; the others follow it clockwise."
    )


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """The bottom camera's intrinsics."""

    file: str = setting(
        "",
        "OpenCV or ROS calibration YAML; empty = the paper's AR.Drone 2.0 bottom camera.\n"
        "Its image size must be the stream's (640x360 for the bottom camera).",
    )


@dataclass(frozen=True, slots=True)
class RecorderConfig:
    """What the flight recorder writes."""

    video: bool = setting(
        True, "Write video.mp4 (fragmented: readable up to a crash) beside flight.jsonl."
    )
    draw_detection: bool = setting(
        True, "Draw the detected marker and its pose on the recorded video."
    )


@dataclass(frozen=True, slots=True)
class VisionConfig:
    """Marker detection and pose options (the keyword arguments of vision.MarkerDetector)."""

    method: Literal["ippe_square", "epnp"] = setting(
        "ippe_square", 'Pose from the four corners: "ippe_square" (planar) or "epnp".'
    )
    max_reprojection_error_px: float = setting(
        1.5, "A pose whose corners reproject worse than this is marked unreliable."
    )
    reject_reprojection_error_px: float = setting(
        5.0, "A pose whose corners reproject worse than this is dropped."
    )
    min_size_px: float = setting(
        20.0, "Markers smaller than this in the image (side, px) are marked unreliable."
    )
    corner_refinement_win_px: int = setting(5, "Half-window of OpenCV's corner refinement, pixels.")
    corner_refinement: Literal["edges", "subpix", "none"] = setting(
        "edges", 'Corner refinement: "edges" (line fits), "subpix" (OpenCV) or "none".'
    )
    corner_noise_px: float = setting(
        0.1, "Corner noise (1 sigma, px) at corner_noise_cell_px pixels per code cell."
    )
    corner_noise_cell_px: float = setting(
        2.5, "Cell size at which the corner noise is corner_noise_px; it grows as 1/size^3."
    )
    pad_accuracy_m: float = setting(
        0.01, "A pad pose on the small markers alone must be this good (3 sigma) to count."
    )
    fast_threshold_window_px: int = setting(
        7,
        "The first, fast detection pass thresholds with this one window (odd, px); the full\n"
        "multi-window pass runs only when it finds nothing wanted. 0 = always the full pass.",
    )
    ambiguity_ratio: float = setting(
        4.0,
        "Without a prior, a planar pose is chosen only when the other IPPE solution\n"
        "reprojects this many times worse; else the fix is reported ambiguous.",
    )
    prior_max_age_frames: int = setting(
        15, "The previous pose of a marker resolves the planar ambiguity for this many frames."
    )
    search_window: bool = setting(
        True,
        "Look for the last frame's markers near where they were first (the same corners as\n"
        "the whole frame; the whole frame when they are not all found there).",
    )
    full_frame_every_frames: int = setting(
        15,
        "With marker_id -1, search the whole frame at least this often (a marker of\n"
        "another id appearing elsewhere is reported at most this many frames late).",
    )


@dataclass(frozen=True, slots=True)
class LandingConfig:
    """Every tunable of a landing, one table per section of the TOML file.

    Building one validates it (:func:`validate_config`): a bad value raises ConfigError.
    """

    mission: MissionConfig = field(default_factory=MissionConfig)
    marker: MarkerConfig = field(default_factory=MarkerConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    controller: ControllerConfig = field(default_factory=ControllerConfig)

    def __post_init__(self) -> None:
        validate_config(self)


def detector_kwargs(config: LandingConfig) -> dict[str, Any]:
    """The ``[vision]`` table as keyword arguments for ``vision.MarkerDetector``."""
    return {f.name: getattr(config.vision, f.name) for f in dataclasses.fields(VisionConfig)}


def make_detector(config: LandingConfig, camera: CameraModel | None = None) -> MarkerDetector:
    """The marker detector the config describes: camera (``camera`` or the file, default
    the paper's), marker id, size, dictionary, landing pad and the ``[vision]`` options.

    Raises ConfigError for a camera file or a pad that cannot be used.
    """
    from ardrone_autoland.vision import MarkerDetector

    marker = config.marker
    return MarkerDetector(
        camera if camera is not None else load_camera_of(config),
        marker_size_m=marker.marker_size_m,
        dictionary=marker.dictionary,
        marker_id=None if marker.marker_id < 0 else marker.marker_id,
        pad=landing_pad(config),
        **detector_kwargs(config),
    )


def load_camera_of(config: LandingConfig) -> CameraModel:
    """The camera model of ``[camera] file`` (the paper's bottom camera when empty).

    A file that is missing or malformed raises ConfigError on ``camera.file``: call this
    before connecting, so a bad calibration stops the command before any socket opens.
    """
    from ardrone_autoland.vision.camera import CameraModel, load_camera

    if not config.camera.file:
        return CameraModel.ardrone2_bottom()
    try:
        return load_camera(config.camera.file)
    except CameraFileError as exc:
        raise ConfigError("camera.file", str(exc)) from exc


def camera_stream_mismatch(camera: CameraModel, width_px: int, height_px: int) -> str | None:
    """Why ``camera``'s calibration does not fit a ``width_px`` x ``height_px`` stream, or
    None when it does (see :func:`calibration_size_mismatch`)."""
    return calibration_size_mismatch((camera.width_px, camera.height_px), width_px, height_px)


def calibration_size_mismatch(
    calibration_px: tuple[int, int], width_px: int, height_px: int
) -> str | None:
    """Why a calibration of ``calibration_px`` does not describe the stream's frames, or
    None when it does: the same size, the same size padded to whole 16-px macroblocks
    (the 2.0's 640x368), or a scaled copy with the same aspect ratio (the detector scales
    the intrinsics). Intrinsics are in pixels of the calibrated image: a 640x480
    calibration on the 640x360 bottom stream puts every pose off. The ground station
    checks the first decoded frame and refuses to take off on a message.
    """
    (cw, ch), fw, fh = calibration_px, int(width_px), int(height_px)
    if (cw, ch) == (fw, fh):
        return None
    if fw == cw and ch < fh < ch + 16 and fh % 16 == 0:
        return None
    if cw > 0 and ch > 0 and abs(fw / cw - fh / ch) <= 0.01 * fw / cw:
        return None
    return (
        f"the calibration is for {cw}x{ch} images but the video stream is {fw}x{fh}: "
        "calibrate this camera at the stream's size (autoland calibrate --from-drone)"
    )


def landing_pad(config: LandingConfig) -> LandingPad | None:
    """The ``[marker]`` pad as a ``vision.LandingPad`` (None for ``pad = "none"``).

    The layout itself is ``LandingPad.default``'s, the one ``autoland marker --pad`` prints
    and the simulator renders; the config only chooses its parameters. Raises
    :class:`ConfigError` when the pad cannot be built (no main marker id, ids that do not
    fit the dictionary or collide).
    """
    marker = config.marker
    if marker.pad == "none":
        return None
    from ardrone_autoland.vision.dictionaries import aruco_dictionary
    from ardrone_autoland.vision.markers import LandingPad

    if marker.marker_id < 0:
        raise ConfigError(
            "marker.marker_id", f"a landing pad ({marker.pad!r}) needs its main marker's id"
        )
    try:
        pad = LandingPad.default(
            main_id=marker.marker_id,
            main_size_m=marker.marker_size_m,
            small_size_m=marker.pad_small_size_m,
            first_small_id=marker.pad_first_small_id,
            nested=marker.pad == "nested",
            dictionary=marker.dictionary,
        )
        known = int(aruco_dictionary(marker.dictionary).bytesList.shape[0])
    except ValueError as exc:
        raise ConfigError("marker.pad", str(exc)) from exc
    if max(pad.ids) >= known:
        raise ConfigError(
            "marker.pad_first_small_id",
            f"pad ids up to {max(pad.ids)} do not fit {marker.dictionary} (0..{known - 1})",
        )
    if len(set(pad.ids)) != len(pad.ids):
        raise ConfigError(
            "marker.pad_first_small_id",
            f"marker id {marker.marker_id} is also one of the pad's small marker ids",
        )
    return pad


# -------------------------------------------------------------------------- validation

# Positions, heights and distances beyond this are typos (1e300), not landings.
_MAX_DISTANCE_M = 100.0
# PCMD roll/pitch/gaz/yaw are fractions of the firmware's limits (control:euler_angle_max,
# control:control_vz_max, ...): 1 is the most the drone accepts.
_PCMD_LIMIT = 1.0

# A check returns None when the value is fine, else why it is not.
_Check = Callable[[Any], str | None]


def _positive(value: float) -> str | None:
    return None if value > 0 else f"must be positive, got {value!r}"


def _non_negative(value: float) -> str | None:
    return None if value >= 0 else f"must not be negative, got {value!r}"


def _fraction(value: float) -> str | None:
    return None if 0.0 <= value <= 1.0 else f"must be between 0 and 1, got {value!r}"


def _pcmd(value: float) -> str | None:
    if 0.0 < value <= _PCMD_LIMIT:
        return None
    return (
        f"must be in (0, {_PCMD_LIMIT:g}] (a fraction of the firmware's limit, "
        f"control:euler_angle_max for a tilt), got {value!r}"
    )


def _distance(value: float) -> str | None:
    if abs(value) <= _MAX_DISTANCE_M:
        return None
    return f"must be within +-{_MAX_DISTANCE_M:g} m, got {value!r}"


def _each(check: _Check) -> _Check:
    def run(values: tuple[float, ...]) -> str | None:
        for i, v in enumerate(values):
            why = check(v)
            if why is not None:
                return f"[{i}] {why}"
        return None

    return run


# Rules per leaf name, by the last part of the dotted key (``kp`` matches every PID's),
# or by the whole dotted key. Names not listed get the sign rule of their unit suffix.
_RULES_BY_NAME: dict[str, _Check] = {
    "kp": _non_negative,
    "ki": _non_negative,
    "kd": _non_negative,
    "output_limit": _positive,
    "integral_limit": _non_negative,
    "k_velocity": _positive,
    "k_time": _positive,
    "max_speed_m_s": _positive,
    "min_speed_m_s": _non_negative,
    "settle_speed_m_s": _positive,
    "hold_kp": _non_negative,
    "model_hover_gain_per_s": _positive,
    "trim_refit_rad": _non_negative,
    "gate_max_speed_m_s": _non_negative,
    "hold_velocity_kp": _non_negative,
    "hold_max_speed_m_s": _positive,
    "wind_center_speed_m_s": _positive,
    "velocity_ff": _non_negative,
    "velocity_kp": _non_negative,
    "velocity_ki": _non_negative,
    "velocity_integral_limit": _non_negative,
    "max_tilt": _pcmd,
    "blind_descent_gaz": _pcmd,
    "min_descent_gaz": _fraction,
    "max_slots": _positive,
    "sonar_weight": _fraction,
    "yaw_offset_gain": _fraction,
    "max_innovation_m": _positive,
    "sonar_jump_m": _positive,
    "flow_bias_gain": _fraction,
    "flow_bias_min_fixes": _positive,
    "flow_bias_max_speed_m_s": _positive,
    "flow_bias_limit_m_s": _non_negative,
    # 0 turns the latency limit off; a negative margin would flip the velocity gains.
    "gain_margin": _non_negative,
    # Negative would cut the motors above the touchdown height.
    "ground_cut_margin_m": _non_negative,
    "min_quality": _fraction,
    "pad_accuracy_m": _positive,
    "corner_refinement_win_px": _positive,
    "full_frame_every_frames": _positive,
    "max_reprojection_error_px": _positive,
    "reject_reprojection_error_px": _positive,
    "corner_noise_cell_px": _positive,
    "process_noise": _each(_non_negative),
    "navdata_noise": _each(_positive),
    "vision_noise": _each(_positive),
    "initial_position_var_m2": _non_negative,
    "initial_velocity_var": _non_negative,
    "flow_bias_var": _non_negative,
    "accel_bias_var": _non_negative,
    "flow_bias_noise": _non_negative,
    "accel_bias_noise": _non_negative,
    "biased_position_noise": _non_negative,
    # 0 = the bias states never learn; a negative one would learn as if it were positive.
    "bias_learn_max_std_m": _non_negative,
    "marker_size_m": _positive,
    "pad_small_size_m": _positive,
    "pad_first_small_id": _non_negative,
    "target_m": _each(_distance),
}
# Durations and rates that must be more than zero (a zero timeout fires at once, a zero
# rate never ticks); other durations only must not be negative.
_POSITIVE_KEYS = (
    "mission.tick_hz",
    "mission.navdata_timeout_s",
    "mission.video_stall_s",
    "mission.video_abort_s",
    "mission.takeoff_timeout_s",
    "mission.mission_timeout_s",
    "mission.preflight_video_frames",
    "mission.preflight_video_min_fps",
    "mission.preflight_video_timeout_s",
    "controller.link_timeout_s",
    "controller.timeout_s",
    "controller.marker_fresh_s",
    "controller.marker_lost_s",
    "controller.search_leg_s",
    "controller.search_timeout_s",
    "controller.touchdown_altitude_m",
    "controller.search_altitude_m",
    "controller.center_tolerance_m",
    "controller.recenter_tolerance_m",
    "controller.align_tolerance_rad",
    "controller.arrive_radius_m",
    "controller.slicing.max_slot_s",
    "controller.slicing.max_halt_s",
    "estimator.history_s",
    "estimator.flow_bias_window_s",
)
# Heights and distances of the controller: positive ones checked above, all bounded.
_BOUNDED_SUFFIXES = ("_m",)


def validate_config(config: LandingConfig) -> None:
    """Check every value of ``config``; raise ConfigError naming the first bad key.

    Types were checked by the reader; this checks ranges (signs, fractions, the PCMD
    limit, finite and sane distances), the dictionary and marker id, and the relations
    between keys (``min <= max``, one link timeout). ``LandingConfig`` runs it on
    construction, so a config that exists is a valid one.
    """
    for key, value in _leaves(config, ""):
        why = value_problem(key, value)
        if why is not None:
            raise ConfigError(key, why)
    for key, why in _relations(config):
        raise ConfigError(key, why)


def _leaves(obj: Any, prefix: str) -> Iterator[tuple[str, Any]]:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            yield from _leaves(value, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", value


def value_problem(key: str, value: Any) -> str | None:
    """Why ``value`` is not a valid value for the dotted ``key``, or None (range rules by
    name and unit suffix; the simulator's options are checked by the same rules)."""
    name = key.rsplit(".", 1)[-1]
    if isinstance(value, float) and not math.isfinite(value):
        return f"expected a finite number, got {value!r}"
    if isinstance(value, tuple) and any(
        isinstance(v, float) and not math.isfinite(v) for v in value
    ):
        return f"expected finite numbers, got {list(value)!r}"
    check = _RULES_BY_NAME.get(name)
    if check is not None:
        return check(value)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if key in _POSITIVE_KEYS:
        return _positive(value)
    if name.endswith(_BOUNDED_SUFFIXES):
        return _distance(value)
    if not name.endswith(_SIGNED_SUFFIXES) and name.endswith(_NON_NEGATIVE_SUFFIXES):
        return _non_negative(value)
    return None


def _relations(config: LandingConfig) -> Iterator[tuple[str, str]]:
    mission, controller, marker = config.mission, config.controller, config.marker
    slicing = controller.slicing
    if slicing.min_speed_m_s > slicing.max_speed_m_s:
        yield (
            "controller.slicing.min_speed_m_s",
            f"must not exceed max_speed_m_s ({slicing.max_speed_m_s!r}), "
            f"got {slicing.min_speed_m_s!r}",
        )
    if slicing.min_slot_s > slicing.max_slot_s:
        yield (
            "controller.slicing.min_slot_s",
            f"must not exceed max_slot_s ({slicing.max_slot_s!r}), got {slicing.min_slot_s!r}",
        )
    if controller.recenter_tolerance_m < controller.center_tolerance_m:
        yield (
            "controller.recenter_tolerance_m",
            f"must not be below center_tolerance_m ({controller.center_tolerance_m!r}), "
            f"got {controller.recenter_tolerance_m!r}",
        )
    if controller.search_altitude_m <= controller.touchdown_altitude_m:
        yield (
            "controller.search_altitude_m",
            f"must be above touchdown_altitude_m ({controller.touchdown_altitude_m!r}), "
            f"got {controller.search_altitude_m!r}",
        )
    if config.vision.reject_reprojection_error_px < config.vision.max_reprojection_error_px:
        yield (
            "vision.reject_reprojection_error_px",
            "must not be below max_reprojection_error_px "
            f"({config.vision.max_reprojection_error_px!r}), "
            f"got {config.vision.reject_reprojection_error_px!r}",
        )
    if mission.video_abort_s < mission.video_stall_s:
        yield (
            "mission.video_abort_s",
            f"must not be below video_stall_s ({mission.video_stall_s!r}), "
            f"got {mission.video_abort_s!r}",
        )
    if controller.link_timeout_s != mission.navdata_timeout_s:
        # Two timeouts for one silence: the shorter acted while the docs named the other.
        yield (
            "controller.link_timeout_s",
            f"the link timeout is [mission] navdata_timeout_s ({mission.navdata_timeout_s!r});"
            f" set that instead (got {controller.link_timeout_s!r})",
        )
    yield from _marker_problems(marker)


def _marker_problems(marker: MarkerConfig) -> Iterator[tuple[str, str]]:
    known = _dictionary_size(marker.dictionary)
    if isinstance(known, str):
        yield "marker.dictionary", known
        return
    if not -1 <= marker.marker_id < known:
        yield (
            "marker.marker_id",
            f"{marker.dictionary} has ids 0..{known - 1} (or -1 for any), got {marker.marker_id}",
        )


@functools.cache
def _dictionary_size(name: str) -> int | str:
    """Markers in a dictionary (a predefined name or a YAML file), or why it is none."""
    from ardrone_autoland.vision.dictionaries import aruco_dictionary

    try:
        return int(aruco_dictionary(name).bytesList.shape[0])
    except ValueError as exc:
        return str(exc)


# ---------------------------------------------------------------------------- reading

# Keys that are not settings of their own: another key sets them.
_DERIVED = {"controller.link_timeout_s": "mission.navdata_timeout_s"}


def load_config(path: str | Path) -> LandingConfig:
    """Read a landing TOML file; missing keys keep their defaults."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError(str(p), "not a text file (a TOML config is UTF-8 text)") from None
    except OSError as exc:
        raise ConfigError(str(p), f"cannot read the config file: {exc.strerror}") from exc
    return parse_config(text, source=str(p))


def parse_config(text: str, *, source: str = "<config>") -> LandingConfig:
    """Parse landing TOML text into a :class:`LandingConfig`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, f"not valid TOML: {exc}") from exc
    return config_from_dict(data)


def config_from_dict(data: dict[str, Any], base: LandingConfig | None = None) -> LandingConfig:
    """Build a :class:`LandingConfig` from nested dicts, over ``base`` (default: defaults).

    ``controller.link_timeout_s`` follows ``mission.navdata_timeout_s`` (the one link
    timeout); it may appear only with the same value (a flight log's header has both).
    """
    data = _with_derived(data)
    result: LandingConfig = _build(LandingConfig, data, "", base)
    return result


def _with_derived(data: Any) -> Any:
    if not isinstance(data, dict):
        return data
    out = dict(data)
    for derived, source in _DERIVED.items():
        d_section, d_name = derived.split(".")
        s_section, s_name = source.split(".")
        d_table = out.get(d_section)
        s_table = out.get(s_section)
        given = d_table.get(d_name) if isinstance(d_table, dict) else None
        wanted = s_table.get(s_name) if isinstance(s_table, dict) else None
        if given is not None and given != wanted:
            raise ConfigError(derived, f"is set by {source}; set that instead (got {given!r})")
        if wanted is not None:
            out[d_section] = {**(d_table if isinstance(d_table, dict) else {}), d_name: wanted}
    return out


def _build(cls: type, data: Any, prefix: str, base: Any | None) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(prefix.rstrip(".") or "<root>", "expected a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            raise ConfigError(f"{prefix}{key}", f"unknown key; known keys: {', '.join(fields)}")
    if base is None:
        base = cls() if cls is not LandingConfig else LandingConfig()
    changes: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}{name}"
        tp = hints[name]
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            changes[name] = _build(tp, value, f"{key}.", getattr(base, name))
        else:
            changes[name] = _convert(tp, value, key)
    try:
        return dataclasses.replace(base, **changes)
    except (ValueError, TypeError) as exc:
        # A __post_init__ check of the owning module: name the table, and the key when
        # the message starts with it.
        message = str(exc)
        named = next((n for n in changes if message.startswith(n)), None)
        where = f"{prefix}{named}" if named else (prefix.rstrip(".") or "<root>")
        raise ConfigError(where, message) from exc


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None  # only from JSON (a flight log's header); TOML has no null
        options = [a for a in args if a is not type(None)]
        errors = []
        for option in options:
            try:
                return _convert(option, value, key)
            except ConfigError as exc:
                errors.append(str(exc).split(": ", 1)[1])
        raise ConfigError(key, " or ".join(errors))
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(key, f"expected one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(key, f"expected an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(key, f"expected an array of {len(args)} values, got {len(value)}")
        return tuple(
            _convert(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, f"expected a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise ConfigError(key, f"expected a finite number, got {value!r}")
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a path string, got {value!r}")
        return Path(value)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        names = [m.name for m in tp]
        if isinstance(value, str):
            for member in tp:
                if member.name.lower() == value.lower() or str(member.value) == value:
                    return member
        raise ConfigError(
            key, f"expected one of {', '.join(n.lower() for n in names)}, got {value!r}"
        )
    raise ConfigError(key, f"values of type {_type_name(tp)} cannot be set from a config file")


# ---------------------------------------------------------------------------- writing


def dump_config(config: LandingConfig | None = None) -> str:
    """The configuration as TOML, every key with its comment; ``None`` = the defaults."""
    if config is None:
        config = LandingConfig()
    lines = [
        "# ardrone_autoland landing configuration (autoland fly --config FILE).",
        "# Every key is optional; a missing key keeps the default shown here.",
    ]
    _dump_table(config, "", lines)
    return "\n".join(lines).rstrip() + "\n"


def _dump_table(obj: Any, prefix: str, lines: list[str]) -> None:
    cls: type = type(obj)
    hints = typing.get_type_hints(cls)
    scalars = []
    tables = []
    for f in dataclasses.fields(cls):
        if f"{prefix}{f.name}" in _DERIVED:
            continue
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            tables.append((f.name, value))
        else:
            scalars.append((f.name, value))
    if prefix and (scalars or not tables):
        lines.append("")
        class_doc = _class_summary(cls)
        if class_doc:
            lines.append(f"# {class_doc}")
        lines.append(f"[{prefix.rstrip('.')}]")
    for name, value in scalars:
        for doc_line in field_doc(cls, name).splitlines():
            lines.append(f"# {doc_line}".rstrip())
        if value is None:
            lines.append(f"# {name} =  (not set; type {_type_name(hints[name])})")
        else:
            lines.append(f"{name} = {_toml_value(value)}")
    for name, value in tables:
        _dump_table(value, f"{prefix}{name}.", lines)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, enum.Enum):
        return _toml_value(value.name.lower())
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        if text in ("inf", "-inf", "nan"):
            return text
        return text if ("." in text or "e" in text) else text + ".0"
    if isinstance(value, str | Path):
        s = str(value).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{s}"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def _class_summary(cls: type) -> str:
    doc = inspect.getdoc(cls) or ""
    # dataclasses invent a signature docstring when there is none; it helps nobody here.
    if doc.startswith(cls.__name__ + "("):
        return ""
    return doc.split("\n\n", 1)[0].replace("\n", " ")


# ------------------------------------------------------------------- field documentation


def field_doc(cls: type, name: str) -> str:
    """The documentation of field ``name`` of dataclass ``cls`` ("" when it has none).

    The field's ``doc`` (or ``help``) metadata, as :func:`setting` and the Scenario's
    knobs write it. Classes of other modules that do not carry metadata yet (the
    controller, estimator and simulator parameter sets) are documented by comments and
    attribute docstrings in their source; those are read once per class as a fallback,
    and go away when those classes carry metadata too.
    """
    for f in dataclasses.fields(cls):
        if f.name == name:
            text = f.metadata.get("doc") or f.metadata.get("help")
            if text:
                return str(text)
    return _source_docs(cls).get(name, "")


@functools.cache
def _source_docs(cls: type) -> dict[str, str]:
    """Comments above or beside each field, and attribute docstrings, from the source."""
    try:
        source_lines, _ = inspect.getsourcelines(cls)
        source = inspect.cleandoc("\n".join(line.rstrip("\n") for line in source_lines))
        tree = ast.parse(source)
    except (OSError, TypeError, SyntaxError):
        return {}
    lines = source.splitlines()
    class_node = next((n for n in tree.body if isinstance(n, ast.ClassDef)), None)
    if class_node is None:
        return {}
    docs: dict[str, str] = {}
    body = class_node.body
    for i, node in enumerate(body):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        nxt = body[i + 1] if i + 1 < len(body) else None
        if (
            isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            # An attribute docstring is the field's own; comments above it head a group.
            docs[node.target.id] = inspect.cleandoc(nxt.value.value)
            continue
        parts: list[str] = []
        j = node.lineno - 2
        while j >= 0 and lines[j].strip().startswith("#"):
            parts.insert(0, lines[j].strip().lstrip("#").strip())
            j -= 1
        line = lines[node.lineno - 1]
        if node.end_col_offset is not None and "#" in line[node.end_col_offset :]:
            parts.append(line[node.end_col_offset :].split("#", 1)[1].strip())
        if parts:
            docs[node.target.id] = "\n".join(parts)
    return docs
