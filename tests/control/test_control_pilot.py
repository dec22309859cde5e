"""The pure pilot shared by the harness and the mission runner."""

from __future__ import annotations

import math

import pytest

from ardrone_autoland.control import Command, Phase
from ardrone_autoland.control.pilot import (
    PilotConfig,
    at_commands_for,
    initial_pilot,
    nav_reading_from_navdata,
    observe_marker,
    observe_navdata,
    position_from_marker_offset,
    tick,
)
from ardrone_autoland.estimation import NavReading
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol import navdata as nd

CFG = PilotConfig()


class FakeObs:  # the fields of vision.MarkerObservation the pilot reads
    def __init__(self, pos: tuple[float, float, float], yaw: float, marker_id: int = 0) -> None:
        self.camera_position_m = pos
        self.yaw_rad = yaw
        self.marker_id = marker_id
        self.quality = 0.9


def test_at_commands_for_each_mode() -> None:
    assert at_commands_for(Command(hover=True)) == [at.HOVER]
    assert at_commands_for(Command(land=True)) == [at.Ref(takeoff=False)]
    assert at_commands_for(Command(emergency=True)) == [at.Ref(takeoff=False, emergency=True)]
    (pcmd,) = at_commands_for(Command(0.1, -0.2, 0.3, -0.4))
    assert pcmd == at.Pcmd(roll=0.1, pitch=-0.2, gaz=0.3, yaw=-0.4, progressive=True)
    # Every produced command encodes (the wire codec refuses NaN / out of range).
    for c in (Command(hover=True), Command(land=True), Command(1.0, -1.0, 1.0, -1.0)):
        for value in at_commands_for(c):
            assert at.encode(value, 1).startswith(b"AT*")


def test_nav_reading_from_real_navdata(fixtures_dir) -> None:  # type: ignore[no-untyped-def]
    packet = nd.parse_navdata((fixtures_dir / "real" / "navdata.bin").read_bytes())
    r = nav_reading_from_navdata(packet, 12.5)
    assert r is not None
    assert r.time_s == 12.5 and r.battery_pct == 50
    assert r.theta_rad == pytest.approx(math.radians(2.974))
    assert r.psi_rad == pytest.approx(math.radians(1.933))
    assert not r.flying and not r.emergency  # state 0x4F8000D0
    assert r.ctrl_state == nd.CtrlState.LANDED
    assert r.vy_m_s == pytest.approx(-0.8817979097366333e-3, rel=1e-6)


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
