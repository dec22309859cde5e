"""The landing configuration: one TOML file for every tunable.

The file's tables mirror the frozen dataclasses of the modules that use the values
(:class:`MissionConfig` here, the controller and Kalman parameters of ``control`` and
``estimation``, the marker and camera of ``vision``). Nothing is listed twice: the reader
and the ``--print-config`` writer walk :func:`dataclasses.fields` of those classes, so a
field added to a module is configurable the moment it exists, and the comments printed
beside each key come from the comments and attribute docstrings in that module's source.

Unknown keys and bad values raise :class:`~ardrone_autoland.errors.ConfigError` naming the
dotted key (``controller.yaw.kp: expected a number, got 'fast'``).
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from ardrone_autoland.errors import ConfigError

if TYPE_CHECKING:
    from ardrone_autoland.vision.markers import LandingPad

# Field-name suffixes whose values are durations, rates, sizes or percentages: negative
# values are always a typo and would make the mission misbehave silently.
_NON_NEGATIVE_SUFFIXES = ("_s", "_hz", "_pct", "_px", "size_m")
# ... but velocities end in "_s" too, and may have either sign.
_SIGNED_SUFFIXES = ("_m_s", "_rad_s")


@dataclass(frozen=True, slots=True)
class MissionConfig:
    """How the mission runner drives the drone around the pure controller."""

    # The controller runs at this fixed rate, and once more on every new video frame.
    tick_hz: float = 30.0
    # Refuse to take off below this battery level (the drone itself cuts at about 10 %).
    min_battery_pct: float = 20.0
    # No valid navdata for this long: the link is lost; the drone's own watchdog then
    # hovers and lands it, since our commands may not be reaching it either.
    navdata_timeout_s: float = 1.5
    # No video frame for this long: hover in place and wait for the stream to come back.
    video_stall_s: float = 1.0
    # Video still silent after this long: abort the landing and land where we are.
    video_abort_s: float = 5.0
    # Delay from image capture to reception that the fastest frame still had (encoding,
    # Wi-Fi, decoding); the PaVE timestamps give the extra delay of each slower frame.
    video_latency_s: float = 0.1
    # Waiting for the drone to report flying after the takeoff command.
    takeoff_timeout_s: float = 10.0
    # Waiting for the drone to report landed after the land command.
    land_timeout_s: float = 10.0
    # The whole landing (from takeoff) must finish within this time.
    mission_timeout_s: float = 90.0
    # Flat trim on the ground before takeoff (the drone must stand on a level floor).
    flat_trim: bool = True
    # Approximate marker position relative to the take-off point, metres, in the drone's
    # heading frame at take-off: (forward, right).
    target_m: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True, slots=True)
class MarkerConfig:
    """The landing marker."""

    # Only this marker id is landed on; -1 accepts any id of the dictionary.
    marker_id: int = -1
    # Side of the black square, metres (the paper's marker: 13 cm).
    marker_size_m: float = 0.13
    # OpenCV predefined dictionary name (ARUCO_ORIGINAL, 4X4_50, APRILTAG_36h11, ...) or
    # the path of an OpenCV dictionary YAML file (nmarkers, markersize, marker_0, ...).
    dictionary: str = "ARUCO_ORIGINAL"
    # Detections of a lower quality (0..1: partly hidden, blurred) are not fused.
    min_quality: float = 0.0
    # A landing pad around the marker (autoland marker --pad): "none", "ring" (small
    # markers around it: a pose down to about 0.22 m, where the 13 cm marker no longer
    # fits the image) or "nested" (the ring plus one inside the main marker: down to about
    # 0.16 m). The pad's main marker is marker_id, which a pad therefore needs.
    pad: Literal["none", "ring", "nested"] = "none"
    # With a pad: side of the small markers, metres (vision.LandingPad.default's default).
    pad_small_size_m: float = 0.02
    # With a pad: id of the first small marker; the others follow it clockwise.
    pad_first_small_id: int = 100

    def __post_init__(self) -> None:
        from ardrone_autoland.vision.dictionaries import aruco_dictionary

        try:
            aruco_dictionary(self.dictionary)
        except ValueError as exc:
            raise ValueError(f"dictionary: {exc}") from exc
        if self.pad_small_size_m <= 0:
            raise ValueError(f"pad_small_size_m must be positive, got {self.pad_small_size_m}")
        if self.pad_first_small_id < 0:
            raise ValueError(
                f"pad_first_small_id must not be negative, got {self.pad_first_small_id}"
            )


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """The bottom camera's intrinsics."""

    # OpenCV or ROS calibration YAML; empty = the paper's AR.Drone 2.0 bottom camera.
    file: str = ""


@dataclass(frozen=True, slots=True)
class RecorderConfig:
    """What the flight recorder writes."""

    # Write video.mp4 beside flight.jsonl.
    video: bool = True
    # Draw the detected marker and its pose on the recorded video.
    draw_detection: bool = True


def _controller_config_type() -> type:
    from ardrone_autoland.control import ControllerConfig

    return ControllerConfig


def _estimator_params_type() -> type:
    from ardrone_autoland.estimation import EstimatorParams

    return EstimatorParams


# Detector arguments that have their own home in [marker] and [camera], or are not
# settings (the camera model itself, a landing pad layout).
_DETECTOR_ARGS_ELSEWHERE = {"self", "camera", "marker_size_m", "dictionary", "marker_id", "pad"}
_SIMPLE_TYPES = (bool, int, float, str)


