"""What the ground-station page shows, computed from the flight records alone.

The mission reports everything it sees and decides as records (``recorder.RecorderLike``:
``record(kind, t_s, **fields)`` and ``add_frame``); the live view and the replay of a
recorded flight feed the same records, in the same order, into one :class:`ViewModel`, so
both show the same numbers. Records arrive as plain JSON values (``recorder.to_jsonable``),
exactly as ``flight.jsonl`` holds them. No I/O, no clock: times are the records' own.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ardrone_autoland.control import phases
from ardrone_autoland.control.types import LoopResponse, Observation
from ardrone_autoland.estimation import Estimate
from ardrone_autoland.recorder.replay import response_from_record

if TYPE_CHECKING:
    from ardrone_autoland.config import LandingConfig
    from ardrone_autoland.vision.camera import CameraModel

Record = Mapping[str, Any]

# Points kept per plot series: 10 minutes of 30 Hz ticks. Older points are dropped.
SERIES_CAPACITY = 18_000
EVENTS_KEPT = 50


def estimate_from_record(data: Record) -> Estimate:
    """An :class:`Estimate` from its JSON form in a ``tick`` record (null = NaN)."""

    def triple(key: str) -> tuple[float, float, float]:
        x, y, z = (math.nan if v is None else float(v) for v in data[key])
        return x, y, z

    last_fix = data.get("last_fix_s")
    return Estimate(
        time_s=float(data["time_s"]),
        position_m=triple("position_m"),
        velocity_m_s=triple("velocity_m_s"),
        yaw_rad=math.nan if data.get("yaw_rad") is None else float(data["yaw_rad"]),
        position_std_m=triple("position_std_m"),
        last_fix_s=None if last_fix is None else float(last_fix),
    )


def wait_reason(
    controller: Record | None,
    estimate: Estimate | None,
    config: phases.ControllerConfig,
    response: LoopResponse | None = None,
) -> str | None:
    """Why the landing is not going down right now, in words, or None when it is.

    Computed with the controller's own tests (``control.phases``) on the recorded
    estimate and the latest measured ``response`` (the gate's tolerance depends on its
    delay), so the words cannot drift from what the controller does.
    """
    if controller is None or estimate is None:
        return None
    phase = str(controller.get("phase"))
    obs = Observation(time_s=estimate.time_s, estimate=estimate, response=response)
    x, y, z = estimate.position_m
    off_cm = math.hypot(x, y) * 100.0
    seen = phases.marker_seen(obs, config)
    if phase == "APPROACH":
        return "approach: flying to the expected marker position"
    if phase == "SEARCH":
        return "search: marker not seen" if not seen else "search: marker found, recentring"
    if phase == "ABORT":
        return f"abort: {controller.get('reason') or 'aborted'}"
    if phase == "TOUCHDOWN":
        return None
    if phase == "CENTER":
        tol_cm = config.center_tolerance_m * 100.0
        if not seen:
            return "centre: marker not seen (fix too old)"
        return f"centre: off by {off_cm:.1f} cm (tolerance {tol_cm:.0f} cm)"
    if phase == "ALIGN":
        err = math.degrees(phases.yaw_error(obs, config))
        tol = math.degrees(config.align_tolerance_rad)
        return f"align: yaw error {err:+.1f}° > {tol:.1f}°"
    if phase != "DESCEND":
        return None
    state = phases.ControllerState(
        phase_since_s=controller.get("phase_since_s"),
        gusty=bool(controller.get("gusty")),
        gate_since_s=controller.get("gate_since_s"),
        committed_s=controller.get("committed_s"),
    )
    gate = phases.gate_enabled(config, state)
    if state.committed_s is not None:
        return None  # committed: going down through the blind band
    if phases.climbs_back(state, obs, config):
        why = "marker not seen" if z >= config.blind_altitude_m else "below the marker band"
        return f"gate: climbing back to {config.gate_altitude_m:.2f} m ({why})"
    if not phases.over_centre(obs, config):
        return f"descend: holding height, pushed {off_cm:.1f} cm off the centre"
    at_gate = config.blind_altitude_m <= z < config.gate_altitude_m
    if gate and at_gate and state.gate_since_s is not None:
        px, py = phases.landing_point(obs, config)
        lp_cm = math.hypot(px, py) * 100.0
        tol_cm = phases.gate_tolerance(obs, config) * 100.0
        if not seen:
            return "gate: waiting for a fresh marker fix"
        if lp_cm >= tol_cm:
            return f"gate: landing point {lp_cm:.1f} cm > {tol_cm:.1f} cm"
        if off_cm >= tol_cm:
            return f"gate: position {off_cm:.1f} cm > {tol_cm:.1f} cm"
        if abs(phases.yaw_error(obs, config)) >= config.align_tolerance_rad:
            return "gate: yaw not aligned"
        vx, vy, _ = estimate.velocity_m_s
        return f"gate: moving {math.hypot(vx, vy) * 100:.1f} cm/s"
    return None


@dataclass(slots=True)
class Series:
    """An append-only plot series with absolute indices, bounded (oldest points dropped),
    so each client can ask for "everything after point n" and never gets a gap silently."""

    capacity: int = SERIES_CAPACITY
    points: deque[tuple[float, ...]] = field(default_factory=deque)
    first_index: int = 0

    def append(self, point: tuple[float, ...]) -> None:
        self.points.append(point)
        if len(self.points) > self.capacity:
            self.points.popleft()
            self.first_index += 1

    @property
    def end_index(self) -> int:
        return self.first_index + len(self.points)

    def since(self, index: int) -> tuple[int, list[tuple[float, ...]]]:
        """(index of the first point returned, the points from ``index`` on)."""
        start = max(index, self.first_index)
        skip = start - self.first_index
        return start, [self.points[i] for i in range(skip, len(self.points))]


SERIES_NAMES = ("estimate", "vision", "sonar")


def _r(value: float | None, digits: int = 5) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


class ViewModel:
    """Folds flight records into the page's state: numbers, phase, plots and overlays.

    ``feed`` takes one record (kind, time, JSON fields) in the recorder's order;
    ``snapshot`` gives the numbers panel; ``series`` the plots (times relative to the
    start record, like the status line); ``frame_overlay`` the drawing for one frame.
    """

    def __init__(self, config: LandingConfig, camera: CameraModel | None = None) -> None:
        self.config = config
        self.camera = camera
        self.t0_s: float | None = None
        self.t_s: float | None = None
        self.phase = "preflight"
        self.tick: Record | None = None
        self.response: LoopResponse | None = None  # the latest measured, as the pilot has it
        self.estimate: Estimate | None = None
        self.navdata: Record | None = None
        self.detection_times: deque[float] = deque(maxlen=30)
        self.last_detection: Record | None = None
        self.last_seen_s: float | None = None
        self.update: Record | None = None
        self.events: deque[dict[str, Any]] = deque(maxlen=EVENTS_KEPT)
        self.outcome: str | None = None
        self.series = {name: Series() for name in SERIES_NAMES}
        self.counts = {"tick": 0, "detection": 0, "navdata": 0}
        self.marker_id: int | None = None

    # -- records -----------------------------------------------------------------------

    def rel(self, t_s: float) -> float:
        return t_s - (self.t0_s if self.t0_s is not None else t_s)

    def feed(self, kind: str, t_s: float | None, fields: Record) -> None:
        if t_s is not None and (kind == "start" or (self.t0_s is None and kind == "event")):
            # The start record is the status line's time origin; before it, the first event.
            self.t0_s = float(t_s)
        if kind == "tick":
            self.counts["tick"] += 1
            self.tick = fields
            self.t_s = None if t_s is None else float(t_s)
            self.estimate = estimate_from_record(fields["estimate"])
            e = self.estimate
            assert t_s is not None
            x, y, z = e.position_m
            self.series["estimate"].append((round(self.rel(t_s), 4), _r(x), _r(y), _r(z)))  # type: ignore[arg-type]
        elif kind == "navdata":
            self.counts["navdata"] += 1
            self.navdata = fields
            reading = fields.get("reading") or {}
            if t_s is not None and reading.get("altitude_m") is not None:
                point = (round(self.rel(t_s), 4), float(reading["altitude_m"]))
                self.series["sonar"].append(point)
        elif kind == "detection":
            self.counts["detection"] += 1
            self.last_detection = fields
            if t_s is not None:
                self.detection_times.append(float(t_s))
            obs = fields.get("observation")
            if obs:
                capture = float(fields["capture_s"])
                self.last_seen_s = capture
                self.marker_id = int(obs["marker_id"])
                x, y, z = (float(v) for v in obs["camera_position_m"])
                self.series["vision"].append((round(self.rel(capture), 4), _r(x), _r(y), _r(z)))  # type: ignore[arg-type]
        elif kind == "response":
            self.response = response_from_record(fields)  # the gate's tolerance follows it
        elif kind == "phase":
            self.phase = str(fields.get("phase"))
        elif kind == "event":
            name = str(fields.get("event"))
            detail = {k: v for k, v in fields.items() if k != "event"}
            self.events.append({"t_s": t_s, "event": name, "detail": detail})
            if name in ("takeoff", "airborne") and self.phase == "preflight":
                self.phase = "takeoff"  # the first phase record comes once airborne
            if name == "landing_finished":
                self.outcome = str(detail.get("reason"))

    def feed_update(self, update: Record) -> None:
        """The mission's ``MissionUpdate`` (as JSON): fps, link and battery as it judged them."""
        self.update = update

    # -- what the page shows -----------------------------------------------------------

    def snapshot(self) -> dict[str, Any]:
        """The numbers panel. Positions in the marker frame, metres; angles in degrees.

        ``t_s`` is the time of the tick whose estimate is shown (None before the first)."""
        est = self.estimate
        ctl = self.config.controller
        out: dict[str, Any] = {
            "t_s": _r(self.t_s, 6),
            "t_rel_s": None if self.t_s is None else _r(self.rel(self.t_s), 3),
            "phase": self.phase,
            "wait": wait_reason(
                (self.tick or {}).get("controller") if self.tick else None,
                est,
                ctl,
                self.response,
            ),
            "outcome": self.outcome,
            "marker_id": self.marker_id,
            "counts": dict(self.counts),
            "events": [
                {**e, "t_s": None if e["t_s"] is None else round(self.rel(e["t_s"]), 3)}
                for e in list(self.events)[-8:]
            ],
        }
        if est is not None:
            x, y, z = est.position_m
            obs = Observation(time_s=est.time_s, estimate=est)
            out.update(
                x_m=_r(x),
                y_m=_r(y),
                height_m=_r(z),
                yaw_error_deg=_r(math.degrees(phases.yaw_error(obs, ctl)), 2),
                distance_m=_r(math.hypot(x, y)),
                std_m=[_r(v) for v in est.position_std_m],
                fix_age_s=_r(est.fix_age_s(), 3),
            )
        if self.tick is not None:
            out.update(
                nav_age_s=_r(self.tick.get("nav_age_s"), 3),
                frame_age_s=_r(self.tick.get("frame_age_s"), 3),
                command=self.tick.get("command"),
                override=self.tick.get("override"),
            )
        reading = (self.navdata or {}).get("reading") or {}
        if reading:
            out.update(
                battery_pct=_r(reading.get("battery_pct"), 1),
                sonar_m=_r(reading.get("altitude_m"), 3),
            )
        u = self.update
        if u is not None:
            out.update(
                fps=_r(u.get("fps"), 1),
                link_pct=_r(u.get("link_pct"), 0),
                video_stalled=bool(u.get("video_stalled")),
            )
        elif len(self.detection_times) >= 2:
            span = self.detection_times[-1] - self.detection_times[0]
            out["fps"] = _r((len(self.detection_times) - 1) / span, 1) if span > 0 else None
        return out

    def frame_overlay(self, observation: Record | None) -> dict[str, Any]:
        """What to draw over one frame: the marker outline(s), id and axes from its own
        detection, and where the filter's estimate puts the marker centre, in pixels."""
        out: dict[str, Any] = {"marker": None, "estimate_px": None}
        rotation = None
        if observation:
            corners = np.asarray(observation.get("corners_px") or [], dtype=np.float64)
            polygons = corners.reshape(-1, 4, 2).round(1).tolist() if corners.size % 8 == 0 else []
            marker: dict[str, Any] = {
                "id": int(observation["marker_id"]),
                "polygons": polygons,
                "axes_px": None,
            }
            rotation = np.asarray(observation.get("r_world_cam"), dtype=np.float64)
            position = np.asarray(observation.get("camera_position_m"), dtype=np.float64)
            if self.camera is not None and rotation.shape == (3, 3) and position.shape == (3,):
                half = self.config.marker.marker_size_m / 2.0
                axes = np.array(
                    [[0, 0, 0], [half, 0, 0], [0, half, 0], [0, 0, half]], dtype=np.float64
                )
                marker["axes_px"] = _project(axes, self.camera, rotation, position)
            out["marker"] = marker
        est = self.estimate
        if self.camera is not None and est is not None and all(map(math.isfinite, est.position_m)):
            if rotation is None or rotation.shape != (3, 3):
                rotation = self._rotation_from_navdata(est.yaw_rad)
            if rotation is not None:
                centre = _project(
                    np.zeros((1, 3)), self.camera, rotation, np.asarray(est.position_m)
                )
                out["estimate_px"] = centre[0] if centre else None
        return out

    def _rotation_from_navdata(self, yaw_rad: float) -> np.ndarray | None:
        from ardrone_autoland.geometry import camera_rotation_world, camera_tilt_from_navdata

        reading = (self.navdata or {}).get("reading") or {}
        if not math.isfinite(yaw_rad) or reading.get("theta_rad") is None:
            return None
        roll, pitch = camera_tilt_from_navdata(
            float(reading["theta_rad"]), float(reading["phi_rad"])
        )
        return camera_rotation_world(yaw_rad, roll, pitch)

    def series_since(self, cursors: Mapping[str, int]) -> dict[str, Any]:
        """Each series' points after the client's cursor: ``{name: [start, points]}``."""
        out: dict[str, Any] = {}
        for name, series in self.series.items():
            start, points = series.since(cursors.get(name, 0))
            out[name] = [start, points]
        return out


def _project(
    points: np.ndarray, camera: CameraModel, rotation: np.ndarray, position: np.ndarray
) -> list[list[float]] | None:
    """Pixels of world points, or None when one is behind the camera."""
    from ardrone_autoland.vision.pose import project_points

    cam = (points - position) @ rotation  # world -> camera: R^T (p - c), row-wise
    if not np.all(cam[:, 2] > 1e-3) or not np.all(np.isfinite(cam)):
        return None
    return [
        [round(float(u), 1), round(float(v), 1)]
        for u, v in project_points(points, camera, rotation, position)
    ]
