"""The pure pilot that the ground-station core drives."""

from __future__ import annotations

import pytest

from ardrone_autoland.control import Command, Phase
from ardrone_autoland.control.pilot import (
    PilotConfig,
    initial_pilot,
    observe_marker,
    observe_navdata,
    position_from_marker_offset,
    tick,
)
from ardrone_autoland.estimation import NavReading

CFG = PilotConfig()


class FakeObs:  # the fields of vision.MarkerObservation the pilot reads
    def __init__(self, pos: tuple[float, float, float], yaw: float, marker_id: int = 0) -> None:
        self.camera_position_m = pos
        self.yaw_rad = yaw
        self.marker_id = marker_id
        self.quality = 0.9


def test_position_from_marker_offset() -> None:
    # Marker 1 m ahead at yaw 0 (nose along +y): the drone sits at y = -1.
    assert position_from_marker_offset(1.0, 0.0, 1.2) == pytest.approx((0.0, -1.0, 1.2))
    assert position_from_marker_offset(0.0, 0.5, 1.0) == pytest.approx((-0.5, 0.0, 1.0))


def test_pilot_flow_navdata_marker_tick() -> None:
    p = initial_pilot(0.0, (0.0, -0.8, 1.2), CFG)
    t = 0.0
    cmd = Command()
    for _ in range(10):
        t += 0.05
        p = observe_navdata(p, NavReading(t, 1.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), CFG)
        cmd, p = tick(p, t, CFG)
    assert p.phase is Phase.APPROACH and cmd.pitch < 0  # flies forward to the marker
    p = observe_marker(p, FakeObs((0.2, 0.1, 1.2), 0.0), t - 0.1, CFG)
    cmd, p = tick(p, t, CFG)
    assert p.phase is Phase.CENTER and p.frames_with_marker == 1
    assert p.estimator.last_fix is not None
    assert tick(p, t + 0.01, CFG)[1].estimator is p.estimator  # tick does not alter the filter
    p = observe_marker(p, None, t, CFG)
    assert p.frames == 2 and p.frames_with_marker == 1
    other = observe_marker(
        p, FakeObs((0.0, 0.0, 1.0), 0.0, marker_id=5), t, PilotConfig(marker_id=0)
    )
    assert other.frames_with_marker == 1


def test_link_loss_aborts() -> None:
    p = initial_pilot(0.0, (0.0, 0.0, 1.0), CFG)
    p = observe_navdata(p, NavReading(0.0, 1.0, 0, 0, 0, 0, 0, 0), CFG)
    cmd, p = tick(p, 5.0, CFG)
    assert p.phase is Phase.ABORT and p.controller.reason == "link_lost" and cmd.land
