"""The view model: what the page shows, from records alone."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from ardrone_autoland.config import LandingConfig
from ardrone_autoland.control.phases import ControllerConfig
from ardrone_autoland.estimation import Estimate
from ardrone_autoland.geometry import camera_rotation_world
from ardrone_autoland.recorder import to_jsonable
from ardrone_autoland.view.model import Series, ViewModel, wait_reason
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.pose import marker_object_points, project_points


def _estimate(
    x: float, y: float, z: float, *, vx: float = 0.0, vy: float = 0.0, yaw: float = 0.0
) -> Estimate:
    return Estimate(
        time_s=10.0,
        position_m=(x, y, z),
        velocity_m_s=(vx, vy, 0.0),
        yaw_rad=yaw,
        position_std_m=(0.01, 0.01, 0.01),
        last_fix_s=9.95,
    )


def _descend(**controller: Any) -> dict[str, Any]:
    return {"phase": "DESCEND", "gusty": False, "committed_s": None, **controller}


def test_gate_wait_names_the_landing_point_and_the_tolerance() -> None:
    config = ControllerConfig()
    # At the gate (0.55 m > z >= blind), on the centre, sliding: the landing point predicted
    # gate_lead_s ahead is 1 cm + 0.07 m/s * 0.3 s = 3.1 cm.
    est = _estimate(0.01, 0.0, 0.45, vx=0.07)
    reason = wait_reason(_descend(gate_since_s=9.0), est, config)
    assert reason == "gate: landing point 3.1 cm > 2.0 cm"


def test_the_gate_reason_uses_the_measured_delay_as_the_controller_does() -> None:
    # 1.5 cm off and still: inside the 2 cm gate of a quick drone, outside the 1.2 cm one
    # at 300 ms of measured delay (the lead is 0.3 + 0.2 s of fall).
    model = ViewModel(LandingConfig())
    tick = {**_tick(10.0, _estimate(0.015, 0.0, 0.45)), "controller": _descend(gate_since_s=9.0)}
    model.feed("tick", 10.0, tick)
    assert not str(model.snapshot()["wait"]).startswith("gate: landing point")
    response = {"latency_s": 0.3, "time_constant_s": 0.12, "tilt_gain_rad": 0.21, "trim_rad": None}
    model.feed("response", 10.0, response)
    assert model.snapshot()["wait"] == "gate: landing point 1.5 cm > 1.2 cm"


def test_no_wait_once_committed_or_below_the_gate() -> None:
    config = ControllerConfig()
    est = _estimate(0.01, 0.0, 0.45, vx=0.07)
    assert wait_reason(_descend(gate_since_s=9.0, committed_s=9.5), est, config) is None
    assert wait_reason(_descend(gate_since_s=None), _estimate(0.0, 0.0, 0.9), config) is None


def test_the_climb_back_to_the_gate_is_named_as_the_controller_decides_it() -> None:
    config = ControllerConfig()
    # Sunk to 0.35 m uncommitted, 2 cm off: climbing back (below the marker band).
    blind = _estimate(0.02, 0.0, 0.35)
    reason = wait_reason(_descend(gate_since_s=9.0, phase_since_s=8.0), blind, config)
    assert reason == "gate: climbing back to 0.55 m (below the marker band)"
    # In the band with a stale fix: climbing back too (the marker not seen).
    stale = replace(_estimate(0.04, 0.0, 0.45), last_fix_s=9.0)
    reason = wait_reason(_descend(gate_since_s=9.0, phase_since_s=8.0), stale, config)
    assert reason == "gate: climbing back to 0.55 m (marker not seen)"
    # After the gate's wait, or with climb_back off, it does not.
    late = _descend(gate_since_s=10.0 - config.gate_max_wait_s - 0.1, phase_since_s=1.0)
    assert not str(wait_reason(late, blind, config)).startswith("gate: climbing")
    off = replace(config, climb_back=False)
    assert not str(wait_reason(_descend(gate_since_s=9.0), blind, off)).startswith("gate: climb")


def test_other_phases_say_what_they_wait_for() -> None:
    config = ControllerConfig()
    est = _estimate(0.07, 0.0, 1.0)
    assert wait_reason({"phase": "CENTER"}, est, config) == "centre: off by 7.0 cm (tolerance 5 cm)"
    aligned = wait_reason({"phase": "ALIGN"}, _estimate(0, 0, 1.0, yaw=0.2), config)
    assert aligned == "align: yaw error -11.5° > 2.9°"
    stale = replace(est, last_fix_s=None)
    assert wait_reason({"phase": "SEARCH"}, stale, config) == "search: marker not seen"
    assert wait_reason({"phase": "ABORT", "reason": "marker_lost"}, est, config) == (
        "abort: marker_lost"
    )
    pushed = wait_reason(_descend(gate_since_s=None), _estimate(0.06, 0.0, 0.9), config)
    assert pushed == "descend: holding height, pushed 6.0 cm off the centre"


def test_series_is_bounded_and_a_late_cursor_restarts_at_the_oldest_point() -> None:
    s = Series(capacity=3)
    for i in range(5):
        s.append((float(i),))
    assert s.first_index == 2 and s.end_index == 5
    assert s.since(0) == (2, [(2.0,), (3.0,), (4.0,)])
    assert s.since(4) == (4, [(4.0,)])
    assert s.since(5) == (5, [])


def _tick(t_s: float, est: Estimate) -> dict[str, Any]:
    return {
        "estimate": to_jsonable(est),
        "controller": {"phase": "CENTER"},
        "nav_age_s": 0.01,
        "frame_age_s": 0.02,
        "command": {"roll": 0.1},
    }


def test_snapshot_shows_the_last_ticks_estimate_and_times_from_the_start() -> None:
    model = ViewModel(LandingConfig())
    model.feed("event", 99.0, {"event": "preflight"})
    model.feed("start", 100.0, {"position_m": [0, 0, 1]})
    model.feed("phase", 100.0, {"phase": "CENTER"})
    model.feed("tick", 100.5, _tick(100.5, _estimate(0.031, -0.02, 0.9)))
    model.feed("navdata", 100.6, {"reading": {"altitude_m": 0.91, "battery_pct": 80.0}})
    snap = model.snapshot()
    assert snap["t_s"] == 100.5 and snap["t_rel_s"] == 0.5
    assert snap["x_m"] == 0.031 and snap["y_m"] == -0.02 and snap["height_m"] == 0.9
    assert snap["distance_m"] == pytest.approx(math.hypot(0.031, 0.02), abs=1e-5)
    assert snap["battery_pct"] == 80.0 and snap["sonar_m"] == 0.91
    assert snap["phase"] == "CENTER"
    assert snap["wait"] == "centre: off by 3.7 cm (tolerance 5 cm)"
    assert snap["events"][0]["t_s"] == -1.0  # the preflight, a second before the start
    assert model.series["estimate"].points[-1] == (0.5, 0.031, -0.02, 0.9)
    assert model.series["sonar"].points[-1] == (0.6, 0.91)


def test_overlay_projects_the_estimates_marker_centre_where_the_marker_is() -> None:
    """With the estimate equal to the vision pose, the filter's marker centre is drawn on
    the marker's own centre (its axes' origin), and the navdata-attitude fallback used for
    frames without a detection agrees with it for a level camera."""
    camera = CameraModel.ardrone2_bottom()
    config = LandingConfig()
    size = config.marker.marker_size_m
    rotation = camera_rotation_world(0.3)
    position = np.array([0.05, -0.03, 0.8])
    corners = project_points(marker_object_points(size), camera, rotation, position)
    observation = {
        "marker_id": 7,
        "corners_px": corners.tolist(),
        "camera_position_m": position.tolist(),
        "r_world_cam": rotation.tolist(),
    }
    model = ViewModel(config, camera)
    model.feed("start", 0.0, {})
    model.feed("tick", 0.1, _tick(0.1, _estimate(0.05, -0.03, 0.8, yaw=0.3)))
    overlay = model.frame_overlay(observation)
    marker = overlay["marker"]
    assert marker["id"] == 7
    assert np.allclose(marker["polygons"][0], corners, atol=0.06)
    origin = marker["axes_px"][0]
    centre = np.mean(corners, axis=0)
    assert np.allclose(origin, centre, atol=0.5)  # a level camera: the centre projects there
    assert np.allclose(overlay["estimate_px"], origin, atol=0.1)
    # Without a detection: navdata roll/pitch 0 and the estimate's yaw.
    model.feed("navdata", 0.1, {"reading": {"theta_rad": 0.0, "phi_rad": 0.0, "altitude_m": 0.8}})
    blind = model.frame_overlay(None)
    assert blind["marker"] is None
    assert np.allclose(blind["estimate_px"], origin, atol=0.5)
    # An estimate 10 cm off moves the drawn centre by about fx * 0.1 / 0.8 px.
    model.feed("tick", 0.2, _tick(0.2, _estimate(0.15, -0.03, 0.8, yaw=0.3)))
    moved = np.asarray(model.frame_overlay(observation)["estimate_px"])
    assert np.linalg.norm(moved - origin) == pytest.approx(687.5 * 0.1 / 0.8, rel=0.02)
