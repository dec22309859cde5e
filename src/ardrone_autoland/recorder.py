"""The flight recorder: everything a landing saw and did, for replay and plots.

A flight folder holds three files (the format is described in docs/recorder.md):

* ``flight.jsonl``: one JSON object per line, in the order the mission runner did things,
  each with ``kind`` and ``t_s`` (seconds on the mission's monotonic clock). The first line
  is the ``header`` (format version, start time, the whole landing config); then
  ``navdata``, ``detection``, ``tick`` (estimate, controller state, command and the age of
  the data used), ``phase`` and ``event`` records.
* ``video.mp4``: the camera stream as received (H.264 via PyAV), optionally with the
  detected marker drawn on it.
* ``summary.json``: the landing result, counts and timing.

Replay depends on the order: the mission records each navdata sample and detection at the
moment it hands it to the pilot, and each tick as it computes it, so feeding the records
back in file order repeats the computation exactly.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import enum
import json
import math
import queue
import threading
import types
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import structlog

if TYPE_CHECKING:
    # Types only: vision loads OpenCV, and mission is what the recorder records for.
    from ardrone_autoland.config import LandingConfig
    from ardrone_autoland.control.pilot import PilotState
    from ardrone_autoland.mission import Controller
    from ardrone_autoland.transport.video import Image
    from ardrone_autoland.vision import MarkerObservation

    # (image, receive time, detection to draw or None) on its way to the encoder thread.
    _QueuedFrame = tuple[Image, float, MarkerObservation | None]

log = structlog.get_logger(__name__)

FORMAT = "ardrone_autoland.flight"
FORMAT_VERSION = 1
FLIGHT_FILE = "flight.jsonl"
VIDEO_FILE = "video.mp4"
SUMMARY_FILE = "summary.json"


# ------------------------------------------------------------------- values <-> JSON


def to_jsonable(value: Any) -> Any:
    """Dataclasses, enums, numpy arrays and tuples as plain JSON values (NaN -> null)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.StrEnum):
        return value.value  # a string by design (AbortReason, FlightPhase)
    if isinstance(value, enum.Enum):
        return value.name
    if isinstance(value, bool | str) or value is None:
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return repr(value)


def from_jsonable(tp: Any, data: Any) -> Any:
    """Inverse of :func:`to_jsonable` for a dataclass (or other) type ``tp``."""
    if data is None:
        if tp is float:
            return math.nan
        return None
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        for option in options:
            try:
                return from_jsonable(option, data)
            except (TypeError, ValueError, KeyError):
                continue
        raise ValueError(f"{data!r} fits none of {tp}")
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(data, dict):
            raise TypeError(f"expected an object for {tp.__name__}, got {data!r}")
        hints = typing.get_type_hints(tp)
        kwargs = {
            f.name: from_jsonable(hints[f.name], data[f.name])
            for f in dataclasses.fields(tp)
            if f.name in data and f.init
        }
        return tp(**kwargs)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return tp[data] if isinstance(data, str) else tp(data)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(from_jsonable(args[0], v) for v in data)
        if args:
            return tuple(from_jsonable(a, v) for a, v in zip(args, data, strict=True))
        return tuple(data)
    if tp is float:
        return float(data)
    if tp is int:
        return int(data)
    if tp is np.ndarray or origin is np.ndarray:
        return np.asarray(data, dtype=np.float64)
    if isinstance(data, list):
        # Unannotated sequences (NDArray aliases and the like): arrays of numbers.
        return np.asarray(data, dtype=np.float64)
    return data


def _json_line(record: dict[str, Any]) -> str:
    return json.dumps(to_jsonable(record), separators=(",", ":"), allow_nan=False)


# --------------------------------------------------------------------------- writing


def default_flight_dir(root: str | Path = "flights", now: dt.datetime | None = None) -> Path:
    """``root/<YYYY-MM-DD_HH-MM-SS>``, unique even for two flights in one second."""
    stamp = (now or dt.datetime.now()).strftime("%Y-%m-%d_%H-%M-%S")
    base = Path(root) / stamp
    candidate, n = base, 1
    while candidate.exists():
        n += 1
        candidate = base.with_name(f"{stamp}_{n}")
    return candidate


