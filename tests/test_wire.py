"""The adapters' wire conversions: navdata packets to readings, commands to AT values."""

from __future__ import annotations

import math

import pytest

from ardrone_autoland.control import Command
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol import navdata as nd
from ardrone_autoland.wire import at_commands_for, nav_reading_from_navdata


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


def test_nan_axis_is_sent_as_zero() -> None:
    (pcmd,) = at_commands_for(Command(math.nan, 2.0, -3.0, 0.5))
    assert pcmd == at.Pcmd(roll=0.0, pitch=1.0, gaz=-1.0, yaw=0.5, progressive=True)