@functools.cache
def _vision_config_type() -> type:
    """A dataclass mirroring the keyword arguments of ``vision.MarkerDetector``.

    The detector takes its tunables as keyword arguments rather than a config value, so
    the section is derived from its signature: a new detector option shows up here and
    in ``--print-config`` without touching this file.
    """
    from ardrone_autoland.vision import MarkerDetector

    hints = typing.get_type_hints(MarkerDetector.__init__)
    specs: list[tuple[str, Any, Any]] = []
    for name, param in inspect.signature(MarkerDetector.__init__).parameters.items():
        if name in _DETECTOR_ARGS_ELSEWHERE or param.default is inspect.Parameter.empty:
            continue
        if not isinstance(param.default, _SIMPLE_TYPES):
            continue
        specs.append((name, hints.get(name, type(param.default)), field(default=param.default)))
    cls = dataclasses.make_dataclass("VisionConfig", specs, frozen=True, slots=True)
    cls.__module__ = __name__
    cls.__doc__ = "Marker detection and pose options (vision.MarkerDetector keyword arguments)."
    return cls


@dataclass(frozen=True, slots=True)
class LandingConfig:
    """Every tunable of a landing, one table per section of the TOML file."""

    mission: MissionConfig = field(default_factory=MissionConfig)
    marker: MarkerConfig = field(default_factory=MarkerConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    vision: Any = field(default_factory=lambda: _vision_config_type()())
    estimator: Any = field(default_factory=lambda: _estimator_params_type()())
    controller: Any = field(default_factory=lambda: _controller_config_type()())


# The sections whose classes live in other modules: typed ``Any`` above so this module
# imports without them, resolved here when a file is read or printed.
_SECTION_TYPES: dict[str, typing.Callable[[], type]] = {
    "vision": _vision_config_type,
    "estimator": _estimator_params_type,
    "controller": _controller_config_type,
}


def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    if cls is LandingConfig:
        for name, resolve in _SECTION_TYPES.items():
            hints[name] = resolve()
    return hints


def vision_kwargs(config: LandingConfig) -> dict[str, Any]:
    """The ``[vision]`` table as keyword arguments for ``vision.MarkerDetector``."""
    return {f.name: getattr(config.vision, f.name) for f in dataclasses.fields(config.vision)}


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
    from ardrone_autoland.vision.markers import LandingPad, aruco_dictionary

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


# ---------------------------------------------------------------------------- reading


def load_config(path: str | Path) -> LandingConfig:
    """Read a landing TOML file; missing keys keep their defaults."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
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
    """Build a :class:`LandingConfig` from nested dicts, over ``base`` (default: defaults)."""
    result: LandingConfig = _build(LandingConfig, data, "", base)
    return result


def _build(cls: type, data: Any, prefix: str, base: Any | None) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(prefix.rstrip(".") or "<root>", "expected a table")
    hints = _field_types(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            raise ConfigError(f"{prefix}{key}", f"unknown key; known keys: {', '.join(fields)}")
    if base is None:
        base = cls()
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
        _check_sign(key, value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, f"expected a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise ConfigError(key, f"expected a finite number, got {value!r}")
        _check_sign(key, number)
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


def _check_sign(key: str, number: float) -> None:
    name = key.rsplit(".", 1)[-1]
    if name.endswith(_SIGNED_SUFFIXES):
        return
    if number < 0 and name.endswith(_NON_NEGATIVE_SUFFIXES):
        raise ConfigError(key, f"must not be negative, got {number!r}")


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
    hints = _field_types(cls)
    docs = _field_docs(cls)
    scalars = []
    tables = []
    for f in dataclasses.fields(cls):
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
        doc = docs.get(name, "")
        if not doc:
            fld = _field(cls, name)
            doc = str(fld.metadata.get("doc", "")) if fld is not None else ""
        for doc_line in doc.splitlines():
            lines.append(f"# {doc_line}".rstrip())
        if value is None:
            lines.append(f"# {name} =  (not set; type {_type_name(hints[name])})")
        else:
            lines.append(f"{name} = {_toml_value(value)}")
    for name, value in tables:
        _dump_table(value, f"{prefix}{name}.", lines)


def _field(cls: type, name: str) -> dataclasses.Field[Any] | None:
    return next((f for f in dataclasses.fields(cls) if f.name == name), None)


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


@functools.cache
def _field_docs(cls: type) -> dict[str, str]:
    """Comments above or beside each field, and attribute docstrings, from the source."""
    try:
        source_lines, _ = inspect.getsourcelines(cls)
    except (OSError, TypeError):
        return {}
    source = inspect.cleandoc("\n".join(line.rstrip("\n") for line in source_lines))
    lines = source.splitlines()
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return {}
    class_node = next((n for n in tree.body if isinstance(n, ast.ClassDef)), None)
    if class_node is None:
        return {}
    docs: dict[str, str] = {}
    body = class_node.body
    for i, node in enumerate(body):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        parts: list[str] = []
        # Comment lines directly above the field.
        above: list[str] = []
        j = node.lineno - 2
        while j >= 0 and lines[j].strip().startswith("#"):
            above.insert(0, lines[j].strip().lstrip("#").strip())
            j -= 1
        parts.extend(above)
        # A trailing comment on the field's line.
        line = lines[node.lineno - 1]
        if "#" in line and node.end_col_offset is not None:
            tail = line[node.end_col_offset :]
            if "#" in tail:
                parts.append(tail.split("#", 1)[1].strip())
        # An attribute docstring right after the field.
        if i + 1 < len(body):
            nxt = body[i + 1]
            if (
                isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                parts.append(inspect.cleandoc(nxt.value.value))
        if parts:
            docs[node.target.id] = "\n".join(parts)
    return docs
