"""Replay: feed a recorded flight back through the pilot and compare the commands.

The mission records each navdata sample and detection at the moment it hands it to the
pilot, and each tick as it computes it, so feeding the records back in file order repeats
the computation exactly. A record that cannot be decoded (a damaged log) is skipped and
counted in :attr:`ReplayReport.skipped_records`; the replay goes on with the rest.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ardrone_autoland.control.types import LoopResponse
from ardrone_autoland.recorder.codec import from_jsonable, to_jsonable
from ardrone_autoland.recorder.reader import Flight

if TYPE_CHECKING:
    from ardrone_autoland.config import LandingConfig
    from ardrone_autoland.control.pilot import PilotState
    from ardrone_autoland.mission import Controller


def response_from_record(record: Mapping[str, Any]) -> LoopResponse:
    """The drone's measured response as a ``response`` record tells it to the pilot."""
    trim = record.get("trim_rad")
    return LoopResponse(
        float(record["latency_s"]),
        float(record["time_constant_s"]),
        float(record["tilt_gain_rad"]),
        (float(trim[0]), float(trim[1])) if trim is not None else None,
    )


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
    skipped_records: int = 0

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
        config = config_from_dict(_recorded_config(flight.header))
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
    skipped = 0
    for record in flight.records:
        try:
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
            elif kind == "response":
                pilot = pilot_mod.observe_response(pilot, response_from_record(record))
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
                        CommandDifference(
                            t_s, recorded_phase, phase, dict(recorded), replayed, worst
                        )
                    )
        except (KeyError, TypeError, ValueError, AttributeError):
            # A damaged record (wrong types, missing fields): the rest still replays.
            skipped += 1
    return ReplayReport(
        ticks=ticks,
        navdata_samples=navdata,
        frames=frames,
        detections=detections,
        differences=tuple(differences),
        max_abs_diff=max_diff,
        phase_changes_recorded=tuple(recorded_phases),
        phase_changes_replayed=tuple(replayed_phases),
        skipped_records=skipped,
    )


def _recorded_config(header: dict[str, Any]) -> dict[str, Any]:
    """The header's config as ``config_from_dict`` takes it.

    Logs written before the link timeout became one key hold two different values
    (``[mission] navdata_timeout_s`` 1.5, ``[controller] link_timeout_s`` 1.0); the
    controller's is the one that acted, and the one replay needs.
    """
    config = header.get("config")
    if not isinstance(config, dict):
        return {}
    controller = config.get("controller")
    mission = config.get("mission")
    if isinstance(controller, dict) and isinstance(mission, dict):
        link = controller.get("link_timeout_s")
        if link is not None and mission.get("navdata_timeout_s") != link:
            config = {**config, "mission": {**mission, "navdata_timeout_s": link}}
    return config