class FlightRecorder:
    """Writes a flight folder. Use as a context manager, or ``open()`` / ``close()``.

    ``record`` is cheap and runs on the event loop (a buffered line write); video frames
    go to a worker thread through a short queue, and frames are dropped (and counted)
    rather than delaying the mission when the encoder falls behind.
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        video: bool = True,
        draw_detection: bool = True,
        fps: int = 30,
        flush_every_s: float = 0.5,
    ) -> None:
        self.directory = Path(directory)
        self.video = video
        self.draw_detection = draw_detection
        self.fps = fps
        self.flush_every_s = flush_every_s
        self.records_written = 0
        self.frames_written = 0
        self.frames_dropped = 0
        self._file: typing.TextIO | None = None
        self._last_flush_s = -math.inf
        self._video: _VideoWriter | None = None

    def open(self, header: dict[str, Any] | None = None) -> FlightRecorder:
        self.directory.mkdir(parents=True, exist_ok=True)
        self._file = (self.directory / FLIGHT_FILE).open("w", encoding="utf-8")
        started = dt.datetime.now(dt.UTC).isoformat()
        self._write(
            {
                "kind": "header",
                "t_s": None,
                "format": FORMAT,
                "version": FORMAT_VERSION,
                "started_utc": started,
                **(header or {}),
            }
        )
        if self.video:
            self._video = _VideoWriter(self.directory / VIDEO_FILE, self.fps, self.draw_detection)
        log.info("recording", directory=str(self.directory))
        return self

    def __enter__(self) -> FlightRecorder:
        if self._file is None:
            self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def record(self, kind: str, t_s: float | None, **fields: object) -> None:
        """Append one record; values may be dataclasses, enums or numpy arrays."""
        self._write({"kind": kind, "t_s": t_s, **fields})
        if t_s is not None and t_s - self._last_flush_s >= self.flush_every_s and self._file:
            # A crash keeps everything up to the last flush.
            self._file.flush()
            self._last_flush_s = t_s

    def add_frame(
        self, image: Image, t_s: float, observation: MarkerObservation | None = None
    ) -> None:
        """Queue a BGR (or gray) frame for video.mp4 with the detection to draw, if any."""
        if self._video is None:
            return
        if self._video.put(image, t_s, observation):
            self.frames_written += 1
        else:
            self.frames_dropped += 1

    def write_summary(self, summary: dict[str, Any]) -> None:
        payload = {
            **summary,
            "records": self.records_written,
            "video_frames": self.frames_written,
            "video_frames_dropped": self.frames_dropped,
        }
        (self.directory / SUMMARY_FILE).write_text(
            json.dumps(to_jsonable(payload), indent=2, allow_nan=False) + "\n", encoding="utf-8"
        )

    def close(self) -> None:
        if self._video is not None:
            self._video.close()
            self.frames_written = self._video.written
            self._video = None
        if self._file is not None:
            self._file.close()
            self._file = None

    def _write(self, record: dict[str, Any]) -> None:
        if self._file is None:
            raise RuntimeError("the flight recorder is not open")
        self._file.write(_json_line(record) + "\n")
        self.records_written += 1


class _VideoWriter:
    """H.264 into an MP4 in a worker thread, with pts from the receive time."""

    def __init__(self, path: Path, fps: int, draw: bool) -> None:
        self.path = path
        self.fps = fps
        self.draw = draw
        self.written = 0
        self._queue: queue.Queue[_QueuedFrame | None] = queue.Queue(maxsize=8)
        self._thread = threading.Thread(target=self._run, name="video-recorder", daemon=True)
        self._thread.start()

    def put(self, image: Image, t_s: float, observation: MarkerObservation | None) -> bool:
        try:
            self._queue.put_nowait((image, t_s, observation))
        except queue.Full:
            return False
        return True

    def close(self) -> None:
        # The worker may have died (a broken file) and left the queue full: never block.
        with contextlib.suppress(queue.Full):
            self._queue.put(None, timeout=2.0)
        self._thread.join(timeout=10.0)

    def _run(self) -> None:
        import av

        container = None
        stream = None
        t0_s: float | None = None
        last_pts = -1
        try:
            while True:
                item = self._queue.get()
                if item is None:
                    break
                image, t_s, observation = item
                if image.ndim == 2:
                    import cv2

                    # asarray (no copy) narrows cv2's MatLike result back to the uint8 image it is.
                    image = np.asarray(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
                if self.draw and observation is not None:
                    image = draw_observation(image, observation)
                if container is None:
                    container = av.open(str(self.path), mode="w")
                    stream = container.add_stream("libx264", rate=self.fps)
                    stream.width = image.shape[1] - image.shape[1] % 2
                    stream.height = image.shape[0] - image.shape[0] % 2
                    stream.pix_fmt = "yuv420p"
                    stream.codec_context.time_base = Fraction(1, 1000)
                    stream.options = {"preset": "ultrafast", "crf": "23"}
                    t0_s = t_s
                assert stream is not None and t0_s is not None
                h, w = stream.height, stream.width
                frame = av.VideoFrame.from_ndarray(
                    np.ascontiguousarray(image[:h, :w]), format="bgr24"
                )
                # Presentation times follow the receive times, so gaps (stalls) show.
                pts = max(last_pts + 1, round((t_s - t0_s) * 1000.0))
                frame.pts = pts
                frame.time_base = Fraction(1, 1000)
                last_pts = pts
                for packet in stream.encode(frame):
                    container.mux(packet)
                self.written += 1
            if container is not None and stream is not None:
                for packet in stream.encode():
                    container.mux(packet)
        except Exception as exc:  # a broken video file must never break a landing
            log.warning("video_recording_failed", error=str(exc))
        finally:
            if container is not None:
                container.close()


def draw_observation(image: Image, observation: MarkerObservation) -> Image:
    """A copy of ``image`` with the marker outline, its centre and the pose written on it."""
    import cv2

    out = image.copy()
    corners = np.asarray(observation.corners_px, dtype=np.float64)
    if corners.size >= 8:
        pts = corners.reshape(-1, 1, 2).round().astype(np.int32)
        cv2.polylines(out, [pts], isClosed=True, color=(0, 255, 0), thickness=2)
        # The first OpenCV corner (top left of the printed marker) marks the orientation.
        c0 = tuple(int(v) for v in pts[0, 0])
        cv2.circle(out, c0, 4, (0, 0, 255), -1)
    x, y, z = (float(v) for v in observation.camera_position_m)
    yaw = float(observation.yaw_rad)
    text = f"x {x * 100:+.1f} y {y * 100:+.1f} z {z * 100:.1f} cm  yaw {math.degrees(yaw):+.1f} deg"
    cv2.putText(out, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 255, 0), 1, cv2.LINE_AA)
    return out


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True, slots=True)
class Flight:
    """A recorded flight as read back: header, records in order, and the summary."""

    directory: Path
    header: dict[str, Any]
    records: tuple[dict[str, Any], ...]
    summary: dict[str, Any] | None
    truncated: bool

    def of_kind(self, kind: str) -> list[dict[str, Any]]:
        return [r for r in self.records if r.get("kind") == kind]

    @property
    def video_path(self) -> Path | None:
        path = self.directory / VIDEO_FILE
        return path if path.exists() else None


def iter_records(path: Path) -> Iterator[dict[str, Any]]:
    with path.open(encoding="utf-8") as f:
        yield from (json.loads(line) for line in f if line.strip())


def read_flight(directory: str | Path) -> Flight:
    """Read a flight folder. A last line cut short by a crash is skipped, not an error."""
    d = Path(directory)
    path = d / FLIGHT_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{d}: no {FLIGHT_FILE} here; is this a flight folder?")
    records: list[dict[str, Any]] = []
    truncated = False
    with path.open(encoding="utf-8") as f:
        lines = f.read().splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as exc:
            if i == len(lines) - 1:
                truncated = True
                break
            raise ValueError(f"{path}:{i + 1}: not a JSON line: {exc}") from exc
    if not records or records[0].get("kind") != "header" or records[0].get("format") != FORMAT:
        raise ValueError(f"{path}: not an ardrone_autoland flight log (no header line)")
    if records[0].get("version", 0) > FORMAT_VERSION:
        raise ValueError(
            f"{path}: flight log version {records[0]['version']} is newer than this "
            f"program reads ({FORMAT_VERSION})"
        )
    summary_path = d / SUMMARY_FILE
    summary = (
        json.loads(summary_path.read_text(encoding="utf-8")) if summary_path.is_file() else None
    )
    return Flight(d, records[0], tuple(records[1:]), summary, truncated)


# ---------------------------------------------------------------------------- replay


@dataclass(frozen=True, slots=True)
class CommandDifference:
    """One tick where the recomputed command differs from the recorded one."""

    t_s: float
    recorded_phase: str
    replayed_phase: str
    recorded: dict[str, Any]
    replayed: dict[str, Any]
    max_abs_diff: float


@dataclass(frozen=True, slots=True)
class ReplayReport:
    """What replaying a flight through the estimator and controller gave."""

    ticks: int
    navdata_samples: int
    frames: int
    detections: int
    differences: tuple[CommandDifference, ...]
    max_abs_diff: dict[str, float]
    phase_changes_recorded: tuple[tuple[float, str], ...]
    phase_changes_replayed: tuple[tuple[float, str], ...]

    @property
    def identical(self) -> bool:
        return not self.differences


_AXES = ("roll", "pitch", "gaz", "yaw")
_FLAGS = ("hover", "land", "emergency")


def replay_flight(
    flight: Flight,
    config: LandingConfig | None = None,
    *,
    controller: Controller | None = None,
    tolerance: float = 1e-9,
) -> ReplayReport:
    """Feed a recording back through the pilot and compare the commands tick by tick.

    ``config`` (a LandingConfig) replaces the one recorded in the header: that is the
    tuning use, "what would these gains have done with the same inputs". ``controller``
    replaces ``control.pilot.tick`` as in :func:`ardrone_autoland.mission.run_landing`.
    Commands differ when an axis differs by more than ``tolerance`` or a flag differs.
    """
    from ardrone_autoland.config import config_from_dict
    from ardrone_autoland.control import pilot as pilot_mod
    from ardrone_autoland.estimation import NavReading
    from ardrone_autoland.mission import pilot_config_from
    from ardrone_autoland.vision import MarkerObservation

    if config is None:
        config = config_from_dict(flight.header.get("config") or {})
    pilot_config = pilot_config_from(config)
    tick = controller or pilot_mod.tick
    pilot: PilotState | None = None
    ticks = navdata = frames = detections = 0
    differences: list[CommandDifference] = []
    max_diff = dict.fromkeys(_AXES, 0.0)
    recorded_phases: list[tuple[float, str]] = []
    replayed_phases: list[tuple[float, str]] = []
    last_replayed_phase = None
    recorded_phase = "takeoff"
    for record in flight.records:
        kind = record.get("kind")
        t_s = math.nan if record.get("t_s") is None else float(record["t_s"])
        if kind == "start":
            reading: NavReading = from_jsonable(NavReading, record["reading"])
            x, y, z = (float(v) for v in record["position_m"])
            pilot = pilot_mod.initial_pilot(
                t_s, (x, y, z), pilot_config, yaw_offset_rad=float(record["yaw_offset_rad"])
            )
            pilot = pilot_mod.observe_navdata(pilot, reading, pilot_config)
            last_replayed_phase = pilot.phase.name
            replayed_phases.append((t_s, last_replayed_phase))
        elif kind == "phase":
            recorded_phase = str(record["phase"])
            recorded_phases.append((t_s, recorded_phase))
        elif pilot is None:
            continue
        elif kind == "navdata":
            navdata += 1
            reading = from_jsonable(NavReading, record["reading"])
            pilot = pilot_mod.observe_navdata(pilot, reading, pilot_config)
        elif kind == "detection":
            frames += 1
            data = record.get("observation")
            observation: MarkerObservation | None = (
                from_jsonable(MarkerObservation, data) if data else None
            )
            detections += observation is not None
            pilot = pilot_mod.observe_marker(
                pilot, observation, float(record["capture_s"]), pilot_config
            )
        elif kind == "tick":
            ticks += 1
            command, pilot = tick(pilot, t_s, pilot_config)
            phase = pilot.phase.name
            if phase != last_replayed_phase:
                replayed_phases.append((t_s, phase))
                last_replayed_phase = phase
            recorded = record.get("command") or {}
            replayed = to_jsonable(command)
            worst = 0.0
            for axis in _AXES:
                a = recorded.get(axis)
                diff = abs(float(replayed[axis]) - float(a if a is not None else math.nan))
                diff = math.inf if math.isnan(diff) else diff
                max_diff[axis] = max(max_diff[axis], diff)
                worst = max(worst, diff)
            flags_differ = any(bool(recorded.get(f)) != bool(replayed[f]) for f in _FLAGS)
            if worst > tolerance or flags_differ:
                differences.append(
                    CommandDifference(t_s, recorded_phase, phase, dict(recorded), replayed, worst)
                )
    return ReplayReport(
        ticks=ticks,
        navdata_samples=navdata,
        frames=frames,
        detections=detections,
        differences=tuple(differences),
        max_abs_diff=max_diff,
        phase_changes_recorded=tuple(recorded_phases),
        phase_changes_replayed=tuple(replayed_phases),
    )
