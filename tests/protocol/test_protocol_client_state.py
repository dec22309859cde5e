"""The client's sans-IO state machines: navdata acceptance and AT command state, in
virtual time (no socket, no clock: every time is an argument)."""

from __future__ import annotations

import pytest

from ardrone_autoland.protocol import at
from ardrone_autoland.protocol.at_state import AtCommandState
from ardrone_autoland.protocol.navdata import CtrlState, Demo, DroneState, Navdata, build_navdata
from ardrone_autoland.protocol.navdata_filter import (
    Accepted,
    Held,
    NavdataFilter,
    Rebooted,
    Restarted,
    Stale,
    Unconfirmed,
)

DRONE = ("192.168.1.1", 5554)


def _packet(
    seq: int, state: DroneState = DroneState.FLYING, ctrl: CtrlState = CtrlState.HOVERING
) -> bytes:
    return build_navdata(Navdata(state=state, sequence=seq, options=(Demo(ctrl_state=ctrl),)))


def _filter() -> NavdataFilter:
    return NavdataFilter(*DRONE, timeout_s=1.0, started_s=0.0)


def test_a_surprising_change_is_held_then_both_packets_go_out_in_order() -> None:
    f = _filter()
    assert [type(e) for e in f.receive(_packet(1), *DRONE, 0.0)] == [Accepted]
    landed = DroneState(0)
    held = f.receive(_packet(2, landed, CtrlState.LANDED), *DRONE, 0.005)
    assert held == [Held(2, ("landed",))] and f.counts.received == 1
    out = f.receive(_packet(3, landed, CtrlState.LANDED), *DRONE, 0.010)
    assert [e.navdata.sequence for e in out if isinstance(e, Accepted)] == [2, 3]
    assert len(out) == 2
    # One surprising packet alone is dropped when the next one does not agree.
    f.receive(_packet(4, DroneState.EMERGENCY | landed, CtrlState.LANDED), *DRONE, 0.015)
    out = f.receive(_packet(5, landed, CtrlState.LANDED), *DRONE, 0.020)
    assert out[0] == Unconfirmed(4, ("emergency",)) and f.counts.dropped_unconfirmed == 1


def test_a_restart_needs_a_quiet_link_in_the_time_given_not_the_clock() -> None:
    f = _filter()
    for i, seq in enumerate(range(5000, 5010)):
        f.receive(_packet(seq), *DRONE, 0.005 * i)
    # Behind, while genuine packets just arrived: late ones.
    assert all(isinstance(f.receive(_packet(s), *DRONE, 0.05)[0], Stale) for s in (1, 2, 3))
    assert f.counts.sequence_restarts == 0 and f.counts.dropped_old == 3
    # 0.25 s later (an argument, nothing slept): three in a row are a restart, a reboot.
    f.receive(_packet(1), *DRONE, 0.30)
    f.receive(_packet(2), *DRONE, 0.305)
    out = f.receive(_packet(3), *DRONE, 0.31)
    restarted, rebooted, accepted = out
    assert isinstance(restarted, Restarted) and isinstance(accepted, Accepted)
    assert isinstance(rebooted, Rebooted) and "restarted at 1 (was 5009)" in rebooted.reason
    assert f.counts.reboots == 1 and f.last_sequence == 3


def test_the_link_is_lost_by_the_time_given() -> None:
    f = _filter()
    assert not f.link_lost(1.0) and f.link_lost(1.01)  # from started_s until the first packet
    f.receive(_packet(7), *DRONE, 2.0)
    assert f.link_deadline_s() == 3.0 and f.mark_lost() and not f.mark_lost()
    (event,) = f.receive(_packet(8), *DRONE, 3.5)
    assert isinstance(event, Accepted) and event.restored


def test_keepalive_is_a_deadline_schedule_that_restarts_after_a_stall() -> None:
    s = AtCommandState()
    s.start_keepalive(10.0)
    assert s.keepalive(10.0) == (at.Ref(takeoff=False), at.HOVER)
    assert s.keepalive(10.02) is None and s.keepalive(10.031) is not None
    assert s.next_keepalive_s == pytest.approx(10.06)  # not pushed back by the late wake-up
    assert s.keepalive(12.0) is not None and s.next_keepalive_s == pytest.approx(12.03)


def test_pcmd_falls_back_to_hover_and_numbers_come_from_one_counter() -> None:
    s = AtCommandState(pcmd_hold_s=1.0)
    move = at.Pcmd(roll=0.2, progressive=True)
    s.set_pcmd(move, 5.0)
    assert s.state(5.9)[1] is move and s.pcmd_expiries == 0
    assert s.state(6.01)[1] is at.HOVER and s.pcmd_expiries == 1
    assert s.number([at.Comwdg(), at.Ftrim()]) == [b"AT*COMWDG=1\r", b"AT*FTRIM=2\r"]
    assert s.sequence == 2


def test_the_emergency_bit_is_held_until_the_state_changes_or_the_time_ends() -> None:
    s = AtCommandState()
    s.pulse_emergency(3.0, was_emergency=False)
    assert s.ref(2.0).emergency and not s.emergency_seen(False, 2.0)
    assert s.emergency_seen(True, 2.1)  # the drone took the toggle: stop holding it
    assert not s.ref(2.2).emergency
    s.pulse_emergency(3.0)
    assert s.ref(2.9).emergency and not s.ref(3.0).emergency
